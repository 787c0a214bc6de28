"""The whole-horizon LQ QP (seed eqs. 15-18) on every solver against the Riccati policy and its rollout."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import Status, available_solvers, get_solver
from qpcontrol.laws.lqg.qp import build_lq_qp
from qpcontrol.laws.lqg.riccati import riccati, rollout
from qpcontrol.tolerances import EXACT

from ...conftest import QP_SOLVERS
from .problems import random_problem

#: the LQ QP with some R_t = 0 has a singular P (strictly convex only on the dynamics' feasible set)
SEMIDEFINITE = {s.name for s in available_solvers("semidefinite")}


def _qp_cases():
    for s in QP_SOLVERS:
        for layout in ("stagewise", "blocked"):
            for singular in (False, True):
                yield pytest.param(s, layout, singular, id=f"{s}-{layout}-{'singularR' if singular else 'pdR'}")


@pytest.mark.parametrize("solver,layout,singular", list(_qp_cases()))
def test_riccati_equals_whole_horizon_qp(rng, solver, layout, singular):
    if singular and solver not in SEMIDEFINITE:
        pytest.skip(f"{solver} needs a positive definite P; with some R_t = 0 the LQ QP's P is singular")
    p = random_problem(rng, singular_R=singular)
    x0 = rng.standard_normal(p.n)
    res = riccati(p)
    traj = rollout(p, x0, res)
    qp = build_lq_qp(p, x0, layout=layout)
    sol = qp.solve(solver)
    tol = get_solver(solver).tolerance
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[qp.variables["u"]], traj.u, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(sol[qp.variables["x"]], traj.x, rtol=tol.rtol, atol=tol.atol * 10)
    # J_0(x0) (Q = 0) is the optimal cost, the realised rollout cost and the QP objective
    assert sol.objective == pytest.approx(res.value(0, x0), rel=tol.rtol, abs=tol.atol * 10)
    assert traj.cost == pytest.approx(res.value(0, x0), rel=EXACT.rtol, abs=EXACT.atol)


def test_x0_parameter_resolves_in_place(rng):
    p = random_problem(rng)
    qp = build_lq_qp(p, np.zeros(p.n))
    res = riccati(p)
    tol = get_solver("osqp").tolerance
    for _ in range(3):
        x0 = rng.standard_normal(p.n)
        qp.update(x0=x0)
        sol = qp.solve("osqp")
        np.testing.assert_allclose(sol[qp.variables["u"]], rollout(p, x0, res).u, rtol=tol.rtol, atol=tol.atol * 10)

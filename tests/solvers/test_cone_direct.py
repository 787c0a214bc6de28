"""Clarabel and SCS called directly on the cone form: unconstrained programs answered, settings checked,
multipliers in the program convention."""

from __future__ import annotations

import numpy as np
import pytest

import qpcontrol as qc
from qpcontrol import QP, between, sqnorm
from qpcontrol.testing import random_spd

from ..conftest import QP_SOLVERS

DIRECT = [s for s in ("clarabel", "scs") if s in QP_SOLVERS]
pytestmark = pytest.mark.skipif(not DIRECT, reason="neither clarabel nor scs is installed")


def _ill_conditioned_ik(rng, cond: float) -> tuple[QP, object, np.ndarray]:
    """The regularised IK objective (83) without limits: P = J'C^-1 J + W positive definite, cond(P) ~ cond."""
    n = 4
    U, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = U @ np.diag(np.geomspace(1.0, 1.0 / cond, n)) @ U.T
    q = rng.standard_normal(n)
    qp = QP()
    x = qp.variable("x", n)
    qp.minimize(0.5 * sqnorm(x, P) + q @ x)
    return qp, x, np.linalg.solve(P, -q)  # the minimiser, independently


@pytest.mark.parametrize("solver", DIRECT)
def test_unconstrained_positive_definite_problems_are_answered(solver, rng):
    """qpsolvers' unconstrained path refused these as 'unbounded below' (FIELD-NOTES); called directly they are
    solved, to the solver's tier relative to the conditioning."""
    tol = qc.solver_tolerance(solver)
    for cond in (1e2, 1e4, 1e6):
        qp, x, exact = _ill_conditioned_ik(rng, cond)
        sol = qp.solve(solver)
        assert sol.is_optimal, sol.message
        np.testing.assert_allclose(sol[x], exact, rtol=0, atol=tol.atol * cond * (1 + np.abs(exact).max()))


@pytest.mark.parametrize("solver", DIRECT)
def test_unknown_settings_are_refused_without_constraints(solver):
    """On a program without constraints the unknown option used to be dropped silently."""
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - 1.0))
    with pytest.raises(qc.InputError, match="bogus"):
        qp.solve(solver, bogus=3)
    assert qp.solve(solver).is_optimal  # nothing changed


@pytest.mark.parametrize("solver", DIRECT)
def test_rows_bounds_and_equalities_agree_with_daqp(solver, rng):
    """Two-sided rows, equality rows and bounds, several active: point and every multiplier equal DAQP's."""
    tol = qc.solver_tolerance(solver)
    qp = QP()
    x = qp.variable("x", 5, lb=-np.ones(5), ub=np.ones(5))
    t = qp.parameter("t", 5, np.zeros(5))
    qp.minimize(sqnorm(x - t, random_spd(rng, 5)))
    M = rng.standard_normal((3, 5))
    qp.subject_to(between(-0.5, M @ x, 0.5), name="two-sided")
    qp.subject_to(x[:2].sum() == 0.1, name="eq")
    active = 0
    for _ in range(6):
        qp.update(t=3 * rng.standard_normal(5))
        a, b = qp.solve(solver), qp.solve("daqp")
        assert a.is_optimal and b.is_optimal, a.message
        np.testing.assert_allclose(a[x], b[x], rtol=tol.rtol, atol=tol.atol)
        scale = 1.0 + float(np.abs(b.z).max(initial=0.0)) + float(np.abs(b.y).max(initial=0.0))
        for name in ("two-sided", "eq"):
            np.testing.assert_allclose(a.dual(name), b.dual(name), rtol=0, atol=tol.atol * scale, err_msg=name)
        np.testing.assert_allclose(a.z, b.z, rtol=0, atol=tol.atol * scale)
        active += int(np.count_nonzero(b.z)) + int(np.count_nonzero(b.dual("two-sided")))
    assert active > 0  # the comparison covered active bounds and rows


@pytest.mark.parametrize("solver", DIRECT)
def test_infeasible_and_unbounded_are_reported(solver):
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(x[0] >= 1.0)
    qp.subject_to(x[0] <= 0.0)
    sol = qp.solve(solver)
    assert sol.status == "infeasible" and sol.x is None and np.isnan(sol.objective)
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(x[0] + sqnorm(x[1]))
    qp.subject_to(x[1] <= 1.0)
    sol = qp.solve(solver)
    assert sol.status == "unbounded" and sol.x is None

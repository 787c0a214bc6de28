"""The OSQP adapter: polishing where it pays (staged for equality-only QPs), and re-solves in place."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, between, build_lq_qp, sqnorm
from qpcontrol.solvers import osqp_
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import HIGH, MID

from ..laws.lqg.problems import random_problem


def _kkt(P, q, C, b):
    """The equality-constrained minimiser by one dense KKT solve (numpy)."""
    n, m = P.shape[0], C.shape[0]
    K = np.block([[P, C.T], [C, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-q, b]))[:n]


def _equality_qp(rng, n=6, m=3):
    P, q, C, b = random_spd(rng, n), rng.standard_normal(n), rng.standard_normal((m, n)), rng.standard_normal(m)
    qp = QP()
    x = qp.variable("x", n)
    t = qp.parameter("b", m, b)
    qp.minimize(0.5 * sqnorm(x, P) + q @ x)
    qp.subject_to(C @ x == t, name="rows")
    return qp, x, (P, q, C, b)


def test_equality_only_qp_is_staged_and_exact(rng):
    qp, x, (P, q, C, b) = _equality_qp(rng)
    settings, tight = osqp_.resolved({"polishing": "auto", "eps_abs": 1e-9, "eps_rel": 1e-9}, qp.compile())
    assert tight == 1e-9 and settings["eps_abs"] == osqp_.STAGE_EPS and settings["polishing"] is True
    sol = qp.solve("osqp")
    assert sol.is_optimal, sol.message
    # the polish is the exact KKT solve: the high tier, although ADMM ran only to STAGE_EPS
    np.testing.assert_allclose(sol[x], _kkt(P, q, C, b), rtol=HIGH.rtol, atol=HIGH.atol)
    assert sol.residuals["dual_scaled"] < 1e-9 and sol.residuals["primal_scaled"] < 1e-9


def test_programs_with_inequalities_polish_after_the_full_tolerance(rng):
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x - 2.0))
    qp.subject_to(between(-1.0, x, 1.0))
    settings, tight = osqp_.resolved({"polishing": "auto", "eps_abs": 1e-9, "eps_rel": 1e-9}, qp.compile())
    assert tight is None and settings == {"polishing": True, "eps_abs": 1e-9, "eps_rel": 1e-9}
    explicit, tight = osqp_.resolved({"polishing": False, "eps_abs": 1e-9}, qp.compile())
    assert tight is None and explicit == {"polishing": False, "eps_abs": 1e-9}
    np.testing.assert_allclose(qp.solve("osqp")[x], 1.0, atol=MID.atol)


def test_an_uncertified_polish_falls_back_to_admm_at_the_requested_tolerance(rng, monkeypatch):
    qp, x, (P, q, C, b) = _equality_qp(rng)
    calls = []

    def reject_once(res, rtol=None):
        calls.append(rtol)
        return False

    monkeypatch.setattr(osqp_, "accepted", reject_once)
    sol = qp.solve("osqp")
    assert calls == [1e-9]  # the polished point was checked at the requested tolerance, and refused
    assert sol.is_optimal and sol.iterations > 25  # ADMM went on, warm, to 1e-9
    np.testing.assert_allclose(sol[x], _kkt(P, q, C, b), rtol=MID.rtol, atol=MID.atol)
    sol2 = qp.solve("osqp")  # the session's settings were restored to the staged ones
    assert sol2.session["solver"].settings.eps_abs == osqp_.STAGE_EPS


def test_re_solve_after_a_bound_change_keeps_the_matrices(rng):
    p = random_problem(rng, n=3, m=2, T=5)
    qp = build_lq_qp(p, np.zeros(3))
    first = qp.solve("osqp")
    form = first.session["form"]
    A_before, P_before = form.A, form.Pu
    qp.update(x0=rng.standard_normal(3))
    sol = qp.solve("osqp")
    assert sol.session["form"] is form and form.A is A_before and form.Pu is P_before
    cold = build_lq_qp(p, qp.parameters["x0"].value).solve("osqp", warm_start=False)
    np.testing.assert_allclose(sol.x, cold.x, rtol=MID.rtol, atol=MID.atol)


@pytest.mark.parametrize("change", ["P", "C"])
def test_re_solve_after_a_matrix_change_equals_a_fresh_solve(rng, change):
    n, m = 4, 2
    qp = QP()
    x = qp.variable("x", n)
    J = qp.parameter("J", (m, n), rng.standard_normal((m, n)))
    A = qp.parameter("A", (m, n), rng.standard_normal((m, n)))
    qp.minimize(sqnorm(J @ x - 1.0) + sqnorm(x, 0.1))
    qp.subject_to(A @ x <= 0.5, name="rows")
    qp.solve("osqp")
    new = rng.standard_normal((m, n))
    qp.update(**{("J" if change == "P" else "A"): new})
    sol = qp.solve("osqp")
    fresh = qp.solve("osqp", warm_start=False)
    assert sol.is_optimal and fresh.is_optimal
    np.testing.assert_allclose(sol.x, fresh.x, rtol=MID.rtol, atol=MID.atol)

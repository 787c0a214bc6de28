"""The forward-error part of the certificate (solution.py: forward_error, Solution.forward_error; issue 18).

Ground truths: the exact optimum of each QP from ``fractions.Fraction`` elimination of its KKT system at
the active set found by an active-set solver (DAQP), verified exactly (multiplier signs and feasibility of
the rational solution); for the unconstrained loss (69) the exact rational minimiser (tests/laws/exact.py).
Residual acceptance alone (``accepted``) is shown to pass the points the forward error rejects.
"""

from __future__ import annotations

import re
from fractions import Fraction

import numpy as np
import pytest

import qpcontrol as qc
from qpcontrol import QP, Status, between, quad, solver_tolerance, sqnorm
from qpcontrol.solution import FORWARD_ERROR_MAX_N, accepted, forward_error
from qpcontrol.testing import random_spd

from ..conftest import QP_SOLVERS
from ..laws import exact as ex


def _box_qp(seed: int, cond: float, n: int = 12):
    """MPC-like: P positive definite with condition ``cond``, a box that binds a few entries of x."""
    rng = np.random.default_rng(seed)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = (Q * np.logspace(0, -np.log10(cond), n)) @ Q.T
    P = 0.5 * (P + P.T)
    x_free = rng.standard_normal(n)
    q = -P @ x_free
    ub = 0.7 * float(np.abs(x_free).max()) * np.ones(n)
    qp = QP()
    u = qp.variable("u", n, lb=-ub, ub=ub)
    qp.minimize(0.5 * quad(u, P) + q @ u)
    return qp, P, q, ub


def _exact_box_optimum(P, q, ub, x_guess):
    """The exact optimum at the active set of ``x_guess``: KKT solved in rationals, then verified exactly."""
    n = len(q)
    up, lo = np.isclose(x_guess, ub, rtol=0, atol=1e-6), np.isclose(x_guess, -ub, rtol=0, atol=1e-6)
    act = np.flatnonzero(up | lo)
    side = np.where(up, ub, -ub)[act]
    k = len(act)
    A = np.eye(n)[act]
    K = ex.rational(np.block([[P, A.T], [A, np.zeros((k, k))]]))
    sol = ex.solve(K, ex.rational(np.r_[-q, side]))
    x, mu = [r[0] for r in sol[:n]], [r[0] for r in sol[n:]]
    for i, j in enumerate(act):  # multiplier of u_j <= ub_j is >= 0, of u_j >= -ub_j is <= 0
        assert (mu[i] >= 0) if up[j] else (mu[i] <= 0), "the guessed active set is not optimal"
    bound = [Fraction(float(b)) for b in ub]
    assert all(-b <= v <= b for v, b in zip(x, bound)), "the exact point leaves the box"
    return np.array([float(v) for v in x]), len(act)


@pytest.mark.parametrize("seed", [0, 1, 5])
def test_admm_answer_with_an_accurate_objective_but_an_inaccurate_x_is_caught(seed):
    """cond(P) = 1e8 and a few active bounds: OSQP's point has the optimal objective to ~1e-12 and passes the
    residual test, but x is 1e-4 .. 1e-2 off; the refinement step measures that error (within a factor 2)
    and the status is inaccurate, with no answer-like x."""
    qp, P, q, ub = _box_qp(seed, 1e8)
    ref_sol = qp.solve("daqp")
    x_star, active = _exact_box_optimum(P, q, ub, ref_sol.x)
    assert 1 <= active < len(q)
    f_star = 0.5 * x_star @ P @ x_star + q @ x_star
    sol = qp.solve("osqp")
    x = sol.extras["raw_point"][0]
    err = float(np.abs(x - x_star).max())
    tier = solver_tolerance("osqp")
    assert accepted(sol.residuals)  # residual acceptance alone would certify it
    assert abs(0.5 * x @ P @ x + q @ x - f_star) <= 1e-9 * max(1.0, abs(f_star))  # the objective is accurate
    assert err > tier.atol + tier.rtol * np.abs(x_star).max()  # x is not
    assert sol.status == Status.INACCURATE and sol.x is None and np.isnan(sol.objective)
    assert 0.5 * err <= sol.forward_error <= 2.0 * err
    assert "refinement step" in sol.message


@pytest.mark.parametrize("cond", [1e4, 1e6, 1e8])
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_a_certified_optimum_is_within_its_solvers_tier_of_the_exact_optimum(solver, cond):
    """The guarantee the forward error adds: whatever the conditioning, ``optimal`` means x is within the
    solver's tier of the exact optimum (or the solve reports a failure)."""
    qp, P, q, ub = _box_qp(3, cond)
    x_star, _ = _exact_box_optimum(P, q, ub, qp.solve("daqp").x)
    sol = qp.solve(solver)
    if sol.status == Status.OPTIMAL:
        tier = solver_tolerance(solver)
        assert np.abs(sol.x - x_star).max() <= tier.atol + tier.rtol * np.abs(x_star).max()
        if not np.isnan(sol.forward_error):
            assert sol.forward_error <= tier.atol + tier.rtol * np.abs(sol.x).max()


@pytest.mark.parametrize("scale", [1e-6, 1e-9])
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_quadratic_loss_qp_is_accurate_within_its_tier_or_reported_inaccurate(solver, scale):
    """Issue 18: build_quadratic_loss_qp(J, y, s W, I / s, h).solve("proxqp") was `optimal` 1.2e-6 from the exact
    minimiser (tier 1e-7).  Now an `optimal` of any solver is within its tier of the exact rational minimiser."""
    rng = np.random.default_rng(1)
    d, n = 6, 4
    J, y, W, h = rng.standard_normal((d, n)), rng.standard_normal(d), random_spd(rng, n), rng.standard_normal(n)
    ref = ex.soft(J, y, scale * W, np.eye(d) / scale, h)
    sol = qc.build_quadratic_loss_qp(J, y, scale * W, np.eye(d) / scale, h).solve(solver)
    if sol.status == Status.OPTIMAL:
        tier = solver_tolerance(solver)
        np.testing.assert_allclose(sol.x, ref, rtol=tier.rtol, atol=tier.atol)
    if solver == "proxqp" and scale == 1e-6:
        x = sol.x if sol.x is not None else sol.extras["raw_point"][0]
        if ex.relative_error(np.asarray(x), ref) > solver_tolerance(solver).rtol:
            assert sol.status == Status.INACCURATE  # the case of the issue: caught


def test_forward_error_is_the_exact_distance_for_an_equality_qp_and_nan_where_it_does_not_apply():
    """An equality-constrained QP perturbed off its optimum by a known step: the estimate is that step.
    NaN: P singular on the null space (an LP-like direction), no multipliers, too many variables."""
    rng = np.random.default_rng(4)
    n, m = 5, 2
    qp = QP()
    x = qp.variable("x", n)
    P, q, A, b = random_spd(rng, n), rng.standard_normal(n), rng.standard_normal((m, n)), rng.standard_normal(m)
    qp.minimize(0.5 * quad(x, P) + q @ x)
    qp.subject_to(A @ x == b, name="eq")
    sol = qp.solve("kkt")
    prog = sol.program
    exact_x = ex.to_float(ex.solve(ex.rational(np.block([[P, A.T], [A, np.zeros((m, m))]])),
                                   ex.rational(np.r_[-q, b])))[:n]
    assert sol.forward_error <= 1e-12 * max(1.0, np.abs(exact_x).max())
    step = 1e-3 * rng.standard_normal(n)
    est = forward_error(prog, exact_x + step, sol.y, sol.z)
    assert est == pytest.approx(np.abs(step).max(), rel=1e-6)
    # P = 0 on the null space of the one equality row: no bound from the residuals
    lp = QP()
    v = lp.variable("v", 2, lb=0.0)
    lp.minimize(v[0] + v[1])
    lp.subject_to(v[0] + v[1] == 1.0, name="eq")
    lp_sol = lp.solve("daqp")
    assert np.isnan(forward_error(lp_sol.program, np.array([0.5, 0.5]), np.zeros(1), np.zeros(2)))
    assert np.isnan(forward_error(prog, exact_x, None, None))
    assert FORWARD_ERROR_MAX_N >= 100


def test_the_inaccurate_message_says_what_was_measured_and_blames_conditioning_only_when_it_explains_it():
    """min (x - 2)^2, -2 <= x <= 2 (P = 2, cond 1): interior-point methods stop ~5e-7 short of a bound active with a
    zero multiplier; the message said 'an ill-conditioned problem'.  The cond(P) = 1e8 box QP (above) still says so."""
    qp = QP()
    x = qp.variable("x", 1)
    qp.minimize(sqnorm(x - 2.0))
    qp.subject_to(between(-2.0, x, 2.0))
    sol = qp.solve("clarabel")
    if sol.status == Status.OPTIMAL:
        pytest.skip("clarabel reached the bound within its tier here")
    raw = sol.extras["raw_point"][0]
    assert sol.status == Status.INACCURATE
    assert sol.forward_error == pytest.approx(2.0 - raw[0], rel=1e-6)  # the distance to the exact optimum x = 2
    assert "ill-conditioned" not in sol.message
    assert re.search(r"x is \d\.\d\de-0\d from the exact minimiser at its active set .* cond\(P\) = 1 does not "
                     r"explain it", sol.message), sol.message
    ill, _, _, _ = _box_qp(0, 1e8)
    osqp = ill.solve("osqp")
    assert osqp.status == Status.INACCURATE and re.search(r"ill-conditioned problem \(cond\(P\) = 1e\+08",
                                                          osqp.message), osqp.message

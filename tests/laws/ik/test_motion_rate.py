"""Motion rate control (seed eqs. 78-82): closed forms against dense KKT solves, the QP on every solver, limits,
and the discrete-time step against CasADi/IPOPT on the exact nonlinear problem (80)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import (
    DimensionError, InputError, JointLimits, NonConvexError, PlanarArm, build_motion_rate_qp,
    build_motion_rate_step_qp, motion_rate, motion_rate_step, solver_tolerance,
)
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH, MID

from ...conftest import EQ_SOLVERS, QP_SOLVERS
from . import bounded_solution, box_qp_by_enumeration, kkt_solve

inv = np.linalg.inv


def _data(rng, d=2, n=4):
    return rng.standard_normal((d, n)), rng.standard_normal(d), random_spd(rng, n), rng.standard_normal(n)


def kkt_78(J, ydot, W, g):
    """(78): min dq'W dq + 2 g'dq s.t. J dq = ydot, i.e. 1/2 dq'(2W)dq + (2g)'dq."""
    return kkt_solve(2 * W, 2 * g, J, ydot)


# --------------------------------------------------------------------------- (78)-(79)
def test_eq79_is_the_kkt_solution_of_78(rng):
    J, ydot, W, g = _data(rng)
    np.testing.assert_allclose(motion_rate(J, ydot, W, g), kkt_78(J, ydot, W, g), rtol=EXACT.rtol, atol=EXACT.atol)


def test_eq79_is_eq75_with_h_equal_minus_W_inverse_grad_H(rng):
    """The notes' sign convention h = -W^-1 grad H turns -2h'W dq into +2 grad H' dq."""
    J, ydot, W, g = _data(rng)
    h = -inv(W) @ g
    P = inv(W) @ J.T @ inv(J @ inv(W) @ J.T)  # J_W^# (11)
    eq75 = P @ ydot + (np.eye(4) - P @ J) @ h
    eq79 = P @ ydot - (np.eye(4) - P @ J) @ inv(W) @ g
    np.testing.assert_allclose(eq75, eq79, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(motion_rate(J, ydot, W, g), eq79, rtol=EXACT.rtol, atol=EXACT.atol)


def test_nullspace_motion_descends_the_potential(rng):
    """With ydot = 0 the KKT conditions give grad H' dq = -dq'W dq <= 0: H decreases, the task does not move."""
    J, _, W, _ = _data(rng)
    target = rng.standard_normal(4)
    q = rng.standard_normal(4)
    H = lambda x: 0.5 * np.sum((x - target) ** 2)  # noqa: E731
    g = q - target
    dq = motion_rate(J, np.zeros(2), W, g)
    assert g @ dq == pytest.approx(-dq @ W @ dq, rel=EXACT.rtol)
    assert g @ dq < 0
    np.testing.assert_allclose(J @ dq, 0, atol=EXACT.atol)
    assert H(q + 1e-3 * dq) < H(q)


#: every equality-capable solver (casadi:hpipm's iteration-limit answer is certified by our residuals, now scaled
#: by the magnitudes of the data rather than 1 + the terms)
MOTION_RATE_SOLVERS = EQ_SOLVERS


@pytest.mark.parametrize("solver", MOTION_RATE_SOLVERS)
def test_motion_rate_qp_on_every_solver(rng, solver):
    J, ydot, W, g = _data(rng)
    qp = build_motion_rate_qp(J, ydot, W, g)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["dq"]], kkt_78(J, ydot, W, g), rtol=tol.rtol, atol=tol.atol)


def _limited_case(rng):
    """A case whose closed form violates a velocity limit (joint i) and a position limit (joint k)."""
    J, ydot, W, g = _data(rng)
    q, dt = rng.standard_normal(4), 0.1
    dq = motion_rate(J, ydot, W, g)
    i, k = np.argsort(-np.abs(dq))[:2]
    dq_max = np.full(4, np.inf)
    dq_min = np.full(4, -np.inf)
    (dq_max if dq[i] > 0 else dq_min)[i] = 0.5 * dq[i]
    q_min, q_max = np.full(4, -np.inf), np.full(4, np.inf)
    (q_max if dq[k] > 0 else q_min)[k] = q[k] + 0.5 * dt * dq[k]
    return J, ydot, W, g, q, JointLimits(dq_min, dq_max, q_min, q_max, dt=dt)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_limits_respected_and_optimal(rng, solver):
    J, ydot, W, g, q, lim = _limited_case(rng)
    lo, hi = lim.box(4, q)
    closed = motion_rate(J, ydot, W, g)
    assert np.any(closed > hi) or np.any(closed < lo)
    ref, active = box_qp_by_enumeration(2 * W, 2 * g, lo, hi, J, ydot)
    assert active >= 1
    qp = build_motion_rate_qp(J, ydot, W, g, limits=lim, q=q)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    dq = sol[qp.variables["dq"]]
    assert np.all(dq <= hi + tol.atol) and np.all(dq >= lo - tol.atol)
    np.testing.assert_allclose(dq, ref, rtol=tol.rtol, atol=tol.atol)


def test_qp_is_updated_in_place_per_step(rng):
    J, ydot, W, g, q, lim = _limited_case(rng)
    qp = build_motion_rate_qp(J, ydot, W, g, limits=lim, q=q)
    tol = solver_tolerance("osqp")
    for _ in range(4):
        J, ydot, g, q = rng.standard_normal((2, 4)), rng.standard_normal(2), rng.standard_normal(4), rng.standard_normal(4)
        qp.update(J=J, ydot=ydot, grad_H=g, q=q)
        lo, hi = lim.box(4, q)
        sol = qp.solve("osqp")
        assert sol.is_optimal, sol.message
        ref, _ = box_qp_by_enumeration(2 * W, 2 * g, lo, hi, J, ydot)
        np.testing.assert_allclose(sol[qp.variables["dq"]], ref, rtol=tol.rtol, atol=tol.atol)


# --------------------------------------------------------------------------- (80)-(82)
ARM = PlanarArm([0.5, 0.4, 0.3])
Q_PREV = np.array([0.3, 0.6, 0.4])
Y_T = np.array([0.55, 0.75])
W3 = np.diag([1.0, 2.0, 3.0])
H3 = np.array([0.1, -0.2, 0.05])


def fk(q):
    return np.asarray(ARM.fk(q), dtype=float).ravel()


def fd_jacobian(q, step=1e-6):
    """Central differences of the forward kinematics: independent of CasADi's AD."""
    return np.column_stack([(fk(q + step * e) - fk(q - step * e)) / (2 * step) for e in np.eye(q.size)])


def eq82(q_prev, y, W, h):
    J = fd_jacobian(q_prev)
    P = inv(W) @ J.T @ inv(J @ inv(W) @ J.T)
    return q_prev + P @ (y - fk(q_prev)) + (np.eye(q_prev.size) - P @ J) @ h


def test_linearize_of_eq80_is_eq81_and_its_solution_is_eq82():
    exact = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3, exact=True)
    lin = exact.linearize(at={"q": Q_PREV})
    prog = lin.compile()
    J = fd_jacobian(Q_PREV)
    # (81): rows J q = y - phi(q_prev) + J q_prev, objective (1/2) q'(2W) q - 2 W (q_prev + h)' q
    np.testing.assert_allclose(prog.C.toarray(), J, rtol=HIGH.rtol, atol=HIGH.atol)
    rhs = Y_T - fk(Q_PREV) + J @ Q_PREV
    np.testing.assert_allclose(prog.l, rhs, rtol=HIGH.rtol, atol=HIGH.atol)
    np.testing.assert_array_equal(prog.l, prog.u)
    np.testing.assert_allclose(prog.P.toarray(), 2 * W3, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(prog.q, -2 * W3 @ (Q_PREV + H3), rtol=EXACT.rtol, atol=EXACT.atol)
    ref = eq82(Q_PREV, Y_T, W3, H3)
    sol = lin.solve("clarabel")
    assert sol.is_optimal
    np.testing.assert_allclose(sol[lin.variables["q"]], ref, rtol=HIGH.rtol, atol=HIGH.atol)
    np.testing.assert_allclose(motion_rate_step(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3), ref,
                               rtol=HIGH.rtol, atol=HIGH.atol)
    # the linearised builder (exact=False) is the same QP
    qp81 = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3)
    np.testing.assert_allclose(qp81.solve("clarabel")[qp81.variables["q"]], ref, rtol=HIGH.rtol, atol=HIGH.atol)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_step_qp_eq81_on_every_solver(solver):
    qp = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["q"]], eq82(Q_PREV, Y_T, W3, H3), rtol=max(tol.rtol, HIGH.rtol),
                               atol=max(tol.atol, HIGH.atol))  # the reference uses a finite-difference Jacobian


@pytest.mark.parametrize("solver", ["casadi:ipopt", "casadi:sqpmethod"])
def test_exact_eq80_satisfies_its_kkt_conditions(solver):
    """phi(q*) = y_t and 2W(q* - q_prev - h) in the range of J(q*)' (finite-difference Jacobian)."""
    qp = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3, exact=True)
    sol = qp.solve(solver, initial={"q": Q_PREV})
    assert sol.is_optimal, sol.message
    q = sol[qp.variables["q"]]
    np.testing.assert_allclose(fk(q), Y_T, rtol=HIGH.rtol, atol=HIGH.atol)
    J = fd_jacobian(q)
    g = 2 * W3 @ (q - Q_PREV - H3)
    mu = np.linalg.lstsq(J.T, -g, rcond=None)[0]
    np.testing.assert_allclose(J.T @ mu + g, 0, atol=HIGH.atol)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_step_qp_limits_respected_and_optimal(solver):
    closed = eq82(Q_PREV, Y_T, W3, H3)
    dq = closed - Q_PREV
    lim = JointLimits(dq_min=-3 * np.abs(dq), dq_max=3 * np.abs(dq), q_max=[np.inf, Q_PREV[1] + 0.5 * dq[1], np.inf],
                      dt=1.0)
    lo, hi = lim.box(3, Q_PREV)
    lo, hi = Q_PREV + lo, Q_PREV + hi  # bounds on q_t = q_prev + dt * dq
    assert np.any(closed > hi) or np.any(closed < lo)
    J = fd_jacobian(Q_PREV)
    ref, active = box_qp_by_enumeration(2 * W3, -2 * W3 @ (Q_PREV + H3), lo, hi, J, Y_T - fk(Q_PREV) + J @ Q_PREV)
    assert active >= 1
    qp = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3, limits=lim)
    x, tol = bounded_solution(qp, "q", solver, lo, hi)
    np.testing.assert_allclose(x, ref, rtol=max(tol.rtol, HIGH.rtol), atol=max(tol.atol, HIGH.atol))


def _nlp_solution():
    qp = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3, exact=True)
    sol = qp.solve("casadi:ipopt", initial={"q": Q_PREV})
    assert sol.is_optimal, sol.message
    return qp, sol[qp.variables["q"]]


def test_one_step_of_eq82_misses_the_constraint_of_eq80():
    q1 = motion_rate_step(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3)
    assert np.linalg.norm(fk(q1) - Y_T) > 1e-2  # the linearisation error of one step


def test_relinearised_eq81_converges_linearly_to_eq80_at_the_predicted_rate():
    """Linearise phi at the latest iterate a, keep the objective anchored at q_prev (``at=a``).

    The fixed point satisfies (80)'s KKT conditions.  The iteration is SQP without the constraint
    curvature sum_i mu_i grad^2 phi_i in the Hessian, so it converges linearly with rate
    rho = spectral radius of (Z'(2W)Z)^-1 Z'(sum_i mu_i grad^2 phi_i) Z on the tangent space (Z spans null J(q*)).
    """
    qp, q_star = _nlp_solution()
    a = Q_PREV.copy()
    iterates = [a]
    for _ in range(40):
        a = motion_rate_step(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, H3, at=a)
        iterates.append(a)
    np.testing.assert_allclose(a, q_star, rtol=HIGH.rtol, atol=HIGH.atol)  # IPOPT's tier
    steps = np.linalg.norm(np.diff(iterates, axis=0), axis=1)
    ratios = steps[1:] / steps[:-1]
    # predicted rate from the multipliers of (80) and the Hessians of phi at q*
    J = fd_jacobian(q_star)
    mu = np.linalg.lstsq(J.T, -2 * W3 @ (q_star - Q_PREV - H3), rcond=None)[0]
    z = ca.SX.sym("z", 3)
    hess = [np.asarray(ca.Function("h", [z], [ca.hessian(ARM.fk(z)[i], z)[0]])(q_star)) for i in range(2)]
    Z = sla.null_space(J)
    S = Z.T @ (mu[0] * hess[0] + mu[1] * hess[1]) @ Z
    rho = np.max(np.abs(np.linalg.eigvals(np.linalg.solve(Z.T @ (2 * W3) @ Z, S))))
    assert 0 < rho < 1
    k = int(np.argmax(steps < 1e-6))  # a ratio measured well inside the linear regime
    assert ratios[k] == pytest.approx(rho, rel=MID.rtol)
    # the DSL route: qp.linearize(at=a) of (80), solved, gives the same iterates
    for a_k, a_next in zip(iterates[:3], iterates[1:4]):
        lin = qp.linearize(at={"q": a_k})
        np.testing.assert_allclose(lin.solve("clarabel")[lin.variables["q"]], a_next, rtol=HIGH.rtol, atol=HIGH.atol)


def test_repeating_eq82_from_each_new_posture_is_newton_and_ends_elsewhere():
    """q_prev <- q_t each time (h = 0): Newton's method with minimum-norm steps, quadratic in the task residual,
    converging to a point of phi(q) = y_t that is not the solution of (80)."""
    exact = build_motion_rate_step_qp(ARM.fk, ARM.jacobian, Q_PREV, Y_T, W3, exact=True)
    q_star = exact.solve("casadi:ipopt", initial={"q": Q_PREV})[exact.variables["q"]]
    q, res = Q_PREV.copy(), []
    for _ in range(6):
        q = motion_rate_step(ARM.fk, ARM.jacobian, q, Y_T, W3)
        res.append(np.linalg.norm(fk(q) - Y_T))
    order = np.log(res[3] / res[2]) / np.log(res[2] / res[1])  # measured 2.0
    assert order > 1.9
    assert res[-1] < EXACT.atol
    assert np.sqrt((q - q_star) @ W3 @ (q - q_star)) > 1e-2  # a different point of the constraint manifold


# --------------------------------------------------------------------------- bad input
def test_singular_configuration_raises_and_points_to_regularized_ik():
    arm = PlanarArm([0.5, 0.4])
    J = np.asarray(arm.jacobian(np.zeros(2)))  # stretched along x: first row exactly 0
    ydot = np.array([1.0, 0.0])  # outward: beyond the workspace
    before = J.copy()
    with pytest.raises(InputError, match=r"rank 1 < 2 rows.*regularized_ik"):
        motion_rate(J, ydot, np.eye(2))
    np.testing.assert_array_equal(J, before)
    with pytest.raises(InputError, match=r"`J\(q\)`.*rank 1 < 2.*regularized_ik_step"):
        motion_rate_step(arm.fk, arm.jacobian, np.zeros(2), [1.2, 0.0], np.eye(2))


def test_bad_input(rng):
    J, ydot, W, g = _data(rng)
    args = [J, ydot, W, g]
    before = [a.copy() for a in args]
    with pytest.raises(DimensionError, match=r"`ydot` must have shape \(2,\).*`J` has shape \(2, 4\)"):
        motion_rate(J, np.ones(3), W, g)
    with pytest.raises(DimensionError, match=r"`grad_H` must have shape \(4,\)"):
        motion_rate(J, ydot, W, g[:3])
    with pytest.raises(NonConvexError, match="`W` must be symmetric positive definite"):
        build_motion_rate_qp(J, ydot, W - 10 * np.eye(4), g)
    with pytest.raises(InputError, match=r"`ydot\[0\]` is NaN"):
        build_motion_rate_qp(J, [np.nan, 0.0], W, g)
    with pytest.raises(InputError, match=r"`limits.q_min\[0\]` = 1 exceeds `limits.q_max\[0\]`"):
        JointLimits(q_min=[1, 0, 0, 0], q_max=[0, 1, 1, 1])
    with pytest.raises(InputError, match="need the configuration `q`"):
        build_motion_rate_qp(J, ydot, W, g, limits=JointLimits(q_min=-np.ones(4), q_max=np.ones(4)))
    with pytest.raises(DimensionError, match=r"`limits.dq_max` must have shape \(4,\)"):
        build_motion_rate_qp(J, ydot, W, g, limits=JointLimits(dq_max=np.ones(3)))
    with pytest.raises(InputError, match="must be a qpcontrol JointLimits"):
        build_motion_rate_qp(J, ydot, W, g, limits=(-1, 1))
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)


def test_bad_kinematic_maps():
    q = np.array([0.1, 0.2, 0.3])
    with pytest.raises(DimensionError, match=r"`phi\(q\)` must have shape \(3,\); got shape \(2,\)"):
        motion_rate_step(ARM.fk, ARM.jacobian, q, [0.1, 0.2, 0.3], np.eye(3))  # 3-D target for a 2-D map
    with pytest.raises(InputError, match=r"`phi` failed"):
        motion_rate_step(ARM.fk, ARM.jacobian, q[:2], [0.1, 0.2], np.eye(2))  # q of 2 joints for a 3-joint arm
    with pytest.raises(DimensionError, match=r"`J\(q\)` must have shape \(2, 3\); got shape \(3, 2\)"):
        motion_rate_step(ARM.fk, lambda x: np.zeros((3, 2)), q, [0.1, 0.2], np.eye(3))
    with pytest.raises(InputError, match=r"`phi\(q\)\[0\]` is NaN"):
        motion_rate_step(lambda x: np.array([np.nan, 0.0]), ARM.jacobian, q, [0.1, 0.2], np.eye(3))
    with pytest.raises(InputError, match="exact=True needs `phi` as a casadi.Function"):
        build_motion_rate_step_qp(fk, ARM.jacobian, q, [0.1, 0.2], np.eye(3), exact=True)

"""Regularised (singularity-robust) IK (seed eqs. 83-87): closed forms against dense solves, the QP on every
solver, limits, the behaviour at and near a singularity against the hard-constraint law, and the discrete step."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import (
    DimensionError, InputError, JointLimits, NonConvexError, PlanarArm, build_regularized_ik_qp,
    build_regularized_ik_step_qp, motion_rate, motion_rate_step, regularized_ik, regularized_ik_step,
    solver_tolerance,
)
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH, MID

from ...conftest import EQ_SOLVERS, QP_SOLVERS
from . import bounded_solution, box_qp_by_enumeration, kkt_solve

inv = np.linalg.inv


def _data(rng, d=2, n=4):
    return rng.standard_normal((d, n)), rng.standard_normal(d), random_spd(rng, n), random_spd(rng, d), rng.standard_normal(n)


def pc(J, ydot, W, C, h):
    """P, c of (83) as 1/2 x'Px + c'x: P = 2(W + J'C^-1 J), c = -2(J'C^-1 ydot + W h)."""
    return 2 * (W + J.T @ inv(C) @ J), -2 * (J.T @ inv(C) @ ydot + W @ h)


# --------------------------------------------------------------------------- (83)-(85)
@pytest.mark.parametrize("d,n", [(2, 4), (4, 2)])
def test_eq84_minimises_83_and_both_forms_of_85_agree(rng, d, n):
    J, ydot, W, C, h = _data(rng, d, n)
    ref = kkt_solve(*pc(J, ydot, W, C, h))
    primal = inv(J.T @ inv(C) @ J + W) @ J.T @ inv(C)
    dual = inv(W) @ J.T @ inv(J @ inv(W) @ J.T + C)
    np.testing.assert_allclose(primal, dual, rtol=EXACT.rtol, atol=EXACT.atol)
    eq84 = primal @ ydot + (np.eye(n) - primal @ J) @ h
    np.testing.assert_allclose(eq84, ref, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(regularized_ik(J, ydot, W, C, h), ref, rtol=EXACT.rtol, atol=EXACT.atol)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_regularized_ik_qp_on_every_solver(rng, solver):
    J, ydot, W, C, h = _data(rng)
    qp = build_regularized_ik_qp(J, ydot, W, C, h)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["dq"]], kkt_solve(*pc(J, ydot, W, C, h)), rtol=tol.rtol, atol=tol.atol)


def _limited_case(rng):
    J, ydot, W, C, h = _data(rng)
    q, dt = rng.standard_normal(4), 0.1
    dq = regularized_ik(J, ydot, W, C, h)
    i, k = np.argsort(-np.abs(dq))[:2]
    dq_min, dq_max = -np.abs(dq) * 2, np.abs(dq) * 2
    (dq_max if dq[i] > 0 else dq_min)[i] = 0.5 * dq[i]
    q_min, q_max = np.full(4, -np.inf), np.full(4, np.inf)
    (q_max if dq[k] > 0 else q_min)[k] = q[k] + 0.3 * dt * dq[k]
    return J, ydot, W, C, h, q, JointLimits(dq_min, dq_max, q_min, q_max, dt=dt)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_limits_respected_and_optimal(rng, solver):
    J, ydot, W, C, h, q, lim = _limited_case(rng)
    lo, hi = lim.box(4, q)
    closed = regularized_ik(J, ydot, W, C, h)
    assert np.any(closed > hi) or np.any(closed < lo)
    ref, active = box_qp_by_enumeration(*pc(J, ydot, W, C, h), lo, hi)
    assert active >= 2
    qp = build_regularized_ik_qp(J, ydot, W, C, h, limits=lim, q=q)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    dq = sol[qp.variables["dq"]]
    assert np.all(dq <= hi + tol.atol) and np.all(dq >= lo - tol.atol)
    np.testing.assert_allclose(dq, ref, rtol=tol.rtol, atol=tol.atol)


# --------------------------------------------------------------------------- singularity
ARM2 = PlanarArm([0.5, 0.4])
YDOT_OUT = np.array([1.0, 0.0])  # radially outward at q = (0, eps): beyond the reach of the stretched arm
EPS = np.geomspace(1e-1, 1e-7, 7)


def _jac(q):
    return np.asarray(ARM2.jacobian(q), dtype=float)


def test_hard_law_grows_like_one_over_sigma_min_near_the_singularity():
    """W = I: ||dq||^2 = sum_i (u_i'ydot)^2 / sigma_i^2 (numpy SVD), so ||dq|| sigma_min -> |u_min'ydot| -> 1."""
    norms, smins = [], []
    for eps in EPS:
        J = _jac(np.array([0.0, eps]))
        U, s, _ = np.linalg.svd(J)
        dq = motion_rate(J, YDOT_OUT, np.eye(2))
        exact = np.sqrt(np.sum((U.T @ YDOT_OUT) ** 2 / s**2))
        assert np.linalg.norm(dq) == pytest.approx(exact, rel=EXACT.rtol * s[0] / s[-1])
        norms.append(np.linalg.norm(dq))
        smins.append(s[-1])
        if eps <= 1e-3:
            assert np.linalg.norm(dq) * s[-1] == pytest.approx(abs(U[:, -1] @ YDOT_OUT), rel=MID.rtol)
    slopes = np.diff(np.log(norms)) / np.diff(np.log(smins))
    np.testing.assert_allclose(slopes[2:], -1.0, rtol=MID.rtol)  # ||dq|| ~ 1/sigma_min
    assert norms[-1] > 1e6
    with pytest.raises(InputError, match="regularized_ik"):
        motion_rate(_jac(np.zeros(2)), YDOT_OUT, np.eye(2))  # exactly singular


@pytest.mark.parametrize("c", [1e-2, 1e-4])
def test_regularized_law_stays_bounded_at_and_near_the_singularity(c):
    """||dq|| <= ||ydot|| / (2 sqrt(lambda_min(W) lambda_min(C))) uniformly in J, singular or not."""
    W, C = np.diag([1.0, 3.0]), c * np.diag([1.0, 2.0])
    bound = np.linalg.norm(YDOT_OUT) / (2 * np.sqrt(np.linalg.eigvalsh(W)[0] * np.linalg.eigvalsh(C)[0]))
    for eps in np.concatenate([EPS, [0.0]]):
        J = _jac(np.array([0.0, eps]))
        dq = regularized_ik(J, YDOT_OUT, W, C)
        np.testing.assert_allclose(dq, inv(W) @ J.T @ inv(J @ inv(W) @ J.T + C) @ YDOT_OUT,
                                   rtol=EXACT.rtol, atol=EXACT.atol)
        assert np.linalg.norm(dq) <= bound * (1 + EXACT.rtol)
    J0 = _jac(np.zeros(2))
    np.testing.assert_allclose(J0[0], 0.0, atol=0)  # the exactly singular configuration, where (79) raises


def test_weighted_bound_holds_for_random_data_and_is_attained(rng):
    """||dq - h||_W <= 1/2 ||ydot - J h||_{C^-1}, with equality when C^-1/2 J W^-1/2 has singular value 1 along the error."""
    for _ in range(50):
        d, n = rng.integers(1, 4), rng.integers(1, 5)
        J, ydot, W, C, h = _data(rng, d, n)
        J *= 10.0 ** rng.uniform(-3, 3)
        dq = regularized_ik(J, ydot, W, C, h)
        e = ydot - J @ h
        assert np.sqrt((dq - h) @ W @ (dq - h)) <= 0.5 * np.sqrt(e @ inv(C) @ e) * (1 + EXACT.rtol)
    c, u, v = 0.04, np.array([0.6, 0.8]), np.array([0.0, 1.0, 0.0])
    J = np.sqrt(c) * np.outer(u, v)  # W = I, C = c I: B = J / sqrt(c) = u v' has singular value 1
    dq = regularized_ik(J, u, np.eye(3), c * np.eye(2))
    assert np.linalg.norm(dq) == pytest.approx(1 / (2 * np.sqrt(c)), rel=EXACT.rtol)


def test_discrete_steps_beyond_reach():
    """Target beyond the reach of the nearly stretched arm: the step (82) grows like 1/sigma_min, (87) stays bounded."""
    y_t = np.array([1.2, 0.0])  # reach is 0.9
    W, C = np.eye(2), 1e-2 * np.eye(2)
    for eps in EPS:
        q = np.array([0.0, eps])
        U, s, _ = np.linalg.svd(_jac(q))
        e = y_t - np.asarray(ARM2.fk(q)).ravel()
        hard = motion_rate_step(ARM2.fk, ARM2.jacobian, q, y_t, W) - q
        assert np.linalg.norm(hard) == pytest.approx(np.sqrt(np.sum((U.T @ e) ** 2 / s**2)), rel=EXACT.rtol * s[0] / s[-1])
        if eps <= 1e-3:  # ||step|| sigma_min -> |u_min'e| -> 0.3, the distance beyond reach
            assert np.linalg.norm(hard) * s[-1] == pytest.approx(0.3, rel=MID.rtol)
        soft = regularized_ik_step(ARM2.fk, ARM2.jacobian, q, y_t, W, C) - q
        assert np.linalg.norm(soft) <= np.linalg.norm(e) / (2 * np.sqrt(1e-2)) * (1 + EXACT.rtol)


# --------------------------------------------------------------------------- (86)-(87)
ARM3 = PlanarArm([0.5, 0.4, 0.3])
Q_PREV = np.array([0.3, 0.6, 0.4])
Y_T = np.array([0.55, 0.75])
W3, C2, H3 = np.diag([1.0, 2.0, 3.0]), np.diag([0.05, 0.02]), np.array([0.1, -0.2, 0.05])


def fk(q):
    return np.asarray(ARM3.fk(q), dtype=float).ravel()


def fd_jacobian(q, step=1e-6):
    return np.column_stack([(fk(q + step * e) - fk(q - step * e)) / (2 * step) for e in np.eye(q.size)])


def test_eq87_is_the_solution_of_the_linearised_eq86():
    J = fd_jacobian(Q_PREV)
    K = inv(J.T @ inv(C2) @ J + W3) @ J.T @ inv(C2)
    ref = Q_PREV + K @ (Y_T - fk(Q_PREV)) + (np.eye(3) - K @ J) @ H3
    np.testing.assert_allclose(regularized_ik_step(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3), ref,
                               rtol=HIGH.rtol, atol=HIGH.atol)
    exact = build_regularized_ik_step_qp(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3, exact=True)
    lin = exact.linearize(at={"q": Q_PREV})
    np.testing.assert_allclose(lin.solve("clarabel")[lin.variables["q"]], ref, rtol=HIGH.rtol, atol=HIGH.atol)
    qp86 = build_regularized_ik_step_qp(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3)
    np.testing.assert_allclose(qp86.solve("clarabel")[qp86.variables["q"]], ref, rtol=HIGH.rtol, atol=HIGH.atol)


def _step_pc(J, e):
    """(86) in q_t as 1/2 q'Pq + c'q, e = y_t - phi(q_prev)."""
    Ci = inv(C2)
    return 2 * (W3 + J.T @ Ci @ J), -2 * (W3 @ (Q_PREV + H3) + J.T @ Ci @ (e + J @ Q_PREV))


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_step_qp_eq86_on_every_solver(solver):
    J = fd_jacobian(Q_PREV)
    ref = kkt_solve(*_step_pc(J, Y_T - fk(Q_PREV)))
    qp = build_regularized_ik_step_qp(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["q"]], ref, rtol=max(tol.rtol, HIGH.rtol), atol=max(tol.atol, HIGH.atol))


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_step_qp_limits_respected_and_optimal(solver):
    closed = regularized_ik_step(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3)
    dq = closed - Q_PREV
    lim = JointLimits(dq_min=-0.5 * np.abs(dq), dq_max=0.5 * np.abs(dq), q_min=Q_PREV - 1, q_max=Q_PREV + 1, dt=1.0)
    lo, hi = lim.box(3, Q_PREV)
    lo, hi = Q_PREV + lo, Q_PREV + hi
    assert np.any(closed > hi) or np.any(closed < lo)
    ref, active = box_qp_by_enumeration(*_step_pc(fd_jacobian(Q_PREV), Y_T - fk(Q_PREV)), lo, hi)
    assert active >= 1
    qp = build_regularized_ik_step_qp(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3, limits=lim)
    x, tol = bounded_solution(qp, "q", solver, lo, hi)
    np.testing.assert_allclose(x, ref, rtol=max(tol.rtol, HIGH.rtol), atol=max(tol.atol, HIGH.atol))


def test_relinearised_eq86_converges_to_the_exact_soft_problem():
    """Re-linearising at the latest iterate (``at=a``) is Gauss-Newton on the exact (86); it reaches IPOPT's optimum."""
    exact = build_regularized_ik_step_qp(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3, exact=True)
    sol = exact.solve("casadi:ipopt", initial={"q": Q_PREV})
    assert sol.is_optimal, sol.message
    a = Q_PREV.copy()
    for _ in range(60):
        a = regularized_ik_step(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, H3, at=a)
    np.testing.assert_allclose(a, sol[exact.variables["q"]], rtol=HIGH.rtol, atol=HIGH.atol)


# --------------------------------------------------------------------------- bad input
def test_bad_input(rng):
    J, ydot, W, C, h = _data(rng)
    args = [J, ydot, W, C, h]
    before = [a.copy() for a in args]
    with pytest.raises(DimensionError, match=r"`C` must have shape \(2, 2\).*`J` has shape \(2, 4\)"):
        regularized_ik(J, ydot, W, np.eye(3), h)
    with pytest.raises(NonConvexError, match="`C` must be symmetric positive definite"):
        build_regularized_ik_qp(J, ydot, W, -C, h)
    with pytest.raises(InputError, match="`C` must be symmetric"):
        regularized_ik(J, ydot, W, C + np.triu(np.ones((2, 2)), 1), h)
    with pytest.raises(InputError, match=r"`ydot\[1\]` is NaN"):
        regularized_ik(J, [0.0, np.nan], W, C, h)
    with pytest.raises(DimensionError, match=r"`ydot` must have shape \(2,\)"):
        build_regularized_ik_qp(J, np.ones(4), W, C, h)
    with pytest.raises(InputError, match=r"`limits.dq_min\[1\]` = 2 exceeds `limits.dq_max\[1\]`"):
        build_regularized_ik_qp(J, ydot, W, C, h, limits=JointLimits(dq_min=[0, 2, 0, 0], dq_max=[1, 1, 1, 1]))
    with pytest.raises(DimensionError, match=r"`q` must have shape \(4,\)"):
        build_regularized_ik_qp(J, ydot, W, C, h, limits=JointLimits(q_min=-np.ones(4), q_max=np.ones(4)), q=np.ones(3))
    with pytest.raises(DimensionError, match=r"`C` must have shape \(2, 2\)"):
        regularized_ik_step(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, np.eye(3))
    with pytest.raises(InputError, match=r"`y_t\[0\]` is NaN"):
        build_regularized_ik_step_qp(ARM3.fk, ARM3.jacobian, Q_PREV, [np.nan, 0.0], W3, C2)
    with pytest.raises(DimensionError, match=r"`at` must have shape \(3,\).*`q_prev` has 3 joints"):
        regularized_ik_step(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, W3, C2, at=np.zeros(2))
    with pytest.raises(DimensionError, match=r"`W` must have shape \(3, 3\).*`q_prev` has 3 joints"):
        regularized_ik_step(ARM3.fk, ARM3.jacobian, Q_PREV, Y_T, np.eye(2), C2)
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)

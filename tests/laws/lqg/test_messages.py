"""Message passing (seed eqs. 28-44, 50-51) against a brute-force joint Gaussian and the Riccati recursion."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol.exceptions import InputError
from qpcontrol.laws.lqg import KinematicTask, kinematic_process, kinematic_task_costs
from qpcontrol.laws.lqg.messages import backward_messages, forward_messages, state_posterior, transition_covariance
from qpcontrol.laws.lqg.problem import LQProblem
from qpcontrol.laws.lqg.riccati import riccati, rollout
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH

from .problems import random_problem

TOL = dict(rtol=EXACT.rtol, atol=EXACT.atol)


def brute_force_posterior(p: LQProblem, x0: np.ndarray):
    """Joint Gaussian over x_1..x_T in canonical form, assembled densely, then inverted."""
    T, n = p.T, p.n
    Sig = transition_covariance(p)
    N = T * n
    Lam, h = np.zeros((N, N)), np.zeros(N)

    def blk(t):  # x_t for t >= 1
        return slice((t - 1) * n, t * n)

    for t in range(T):
        P = np.linalg.inv(Sig[t])
        A, a = p.A[t], p.a[t]
        # -1/2 (x_{t+1} - A x_t - a)' P (.)
        i = blk(t + 1)
        Lam[i, i] += P
        if t == 0:
            h[i] += P @ (A @ x0 + a)
        else:
            j = blk(t)
            Lam[j, j] += A.T @ P @ A
            Lam[i, j] -= P @ A
            Lam[j, i] -= A.T @ P
            h[i] += P @ a
            h[j] -= A.T @ P @ a
    for t in range(1, T + 1):  # task messages N[x_t | r_t, R_t]
        Lam[blk(t), blk(t)] += p.R[t]
        h[blk(t)] += p.r[t]
    cov = np.linalg.inv(Lam)
    mean = cov @ h
    return mean.reshape(T, n), np.array([cov[blk(t), blk(t)] for t in range(1, T + 1)])


def test_posterior_against_brute_force_joint(rng):
    p = random_problem(rng, T=5, Q=0.3 * np.eye(4))
    x0 = rng.standard_normal(4)
    post = state_posterior(p, x0)
    mean, cov = brute_force_posterior(p, x0)
    np.testing.assert_allclose(post.mean[1:], mean, **TOL)
    np.testing.assert_allclose(post.cov[1:], cov, **TOL)
    np.testing.assert_allclose(post.mean[0], x0, **TOL)
    np.testing.assert_allclose(post.cov[0], 0.0, atol=EXACT.atol)


def test_noise_free_messages_are_riccati_and_posterior_is_optimal_trajectory(rng):
    p = random_problem(rng)  # Q = 0, some R_t = 0, m < n: Sigma_t singular
    x0 = rng.standard_normal(4)
    bwd, ric = backward_messages(p), riccati(p)
    np.testing.assert_allclose(bwd.Vbar, ric.V, **TOL)
    np.testing.assert_allclose(bwd.vbar, ric.v, **TOL)
    np.testing.assert_allclose(state_posterior(p, x0).mean, rollout(p, x0, ric).x, **TOL)


def test_with_noise_messages_are_riccati_of_the_noise_as_control_problem(rng):
    n, m, T = 4, 2, 6
    Q = [random_spd(rng, n) * 0.2 for _ in range(T)]
    p = random_problem(rng, n=n, m=m, T=T, Q=Q)
    L = [np.linalg.cholesky(q) for q in Q]
    aug = LQProblem(p.A, p.a, [np.hstack([p.B[t], L[t]]) for t in range(T)], p.R, p.r,
                    [np.block([[p.H[t], np.zeros((m, n))], [np.zeros((n, m)), np.eye(n)]]) for t in range(T)])
    bwd, ric_aug, ric = backward_messages(p), riccati(aug), riccati(p)
    np.testing.assert_allclose(bwd.Vbar, ric_aug.V, **TOL)
    np.testing.assert_allclose(bwd.vbar, ric_aug.v, **TOL)
    # ... and not the LQG potentials, which do not depend on Q
    assert np.abs(bwd.Vbar[0] - ric.V[0]).max() > 1e-3
    x0 = rng.standard_normal(n)
    np.testing.assert_allclose(state_posterior(p, x0).mean, rollout(aug, x0).x, **TOL)


def test_moment_form_eq34_matches_canonical_when_A_invertible(rng):
    p = random_problem(rng, singular_R=False, Q=0.1 * np.eye(4))
    b = backward_messages(p, form="moment")
    for t in range(p.T):
        # canonical backward message without the task at t: Vbar_t - R_t
        np.testing.assert_allclose(np.linalg.inv(b.cov[t]), b.Vbar[t] - p.R[t], rtol=HIGH.rtol, atol=HIGH.atol)
        np.testing.assert_allclose(np.linalg.solve(b.cov[t], b.mean[t]), b.vbar[t] - p.r[t], rtol=HIGH.rtol, atol=HIGH.atol)


def test_moment_form_refuses_singular_A(rng):
    p = random_problem(rng, singular_R=False)
    A = np.array(p.A)
    A[2] = np.diag([1.0, 1.0, 1.0, 0.0])
    p2 = LQProblem(A, p.a, p.B, p.R, p.r, p.H)
    with pytest.raises(InputError, match=r"A\[2\] invertible"):
        backward_messages(p2, form="moment")
    backward_messages(p2)  # the canonical form does not need it


def test_forward_messages_eq33(rng):
    """One step of (33) from a proper Gaussian against the literal formula with inverses."""
    p = random_problem(rng, singular_R=False, Q=0.1 * np.eye(4))
    f = forward_messages(p, rng.standard_normal(4))
    Sig = transition_covariance(p)
    for t in range(1, p.T):
        Si = np.linalg.inv(f.S[t])
        Mid = np.linalg.inv(Si + p.R[t])
        np.testing.assert_allclose(f.s[t + 1], p.a[t] + p.A[t] @ Mid @ (Si @ f.s[t] + p.r[t]), rtol=HIGH.rtol, atol=HIGH.atol)
        np.testing.assert_allclose(f.S[t + 1], Sig[t] + p.A[t] @ Mid @ p.A[t].T, rtol=HIGH.rtol, atol=HIGH.atol)


def test_eq50_51_forward_times_task_is_multi_task_ik_eq92(rng):
    """Kinematic process (A = B = I, Q = 0, H = W), one step: the posterior (50)-(51) is the IK step (91)-(92).

    Library path: the task message by :func:`kinematic_task_costs` (48)-(49) linearised at ``q_prev``, the
    forward message and the product by :func:`state_posterior`.  Ground truth: (91) with ``h = 0`` as one
    whitened least-squares problem solved by ``numpy.linalg.lstsq``; the maps are affine, so (91)'s
    linearisation is exact.
    """
    n = 5
    W = random_spd(rng, n)
    q_prev = rng.standard_normal(n)
    Js = [rng.standard_normal((d, n)) for d in (2, 3)]
    cs = [rng.standard_normal(J.shape[0]) for J in Js]
    Cs = [random_spd(rng, J.shape[0]) for J in Js]
    ys = [rng.standard_normal(J.shape[0]) for J in Js]
    q = ca.SX.sym("q", n)
    tasks = [KinematicTask(ca.Function(f"phi{i}", [q], [ca.mtimes(ca.DM(J), q) + ca.DM(c)]),
                           np.vstack([np.zeros_like(y), y]), [np.zeros((len(y), len(y))), np.linalg.inv(C)])
             for i, (J, c, C, y) in enumerate(zip(Js, cs, Cs, ys))]
    proc = kinematic_process(n, T=1)
    R, r = kinematic_task_costs(tasks, np.vstack([q_prev, q_prev]))
    post = state_posterior(proc.problem(R, r, [W]), q_prev)
    # (91): argmin ||q - q_prev||^2_W + sum_i ||y_i - J_i q - c_i||^2_{C_i^-1}
    rows = [np.linalg.cholesky(W).T] + [np.linalg.cholesky(np.linalg.inv(C)).T @ J for J, C in zip(Js, Cs)]
    rhs = [np.linalg.cholesky(W).T @ q_prev] + [np.linalg.cholesky(np.linalg.inv(C)).T @ (y - c)
                                                for y, c, C in zip(ys, cs, Cs)]
    q91 = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
    np.testing.assert_allclose(post.mean[1], q91, rtol=EXACT.rtol, atol=EXACT.atol)
    # ... and the posterior covariance is (R + W)^-1, the inverse Gauss-Newton Hessian of (91)
    np.testing.assert_allclose(post.cov[1], np.linalg.inv(np.vstack(rows).T @ np.vstack(rows)),
                               rtol=EXACT.rtol, atol=EXACT.atol)


def test_eq31_32_integrating_out_the_control(rng):
    """(31) -> (32): with u ~ N(0, H^-1) and x' | u ~ N(Ax + a + Bu, Q), x' ~ N(Ax + a, Q + B H^-1 B')."""
    from qpcontrol.gaussian import Gaussian, joint, marginal

    p = random_problem(rng, Q=[random_spd(rng, 4) * 0.1 for _ in range(8)])
    t, x = 3, rng.standard_normal(4)
    u_prior = Gaussian(np.zeros(p.m), np.linalg.inv(p.H[t]))
    j = joint(u_prior, p.B[t], p.A[t] @ x + p.a[t], p.Q[t])  # over (u, x')
    xn = marginal(j, np.arange(p.m, p.m + p.n))
    np.testing.assert_allclose(xn.mean, p.A[t] @ x + p.a[t], rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(xn.cov, transition_covariance(p)[t], rtol=EXACT.rtol, atol=EXACT.atol)


def test_bad_input_named(rng):
    from qpcontrol import DimensionError

    for fn, args in ((transition_covariance, ()), (forward_messages, (np.zeros(4),)), (backward_messages, ()),
                     (state_posterior, (np.zeros(4),))):
        with pytest.raises(InputError, match=rf"{fn.__name__}\(\) takes an LQProblem; got dict"):
            fn({"A": 1}, *args)
    p = random_problem(rng)
    x0 = np.zeros(3)
    with pytest.raises(DimensionError, match=r"`x0` must have shape \(4,\)"):
        state_posterior(p, x0)
    with pytest.raises(InputError, match=r"`form` must be 'canonical' or 'moment'"):
        backward_messages(p, form="information")
    np.testing.assert_array_equal(x0, 0.0)


def test_messages_that_overflow_are_refused_by_stage_without_a_warning():
    """Data near the float range: the recursion overflows; the messages are refused (typed error naming the
    stage), never returned with inf or NaN entries, and no RuntimeWarning leaks (the suite makes them errors)."""
    import qpcontrol as qc
    from qpcontrol.laws.lqg.messages import backward_messages, forward_messages

    T, n, m = 3, 2, 1
    p = qc.LQProblem(A=1e200 * np.eye(n), a=np.zeros((T, n)), B=np.ones((T, n, m)), R=np.eye(n), r=np.zeros(n),
                     H=np.eye(m))
    with pytest.raises(qc.InputError, match=r"forward messages \(33\) overflow at stage \d"):
        forward_messages(p, np.ones(n))
    with pytest.raises(qc.InputError, match=r"backward messages \(36\)-\(42\) overflow at stage \d"):
        backward_messages(p)

"""Message passing (seed eqs. 28-44, 50-51) against a brute-force joint Gaussian and the Riccati recursion."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol.exceptions import InputError
from qpcontrol.laws.lqg import LQProblem, riccati, rollout
from qpcontrol.laws.messages import backward_messages, forward_messages, state_posterior, transition_covariance
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from .test_lqg import random_problem

TOL = dict(rtol=1e-8, atol=1e-9)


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
    np.testing.assert_allclose(post.cov[0], 0.0, atol=1e-14)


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
        np.testing.assert_allclose(np.linalg.inv(b.cov[t]), b.Vbar[t] - p.R[t], rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(np.linalg.solve(b.cov[t], b.mean[t]), b.vbar[t] - p.r[t], rtol=1e-7, atol=1e-8)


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
        np.testing.assert_allclose(f.s[t + 1], p.a[t] + p.A[t] @ Mid @ (Si @ f.s[t] + p.r[t]), rtol=1e-7, atol=1e-8)
        np.testing.assert_allclose(f.S[t + 1], Sig[t] + p.A[t] @ Mid @ p.A[t].T, rtol=1e-7, atol=1e-8)


def test_eq50_51_forward_times_task_is_multi_task_ik_eq92(rng):
    """Kinematic process (A = B = I, Q = 0, H = W): N(q|s,S) N[q|r,R] has mean (92) with h = 0."""
    n = 5
    W = random_spd(rng, n)
    q_prev = rng.standard_normal(n)
    Js = [rng.standard_normal((d, n)) for d in (2, 3)]
    Cs = [random_spd(rng, J.shape[0]) for J in Js]
    phis = [rng.standard_normal(J.shape[0]) for J in Js]  # phi_i(q_prev)
    ys = [rng.standard_normal(J.shape[0]) for J in Js]
    # task message (48)-(49) linearised at q_hat = q_prev
    R = sum(J.T @ np.linalg.solve(C, J) for J, C in zip(Js, Cs))
    r = sum(J.T @ np.linalg.solve(C, y - ph + J @ q_prev) for J, C, y, ph in zip(Js, Cs, ys, phis))
    S, s = np.linalg.inv(W), q_prev  # forward message of the kinematic process from a known q_{t-1}
    b = np.linalg.solve(R + np.linalg.inv(S), r + np.linalg.solve(S, s))  # (51)
    eq92 = q_prev + np.linalg.solve(R + W, sum(J.T @ np.linalg.solve(C, y - ph) for J, C, y, ph in zip(Js, Cs, ys, phis)))
    np.testing.assert_allclose(b, eq92, rtol=EXACT.rtol * 100, atol=EXACT.atol * 100)


def test_eq31_32_integrating_out_the_control(rng):
    """(31) -> (32): with u ~ N(0, H^-1) and x' | u ~ N(Ax + a + Bu, Q), x' ~ N(Ax + a, Q + B H^-1 B')."""
    from qpcontrol.gaussian import Gaussian, joint, marginal

    p = random_problem(rng, Q=[random_spd(rng, 4) * 0.1 for _ in range(8)])
    t, x = 3, rng.standard_normal(4)
    u_prior = Gaussian(np.zeros(p.m), np.linalg.inv(p.H[t]))
    j = joint(u_prior, p.B[t], p.A[t] @ x + p.a[t], p.Q[t])  # over (u, x')
    xn = marginal(j, np.arange(p.m, p.m + p.n))
    np.testing.assert_allclose(xn.mean, p.A[t] @ x + p.a[t], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(xn.cov, transition_covariance(p)[t], rtol=1e-10, atol=1e-12)

r"""The Riccati recursion of finite-horizon, time-varying LQG with affine drift (seed eqs. 17-27).

Data and conventions: :mod:`qpcontrol.laws.lqg.problem`.  The backward recursion, derived by minimising (22) over ``u`` with
:math:`S_t = H_t + B_t^\top V_{t+1} B_t` and :math:`w_t = V_{t+1} a_t - v_{t+1}`:

.. math::
    K_t &= S_t^{-1} B_t^\top V_{t+1} A_t, \qquad k_t = -S_t^{-1} B_t^\top w_t,
    \qquad u_t^*(x) = -K_t x + k_t \quad \text{(eq. 24)}\\
    V_t &= R_t + A_t^\top V_{t+1} A_t - A_t^\top V_{t+1} B_t K_t\\
    v_t &= r_t - A_t^\top w_t + K_t^\top B_t^\top w_t\\
    c_t &= c_{t+1} + \operatorname{tr}(V_{t+1} Q_t) + a_t^\top V_{t+1} a_t - 2 v_{t+1}^\top a_t - w_t^\top B_t S_t^{-1} B_t^\top w_t.

This is (26)-(27) rewritten with :math:`S_t^{-1}`: the notes' gain
:math:`K := A^\top V (V + (BH^{-1}B^\top)^{-1})^{-1}` needs :math:`B H^{-1} B^\top`
invertible, which fails whenever ``m < n`` (errata E6).

Two implementations answer, equal to round-off: the lean numpy path, and the compiled C kernel of
:mod:`qpcontrol.laws.lqg._compiled`.  The default call (``backend="auto"``) runs the compiled kernel
only if one is already built in the user's cache and compiles nothing; building is the caller's
explicit step (:func:`~qpcontrol.laws.lqg.build_riccati_kernel`, or ``backend="compiled"``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import DimensionError, InputError
from ._checks import as_generator
from ._compiled import cached_kernel, riccati_compiled, rollout_compiled
from .problem import LQProblem, RiccatiResult, Rollout, check_rollout, stage_failure

__all__ = ["riccati", "rollout", "riccati_reference"]

F64 = NDArray[np.float64]


def riccati(problem: LQProblem, *, backend: str = "auto") -> RiccatiResult:
    r"""The backward Riccati recursion of the module docstring (eqs. 19-27).

    Parameters
    ----------
    problem : LQProblem
    backend : {"auto", "compiled", "numpy"}
        ``auto`` (default): the compiled C kernel of
        :mod:`qpcontrol.laws.lqg._compiled` where one is already built in the
        user's cache (:func:`~qpcontrol.laws.lqg.build_riccati_kernel`),
        otherwise the numpy path; nothing is compiled, the choice is logged at
        debug level on ``logging.getLogger("qpcontrol")``.  ``compiled``: the C
        kernel, built now (in the calling thread, about a second) if the cache
        does not hold it.  ``numpy``: the lean numpy path (one LAPACK ``dposv``
        of the ``(m, m)`` system per step for gain and feed-forward together,
        fused products).

    Returns
    -------
    RiccatiResult

    Raises
    ------
    SolverFailed
        If the recursion overflows (the value function grows without bound
        over the horizon), or some :math:`S_t = H_t + B_t^\top V_{t+1} B_t` loses its
        positive definiteness to round-off (impossible for valid data in exact arithmetic);
        the message names the stage.  Never NaN or Inf.
    SolverNotAvailable
        For ``backend="compiled"`` when no compiler is found, the cache directory is refused, or the kernel
        cannot be built or loaded.
    InputError
        If ``problem`` is not an :class:`LQProblem` or ``backend`` is unknown.
    """
    if not isinstance(problem, LQProblem):
        raise InputError(f"riccati() takes an LQProblem; got {type(problem).__name__}")
    _check_backend(backend)
    if backend == "compiled":
        return riccati_compiled(problem)
    if backend == "auto":
        lib = cached_kernel(problem.n, problem.m)
        if lib is not None:
            return riccati_compiled(problem, lib)
    return _riccati_numpy(problem)


def _check_backend(backend: str) -> None:
    if backend not in ("auto", "compiled", "numpy"):
        raise InputError(f"`backend` must be 'auto', 'compiled' or 'numpy'; got {backend!r}")


def _riccati_numpy(problem: LQProblem) -> RiccatiResult:
    """Lean numpy path: few calls per step, constants batched after the loop.

    One product with ``[A B a]``, one with ``B'``, one LAPACK ``dposv`` for gain and feed-forward.
    An overflow is not stopped inside the loop (NaN propagates harmlessly); the finiteness check
    after it finds the first failing stage.
    """
    from scipy.linalg import lapack

    T, n, m = problem.T, problem.n, problem.m
    A, a, B, R, r, H, Q = problem.A, problem.a, problem.B, problem.R, problem.r, problem.H, problem.Q
    dot = np.dot
    ABa = np.concatenate([A, B, a[:, :, None]], axis=2)  # (T, n, n+m+1)
    At = np.ascontiguousarray(A.transpose(0, 2, 1))
    Bt = np.ascontiguousarray(B.transpose(0, 2, 1))
    cols = np.r_[0:n, n + m]  # columns of B'[VA | VB | w] that form the right-hand side [B'VA | B'w]
    V, v = np.empty((T + 1, n, n)), np.empty((T + 1, n))
    K, k, S_all = np.empty((T, m, n)), np.empty((T, m)), np.empty((T, m, m))
    Vn, vn = R[T], r[T]
    V[T], v[T] = Vn, vn
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(T - 1, -1, -1):
            M = dot(Vn, ABa[t])  # [V A | V B | V a]
            M[:, -1] -= vn  # w = V a - v
            G = dot(Bt[t], M)  # [B'VA | B'VB | B'w]
            S = G[:, n:n + m] + H[t]
            _, sol, info = lapack.dposv(S, G[:, cols])
            if info != 0:
                raise stage_failure(problem, V, t, "numpy")
            Kt = sol[:, :n]
            Vn = R[t] + dot(At[t], M[:, :n]) - dot(G[:, :n].T, Kt)  # R + A'VA - (B'VA)' S^-1 (B'VA)
            Vn += Vn.T  # kept symmetric at every stage: an asymmetric round-off grows like |eig(A)|^(2t)
            Vn *= 0.5
            vn = r[t] - dot(At[t], M[:, -1]) + dot(Kt.T, G[:, -1])
            V[t], v[t], K[t], k[t], S_all[t] = Vn, vn, Kt, -sol[:, n], S
        # c_t = c_{t+1} + tr(V_{t+1} Q_t) + a'V_{t+1}a - 2 v_{t+1}'a - k'S k, summed backwards in one pass
        inc = (np.einsum("tij,tij->t", V[1:], Q) + np.einsum("ti,tij,tj->t", a, V[1:], a)
               - 2 * np.einsum("ti,ti->t", v[1:], a) - np.einsum("ti,tij,tj->t", k, S_all, k))
        c = np.concatenate([np.cumsum(inc[::-1])[::-1], [0.0]])
    bad = ~(np.isfinite(V).all(axis=(1, 2)) & np.isfinite(v).all(axis=1) & np.isfinite(c))
    bad[:T] |= ~(np.isfinite(K).all(axis=(1, 2)) & np.isfinite(k).all(axis=1))
    if bad.any():
        raise stage_failure(problem, V, int(np.nonzero(bad)[0][-1]), "numpy")
    return RiccatiResult(V, v, c, K, k)


def riccati_reference(problem: LQProblem) -> RiccatiResult:
    """The straightforward transcription of eqs. (24)-(27) with inverses (benchmark baseline, tests)."""
    T, n, m = problem.T, problem.n, problem.m
    V, v, c = np.empty((T + 1, n, n)), np.empty((T + 1, n)), np.empty(T + 1)
    K, k = np.empty((T, m, n)), np.empty((T, m))
    V[T], v[T], c[T] = problem.R[T], problem.r[T], 0.0
    for t in range(T - 1, -1, -1):
        A, a, B, H = problem.A[t], problem.a[t], problem.B[t], problem.H[t]
        Vn, vn = V[t + 1], v[t + 1]
        Sinv = np.linalg.inv(H + B.T @ Vn @ B)
        K[t] = Sinv @ B.T @ Vn @ A
        k[t] = Sinv @ B.T @ (vn - Vn @ a)
        V[t] = problem.R[t] + A.T @ Vn @ A - A.T @ Vn @ B @ K[t]
        v[t] = problem.r[t] + A.T @ (vn - Vn @ a) - A.T @ Vn @ B @ Sinv @ B.T @ (vn - Vn @ a)
        w = Vn @ a - vn
        c[t] = (c[t + 1] + np.trace(Vn @ problem.Q[t]) + a @ Vn @ a - 2 * vn @ a
                - w @ B @ Sinv @ B.T @ w)
    return RiccatiResult(V, v, c, K, k)


def rollout(problem: LQProblem, x0: ArrayLike, policy: RiccatiResult | None = None,
            rng: np.random.Generator | None = None, *, backend: str = "auto") -> Rollout:
    r"""Simulate the closed loop ``u_t = -K_t x_t + k_t``; noise is drawn from ``Q_t`` when ``rng`` is given.

    Parameters
    ----------
    problem : LQProblem
    x0 : array_like (n,)
    policy : RiccatiResult, optional
        The policy to apply; :func:`riccati` of ``problem`` if omitted.
    rng : numpy.random.Generator, optional
        Draws the process noise :math:`\xi_t \sim \mathcal N(0, Q_t)`; noise-free if omitted.
    backend : {"auto", "compiled", "numpy"}
        As for :func:`riccati` (also for the policy when ``policy`` is omitted); the
        noise, if any, is drawn in numpy either way.

    Raises
    ------
    DimensionError
        If ``x0`` does not have ``n`` entries, or ``policy`` has the shapes of another problem.
    InputError
        If ``problem``, ``policy`` or ``rng`` has the wrong type.
    SolverFailed
        If the state overflows (an unstable closed loop); the message names the step.
    SolverNotAvailable
        For ``backend="compiled"`` when the kernel cannot be built or loaded.
    """
    if not isinstance(problem, LQProblem):
        raise InputError(f"rollout() takes an LQProblem; got {type(problem).__name__}")
    _check_backend(backend)
    x0 = as_vector(x0, "x0", problem.n)
    if rng is not None:
        rng = as_generator(rng)
    if policy is not None and not isinstance(policy, RiccatiResult):
        raise InputError(f"`policy` must be a RiccatiResult; got {type(policy).__name__}")
    pol = riccati(problem, backend=backend) if policy is None else policy
    T, n, m = problem.T, problem.n, problem.m
    if pol.K.shape != (T, m, n) or pol.k.shape != (T, m):
        raise DimensionError(f"`policy` must have K of shape {(T, m, n)} and k of shape {(T, m)} for this problem; "
                             f"got {pol.K.shape} and {pol.k.shape}")
    drift = problem.a
    if rng is not None:
        w, U = np.linalg.eigh(problem.Q)  # Q_t = U diag(w) U', PSD by validation
        z = rng.standard_normal((T, n))
        drift = drift + np.einsum("tij,tj->ti", U, np.sqrt(np.maximum(w, 0.0)) * z)
    if backend == "compiled":
        return rollout_compiled(problem, x0, pol, drift)
    if backend == "auto":
        lib = cached_kernel(n, m)
        if lib is not None:
            return rollout_compiled(problem, x0, pol, drift, lib)
    # closed loop x_{t+1} = (A - B K) x + (a + B k) (+ noise), matrices batched before the loop
    Acl = problem.A - problem.B @ pol.K
    acl = drift + np.einsum("tij,tj->ti", problem.B, pol.k)
    x = np.empty((T + 1, n))
    x[0] = x0
    dot = np.dot
    with np.errstate(over="ignore", invalid="ignore"):
        for t in range(T):
            x[t + 1] = dot(Acl[t], x[t]) + acl[t]
        u = pol.k - np.einsum("tij,tj->ti", pol.K, x[:-1])
        cost = (np.einsum("ti,tij,tj->", x, problem.R, x) - 2 * np.einsum("ti,ti->", problem.r, x)
                + np.einsum("ti,tij,tj->", u, problem.H, u))
    check_rollout(x, float(cost), "numpy")
    return Rollout(x, u, float(cost))

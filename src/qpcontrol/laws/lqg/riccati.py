r"""Finite-horizon, time-varying LQG with affine drift: the Riccati recursion (seed eqs. 17-27).

Conventions (seed section 2.1, horizon made explicit):

* states :math:`x_0 \dots x_T`, controls :math:`u_0 \dots u_{T-1}`;
* dynamics :math:`x_{t+1} = A_t x_t + a_t + B_t u_t + \xi_t`, :math:`\xi_t \sim \mathcal N(0, Q_t)`, :math:`t < T`;
* cost :math:`c_t = x_t^\top R_t x_t - 2 r_t^\top x_t + u_t^\top H_t u_t` for :math:`t < T`,
  terminal cost :math:`c_T = x_T^\top R_T x_T - 2 r_T^\top x_T`;
* value :math:`J_t(x) = x^\top V_t x - 2 v_t^\top x + c_t` (expected cost-to-go under the optimal policy).

The backward recursion, derived by minimising (22) over ``u`` with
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
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_sequence, as_symmetric, as_vector, min_eigenvalue
from ..exceptions import DimensionError, InputError, NonConvexError
from ..tolerances import PSD_RTOL

__all__ = ["LQProblem", "RiccatiResult", "riccati", "rollout", "Rollout", "riccati_reference"]

F64 = NDArray[np.float64]


def _horizon(T: int | None, **seqs: Any) -> int:
    lengths = {}
    for name, (value, offset, ndim) in seqs.items():
        if isinstance(value, (list, tuple)):
            lengths[name] = len(value) - offset
        else:
            arr = np.asarray(value)
            if arr.ndim == ndim + 1:
                lengths[name] = arr.shape[0] - offset
    if T is not None:
        if T < 1:
            raise InputError(f"`T` must be a positive horizon; got {T}")
        for name, L in lengths.items():
            if L != T:
                raise DimensionError(f"`{name}` implies horizon {L} but `T` is {T}")
        return int(T)
    if not lengths:
        raise InputError("all data are constant over time: give the horizon `T`")
    vals = set(lengths.values())
    if len(vals) != 1:
        raise DimensionError(f"the time-varying arguments imply different horizons: {lengths}")
    return vals.pop()


@dataclass(frozen=True)
class LQProblem:
    r"""Time-varying LQG data (seed eqs. 17-18), validated and broadcast over time.

    Parameters
    ----------
    A : array_like (n, n) or sequence of T
    a : array_like (n,) or sequence of T
    B : array_like (n, m) or sequence of T
    R : array_like (n, n) or sequence of T + 1 (``R[T]`` is the terminal cost), symmetric PSD
    r : array_like (n,) or sequence of T + 1
    H : array_like (m, m) or sequence of T, symmetric positive definite
    Q : array_like (n, n) or sequence of T, optional
        Process-noise covariances (PSD); zero if omitted.
    T : int, optional
        Horizon; required when every argument is constant.

    Raises
    ------
    DimensionError
        On inconsistent shapes or horizons (naming the argument and time index).
    NonConvexError
        If some ``H_t`` is not positive definite or ``R_t``/``Q_t`` not PSD.
    """

    A: Any
    a: Any
    B: Any
    R: Any
    r: Any
    H: Any
    Q: Any = None
    T: Any = None  # the horizon; an int after validation

    def __post_init__(self) -> None:
        T = _horizon(self.T, A=(self.A, 0, 2), a=(self.a, 0, 1), B=(self.B, 0, 2), R=(self.R, 1, 2),
                     r=(self.r, 1, 1), H=(self.H, 0, 2), **({} if self.Q is None else {"Q": (self.Q, 0, 2)}))
        A = np.array(as_sequence(self.A, "A", T, 2))
        if A.ndim != 3 or A.shape[1] != A.shape[2]:
            raise DimensionError(f"`A` must hold square (n, n) matrices; got shape {A.shape[1:]}")
        n = A.shape[1]
        B = np.array(as_sequence(self.B, "B", T, 2))
        if B.ndim != 3 or B.shape[1] != n:
            raise DimensionError(f"`B` must hold ({n}, m) matrices; got shape {B.shape[1:]}")
        m = B.shape[2]
        a = np.array([as_vector(v, f"a[{t}]", n) for t, v in enumerate(as_sequence(self.a, "a", T, 1))])
        r = np.array([as_vector(v, f"r[{t}]", n) for t, v in enumerate(as_sequence(self.r, "r", T + 1, 1))])
        R = np.array([as_symmetric(v, f"R[{t}]", n, definite="psd") for t, v in enumerate(as_sequence(self.R, "R", T + 1, 2))])
        H = np.array([as_symmetric(v, f"H[{t}]", m, definite="pd") for t, v in enumerate(as_sequence(self.H, "H", T, 2))])
        if self.Q is None:
            Q = np.zeros((T, n, n))
        else:
            Q = np.array([as_symmetric(v, f"Q[{t}]", n, definite="psd") for t, v in enumerate(as_sequence(self.Q, "Q", T, 2))])
        for name, arr in (("A", A), ("B", B), ("a", a), ("r", r), ("R", R), ("H", H), ("Q", Q)):
            if not np.all(np.isfinite(arr)):
                raise InputError(f"`{name}` contains NaN or Inf")
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "T", T)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[1]

    @property
    def m(self) -> int:
        """Control dimension."""
        return self.B.shape[2]

    def with_noise(self, Q: ArrayLike | Sequence[ArrayLike]) -> LQProblem:
        """The same problem with process-noise covariance(s) ``Q``."""
        return LQProblem(self.A, self.a, self.B, self.R, self.r, self.H, Q, self.T)

    def stage_cost(self, t: int, x: ArrayLike, u: ArrayLike | None = None) -> float:
        """:math:`c_t(x, u)` of eq. (18) (``u`` ignored at ``t = T``)."""
        x = np.asarray(x, dtype=np.float64)
        c = float(x @ self.R[t] @ x - 2 * self.r[t] @ x)
        if t < self.T:
            u = np.asarray(u, dtype=np.float64)
            c += float(u @ self.H[t] @ u)
        return c


@dataclass(frozen=True)
class RiccatiResult:
    """Value function and optimal policy of an :class:`LQProblem` (module docstring).

    Attributes
    ----------
    V : ndarray (T+1, n, n)
    v : ndarray (T+1, n)
    c : ndarray (T+1,)
        Constant of the value, noise terms included.
    K : ndarray (T, m, n)
    k : ndarray (T, m)
        Policy ``u_t*(x) = -K[t] @ x + k[t]`` (eq. 24).
    """

    V: F64
    v: F64
    c: F64
    K: F64
    k: F64

    def value(self, t: int, x: ArrayLike) -> float:
        r""":math:`J_t(x) = x^\top V_t x - 2 v_t^\top x + c_t`."""
        x = np.asarray(x, dtype=np.float64)
        return float(x @ self.V[t] @ x - 2 * self.v[t] @ x + self.c[t])

    def policy(self, t: int, x: ArrayLike) -> F64:
        """:math:`u_t^*(x) = -K_t x + k_t` (eq. 24)."""
        return -self.K[t] @ np.asarray(x, dtype=np.float64) + self.k[t]


def riccati(problem: LQProblem, *, backend: str = "auto") -> RiccatiResult:
    r"""The backward Riccati recursion of the module docstring (eqs. 19-27).

    Parameters
    ----------
    problem : LQProblem
    backend : {"auto", "compiled", "numpy"}
        ``compiled``: the CasADi-generated C kernel of
        :mod:`qpcontrol.laws.riccati_compiled` (built once per ``(n, m)``);
        ``numpy``: the lean numpy path (one ``numpy.linalg.solve`` of the
        ``(m, m)`` system per step for gain and feed-forward together, fused
        products); ``auto``: compiled where a C compiler is available, numpy otherwise.

    Returns
    -------
    RiccatiResult

    Raises
    ------
    NonConvexError
        If some :math:`S_t = H_t + B_t^\top V_{t+1} B_t` is not positive definite
        (impossible for valid data; reported rather than returning NaN).
    """
    if not isinstance(problem, LQProblem):
        raise InputError(f"riccati() takes an LQProblem; got {type(problem).__name__}")
    if backend not in ("auto", "compiled", "numpy"):
        raise InputError(f"`backend` must be 'auto', 'compiled' or 'numpy'; got {backend!r}")
    if backend != "numpy":
        from ..exceptions import SolverFailed
        from .riccati_compiled import compiled_available, riccati_compiled

        if backend == "compiled" or compiled_available():
            try:
                return riccati_compiled(problem)
            except SolverFailed:
                if backend == "compiled":
                    raise
    return _riccati_numpy(problem)


def _riccati_numpy(problem: LQProblem) -> RiccatiResult:
    """Lean numpy path: few calls per step, constants batched after the loop.

    One product with ``[A B a]``, one with ``B'``, one LAPACK ``dposv`` for gain and feed-forward.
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
    for t in range(T - 1, -1, -1):
        M = dot(Vn, ABa[t])  # [V A | V B | V a]
        M[:, -1] -= vn  # w = V a - v
        G = dot(Bt[t], M)  # [B'VA | B'VB | B'w]
        S = G[:, n:n + m] + H[t]
        _, sol, info = lapack.dposv(S, G[:, cols])
        if info != 0:
            raise NonConvexError(f"H[{t}] + B[{t}]^T V[{t + 1}] B[{t}] is not positive definite")
        Kt = sol[:, :n]
        Vn = R[t] + dot(At[t], M[:, :n] - dot(M[:, n:n + m], Kt))
        vn = r[t] - dot(At[t], M[:, -1]) + dot(Kt.T, G[:, -1])
        V[t], v[t], K[t], k[t], S_all[t] = Vn, vn, Kt, -sol[:, n], S
    V = 0.5 * (V + V.transpose(0, 2, 1))
    # c_t = c_{t+1} + tr(V_{t+1} Q_t) + a'V_{t+1}a - 2 v_{t+1}'a - k'S k, summed backwards in one pass
    inc = (np.einsum("tij,tij->t", V[1:], Q) + np.einsum("ti,tij,tj->t", a, V[1:], a)
           - 2 * np.einsum("ti,ti->t", v[1:], a) - np.einsum("ti,tij,tj->t", k, S_all, k))
    c = np.concatenate([np.cumsum(inc[::-1])[::-1], [0.0]])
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


@dataclass(frozen=True)
class Rollout:
    """A closed-loop trajectory: ``x`` (T+1, n), ``u`` (T, m) and its realised ``cost``."""

    x: F64
    u: F64
    cost: float


def rollout(problem: LQProblem, x0: ArrayLike, policy: RiccatiResult | None = None,
            rng: np.random.Generator | None = None) -> Rollout:
    """Simulate the closed loop ``u_t = -K_t x_t + k_t``; noise is drawn from ``Q_t`` when ``rng`` is given.

    Raises
    ------
    DimensionError
        If ``x0`` does not have ``n`` entries.
    """
    pol = riccati(problem) if policy is None else policy
    x0 = as_vector(x0, "x0", problem.n)
    T = problem.T
    # closed loop x_{t+1} = (A - B K) x + (a + B k) (+ noise), matrices batched before the loop
    Acl = problem.A - problem.B @ pol.K
    acl = problem.a + np.einsum("tij,tj->ti", problem.B, pol.k)
    if rng is not None:
        noise = np.empty((T, problem.n))
        for t in range(T):
            if min_eigenvalue(problem.Q[t]) < -PSD_RTOL:
                raise NonConvexError(f"Q[{t}] is not PSD")
            w, U = np.linalg.eigh(problem.Q[t])
            noise[t] = U @ (np.sqrt(np.maximum(w, 0.0)) * rng.standard_normal(problem.n))
        acl = acl + noise
    x = np.empty((T + 1, problem.n))
    x[0] = x0
    dot = np.dot
    for t in range(T):
        x[t + 1] = dot(Acl[t], x[t]) + acl[t]
    u = pol.k - np.einsum("tij,tj->ti", pol.K, x[:-1])
    cost = (np.einsum("ti,tij,tj->", x, problem.R, x) - 2 * np.einsum("ti,ti->", problem.r, x)
            + np.einsum("ti,tij,tj->", u, problem.H, u))
    return Rollout(x, u, float(cost))

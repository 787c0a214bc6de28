r"""The data of a finite-horizon, time-varying LQG problem with affine drift and its result records (seed eqs. 17-18).

Conventions (seed section 2.1, horizon made explicit):

* states :math:`x_0 \dots x_T`, controls :math:`u_0 \dots u_{T-1}`;
* dynamics :math:`x_{t+1} = A_t x_t + a_t + B_t u_t + \xi_t`, :math:`\xi_t \sim \mathcal N(0, Q_t)`, :math:`t < T`;
* cost :math:`c_t = x_t^\top R_t x_t - 2 r_t^\top x_t + u_t^\top H_t u_t` for :math:`t < T`,
  terminal cost :math:`c_T = x_T^\top R_T x_T - 2 r_T^\top x_T`;
* value :math:`J_t(x) = x^\top V_t x - 2 v_t^\top x + c_t` (expected cost-to-go under the optimal policy).

:class:`RiccatiResult` holds the value function and the policy of eq. (24) that
:func:`qpcontrol.laws.lqg.riccati` computes; :class:`Rollout` a closed-loop trajectory.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import DimensionError, InputError, QPControlError, SolverFailed

from ._checks import StageData, as_count, stage_data, stacked

__all__ = ["LQProblem", "RiccatiResult", "Rollout", "stage_failure", "check_rollout", "as_problem"]

F64 = NDArray[np.float64]


def _horizon(T: Any, data: dict[str, tuple[StageData, int]]) -> int:
    """The horizon: ``T`` if given (an integer >= 1), else the one the time-varying arguments imply."""
    lengths = {name: sd.length - offset for name, (sd, offset) in data.items() if sd.length is not None}
    if T is not None:
        T = as_count(T, "T")
        for name, L in lengths.items():
            if L != T:
                raise DimensionError(f"`{name}` implies horizon {L} but `T` is {T}")
        return T
    if not lengths:
        raise InputError("all data are constant over time: give the horizon `T`")
    if len(set(lengths.values())) != 1:
        raise DimensionError(f"the time-varying arguments imply different horizons: {lengths}")
    T = next(iter(lengths.values()))
    if T < 1:
        raise DimensionError(f"the time-varying arguments imply horizon {T}; it must be >= 1: {lengths}")
    return T


def _state_dimension(data: dict[str, tuple[StageData, int]]) -> int:
    """The state dimension most arguments agree on; the message blames the ones that differ."""
    first = {name: sd.first() for name, (sd, _) in data.items()}
    A0 = first["A"]
    if A0.ndim != 2 or A0.shape[0] != A0.shape[1]:
        raise DimensionError(f"`{data['A'][0].label(0)}` must be a square (n, n) matrix; got shape {A0.shape}")
    votes = {"A": A0.shape[0], "a": first["a"].shape[0], "B": first["B"].shape[0], "R": first["R"].shape[0],
             "r": first["r"].shape[0]}
    if "Q" in first:
        votes["Q"] = first["Q"].shape[0]
    counts: dict[int, int] = {}
    for dim in votes.values():
        counts[dim] = counts.get(dim, 0) + 1
    n = max(counts, key=lambda d: (counts[d], d == votes["A"]))
    wrong = [name for name, dim in votes.items() if dim != n]
    if wrong:
        agree = ", ".join(f"`{name}`" for name, dim in votes.items() if dim == n)
        name = wrong[0]
        shape = {"a": f"({n},)", "r": f"({n},)", "B": f"({n}, m)"}.get(name, f"({n}, {n})")
        raise DimensionError(f"`{data[name][0].label(0)}` must have shape {shape}, the state dimension n = {n} "
                             f"of {agree}; got shape {first[name].shape}")
    return n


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
        On inconsistent shapes or horizons, naming the argument and time index; when the
        arguments disagree on the state dimension, the ones that differ from the majority.
    InputError
        On NaN/Inf, non-numeric or complex data, or a horizon ``T`` that is not an integer >= 1
        (numpy integers are accepted).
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
        data = {"A": (stage_data(self.A, "A", 2), 0), "a": (stage_data(self.a, "a", 1), 0),
                "B": (stage_data(self.B, "B", 2), 0), "R": (stage_data(self.R, "R", 2), 1),
                "r": (stage_data(self.r, "r", 1), 1), "H": (stage_data(self.H, "H", 2), 0)}
        if self.Q is not None:
            data["Q"] = (stage_data(self.Q, "Q", 2), 0)
        T = _horizon(self.T, data)
        n = _state_dimension(data)
        B0 = data["B"][0].first()
        if B0.ndim != 2 or B0.shape[1] < 1:
            raise DimensionError(f"`{data['B'][0].label(0)}` must have shape ({n}, m) with m >= 1; got {B0.shape}")
        m = B0.shape[1]
        out = {
            "A": stacked(data["A"][0], T, (n, n)), "a": stacked(data["a"][0], T, (n,)),
            "B": stacked(data["B"][0], T, (n, m)), "R": stacked(data["R"][0], T + 1, (n, n), "psd"),
            "r": stacked(data["r"][0], T + 1, (n,)), "H": stacked(data["H"][0], T, (m, m), "pd"),
            "Q": np.zeros((T, n, n)) if self.Q is None else stacked(data["Q"][0], T, (n, n), "psd"),
        }
        for name, arr in out.items():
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
        """:math:`c_t(x, u)` of eq. (18) (``u`` ignored at ``t = T``).

        Raises
        ------
        InputError, DimensionError
            If ``t`` is not an integer in ``[0, T]``, or ``x``/``u`` have the wrong size.
        """
        t = as_count(t, "t", minimum=0)
        if t > self.T:
            raise InputError(f"`t` must be in [0, {self.T}]; got {t}")
        xv = as_vector(x, "x", self.n)
        c = float(xv @ self.R[t] @ xv - 2 * self.r[t] @ xv)
        if t < self.T:
            if u is None:
                raise InputError(f"`u` is needed at t = {t} < T = {self.T}")
            uv = as_vector(u, "u", self.m)
            c += float(uv @ self.H[t] @ uv)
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

    def _stage(self, t: Any, last: int, what: str) -> int:
        if isinstance(t, (bool, np.bool_)) or not isinstance(t, (int, np.integer)) or not 0 <= t <= last:
            raise InputError(f"`t` of {what} must be an integer stage 0..{last}; got {t!r}")
        return int(t)

    def value(self, t: int, x: ArrayLike) -> float:
        r""":math:`J_t(x) = x^\top V_t x - 2 v_t^\top x + c_t`, for ``t`` in ``0..T``.

        Raises
        ------
        InputError, DimensionError
            For a stage outside ``0..T`` (no wrap-around) or an ``x`` that is not an ``n``-vector.
        """
        t = self._stage(t, self.V.shape[0] - 1, "value")
        x = as_vector(x, "x", self.V.shape[1])
        return float(x @ self.V[t] @ x - 2 * self.v[t] @ x + self.c[t])

    def policy(self, t: int, x: ArrayLike) -> F64:
        """:math:`u_t^*(x) = -K_t x + k_t` (eq. 24), for ``t`` in ``0..T-1``.

        Raises
        ------
        InputError, DimensionError
            For a stage outside ``0..T-1`` or an ``x`` that is not an ``n``-vector.
        """
        t = self._stage(t, self.K.shape[0] - 1, "policy")
        return -self.K[t] @ as_vector(x, "x", self.K.shape[2]) + self.k[t]


@dataclass(frozen=True)
class Rollout:
    """A closed-loop trajectory: ``x`` (T+1, n), ``u`` (T, m) and its realised ``cost``."""

    x: F64
    u: F64
    cost: float


def stage_failure(problem: LQProblem, V: F64, t: int, backend: str) -> QPControlError:
    r"""The error for a backward pass whose stage ``t`` produced non-finite values from a finite ``V[t+1]``.

    Both are a :class:`~qpcontrol.exceptions.SolverFailed` naming the stage.  :math:`S_t = H_t + B_t^\top
    V_{t+1} B_t` finite but not positive definite is impossible for valid data in exact arithmetic (the
    data were checked: :math:`H_t \succ 0`, :math:`V_{t+1} \succeq 0`), so it is a loss of precision in
    floating point (a huge :math:`V_{t+1}` times a tiny :math:`B_t`), not a non-convex problem; anything
    else is an overflow: the value function grows without bound over the horizon.
    """
    Vn = V[t + 1]
    with np.errstate(all="ignore"):
        S = problem.H[t] + problem.B[t].T @ Vn @ problem.B[t]
    if np.all(np.isfinite(S)) and np.all(np.isfinite(Vn)):
        try:
            np.linalg.cholesky(0.5 * (S + S.T))
        except np.linalg.LinAlgError:
            return SolverFailed(
                f"riccati ({backend} backend): S_t = H[{t}] + B[{t}]^T V[{t + 1}] B[{t}] lost its positive "
                f"definiteness to round-off at stage t = {t} of T = {problem.T} (max |V[{t + 1}]| = "
                f"{float(np.max(np.abs(Vn))):.3g}, max |B[{t}]| = {float(np.max(np.abs(problem.B[t]))):.3g}): the "
                "data are convex, but float64 cannot carry this recursion (rescale the states or inputs)",
                status="solver_error")
    size = float(np.max(np.abs(Vn))) if np.all(np.isfinite(Vn)) else float("inf")
    return SolverFailed(
        f"riccati ({backend} backend): the recursion overflowed at stage t = {t} of T = {problem.T}: "
        f"V[{t}] is not finite (max |V[{t + 1}]| = {size:.3g}); the value function grows without bound "
        "over the horizon (unstable dynamics that the controls cannot counter, or data too large)",
        status="solver_error")


def check_rollout(x: F64, cost: float, backend: str) -> None:
    """Raise :class:`~qpcontrol.exceptions.SolverFailed` naming the first step whose state is not finite."""
    bad = ~np.isfinite(x).all(axis=1)
    if bad.any() or not np.isfinite(cost):
        t = int(np.argmax(bad)) if bad.any() else x.shape[0] - 1
        raise SolverFailed(f"rollout ({backend} backend): the state overflowed at step t = {t} of T = {x.shape[0] - 1} "
                           "(x[t] or the cost is not finite): the closed loop is unstable over this horizon",
                           status="solver_error")


def as_problem(problem: Any, caller: str) -> LQProblem:
    """``problem`` if it is an :class:`LQProblem`, else :class:`~qpcontrol.exceptions.InputError` naming ``caller``."""
    if not isinstance(problem, LQProblem):
        raise InputError(f"{caller}() takes an LQProblem; got {type(problem).__name__}")
    return problem

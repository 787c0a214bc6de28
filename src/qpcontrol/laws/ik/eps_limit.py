r"""The limit :math:`\varepsilon \to 0` of the regularised multi-task law, eqs. (88)–(89), and prioritised IK (93)–(94).

The regularised law with task covariances :math:`C_i = \varepsilon^{p_i} I_{d_i}`
and the metric scaled as :math:`W_\varepsilon = \varepsilon^{p_W} W` is

.. math::
    \dot q_\varepsilon = \operatorname*{argmin}_{\dot q}
    \sum_{i=1}^m \varepsilon^{-p_i}\|J_i\dot q - \dot y_i\|^2 + \varepsilon^{p_W}\|\dot q - h\|_W ,

which is (89) (with :math:`J_i` in place of the printed :math:`J`) up to a
constant.  As :math:`\varepsilon \to 0` a sum of quadratics with weights of
distinct orders tends to the lexicographic minimiser, heaviest first.  So
:math:`\dot q_\varepsilon` tends to the prioritised solution (93)–(94) with the
:math:`W`-weighted pseudo-inverse **iff the exponents are strictly separated,
the regulariser last**: :math:`p_1 > p_2 > \dots > p_m > -p_W`.

* The notes' schedule :math:`p_i = m - i`, :math:`p_W = 0` violates this: the
  lowest task has :math:`C_m = I`, the same order as the regulariser, and the
  limit is :math:`\operatorname{argmin}_{S_{m-1}} \|J_m\dot q - \dot y_m\|^2 + \|\dot q - h\|_W`
  over the optimal set :math:`S_{m-1}` of the first :math:`m-1` tasks — a
  *damped* last task, not (93)–(94) (for :math:`m = 1` no limit is taken at all).
  It gives (93)–(94) only in special cases, e.g. when the first :math:`m-1`
  tasks already fix :math:`\dot q` (docs/errata.md E22).
* ``schedule="corrected"``: :math:`p_i = m - i + 1`, :math:`p_W = 0` — the same
  as the notes' :math:`C_i` with :math:`W` scaled by :math:`\varepsilon`; any
  :math:`p_W > 0` with the notes' :math:`C_i` works too.

**Order of convergence** (measured in the tests, docs/errata.md E23):
:math:`\|\dot q_\varepsilon - \dot q^*\| = O(\varepsilon^{g})` with :math:`g` the
smallest gap :math:`p_i - p_{i+1}` (:math:`p_{m+1} := -p_W`) between levels that
actually compete.  When the stacked Jacobian has full row rank (no conflict)
only the last gap :math:`p_m + p_W` matters; with conflicting or over-determined
stacks the gaps between the conflicting levels count as well.  For the
corrected schedule :math:`g = 1`.

**Numerics.** The normal equations :math:`\sum_i J_i^\top C_i^{-1}J_i + W` have
condition :math:`\sim\varepsilon^{-p_1}` and lose all digits near
:math:`\varepsilon \approx u^{1/p_1}` (:math:`u` = unit round-off).  Two
least-squares forms are provided (``method=``):

* ``"stacked"``: the scaled, stacked problem

  .. math::
      \begin{pmatrix} \varepsilon^{(t-p_1)/2} J_1 \\ \vdots \\ \varepsilon^{(t-p_m)/2} J_m \\
      \varepsilon^{(t+p_W)/2} L^\top \end{pmatrix} \dot q \approx
      \begin{pmatrix} \varepsilon^{(t-p_1)/2} \dot y_1 \\ \vdots \\ \varepsilon^{(t-p_m)/2} \dot y_m \\
      \varepsilon^{(t+p_W)/2} L^\top h \end{pmatrix}, \qquad W = LL^\top,\ t = \max(p_1, -p_W),

  (all weights :math:`\le 1`, nothing overflows), rows by decreasing weight,
  Householder QR with column pivoting: row-wise backward stable for stiff
  weighted least squares (Powell & Reid; Cox & Higham), and exact to round-off
  against rational arithmetic down to :math:`\varepsilon = 10^{-30}` — unless a
  task is *exactly* dependent on higher ones (an exact conflict).  Then the
  problem is ill-conditioned for unstructured perturbations: a row-wise relative
  perturbation of size :math:`u` moves :math:`\dot q_\varepsilon` by
  :math:`\approx u\,\varepsilon^{-p_k}` (:math:`k` the conflicting level), and
  the stacked form is lost below :math:`\varepsilon \approx u^{1/(p_k+1)}`.
* ``"structured"`` (default): the same problem in the coordinates of the task
  hierarchy (the orthonormal bases of :func:`prioritized_ik`, with the same
  rank cut ``rcond``), where an exact dependency is a block of exact zeros;
  the blocks are eliminated last to first by column-pivoted Householder QR of
  only the rows that touch them, so round-off never fills those zeros in.
  Exact to round-off in every tested case, exact conflicts included, down to
  :math:`\varepsilon = 10^{-30}` (docs/errata.md E24).  The rank cut treats a
  dependency below ``rcond`` (relative to the task's scale) as exact, the same
  decision the limit (93) makes.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_array, as_scalar, as_vector
from ...exceptions import DimensionError, InputError
from ...tolerances import EXACT
from .prioritized import prioritized_ik, validate_task_stack

__all__ = ["EpsLimitResult", "eps_limit", "eps_regularized_ik", "eps_schedule"]

F64 = NDArray[np.float64]

#: the schedules by name: (task exponents p_i for i = 1..m, metric exponent p_W)
SCHEDULES = ("notes", "corrected")
#: the smallest normal float: a smaller (subnormal) eps or row weight has lost its precision
_TINY = float(np.finfo(np.float64).tiny)


def eps_schedule(schedule: str | Sequence[float], m: int) -> tuple[F64, float]:
    r"""Exponents ``(p, p_W)`` of :math:`C_i = \varepsilon^{p_i} I` and :math:`W_\varepsilon = \varepsilon^{p_W} W`.

    Parameters
    ----------
    schedule : {"notes", "corrected"} or sequence of float
        ``"notes"``: :math:`p_i = m - i`, :math:`p_W = 0` (as printed after eq. 94);
        ``"corrected"``: :math:`p_i = m - i + 1`, :math:`p_W = 0`;
        or ``m`` exponents :math:`p_i` (then :math:`p_W = 0`), or ``m + 1``
        exponents, the last being :math:`p_W`.
    m : int
        Number of tasks.

    Raises
    ------
    InputError
        Unknown schedule name or non-finite exponents.
    DimensionError
        A sequence of neither ``m`` nor ``m + 1`` exponents.
    InputError
        ``m`` not an integer >= 1.
    """
    if isinstance(m, (bool, np.bool_)) or not isinstance(m, numbers.Integral) or int(m) < 1:
        raise InputError(f"`m` (the number of tasks) must be an integer >= 1; got {m!r}")
    m = int(m)
    i = np.arange(1, m + 1, dtype=np.float64)
    if isinstance(schedule, str):
        if schedule == "notes":
            return m - i, 0.0
        if schedule == "corrected":
            return m - i + 1.0, 0.0
        raise InputError(f"`schedule` must be one of {SCHEDULES} or a sequence of exponents; got {schedule!r}")
    p = as_vector(schedule, "schedule")
    if p.size == m:
        return p, 0.0
    if p.size == m + 1:
        return p[:m], float(p[m])
    raise DimensionError(f"`schedule` must have {m} task exponents (or {m + 1} with the metric's); got {p.size}")


def _weights(p: F64, pW: float, eps: float) -> tuple[F64, float]:
    """Row weights ``eps^((top - p_i)/2)`` and the metric's, all <= 1 (nothing overflows)."""
    top = max(float(p.max()), -pW)
    w = eps ** ((top - p) / 2.0)
    wW = eps ** ((top + pW) / 2.0)
    if not (np.all(np.isfinite(w)) and np.all(w >= _TINY) and np.isfinite(wW) and wW >= _TINY):
        raise InputError(f"`eps` = {eps:.3g} is too small for the schedule: a row weight underflows "
                         f"(below {_TINY:.3g}, where a float loses its precision)")
    return w, float(wW)


def _stacked_solve(mats: list[F64], tgts: list[F64], W: F64, h: F64, eps: float, p: F64, pW: float) -> F64:
    """Scaled stacked least squares by column-pivoted Householder QR, rows by decreasing weight."""
    w, wW = _weights(p, pW, eps)
    L = np.linalg.cholesky(W)
    blocks = sorted([(float(p_i), w_i * J, w_i * y) for p_i, w_i, J, y in zip(p, w, mats, tgts)]
                    + [(-pW, wW * L.T, wW * (L.T @ h))], key=lambda b: -b[0])  # stable sort: ties keep priority
    A, b = np.vstack([B[1] for B in blocks]), np.concatenate([B[2] for B in blocks])
    Q, R, perm = sla.qr(A, mode="economic", pivoting=True)
    x = np.empty(A.shape[1])
    x[perm] = sla.solve_triangular(R, Q.T @ b)
    return x


def _structured_solve(mats: list[F64], tgts: list[F64], W: F64, h: F64, eps: float, p: F64, pW: float,
                      rcond: float) -> F64:
    """The same least squares in the coordinates of the task hierarchy, eliminated block by block.

    Coordinates ``c = Q' L' q`` with ``Q = [Y_1 ... Y_m Z_m]`` orthogonal, ``Y_i`` the directions task
    ``i`` sees in the null space of the tasks above (SVD, rank cut ``rcond`` as in prioritized_ik) and
    the rows of task ``i`` rotated by its left singular vectors.  Then task ``i``'s rows are exactly zero
    on blocks ``> i`` and its conflicting rows also on block ``i``: the structure of an exact
    dependency is stored as exact zeros.  Blocks are eliminated last to first, each by a column-pivoted
    Householder QR of only the rows that touch it (sorted by size), so the zeros are never filled in by
    round-off; back substitution first to last.
    """
    n = W.shape[0]
    L = np.linalg.cholesky(W)
    T = np.linalg.inv(L).T  # q = T z
    w, wW = _weights(p, pW, eps)
    Z = np.eye(n)
    seen, rotated = [], []
    for J, y in zip(mats, tgts):
        A = J @ T
        scale = float(np.linalg.norm(A, 2))
        if Z.shape[1]:
            U, s, Vt = np.linalg.svd(A @ Z, full_matrices=True)
        else:
            U, s, Vt = np.eye(A.shape[0]), np.zeros(0), np.zeros((0, 0))
        k = int(np.sum(s > rcond * scale)) if scale > 0 else 0
        seen.append(Z @ Vt[:k].T)
        Z = Z @ Vt[k:].T
        rotated.append((U, k, s[:k], A, y))
    Q = np.hstack(seen + [Z])  # (n, n)
    starts = np.concatenate([[0], np.cumsum([Y.shape[1] for Y in seen + [Z]])]).astype(int)
    m = len(mats)
    rows: list[tuple[F64, F64, int]] = []  # (coefficients on c, rhs, last block with nonzeros)
    for i, (U, k, s, A, y) in enumerate(rotated):
        M, b = U.T @ A @ Q, U.T @ y
        M[:, starts[i + 1]:] = 0.0  # round-off: Y_j, j > i, lie in the null space of task i
        M[:, starts[i]:starts[i + 1]] = 0.0
        M[np.arange(k), starts[i] + np.arange(k)] = s  # seen rows: exactly U_k' A Y_i = diag(s)
        rows += [(w[i] * M[:k], w[i] * b[:k], i), (w[i] * M[k:], w[i] * b[k:], i - 1)]
    ch = Q.T @ (L.T @ h)
    for j in range(m + 1):
        R = np.zeros((starts[j + 1] - starts[j], n))
        R[:, starts[j]:starts[j + 1]] = wW * np.eye(starts[j + 1] - starts[j])
        rows.append((R, wW * ch[starts[j]:starts[j + 1]], j))
    rows = [r for r in rows if r[0].shape[0] and r[2] >= 0]  # conflicting rows of task 1 are constant
    back: dict[int, tuple[F64, F64, F64, F64]] = {}
    for j in range(m, -1, -1):
        lo, hi = starts[j], starts[j + 1]
        active = [r for r in rows if r[2] == j]
        rows = [r for r in rows if r[2] != j]
        if hi == lo:
            rows += [(M, b, j - 1) for M, b, _ in active]
            continue
        M = np.vstack([r[0] for r in active])
        b = np.concatenate([r[1] for r in active])
        order = np.argsort(-np.abs(M).max(axis=1), kind="stable")
        M, b = M[order], b[order]
        Qj, Rj, perm = sla.qr(M[:, lo:hi], pivoting=True)
        M, b = Qj.T @ M, Qj.T @ b
        k = hi - lo
        back[j] = (Rj[:k], perm, M[:k, :lo], b[:k])
        if M.shape[0] > k and j > 0:
            rows.append((M[k:], b[k:], j - 1))  # zero on block j (and above) by construction
    c = np.zeros(n)
    for j in range(m + 1):
        if j in back:
            Rj, perm, F, f = back[j]
            c[starts[j] + perm] = sla.solve_triangular(Rj, f - F @ c[: starts[j]])
    return T @ (Q @ c)


METHODS = ("structured", "stacked")


def _solve(method: str, mats: list[F64], tgts: list[F64], W: F64, h: F64, eps: float, p: F64, pW: float,
           rcond: float) -> F64:
    if method == "structured":
        return _structured_solve(mats, tgts, W, h, eps, p, pW, rcond)
    return _stacked_solve(mats, tgts, W, h, eps, p, pW)


def _options(method: str, rcond: float | None) -> float:
    if method not in METHODS:
        raise InputError(f"`method` must be one of {METHODS}; got {method!r}")
    r = EXACT.rtol if rcond is None else as_scalar(rcond, "rcond")
    if not 0.0 <= r < 1.0:
        raise InputError(f"`rcond` must lie in [0, 1); got {r!r}")
    return r


def _eps_values(eps: ArrayLike) -> F64:
    e = np.atleast_1d(as_array(eps, "eps"))  # real numeric only: eps="small" is an InputError naming `eps`
    if e.ndim != 1:
        raise DimensionError(f"`eps` must be a scalar or a vector; got shape {np.shape(eps)}")
    if e.size == 0:
        raise InputError("`eps` must contain at least one value; got none")
    bad = np.flatnonzero(~((e > 0) & (e < 1)))
    if bad.size:
        raise InputError(f"`eps` must lie in (0, 1); got eps[{int(bad[0])}] = {float(e[bad[0]])!r}")
    sub = np.flatnonzero(e < _TINY)
    if sub.size:
        raise InputError(f"`eps` must be a normal float (>= {_TINY:.3g}); got the subnormal eps[{int(sub[0])}] = "
                         f"{float(e[sub[0]])!r}, which has lost its precision")
    if e.size > 1 and not np.all(np.diff(e) < 0):
        i = int(np.flatnonzero(np.diff(e) >= 0)[0])
        raise InputError(f"`eps` must be strictly decreasing (a sequence tending to 0); got eps[{i}] = {float(e[i])!r} "
                         f"<= eps[{i + 1}] = {float(e[i + 1])!r}")
    return e


def eps_regularized_ik(
    Js: Sequence[ArrayLike],
    ydots: Sequence[ArrayLike],
    eps: float,
    W: ArrayLike | None = None,
    h: ArrayLike | None = None,
    *,
    schedule: str | Sequence[float] = "corrected",
    method: str = "structured",
    rcond: float | None = None,
) -> F64:
    r"""The regularised multi-task law (88)–(89) with :math:`C_i = \varepsilon^{p_i} I`, :math:`W_\varepsilon = \varepsilon^{p_W}W`.

    Solved in the scaled stacked least-squares form (module docstring), never
    through the normal equations.

    Parameters
    ----------
    Js, ydots, W, h
        As in :func:`~qpcontrol.laws.ik.prioritized.prioritized_ik`.
    eps : float
        :math:`\varepsilon \in (0, 1)`.
    schedule : str or sequence of float
        See :func:`eps_schedule` (default ``"corrected"``).
    method : {"structured", "stacked"}
        The solution method (module docstring); ``"stacked"`` is kept for comparison.
    rcond : float, optional
        Rank cut of the structured method's task hierarchy (default ``EXACT.rtol``).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    InputError, DimensionError, NonConvexError
        On bad tasks, ``W`` or ``h`` (as :func:`prioritized_ik`), ``eps`` outside
        (0, 1), a bad schedule, or an ``eps`` so small that a row weight underflows.

    Notes
    -----
    Implements eq. (89) of the seed notes (with :math:`J_i` for the printed
    :math:`J`) for the schedule discussed after eq. (94); see docs/errata.md E22–E24.
    """
    mats, tgts, Wm, hv = validate_task_stack(Js, ydots, W, h)
    if np.ndim(eps) != 0:
        raise DimensionError(f"`eps` must be a scalar; got shape {np.shape(eps)}")
    e = float(_eps_values([eps])[0])
    p, pW = eps_schedule(schedule, len(mats))
    return _solve(method, mats, tgts, Wm, hv, e, p, pW, _options(method, rcond))


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class EpsLimitResult:
    r"""The result of :func:`eps_limit`.

    Attributes
    ----------
    eps : ndarray, shape (k,)
        The decreasing values of :math:`\varepsilon`.
    solutions : ndarray, shape (k, n)
        :math:`\dot q_\varepsilon` for each value.
    limit : ndarray, shape (n,)
        The prioritised solution (93)–(94) (:func:`prioritized_ik`, same ``W``, ``h``).
    distances : ndarray, shape (k,)
        :math:`\|\dot q_\varepsilon - \dot q^*\|_2`.
    order : float
        Slope of :math:`\log` distance against :math:`\log\varepsilon`
        (least-squares line through the points with a positive distance;
        NaN if fewer than two).  About 0 means no convergence.
    exponents : ndarray, shape (m,)
        The :math:`p_i` used.
    metric_exponent : float
        The :math:`p_W` used.
    """

    eps: F64
    solutions: F64
    limit: F64
    distances: F64
    order: float
    exponents: F64
    metric_exponent: float

    @property
    def relative_distances(self) -> F64:
        r""":math:`\|\dot q_\varepsilon - \dot q^*\| / \max(1, \|\dot q^*\|)`."""
        return self.distances / max(1.0, float(np.linalg.norm(self.limit)))


def eps_limit(
    Js: Sequence[ArrayLike],
    ydots: Sequence[ArrayLike],
    W: ArrayLike | None = None,
    h: ArrayLike | None = None,
    eps: ArrayLike = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6),
    schedule: str | Sequence[float] = "corrected",
    *,
    method: str = "structured",
    rcond: float | None = None,
) -> EpsLimitResult:
    r"""Follow the regularised law (89) with :math:`C_i = \varepsilon^{p_i} I` along :math:`\varepsilon \to 0`.

    Returns :math:`\dot q_\varepsilon` per :math:`\varepsilon`, the distance to
    :func:`prioritized_ik` and the fitted order of convergence.  Whether and
    how fast it converges depends on the schedule (module docstring): the notes'
    :math:`p_i = m - i` does not converge to (93)–(94) in general,
    ``"corrected"`` (:math:`p_i = m - i + 1`) does, at order 1.

    Parameters
    ----------
    Js, ydots, W, h
        As in :func:`~qpcontrol.laws.ik.prioritized.prioritized_ik`.
    eps : array_like
        Strictly decreasing values in (0, 1) (default 1e-2 ... 1e-6; with
        ``method="stacked"`` and exactly conflicting tasks stay above
        :math:`u^{1/(p_k+1)}`, module docstring).
    schedule : str or sequence of float
        See :func:`eps_schedule`.
    method : {"structured", "stacked"}
        See :func:`eps_regularized_ik`.
    rcond : float, optional
        Rank tolerance of the prioritised limit (:func:`prioritized_ik`) and of the structured method.

    Returns
    -------
    EpsLimitResult

    Raises
    ------
    InputError
        ``eps`` empty, outside (0, 1) or not strictly decreasing; bad tasks or schedule.
    DimensionError, NonConvexError
        As :func:`prioritized_ik` and :func:`eps_schedule`.

    Notes
    -----
    Tests the claim after eq. (94) of the seed notes; see docs/errata.md E22–E24.
    """
    mats, tgts, Wm, hv = validate_task_stack(Js, ydots, W, h)
    e = _eps_values(eps)
    p, pW = eps_schedule(schedule, len(mats))
    r = _options(method, rcond)
    limit = prioritized_ik(mats, tgts, Wm, hv, rcond=r).dq
    sols = np.array([_solve(method, mats, tgts, Wm, hv, float(x), p, pW, r) for x in e])
    dist = np.linalg.norm(sols - limit, axis=1)
    ok = dist > 0
    order = float(np.polyfit(np.log(e[ok]), np.log(dist[ok]), 1)[0]) if np.count_nonzero(ok) >= 2 else float("nan")
    return EpsLimitResult(eps=e, solutions=sols, limit=limit, distances=dist, order=order, exponents=p,
                          metric_exponent=pW)

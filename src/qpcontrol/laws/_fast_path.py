r"""Fast path of the soft-constraint closed forms (eqs. 69, 84, 89 of the seed notes).

A control loop calls :func:`~qpcontrol.multitask_ik` with new Jacobians and task velocities at
every step but the same covariances :math:`C_i` and metric :math:`W`.  Validating those weights
(symmetry, a Cholesky factorisation for positive definiteness, copies) cost most of a call; the
arithmetic of the step is one :math:`(n, n)` Cholesky solve.  This module keeps the guarantees
of the full path while skipping the repeated work:

* **Content-keyed memo.**  The validated weights and their factors are kept in a small LRU memo
  keyed by the weights' *content* (shape and bytes of float64 arrays), never their identity: a
  weight mutated in place has other bytes, misses the memo and is validated again.  Entries are
  built only after the full validation (:func:`~qpcontrol.laws._loss_kernels.check_weight`)
  succeeded, hold only copies (read-only), and the memo is bounded (:data:`MEMO_SIZE` entries,
  problems up to :data:`MAX_SIZE` joints and task rows; larger ones always take the full path).
* **Optimistic checks, full validation as the fallback.**  The fast path accepts only plain
  float64 ``ndarray`` inputs of exactly the expected shapes, checks the finiteness of the
  per-call data before any arithmetic (so bad data raises no floating-point warning), the
  absence of overflow in the normal equations (in form (74): the finiteness of the answer)
  and the solve's ``info``.  Whenever anything is off it returns ``None`` and
  the caller runs its full path, which raises the same typed error, naming the same argument,
  as it always did (or computes the answer the slow way, e.g. after an overflow).  The fast path
  never raises and never writes to its inputs.

The arithmetic, with :math:`C_i = L_i L_i^\top`, :math:`W = L_W L_W^\top` (memoised
:math:`L_i^{-1}` and :math:`L_W^\top`): the stack (90) of the tasks and of the metric,

.. math::
    M = \begin{pmatrix} J & \dot y \\ I_n & h \end{pmatrix},\qquad
    \tilde M = \operatorname{blockdiag}(L_1^{-1}, \dots, L_m^{-1}, L_W^\top)\, M,\qquad
    G = \tilde M^\top \tilde M,

whose leading blocks are :math:`\sum_i J_i^\top C_i^{-1} J_i + W` and
:math:`\sum_i J_i^\top C_i^{-1}\dot y_i + Wh` (the loss (88) is
:math:`\|\tilde M (\dot q; -1)\|^2` up to a constant); then (89) is one LAPACK ``dposv``.
The same normal equations as the full path's sum form, formed in two matrix products.

Fewer task rows than joints (:math:`d = \sum d_i < n`) take the stacked form (74) instead, as
the full path's ``auto`` does: with :math:`W = L L^\top` (memoised :math:`U = L^{-\top}`,
:math:`W^{-1} = U U^\top`), :math:`C = \operatorname{blockdiag}(C_i)` and :math:`B = J U`,
:math:`q = h + U B^\top (B B^\top + C)^{-1}(y - Jh)`, one ``(d, d)`` ``dposv``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Hashable

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from ..exceptions import QPControlError
from ._loss_kernels import check_weight

__all__ = ["MEMO_SIZE", "MAX_SIZE", "ContentMemo", "WhitenedStack", "DualFactors", "multitask_fast", "soft_fast", "clear_memo"]

F64 = NDArray[np.float64]
_F64 = np.dtype(np.float64)
_dposv = lapack.dposv
_dtrtri = lapack.dtrtri
_dpotrf = lapack.dpotrf
_isfinite_ufunc = np.isfinite
_abs = np.abs
_ndarray = np.ndarray


def _allfinite(a: F64) -> bool:
    """No NaN or infinity in ``a`` (never a floating-point warning, unlike a sum of +inf and -inf)."""
    return bool(_isfinite_ufunc(a).all())


#: entries below this magnitude square and sum (over at most MAX_SIZE terms) without overflow
_SAFE = 1e150


def _bounded(a: F64) -> bool:
    """Every entry of ``a`` finite and below :data:`_SAFE` in magnitude (a NaN compares false)."""
    return bool(_abs(a).max() < _SAFE)



#: the number of weight combinations remembered (least recently used evicted first).
MEMO_SIZE = 32
#: the largest ``n`` and ``sum d_i`` the fast path takes: it saves per-call overhead, which only small
#: problems notice, and it bounds the memo's memory (a key holds the weights' bytes).
MAX_SIZE = 64


class ContentMemo:
    """A bounded LRU mapping that answers a repeat of the last key without hashing it.

    A control loop asks for the same key at every step: comparing it with the last one found
    (shapes, then bytes by ``memcmp``) is cheaper than hashing fresh ``bytes`` objects and
    reordering the LRU list.  Safe under concurrent callers without a lock: each step is one
    atomic operation, and an entry evicted by another thread meanwhile is simply a miss (recomputed).
    """

    def __init__(self, size: int = MEMO_SIZE):
        self.size = size
        self._items: OrderedDict[Hashable, Any] = OrderedDict()
        self._last: tuple[Hashable, Any] | None = None

    def get(self, key: Hashable) -> Any:
        """The value stored under ``key`` (marked most recently used), or ``None``."""
        last = self._last
        if last is not None and last[0] == key:
            return last[1]
        value = self._items.get(key)
        if value is not None:
            try:
                self._items.move_to_end(key)
            except KeyError:  # evicted by another thread meanwhile: still a valid value
                pass
            self._last = (key, value)
        return value

    def put(self, key: Hashable, value: Any) -> None:
        """Store ``value`` under ``key``, evicting the least recently used entries beyond ``size``."""
        self._items[key] = value
        self._last = (key, value)
        while len(self._items) > self.size:
            try:
                self._items.popitem(last=False)
            except KeyError:  # emptied by another thread meanwhile
                break

    def clear(self) -> None:
        """Forget every entry."""
        self._last = None
        self._items.clear()

    def __len__(self) -> int:
        return len(self._items)


@dataclass(frozen=True)
class WhitenedStack:
    r"""Validated constant weights of a multi-task law (eq. 88), with the factors the fast path needs.

    Attributes
    ----------
    n : int
        Number of joints (the size of ``W``).
    dims : tuple of int
        Task sizes :math:`d_i` (the sizes of the ``C_i``).
    rows : tuple of slice
        Rows of task ``i`` in the stack (90).
    whiten : ndarray, shape (sum d_i + n, sum d_i + n)
        :math:`\operatorname{blockdiag}(L_1^{-1}, \dots, L_m^{-1}, L_W^\top)`, :math:`C_i = L_i L_i^\top`,
        :math:`W = L_W L_W^\top` (read-only).
    template : ndarray, shape (sum d_i + n, n + 1)
        The stack :math:`M` with zero task rows and :math:`(I_n \;|\; 0)` below (read-only).
    shapes : tuple of tuple
        ``((d_i, n), (d_i,))`` per task: the shapes of ``J_i`` and ``ydot_i``.
    """

    n: int
    dims: tuple[int, ...]
    rows: tuple[slice, ...]
    whiten: F64
    template: F64
    shapes: tuple[tuple[tuple[int, int], tuple[int]], ...]


@dataclass(frozen=True)
class DualFactors:
    r"""Validated weights of the stacked form (74) (:math:`\sum d_i < n`), with the factor of :math:`W^{-1}`.

    Attributes
    ----------
    n : int
        Number of joints (the size of ``W``).
    rows : tuple of slice
        Rows of task ``i`` in the stack (90).
    U : ndarray, shape (n, n)
        :math:`L^{-\top}` for :math:`W = L L^\top`, so :math:`W^{-1} = U U^\top` (read-only).
    C : ndarray, shape (sum d_i, sum d_i)
        :math:`\operatorname{blockdiag}(C_1, \dots, C_m)` of the validated (symmetrised) ``C_i`` (read-only).
    shapes : tuple of tuple
        ``((d_i, n), (d_i,))`` per task: the shapes of ``J_i`` and ``ydot_i``.
    """

    n: int
    rows: tuple[slice, ...]
    U: F64
    C: F64
    shapes: tuple[tuple[tuple[int, int], tuple[int]], ...]


_STACKS = ContentMemo(MEMO_SIZE)


def clear_memo() -> None:
    """Forget every memoised weight (for tests and benchmarks of the cold path)."""
    _STACKS.clear()


def _inverse_factor(C: F64) -> F64 | None:
    r""":math:`L^{-1}` of the Cholesky factor :math:`C = L L^\top` of a validated SPD ``C`` (``None`` on failure)."""
    L, info = _dpotrf(C, lower=1, clean=1)  # the strict upper triangle zeroed
    if info != 0:
        return None
    Linv, info = _dtrtri(L, lower=1)
    if info != 0 or not _allfinite(Linv):
        return None
    return Linv  # lower triangular: dtrtri leaves the zeroed upper triangle alone


def _validated(Cs: list[Any] | tuple[Any, ...], W: Any) -> tuple[list[Any], Any] | None:
    """The weights through the full checks (copies), or ``None`` if any check fails."""
    try:
        return [check_weight(C, f"Cs[{i}]", C.shape[0]) for i, C in enumerate(Cs)], check_weight(W, "W", W.shape[0])
    except QPControlError:
        return None


def _build_stack(Cs: list[Any] | tuple[Any, ...], W: Any) -> WhitenedStack | None:
    """Validate the weights with the full checks and factor them; ``None`` if any check fails."""
    checked = _validated(Cs, W)
    if checked is None:
        return None
    Cv, Wv = checked
    factors = [_inverse_factor(C) for C in Cv]
    Lw, info = _dpotrf(Wv, lower=1, clean=1)
    if info != 0 or any(f is None for f in factors):
        return None
    n = Wv.shape[0]
    dims = tuple(C.shape[0] for C in Cv)
    D = sum(dims)
    rows, shapes = _rows_and_shapes(dims, n)
    whiten = np.zeros((D + n, D + n))
    for r, f in zip(rows, factors):
        whiten[r, r] = f
    whiten[D:, D:] = Lw.T
    template = np.zeros((D + n, n + 1))
    template[D:, :n] = np.eye(n)
    whiten.setflags(write=False)
    template.setflags(write=False)
    return WhitenedStack(n, dims, rows, whiten, template, shapes)


def _weights_key(Cs: list[Any] | tuple[Any, ...], W: Any) -> tuple[tuple[Any, ...], int] | None:
    r"""The content key of the weights (shapes and bytes) and :math:`\sum d_i`, or ``None``.

    ``None`` unless all are non-empty 2-D float64 ndarrays of at most :data:`MAX_SIZE` rows in all
    (an empty task or ``W`` would reach LAPACK with an illegal size: the full path takes it).
    """
    key: list[Any] = []
    rows = 0
    for C in Cs:
        if type(C) is not _ndarray or C.dtype != _F64 or C.ndim != 2 or C.shape[0] == 0:
            return None
        rows += C.shape[0]
        if rows > MAX_SIZE:
            return None
        key.append(C.shape)
        key.append(C.tobytes())
    if type(W) is not _ndarray or W.dtype != _F64 or W.ndim != 2 or not 0 < W.shape[0] <= MAX_SIZE:
        return None
    key.append(W.shape)
    key.append(W.tobytes())
    return tuple(key), rows


def _rows_and_shapes(dims: tuple[int, ...], n: int) -> tuple[tuple[slice, ...], tuple[Any, ...]]:
    ends = np.cumsum(dims)
    rows = tuple(slice(int(e - d), int(e)) for e, d in zip(ends, dims))
    return rows, tuple(((d, n), (d,)) for d in dims)


def _fill(M: F64, rows: tuple[slice, ...], shapes: tuple[Any, ...], n: int, Js: Any, ydots: Any) -> bool:
    """Copy ``[J_i | ydot_i]`` into the rows of ``M``; ``False`` unless each is a float64 ndarray of its shape."""
    for r, (jshape, yshape), J, y in zip(rows, shapes, Js, ydots):
        if (type(J) is not _ndarray or J.dtype != _F64 or J.shape != jshape
                or type(y) is not _ndarray or y.dtype != _F64 or y.shape != yshape):
            return False
        M[r, :n] = J
        M[r, n] = y
    return True


def multitask_fast(Js: Any, ydots: Any, Cs: Any, W: Any, h: Any, *, stacked_when_fewer_rows: bool) -> F64 | None:
    r"""Eq. (89) by the fast path, or ``None`` when the caller must run its full path.

    ``stacked_when_fewer_rows``: where :math:`\sum d_i < n`, compute the stacked form (74) instead, as the
    caller's ``auto`` form does.  Never raises, never writes to its inputs.
    """
    if type(Js) not in (list, tuple) or type(ydots) not in (list, tuple) or type(Cs) not in (list, tuple):
        return None
    m = len(Js)
    if m == 0 or len(ydots) != m or len(Cs) != m:
        return None
    keyed = _weights_key(Cs, W)
    if keyed is None:
        return None
    key, D = keyed
    n = W.shape[0]
    if stacked_when_fewer_rows and D < n:
        return _stacked_fast(key, Js, ydots, Cs, W, h)
    st = _STACKS.get(key)
    if st is None:
        st = _build_stack(Cs, W)
        if st is None:
            return None
        _STACKS.put(key, st)
    M = st.template.copy()
    if not _fill(M, st.rows, st.shapes, n, Js, ydots):
        return None
    if h is not None:
        if type(h) is not _ndarray or h.dtype != _F64 or h.shape != (n,):
            return None
        M[D:, n] = h
    # magnitudes checked before each product that could overflow (no floating-point warning, whatever the
    # BLAS; the full path names an overflow): the whitening factors are finite, so M below _SAFE keeps
    # whiten @ M finite, and Mw below _SAFE keeps G = Mw' Mw finite
    if not _bounded(M):
        return None
    Mw = st.whiten @ M
    if not _bounded(Mw):
        return None
    G = Mw.T @ Mw  # symmetric: (sum J'C^-1 J + W, sum J'C^-1 y + W h; ...), row n the contiguous copy of column n
    _, x, info = _dposv(G[:n, :n], G[n, :n])
    if info != 0:
        return None
    return x


def _build_dual(Cs: list[Any] | tuple[Any, ...], W: Any) -> DualFactors | None:
    """Validate the weights with the full checks and factor ``W``; ``None`` if any check fails."""
    checked = _validated(Cs, W)
    if checked is None:
        return None
    Cv, Wv = checked
    Linv = _inverse_factor(Wv)
    if Linv is None:
        return None
    n = Wv.shape[0]
    dims = tuple(C.shape[0] for C in Cv)
    rows, shapes = _rows_and_shapes(dims, n)
    Cb = np.zeros((sum(dims), sum(dims)))
    for r, C in zip(rows, Cv):
        Cb[r, r] = C
    U = np.ascontiguousarray(Linv.T)
    U.setflags(write=False)
    Cb.setflags(write=False)
    return DualFactors(n, rows, U, Cb, shapes)


def _stacked_fast(key: tuple[Any, ...], Js: Any, ydots: Any, Cs: Any, W: Any, h: Any) -> F64 | None:
    r"""Form (74) of the stack (90): :math:`h + U B^\top (B B^\top + C)^{-1}(y - Jh)`, :math:`B = JU`."""
    dkey = ("(74)",) + key
    f = _STACKS.get(dkey)
    if f is None:
        f = _build_dual(Cs, W)
        if f is None:
            return None
        _STACKS.put(dkey, f)
    n = f.n
    M = np.empty((f.C.shape[0], n + 1))
    if not _fill(M, f.rows, f.shapes, n, Js, ydots):
        return None
    if not _bounded(M):  # (see multitask_fast: magnitudes before products that could overflow)
        return None
    if h is not None:
        if type(h) is not _ndarray or h.dtype != _F64 or h.shape != (n,) or not _bounded(h):
            return None
    J = M[:, :n]
    B = J @ f.U  # (D, n) = J L^-T
    if not _bounded(B):  # else J W^-1 J^T + C overflows, and dposv would report success with a zero step
        return None
    S = B @ B.T + f.C  # J W^-1 J^T + C, symmetric
    r = M[:, n] if h is None else M[:, n] - J @ h
    _, z, info = _dposv(S.T, r, overwrite_a=1)
    if info != 0:
        return None
    x = f.U @ (B.T @ z)  # W^-1 J^T z
    if h is not None:
        x += h
    if not _allfinite(x):
        return None
    return x


def soft_fast(J: Any, y: Any, W: Any, C: Any, h: Any) -> F64 | None:
    r"""The minimiser of (69) by the fast path, in form (72) if ``n <= d`` else (74); ``None``: run the full path.

    The same form as :func:`~qpcontrol.laws._loss_kernels.soft_minimizer` chooses (one task of
    :func:`multitask_fast`), and like it in the residual form :math:`h + J^\sharp_{WC}(y - Jh)`.
    Never raises, never writes to its inputs.
    """
    if h is None:
        return multitask_fast((J,), (y,), (C,), W, None, stacked_when_fewer_rows=True)
    if (type(J) is not _ndarray or J.dtype != _F64 or J.ndim != 2 or type(y) is not _ndarray
            or y.dtype != _F64 or y.shape != (J.shape[0],) or type(h) is not _ndarray or h.dtype != _F64
            or h.shape != (J.shape[1],)):
        return None
    if J.shape[0] < J.shape[1]:  # (74) is computed in the residual form
        return multitask_fast((J,), (y,), (C,), W, h, stacked_when_fewer_rows=True)
    if not (_bounded(h) and _bounded(J)):  # before J h (an infinite h could hide behind a zero column of J)
        return None
    step = multitask_fast((J,), (y - J @ h,), (C,), W, None, stacked_when_fewer_rows=True)  # J, y checked there
    return None if step is None else h + step

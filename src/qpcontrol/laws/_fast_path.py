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
    \tilde M = \operatorname{blockdiag}(L_1^{-1}, \dots, L_m^{-1}, L_W^\top)\, M,

the loss (88) is :math:`\|\tilde M (\dot q; -1)\|^2` up to a constant, so (89) is the least-squares
solution of :math:`\tilde M_{:, 1:n}\, \dot q \approx \tilde M_{:, n+1}`: one LAPACK ``dgeqrf`` of the
augmented :math:`\tilde M` (``(sum d_i + n) x (n + 1)``) and one triangular solve ``dtrtrs``.
Backward stable (the normal equations :math:`\tilde M^\top \tilde M`, which square the condition
number, are never formed); the same method as the full path
(:func:`~qpcontrol.laws._loss_kernels.whitened_minimizer`).

Tasks with fewer than half as many rows as joints (:math:`2d < n`, :math:`d = \sum d_i`) take the
minimum-norm form instead (its QR is then the smaller; the full path takes it whenever :math:`d < n`): with memoised :math:`U = L_W^{-\top}` and :math:`L_C^{-1} = \operatorname{blockdiag}(L_i^{-1})`,
:math:`B = L_C^{-1} J U`, :math:`s = L_C^{-1}(y - Jh)`, :math:`q = h + U p` with ``p`` the minimum-norm
step of :func:`~qpcontrol.laws._loss_kernels.min_norm_step` (a QR of the ``(n + d) x d`` stack
:math:`(B^\top; I_d)`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Hashable, Literal, overload

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from ..exceptions import QPControlError
from ._loss_kernels import check_weight, min_norm_step

__all__ = ["MEMO_SIZE", "MAX_SIZE", "ContentMemo", "WhitenedStack", "DualFactors", "multitask_fast", "soft_fast", "clear_memo"]

F64 = NDArray[np.float64]
_F64 = np.dtype(np.float64)
_dgeqrf = lapack.dgeqrf
_dtrtrs = lapack.dtrtrs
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
    rows : tuple of slice
        Rows of task ``i`` in the stack (90).
    template : ndarray, shape (sum d_i + n, n + 1)
        The stack :math:`M` with zero task rows and :math:`(I_n \;|\; 0)` below (read-only).
    shapes : tuple of tuple
        ``((d_i, n), (d_i,))`` per task: the shapes of ``J_i`` and ``ydot_i``.
    whiten_t : ndarray, shape (sum d_i + n, sum d_i + n)
        The transpose, C-contiguous and read-only, of the whitening
        :math:`\operatorname{blockdiag}(L_1^{-1}, \dots, L_m^{-1}, L_W^\top)`, :math:`C_i = L_i L_i^\top`,
        :math:`W = L_W L_W^\top`: ``(M' whiten_t)'`` is the whitened stack in Fortran order, which LAPACK
        factors without a copy.
    """

    n: int
    rows: tuple[slice, ...]
    template: F64
    shapes: tuple[tuple[tuple[int, int], tuple[int]], ...]
    whiten_t: F64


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
    whiten : ndarray, shape (sum d_i, sum d_i)
        :math:`\operatorname{blockdiag}(L_1^{-1}, \dots, L_m^{-1})`, :math:`C_i = L_i L_i^\top` (read-only).
    shapes : tuple of tuple
        ``((d_i, n), (d_i,))`` per task: the shapes of ``J_i`` and ``ydot_i``.
    """

    n: int
    rows: tuple[slice, ...]
    U: F64
    whiten: F64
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


@overload
def _factored(key: tuple[Any, ...], Cs: Any, W: Any, dual: Literal[False]) -> WhitenedStack | None: ...
@overload
def _factored(key: tuple[Any, ...], Cs: Any, W: Any, dual: Literal[True]) -> DualFactors | None: ...
def _factored(key: tuple[Any, ...], Cs: Any, W: Any, dual: bool) -> WhitenedStack | DualFactors | None:
    """The memoised factors of the weights of content ``key``, for (89) or for form (74) (``dual``).

    Made on a miss: the full checks, then the factorisations; ``None`` if any fails.  The arrays of the
    record are read-only copies.
    """
    key = ("(74)",) + key if dual else key
    memo = _STACKS.get(key)
    if memo is not None:
        return memo
    try:
        Cv = [check_weight(C, f"Cs[{i}]", C.shape[0]) for i, C in enumerate(Cs)]
        Wv = check_weight(W, "W", W.shape[0])
    except QPControlError:
        return None
    factors = [_inverse_factor(C) for C in Cv]
    Lw, info = (_inverse_factor(Wv), 0) if dual else _dpotrf(Wv, lower=1, clean=1)  # L_W^-1, else L_W
    if info != 0 or Lw is None or any(f is None for f in factors):
        return None
    n, dims = Wv.shape[0], tuple(C.shape[0] for C in Cv)
    D = sum(dims)
    ends = np.cumsum(dims)
    rows = tuple(slice(int(e - d), int(e)) for e, d in zip(ends, dims))
    shapes = tuple(((d, n), (d,)) for d in dims)
    whiten = np.zeros((D, D) if dual else (D + n, D + n))
    for r, f in zip(rows, factors):
        whiten[r, r] = f
    arrays: tuple[F64, ...]
    if dual:
        arrays = (np.ascontiguousarray(Lw.T), whiten)
        record: WhitenedStack | DualFactors = DualFactors(n, rows, arrays[0], whiten, shapes)
    else:
        whiten[D:, D:] = Lw.T
        template = np.zeros((D + n, n + 1))
        template[D:, :n] = np.eye(n)
        arrays = (template, np.ascontiguousarray(whiten.T))
        record = WhitenedStack(n, rows, template, shapes, arrays[1])
    for a in arrays:
        a.setflags(write=False)
    _STACKS.put(key, record)
    return record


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
        key.extend((C.shape, C.tobytes()))
    if type(W) is not _ndarray or W.dtype != _F64 or W.ndim != 2 or not 0 < W.shape[0] <= MAX_SIZE:
        return None
    key.extend((W.shape, W.tobytes()))
    return tuple(key), rows


def _fill(M: F64, rows: tuple[slice, ...], shapes: tuple[Any, ...], n: int, Js: Any, ydots: Any) -> bool:
    """Copy ``[J_i | ydot_i]`` into the rows of ``M``; ``False`` unless each is a float64 ndarray of its shape."""
    for r, (jshape, yshape), J, y in zip(rows, shapes, Js, ydots):
        if (type(J) is not _ndarray or J.dtype != _F64 or J.shape != jshape
                or type(y) is not _ndarray or y.dtype != _F64 or y.shape != yshape):
            return False
        M[r, :n] = J
        M[r, n] = y
    return True


def multitask_fast(Js: Any, ydots: Any, Cs: Any, W: Any, h: Any) -> F64 | None:
    r"""Eq. (89) by the fast path, or ``None`` when the caller must run its full path.

    The QR of the whitened stack, or its minimum-norm form where the tasks have fewer than half as many
    rows as there are joints (:math:`2\sum d_i < n`, where that QR is the smaller one).  Never raises,
    never writes to its inputs.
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
    if h is not None and (type(h) is not _ndarray or h.dtype != _F64 or h.shape != (n,)):
        return None
    if 2 * D < n:
        return _stacked_fast(key, Js, ydots, Cs, W, h)
    st = _factored(key, Cs, W, dual=False)
    if st is None:
        return None
    M = st.template.copy()
    if not _fill(M, st.rows, st.shapes, n, Js, ydots):
        return None
    if h is not None:
        M[D:, n] = h
    # magnitudes checked before each product that could overflow (no floating-point warning, whatever the
    # BLAS; the full path names an overflow): the whitening factors are finite, so M below _SAFE keeps
    # whiten @ M finite (a Householder QR scales its norms: it does not overflow on finite data)
    if not _bounded(M):
        return None
    Mw = (M.T @ st.whiten_t).T  # whiten @ M, Fortran-ordered: LAPACK factors it in place, no copy
    if not _bounded(Mw):
        return None
    qr, _, _, info = _dgeqrf(Mw, overwrite_a=1)  # R and Q'b in the leading n + 1 rows
    if info != 0:
        return None
    x, info = _dtrtrs(qr[:, :n], qr[:, n])  # R x = (Q'b)[:n]: the leading n rows (lda = rows of qr)
    if info != 0:
        return None
    x = x[:n]
    if not _allfinite(x):
        return None
    return x


def _stacked_fast(key: tuple[Any, ...], Js: Any, ydots: Any, Cs: Any, W: Any, h: Any) -> F64 | None:
    r"""Form (74) of the stack (90): :math:`h + U B^\top (B B^\top + C)^{-1}(y - Jh)`, :math:`B = JU`."""
    f = _factored(key, Cs, W, dual=True)
    if f is None:
        return None
    n = f.n
    M = np.empty((f.whiten.shape[0], n + 1))
    if not _fill(M, f.rows, f.shapes, n, Js, ydots):
        return None
    if not _bounded(M):  # (see multitask_fast: magnitudes before products that could overflow)
        return None
    if h is not None:
        if not _bounded(h):
            return None
        M[:, n] -= M[:, :n] @ h  # y - J h
    Mw = f.whiten @ M  # L_C^-1 [J | y - Jh]
    if not _bounded(Mw):
        return None
    B = Mw[:, :n] @ f.U  # (D, n) = L_C^-1 J L_W^-T
    if not _bounded(B):
        return None
    try:
        p = min_norm_step(B, Mw[:, n], "the whitened stack")
    except QPControlError:
        return None
    x = f.U @ p
    if h is not None:
        x += h
    if not _allfinite(x):
        return None
    return x


def soft_fast(J: Any, y: Any, W: Any, C: Any, h: Any) -> F64 | None:
    r"""The minimiser of (69) by the fast path (one task of :func:`multitask_fast`); ``None``: run the full path.

    A backward-stable method like :func:`~qpcontrol.laws._loss_kernels.soft_minimizer` (which takes the
    minimum-norm form whenever ``d < n``; the two agree to round-off).  Never raises, never writes to its inputs.
    """
    return multitask_fast((J,), (y,), (C,), W, h)

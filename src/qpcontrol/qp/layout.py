"""Where each scalar of each variable sits in the flat decision vector."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..exceptions import DimensionError, InputError
from .affine_ops import hstack
from .columns import MARK, renumbering_of
from .expressions import Expr
from .variables import Variable

__all__ = ["ColumnMap", "is_selection", "stagewise_layout"]


class ColumnMap:
    """Virtual column ids of the variables -> positions in the flat decision vector.

    Parameters
    ----------
    variables : sequence of Variable
        In declaration order (their virtual ids increase).
    order : ndarray of int or None
        A permutation of the natural (declaration-order) positions, set by :meth:`qpcontrol.QP.set_layout`.
    """

    def __init__(self, variables: Sequence[Variable], order: np.ndarray | None):
        self.bases = np.array([v.base for v in variables], dtype=np.int64)
        self.sizes = np.array([v.size for v in variables], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)])
        n = int(self.starts[-1])
        self.table = np.arange(n, dtype=np.int64) if order is None else order

    def __reduce__(self) -> Any:
        """Pickled with the mark of its ids (:mod:`qpcontrol.qp.columns`), renumbered as its variables are."""
        return (_restore_map, (MARK, self.__dict__))

    @property
    def n(self) -> int:
        """Length of the flat decision vector."""
        return int(self.starts[-1])

    def __call__(self, cols: np.ndarray) -> np.ndarray:
        """Positions in ``x`` of the virtual columns ``cols``.

        Raises
        ------
        InputError
            If a column belongs to no variable of the map.
        """
        if cols.size == 0:
            return cols
        if self.bases.size == 0:
            raise InputError("an expression uses a variable that does not belong to this problem")
        segments = self._segments(cols)
        if segments is not None:  # sorted columns (an expression's): one slice per variable
            out = np.empty(cols.size, dtype=np.int64)
            for v, lo, hi in segments:
                out[lo:hi] = self.table[(cols[lo:hi] - self.bases[v]) + self.starts[v]]
            return out
        vi = np.searchsorted(self.bases, cols, side="right") - 1
        off = cols - self.bases[np.maximum(vi, 0)]
        if np.any(vi < 0) or np.any(off >= self.sizes[np.maximum(vi, 0)]):
            raise InputError("an expression uses a variable that does not belong to this problem")
        return self.table[self.starts[vi] + off]

    def check(self, cols: np.ndarray) -> None:
        """Raise :class:`InputError` unless every virtual column in ``cols`` belongs to a variable of the map."""
        if cols.size and self._segments(cols) is None:
            self(cols)  # unsorted columns: the general map checks them

    def _segments(self, cols: np.ndarray) -> list[tuple[int, int, int]] | None:
        """For strictly increasing ``cols``: ``(variable, lo, hi)`` with ``cols[lo:hi]`` that variable's columns.

        ``None`` for columns that are not strictly increasing.  The variables' ranges are disjoint, so the
        columns are all owned exactly when the segments cover them.

        Raises
        ------
        InputError
            If a column belongs to no variable of the map.
        """
        if cols.size > 1 and not bool(np.all(cols[1:] > cols[:-1])):
            return None
        lo = np.searchsorted(cols, self.bases)
        hi = np.searchsorted(cols, self.bases + self.sizes)
        if int((hi - lo).sum()) != cols.size:
            raise InputError("an expression uses a variable that does not belong to this problem")
        return [(int(v), int(lo[v]), int(hi[v])) for v in np.flatnonzero(hi > lo)]


def _restore_map(mark: Any, state: dict[str, Any]) -> ColumnMap:
    cmap = ColumnMap.__new__(ColumnMap)
    cmap.__dict__.update(state)
    cmap.bases = renumbering_of(mark).cols(state["bases"])
    return cmap


def is_selection(e: Expr) -> bool:
    """True if every row of ``e`` picks one distinct variable entry with coefficient 1."""
    M = e.M
    return (
        M.nnz == e.size
        and bool(np.all(np.diff(M.indptr) == 1))
        and bool(np.all(M.data == 1.0))
        and (M.nnz == 0 or int(np.bincount(M.indices).max()) == 1)
    )


def stagewise_layout(x: Variable, u: Variable) -> list[Expr]:
    """Segments ordering the variables ``x0 u0 x1 u1 ... xT`` for :meth:`QP.set_layout` (``x`` has one more row).

    Two segments: the rows of ``hstack([x[:-1], u])`` in row-major order, then ``x[T]``.

    Raises
    ------
    DimensionError
        Unless ``x`` is ``(T+1, n)`` and ``u`` is ``(T, m)``.
    """
    if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0] + 1:
        raise DimensionError(f"stagewise layout needs x of shape (T+1, n) and u of shape (T, m); got {x.shape} and {u.shape}")
    return [hstack([x[:-1], u]), x[x.shape[0] - 1]]

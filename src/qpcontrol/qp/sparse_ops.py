"""Sparse-matrix kernels of the DSL: CSR construction, sorted unions, column re-indexing.

Pure scipy.sparse helpers with no knowledge of expressions; every
construction states when its result is known to be canonical, which saves
scipy an O(nnz) re-check in later operations.  Index arrays are made 32-bit
where the sizes allow (scipy's own choice): given 64-bit ones, scipy scans
them for their range and copies them on every construction.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = ["Dense", "to_csr", "numeric", "make_csr", "union_sorted", "remap_columns", "prune_columns", "identity_csr",
           "index_dtype", "shift_columns"]

_INT32_MAX = int(np.iinfo(np.int32).max)


def index_dtype(bound: int) -> type:
    """``int32`` for index arrays whose entries and lengths stay at most ``bound``, else ``int64``."""
    return np.int32 if bound <= _INT32_MAX else np.int64


class Dense:
    """A parameter's current value: a dense array whose zero pattern must be kept."""

    __slots__ = ("a",)

    def __init__(self, a: np.ndarray):
        self.a = a


def to_csr(m: Any) -> sp.csr_matrix:
    """A constant operand (dense, sparse or a parameter's value) as float CSR, keeping a parameter's zero pattern."""
    if isinstance(m, Dense):
        a = np.atleast_2d(m.a)
        r, c = a.shape
        return sp.csr_matrix(
            (a.ravel().copy(), np.tile(np.arange(c), r), np.arange(0, r * c + 1, c)), shape=(r, c)
        )
    if sp.issparse(m):
        return sp.csr_matrix(m, dtype=np.float64)
    a = np.atleast_2d(np.asarray(m, dtype=np.float64))
    if a.ndim != 2:
        return sp.csr_matrix(a)  # scipy's own message for a 3-D array
    nz = a != 0  # the stored entries: the nonzeros, row by row (scipy's conversion, without its COO detour)
    it = index_dtype(a.size)
    indptr = np.zeros(a.shape[0] + 1, dtype=it)
    np.cumsum(np.count_nonzero(nz, axis=1), out=indptr[1:])
    return make_csr(a[nz], np.nonzero(nz)[1].astype(it), indptr, a.shape, True)


def numeric(m: Any) -> Any:
    """Plain numeric value of a constant operand (array or sparse matrix)."""
    if isinstance(m, Dense):
        return m.a
    return m



def make_csr(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int],
         canonical: bool | None) -> sp.csr_matrix:
    """CSR from its arrays; ``canonical`` marks it sorted and duplicate-free when the source guarantees it."""
    it = index_dtype(max(shape[1], indices.size))
    out = sp.csr_matrix((data, indices.astype(it, copy=False), indptr.astype(it, copy=False)), shape=shape)
    if canonical:  # known from the source: saves scipy an O(nnz) re-check in later operations
        out.has_sorted_indices = True
        out.has_canonical_format = True
    return out


def union_sorted(*arrays: np.ndarray) -> np.ndarray:
    """Sorted union of sorted, duplicate-free integer arrays (sort + mask: no hashing)."""
    c = np.sort(np.concatenate(arrays), kind="stable")
    if c.size < 2:
        return c
    keep = np.empty(c.size, dtype=bool)
    keep[0] = True
    np.not_equal(c[1:], c[:-1], out=keep[1:])
    return c[keep]


def remap_columns(M: sp.csr_matrix, pos: np.ndarray, ncols: int) -> sp.csr_matrix:
    """Re-index columns through the increasing map ``pos`` (keeps canonical form)."""
    pos = pos.astype(index_dtype(max(ncols, M.nnz)), copy=False)  # a small array: the gather is then 32-bit
    return make_csr(M.data, pos[M.indices], M.indptr, (M.shape[0], ncols), getattr(M, "_has_canonical_format", None))


def shift_columns(M: sp.csr_matrix, offset: int, ncols: int) -> sp.csr_matrix:
    """``M``'s columns moved to ``offset ..`` of a block with ``ncols`` columns (keeps canonical form)."""
    indices = M.indices if offset == 0 else M.indices.astype(index_dtype(max(ncols, M.nnz)), copy=False) + offset
    return make_csr(M.data, indices, M.indptr, (M.shape[0], ncols), getattr(M, "_has_canonical_format", None))


def prune_columns(cols: np.ndarray, M: sp.csr_matrix) -> tuple[np.ndarray, sp.csr_matrix]:
    """Drop columns that no row uses (keeps later operations proportional to the expression)."""
    if cols.size == 0:
        return cols, M
    used = np.flatnonzero(np.bincount(M.indices, minlength=cols.size))
    if used.size == cols.size:
        return cols, M
    pos = np.full(cols.size, -1, dtype=np.int64)
    pos[used] = np.arange(used.size)
    return cols[used], remap_columns(M, pos, used.size)



def identity_csr(k: int) -> sp.csr_matrix:
    """The canonical ``k x k`` identity in CSR."""
    ar: np.ndarray = np.arange(k + 1, dtype=index_dtype(k))
    return make_csr(np.ones(k), ar[:k].copy(), ar, (k, k), True)



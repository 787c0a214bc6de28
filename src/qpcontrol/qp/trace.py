r"""Tracing a parametric expression into a fixed sparsity pattern with numbers affine in the tape vector.

:func:`~qpcontrol.qp.expressions.apply_op` keeps, for every parametric
expression, its kernel and operands.  :class:`Tracer` walks that recipe once
and gives each expression a :class:`TNode`: its columns, the *structural*
CSR pattern of its coefficients ``M`` (every entry the kernel can ever fill,
whatever the parameter values: a parameter's value is dense by design, and
no entry is dropped because it happens to be zero), and the coefficients and
the constant as affine functions (:class:`~qpcontrol.qp.affine_map.Aff`) of
the tape vector.  Each kernel of :mod:`qpcontrol.qp.affine_ops` has its
tracing rule here; an expression built any other way raises
:class:`Unsupported`, and the problem keeps the general compile path.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from . import affine_ops as ops
from .affine_map import Aff, Tape, bilinear
from .expressions import Expr, const_array, constant_expr
from .parameters import Parameter, parameter_value
from .sparse_ops import to_csr, union_sorted

__all__ = ["TNode", "Tracer", "Unsupported", "pattern", "ranges"]


class Unsupported(Exception):
    """The expression cannot be traced (the problem uses the general compile path)."""


def ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + c) for s, c in zip(starts, counts)])`` without a Python loop."""
    counts = np.asarray(counts, dtype=np.int64)
    total = int(counts.sum())
    if total == 0:
        return np.empty(0, np.int64)
    ends = np.cumsum(counts)
    return np.repeat(np.asarray(starts, dtype=np.int64) - (ends - counts), counts) + np.arange(total)


def pattern(keys: np.ndarray, K: int, rows: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The compressed pattern of the entries ``keys = row * K + column``: ``(indptr, indices, where each key lands)``.

    ``indptr`` has ``rows + 1`` entries, ``indices`` the distinct columns row by row in increasing order
    (CSR; CSC with the roles of rows and columns exchanged).
    """
    ukey, inv = np.unique(np.asarray(keys, dtype=np.int64), return_inverse=True)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(ukey // K, minlength=rows))]).astype(np.int64)
    return indptr, (ukey % K).astype(np.int64), inv.ravel()


class TNode:
    """A traced expression: shape, columns, structural CSR pattern, and affine coefficients and constant.

    Attributes
    ----------
    shape : tuple of int
    cols : ndarray of int64
        Sorted virtual column ids.
    indptr, indices : ndarray of int64
        The CSR pattern of ``M`` (``size`` rows, ``indices`` into ``cols``).
    data : Aff
        The coefficients, in pattern order.
    const : Aff
        The constant, row-major.
    identity : bool
        ``M`` is the identity (a variable or an ordered slice of one).
    """

    __slots__ = ("shape", "cols", "indptr", "indices", "data", "const", "identity")

    def __init__(self, shape: tuple[int, ...], cols: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                 data: Aff, const: Aff, identity: bool = False):
        self.shape = tuple(int(s) for s in shape)
        self.cols = cols
        self.indptr = indptr
        self.indices = indices
        self.data = data
        self.const = const
        self.identity = identity

    @property
    def size(self) -> int:
        """Number of entries."""
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def nnz(self) -> int:
        """Number of pattern entries."""
        return int(self.indices.size)

    @property
    def rows(self) -> np.ndarray:
        """Row of each pattern entry."""
        return np.repeat(np.arange(self.size), np.diff(self.indptr))

    def with_values(self, data: Aff, const: Aff, shape: tuple[int, ...] | None = None) -> TNode:
        """The same pattern with other values."""
        return TNode(self.shape if shape is None else shape, self.cols, self.indptr, self.indices, data, const)


class _Mat:
    """A constant operand of ``@`` as a CSR pattern (``shape``, ``indptr``, ``indices``) with affine data."""

    __slots__ = ("shape", "indptr", "indices", "aff", "ndim")

    def __init__(self, shape: tuple[int, int], indptr: np.ndarray, indices: np.ndarray, aff: Aff, ndim: int):
        self.shape, self.indptr, self.indices, self.aff, self.ndim = shape, indptr, indices, aff, ndim

    @staticmethod
    def of_csr(L: sp.csr_matrix, ndim: int) -> _Mat:
        return _Mat(L.shape, L.indptr.astype(np.int64), L.indices.astype(np.int64), Aff.const(L.data), ndim)

    @staticmethod
    def dense(shape: tuple[int, ...], aff: Aff) -> _Mat:
        """A full pattern over a dense value of ``shape`` (1-D values are one row), data row-major."""
        r, c = (1, shape[0]) if len(shape) == 1 else (shape[0], shape[1])
        return _Mat((r, c), np.arange(0, r * c + 1, c, dtype=np.int64), np.tile(np.arange(c, dtype=np.int64), r),
                    aff, len(shape))

    def rearranged(self, f: Callable[[sp.csr_matrix], sp.spmatrix]) -> _Mat:
        """The pattern and data of ``f(self)`` for a pure rearrangement ``f`` (transpose, kron with an identity)."""
        nnz = self.indices.size
        labels = sp.csr_matrix((np.arange(1, nnz + 1, dtype=np.float64), self.indices, self.indptr), shape=self.shape)
        out = sp.csr_matrix(f(labels))
        out.sort_indices()
        src = np.rint(out.data).astype(np.int64) - 1
        return _Mat(out.shape, out.indptr.astype(np.int64), out.indices.astype(np.int64), self.aff.take(src), 2)


def _leaf(e: Expr) -> TNode:
    """A non-parametric expression, as it is."""
    M = sp.csr_matrix(e.M)
    return TNode(e.shape, e.cols, M.indptr.astype(np.int64), M.indices.astype(np.int64), Aff.const(M.data.copy()),
                 Aff.const(e.const.copy()), bool(e.identity))


def _empty(shape: tuple[int, ...], const: Aff) -> TNode:
    size = int(np.prod(shape, dtype=np.int64))
    return TNode(shape, np.empty(0, np.int64), np.zeros(size + 1, np.int64), np.empty(0, np.int64),
                 Aff.const(np.empty(0)), const)


class Tracer:
    """Traces expressions of one problem onto one :class:`~qpcontrol.qp.affine_map.Tape`."""

    def __init__(self, tape: Tape):
        self.tape = tape
        self._memo: dict[int, tuple[Any, TNode]] = {}

    # ------------------------------------------------------------------ operands
    def node(self, e: Expr) -> TNode:
        """The traced form of ``e``."""
        if e.op is None:
            if e.is_parametric:
                raise Unsupported("a parametric expression without a recorded kernel")
            return _leaf(e)
        hit = self._memo.get(id(e))
        if hit is not None:
            return hit[1]
        rule = _RULES.get(e.op)
        if rule is None:
            raise Unsupported(f"no tracing rule for the kernel {getattr(e.op, '__name__', e.op)!r}")
        out = rule(self, *e.operands)
        if out.shape != e.shape:
            raise Unsupported(f"traced shape {out.shape} differs from the expression's {e.shape}")
        self._memo[id(e)] = (e, out)
        return out

    def expr(self, o: Any) -> TNode:
        """An operand as an expression (``as_expr``)."""
        if isinstance(o, Expr):
            return self.node(o)
        if isinstance(o, Parameter):
            return _empty(o.shape, self.tape.parameter(o))
        if sp.issparse(o):
            return _leaf(constant_expr(o.toarray()))
        return _leaf(constant_expr(np.asarray(o, dtype=np.float64)))

    def array(self, c: Any) -> tuple[tuple[int, ...], Aff]:
        """A constant operand's shape and values, row-major (``const_array``)."""
        if isinstance(c, Parameter):
            return c.shape, self.tape.parameter(c)
        if isinstance(c, Expr) and c.is_parametric:
            n = self.node(c)
            if n.cols.size:
                raise Unsupported("a non-constant expression used as a constant")
            return n.shape, n.const
        arr = const_array(c)
        return arr.shape, Aff.const(arr.ravel())

    def matrix(self, m: Any) -> _Mat:
        """The constant operand of ``@`` (``to_csr`` of its value; a parameter's full pattern)."""
        if isinstance(m, Parameter) or (isinstance(m, Expr) and m.is_parametric):
            shape, aff = self.array(m)
            if len(shape) not in (1, 2):
                raise Unsupported("a parametric matrix operand of more than two dimensions")
            return _Mat.dense(shape, aff)
        m = const_array(m) if isinstance(m, Expr) else m
        return _Mat.of_csr(to_csr(m), 2 if sp.issparse(m) else np.ndim(m))

    # -------------------------------------------------------------- primitives
    def select(self, e: TNode, idx: np.ndarray) -> TNode:
        """Rows ``idx`` of ``e`` (unused columns dropped), as ``affine_ops.select``."""
        idx = np.asarray(idx)
        flat = idx.ravel().astype(np.int64)
        counts = np.diff(e.indptr)[flat]
        g = ranges(e.indptr[flat], counts)
        indptr = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        ind = e.indices[g]
        cols = e.cols
        if cols.size:
            used = np.flatnonzero(np.bincount(ind, minlength=cols.size))
            if used.size < cols.size:
                pos = np.full(cols.size, -1, dtype=np.int64)
                pos[used] = np.arange(used.size)
                ind, cols = pos[ind], cols[used]
        ident = bool(e.identity and flat.size and np.all(flat[1:] > flat[:-1]))
        return TNode(idx.shape, cols, indptr, ind, e.data.take(g), e.const.take(flat), ident)

    def broadcast(self, e: TNode, shape: tuple[int, ...]) -> TNode:
        """``e`` repeated to ``shape`` (numpy broadcasting), as ``affine_ops.broadcast_rows``."""
        if e.shape == tuple(shape):
            return e
        return self.select(e, np.ascontiguousarray(np.broadcast_to(np.arange(e.size).reshape(e.shape), shape)))

    def lin(self, L: _Mat, e: TNode, shape: tuple[int, ...]) -> TNode:
        """``L @ e`` (as ``affine_ops.lin``): the structural product pattern, and bilinear values."""
        nL = L.indices.size
        Lrow = np.repeat(np.arange(L.shape[0]), np.diff(L.indptr))
        const = bilinear(self.tape, L.aff, e.const, np.arange(nL), L.indices, Lrow, L.shape[0])
        if e.identity:
            return TNode(shape, e.cols, L.indptr, L.indices, L.aff, const)
        cnt = np.diff(e.indptr)[L.indices]
        pi = np.repeat(np.arange(nL), cnt)
        pj = ranges(e.indptr[L.indices], cnt)
        K = max(int(e.cols.size), 1)
        indptr, indices, pk = pattern(Lrow[pi] * K + e.indices[pj], K, L.shape[0])
        data = bilinear(self.tape, L.aff, e.data, pi, pj, pk, int(indices.size))
        return TNode(shape, e.cols, indptr, indices, data, const)

    def elementwise(self, e: TNode, cshape: tuple[int, ...], w: Aff) -> TNode:
        """``e * c`` for a constant ``c`` of shape ``cshape`` with values ``w`` (as ``affine_ops.elementwise``)."""
        if len(cshape) == 0:
            if w.is_const:
                s = float(w.c[0])
                return e.with_values(e.data.scale(s), e.const.scale(s))
            widx = np.zeros(e.size, np.int64)
        else:
            shape = np.broadcast_shapes(e.shape, cshape)
            e = self.broadcast(e, shape)
            widx = np.broadcast_to(np.arange(int(np.prod(cshape, dtype=np.int64))).reshape(cshape), shape).ravel()
        diag = np.arange(e.size + 1, dtype=np.int64)  # c as the diagonal matrix diag(c) @ e
        return self.lin(_Mat((e.size, e.size), diag, diag[:-1], w.take(widx), 2), e, e.shape)


# ---------------------------------------------------------------- the rules
def _add(tr: Tracer, a: Any, b: Any) -> TNode:
    a, b = tr.expr(a), tr.expr(b)
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = tr.broadcast(a, shape), tr.broadcast(b, shape)
    const = a.const.add(b.const)
    if b.cols.size == 0:
        return a.with_values(a.data, const, shape)
    if a.cols.size == 0:
        return b.with_values(b.data, const, shape)
    size = a.size  # a + b = [I I] @ (a; b)
    both = np.arange(2 * size + 1, dtype=np.int64)
    S = _Mat((size, 2 * size), both[::2], (both[:-1] // 2) + size * (both[:-1] % 2), Aff.const(np.ones(2 * size)), 2)
    return tr.lin(S, _stack([a, b]), shape)


def _scale(tr: Tracer, e: Any, s: float) -> TNode:
    n = tr.expr(e)
    return n.with_values(n.data.scale(float(s)), n.const.scale(float(s)))


def _elementwise(tr: Tracer, e: Any, c: Any) -> TNode:
    cshape, w = tr.array(c)
    return tr.elementwise(tr.expr(e), cshape, w)


def _divide(tr: Tracer, e: Any, c: Any) -> TNode:
    cshape, w = tr.array(c)
    inv = Aff.const(1.0 / w.c) if w.is_const else tr.tape.step(np.reciprocal, [w], w.size)
    return tr.elementwise(tr.expr(e), cshape, inv)


def _select(tr: Tracer, e: Any, idx: np.ndarray) -> TNode:
    return tr.select(tr.expr(e), idx)


def _sum_groups(tr: Tracer, e: Any, groups: np.ndarray, out_shape: tuple[int, ...]) -> TNode:
    n = tr.expr(e)
    g, k = groups.shape
    S = _Mat((g, n.size), np.arange(0, g * k + 1, k, dtype=np.int64), groups.ravel().astype(np.int64),
             Aff.const(np.ones(g * k)), 2)
    return tr.lin(S, n, out_shape)


def _matmul_left(tr: Tracer, m: Any, e: Any) -> TNode:
    L = tr.matrix(m)
    n = tr.expr(e)
    rows, rest, mnd = L.shape[0], n.shape[1:], L.ndim
    if rest:
        p = int(np.prod(rest))
        L = L.rearranged(lambda X: sp.kron(X, sp.identity(p, format="csr"), format="csr"))
    return tr.lin(L, n, ((rows,) + rest) if mnd == 2 else rest)


def _matmul_right(tr: Tracer, e: Any, m: Any) -> TNode:
    R = tr.matrix(m)
    n = tr.expr(e)
    mnd = R.ndim  # as ``matmul_operands`` counts it
    p = R.shape[1]  # columns of a matrix operand (R is (1, k) for a vector)
    Rt = R.rearranged(lambda X: X.T) if mnd == 2 else R
    out: tuple[int, ...]
    if len(n.shape) == 2:
        T = n.shape[0]
        Rt = Rt.rearranged(lambda X: sp.kron(sp.identity(T, format="csr"), X, format="csr"))
        out = (T, p) if mnd == 2 else (T,)
    else:
        out = (p,) if mnd == 2 else ()
    return tr.lin(Rt, n, out)


def _stack(nodes: list[TNode]) -> TNode:
    """The entries of ``nodes`` one after the other, over the union of their columns (1-D)."""
    cols = union_sorted(*[n.cols for n in nodes]) if nodes else np.empty(0, np.int64)
    indices = np.concatenate([np.searchsorted(cols, n.cols)[n.indices] for n in nodes]).astype(np.int64)
    nnz_off = np.cumsum([0] + [n.nnz for n in nodes])
    indptr = np.concatenate([[0]] + [n.indptr[1:] + nnz_off[i] for i, n in enumerate(nodes)]).astype(np.int64)
    return TNode((sum(n.size for n in nodes),), cols, indptr, indices, Aff.concat([n.data for n in nodes]),
                 Aff.concat([n.const for n in nodes]))


def _join(tr: Tracer, how: Callable[[list[np.ndarray]], np.ndarray], *items: Any) -> TNode:
    nodes = [tr.expr(i) for i in items]
    offsets = np.cumsum([0] + [n.size for n in nodes])
    return tr.select(_stack(nodes), how([offsets[i] + np.arange(n.size).reshape(n.shape) for i, n in enumerate(nodes)]))


def _batch_matmul(tr: Tracer, mats: Any, e: Any) -> TNode:
    if isinstance(mats, Parameter):
        shape, aff = mats.shape, tr.tape.parameter(mats)
    else:
        arr = np.asarray(mats, dtype=np.float64)
        shape, aff = arr.shape, Aff.const(arr.ravel())
    T, k, n = shape
    indices = np.broadcast_to(np.arange(T)[:, None, None] * n + np.arange(n), (T, k, n)).ravel().astype(np.int64)
    L = _Mat((T * k, T * n), np.arange(0, T * k * n + 1, n, dtype=np.int64), indices, aff, 2)
    return tr.lin(L, tr.expr(e), (T, k))


_RULES: dict[Any, Callable[..., TNode]] = {
    ops.add: _add, ops.scale: _scale, ops.elementwise: _elementwise, ops.divide: _divide, ops.select: _select,
    ops.sum_groups: _sum_groups, ops.matmul_left: _matmul_left, ops.matmul_right: _matmul_right, ops.join: _join,
    ops.batch_matmul_kernel: _batch_matmul, parameter_value: Tracer.expr,
}

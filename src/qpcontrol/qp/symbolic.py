r"""The DSL's parametric expressions on CasADi symbols: the kernels' recipes read once, with structural patterns.

:func:`~qpcontrol.qp.expressions.apply_op` keeps, for every parametric expression, its kernel and
operands.  :class:`Symbolic` walks that recipe once and gives each expression a :class:`Sym`: its
columns, its coefficients ``M`` as a sparse CasADi ``SX`` matrix and its constant as an ``SX``
column, functions of the parameters' symbols.  A parameter's value is dense by design, and CasADi's
sparsity is structural (a product keeps every entry its operands' patterns can reach, whatever the
values), so the pattern holds for every value of the parameters.  Products and quotients of
parameters are ordinary ``SX`` arithmetic.

Each kernel of :mod:`qpcontrol.qp.affine_ops` has its rule here, a few CasADi operations written as
the kernel is written on scipy.sparse; the kernels stay the ground truth, against which the rules
are tested (``tests/qp/test_symbolic.py``).  An expression built any other way raises
:class:`Unsupported`, and the problem keeps the general compile after each update.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from . import affine_ops as ops
from .expressions import Expr, const_array, constant_expr
from .parameters import Parameter, parameter_value
from .sparse_ops import numeric, to_csr, union_sorted

__all__ = ["Sym", "Symbolic", "Unsupported", "is_parametric", "sx_of", "recolumn", "block_diagonal", "take"]


class Unsupported(Exception):
    """The expression has no symbolic form (the problem uses the general compile after each update)."""


def is_parametric(o: Any) -> bool:
    """True for a parameter or an expression of one."""
    return isinstance(o, Parameter) or (isinstance(o, Expr) and o.is_parametric)


def _ca() -> Any:
    import casadi  # on first use: a problem that is never updated never needs it

    return casadi


def sx_of(M: Any) -> Any:
    """A constant scipy.sparse matrix or a dense array as ``SX`` with its stored entries (explicit zeros kept)."""
    ca = _ca()
    if not sp.issparse(M):
        a = np.asarray(M, dtype=np.float64)
        return ca.SX(ca.DM(a.reshape(-1, 1) if a.ndim < 2 else a))
    m, n = M.shape
    if M.nnz == 0:
        return ca.SX(m, n)
    if m == n == M.nnz and M.format in ("csr", "csc") and np.all(M.data == 1.0) \
            and np.array_equal(M.indices, np.arange(n)) and np.array_equal(M.indptr, np.arange(n + 1)):
        return ca.SX.eye(n)  # a variable's own block
    M = sp.csc_matrix(M, dtype=np.float64)
    M.sum_duplicates()
    return ca.SX(ca.DM(ca.Sparsity(m, n, M.indptr.tolist(), M.indices.tolist()), M.data.tolist()))


def _pattern(row: np.ndarray, col: np.ndarray, m: int, K: int) -> tuple[Any, np.ndarray]:
    """The CSC pattern of the entries ``(row, col)`` of an ``m x K`` matrix, and the order of the entries in it."""
    order = np.lexsort((row, col))
    return _ca().Sparsity(m, K, np.searchsorted(col[order], np.arange(K + 1)).tolist(), row[order].tolist()), order


def recolumn(M: Any, idx: np.ndarray, K: int) -> Any:
    """``M``'s columns moved to the columns ``idx`` of a ``K``-column matrix: a rearrangement, no arithmetic."""
    ca = _ca()
    sparsity = M.sparsity()
    row = np.array(sparsity.row(), dtype=np.int64)
    pattern, order = _pattern(row, np.repeat(np.asarray(idx, dtype=np.int64), np.diff(sparsity.colind())), M.size1(), K)
    if np.all(order[1:] > order[:-1]):  # the columns keep their order: the nonzeros too
        return ca.sparsity_cast(M, pattern)
    return ca.SX(pattern, take(ca.vec(M.nz[:]), order))


def _over(e: Sym, cols: np.ndarray) -> Any:
    """``e``'s ``M`` over the columns ``cols`` (sorted, a superset of ``e.cols``)."""
    return e.M if np.array_equal(e.cols, cols) else recolumn(e.M, np.searchsorted(cols, e.cols), cols.size)


def take(v: Any, idx: Any) -> Any:
    """Entries ``idx`` of the ``SX`` column ``v``, as a column (a 1 x 1 ``v`` indexed by a list would give a row)."""
    return v[np.asarray(idx, dtype=np.int64).ravel().tolist(), 0]


class Sym:
    """An expression on symbols: ``e = M x_cols + d`` with ``M`` (``size x len(cols)``) and ``d`` (``size x 1``) ``SX``."""

    __slots__ = ("shape", "cols", "M", "d")

    def __init__(self, shape: tuple[int, ...], cols: np.ndarray, M: Any, d: Any):
        self.shape, self.cols, self.M, self.d = tuple(int(s) for s in shape), cols, M, d

    @property
    def size(self) -> int:
        """Number of entries."""
        return int(np.prod(self.shape, dtype=np.int64))


class Symbolic:
    """The symbolic forms of one problem's expressions over one vector of parameter symbols.

    Attributes
    ----------
    params : list of (Parameter, int)
        The parameters met so far and the first entry of each in the vector ``z`` (row-major values).
    width : int
        Entries of ``z`` so far.
    """

    def __init__(self) -> None:
        self.params: list[tuple[Parameter, int]] = []
        self.width = 0
        self._symbols: dict[int, Any] = {}
        self._memo: dict[int, tuple[Any, Sym]] = {}

    @property
    def z(self) -> Any:
        """The vector of all parameter symbols met (``SX``, ``width x 1``)."""
        return _ca().vertcat(*[self._symbols[id(p)] for p, _ in self.params]) if self.params else _ca().SX(0, 1)

    def parameter(self, p: Parameter) -> Any:
        """The symbols of ``p``'s values, row-major (a column; made on first use)."""
        got = self._symbols.get(id(p))
        if got is None:
            self.params.append((p, self.width))
            self.width += p.size
            got = self._symbols[id(p)] = _ca().SX.sym(p.name, p.size)
        return got

    # ------------------------------------------------------------------ operands
    def node(self, e: Expr) -> Sym:
        """The symbolic form of ``e``."""
        if e.op is None:
            if e.is_parametric:
                raise Unsupported("a parametric expression without a recorded kernel")
            # a fixed expression's zero constants are structural zeros: no products by them (an overflow in a
            # coefficient they would multiply is in M too, and so in P or C, where the checks see it)
            d = sx_of(sp.csc_matrix(e.const.reshape(-1, 1))) if e.const.any() else _ca().SX(e.size, 1)
            return Sym(e.shape, e.cols, sx_of(e.M), d)
        hit = self._memo.get(id(e))
        if hit is not None:
            return hit[1]
        rule = _RULES.get(e.op)
        if rule is None:
            raise Unsupported(f"no symbolic rule for the kernel {getattr(e.op, '__name__', e.op)!r}")
        out = rule(self, *e.operands)
        if out.shape != e.shape:
            raise Unsupported(f"symbolic shape {out.shape} differs from the expression's {e.shape}")
        self._memo[id(e)] = (e, out)  # the expression is kept alive with its id
        return out

    def expr(self, o: Any) -> Sym:
        """An operand as an expression (``as_expr``)."""
        if isinstance(o, Expr):
            return self.node(o)
        if isinstance(o, Parameter):
            return Sym(o.shape, np.empty(0, np.int64), _ca().SX(o.size, 0), self.parameter(o))
        return self.node(constant_expr(o.toarray() if sp.issparse(o) else np.asarray(o, dtype=np.float64)))

    def values(self, c: Any) -> tuple[tuple[int, ...], Any]:
        """A constant operand's shape and values as an ``SX`` column, row-major (``const_array``)."""
        if isinstance(c, Parameter):
            return c.shape, self.parameter(c)
        if is_parametric(c):
            s = self.node(c)
            if s.cols.size:
                raise Unsupported("a non-constant expression used as a constant")
            return s.shape, s.d
        arr = const_array(c)
        return arr.shape, sx_of(arr.ravel())

    def matrix(self, m: Any) -> tuple[Any, int]:
        """The constant operand of ``@`` as a 2-D ``SX`` (a vector as one row) and its own ``ndim``."""
        if is_parametric(m):
            shape, v = self.values(m)
            if len(shape) == 1:
                return v.T, 1
            if len(shape) != 2:
                raise Unsupported("a parametric matrix operand of more than two dimensions")
            return _ca().reshape(v, shape[1], shape[0]).T, 2  # row-major values; casadi reshapes column-major
        m = const_array(m) if isinstance(m, Expr) else numeric(m)
        return sx_of(to_csr(m)), 2 if sp.issparse(m) else np.ndim(m)

    # -------------------------------------------------------------- primitives
    def select(self, e: Sym, idx: np.ndarray) -> Sym:
        """Entries ``idx`` of ``e`` (unused columns dropped), as ``affine_ops.select``."""
        flat = np.asarray(idx).ravel().tolist()
        M = e.M[flat, :]
        used = np.flatnonzero(np.diff(np.asarray(M.sparsity().colind())))
        if used.size < e.cols.size:
            M = M[:, used.tolist()]
        return Sym(np.shape(idx), e.cols[used], M, take(e.d, flat))

    def broadcast(self, e: Sym, shape: tuple[int, ...]) -> Sym:
        """``e`` repeated to ``shape`` (numpy broadcasting), as ``affine_ops.broadcast_rows``."""
        if e.shape == tuple(shape):
            return e
        return self.select(e, np.broadcast_to(np.arange(e.size).reshape(e.shape), shape))

    @staticmethod
    def lin(L: Any, e: Sym, shape: tuple[int, ...]) -> Sym:
        """``L @ e`` for an ``SX`` matrix ``L``, as ``affine_ops.lin`` (``L`` itself when ``e``'s block is the identity)."""
        ca = _ca()
        return Sym(shape, e.cols, L if e.M.is_eye() else ca.mtimes(L, e.M), ca.mtimes(L, e.d))

    def times(self, e: Sym, cshape: tuple[int, ...], w: Any) -> Sym:
        """``e * c`` for a constant ``c`` of shape ``cshape`` with values ``w``, as ``affine_ops.elementwise``."""
        ca = _ca()
        if len(cshape) == 0:
            return Sym(e.shape, e.cols, e.M * w, e.d * w)
        shape = np.broadcast_shapes(e.shape, cshape)
        e = self.broadcast(e, shape)
        wv = take(w, np.broadcast_to(np.arange(int(np.prod(cshape, dtype=np.int64))).reshape(cshape), shape))
        D = ca.diag(wv)
        return Sym(shape, e.cols, D if e.M.is_eye() else ca.mtimes(D, e.M), wv * e.d)


# ---------------------------------------------------------------- the rules
def _add(s: Symbolic, a: Any, b: Any) -> Sym:
    a, b = s.expr(a), s.expr(b)
    shape = np.broadcast_shapes(a.shape, b.shape)
    a, b = s.broadcast(a, shape), s.broadcast(b, shape)
    if b.cols.size == 0 or a.cols.size == 0:
        e = b if a.cols.size == 0 else a
        return Sym(shape, e.cols, e.M, a.d + b.d)
    cols = union_sorted(a.cols, b.cols)
    return Sym(shape, cols, _over(a, cols) + _over(b, cols), a.d + b.d)


def _scale(s: Symbolic, e: Any, c: float) -> Sym:
    x = s.expr(e)
    return Sym(x.shape, x.cols, x.M * float(c), x.d * float(c))


def _elementwise(s: Symbolic, e: Any, c: Any) -> Sym:
    return s.times(s.expr(e), *s.values(c))


def _divide(s: Symbolic, e: Any, c: Any) -> Sym:
    cshape, w = s.values(c)
    return s.times(s.expr(e), cshape, 1.0 / w)


def _select(s: Symbolic, e: Any, idx: np.ndarray) -> Sym:
    return s.select(s.expr(e), idx)


def _sum_groups(s: Symbolic, e: Any, groups: np.ndarray, out_shape: tuple[int, ...]) -> Sym:
    x = s.expr(e)
    g, k = groups.shape
    S = sp.csr_matrix((np.ones(g * k), groups.ravel(), np.arange(0, g * k + 1, k)), shape=(g, x.size))
    return s.lin(sx_of(S), x, out_shape)


def _matmul_left(s: Symbolic, m: Any, e: Any) -> Sym:
    L, mnd = s.matrix(m)
    x = s.expr(e)
    rows, rest = L.size1(), x.shape[1:]
    if rest:
        L = _ca().kron(L, _ca().SX.eye(int(np.prod(rest))))
    return s.lin(L, x, ((rows,) + rest) if mnd == 2 else rest)


def _matmul_right(s: Symbolic, e: Any, m: Any) -> Sym:
    R, mnd = s.matrix(m)
    x = s.expr(e)
    p = R.size2()
    Rt = R.T if mnd == 2 else R
    out: tuple[int, ...]
    if len(x.shape) == 2:
        Rt = _ca().kron(_ca().SX.eye(x.shape[0]), Rt)
        out = (x.shape[0], p) if mnd == 2 else (x.shape[0],)
    else:
        out = (p,) if mnd == 2 else ()
    return s.lin(Rt, x, out)


def _join(s: Symbolic, how: Callable[[list[np.ndarray]], np.ndarray], *items: Any) -> Sym:
    nodes = [s.expr(i) for i in items]
    offsets = np.cumsum([0] + [n.size for n in nodes])
    # the entries one after the other over the union of their columns (as stack_flat), then how's selection
    cols, ca = union_sorted(*[n.cols for n in nodes]) if nodes else np.empty(0, np.int64), _ca()
    flat = Sym((int(offsets[-1]),), cols, ca.vertcat(*[_over(n, cols) for n in nodes]), ca.vertcat(*[n.d for n in nodes]))
    return s.select(flat, how([offsets[i] + np.arange(n.size).reshape(n.shape) for i, n in enumerate(nodes)]))


def block_diagonal(v: Any, T: int, k: int, n: int) -> Any:
    """The block-diagonal ``(T k, T n)`` ``SX`` of the ``T`` blocks ``(k, n)`` whose values ``v`` are row-major."""
    t, i, j = (a.ravel() for a in np.meshgrid(np.arange(T), np.arange(k), np.arange(n), indexing="ij"))
    pattern, order = _pattern(t * k + i, t * n + j, T * k, T * n)  # the nonzeros in CasADi's column-major order
    return _ca().SX(pattern, take(v, order))


def _batch_matmul(s: Symbolic, mats: Any, e: Any) -> Sym:
    shape, v = s.values(mats)
    return s.lin(block_diagonal(v, *shape), s.expr(e), (shape[0], shape[1]))


_RULES: dict[Any, Callable[..., Sym]] = {
    ops.add: _add, ops.scale: _scale, ops.elementwise: _elementwise, ops.divide: _divide, ops.select: _select,
    ops.sum_groups: _sum_groups, ops.matmul_left: _matmul_left, ops.matmul_right: _matmul_right, ops.join: _join,
    ops.batch_matmul_kernel: _batch_matmul, parameter_value: Symbolic.expr,
}

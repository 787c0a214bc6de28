r"""Affine expressions over decision variables, kept as sparse coefficient blocks.

An :class:`Expr` of shape ``s`` stands for the affine map

.. math:: e(x) = M\,x_{\mathrm{cols}} + d, \qquad M \in \mathbb{R}^{|s| \times k},

where ``cols`` are the (global, "virtual") column ids of the ``k`` scalar
decision variables it involves, ``M`` is a CSR matrix and ``d`` a dense
vector; the flat index of an entry of ``e`` is its row-major (C-order) index.
Only the columns an expression really uses are stored, so an operation on
``x[t]`` costs the size of ``x[t]``, not of the whole trajectory ``x``:
building a problem costs time linear in its size.

Data that changes between solves enters through :class:`Parameter`; an
expression that depends on one keeps a recipe (a closure over its operands)
and is re-evaluated, branch by branch, after a parameter changes.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

import numpy as np
import scipy.sparse as sp

from ..exceptions import DimensionError, InputError

__all__ = [
    "Expr",
    "Parameter",
    "as_expr",
    "concatenate",
    "vstack",
    "hstack",
    "stack",
    "expr_sum",
    "batch_matmul",
]

_COLUMN_BASE = [0]
_EPOCH = [0]  # bumped whenever a parameter value changes


def _new_columns(size: int) -> int:
    base = _COLUMN_BASE[0]
    _COLUMN_BASE[0] += size
    return base


class _Dense:
    """A parameter's current value: a dense array whose zero pattern must be kept."""

    __slots__ = ("a",)

    def __init__(self, a: np.ndarray):
        self.a = a


def _to_csr(m: Any) -> sp.csr_matrix:
    if isinstance(m, _Dense):
        a = np.atleast_2d(m.a)
        r, c = a.shape
        return sp.csr_matrix(
            (a.ravel().copy(), np.tile(np.arange(c), r), np.arange(0, r * c + 1, c)), shape=(r, c)
        )
    if sp.issparse(m):
        return sp.csr_matrix(m, dtype=np.float64)
    return sp.csr_matrix(np.atleast_2d(np.asarray(m, dtype=np.float64)))


def _num(m: Any) -> Any:
    """Plain numeric value of a constant operand (array or sparse matrix)."""
    if isinstance(m, _Dense):
        return m.a
    return m


def _comparisons() -> tuple[Any, Any, Any]:
    """``<=``, ``>=`` and ``==`` building constraints; shared by affine and nonlinear expressions."""

    def le(self: Any, other: Any) -> Any:
        from .constraints import make_constraint

        return make_constraint(self, other, "<=")

    def ge(self: Any, other: Any) -> Any:
        from .constraints import make_constraint

        return make_constraint(self, other, ">=")

    def eq(self: Any, other: Any) -> Any:
        from .constraints import make_constraint

        return make_constraint(self, other, "==")

    return le, ge, eq


class Expr:
    """An affine expression (see the module docstring for the representation).

    Attributes
    ----------
    shape : tuple of int
        Shape of the expression (``()``, ``(k,)`` or ``(r, c)``).
    cols : ndarray of int64, shape (k,)
        Sorted virtual column ids of the variables involved.
    M : scipy.sparse.csr_matrix, shape (size, k)
        Coefficients.
    const : ndarray, shape (size,)
        Constant part, row-major.
    """

    __array_ufunc__ = None  # make ``ndarray @ expr`` defer to ``expr.__rmatmul__``
    __array_priority__ = 1000
    __slots__ = ("shape", "cols", "M", "const", "_thunk", "_cache", "_epoch", "params", "identity", "__weakref__")

    def __init__(self, shape: tuple[int, ...], cols: np.ndarray, M: sp.csr_matrix, const: np.ndarray):
        self.shape = tuple(int(s) for s in shape)
        self.cols = cols
        self.M = M
        self.const = const
        self._thunk: Callable[[], Expr] | None = None
        self._cache: Expr | None = None
        self._epoch = -1
        self.params: frozenset[str] = frozenset()
        #: True when ``M`` is known to be the identity (a variable or an ordered slice of one)
        self.identity = False

    # ------------------------------------------------------------------ basics
    @property
    def size(self) -> int:
        """Number of scalar entries."""
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def ndim(self) -> int:
        """Number of dimensions."""
        return len(self.shape)

    @property
    def is_constant(self) -> bool:
        """True if the expression involves no decision variable."""
        return self.cols.size == 0

    @property
    def is_parametric(self) -> bool:
        """True if the expression depends on a :class:`Parameter`."""
        return self._thunk is not None

    def __repr__(self) -> str:
        kind = "constant" if self.is_constant else f"affine in {self.cols.size} scalars"
        par = f", parameters {sorted(self.params)}" if self.params else ""
        return f"Expr(shape={self.shape}, {kind}{par})"

    def __bool__(self) -> bool:
        raise TypeError("the truth value of an expression is undefined; compare it in qp.subject_to(...)")

    def __iter__(self) -> Any:
        # no implicit iteration: numpy and scipy would otherwise turn an expression into an object array
        raise TypeError("expressions are not iterable; index them (x[t]) instead")

    __hash__ = object.__hash__

    # ---------------------------------------------------------- arithmetic ops
    def __neg__(self) -> Expr:
        return _apply(_scale, self, -1.0)

    def __pos__(self) -> Expr:
        return self

    def __add__(self, other: Any) -> Any:
        if _is_nonlinear(other) or _is_quadratic(other):
            return NotImplemented
        return _apply(_add, self, _operand(other))

    def __radd__(self, other: Any) -> Any:
        if _is_nonlinear(other) or _is_quadratic(other):
            return NotImplemented
        return _apply(_add, _operand(other), self)

    def __sub__(self, other: Any) -> Any:
        if _is_nonlinear(other) or _is_quadratic(other):
            return NotImplemented
        return _apply(_add, self, _apply(_scale, _operand(other), -1.0))

    def __rsub__(self, other: Any) -> Any:
        if _is_nonlinear(other) or _is_quadratic(other):
            return NotImplemented
        return _apply(_add, _operand(other), _apply(_scale, self, -1.0))

    def __mul__(self, other: Any) -> Any:
        if isinstance(other, Expr) and not other.is_constant and not self.is_constant:
            raise InputError(
                f"the product of two expressions (shapes {self.shape} and {other.shape}) is not affine; "
                "use sqnorm(...) or quad(...) for quadratic terms"
            )
        if _is_nonlinear(other) or _is_quadratic(other):
            return NotImplemented
        return _apply(_elementwise, self, _operand(other))

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Expr:
        if isinstance(other, Expr) and not other.is_constant:
            raise InputError("division by an expression is not affine")
        o = _operand(other)
        return _apply(lambda e, c: _elementwise(e, 1.0 / _const_array(c)), self, o)

    def __matmul__(self, other: Any) -> Any:
        if _is_nonlinear(other):
            return NotImplemented
        if isinstance(other, Expr):
            if not other.is_constant and not self.is_constant:
                raise InputError(
                    f"`@` of two expressions (shapes {self.shape} and {other.shape}) is not affine; "
                    "use sqnorm(...) or quad(...) for quadratic terms"
                )
            if other.is_constant:
                return _apply(_matmul_right, self, other)
            return _apply(_matmul_left, self, other)
        return _apply(_matmul_right, self, _operand(other))

    def __rmatmul__(self, other: Any) -> Any:
        return _apply(_matmul_left, _operand(other), self)

    # --------------------------------------------------------- shape handling
    def __getitem__(self, key: Any) -> Expr:
        try:
            idx = np.arange(self.size).reshape(self.shape)[key]
        except IndexError as exc:
            raise DimensionError(f"index {key!r} is out of range for an expression of shape {self.shape}") from exc
        return _apply(_select, self, np.asarray(idx))

    @property
    def T(self) -> Expr:
        """Transpose (2-D expressions; 0-D and 1-D are returned unchanged)."""
        if self.ndim < 2:
            return self
        return _apply(_select, self, np.arange(self.size).reshape(self.shape).T)

    def reshape(self, *shape: Any) -> Expr:
        """Row-major reshape, as :func:`numpy.reshape`."""
        if len(shape) == 1 and isinstance(shape[0], (tuple, list)):
            shape = tuple(shape[0])
        try:
            idx = np.arange(self.size).reshape(shape)
        except ValueError as exc:
            raise DimensionError(f"cannot reshape an expression of shape {self.shape} into {shape}") from exc
        return _apply(_select, self, idx)

    def flatten(self) -> Expr:
        """Row-major flattening to shape ``(size,)``."""
        return self.reshape(self.size)

    def sum(self, axis: int | None = None) -> Expr:
        """Sum of the entries, over all axes or along ``axis``."""
        idx = np.arange(self.size).reshape(self.shape)
        if axis is None:
            groups = idx.reshape(1, -1)
            out_shape: tuple[int, ...] = ()
        else:
            if not -self.ndim <= axis < self.ndim:
                raise DimensionError(f"axis {axis} is out of range for an expression of shape {self.shape}")
            moved = np.moveaxis(idx, axis, -1)
            out_shape = moved.shape[:-1]
            groups = moved.reshape(-1, moved.shape[-1])
        return _apply(_sum_groups, self, groups, out_shape)

    # ----------------------------------------------------------- comparisons
    __le__, __ge__, __eq__ = _comparisons()
    __hash__ = object.__hash__

    def __lt__(self, other: Any) -> Any:
        raise TypeError("strict inequalities are not supported in a QP; use `<=`")

    def __gt__(self, other: Any) -> Any:
        raise TypeError("strict inequalities are not supported in a QP; use `>=`")

    def __ne__(self, other: Any) -> Any:  # type: ignore[override]
        raise TypeError("`!=` is not a convex constraint")


class Parameter:
    """Data that may change between solves (a target, a Jacobian, an initial state).

    Use it wherever a constant array is allowed; expressions that depend on it
    are re-evaluated on the next compile or solve after ``value`` changes,
    and the solver is updated in place (warm-started) when the sparsity
    structure allows it.

    Parameters
    ----------
    name : str
        Parameter name, unique within its problem.
    shape : int or tuple of int
        Shape of the value.
    value : array_like
        Initial value (finite).
    """

    __array_ufunc__ = None
    __array_priority__ = 1000

    def __init__(self, name: str, shape: Any, value: Any):
        self.name = name
        self.shape = as_shape(shape)
        self._value = self._validate(value)

    def _validate(self, value: Any) -> np.ndarray:
        from .._validation import check_finite

        arr = np.array(value, dtype=np.float64, copy=True)
        if arr.shape != self.shape:
            if arr.size == int(np.prod(self.shape)) and (arr.ndim <= 1 or 1 in arr.shape) and len(self.shape) <= 1:
                arr = arr.reshape(self.shape)
            else:
                raise DimensionError(f"parameter `{self.name}` has shape {self.shape}; got a value of shape {arr.shape}")
        check_finite(arr, f"parameter {self.name}")
        arr.setflags(write=False)
        return arr

    @property
    def value(self) -> np.ndarray:
        """Current value (read-only array)."""
        return self._value

    @value.setter
    def value(self, new: Any) -> None:
        self._value = self._validate(new)
        _EPOCH[0] += 1

    def __repr__(self) -> str:
        return f"Parameter({self.name!r}, shape={self.shape})"

    def _expr(self) -> Expr:
        return _apply(lambda v: _constant_expr(v.a), self)

    # arithmetic delegates to the constant expression of the parameter
    def __matmul__(self, other: Any) -> Any:
        if isinstance(other, Expr) and not other.is_constant:
            return _apply(_matmul_left, self, other)
        return self._expr() @ other

    def __rmatmul__(self, other: Any) -> Any:
        if isinstance(other, Expr) and not other.is_constant:
            return _apply(_matmul_right, other, self)
        return other @ self._expr()

    def __mul__(self, other: Any) -> Any:
        if isinstance(other, Expr):
            return _apply(_elementwise, other, self)
        return self._expr() * other

    __rmul__ = __mul__

    def __add__(self, other: Any) -> Any:
        return self._expr() + other

    def __radd__(self, other: Any) -> Any:
        return other + self._expr()

    def __sub__(self, other: Any) -> Any:
        return self._expr() - other

    def __rsub__(self, other: Any) -> Any:
        return other - self._expr()

    def __neg__(self) -> Expr:
        return -self._expr()

    def __getitem__(self, key: Any) -> Expr:
        return self._expr()[key]

    @property
    def T(self) -> Expr:
        """Transpose of the parameter, as an expression."""
        return self._expr().T

    def __le__(self, other: Any) -> Any:
        return self._expr() <= other

    def __ge__(self, other: Any) -> Any:
        return self._expr() >= other

    def __eq__(self, other: Any) -> Any:  # type: ignore[override]
        return self._expr() == other

    __hash__ = object.__hash__


# ------------------------------------------------------------------ internals
def _is_nonlinear(o: Any) -> bool:
    from .nonlinear import NonlinearExpr

    return isinstance(o, NonlinearExpr)


def _is_quadratic(o: Any) -> bool:
    from .quadratic import QuadExpr

    return isinstance(o, QuadExpr)


def _operand(o: Any) -> Any:
    """Normalise an operand: expressions and parameters stay, others become arrays/sparse."""
    if isinstance(o, (Expr, Parameter)):
        return o
    if sp.issparse(o):
        return o
    arr = np.asarray(o)
    if arr.dtype == object:
        raise TypeError(f"cannot use an object of type {type(o).__name__} in an expression")
    if np.iscomplexobj(arr):
        raise TypeError("complex data is not supported in expressions")
    arr = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)):
        raise InputError("constant data in an expression contains NaN or Inf")
    return arr


def _current(o: Any) -> Any:
    """Numeric value of an operand for the current parameter values."""
    if isinstance(o, Parameter):
        return _Dense(o.value)
    if isinstance(o, Expr) and o._thunk is not None:
        if o._epoch != _EPOCH[0]:
            o._cache = o._thunk()
            o._epoch = _EPOCH[0]
        return o._cache
    return o


def current(e: Expr) -> Expr:
    """The expression evaluated at the current parameter values (non-parametric)."""
    return _current(e)


def _params_of(o: Any) -> frozenset[str]:
    if isinstance(o, Parameter):
        return frozenset((o.name,))
    if isinstance(o, Expr):
        return o.params
    return frozenset()


def _apply(op: Callable[..., Expr], *operands: Any) -> Expr:
    """Apply ``op`` to the current operand values; keep the recipe if any operand is parametric."""
    out = op(*[_current(o) for o in operands])
    params = frozenset().union(*[_params_of(o) for o in operands])
    if params:
        res = Expr(out.shape, out.cols, out.M, out.const)
        res.params = params
        res._thunk = lambda: op(*[_current(o) for o in operands])
        res._cache = out
        res._epoch = _EPOCH[0]
        return res
    return out


def as_shape(shape: Any) -> tuple[int, ...]:
    """``n`` or ``(T, n)`` (any integer sequence) as a tuple of ints."""
    return tuple(int(s) for s in np.atleast_1d(np.asarray(shape)).ravel())


def _constant_expr(value: Any) -> Expr:
    value = _num(value)
    arr = value.toarray() if sp.issparse(value) else np.asarray(value, dtype=np.float64)
    return Expr(arr.shape, np.empty(0, np.int64), sp.csr_matrix((arr.size, 0)), arr.ravel().copy())


def as_expr(value: Any) -> Expr:
    """Return ``value`` as an :class:`Expr` (constants become constant expressions)."""
    if isinstance(value, Expr):
        return value
    if isinstance(value, Parameter):
        return value._expr()
    if isinstance(value, _Dense):
        return _constant_expr(value.a)
    return _constant_expr(_operand(value))


def _const_array(c: Any) -> np.ndarray:
    if isinstance(c, Expr):
        if not c.is_constant:
            raise InputError("expected a constant")
        return c.const.reshape(c.shape)
    c = _num(c)
    if sp.issparse(c):
        return c.toarray()
    return np.asarray(c, dtype=np.float64)


def _align(e1: Expr, e2: Expr) -> tuple[np.ndarray, sp.csr_matrix, sp.csr_matrix]:
    """Express two coefficient blocks over the union of their columns."""
    if e1.cols.size == e2.cols.size and np.array_equal(e1.cols, e2.cols):
        return e1.cols, e1.M, e2.M
    cols = _union(e1.cols, e2.cols)
    return cols, _remap(e1.M, np.searchsorted(cols, e1.cols), cols.size), _remap(
        e2.M, np.searchsorted(cols, e2.cols), cols.size
    )


def _csr(data: np.ndarray, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int],
         canonical: bool | None) -> sp.csr_matrix:
    out = sp.csr_matrix((data, indices, indptr), shape=shape)
    if canonical:  # known from the source: saves scipy an O(nnz) re-check in later operations
        out.has_sorted_indices = True
        out.has_canonical_format = True
    return out


def _union(*arrays: np.ndarray) -> np.ndarray:
    """Sorted union of sorted, duplicate-free integer arrays (sort + mask: no hashing)."""
    c = np.sort(np.concatenate(arrays), kind="stable")
    if c.size < 2:
        return c
    keep = np.empty(c.size, dtype=bool)
    keep[0] = True
    np.not_equal(c[1:], c[:-1], out=keep[1:])
    return c[keep]


def _remap(M: sp.csr_matrix, pos: np.ndarray, ncols: int) -> sp.csr_matrix:
    """Re-index columns through the increasing map ``pos`` (keeps canonical form)."""
    return _csr(M.data, pos[M.indices], M.indptr, (M.shape[0], ncols), getattr(M, "_has_canonical_format", None))


def _prune(cols: np.ndarray, M: sp.csr_matrix) -> tuple[np.ndarray, sp.csr_matrix]:
    """Drop columns that no row uses (keeps later operations proportional to the expression)."""
    if cols.size == 0:
        return cols, M
    used = np.flatnonzero(np.bincount(M.indices, minlength=cols.size))
    if used.size == cols.size:
        return cols, M
    pos = np.full(cols.size, -1, dtype=np.int64)
    pos[used] = np.arange(used.size)
    return cols[used], _remap(M, pos, used.size)


def _broadcast_rows(e: Expr, shape: tuple[int, ...], what: str) -> Expr:
    """Broadcast an expression to ``shape`` (numpy rules) by repeating rows."""
    if e.shape == tuple(shape):
        return e
    try:
        idx = np.broadcast_to(np.arange(e.size).reshape(e.shape), shape)
    except ValueError:
        raise DimensionError(f"cannot {what} expressions of shapes {e.shape} and {tuple(shape)}") from None
    return _select(e, np.ascontiguousarray(idx))


def _add(a: Any, b: Any) -> Expr:
    a, b = as_expr(a), as_expr(b)
    try:
        shape = np.broadcast_shapes(a.shape, b.shape)
    except ValueError:
        raise DimensionError(f"cannot add expressions of shapes {a.shape} and {b.shape}") from None
    a = _broadcast_rows(a, shape, "add")
    b = _broadcast_rows(b, shape, "add")
    if b.is_constant:
        return Expr(shape, a.cols, a.M, a.const + b.const)
    if a.is_constant:
        return Expr(shape, b.cols, b.M, a.const + b.const)
    cols, Ma, Mb = _align(a, b)
    return Expr(shape, cols, (Ma + Mb).tocsr(), a.const + b.const)


def _scale(e: Any, s: float) -> Expr:
    e = as_expr(e)
    return Expr(e.shape, e.cols, e.M * s, e.const * s)


def _elementwise(e: Expr, c: Any) -> Expr:
    c = _const_array(c)
    e = as_expr(e)
    if c.ndim == 0:
        return _scale(e, float(c))
    try:
        shape = np.broadcast_shapes(e.shape, c.shape)
    except ValueError:
        raise DimensionError(f"cannot multiply an expression of shape {e.shape} by an array of shape {c.shape}") from None
    e = _broadcast_rows(e, shape, "multiply")
    w = np.broadcast_to(c, shape).ravel()
    return Expr(shape, e.cols, (sp.diags(w) @ e.M).tocsr(), e.const * w)


def _identity_csr(k: int) -> sp.csr_matrix:
    ar = np.arange(k + 1)
    return _csr(np.ones(k), ar[:k].copy(), ar, (k, k), True)


def _select(e: Expr, idx: np.ndarray) -> Expr:
    flat = idx.ravel()
    if e.identity:
        # selecting entries of a variable: no sparse indexing, the result is a selection again
        if flat.size and np.all(flat[1:] > flat[:-1]):
            out = Expr(idx.shape, e.cols[flat], _identity_csr(flat.size), e.const[flat])
            out.identity = True
            return out
        uniq, inv = np.unique(flat, return_inverse=True)
        M = _csr(np.ones(flat.size), inv.ravel(), np.arange(flat.size + 1), (flat.size, uniq.size), True)
        return Expr(idx.shape, e.cols[uniq], M, e.const[flat])
    M = e.M[flat]
    cols, M = _prune(e.cols, M)
    return Expr(idx.shape, cols, M, e.const[flat])


def _sum_groups(e: Expr, groups: np.ndarray, out_shape: tuple[int, ...]) -> Expr:
    g, k = groups.shape
    S = sp.csr_matrix((np.ones(g * k), groups.ravel(), np.arange(0, g * k + 1, k)), shape=(g, e.size))
    return Expr(out_shape, e.cols, (S @ e.M).tocsr(), S @ e.const)


def _lin(L: sp.csr_matrix, e: Expr, shape: tuple[int, ...]) -> Expr:
    """``L @ e`` for a constant sparse ``L`` (``L`` itself when ``e``'s block is the identity)."""
    M = L.tocsr() if e.identity else (L @ e.M).tocsr()
    return Expr(shape, e.cols, M, L @ e.const)


def _matmul_operands(m: Any, e: Any) -> tuple[Any, Expr, int, tuple[int, ...]]:
    """Normalise the operands of ``@`` with a constant ``m``: ``(m, e, m.ndim, m.shape)``."""
    if isinstance(m, Expr):
        m = _const_array(m)
    e = as_expr(e)
    mnd = 2 if sp.issparse(m) else np.ndim(_num(m))
    mshape = m.shape if sp.issparse(m) else np.shape(_num(m))
    if e.ndim == 0 or mnd == 0:
        raise DimensionError("`@` needs at least 1-D operands; use `*` for scalars")
    return m, e, mnd, tuple(mshape)


def _matmul_left(m: Any, e: Expr) -> Expr:
    """``m @ e`` for a constant ``m`` (ndarray, sparse or parameter value)."""
    m, e, mnd, mshape = _matmul_operands(m, e)
    if mnd > 2:
        raise DimensionError(f"`@` with a {mnd}-D array is not supported; use batch_matmul for per-stage matrices")
    inner = e.shape[0]
    if mshape[-1] != inner:
        raise DimensionError(f"cannot compute matrix {tuple(mshape)} @ expression {e.shape}: inner dimensions differ")
    L = _to_csr(m)  # (k, inner) or (1, inner)
    rest = e.shape[1:]
    if rest:
        L = sp.kron(L, sp.identity(int(np.prod(rest)), format="csr"), format="csr")
    out = (mshape[0],) + rest if mnd == 2 else rest
    return _lin(L, e, out)


def _matmul_right(e: Expr, m: Any) -> Expr:
    """``e @ m`` for a constant ``m``."""
    m, e, mnd, mshape = _matmul_operands(m, e)
    if mnd > 2 or e.ndim > 2:
        raise DimensionError("`@` supports 1-D and 2-D operands only")
    inner = e.shape[-1]
    if mshape[0] != inner:
        raise DimensionError(f"cannot compute expression {e.shape} @ matrix {tuple(mshape)}: inner dimensions differ")
    R = _to_csr(m)
    Rt = (R.T if mnd == 2 else R).tocsr()  # (p, inner) or (1, inner)
    out: tuple[int, ...]
    if e.ndim == 2:
        Rt = sp.kron(sp.identity(e.shape[0], format="csr"), Rt, format="csr")
        out = (e.shape[0], mshape[1]) if mnd == 2 else (e.shape[0],)
    else:
        out = (mshape[1],) if mnd == 2 else ()
    return _lin(Rt, e, out)


def _stack_flat(exprs: Sequence[Expr]) -> Expr:
    """Vertically stack the flattened expressions (one block row each)."""
    cols = _union(*[e.cols for e in exprs]) if exprs else np.empty(0, np.int64)
    blocks = [_remap(e.M, np.searchsorted(cols, e.cols), cols.size) for e in exprs]
    M = sp.vstack(blocks, format="csr") if blocks else sp.csr_matrix((0, 0))
    const = np.concatenate([e.const for e in exprs])
    return Expr((const.size,), cols, M, const)


def _join(how: Callable[[list[np.ndarray]], np.ndarray], *items: Any) -> Expr:
    exprs = [as_expr(i) for i in items]
    offsets = np.cumsum([0] + [e.size for e in exprs])
    idx = [offsets[i] + np.arange(e.size).reshape(e.shape) for i, e in enumerate(exprs)]
    try:
        order = how(idx)
    except ValueError as exc:
        raise DimensionError(
            f"cannot join expressions of shapes {[e.shape for e in exprs]}: {exc}"
        ) from None
    return _select(_stack_flat(exprs), order)


def _joiner(items: Iterable[Any], how: Callable[[list[np.ndarray]], np.ndarray]) -> Expr:
    items = list(items)
    if not items:
        raise InputError("nothing to join: the sequence of expressions is empty")
    return _apply(lambda *xs: _join(how, *xs), *[_operand(i) for i in items])


def concatenate(items: Iterable[Any], axis: int = 0) -> Expr:
    """Concatenate expressions along an existing axis, as :func:`numpy.concatenate`."""
    return _joiner(items, lambda idx: np.concatenate(idx, axis=axis))


def vstack(items: Iterable[Any]) -> Expr:
    """Stack expressions row-wise, as :func:`numpy.vstack`."""
    return _joiner(items, np.vstack)


def hstack(items: Iterable[Any]) -> Expr:
    """Stack expressions column-wise, as :func:`numpy.hstack`."""
    return _joiner(items, np.hstack)


def stack(items: Iterable[Any], axis: int = 0) -> Expr:
    """Stack expressions along a new axis, as :func:`numpy.stack`."""
    return _joiner(items, lambda idx: np.stack(idx, axis=axis))


def expr_sum(items: Iterable[Any]) -> Any:
    """Sum of a sequence of expressions (affine, quadratic or nonlinear) in one pass."""
    items = list(items)
    if not items:
        return 0.0
    if all(isinstance(i, Expr) for i in items) and len({i.shape for i in items}) == 1 and not any(
        i.is_parametric for i in items
    ):
        shape = items[0].shape
        stacked = _stack_flat(items)
        n, k = len(items), items[0].size
        S = sp.csr_matrix((np.ones(n * k), np.arange(n * k).reshape(n, k).T.ravel(), np.arange(0, n * k + 1, n)), shape=(k, n * k))
        return _lin(S, stacked, shape)
    total = items[0]
    for i in items[1:]:
        total = total + i
    return total


def batch_matmul(mats: Any, e: Any) -> Expr:
    r"""Per-row matrix products: row ``t`` of the result is ``mats[t] @ e[t]``.

    The building block of time-varying dynamics :math:`A_t x_t` written once
    for a whole trajectory, with a block-diagonal coefficient.

    Parameters
    ----------
    mats : array_like, shape (T, k, n)
        One matrix per row of ``e``.
    e : Expr, shape (T, n)
        A trajectory expression.

    Returns
    -------
    Expr, shape (T, k)
    """
    return _apply(_batch_matmul, _operand(mats), as_expr(e) if not isinstance(e, Parameter) else e)


def _batch_matmul(mats: Any, e: Any) -> Expr:
    mats = np.asarray(_num(mats), dtype=np.float64)
    e = as_expr(e)
    if mats.ndim != 3 or e.ndim != 2 or mats.shape[0] != e.shape[0] or mats.shape[2] != e.shape[1]:
        raise DimensionError(
            f"batch_matmul needs matrices (T, k, n) and an expression (T, n); got {mats.shape} and {e.shape}"
        )
    T, k, n = mats.shape
    # block-diagonal CSR built directly: row (t, i) holds mats[t, i, :] in columns t*n .. t*n+n-1
    indices = np.broadcast_to(np.arange(T)[:, None, None] * n + np.arange(n), (T, k, n)).ravel()
    L = _csr(mats.ravel().copy(), indices, np.arange(0, T * k * n + 1, n), (T * k, T * n), True)
    return _lin(L, e, (T, k))

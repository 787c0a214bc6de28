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

import functools
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from ..exceptions import DimensionError, InputError, UsageError
from .columns import MARK, renumbering_of
from .numpy_functions import expression_array_function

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

def comparisons() -> tuple[Any, Any, Any]:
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
    #: ``np.sum(e)`` is ``e.sum()``; other numpy functions raise a UsageError saying what to write
    __array_function__ = expression_array_function
    __slots__ = ("shape", "cols", "M", "const", "_thunk", "_cache", "_key", "params", "identity", "op", "operands",
                 "__weakref__")

    def __init__(self, shape: tuple[int, ...], cols: np.ndarray, M: sp.csr_matrix, const: np.ndarray):
        self.shape = tuple(int(s) for s in shape)
        self.cols = cols
        self.M = M
        self.const = const
        self._thunk: Callable[[], Expr] | None = None
        self._cache: Expr | None = None
        self._key: tuple[int, ...] = ()
        #: the parameters the expression depends on (their versions key its cached value)
        self.params: tuple[Parameter, ...] = ()
        #: True when ``M`` is known to be the identity (a variable or an ordered slice of one)
        self.identity = False
        #: for a parametric expression: the kernel and its operands (the recipe, read by :mod:`.symbolic`)
        self.op: Callable[..., Expr] | None = None
        self.operands: tuple[Any, ...] = ()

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
        par = f", parameters {sorted(p.name for p in self.params)}" if self.params else ""
        return f"Expr(shape={self.shape}, {kind}{par})"

    def __bool__(self) -> bool:
        raise UsageError("the truth value of an expression is undefined; compare it in qp.subject_to(...)")

    def __iter__(self) -> Any:
        # no implicit iteration: numpy and scipy would otherwise turn an expression into an object array
        raise UsageError("expressions are not iterable; index them (x[t]) instead")

    __hash__ = object.__hash__

    def __reduce_ex__(self, protocol: Any) -> Any:
        """Pickled (and deep-copied) with the mark of its ids (:mod:`qpcontrol.qp.columns`).

        They are renumbered at a load in another process, or in a deep copy of its problem.
        """
        state = {k: getattr(self, k) for k in _slots(type(self)) if hasattr(self, k)}
        return (_restore, (type(self), MARK, state))

    # ---------------------------------------------------------- arithmetic ops
    def __neg__(self) -> Expr:
        return apply_op(scale, self, -1.0)

    def __pos__(self) -> Expr:
        return self

    def __add__(self, other: Any) -> Any:
        if is_nonlinear_expr(other) or is_quadratic_expr(other):
            return NotImplemented
        return apply_op(add, self, operand(other))

    def __radd__(self, other: Any) -> Any:
        if is_nonlinear_expr(other) or is_quadratic_expr(other):
            return NotImplemented
        return apply_op(add, operand(other), self)

    def __sub__(self, other: Any) -> Any:
        if is_nonlinear_expr(other) or is_quadratic_expr(other):
            return NotImplemented
        return apply_op(add, self, apply_op(scale, operand(other), -1.0))

    def __rsub__(self, other: Any) -> Any:
        if is_nonlinear_expr(other) or is_quadratic_expr(other):
            return NotImplemented
        return apply_op(add, operand(other), apply_op(scale, self, -1.0))

    def __mul__(self, other: Any) -> Any:
        if isinstance(other, Expr) and not other.is_constant and not self.is_constant:
            raise InputError(
                f"the product of two expressions (shapes {self.shape} and {other.shape}) is not affine; "
                "use sqnorm(...) or quad(...) for quadratic terms"
            )
        if is_nonlinear_expr(other) or is_quadratic_expr(other):
            return NotImplemented
        if self.is_constant and isinstance(other, Expr) and not other.is_constant:
            return apply_op(elementwise, other, self)  # c[0] * x[0]: the constant is the factor
        return apply_op(elementwise, self, operand(other))

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Expr:
        if isinstance(other, Expr) and not other.is_constant:
            raise InputError("division by an expression is not affine")
        o = operand(other)
        if not isinstance(o, (Expr, Parameter)) and not sp.issparse(o) and np.any(np.asarray(o) == 0):
            raise InputError("division of an expression by zero")
        return apply_op(divide, self, o)

    def __rtruediv__(self, other: Any) -> Expr:
        if not self.is_constant:
            raise InputError("division by an expression is not affine")
        return as_expr(other) / self  # a constant (a parameter's value) in the denominator

    def __pow__(self, k: Any) -> Expr:
        """An integer power of a constant (parametric) expression, as products: ``s ** 2`` is ``s * s``."""
        if not self.is_constant:
            raise InputError("a power of an expression of variables is not affine; use sqnorm(...) or quad(...) "
                             "for quadratic terms")
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            raise UsageError(f"only integer powers of a parameter are supported (as products); got the power {k!r}: "
                             "declare a parameter holding the value instead (qp.parameter(...))")
        n, out, square = abs(int(k)), None, self
        while n:  # by squaring: a short recipe
            if n & 1:
                out = square if out is None else out * square
            n >>= 1
            if n:
                square = square * square
        if out is None:  # s ** 0
            return as_expr(np.ones(self.shape))
        return out if k > 0 else 1.0 / out

    def __rpow__(self, other: Any) -> Any:
        raise UsageError("a power with a parameter or expression as the exponent is not supported; declare a "
                         "parameter holding the value instead (qp.parameter(...))")

    def __matmul__(self, other: Any) -> Any:
        if is_nonlinear_expr(other):
            return NotImplemented
        if isinstance(other, Expr):
            if not other.is_constant and not self.is_constant:
                raise InputError(
                    f"`@` of two expressions (shapes {self.shape} and {other.shape}) is not affine; "
                    "use sqnorm(...) or quad(...) for quadratic terms"
                )
            if other.is_constant:
                return apply_op(matmul_right, self, other)
            return apply_op(matmul_left, self, other)
        return apply_op(matmul_right, self, operand(other))

    def __rmatmul__(self, other: Any) -> Any:
        return apply_op(matmul_left, operand(other), self)

    # --------------------------------------------------------- shape handling
    def __getitem__(self, key: Any) -> Expr:
        try:
            idx = np.arange(self.size).reshape(self.shape)[key]
        except IndexError as exc:
            raise DimensionError(f"index {key!r} is out of range for an expression of shape {self.shape}") from exc
        return apply_op(select, self, np.asarray(idx))

    @property
    def T(self) -> Expr:
        """Transpose (2-D expressions; 0-D and 1-D are returned unchanged)."""
        if self.ndim < 2:
            return self
        return apply_op(select, self, np.arange(self.size).reshape(self.shape).T)

    def reshape(self, *shape: Any) -> Expr:
        """Row-major reshape, as :func:`numpy.reshape`."""
        if len(shape) == 1 and isinstance(shape[0], (tuple, list)):
            shape = tuple(shape[0])
        try:
            idx = np.arange(self.size).reshape(shape)
        except ValueError as exc:
            raise DimensionError(f"cannot reshape an expression of shape {self.shape} into {shape}") from exc
        return apply_op(select, self, idx)

    def flatten(self) -> Expr:
        """Row-major flattening to shape ``(size,)``."""
        return self.reshape(self.size)

    def sum(self, axis: int | None = None) -> Expr:
        """Sum of the entries, over all axes or along ``axis`` (also reached by ``np.sum(e, axis)``)."""
        if axis is not None and (isinstance(axis, (bool, np.bool_)) or not isinstance(axis, (int, np.integer))):
            raise UsageError(f"`axis` must be None or an integer; got {axis!r}")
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
        return apply_op(sum_groups, self, groups, out_shape)

    # ----------------------------------------------------------- comparisons
    __le__, __ge__, __eq__ = comparisons()
    __hash__ = object.__hash__

    def __lt__(self, other: Any) -> Any:
        raise UsageError("strict inequalities are not supported in a QP; use `<=`")

    def __gt__(self, other: Any) -> Any:
        raise UsageError("strict inequalities are not supported in a QP; use `>=`")

    def __ne__(self, other: Any) -> Any:  # type: ignore[override]
        raise UsageError("`!=` is not a convex constraint")



# ------------------------------------------------------------------ internals
_SLOTS: dict[Any, tuple[str, ...]] = {}


def _slots(cls: Any) -> tuple[str, ...]:
    """The slots of ``cls`` and its bases that hold state."""
    got = _SLOTS.get(cls)
    if got is None:
        got = _SLOTS[cls] = tuple(k for c in cls.__mro__ for k in getattr(c, "__slots__", ()) if k != "__weakref__")
    return got


def _restore(cls: Any, mark: Any, state: dict[str, Any]) -> Expr:
    """An unpickled (or copied) expression, its ids renumbered as its load or copy says."""
    r = renumbering_of(mark)
    obj = cls.__new__(cls)
    for k, v in state.items():
        if k == "cols":
            v = r.cols(v)
        elif k == "base":
            v = r.base(v)
        setattr(obj, k, v)
    return obj


def is_nonlinear_expr(o: Any) -> bool:
    from .nonlinear import NonlinearExpr

    return isinstance(o, NonlinearExpr)


def is_quadratic_expr(o: Any) -> bool:
    from .quadratic import QuadExpr

    return isinstance(o, QuadExpr)


def operand(o: Any) -> Any:
    """Normalise an operand: expressions and parameters stay, others become real finite arrays/sparse matrices."""
    if isinstance(o, (Expr, Parameter)):
        return o
    if sp.issparse(o):
        if np.iscomplexobj(o.data):
            raise InputError(f"complex data is not supported in expressions; got a sparse matrix of dtype {o.dtype}")
        if o.dtype == object or not np.all(np.isfinite(o.data)):
            raise InputError(f"a sparse operand of shape {o.shape} contains NaN, Inf or non-numeric entries")
        return o
    try:
        arr = np.asarray(o)
    except ValueError:  # ragged nesting, [[1, 2], [3]]
        raise DimensionError(f"constant data in an expression must be a rectangular array; got nested sequences "
                             f"whose rows differ in length ({type(o).__name__})") from None
    if arr.dtype == object or arr.dtype.kind in "USV":
        raise InputError(f"cannot use an object of type {type(o).__name__} in an expression; expected numeric data")
    if np.iscomplexobj(arr):
        raise InputError(f"complex data is not supported in expressions; got dtype {arr.dtype}")
    arr = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(arr)):
        raise InputError("constant data in an expression contains NaN or Inf")
    return arr


def current_value(o: Any) -> Any:
    """Numeric value of an operand for the current parameter values."""
    if isinstance(o, Parameter):
        return Dense(o.value)
    if isinstance(o, Expr) and o._thunk is not None:
        if evaluating_at.get() is not None:  # an answer's own values (values_at): recomputed, not cached
            return o._thunk()
        key = tuple(p.version for p in o.params)
        if key != o._key:
            o._cache = o._thunk()
            o._key = key
        return o._cache
    return o


def current(e: Expr) -> Expr:
    """The expression evaluated at the current parameter values (non-parametric)."""
    return current_value(e)


def params_of(o: Any) -> tuple[Parameter, ...]:
    """The parameters an operand depends on."""
    if isinstance(o, Parameter):
        return (o,)
    if isinstance(o, Expr):
        return o.params
    return ()


def apply_op(op: Callable[..., Expr], *operands: Any) -> Expr:
    """Apply ``op`` to the current operand values; keep the recipe if any operand is parametric.

    An overflow in a product of large data gives ``inf`` silently (no numpy warning, which ``-W error`` would turn
    into the exception): the compile's checks then name the non-finite number of the program.
    """
    values = [current_value(o) for o in operands]
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        out = op(*values)
    params = tuple(dict.fromkeys(p for o in operands for p in params_of(o)))
    if params:
        res = Expr(out.shape, out.cols, out.M, out.const)
        res.params = params
        res._thunk = functools.partial(_recompute, op, operands)  # a module-level function: the recipe pickles
        res._cache = out
        res._key = tuple(p.version for p in params)
        res.op = op
        res.operands = operands
        return res
    return out


def _recompute(op: Callable[..., Expr], operands: tuple[Any, ...]) -> Expr:
    """The kernel ``op`` on the current values of its operands (a parametric expression's recipe)."""
    values = [current_value(o) for o in operands]
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        return op(*values)


def as_shape(shape: Any) -> tuple[int, ...]:
    """``n`` or ``(T, n)`` (an integer or a sequence of integers) as a tuple of ints.

    Raises
    ------
    InputError
        If an entry is not an integer (``2.7``, ``"3"``, ``True``).
    """
    items = list(shape) if isinstance(shape, (tuple, list, np.ndarray)) else [shape]
    out = []
    for s in items:
        if isinstance(s, (bool, np.bool_)) or not isinstance(s, (int, np.integer)):
            raise InputError(f"a shape must be an integer or a sequence of integers; got {shape!r}")
        out.append(int(s))
    return tuple(out)


def constant_expr(value: Any) -> Expr:
    """A constant expression holding ``value``."""
    value = numeric(value)
    arr = value.toarray() if sp.issparse(value) else np.asarray(value, dtype=np.float64)
    return Expr(arr.shape, np.empty(0, np.int64), sp.csr_matrix((arr.size, 0)), arr.ravel().copy())


def as_expr(value: Any) -> Expr:
    """Return ``value`` as an :class:`Expr` (constants become constant expressions)."""
    if isinstance(value, Expr):
        return value
    if isinstance(value, Parameter):
        return value.expression()
    if isinstance(value, Dense):
        return constant_expr(value.a)
    return constant_expr(operand(value))


def const_array(c: Any) -> np.ndarray:
    if isinstance(c, Expr):
        if not c.is_constant:
            raise InputError("expected a constant")
        return c.const.reshape(c.shape)
    c = numeric(c)
    if sp.issparse(c):
        return c.toarray()
    return np.asarray(c, dtype=np.float64)



# the kernels and the parameter class use Expr: imported last, once Expr exists
from .affine_ops import (  # noqa: E402
    add, batch_matmul, concatenate, divide, elementwise, expr_sum, hstack, matmul_left, matmul_right, scale, select,
    stack, sum_groups, vstack,
)
from .parameters import Parameter, evaluating_at  # noqa: E402
from .sparse_ops import Dense, numeric  # noqa: E402

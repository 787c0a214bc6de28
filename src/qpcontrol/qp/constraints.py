r"""Constraints ``lo <= e(x) <= hi`` built from comparisons of expressions.

Every constraint is stored in the double-sided form

.. math:: \mathrm{lo} \le e(x) \le \mathrm{hi},

with ``lo = -inf`` or ``hi = +inf`` for one-sided ones and ``lo = hi`` for
equalities.  The chained comparison ``lo <= e <= hi`` is supported: Python
evaluates it as ``(lo <= e) and (e <= hi)``, so the first half is kept aside
when its truth value is asked for and merged into the second half when that
is a comparison of the very same expression on the same line.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import DimensionError, InputError
from .expressions import Expr, Parameter, _current, as_expr

__all__ = ["Constraint", "make_constraint", "between"]

_PENDING: list[Any] = [None]  # (constraint, frame id, line) of a half chained comparison


class Constraint:
    """One named constraint ``lo <= expr <= hi`` (see the module docstring).

    Attributes
    ----------
    expr : Expr or NonlinearExpr
        The constrained expression.
    lo, hi : constant operands or None
        Bounds (numbers, arrays or :class:`Parameter`); ``None`` means unbounded.
    name : str or None
        Name under which its dual value is read from a solution.
    """

    def __init__(self, expr: Any, lo: Any, hi: Any, name: str | None = None):
        self.expr = expr
        self.lo = lo
        self.hi = hi
        self.name = name

    @property
    def kind(self) -> str:
        """``"eq"`` for equalities, ``"ineq"`` otherwise."""
        return "eq" if self.lo is not None and self.lo is self.hi else "ineq"

    @property
    def shape(self) -> tuple[int, ...]:
        """Shape of the constrained expression."""
        return self.expr.shape

    def named(self, name: str) -> Constraint:
        """Return this constraint with a name."""
        self.name = name
        return self

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Current numeric bounds, broadcast to the expression's flat size."""
        return _bound_array(self.lo, self.shape, -np.inf, self), _bound_array(self.hi, self.shape, np.inf, self)

    def __bool__(self) -> bool:
        # Only reached in a chained comparison (or an explicit `if c:`).
        f = sys._getframe(1)
        _PENDING[0] = (self, id(f), f.f_lineno)
        return True

    def __repr__(self) -> str:
        return f"Constraint({self.name or 'unnamed'}, shape={self.shape}, {self.kind})"


def _bound_array(b: Any, shape: tuple[int, ...], default: float, c: Constraint) -> np.ndarray:
    size = int(np.prod(shape, dtype=np.int64))
    if b is None:
        return np.full(size, default)
    v = _current(b)
    if isinstance(v, Expr):
        arr = v.const.reshape(v.shape)
    elif hasattr(v, "a"):
        arr = v.a
    else:
        arr = np.asarray(v, dtype=np.float64)
    try:
        return np.broadcast_to(arr, shape).ravel().astype(np.float64)
    except ValueError:
        raise DimensionError(
            f"constraint {c.name or ''}: bound of shape {np.shape(arr)} does not match the expression of shape {shape}"
        ) from None


def _has_vars(o: Any) -> bool:
    from .nonlinear import NonlinearExpr

    if isinstance(o, NonlinearExpr):
        return True
    return isinstance(o, Expr) and not o.is_constant


def _constant_operand(o: Any) -> Any:
    """A bound: numbers/arrays stay arrays, parameters stay parameters, constant exprs are kept."""
    if isinstance(o, (Parameter, Expr)):
        return o
    if sp.issparse(o):
        o = o.toarray()
    arr = np.asarray(o)
    if arr.dtype == object or np.iscomplexobj(arr):
        raise TypeError(f"a bound must be real numeric data; got {arr.dtype}")
    return arr.astype(np.float64)  # +-inf allowed (no bound); NaN is rejected by subject_to


def make_constraint(left: Any, right: Any, op: str) -> Constraint:
    """Build the constraint ``left op right`` (``op`` in ``<=``, ``>=``, ``==``)."""
    from .quadratic import QuadExpr

    if isinstance(left, QuadExpr) or isinstance(right, QuadExpr):
        raise InputError("quadratic constraints are not supported; only affine (or casadi-nonlinear) constraints")
    pending = _PENDING[0]
    _PENDING[0] = None
    if op == ">=":
        left, right, op = right, left, "<="
    if op == "==":
        if not _has_vars(left) and not _has_vars(right):
            raise InputError("a constraint must involve at least one variable")
        if not _has_vars(right):
            b = _constant_operand(right)
            return Constraint(left, b, b)
        if not _has_vars(left):
            b = _constant_operand(left)
            return Constraint(right, b, b)
        return Constraint(left - right, 0.0, 0.0)
    # left <= right
    if not _has_vars(left) and not _has_vars(right):
        raise InputError("a constraint must involve at least one variable")
    if _has_vars(left) and not _has_vars(right):
        c = Constraint(left, None, _constant_operand(right))
    elif _has_vars(right) and not _has_vars(left):
        c = Constraint(right, _constant_operand(left), None)
    else:
        c = Constraint(left - right, None, 0.0)
    if pending is not None:
        prev, fid, line = pending
        f = sys._getframe(2)
        if id(f) == fid and f.f_lineno == line and prev.expr is c.expr:
            lo = prev.lo if prev.lo is not None else c.lo
            hi = prev.hi if prev.hi is not None else c.hi
            if (prev.lo is None) != (c.lo is None):
                return Constraint(c.expr, lo, hi)
    return c


def between(lo: Any, expr: Any, hi: Any) -> Constraint:
    """The double-sided constraint ``lo <= expr <= hi`` (same as the chained comparison)."""
    e = expr if not isinstance(expr, Parameter) else as_expr(expr)
    if not _has_vars(e):
        raise InputError("between(): the middle argument must involve a variable")
    return Constraint(e, _constant_operand(lo), _constant_operand(hi))

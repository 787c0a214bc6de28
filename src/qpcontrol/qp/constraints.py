r"""Constraints ``lo <= e(x) <= hi`` built from comparisons of expressions.

Every constraint is stored in the double-sided form

.. math:: \mathrm{lo} \le e(x) \le \mathrm{hi},

with ``lo = -inf`` or ``hi = +inf`` for one-sided ones and ``lo = hi`` for
equalities.  A constraint has no truth value (``bool(x == y)``, ``x in [y]``
and ``if x <= 1:`` raise :class:`~qpcontrol.exceptions.UsageError`, as in
cvxpy), so no comparison is ever silently dropped.  Python evaluates the
chained comparison ``lo <= e <= hi`` as ``(lo <= e) and (e <= hi)``, which
needs that truth value: write the double-sided constraint as
:func:`between` ``(lo, e, hi)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import DimensionError, InputError, UsageError
from .expressions import Expr, as_expr, current_value
from .parameters import Parameter

__all__ = ["Constraint", "make_constraint", "between"]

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

    def bounds(self, label: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Current numeric bounds, broadcast to the expression's flat size.

        Raises
        ------
        DimensionError
            If a bound does not broadcast to the expression, naming the constraint (``label``, else its name).
        """
        label = label or self.name or "(unnamed)"
        return _bound_array(self.lo, self.shape, -np.inf, label), _bound_array(self.hi, self.shape, np.inf, label)

    def __bool__(self) -> bool:
        raise UsageError(
            "a constraint has no truth value; pass it to qp.subject_to(...). A chained comparison "
            "`lo <= e <= hi` needs one: write between(lo, e, hi) instead"
        )

    def __repr__(self) -> str:
        return f"Constraint({self.name or 'unnamed'}, shape={self.shape}, {self.kind})"


def _bound_array(b: Any, shape: tuple[int, ...], default: float, label: str) -> np.ndarray:
    size = int(np.prod(shape, dtype=np.int64))
    if b is None:
        return np.full(size, default)
    v = current_value(b)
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
            f"constraint {label!r}: a bound of shape {np.shape(arr)} does not match the expression of shape {shape}"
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
        raise InputError(f"a bound must be real numeric data; got {arr.dtype}")
    return arr.astype(np.float64)  # +-inf allowed (no bound); NaN is rejected by subject_to


def make_constraint(left: Any, right: Any, op: str) -> Constraint:
    """Build the constraint ``left op right`` (``op`` in ``<=``, ``>=``, ``==``)."""
    from .quadratic import QuadExpr

    if isinstance(left, QuadExpr) or isinstance(right, QuadExpr):
        raise InputError("quadratic constraints are not supported; only affine (or casadi-nonlinear) constraints")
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
        return Constraint(left, None, _constant_operand(right))
    if _has_vars(right) and not _has_vars(left):
        return Constraint(right, _constant_operand(left), None)
    return Constraint(left - right, None, 0.0)


def between(lo: Any, expr: Any, hi: Any) -> Constraint:
    """The double-sided constraint ``lo <= expr <= hi``.

    Raises
    ------
    InputError
        If ``expr`` involves no variable, or a bound is not real numeric data.
    """
    e = expr if not isinstance(expr, Parameter) else as_expr(expr)
    if not _has_vars(e):
        raise InputError("between(): the middle argument must involve a variable")
    return Constraint(e, _constant_operand(lo), _constant_operand(hi))

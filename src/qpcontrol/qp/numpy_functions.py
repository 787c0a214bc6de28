"""What numpy's functions do with the DSL's expressions (numpy's ``__array_function__`` protocol).

Without it, numpy turns an expression into a 0-d object array and answers
with something silently wrong (``np.mean(x)`` returned ``x``, ``np.dot(a, x)``
an object array of expressions) or with a raw ``TypeError``.  Instead:

* ``np.sum(e)`` and ``np.sum(e, axis)`` are :meth:`Expr.sum <qpcontrol.qp.expressions.Expr.sum>`,
  exactly; ``np.shape``, ``np.ndim`` and ``np.size`` read the expression's shape;
* every other numpy function raises :class:`~qpcontrol.exceptions.UsageError`
  naming the function and what to write instead.

Ufuncs (``np.add``, ``np.exp``, ...) are refused by numpy itself, since the
expressions set ``__array_ufunc__ = None`` (which makes ``ndarray @ expr``
defer to ``expr.__rmatmul__``).
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from ..exceptions import UsageError

__all__ = ["expression_array_function", "objective_array_function"]

_OPERATORS = "the expression's operators and methods (`+`, `-`, `*` by a constant, `A @ x`, `x[...]`, `.T`, " \
             "`.reshape(...)`, `.sum()`)"

#: what to write instead, by numpy function name
_INSTEAD: dict[str, str] = {
    "dot": "write `A @ x` (or `a @ x` for a vector a)",
    "matmul": "write `A @ x`",
    "inner": "write `a @ x`",
    "vdot": "write `a @ x`",
    "tensordot": "write `A @ x`, or qpcontrol.qp.batch_matmul for stacked products",
    "einsum": "write `A @ x`, or qpcontrol.qp.batch_matmul for stacked products",
    "mean": "write `x.sum() / x.size`",
    "average": "write `w @ x / w.sum()` with constant weights w",
    "concatenate": "use qpcontrol.qp.concatenate",
    "vstack": "use qpcontrol.qp.vstack",
    "hstack": "use qpcontrol.qp.hstack",
    "stack": "use qpcontrol.qp.stack",
    "transpose": "write `x.T`",
    "reshape": "write `x.reshape(...)`",
    "ravel": "write `x.flatten()`",
    "norm": "use sqnorm(e, W) for the squared norm e'We",
    "cumsum": "write the partial sums with `x[:k].sum()`, or `L @ x` with a constant lower-triangular L of ones",
    "diff": "write `x[1:] - x[:-1]`",
    "trace": "write the sum of the diagonal entries, `sum(X[i, i] for i in range(n))`",
}


def _qualified(func: Callable[..., Any]) -> str:
    """``np.mean``, ``np.linalg.norm``: the function as the user spelled it."""
    module = str(getattr(func, "__module__", "numpy") or "numpy")
    module = "np" + module.removeprefix("numpy") if module.startswith("numpy") else module
    return f"{module}.{getattr(func, '__name__', repr(func))}"


def _refuse(func: Callable[..., Any], what: str) -> UsageError:
    name = getattr(func, "__name__", repr(func))
    hint = _INSTEAD.get(name, f"use {_OPERATORS} or qpcontrol's functions (concatenate, vstack, hstack, stack, "
                              "expr_sum, sqnorm, quad)")
    return UsageError(f"`{_qualified(func)}` does not apply to {what}; {hint}")


def _np_sum(a: Any, axis: Any = None, dtype: Any = None, out: Any = None, keepdims: Any = False,
            initial: Any = None, where: Any = None) -> Any:
    """``np.sum`` of an expression: :meth:`Expr.sum` for ``axis`` (``None`` or an integer) only."""
    if dtype is not None or out is not None or keepdims is not False or initial is not None or where is not None:
        raise UsageError("`np.sum(expr)` takes only `axis` (None or an integer); dtype, out, keepdims, initial "
                         "and where do not apply to an expression")
    return a.sum(axis)


def expression_array_function(self: Any, func: Callable[..., Any], types: Any, args: tuple[Any, ...],
                              kwargs: dict[str, Any]) -> Any:
    """``Expr.__array_function__``: ``np.sum``, ``np.shape``, ``np.ndim``, ``np.size``; a UsageError otherwise."""
    if args and args[0] is self:
        if func is np.sum:
            return _np_sum(*args, **kwargs)
        if func is np.shape and len(args) == 1 and not kwargs:
            return self.shape
        if func is np.ndim and len(args) == 1 and not kwargs:
            return self.ndim
        if func is np.size and len(args) == 1 and not kwargs:
            return self.size
    raise _refuse(func, "qpcontrol expressions (they are affine maps of the decision variables, not arrays)")


def objective_array_function(self: Any, func: Callable[..., Any], types: Any, args: tuple[Any, ...],
                             kwargs: dict[str, Any]) -> Any:
    """``QuadExpr.__array_function__``: an objective is a scalar; numpy functions do not apply to it."""
    raise UsageError(f"`{_qualified(func)}` does not apply to a quadratic objective; "
                     "add objectives with `+` (Python's built-in sum works too) and scale them by a number")

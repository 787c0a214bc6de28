"""Parameters: data that may change between solves without rebuilding the problem."""

from __future__ import annotations

from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any, Iterator

import numpy as np

from .._validation import check_finite
from ..exceptions import DimensionError, InputError
from . import affine_ops as ops
from .expressions import Expr, apply_op, as_expr, as_shape, constant_expr

__all__ = ["Parameter", "parameter_value", "values_at", "evaluating_at", "plain_values"]

#: ``id(parameter) -> value`` while an answer is evaluated with its solve's values (:func:`values_at`)
evaluating_at: ContextVar[dict[int, np.ndarray] | None] = ContextVar("qpcontrol_values_at", default=None)


@contextmanager
def values_at(values: dict[int, np.ndarray]) -> Iterator[None]:
    """Read the parameters ``id(p) -> value`` as these values inside the block, in this thread (or task) only.

    Nothing is assigned: versions, caches and other threads see the live values.  Expressions evaluated
    inside the block are recomputed from their recipes (:func:`~qpcontrol.qp.expressions.current_value`).
    """
    token = evaluating_at.set(values)
    try:
        yield
    finally:
        evaluating_at.reset(token)


def parameter_value(v: Any) -> Expr:
    """The kernel of :meth:`Parameter.expression`: the current value (a ``Dense``) as a constant expression."""
    return constant_expr(v.a)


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
        self.size = int(np.prod(self.shape, dtype=np.int64))
        self._value: np.ndarray = self.validate(value)
        #: bumped on every change of value: expressions and compiled problems key their caches on it
        self.version = 0
        #: its problem's lock (:mod:`qpcontrol.qp.guard`): ``p.value = ...`` waits for a solve in another thread
        self._lock: Any = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickled without its problem's lock (the unpickled problem gives it its own)."""
        return {**self.__dict__, "_lock": None}

    def validate(self, value: Any) -> np.ndarray:
        """A checked read-only float copy of ``value`` in this parameter's shape (nothing is changed)."""
        if type(value) is np.ndarray and value.dtype == np.float64 and value.shape == self.shape:
            arr = value.copy()  # the control-loop case: no conversion, one copy
        else:
            raw = value if type(value) is np.ndarray else np.asarray(value)
            if raw.dtype.kind not in "biuf" and (raw.dtype == object or raw.dtype.kind in "USV" or np.iscomplexobj(raw)):
                raise InputError(f"parameter `{self.name}` must be real numeric data; got dtype {raw.dtype}")
            arr = np.array(raw, dtype=np.float64, copy=True)
            if arr.shape != self.shape:
                if arr.size == int(np.prod(self.shape)) and (arr.ndim <= 1 or 1 in arr.shape) and len(self.shape) <= 1:
                    arr = arr.reshape(self.shape)
                else:
                    raise DimensionError(f"parameter `{self.name}` has shape {self.shape}; got a value of shape {arr.shape}")
        if not np.isfinite(arr).all():
            check_finite(arr, f"parameter {self.name}")
        arr.flags.writeable = False
        return arr

    @property
    def value(self) -> np.ndarray:
        """Current value (read-only array); inside :func:`values_at`, the value given there."""
        at = evaluating_at.get()
        if at is not None:
            hit = at.get(id(self))
            if hit is not None:
                return hit
        return self._value

    @value.setter
    def value(self, new: Any) -> None:
        checked = self.validate(new)
        lock = self.__dict__.get("_lock")  # (absent in a parameter pickled before it had one)
        if lock is None:
            self.assign(checked)
        else:
            with lock:
                self.assign(checked)

    def assign(self, checked: np.ndarray) -> None:
        """Install a value returned by :meth:`validate` (see :meth:`qpcontrol.QP.update`)."""
        self._value = checked
        self.version += 1

    def __repr__(self) -> str:
        return f"Parameter({self.name!r}, shape={self.shape})"

    def expression(self) -> Expr:
        """The parameter as a constant expression (re-evaluated when its value changes)."""
        return apply_op(parameter_value, self)

    # arithmetic delegates to the constant expression of the parameter
    def __matmul__(self, other: Any) -> Any:
        if isinstance(other, Expr) and not other.is_constant:
            return apply_op(ops.matmul_left, self, other)
        return self.expression() @ other

    def __rmatmul__(self, other: Any) -> Any:
        if isinstance(other, Expr) and not other.is_constant:
            return apply_op(ops.matmul_right, other, self)
        return other @ self.expression()

    def __mul__(self, other: Any) -> Any:
        if isinstance(other, Expr):
            return apply_op(ops.elementwise, other, self)
        return self.expression() * other

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Any:
        return self.expression() / other

    def __rtruediv__(self, other: Any) -> Any:
        return as_expr(other) / self

    def __pow__(self, k: Any) -> Expr:
        return self.expression() ** k

    def __rpow__(self, other: Any) -> Any:
        return other ** self.expression()

    def __add__(self, other: Any) -> Any:
        return self.expression() + other

    def __radd__(self, other: Any) -> Any:
        return other + self.expression()

    def __sub__(self, other: Any) -> Any:
        return self.expression() - other

    def __rsub__(self, other: Any) -> Any:
        return other - self.expression()

    def __neg__(self) -> Expr:
        return -self.expression()

    def __getitem__(self, key: Any) -> Expr:
        return self.expression()[key]

    @property
    def T(self) -> Expr:
        """Transpose of the parameter, as an expression."""
        return self.expression().T

    def __le__(self, other: Any) -> Any:
        return self.expression() <= other

    def __ge__(self, other: Any) -> Any:
        return self.expression() >= other

    def __eq__(self, other: Any) -> Any:  # type: ignore[override]
        return self.expression() == other

    __hash__ = object.__hash__


_FLOAT64 = np.dtype(np.float64)


def plain_values(params: dict[str, Parameter], values: dict[str, Any]) -> list[tuple[Parameter, np.ndarray]] | None:
    """Checked read-only copies of a control loop's values: float64 arrays of the parameters' shapes, all finite.

    ``None`` if any value is something else (or a name is unknown): then :meth:`Parameter.validate` checks
    each value and names what is wrong.  One finiteness test covers all the values.
    """
    out = []
    for k, v in values.items():
        p = params.get(k)
        if p is None or type(v) is not np.ndarray or v.dtype is not _FLOAT64 or v.shape != p.shape:
            return None
        out.append((p, v.copy()))
    if not out or not np.isfinite(np.concatenate([a.ravel() for _, a in out])).all():
        return None
    for _, a in out:
        a.flags.writeable = False
    return out

r"""Nonlinear expressions: a ``casadi.Function`` applied to affine expressions.

``apply(phi, q)`` stands for :math:`\phi(q)` (e.g. the forward kinematics of
eq. (80)).  A problem whose objective or constraints contain one is an NLP:
it is solved through CasADi's ``nlpsol``, or linearised at a point
(:meth:`qpcontrol.QP.linearize`, eq. (81)) into a QP.
"""

from __future__ import annotations

import operator
from functools import partial
from typing import Any, Callable

import numpy as np
import scipy.sparse as sp

from ..exceptions import DimensionError, InputError, UsageError
from .expressions import comparisons

__all__ = ["NonlinearExpr", "apply"]


class NonlinearExpr:
    """A node of a nonlinear expression tree (see :func:`apply`).

    Attributes
    ----------
    shape : tuple of int
        Shape of the value.
    leaves : list of Expr
        Affine expressions the value depends on.
    """

    __array_ufunc__ = None
    __array_priority__ = 1000

    def __init__(self, shape: tuple[int, ...], leaves: list[Any], build: Callable[[list[Any]], Any]):
        self.shape = tuple(shape)
        self.leaves = leaves
        self._build = build  # list of casadi values of the leaves -> casadi value (column vector)

    @property
    def size(self) -> int:
        """Number of scalar entries."""
        return int(np.prod(self.shape, dtype=np.int64))

    is_parametric = False

    def casadi(self, leaf_values: list[Any]) -> Any:
        """The casadi value, given casadi values (column vectors) of the leaves."""
        return self._build(leaf_values)

    # --- affine operations with constants and affine expressions
    def _binary(self, other: Any, fn: Callable[[Any, Any], Any], shape: tuple[int, ...]) -> NonlinearExpr:
        from .expressions import as_expr

        if isinstance(other, NonlinearExpr):
            n = len(self.leaves)
            return NonlinearExpr(shape, self.leaves + other.leaves, partial(_pair, fn, self._build, other._build, n))
        e = as_expr(other)
        if e.size not in (1, self.size):
            raise DimensionError(f"cannot combine a nonlinear expression of shape {self.shape} with shape {e.shape}")
        if e.is_constant and not e.is_parametric:  # a parameter stays a leaf: its value is read at each compile
            c = np.broadcast_to(e.const, (self.size,)).copy()
            return NonlinearExpr(shape, self.leaves, partial(_with_constant, fn, self._build, c))
        n = len(self.leaves)
        return NonlinearExpr(shape, self.leaves + [e.flatten() if e.size > 1 else e.reshape(1)],
                             partial(_with_leaf, fn, self._build, n))

    def __add__(self, o: Any) -> NonlinearExpr:
        return self._binary(o, operator.add, self.shape)

    __radd__ = __add__

    def __sub__(self, o: Any) -> NonlinearExpr:
        return self._binary(o, operator.sub, self.shape)

    def __rsub__(self, o: Any) -> NonlinearExpr:
        return self._binary(o, _rsub, self.shape)

    def __neg__(self) -> NonlinearExpr:
        return NonlinearExpr(self.shape, self.leaves, partial(_neg, self._build))

    def __mul__(self, s: Any) -> NonlinearExpr:
        arr = np.asarray(s, dtype=np.float64)
        if arr.ndim:
            arr = np.broadcast_to(arr, self.shape).ravel().copy()
        return NonlinearExpr(self.shape, self.leaves, partial(_times, self._build, arr))

    __rmul__ = __mul__

    def __rmatmul__(self, m: Any) -> NonlinearExpr:
        M = m.toarray() if sp.issparse(m) else np.asarray(m, dtype=np.float64)
        if M.ndim != 2 or M.shape[1] != self.size or len(self.shape) > 1:
            raise DimensionError(f"cannot compute matrix {M.shape} @ nonlinear expression {self.shape}")
        return NonlinearExpr((M.shape[0],), self.leaves, partial(_matmul, self._build, M.copy()))

    def __getitem__(self, key: Any) -> NonlinearExpr:
        idx = np.arange(self.size).reshape(self.shape)[key]
        flat = [int(i) for i in np.ravel(idx)]
        return NonlinearExpr(np.shape(idx), self.leaves, partial(_take, self._build, flat))

    __le__, __ge__, __eq__ = comparisons()
    __hash__ = object.__hash__

    def __bool__(self) -> bool:
        raise UsageError("the truth value of an expression is undefined")

    def __repr__(self) -> str:
        return f"NonlinearExpr(shape={self.shape})"


def apply(f: Any, *args: Any) -> NonlinearExpr:
    r"""Apply a ``casadi.Function`` to affine expressions: :math:`f(e_1, \dots, e_k)`.

    Parameters
    ----------
    f : casadi.Function
        A function with ``len(args)`` inputs and one output (its first output
        is used); inputs must be column vectors of the arguments' sizes.
    *args : Expr
        Affine arguments.

    Returns
    -------
    NonlinearExpr
        Of shape ``(rows,)`` of ``f``'s first output (or ``(rows, cols)``).

    Raises
    ------
    InputError
        If ``f`` is not a casadi Function or the number of arguments differs.
    DimensionError
        If an argument's size differs from the input's size.
    """
    import casadi as ca

    from .expressions import as_expr

    if not isinstance(f, ca.Function):
        raise InputError(f"apply() needs a casadi.Function; got {type(f).__name__}")
    if f.n_in() != len(args):
        raise InputError(f"casadi function {f.name()!r} takes {f.n_in()} inputs; got {len(args)} arguments")
    leaves = []
    for i, a in enumerate(args):
        e = as_expr(a)
        if e.size != f.numel_in(i):
            raise DimensionError(
                f"input {i} ({f.name_in(i)!r}) of {f.name()!r} has {f.numel_in(i)} entries; got an expression of shape {e.shape}"
            )
        leaves.append(e.flatten() if e.ndim != 1 else e)
    so = f.size_out(0)
    shape = (so[0],) if so[1] == 1 else (so[0], so[1])

    return NonlinearExpr(shape, leaves, partial(_call, f, so[1] != 1))


# the builders of the casadi values: module-level functions (a problem with a nonlinear part pickles)
def _call(f: Any, matrix: bool, v: list[Any]) -> Any:
    import casadi as ca

    out = f(*v)
    out = out[0] if isinstance(out, (list, tuple)) else out
    return ca.reshape(out.T, -1, 1) if matrix else out


def _pair(fn: Callable[[Any, Any], Any], left: Callable[..., Any], right: Callable[..., Any], n: int,
          v: list[Any]) -> Any:
    return fn(left(v[:n]), right(v[n:]))


def _with_constant(fn: Callable[[Any, Any], Any], build: Callable[..., Any], c: np.ndarray, v: list[Any]) -> Any:
    return fn(build(v), c)


def _with_leaf(fn: Callable[[Any, Any], Any], build: Callable[..., Any], n: int, v: list[Any]) -> Any:
    return fn(build(v[:n]), v[n])


def _rsub(a: Any, b: Any) -> Any:
    return b - a


def _neg(build: Callable[..., Any], v: list[Any]) -> Any:
    return -build(v)


def _times(build: Callable[..., Any], arr: np.ndarray, v: list[Any]) -> Any:
    return build(v) * arr


def _matmul(build: Callable[..., Any], M: np.ndarray, v: list[Any]) -> Any:
    import casadi as ca

    return ca.mtimes(ca.DM(M), build(v))


def _take(build: Callable[..., Any], flat: list[int], v: list[Any]) -> Any:
    return build(v)[flat]

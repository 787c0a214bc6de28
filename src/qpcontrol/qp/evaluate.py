r"""Values of expressions at a point of the flat decision vector, and first-order expansions.

:class:`SolveSnapshot` binds a point's evaluation to the parameter values of
one solve, so that a :class:`~qpcontrol.solution.Solution` keeps answering for
the problem it solved after the problem's parameters change.
"""

from __future__ import annotations

import operator
from typing import Any, Callable, Sequence

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from .expressions import Expr, current
from .layout import ColumnMap
from .nonlinear import NonlinearExpr
from .parameters import Parameter, values_at
from .quadratic import QuadExpr

__all__ = ["evaluate", "linearize_expr", "SolveSnapshot"]


def _affine_value(cmap: ColumnMap, x: np.ndarray, e: Expr) -> np.ndarray:
    e = current(e)
    pos = cmap(e.cols)
    return (e.M @ x[pos] + e.const).reshape(e.shape)


def _nonlinear_value(cmap: ColumnMap, x: np.ndarray, e: NonlinearExpr) -> np.ndarray:
    import casadi as ca

    vals = [ca.DM(_affine_value(cmap, x, leaf).reshape(-1, 1)) for leaf in e.leaves]
    out = np.asarray(ca.DM(e.casadi(vals)), dtype=np.float64).ravel()
    return out.reshape(e.shape)


def evaluate(cmap: ColumnMap, x: np.ndarray, expr: Any) -> Any:
    """Value of ``expr`` (variable, affine, nonlinear, objective or parameter) at the flat point ``x``.

    Raises
    ------
    InputError
        For an object that is not an expression of this DSL.
    """
    if isinstance(expr, Parameter):
        return np.array(expr.value)
    if isinstance(expr, QuadExpr):
        return expr.value(lambda e: evaluate(cmap, x, e))
    if isinstance(expr, NonlinearExpr):
        return _nonlinear_value(cmap, x, expr)
    if isinstance(expr, Expr):
        val = _affine_value(cmap, x, expr)
        return val if val.shape else float(val)
    raise InputError(f"cannot evaluate an object of type {type(expr).__name__}")


def linearize_expr(cmap: ColumnMap, x: np.ndarray, e: NonlinearExpr) -> Expr:
    r"""First-order expansion :math:`\phi(\hat z) + J(\hat z)(z - \hat z)` of a nonlinear expression."""
    import casadi as ca

    leaves = [current(leaf) for leaf in e.leaves]
    cols = np.unique(np.concatenate([lf.cols for lf in leaves]))
    z = ca.MX.sym("z", cols.size)
    vals = []
    for lf in leaves:
        M = sp.csr_matrix((lf.M.data, np.searchsorted(cols, lf.cols)[lf.M.indices], lf.M.indptr),
                          shape=(lf.size, cols.size))
        vals.append(ca.mtimes(ca.DM(M), z) + ca.DM(lf.const))
    out = e.casadi(vals)
    f = ca.Function("lin", [z], [out, ca.jacobian(out, z)])
    zhat = x[cmap(cols)]
    val, jac = f(zhat)
    val = np.asarray(val, dtype=np.float64).ravel()
    jac = np.asarray(ca.densify(jac), dtype=np.float64).reshape(val.size, cols.size)
    return Expr(e.shape, cols, sp.csr_matrix(jac), val - jac @ zhat)


_VALUE = operator.attrgetter("value")


class SolveSnapshot:
    """Evaluate expressions at a solution with the parameter values of its solve.

    Reading changes nothing: the values are given to the evaluation (:func:`~qpcontrol.qp.parameters.values_at`),
    never assigned to the live parameters, whose versions and caches stay as they are.

    Parameters
    ----------
    cmap : ColumnMap
        The column map of the solved program.
    parameters : sequence of Parameter
        The problem's parameters.
    positions : dict, optional
        ``id(variable) -> (variable, its positions in x)``.
    values : sequence of ndarray or callable, optional
        The parameters' values at the solve, in the order of ``parameters`` (read-only arrays), or a
        callable returning them when first needed (a control loop's step makes no list it is not asked
        for); by default their values now.
    """

    def __init__(self, cmap: ColumnMap, parameters: Sequence[Parameter],
                 positions: dict[int, tuple[Any, np.ndarray]] | None = None,
                 values: Sequence[np.ndarray] | Callable[[], list[np.ndarray]] | None = None):
        self.cmap = cmap
        self.parameters = parameters
        self._values: list[np.ndarray] | None = None
        self._later: Callable[[], list[np.ndarray]] | None = None
        if values is None:
            self._values = list(map(_VALUE, parameters))
        elif callable(values):
            self._later = values
        else:
            self._values = list(values)
        #: id(variable) -> (variable, its positions in x): a variable's value is a plain gather
        self.positions = positions or {}

    @property
    def values(self) -> list[np.ndarray]:
        """The parameters' values at the solve, in the order of ``parameters``."""
        if self._values is None:
            assert self._later is not None
            self._values, self._later = list(self._later()), None
        return self._values

    def __getstate__(self) -> dict[str, Any]:
        """Pickled with its values (computed now), not with what computes them."""
        state = self.__dict__.copy()
        state["_values"], state["_later"] = self.values, None
        return state

    def __call__(self, x: np.ndarray, expr: Any) -> Any:
        """Value of ``expr`` at ``x`` with the snapshot's parameter values."""
        hit = self.positions.get(id(expr))
        if hit is not None and hit[0] is expr:
            return x[hit[1]]
        changed = {id(p): v for p, v in zip(self.parameters, self.values) if p.value is not v}
        if not changed:
            return evaluate(self.cmap, x, expr)
        with values_at(changed):
            return evaluate(self.cmap, x, expr)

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

from .._validation import check_finite
from ..exceptions import DimensionError, InputError
from .expressions import Expr, current
from .layout import ColumnMap
from .nonlinear import NonlinearExpr
from .parameters import Parameter, values_at
from .quadratic import QuadExpr

__all__ = ["evaluate", "linearize_expr", "linearized", "SolveSnapshot", "flat_point"]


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


def linearized(problem: Any, cmap: ColumnMap, x: np.ndarray) -> Any:
    """A new problem of ``problem``'s type, each nonlinear part linearised at ``x`` (:func:`linearize_expr`).

    It shares ``problem``'s variables, parameters and layout (:meth:`qpcontrol.QP.linearize`).
    """
    from .constraints import Constraint
    from .quadratic import Term

    lin = type(problem)()
    lin.variables = dict(problem.variables)
    lin.parameters = dict(problem.parameters)
    lin.structure = problem.structure
    lin._layout = problem._layout

    def linear(e: Any) -> Any:
        return linearize_expr(cmap, x, e) if isinstance(e, NonlinearExpr) else e

    lin.objective = QuadExpr([Term(linear(t.expr), t.weight, t.scale, t.name, t.convexity)
                              for t in problem.objective.terms], list(problem.objective.linear),
                             problem.objective.constant)
    lin.constraints = [Constraint(linear(c.expr), c.lo, c.hi, c.name) for c in problem.constraints]
    lin._changed()
    return lin


def flat_point(variables: Sequence[Any], prog: Any, at: Any) -> np.ndarray:
    """The flat decision vector of ``prog`` from values per variable (by name or variable) or a flat vector.

    Raises
    ------
    InputError, DimensionError
        For a missing, misshapen or non-finite value.
    """
    if isinstance(at, dict):
        x = np.zeros(prog.n)
        for v in variables:
            key = v if v in at.keys() else v.name
            if key not in at:
                raise InputError(f"the point is missing a value for variable {v.name!r}")
            val = np.asarray(at[key], dtype=np.float64)
            if val.size != v.size:
                raise DimensionError(f"value for variable {v.name!r} must have shape {v.shape}; got {val.shape}")
            x[prog.variables[v.name].ravel()] = val.ravel()
    else:
        x = np.asarray(at, dtype=np.float64).ravel()
        if x.size != prog.n:
            raise DimensionError(f"flat point must have {prog.n} entries; got {x.size}")
    check_finite(x, "at")
    return x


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
    lock : lock, optional
        The problem's lock (:mod:`qpcontrol.qp.guard`), held while an expression is evaluated: another thread's
        update of the problem then never reaches an answer's evaluation half-way (nor the expressions' caches).
    """

    def __init__(self, cmap: ColumnMap, parameters: Sequence[Parameter],
                 positions: dict[int, tuple[Any, np.ndarray]] | None = None,
                 values: Sequence[np.ndarray] | Callable[[], list[np.ndarray]] | None = None, lock: Any = None):
        self.cmap = cmap
        self.lock = lock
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
        """Pickled (or copied) with its values (computed now), not with what computes them.

        The copy's parameters are copies too, so the copy also matches an expression's parameters by name
        (unique within a problem): ``sol[x + c]`` of an unpickled answer reads that solve's ``c``.
        """
        state = self.__dict__.copy()
        state["_values"], state["_later"], state["lock"], state["copied"] = self.values, None, None, True
        return state

    def __call__(self, x: np.ndarray, expr: Any) -> Any:
        """Value of ``expr`` at ``x`` with the snapshot's parameter values."""
        hit = self.positions.get(id(expr))
        if hit is not None and hit[0] is expr:
            return x[hit[1]]
        if self.lock is None:
            return self._evaluate(x, expr)
        with self.lock:
            return self._evaluate(x, expr)

    def _evaluate(self, x: np.ndarray, expr: Any) -> Any:
        changed = {id(p): v for p, v in zip(self.parameters, self.values) if p.value is not v}
        if self.__dict__.get("copied"):  # a pickled or copied answer: the expression holds the problem's own
            by_name = {p.name: v for p, v in zip(self.parameters, self.values)}
            for q in _parameters_of(expr):
                v = by_name.get(q.name)
                if v is not None and id(q) not in changed and q.value is not v:
                    changed[id(q)] = v
        if not changed:
            return evaluate(self.cmap, x, expr)
        with values_at(changed):
            return evaluate(self.cmap, x, expr)


def _parameters_of(expr: Any) -> list[Parameter]:
    """The parameters an expression (affine, nonlinear, or a quadratic objective) depends on."""
    if isinstance(expr, Expr):
        return list(expr.params)
    if isinstance(expr, NonlinearExpr):
        return [p for leaf in expr.leaves for p in _parameters_of(leaf)]
    if isinstance(expr, QuadExpr):
        weights = [t.weight for t in expr.terms if isinstance(t.weight, Parameter)]
        return weights + [p for e in [t.expr for t in expr.terms] + list(expr.linear) for p in _parameters_of(e)]
    return []

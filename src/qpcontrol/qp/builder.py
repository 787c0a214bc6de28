"""The problem builder: ``QP().variable(...)``, ``minimize``, ``subject_to``, ``compile``, ``solve``."""

from __future__ import annotations

from typing import Any, Iterable, Sequence

import numpy as np
import scipy.sparse as sp

from .._validation import check_finite
from ..exceptions import DimensionError, InputError
from .constraints import Constraint, between
from .expressions import Expr, Parameter, _EPOCH, as_expr, as_shape, current, hstack
from .nonlinear import NonlinearExpr
from .program import CompiledQP, ConstraintMap
from .quadratic import QuadExpr, _Term, linear_contribution, term_contribution
from .variables import Variable

__all__ = ["QP", "evaluate", "stagewise_layout"]


class _ColumnMap:
    """Virtual column ids -> positions in the flat decision vector."""

    def __init__(self, variables: Sequence[Variable], order: np.ndarray | None):
        self.bases = np.array([v.base for v in variables], dtype=np.int64)
        self.sizes = np.array([v.size for v in variables], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(self.sizes)])
        n = int(self.starts[-1])
        self.table = np.arange(n, dtype=np.int64) if order is None else order

    def __call__(self, cols: np.ndarray) -> np.ndarray:
        if cols.size == 0:
            return cols
        if self.bases.size == 0:
            raise InputError("an expression uses a variable that does not belong to this problem")
        vi = np.searchsorted(self.bases, cols, side="right") - 1
        off = cols - self.bases[np.maximum(vi, 0)]
        if np.any(vi < 0) or np.any(off >= self.sizes[np.maximum(vi, 0)]):
            raise InputError("an expression uses a variable that does not belong to this problem")
        return self.table[self.starts[vi] + off]


def _is_selection(e: Expr) -> bool:
    M = e.M
    return (
        M.nnz == e.size
        and bool(np.all(np.diff(M.indptr) == 1))
        and bool(np.all(M.data == 1.0))
        and (M.nnz == 0 or int(np.bincount(M.indices).max()) == 1)
    )


class QP:
    """A quadratic program (or an NLP with casadi functions) built from expressions.

    Examples
    --------
    >>> import numpy as np
    >>> from qpcontrol import QP, sqnorm
    >>> qp = QP()
    >>> x = qp.variable("x", 2)
    >>> qp.minimize(sqnorm(x - np.array([1.0, 2.0])))
    >>> _ = qp.subject_to(x <= 1.5)
    >>> np.round(qp.solve("osqp")[x], 6).tolist()
    [1.0, 1.5]
    """

    def __init__(self) -> None:
        self.variables: dict[str, Variable] = {}
        self.parameters: dict[str, Parameter] = {}
        self.constraints: list[Constraint] = []
        self.objective: QuadExpr = QuadExpr()
        self.structure: dict[str, Any] | None = None
        self._layout: np.ndarray | None = None
        self._term_cache: dict[int, Any] = {}
        self._sessions: dict[str, Any] = {}
        self._compiled: tuple[Any, CompiledQP] | None = None
        self._version = 0

    # ----------------------------------------------------------------- building
    def _changed(self) -> None:
        self._version += 1
        self._compiled = None

    def variable(self, name: str, shape: int | Sequence[int], *, lb: Any = None, ub: Any = None) -> Variable:
        """Declare a decision variable of shape ``n`` or ``(T, n)``, with optional bounds.

        Raises
        ------
        InputError
            On a duplicate name, a non-positive size or invalid bounds.
        """
        if not isinstance(name, str) or not name:
            raise InputError("variable name must be a non-empty string")
        if name in self.variables or name in self.parameters:
            raise InputError(f"a variable or parameter named {name!r} already exists")
        try:
            shp = as_shape(shape)
        except (TypeError, ValueError):
            raise InputError(f"variable {name!r} must have shape n or (T, n); got {shape!r}") from None
        if not shp or len(shp) > 2 or any(s <= 0 for s in shp):
            raise InputError(f"variable {name!r} must have shape n or (T, n) with positive sizes; got {shape!r}")
        v = Variable(name, shp)
        bound = None
        self.variables[name] = v
        if lb is not None or ub is not None:
            try:
                bound = between(-np.inf if lb is None else lb, v, np.inf if ub is None else ub).named(f"{name}.bounds")
                self._validate_constraint(bound)
            except Exception:
                del self.variables[name]
                raise
        if bound is not None:
            self.constraints.append(bound)
        self._changed()
        return v

    def parameter(self, name: str, shape: Any, value: Any) -> Parameter:
        """Declare a parameter: data that can change between solves without rebuilding."""
        if name in self.variables or name in self.parameters:
            raise InputError(f"a variable or parameter named {name!r} already exists")
        p = Parameter(name, shape, value)
        self.parameters[name] = p
        return p

    def update(self, **values: Any) -> None:
        """Set parameter values by name; all are validated before any is changed."""
        unknown = sorted(set(values) - set(self.parameters))
        if unknown:
            raise InputError(f"unknown parameter(s) {unknown}; parameters: {sorted(self.parameters)}")
        checked = {k: self.parameters[k]._validate(v) for k, v in values.items()}
        for k, v in checked.items():
            self.parameters[k]._value = v
        _EPOCH[0] += 1

    def _check_owned(self, e: Any, what: str) -> None:
        cmap = _ColumnMap(list(self.variables.values()), None)
        leaves = e.leaves if isinstance(e, NonlinearExpr) else [e]
        for leaf in leaves:
            try:
                cmap(current(leaf).cols)
            except InputError:
                raise InputError(f"{what} uses a variable that does not belong to this problem") from None

    def minimize(self, objective: Any) -> None:
        """Set the objective: a :class:`QuadExpr`, a scalar affine expression or a number.

        Raises
        ------
        InputError, DimensionError
            If the objective is not a scalar convex quadratic.
        """
        if isinstance(objective, QuadExpr):
            obj = objective
        elif isinstance(objective, NonlinearExpr):
            raise InputError("a nonlinear expression can enter the objective only inside sqnorm(...)")
        else:
            obj = QuadExpr() + objective
        for t in obj.terms:
            self._check_owned(t.expr, f"objective term {t.name!r}")
        for e in obj.linear:
            self._check_owned(e, "a linear objective term")
        self.objective = obj
        self._term_cache.clear()
        self._changed()

    def subject_to(self, *constraints: Constraint, name: str | None = None) -> list[Constraint]:
        """Add constraints; with ``name`` and several constraints they are named ``name[i]``.

        All constraints are validated before any is added.

        Raises
        ------
        InputError
            On ``lo > hi``, an infinite bound on the wrong side, NaN, or a duplicate name.
        """
        flat: list[Constraint] = []
        for c in constraints:
            if isinstance(c, (list, tuple)):
                flat.extend(c)
            else:
                flat.append(c)
        for c in flat:
            if not isinstance(c, Constraint):
                raise InputError(f"subject_to() takes constraints (e.g. `x <= 1`); got {type(c).__name__}")
        if name is not None:
            if len(flat) == 1:
                flat[0].name = name
            else:
                for i, c in enumerate(flat):
                    c.name = f"{name}[{i}]"
        taken = {c.name for c in self.constraints if c.name}
        for i, c in enumerate(flat):
            if c.name is None:
                c.name = f"c{len(self.constraints) + i}"
            if c.name in taken:
                raise InputError(f"a constraint named {c.name!r} already exists")
            taken.add(c.name)
            self._validate_constraint(c)
        self.constraints.extend(flat)
        self._changed()
        return flat

    def _validate_constraint(self, c: Constraint) -> None:
        self._check_owned(c.expr, f"constraint {c.name!r}")
        lo, hi = c.bounds()
        label = c.name or "constraint"
        for arr, side in ((lo, "lower"), (hi, "upper")):
            if np.isnan(arr).any():
                raise InputError(f"{side} bound of {label!r} has NaN at index {int(np.flatnonzero(np.isnan(arr))[0])}")
        if np.any(lo == np.inf):
            raise InputError(f"lower bound of {label!r} is +inf at index {int(np.flatnonzero(lo == np.inf)[0])}")
        if np.any(hi == -np.inf):
            raise InputError(f"upper bound of {label!r} is -inf at index {int(np.flatnonzero(hi == -np.inf)[0])}")
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise InputError(f"constraint {label!r} has lo > hi at index {i}: {lo[i]:.6g} > {hi[i]:.6g}")

    def set_layout(self, segments: Iterable[Expr]) -> None:
        """Order the flat decision vector: ``segments`` are selections (``x[t]``, ``u[t]``, whole variables).

        Every entry of every variable must appear exactly once, e.g.
        :func:`stagewise_layout` gives ``x0 u0 x1 u1 ... xT``.

        Raises
        ------
        InputError
            If a segment is not a plain selection or the entries are not covered exactly once.
        """
        order_virtual = []
        for s in segments:
            e = current(as_expr(s))
            if not _is_selection(e) or np.any(e.const != 0):
                raise InputError("layout segments must be variables or plain selections of them (x[t], x[1:])")
            order_virtual.append(e.cols[e.M.indices])
        virt = np.concatenate(order_virtual) if order_virtual else np.empty(0, np.int64)
        cmap = _ColumnMap(list(self.variables.values()), None)
        n = int(cmap.starts[-1])
        natural = cmap(virt)
        if virt.size != n or np.unique(natural).size != n:
            raise InputError(f"the layout must cover each of the {n} variable entries exactly once; got {virt.size} entries "
                             f"({np.unique(natural).size} distinct)")
        table = np.empty(n, dtype=np.int64)
        table[natural] = np.arange(n)
        self._layout = table
        self._changed()

    # ---------------------------------------------------------------- compiling
    def compile(self) -> CompiledQP:
        """Assemble the standard form (:class:`CompiledQP`); cached until the problem or a parameter changes.

        Raises
        ------
        InputError
            For an empty problem.
        """
        key = (self._version, _EPOCH[0])
        if self._compiled is not None and self._compiled[0] == key:
            return self._compiled[1]
        if not self.variables:
            raise InputError("the problem is empty: declare at least one variable")
        variables = list(self.variables.values())
        cmap = _ColumnMap(variables, self._layout)
        n = int(cmap.starts[-1])
        positions = {v.name: cmap(v.cols).reshape(v.shape) for v in variables}

        # objective
        Pr, Pc, Pv, qi, qv = [], [], [], [], []
        r = self.objective.constant
        nl_terms: list[_Term] = []
        for t in self.objective.terms:
            if isinstance(t.expr, NonlinearExpr):
                nl_terms.append(t)
                continue
            contrib = self._term_cache.get(id(t)) if not t.is_parametric else None
            if contrib is None:
                cols, Pl, ql, rl = term_contribution(t)
                pos = cmap(cols)
                contrib = (pos[Pl.row], pos[Pl.col], Pl.data, pos, ql, rl)
                if not t.is_parametric:
                    self._term_cache[id(t)] = contrib
            Pr.append(contrib[0])
            Pc.append(contrib[1])
            Pv.append(contrib[2])
            qi.append(contrib[3])
            qv.append(contrib[4])
            r += contrib[5]
        for e in self.objective.linear:
            cols, ql, rl = linear_contribution(e)
            qi.append(cmap(cols))
            qv.append(ql)
            r += rl
        cat = lambda xs, dt=np.float64: np.concatenate(xs).astype(dt) if xs else np.empty(0, dt)  # noqa: E731
        # each term adds 2 s M'WM with W symmetric: P is symmetric up to round-off by construction
        P = sp.csc_matrix((cat(Pv), (cat(Pr, np.int64), cat(Pc, np.int64))), shape=(n, n))
        P.sum_duplicates()
        q = np.bincount(cat(qi, np.int64), weights=cat(qv), minlength=n).astype(np.float64)

        # constraints
        C_blocks, lows, ups = [], [], []
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
        maps: dict[str, ConstraintMap] = {}
        bound_entries: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]] = []
        nl_cons: list[tuple[Constraint, np.ndarray, np.ndarray]] = []
        m = 0
        for c in self.constraints:
            cname = str(c.name)  # subject_to() names every constraint
            lo, hi = c.bounds()
            if isinstance(c.expr, NonlinearExpr):
                nl_cons.append((c, lo, hi))
                continue
            e = current(c.expr)
            if c.kind == "ineq" and _is_selection(e):
                pos = cmap(e.cols[e.M.indices])
                lo_x, hi_x = lo - e.const, hi - e.const
                np.maximum.at(lb, pos, lo_x)
                np.minimum.at(ub, pos, hi_x)
                bound_entries.append((cname, pos, lo_x, hi_x, e.shape))
                continue
            pos = cmap(e.cols)
            C_blocks.append(sp.csr_matrix((e.M.data, pos[e.M.indices], e.M.indptr), shape=(e.size, n)))
            lows.append(lo - e.const)
            ups.append(hi - e.const)
            maps[cname] = ConstraintMap("rows", np.arange(m, m + e.size), e.shape)
            m += e.size
        # rows have distinct columns already: stacking and one CSR->CSC pass, no sort of triplets
        C = sp.vstack(C_blocks, format="csr").tocsc() if C_blocks else sp.csc_matrix((0, n))
        C.sort_indices()
        l, u = cat(lows), cat(ups)
        if np.any(lb > ub):
            i = int(np.flatnonzero(lb > ub)[0])
            raise InputError(f"the bounds on variable entry {i} are contradictory: lb {lb[i]:.6g} > ub {ub[i]:.6g}")
        owned_l, owned_u = np.zeros(n, bool), np.zeros(n, bool)
        for cname, pos, lo_x, hi_x, shape in bound_entries:
            own_l = (lo_x == lb[pos]) & ~owned_l[pos]
            own_u = (hi_x == ub[pos]) & ~owned_u[pos]
            owned_l[pos[own_l]] = True
            owned_u[pos[own_u]] = True
            maps[cname] = ConstraintMap("bounds", pos, shape, own_l.astype(float), own_u.astype(float))

        nonlinear = None
        if nl_terms or nl_cons:
            k = 0
            for c, lo, hi in nl_cons:
                maps[str(c.name)] = ConstraintMap("nonlinear", np.arange(k, k + lo.size), c.expr.shape)
                k += lo.size
            nonlinear = {"terms": nl_terms, "constraints": nl_cons, "colmap": cmap}
        prog = CompiledQP(P, q, float(r), C, l, u, lb, ub, positions, maps, nonlinear, self.structure,
                          meta={"colmap": cmap})
        self._compiled = (key, prog)
        return prog

    # ------------------------------------------------------------------ solving
    def solve(
        self,
        solver: str = "osqp",
        *,
        warm_start: bool = True,
        raise_on_failure: bool = False,
        allow_nonoptimal: bool = False,
        initial: Any = None,
        **options: Any,
    ) -> Any:
        """Solve with any backend of :func:`qpcontrol.available_solvers`.

        Parameters
        ----------
        solver : str
            Backend name, e.g. ``"osqp"``, ``"clarabel"``, ``"casadi:hpipm"``, ``"casadi:ipopt"``.
        warm_start : bool
            Reuse the previous solve of this problem with the same solver
            (in-place update and warm start where the solver allows it).
        raise_on_failure : bool
            Raise :class:`~qpcontrol.exceptions.SolveError` instead of returning a non-optimal solution.
        allow_nonoptimal : bool
            Let ``sol[x]`` return the point of a non-optimal solution.
        initial : dict or ndarray, optional
            Starting point for the NLP solvers (values per variable name, or the flat vector);
            NLP solvers otherwise start from the previous solution, or from 0 clipped to the bounds.
        **options
            The solver's own settings, passed through (they override our tight defaults).

        Returns
        -------
        Solution

        Raises
        ------
        SolverNotAvailable
            Unknown or uninstalled solver (before anything is built).
        SolverCapabilityError
            The solver cannot handle this problem class.
        """
        from ..solvers import run_solver

        x0 = None if initial is None else self._flat_point(self.compile(), initial)
        return run_solver(self, solver, warm_start=warm_start, raise_on_failure=raise_on_failure,
                          allow_nonoptimal=allow_nonoptimal, options=options, initial=x0)

    # ------------------------------------------------------------- linearising
    def linearize(self, at: Any) -> QP:
        r"""The QP of this problem with every casadi function linearised at a point (eq. 81).

        :math:`\phi(e) \approx \phi(\hat e) + J(\hat e)(e - \hat e)`.  The new
        problem shares this problem's variables, so ``sol[q]`` works on it.

        Parameters
        ----------
        at : dict[str | Variable, array_like] or ndarray
            Values of all variables (by name or variable), or the flat vector.
        """
        prog = self.compile()
        x = self._flat_point(prog, at)
        lin = QP()
        lin.variables = dict(self.variables)
        lin.parameters = dict(self.parameters)
        lin.structure = self.structure
        lin._layout = self._layout

        def linear(e: Any) -> Any:
            return linearize_expr(prog, x, e) if isinstance(e, NonlinearExpr) else e

        obj = QuadExpr([_Term(linear(t.expr), t.weight, t.scale, t.name) for t in self.objective.terms],
                       list(self.objective.linear), self.objective.constant)
        lin.objective = obj
        lin.constraints = [Constraint(linear(c.expr), c.lo, c.hi, c.name) for c in self.constraints]
        lin._changed()
        return lin

    def _flat_point(self, prog: CompiledQP, at: Any) -> np.ndarray:
        if isinstance(at, dict):
            x = np.zeros(prog.n)
            for v in self.variables.values():
                key = v if v in at.keys() else v.name
                if key not in at:
                    raise InputError(f"linearize(at=...) is missing a value for variable {v.name!r}")
                val = np.asarray(at[key], dtype=np.float64)
                if val.size != v.size:
                    raise DimensionError(f"value for variable {v.name!r} must have shape {v.shape}; got {val.shape}")
                x[prog.positions[v.name].ravel()] = val.ravel()
        else:
            x = np.asarray(at, dtype=np.float64).ravel()
            if x.size != prog.n:
                raise DimensionError(f"flat point must have {prog.n} entries; got {x.size}")
        check_finite(x, "at")
        return x


def _affine_value(prog: CompiledQP, x: np.ndarray, e: Expr) -> np.ndarray:
    e = current(e)
    pos = prog.meta["colmap"](e.cols)
    return (e.M @ x[pos] + e.const).reshape(e.shape)


def _nonlinear_value(prog: CompiledQP, x: np.ndarray, e: NonlinearExpr) -> np.ndarray:
    import casadi as ca

    vals = [ca.DM(_affine_value(prog, x, leaf).reshape(-1, 1)) for leaf in e.leaves]
    out = np.asarray(ca.DM(e.casadi(vals)), dtype=np.float64).ravel()
    return out.reshape(e.shape)


def evaluate(prog: CompiledQP, x: np.ndarray, expr: Any) -> Any:
    """Value of ``expr`` (variable, affine, nonlinear, objective or parameter) at the flat point ``x``."""
    if isinstance(expr, Parameter):
        return np.array(expr.value)
    if isinstance(expr, QuadExpr):
        return expr.value(lambda e: evaluate(prog, x, e))
    if isinstance(expr, NonlinearExpr):
        return _nonlinear_value(prog, x, expr)
    if isinstance(expr, Expr):
        val = _affine_value(prog, x, expr)
        return val if val.shape else float(val)
    raise InputError(f"cannot evaluate an object of type {type(expr).__name__}")


def linearize_expr(prog: CompiledQP, x: np.ndarray, e: NonlinearExpr) -> Expr:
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
    zhat = x[prog.meta["colmap"](cols)]
    val, jac = f(zhat)
    val = np.asarray(val, dtype=np.float64).ravel()
    jac = np.asarray(ca.densify(jac), dtype=np.float64).reshape(val.size, cols.size)
    M = sp.csr_matrix(jac)
    return Expr(e.shape, cols, M, val - jac @ zhat)


def stagewise_layout(x: Variable, u: Variable) -> list[Expr]:
    """Segments ordering the variables ``x0 u0 x1 u1 ... xT`` for :meth:`QP.set_layout` (``x`` has one more row).

    Two segments: the rows of ``hstack([x[:-1], u])`` in row-major order, then ``x[T]``.
    """
    if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0] + 1:
        raise DimensionError(f"stagewise layout needs x of shape (T+1, n) and u of shape (T, m); got {x.shape} and {u.shape}")
    return [hstack([x[:-1], u]), x[x.shape[0] - 1]]

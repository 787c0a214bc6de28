"""The problem builder: ``QP().variable(...)``, ``minimize``, ``subject_to``, ``compile``, ``solve``, ``loop``.

``compile()`` gives the standard form (:mod:`qpcontrol.program`, assembled in
:mod:`qpcontrol.qp.assemble`); ``solve()`` hands it to
:func:`qpcontrol.solvers.solve` and keeps the solver's session for warm starts
and in-place updates, one per backend, for the life of the problem: the general
path, the same on every call.  ``loop()`` lowers a parametric problem
(:mod:`qpcontrol.qp.lowering`) and builds a :class:`~qpcontrol.loop.ControlLoop`
on it, an explicit object the caller steps.
"""

from __future__ import annotations

import copy
import functools
import logging
import time
from typing import TYPE_CHECKING, Any, Iterable, Sequence

import numpy as np

from ..exceptions import InputError, UsageError
from ..program import NonlinearProgram, QuadraticProgram
from ..solution import Solution
from .assemble import assemble, shared_matrices
from .columns import MARK, for_copy, renumbering_of
from .constraints import Constraint, between
from .evaluate import SolveSnapshot, flat_point, linearized
from .expressions import Expr, as_expr, as_shape, current, params_of
from .guard import give_lock, locked
from .layout import ColumnMap, is_selection
from .nonlinear import NonlinearExpr
from .parameters import Parameter, plain_values
from .quadratic import QuadExpr, Term, check_weight
from .replay import Replay
from .variables import Variable

if TYPE_CHECKING:
    from ..loop import ControlLoop

__all__ = ["QP"]

_LOG = logging.getLogger("qpcontrol")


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

    _lock: Any  # the problem's re-entrant lock (qp.guard.give_lock)

    def __init__(self) -> None:
        self.variables: dict[str, Variable] = {}
        self.parameters: dict[str, Parameter] = {}
        self.constraints: list[Constraint] = []
        self.objective: QuadExpr = QuadExpr()
        self.structure: dict[str, Any] | None = None
        self._layout: np.ndarray | None = None
        self._term_cache: dict[int, Any] = {}
        self._sessions: dict[str, Any] = {}
        #: (key, program, column map, the parameter values it was compiled with)
        self._compiled: tuple[Any, QuadraticProgram | NonlinearProgram, ColumnMap, list[np.ndarray]] | None = None
        self._version = 0
        #: the replay of the current structure once made (None: not yet, or none applies), the structure version it
        #: (or the decision to make it later) belongs to, and whether it is still due (the first update makes it)
        self._traced: Replay | None = None
        self._replay_version, self._replay_due = -1, False
        self._positions: tuple[int, dict[int, tuple[Variable, np.ndarray]]] = (-1, {})
        #: (structure version, the objective terms whose weight is a parameter checked at update)
        self._weighted: tuple[int, list[Term]] = (-1, [])
        give_lock(self)

    def __getstate__(self) -> dict[str, Any]:
        """A pickled or copied problem starts without solver sessions (each is one process's solver object)."""
        with self._lock:
            return {**{k: v for k, v in self.__dict__.items() if k != "_lock"}, "_sessions": {}}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        give_lock(self)  # its own lock, free

    def __reduce__(self) -> Any:
        """Pickled with the mark of its variables' ids, renumbered at a load in another process (:mod:`.columns`)."""
        return (_restore, (MARK, self.__getstate__()))

    def __copy__(self) -> QP:
        """An independent problem, as :meth:`__deepcopy__` (a problem sharing its parts would go stale)."""
        return copy.deepcopy(self)

    def __deepcopy__(self, memo: dict[int, Any]) -> QP:
        """An independent problem: its variables get fresh ids (the original's are refused by it)."""
        with self._lock:
            r = for_copy([v.base for v in self.variables.values()], memo)
            return _restore(r, copy.deepcopy(_without_id_caches(self.__getstate__()), memo))

    # ----------------------------------------------------------------- building
    def _changed(self) -> None:
        self._version += 1
        self._compiled = None
        self._weighted = (-1, [])

    @locked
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
        except InputError:
            raise InputError(f"variable {name!r} must have an integer shape n or (T, n); got {shape!r}") from None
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

    @locked
    def parameter(self, name: str, shape: Any, value: Any) -> Parameter:
        """Declare a parameter: data that can change between solves without rebuilding.

        Raises
        ------
        InputError
            On a duplicate name, a non-integer shape, or a value that is not real, finite data.
        DimensionError
            If ``value`` does not have ``shape``.
        """
        if not isinstance(name, str) or not name:
            raise InputError("parameter name must be a non-empty string")
        if name in self.variables or name in self.parameters:
            raise InputError(f"a variable or parameter named {name!r} already exists")
        p = Parameter(name, shape, value)
        p._lock, self.parameters[name] = self._lock, p
        return p

    @locked
    def update(self, /, **values: Any) -> None:
        """Set parameter values by name; all are validated before any is changed.

        Raises
        ------
        InputError, DimensionError
            For an unknown name or an invalid value (then no parameter changes).
        NonConvexError
            If a parameter that is a weight of the objective gets a value that is not PSD.
        RuntimeError
            If making the numeric replay, which the first update after a compile does (before any parameter
            changes), meets a bug of the symbolic reading; the problem is unchanged, and each later update raises it again.
        """
        params = self.parameters
        checked = plain_values(params, values)
        if checked is None:  # the full validation names an unknown parameter or the first bad value
            if not values.keys() <= params.keys():
                unknown = sorted(values.keys() - params.keys())
                raise InputError(f"unknown parameter(s) {unknown}; parameters: {sorted(params)}")
            checked = [(params[k], params[k].validate(v)) for k, v in values.items()]
        if self._weighted[0] != self._version:  # the terms whose weight is a parameter to check
            self._weighted = (self._version, [t for t in self.objective.terms
                                              if isinstance(t.weight, Parameter) and t.convexity == "check"])
        for t in self._weighted[1]:  # a weight is checked now, not at the next solve
            if t.weight.name in values:
                new = next(v for p, v in checked if p is t.weight)
                check_weight(new, int(np.prod(t.expr.shape, dtype=np.int64)), f"{t.name} (parameter {t.weight.name!r})",
                             t.expr.shape)
        if self._replay_due and self._replay_version == self._version:
            self._trace_replay()  # the first update: the replay is made at the values of the compiled program
        for p, v in checked:
            p.assign(v)

    def _check_owned(self, e: Any, what: str) -> None:
        cmap = ColumnMap(list(self.variables.values()), None)
        leaves = e.leaves if isinstance(e, NonlinearExpr) else [e]
        for leaf in leaves:
            try:
                cmap.check(current(leaf).cols)
            except InputError:
                raise InputError(f"{what} uses a variable that does not belong to this problem") from None
            self._check_parameters(leaf, what)

    def _check_parameters(self, o: Any, what: str) -> None:
        """Every parameter ``o`` depends on is one of this problem's (a compile keys its cache on their versions)."""
        for p in params_of(o):
            if self.parameters.get(p.name) is not p:
                raise InputError(f"{what} uses parameter {p.name!r} of another problem; declare it here with "
                                 "qp.parameter(...) (a problem is recompiled when its own parameters change)")

    @locked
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
            self._check_parameters(t.weight, f"the weight of objective term {t.name!r}")
        for e in obj.linear:
            self._check_owned(e, "a linear objective term")
        self.objective = obj
        self._term_cache.clear()
        self._changed()

    @locked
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
            names = [name] if len(flat) == 1 else [f"{name}[{i}]" for i in range(len(flat))]
        else:
            names = [c.name or f"c{len(self.constraints) + i}" for i, c in enumerate(flat)]
        taken = {c.name for c in self.constraints if c.name}
        for c, cname in zip(flat, names):  # validate everything before naming or adding anything
            if cname in taken:
                raise InputError(f"a constraint named {cname!r} already exists")
            taken.add(cname)
            self._validate_constraint(c, cname)
        for c, cname in zip(flat, names):
            c.name = cname
        self.constraints.extend(flat)
        self._changed()
        return flat

    def _validate_constraint(self, c: Constraint, name: str | None = None) -> None:
        label = name or c.name or "constraint"
        self._check_owned(c.expr, f"constraint {label!r}")
        for side in (c.lo, c.hi):
            self._check_parameters(side, f"constraint {label!r}")
        lo, hi = c.bounds(label)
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

    @locked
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
            if not is_selection(e) or np.any(e.const != 0):
                raise InputError("layout segments must be variables or plain selections of them (x[t], x[1:])")
            order_virtual.append(e.cols[e.M.indices])
        virt = np.concatenate(order_virtual) if order_virtual else np.empty(0, np.int64)
        cmap = ColumnMap(list(self.variables.values()), None)
        n = cmap.n
        natural = cmap(virt)
        hits = np.bincount(natural, minlength=n)
        if virt.size != n or np.any(hits != 1):
            raise InputError(f"the layout must cover each of the {n} variable entries exactly once; got {virt.size} entries "
                             f"({np.count_nonzero(hits)} distinct)")
        table = np.empty(n, dtype=np.int64)
        table[natural] = np.arange(n)
        self._layout = table
        self._changed()

    # ---------------------------------------------------------------- compiling
    def _assembled(self) -> tuple[QuadraticProgram | NonlinearProgram, ColumnMap]:
        key = (self._version, tuple(p.version for p in self.parameters.values()))
        if self._compiled is not None and self._compiled[0] == key:
            return self._compiled[1], self._compiled[2]
        if not self.variables:
            raise InputError("the problem is empty: declare at least one variable")
        prog: QuadraticProgram | NonlinearProgram
        if self._replay_version != self._version:
            # the structure changed (or first compile): the general compile; the numeric replay of the parametric
            # pieces is made when it is first needed (the first update, qp.loop), not for a first solve
            prog, cmap = assemble(list(self.variables.values()), self.objective, self.constraints, self._layout,
                                  self.structure, self._term_cache)
            self._traced, self._replay_version, self._replay_due = None, self._version, True
        elif self._replay_due:
            prog, cmap = self._trace_replay()
        elif self._traced is not None:
            prog, cmap = self._traced.program(), self._traced.cmap
        else:
            prog, cmap = assemble(list(self.variables.values()), self.objective, self.constraints, self._layout,
                                  self.structure, self._term_cache)
        self._compiled = (key, prog, cmap, [p.value for p in self.parameters.values()])
        return prog, cmap

    def _trace_replay(self) -> tuple[QuadraticProgram | NonlinearProgram, ColumnMap]:
        """Make the numeric replay of the current structure (``None`` where none applies); its first program.

        At the values of the compiled program, when it is current, the replay is made on it (and shares its
        arrays: a later program keeps the same ``P`` and ``C`` where no parameter reaches them); otherwise the
        general compile at the current values is made first.
        """
        key = (self._version, tuple(p.version for p in self.parameters.values()))
        current = self._compiled[1:3] if self._compiled is not None and self._compiled[0] == key else None
        self._traced, prog, cmap = Replay.build(list(self.variables.values()), self.objective, self.constraints,
                                                self._layout, self.structure, self._term_cache, compiled=current)
        replay = self._traced
        if replay is not None and replay.prog is not None and current is not None and \
                isinstance(current[0], QuadraticProgram):
            replay.prog = shared_matrices(replay.prog, current[0])
        self._replay_due = False
        return prog, cmap

    @property
    def _replay(self) -> Replay | None:
        """The numeric replay of the current structure, made now if it is still due (``None`` where none applies)."""
        if self._replay_due and self._replay_version == self._version:
            self._trace_replay()
        return self._traced

    @locked
    def compile(self, *, replay: bool = True) -> QuadraticProgram | NonlinearProgram:
        """The standard form (:mod:`qpcontrol.program`); cached until the problem or one of its parameters changes.

        After a parameter update only the numbers are recomputed (:mod:`qpcontrol.qp.replay`, made at the
        first :meth:`update` on the compiled program, so that a problem solved once never pays for it): the
        sparsity pattern stays that of the first compile.

        Parameters
        ----------
        replay : bool
            ``False`` assembles the program from scratch through the general path (not cached), the
            ground truth of the replay; the two agree to round-off.

        Raises
        ------
        InputError
            For an empty problem.
        """
        if not replay:
            if not self.variables:
                raise InputError("the problem is empty: declare at least one variable")
            return assemble(list(self.variables.values()), self.objective, self.constraints, self._layout,
                            self.structure, {})[0]
        return self._assembled()[0]

    @property
    @locked
    def replays(self) -> bool:
        """True when parameter updates are re-assembled by the numeric replay (:mod:`qpcontrol.qp.replay`).

        False before the first compile, for problems without parameters, for NLPs, and for
        expressions the replay cannot read (those use the general path after every update).  The
        replay is made at the first update after a compile; reading this property before makes
        it then (the same work, done once, and the same ``RuntimeError`` on a bug of the reading).
        """
        return self._replay is not None and self._replay_version == self._version

    # ------------------------------------------------------------------ solving
    @locked
    def solve(
        self,
        solver: str = "osqp",
        *,
        warm_start: bool = True,
        raise_on_failure: bool = False,
        allow_nonoptimal: bool = False,
        initial: Any = None,
        **options: Any,
    ) -> Solution:
        """Solve with any backend of :func:`qpcontrol.available_solvers`.

        The general path, the same on every call: compiles (or reuses the compiled form; after a
        parameter update, the numeric replay :mod:`qpcontrol.qp.replay`), delegates to
        :func:`qpcontrol.solvers.solve`, and keeps the backend's session for the next solve of this
        problem.  It builds no loop and compiles no code; a control loop is :meth:`loop`.  The answer's
        :attr:`~qpcontrol.solution.Solution.path` is ``"general"``.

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
            A snapshot: its values are those of this solve, whatever changes later.

        Raises
        ------
        SolverNotAvailable
            Unknown or uninstalled solver (before anything is built).
        SolverCapabilityError
            The solver cannot handle this problem class.
        InputError
            Unknown or invalid solver settings.
        """
        get_solver, solve = _solver_layer()
        get_solver(solver)
        if not isinstance(warm_start, (bool, np.bool_)):
            raise InputError(f"`warm_start` must be True or False; got {warm_start!r}")
        prog, cmap = self._assembled()
        x0 = None if initial is None else self._flat_point(prog, initial)
        sol = solve(prog, solver, settings=options, session=self._sessions.get(solver) if warm_start else None,
                    initial=x0, allow_nonoptimal=allow_nonoptimal)
        self._sessions[solver] = sol.session
        assert self._compiled is not None  # the answer is read with the values the program was compiled with
        sol.evaluator = SolveSnapshot(cmap, list(self.parameters.values()), self._variable_positions(prog),
                                      self._compiled[3], self._lock)
        _LOG.debug("qp.solve(%r): general path, %s", solver, sol.status)
        if raise_on_failure:
            sol.raise_for_status()
        return sol

    def _variable_positions(self, prog: QuadraticProgram | NonlinearProgram) -> dict[int, tuple[Variable, np.ndarray]]:
        """``id(variable) -> (variable, its positions in x)`` for the current structure."""
        if self._positions[0] != self._version:
            self._positions = (self._version, {id(v): (v, prog.variables[v.name]) for v in self.variables.values()})
        return self._positions[1]

    @locked
    def loop(self, solver: str = "daqp", *, settings: dict[str, Any] | None = None, jit: bool = False,
             allow_nonoptimal: bool = False) -> ControlLoop:
        """A control loop of this problem: everything a re-solve needs, built now, for ``loop.step(**values)``.

        The problem is lowered at its parameters' current values (:mod:`qpcontrol.qp.lowering`), and
        :class:`~qpcontrol.loop.ControlLoop` builds on it the CasADi functions of the numbers and of our certificate,
        DAQP's buffers, and, with ``jit=True``, their machine code in the per-user cache (:mod:`qpcontrol._cache`).
        Creating a loop costs tens of milliseconds (``info["build_time"]``; 0.1-1 s more with ``jit=True``); each
        step then costs microseconds.  The loop owns its parameter values, from the problem's now: steps do not
        change the problem, later updates do not reach the loop, and after a structural change its steps raise.

        Parameters
        ----------
        solver : {"daqp", "casadi:daqp"}
            The loop's solver (every other solver is available through :meth:`solve`).
        settings : dict, optional
            The solver's settings, checked now.
        jit : bool
            Compile the loop's functions to machine code (where a C compiler is found and
            ``QPCONTROL_JIT`` is not ``0``); ``loop.info["jit"]`` says why not otherwise.
        allow_nonoptimal : bool
            As for :meth:`solve`.

        Returns
        -------
        ControlLoop
            ``with qp.loop("daqp") as loop: sol = loop.step(J=J, q=q)``; ``sol.path`` says which path answered.

        Raises
        ------
        UsageError
            If the problem cannot loop (a nonlinear program, no parameter, a parametric weight, too
            large, ...), saying why; or for a solver without a loop.
        InputError
            For invalid settings.
        """
        from ..loop import ENGINES, ControlLoop
        from .lowering import lower, why_not

        started = time.perf_counter()  # the loop's build_time counts the assembly and the lowering too
        if solver not in ENGINES:
            raise UsageError(f"solver {solver!r} has no control loop; loops run {sorted(ENGINES)} "
                             "(every solver is available through qp.solve)")
        prog, _ = self._assembled()
        replay = self._replay if self.replays else None
        reason = why_not(replay, prog)
        if reason is not None:
            _LOG.debug("qp.loop(%r) refused: %s", solver, reason)
            raise UsageError(f"this problem cannot loop: {reason}; use qp.solve")
        assert replay is not None
        lowered = lower(replay, list(self.parameters.values()), self._variable_positions(prog), source=self,
                        started=started)
        return ControlLoop(lowered, solver, settings, jit=jit, allow_nonoptimal=allow_nonoptimal)

    @locked
    def evaluate(self, expr: Any, at: Any) -> Any:
        """Value of an expression (or the objective, ``qp.objective``) at a point of this problem.

        Parameters
        ----------
        expr : Expr, NonlinearExpr, QuadExpr or Parameter
        at : dict[str | Variable, array_like] or ndarray
            Values of all variables (by name or variable), or the flat vector.

        Raises
        ------
        InputError, DimensionError
            For a missing or misshapen value.
        """
        from .evaluate import evaluate

        prog, cmap = self._assembled()
        return evaluate(cmap, self._flat_point(prog, at), expr)

    # ------------------------------------------------------------- linearising
    @locked
    def linearize(self, at: Any) -> QP:
        r"""The QP of this problem with every casadi function linearised at a point (eq. 81).

        :math:`\phi(e) \approx \phi(\hat e) + J(\hat e)(e - \hat e)`.  The new
        problem shares this problem's variables, so ``sol[q]`` works on it.

        Parameters
        ----------
        at : dict[str | Variable, array_like] or ndarray
            Values of all variables (by name or variable), or the flat vector.
        """
        prog, cmap = self._assembled()
        x = self._flat_point(prog, at)
        return linearized(self, cmap, x)

    def _flat_point(self, prog: QuadraticProgram | NonlinearProgram, at: Any) -> np.ndarray:
        return flat_point(list(self.variables.values()), prog, at)


def _restore(mark: Any, state: dict[str, Any]) -> QP:
    """A problem loaded or copied with the renumbering ``mark``: what holds ids of its own is made again."""
    (qp := QP.__new__(QP)).__setstate__(_without_id_caches(state) if renumbering_of(mark).shift else state)
    return qp


def _without_id_caches(state: dict[str, Any]) -> dict[str, Any]:
    """``state`` without the caches that hold the old ids (the replay and the terms': made anew when needed)."""
    state.update(_term_cache={}, _traced=None, _replay_version=-1, _replay_due=False, _positions=(-1, {}))
    return state


@functools.lru_cache(maxsize=1)
def _solver_layer() -> tuple[Any, Any]:
    """``(get_solver, solve)`` of :mod:`qpcontrol.solvers`, imported on first use (start-up stays light)."""
    from ..solvers import get_solver, solve

    return get_solver, solve

r"""The compiled re-solve: ``qp.update(...)`` then ``qp.solve("daqp")`` of a small problem, in a control loop.

Once a problem's numbers come from the replay's compiled kernel
(:mod:`qpcontrol.qp.replay_kernel`) and it has been solved to optimality
:data:`PLAN_AFTER` times with DAQP (the same solver, settings and structure),
:meth:`QP.solve <qpcontrol.QP.solve>` builds a :class:`ResolvePlan`, once: the kernel's
expressions, densified as DAQP takes them, feed one
:class:`~qpcontrol.solvers.daqp_loop.DaqpLoop` (numbers, DAQP, our
certificate).  A plan is used only after it reproduced the general path's
answer at the solve that built it, and only for the same solver, settings,
structure and parameters, in the thread that built it, without ``initial`` and
with ``warm_start`` (the default).  ``casadi:daqp`` gets a plan only at the
registry's settings: CasADi reports no status from a solver inside a function,
so there the certificate alone decides, and settings that stop DAQP early
would make a stop the general path reports as a failure come back certified;
its answers carry no ``raw_status`` and no ``iterations``.

Its answer is a :class:`~qpcontrol.solution.Solution` like any other: the
point, its multipliers, our residuals and an evaluator bound to this solve's
parameter values; the program record is built from this solve's numbers
when it is first read (:meth:`~qpcontrol.solution.Solution.deferred`).  Any
step the plan cannot certify (DAQP not optimal, a residual above the
tolerance, a number that is not finite, contradictory sides) is solved again
by the general path, which reports it exactly as without a plan.
"""

from __future__ import annotations

from threading import get_ident
from typing import Any

import numpy as np

from ..solution import RESIDUAL_KEYS, Solution, Status
from ..tolerances import EXACT
from .evaluate import SolveSnapshot
from .parameters import Parameter
from .replay_checks import close

__all__ = ["ResolvePlan", "PlanSlot", "PLAN_AFTER"]

_FLOAT64 = np.dtype(np.float64)

#: solves of one problem with one solver (same settings, structure unchanged) before a plan is built
PLAN_AFTER = 3
#: the solvers a plan serves, and the engine of :class:`~qpcontrol.solvers.daqp_loop.DaqpLoop` each runs
ENGINES = {"daqp": "daqp", "casadi:daqp": "casadi"}


def _dense(ca: Any, nz: Any, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]) -> Any:
    """The dense ``SX`` matrix with the CSC pattern ``(indices, indptr)`` and nonzeros ``nz``."""
    sparsity = ca.Sparsity(shape[0], shape[1], np.asarray(indptr).tolist(), np.asarray(indices).tolist())
    return ca.densify(ca.SX(sparsity, nz))


def _program_symbols(replay: Any) -> Any:
    """The replay's program as expressions of its kernel's tape vector, dense as DAQP takes it."""
    import casadi as ca

    from ..solvers.daqp_loop import ProgramSymbols

    sym, base, n = replay.kernel.symbolic, replay.base, replay.cmap.n
    if "P" in sym:
        p_indices, p_indptr = replay.P_pattern
        H = _dense(ca, sym["P"], p_indices, p_indptr, (n, n))
    else:
        H = ca.SX(ca.DM(base.P.toarray()))
    if "C" in sym:
        indices, indptr, shape = replay.C_pattern
        At = _dense(ca, sym["C"], indices, indptr, shape).T
    else:
        At = ca.SX(ca.DM(base.C.toarray().T.copy()))
    l, u = ca.SX(ca.DM(base.l)), ca.SX(ca.DM(base.u))
    if replay.lu is not None:
        rows = replay.lu_rows.tolist()
        l[rows], u[rows] = sym["l"], sym["u"]
    lb = sym["lb"] if "lb" in sym else ca.SX(ca.DM(base.lb))
    ub = sym["ub"] if "ub" in sym else ca.SX(ca.DM(base.ub))
    return ProgramSymbols(H=H, At=At, q=sym["q"], l=l, u=u, lb=lb, ub=ub, r=sym["r"], check=sym["check"])


class ResolvePlan:
    """One problem's compiled re-solve with one DAQP setting (module docstring)."""

    def __init__(self, qp: Any, solver: str, options: dict[str, Any], settings: dict[str, Any]):
        from ..solvers.casadi_conic import casadi_version
        from ..solvers.daqp_ import _version
        from ..solvers.daqp_loop import DaqpLoop

        replay = qp._replay
        kernel = replay.kernel
        prog = replay.program()
        self.solver, self.version = solver, qp._version
        self.options = dict(options)
        self.thread = get_ident()
        engine = ENGINES[solver]
        self._loop = DaqpLoop([kernel.symbolic["z"]], _program_symbols(replay), prog.l == prog.u, settings, engine)
        self._kernel = kernel  # its numbers of a solve's tape give that solve's program
        # the kernel's tape holds the parameters' values in order, nothing else (no non-affine steps)
        self._params = [p for p, _ in replay.tape.params]
        self._z = self._loop.inputs[0]
        assert self._z.size == sum(p.size for p in self._params)
        #: name -> (parameter, shape, first and end entry in the tape)
        self._layout = {p.name: (p, p.shape, first, first + p.size) for p, first in replay.tape.params}
        self._epoch = qp._epoch
        self._synced = -1  # the epoch whose values the tape holds
        self._staged: tuple[np.ndarray, int] | None = None  # the last staged tape and the epoch it made
        self._replay = replay
        params = list(qp.parameters.values())
        self._n_params = len(params)  # a parameter declared later (problems never lose one) retires the plan
        self._snapshot = (replay.cmap, params, qp._positions[1])
        self._others = [p for p in params if p.name not in self._layout]  # values not on the tape
        self._solver_version = _version() if engine == "daqp" else casadi_version()
        self._n = prog.n

    @property
    def compiled(self) -> bool:
        """True once the plan runs compiled machine code (:mod:`qpcontrol._casadi_jit`)."""
        return self._loop.compiled

    def applies(self, qp: Any, solver: str, options: dict[str, Any], warm_start: bool, initial: Any) -> bool:
        """True if ``qp.solve(solver, **options)`` may be answered by this plan."""
        return (solver == self.solver and qp._version == self.version and warm_start and initial is None
                and options == self.options and get_ident() == self.thread and len(qp.parameters) == self._n_params)

    def stage(self, values: dict[str, Any]) -> bool:
        """``qp.update(**values)`` for a control loop: True if done, False to leave it to the general update.

        Each value must be a float64 array of its parameter's shape (anything else, an unknown name or a
        value that is not finite returns False and changes nothing).  The values are written into a copy
        of the tape, which becomes read-only; each parameter's value is a view of it
        (:meth:`~qpcontrol.qp.parameters.Parameter.assign_views`).
        """
        if get_ident() != self.thread:  # the tape is this thread's
            return False
        if self._synced != self._epoch[0]:
            self._gather()
        epoch = self._epoch[0]
        new = self._z.copy()
        placed = []
        layout = self._layout
        for k, v in values.items():
            hit = layout.get(k)
            if hit is None or type(v) is not np.ndarray or v.dtype is not _FLOAT64 or v.shape != hit[1]:
                return False
            new[hit[2]:hit[3]] = v if v.ndim == 1 else v.ravel()
            placed.append((hit[0], hit[2]))
        if not placed or not np.isfinite(new).all() or self._epoch[0] != epoch:  # (changed meanwhile: general path)
            return False
        new.setflags(write=False)
        Parameter.assign_views(new, placed)
        self._staged = (new, self._epoch[0])
        return True

    def _gather(self) -> None:
        np.concatenate([p.value.ravel() for p in self._params], out=self._z)  # the tape: the values in order
        self._synced = self._epoch[0]

    def solve(self, allow_nonoptimal: bool) -> Solution | None:
        """The certified optimum at the parameters' current values, or ``None`` (take the general path)."""
        epoch, staged = self._epoch[0], self._staged
        tape = staged[0] if staged is not None and staged[1] == epoch else None
        if self._synced != epoch:
            if tape is not None:
                np.copyto(self._z, tape)
                self._synced = epoch
            else:
                self._gather()
        got = self._loop.run()
        if got is None:
            return None
        x, lam, exitflag, info = got
        x.setflags(write=False)
        values = self._loop.verdict_values()
        if tape is None:  # the values came through the general update: this solve's copy
            tape = self._z.copy()
            tape.setflags(write=False)
        cmap, params, positions = self._snapshot
        others = [p.value for p in self._others] if self._others else ()
        return Solution.deferred(
            {"status": Status.OPTIMAL, "x": x, "objective": values[-2], "solver": self.solver,
             "solver_version": self._solver_version, "raw_status": exitflag, "iterations": info["iterations"],
             "setup_time": info["setup_time"], "solve_time": info["solve_time"], "message": "",
             "allow_nonoptimal": allow_nonoptimal, "session": None,
             "evaluator": SolveSnapshot(cmap, params, positions, (self._values_at, (tape, others)))},
            (self._later, (lam, values, tape)))

    def _values_at(self, tape: np.ndarray, others: Any) -> list[np.ndarray]:
        """The snapshot's parameter values: views of the solve's (read-only) tape, and the others'."""
        rest = iter(others)
        out = []
        for p in self._snapshot[1]:
            hit = self._layout.get(p.name)
            if hit is None:
                out.append(next(rest))
            elif p._source is not None and p._source[0] is tape:  # still this solve's value: the same object
                out.append(p.value)
            else:
                out.append(tape[hit[2]:hit[3]].reshape(hit[1]))
        return out

    def _later(self, lam: np.ndarray, values: list[float], tape: np.ndarray) -> dict[str, Any]:
        """The deferred attributes of an answer: multipliers, residuals, and the program of its tape."""
        lam.flags.writeable = False
        n = self._n
        numbers = np.asarray(self._kernel.function(tape), dtype=np.float64).ravel()
        return {"y": lam[n:], "z": lam[:n], "residuals": dict(zip(RESIDUAL_KEYS, values)),
                "program": self._replay.program_of_kernel(numbers)}


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is b
    scale = 1.0 + float(np.max(np.abs(b), initial=0.0))
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= EXACT.atol * scale))


class PlanSlot:
    """A problem's plan, and the count of solves that leads to one (kept by :class:`~qpcontrol.QP`)."""

    def __init__(self) -> None:
        self.plan: ResolvePlan | None = None
        self._key: tuple[Any, ...] | None = None
        self._count = 0
        self._refused: tuple[Any, ...] | None = None

    def after(self, qp: Any, solver: str, options: dict[str, Any], warm_start: bool, initial: Any,
              sol: Solution) -> None:
        """Count a general solve; build (and check) a plan at the :data:`PLAN_AFTER`-th like it."""
        if not (sol.is_optimal and warm_start and initial is None):
            return
        replay = qp._replay
        if solver not in ENGINES or not qp.replays or replay.kernel is None:
            return
        if ENGINES[solver] == "casadi" and options:
            # CasADi reports no status from inside a function, so the certificate alone would decide: with
            # settings that can stop DAQP early (iter_limit, time_limit, ...) the general path reports such a
            # stop as a failure; the plan runs casadi:daqp at the registry's settings only
            return
        plan = self.plan
        if plan is not None and plan.applies(qp, solver, options, warm_start, initial):
            return  # a step the plan declined (another equality pattern, numbers it leaves to the general path)
        # a lasting mismatch (solver, settings, structure, parameters, thread) counts towards a new plan
        key = (solver, qp._version, tuple(sorted(options.items(), key=lambda kv: kv[0])), get_ident(),
               len(qp.parameters))
        if key == self._refused:
            return
        self._count = self._count + 1 if key == self._key else 1
        self._key = key
        if self._count < PLAN_AFTER:
            return
        self._count = 0
        from ..solvers.registry import get_solver, merge_settings

        try:
            plan = ResolvePlan(qp, solver, options, merge_settings(get_solver(solver).defaults, options))
            got = plan.solve(sol.allow_nonoptimal)
        except Exception:  # noqa: BLE001 - a problem the plan cannot express keeps the general path
            got = None
        if got is None or not (_same(got.x, sol.x) and _same(got.y, sol.y) and _same(got.z, sol.z)
                               and all(close(getattr(got.program, k), getattr(sol.program, k))
                                       for k in ("P", "q", "C", "l", "u", "lb", "ub"))):
            self._refused, self.plan = key, None
            return
        self.plan = plan

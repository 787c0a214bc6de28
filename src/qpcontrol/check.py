r"""The cross-validation engine behind ``qpcontrol check``: problem files x solvers x seeds, against closed forms.

A run is a list of :class:`Task` records, one per (problem, seed, solver) plus one per
(problem, seed) for the closed form; an executor (:mod:`qpcontrol.executors`) runs
:func:`execute` on each, in worker processes or on a Dask cluster, and :func:`finalize` turns the
records into verdicts.  Every task is self-contained (it carries the validated problem, not a
path), so it runs the same anywhere; a worker builds each (problem, seed) once and keeps it for
the next solver.

**Agreement** (the acceptance rules of the project's RELIABILITY notes, rule 4): with
:math:`\varepsilon` the relative tolerance of the solver's tier (or of the file's ``tolerance``),
a solver agrees if it reports ``optimal`` and

.. math::
    \frac{\|x - x_{\text{ref}}\|_\infty}{\max(1, \|x_{\text{ref}}\|_\infty)} \le C\varepsilon
    \quad\text{and}\quad \frac{|f - f_{\text{ref}}|}{\max(1, |f_{\text{ref}}|)} \le C\varepsilon,
    \qquad C = 10,

over the variables the closed form fixes (only the objective where the minimiser is not
unique); where the file expects ``infeasible`` or ``unbounded`` it agrees if it reports that.
The closed-form row agrees if its two independent closed forms agree within
:math:`C\varepsilon_{\text{exact}}` and a literal ``expected.objective`` within the file's tier
(``high`` by default).
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, Callable, Iterable

import numpy as np

from .exceptions import ProblemFileError, QPControlError

__all__ = ["Task", "plan", "execute", "execute_limited", "failure_record", "unavailable_record", "solve_case", "needs", "finalize", "run", "exit_code", "RECORD_KEYS",
           "CLOSED_FORM", "C_FACTOR", "comparable"]

#: solver name of the closed-form row.
CLOSED_FORM = "closed-form"

#: the constant C of the agreement rule (module docstring; RELIABILITY rule 4).
C_FACTOR = 10.0

#: every record has these keys (the JSON lines of ``qpcontrol check --json``).
RECORD_KEYS = ("problem", "kind", "seed", "solver", "status", "expected", "verdict", "objective",
               "reference_objective", "max_deviation", "deviation", "primal_residual", "dual_residual",
               "duality_gap", "tolerance", "time", "message")

#: verdicts that make ``qpcontrol check`` exit 1.
FAILING = frozenset({"disagree", "failed"})

#: the status of a record whose file's data were refused when the problem was built (exit code 2).
INVALID = "invalid"


@dataclass(frozen=True)
class Task:
    """One unit of work: a problem (validated, picklable), a seed for its generated data, a solver.

    ``solver`` is None for the closed-form row.  ``timeout`` bounds the task in seconds.
    """

    spec: Any
    seed: int | None
    solver: str | None
    timeout: float
    index: int = 0


def plan(specs: Iterable[Any], *, solvers: list[str] | None = None, seeds: int = 1,
         timeout: float = 60.0) -> list[Task]:
    """The tasks of a run: for every problem and seed, the closed form and each selected solver.

    Parameters
    ----------
    specs : iterable of ProblemSpec
    solvers : list of str, optional
        Restrict to these (intersected with each file's own ``solvers``); default every installed solver.
    seeds : int
        Problems with a ``data.random`` table run with seeds ``seed, seed + 1, ..., seed + seeds - 1``;
        the others once.
    timeout : float
        Seconds per task, unless the file says otherwise.
    """
    from .solvers import available_solvers

    installed = [s.name for s in available_solvers()]
    out: list[Task] = []
    for spec in specs:
        names = [s for s in (spec.solvers or installed) if s in installed and (solvers is None or s in solvers)]
        seed_list = [None] if spec.seed is None else [spec.seed + k for k in range(max(1, seeds))]
        for seed in seed_list:
            for solver in [None, *names]:
                out.append(Task(spec, seed, solver, spec.timeout or timeout, len(out)))
    return out


# --------------------------------------------------------------------------- worker side
_CASES: OrderedDict[tuple[str, str, int | None], Any] = OrderedDict()
_CACHE_SIZE = 16


def _case(spec: Any, seed: int | None) -> tuple[Any, float]:
    """Build (or reuse) the case of ``spec`` for ``seed``: ``(case or exception, build seconds)``."""
    from .problem_files import build_case

    key = (spec.digest, spec.path, seed)
    if key in _CASES:
        _CASES.move_to_end(key)
        return _CASES[key]
    t0 = time.perf_counter()
    try:
        case: Any = build_case(spec, seed)
        case.extras["needs"] = needs(case.program)
    except QPControlError as exc:
        case = exc
    except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
        case = exc
    entry = (case, time.perf_counter() - t0)
    _CASES[key] = entry
    while len(_CASES) > _CACHE_SIZE:
        _CASES.popitem(last=False)
    return entry


def needs(prog: Any) -> set[str]:
    """The capabilities a solver needs for ``prog``: inequalities, and a singular (semidefinite) P."""
    from .tolerances import PSD_RTOL

    needs = {"equality"}
    if prog.has_inequalities:
        needs.add("inequality")
    P = prog.P.toarray()
    if P.size:
        lam = np.linalg.eigvalsh(P)
        if lam[0] <= PSD_RTOL * max(1.0, float(np.max(np.abs(lam)))):
            needs.add("semidefinite")
    return needs


def _base(task: Task) -> dict[str, Any]:
    spec = task.spec
    rec: dict[str, Any] = {k: None for k in RECORD_KEYS}
    rec.update(problem=spec.path, kind=spec.kind, seed=task.seed, solver=task.solver or CLOSED_FORM,
               expected=spec.expected.get("status", "optimal"), message="")
    return rec


def _scaled(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = float(np.max(np.abs(np.asarray(a, dtype=float) - b), initial=0.0))
    return d, d / max(1.0, float(np.max(np.abs(b), initial=0.0)))


def _closed_form_record(task: Task, case: Any, build_time: float) -> dict[str, Any]:
    from .tolerances import EXACT, tier

    rec = _base(task)
    rec.update(status="optimal" if rec["expected"] == "optimal" else rec["expected"], objective=case.objective,
               reference_objective=case.objective, time=build_time, verdict="reference", tolerance="exact",
               message=case.closed_form)
    dev = case.cross_check
    bound = C_FACTOR * EXACT.rtol
    ok = dev is None or dev <= bound
    lit = task.spec.expected.get("objective")
    if lit is not None and case.objective is not None and task.spec.kind != "qp":
        t = tier(task.spec.tolerance or "high")
        d_lit = abs(case.objective - lit) / max(1.0, abs(lit))
        ok = ok and d_lit <= C_FACTOR * t.rtol
        rec["reference_objective"] = lit
        dev = d_lit if dev is None else max(dev, d_lit)
        rec["message"] += f"; expected.objective {lit!r} at tier {t.name}"
    if dev is not None:
        rec.update(deviation=dev, verdict="agree" if ok else "disagree")
        if not ok:
            rec["message"] += f"; the closed forms differ by {dev:.3g} (> {bound:.1g})"
    return rec


def comparable(rec: dict[str, Any], spec_tolerance: str | None, solver_tier: str) -> float:
    """The bound ``C * eps`` a record's scaled deviation is held to (module docstring)."""
    from .tolerances import tier

    return C_FACTOR * tier(spec_tolerance or solver_tier).rtol


def _solver_record(task: Task, case: Any) -> dict[str, Any]:
    from .solvers import get_solver

    spec = task.spec
    rec = _base(task)
    info = get_solver(task.solver or "")
    missing = sorted(case.extras["needs"] - set(info.capabilities))
    rec["tolerance"] = spec.tolerance or info.tolerance.name
    if missing:
        rec.update(status="skipped", verdict="skipped", message=f"{info.name} lacks {', '.join(missing)}")
        return rec
    t0 = time.perf_counter()
    values, objective = solve_case(case, info.name, rec)
    rec["time"] = time.perf_counter() - t0
    rec["reference_objective"] = case.objective
    if rec["expected"] != "optimal":
        rec["verdict"] = "agree" if rec["status"] == rec["expected"] else "disagree"
    elif values is None:
        rec["verdict"] = "failed"
    else:
        rec["objective"] = objective
        devs, scaled = [0.0], [0.0]
        for name, ref in case.reference.items():
            d, s = _scaled(values[name], ref)
            devs.append(d)
            scaled.append(s)
        if case.objective is not None:
            d, s = _scaled(np.array([objective]), np.array([case.objective]))
            devs.append(d)
            scaled.append(s)
        rec.update(max_deviation=max(devs), deviation=max(scaled))
        if case.objective is None and not case.reference:
            rec["verdict"] = "pending"  # compared with the other solvers in finalize()
        else:
            bound = comparable(rec, spec.tolerance, info.tolerance.name)
            rec["verdict"] = "agree" if rec["deviation"] <= bound else "disagree"
            if rec["verdict"] == "disagree":
                rec["message"] = (f"deviates from the closed form by {rec['deviation']:.3g} (scaled) > {bound:.1g}; "
                                  + rec["message"]).rstrip("; ")
    return rec


def solve_case(case: Any, solver: str, rec: dict[str, Any]) -> tuple[dict[str, Any] | None, float | None]:
    """Solve a case with ``solver``: the values of its variables and its objective (None, None if not optimal).

    A case may carry its own procedure (``extras["runner"]``: solver -> values, e.g. the
    lexicographic QPs of a prioritised stack, with ``extras["objective_of"]``); otherwise its program
    goes to :func:`qpcontrol.solvers.solve`.  The record gets the status, residuals and message.
    """
    from .exceptions import SolveError
    from .solvers import solve

    runner = case.extras.get("runner")
    if runner is not None:
        try:
            values = runner(solver)
        except SolveError as exc:
            rec.update(status=exc.status or "solver_error", message=str(exc))
            return None, None
        rec.update(status="optimal", message="")
        return values, float(case.extras["objective_of"](values))
    sol = solve(case.program, solver)
    res = sol.residuals
    rec.update(status=sol.status.value, primal_residual=res.get("primal"), dual_residual=res.get("dual"),
               duality_gap=res.get("gap"), message=sol.message)
    if not sol.is_optimal:
        return None, None
    return {name: sol[name] for name in case.program.variables}, sol.objective


def execute(task: Task) -> dict[str, Any]:
    """Run one task and return its record (never raises for a problem or solver failure).

    Raises
    ------
    SolverNotAvailable
        Only for a solver name no check had caught before (the command validates names first).
    """
    case, build_time = _case(task.spec, task.seed)
    if isinstance(case, Exception):
        rec = _base(task)
        # a file whose data its law refuses is bad input (exit 2), not a failed solve
        status = INVALID if isinstance(case, ProblemFileError) else "error"
        what = "refused" if status == INVALID else "building the problem failed"
        rec.update(status=status, verdict="failed", message=f"{what}: {case}")
        return rec
    if task.solver is None:
        return _closed_form_record(task, case, build_time)
    try:
        rec = _solver_record(task, case)
    except QPControlError as exc:
        rec = _base(task)
        rec.update(status="solver_error", verdict="failed", message=f"{type(exc).__name__}: {exc}")
    known = task.spec.known_issues.get(rec["solver"])
    if known is not None and rec["verdict"] in FAILING:
        rec["verdict"] = "known issue"
        rec["message"] = f"known issue: {known}; {rec['message']}"
    return rec


def execute_limited(task: Task) -> dict[str, Any]:
    """:func:`execute` in a thread, given up after ``task.timeout`` seconds (for executors that cannot kill)."""
    import threading

    box: list[dict[str, Any]] = []

    def target() -> None:
        try:
            box.append(execute(task))
        except BaseException as exc:  # noqa: BLE001 - reported as the task's outcome
            box.append(failure_record(task, "solver_error", f"{type(exc).__name__}: {exc}"))

    th = threading.Thread(target=target, daemon=True)
    th.start()
    th.join(task.timeout)
    if not box:
        return failure_record(task, "timeout", f"stopped after {task.timeout:g} s")
    return box[0]


def failure_record(task: Task, status: str, message: str) -> dict[str, Any]:
    """The record of a task that did not come back (``timeout``, or ``solver_error`` for a dead worker)."""
    rec = _base(task)
    rec.update(status=status, verdict="failed", message=message)
    known = task.spec.known_issues.get(rec["solver"])
    if known is not None:
        rec["verdict"], rec["message"] = "known issue", f"known issue: {known}; {message}"
    return rec


def invalid_file_record(path: str, reason: str) -> dict[str, Any]:
    """The record of a problem file that does not load (bad TOML, a missing or wrong key): status ``invalid``."""
    rec: dict[str, Any] = {k: None for k in RECORD_KEYS}
    rec.update(problem=path, solver=CLOSED_FORM, status=INVALID, verdict="failed", message=reason)
    return rec


def unavailable_record(path: str, reason: str) -> dict[str, Any]:
    """The record of a problem file whose kind cannot run here (its law is not importable)."""
    rec: dict[str, Any] = {k: None for k in RECORD_KEYS}
    rec.update(problem=path, solver=CLOSED_FORM, status="unavailable", verdict="skipped", message=reason)
    return rec


# --------------------------------------------------------------------------- parent side
def finalize(records: list[dict[str, Any]], tasks: list[Task]) -> list[dict[str, Any]]:
    """Verdicts that need every solver: problems without a closed form are compared with the median objective."""
    groups: dict[tuple[str, Any], list[int]] = {}
    for i, rec in enumerate(records):
        if rec["verdict"] == "pending":
            groups.setdefault((rec["problem"], rec["seed"]), []).append(i)
    for idx in groups.values():
        f_ref = float(np.median([records[i]["objective"] for i in idx]))
        for i in idx:
            rec = records[i]
            d, s = _scaled(np.array([rec["objective"]]), np.array([f_ref]))
            bound = comparable(rec, tasks[i].spec.tolerance, rec["tolerance"])
            rec.update(reference_objective=f_ref, max_deviation=d, deviation=s,
                       verdict="agree" if s <= bound else "disagree")
            if rec["verdict"] == "disagree":
                rec["message"] = f"objective deviates from the solvers' median by {s:.3g} (scaled) > {bound:.1g}"
    return records


def run(specs: list[Any], *, solvers: list[str] | None = None, seeds: int = 1, jobs: int = 1,
        cluster: str | None = None, timeout: float = 60.0, progress: Callable[[dict[str, Any]], None] | None = None,
        target: str | None = None) -> list[dict[str, Any]]:
    """Plan, execute (locally with ``jobs`` worker processes, or on the Dask scheduler ``cluster``) and finalize.

    Parameters
    ----------
    specs : list of ProblemSpec
    solvers, seeds, timeout : see :func:`plan`
    jobs : int
        Local worker processes (ignored with ``cluster``).
    cluster : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``).
    progress : callable, optional
        Called with each record as it arrives.
    target : str, optional
        ``"module:function"`` run per task instead of :func:`execute` (tests inject faults with it).

    Returns
    -------
    list of dict
        One record per task, in plan order (keys :data:`RECORD_KEYS`).
    """
    from .executors import DaskExecutor, LocalExecutor

    tasks = plan(specs, solvers=solvers, seeds=seeds, timeout=timeout)
    ex: Any = DaskExecutor(cluster) if cluster else LocalExecutor(jobs)
    # the local workers can be killed at the time limit; a Dask task must bound its own time
    fn = target or ("qpcontrol.check:execute_limited" if cluster else "qpcontrol.check:execute")
    try:
        records = ex.map(tasks, target=fn, failure=failure_record, progress=progress)
    finally:
        ex.close()
    return finalize(records, tasks)


def exit_code(records: list[dict[str, Any]]) -> int:
    """The exit code of ``qpcontrol check``: 2, 1 or 0.

    2 if a file's data were refused when its problem was built (bad input); else 0 if every record
    agrees (or is a reference, skipped or a known issue), 1 otherwise.
    """
    if any(r["status"] == INVALID for r in records):
        return 2
    return 1 if any(r["verdict"] in FAILING for r in records) else 0


def clean(value: Any) -> Any:
    """A JSON-safe value: NaN and infinities become None, numpy scalars Python numbers."""
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value

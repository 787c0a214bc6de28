r"""Running the benchmark: one (member, solver) task solves the member under every preset, records as dicts.

A task goes through the executors of :mod:`qpcontrol.executors` (worker processes with a time
limit per task, or a Dask cluster), like the tasks of ``qpcontrol check``.  Each solve is
:func:`qpcontrol.solvers.solve` with the preset's settings (:func:`.presets.settings`); the record
keeps what qpbenchmark keeps and the errors against the member's reference:

* ``found``: the backend's own claim of a solution (its "optimal", even where our certificate
  then refused it or an LP proved the problem infeasible or unbounded: qpbenchmark's ``found``);
* ``runtime``: the backend's setup plus solve time [s] (our certificate's work excluded);
* ``primal_residual``, ``dual_residual``, ``duality_gap``: qpsolvers' definitions (absolute,
  infinity norm) at the backend's point and multipliers, written for our standard form
  :math:`l \le Cx \le u,\ lb \le x \le ub` with multipliers ``y`` (rows) and ``z`` (bounds):
  :math:`r_p = \max(0, (Cx - u)^+, (l - Cx)^+, (lb - x)^+, (x - ub)^+)` (equality rows
  :math:`|Cx - l|`), :math:`r_d = \|Px + q + C^\top y + z\|_\infty`,
  :math:`r_g = |x^\top P x + q^\top x + u^\top y^+ + l^\top y^- + ub^\top z^+ + lb^\top z^-|`
  (the finite sides only), ``inf`` when nothing was found (as qpsolvers returns);
* ``x_error``, ``f_error``: :func:`.members.x_error`, :func:`.members.f_error`.

A solve that exceeds the preset's time limit is stopped by the executor and recorded as not
found with ``runtime`` equal to the limit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..exceptions import InputError, QPControlError
from .members import Member, f_error, x_error
from .metrics import RECORD_KEYS
from .presets import PRESET_NAMES, PRESETS, settings

__all__ = ["BenchTask", "plan", "execute", "execute_limited", "bounded", "failure_records", "run", "qpsolvers_residuals",
           "claimed", "fill_point"]


@dataclass(frozen=True)
class BenchTask:
    """One member, one solver, the presets to run; ``spec`` is the member (the executors group by its path)."""

    spec: Member
    solver: str
    presets: tuple[str, ...]
    timeout: float
    seed: None = None


def plan(members: list[Member], solvers: list[str] | None = None,
         presets: tuple[str, ...] = PRESET_NAMES) -> list[BenchTask]:
    """The tasks: every member with every capable installed solver (or those named)."""
    from ..check import needs
    from ..solvers import available_solvers

    infos = [s for s in available_solvers() if solvers is None or s.name in solvers]
    limit = sum(PRESETS[p].runtime for p in presets) + 30.0  # every preset's time limit, and start-up
    out = []
    for m in members:
        need = needs(m.program)
        for info in infos:
            if need <= set(info.capabilities):
                out.append(BenchTask(m, info.name, tuple(presets), limit))
    return out


def claimed(sol: Any) -> bool:
    """The backend's own "found": optimal, or its "optimal" refused by our residual check.

    Refused whatever status our checks then give (inaccurate, or infeasible/unbounded where an LP
    proves it): qpbenchmark counts the backend's claim, and judges its point by the residuals.
    """
    from ..solution import Status

    return sol.status == Status.OPTIMAL or "solver reported optimal" in (sol.message or "")


def qpsolvers_residuals(prog: Any, x: np.ndarray, y: np.ndarray | None, z: np.ndarray | None
                        ) -> tuple[float, float, float]:
    """``(primal, dual, gap)`` of the module docstring (qpsolvers' definitions on our standard form)."""
    P, C = prog.P, prog.C
    Cx = C @ x
    eq = prog.l == prog.u
    parts = [0.0]
    if eq.any():
        parts.append(float(np.max(np.abs(Cx[eq] - prog.l[eq]))))
    ineq = ~eq
    if ineq.any():
        with np.errstate(invalid="ignore"):
            parts += [float(np.max(Cx[ineq] - prog.u[ineq])), float(np.max(prog.l[ineq] - Cx[ineq]))]
    parts += [float(np.max(prog.lb - x, initial=-np.inf)), float(np.max(x - prog.ub, initial=-np.inf))]
    primal = max(p for p in parts if not np.isnan(p))
    if y is None or z is None:
        return primal, float("inf"), float("inf")
    dual = float(np.max(np.abs(P @ x + prog.q + C.T @ y + z), initial=0.0))
    yp, ym, zp, zm = np.maximum(y, 0), np.minimum(y, 0), np.maximum(z, 0), np.minimum(z, 0)

    def side(v: np.ndarray, w: np.ndarray) -> float:
        fin = np.isfinite(v)
        return float(v[fin] @ w[fin])

    gap = float(x @ (P @ x) + prog.q @ x + side(prog.u, yp) + side(prog.l, ym) + side(prog.ub, zp)
                + side(prog.lb, zm))
    return primal, dual, abs(gap)


def fill_point(rec: dict[str, Any], member: Member, sol: Any) -> None:
    """``found``, the qpsolvers residuals and the errors against ``member``'s reference, from a Solution."""
    rec["found"] = claimed(sol)
    point = (sol.x, sol.y, sol.z) if sol.x is not None else sol.extras.get("raw_point", (None, None, None))
    if rec["found"] and point[0] is not None:
        x = np.asarray(point[0], dtype=float)
        y = None if point[1] is None else np.asarray(point[1], dtype=float)
        z = None if point[2] is None else np.asarray(point[2], dtype=float)
        rec["primal_residual"], rec["dual_residual"], rec["duality_gap"] = qpsolvers_residuals(member.program, x, y, z)
        rec["x_error"] = x_error(member, x)
        rec["f_error"] = f_error(member, member.program.objective(x))
    else:
        rec["primal_residual"] = rec["dual_residual"] = rec["duality_gap"] = float("inf")


def _record(task: BenchTask, preset: str) -> dict[str, Any]:
    m = task.spec
    rec: dict[str, Any] = {k: None for k in RECORD_KEYS}
    rec.update(problem=m.name, family=m.provenance.get("family"), solver=task.solver, preset=preset, found=False,
               expected=m.expected, message="")
    return rec


def _solve(task: BenchTask, preset: str) -> dict[str, Any]:
    from ..solvers import solve

    rec = _record(task, preset)
    opts, source = settings(task.solver, preset)
    try:
        sol = solve(task.spec.program, task.solver, settings=opts, allow_nonoptimal=True)
    except InputError as exc:  # the backend refuses qpbenchmark's names: run at our registry's settings
        sol = solve(task.spec.program, task.solver, allow_nonoptimal=True)
        source = f"registry (preset settings refused: {exc})"
    rec["settings"] = source
    rec.update(status=sol.status.value, runtime=float(sol.setup_time + sol.solve_time), message=sol.message or "")
    fill_point(rec, task.spec, sol)
    if rec["runtime"] > PRESETS[preset].runtime:  # over the time limit: qpbenchmark's timeout
        rec.update(found=False, runtime=PRESETS[preset].runtime, message="over the time limit; " + rec["message"])
    return rec


def execute(task: BenchTask) -> list[dict[str, Any]]:
    """The records of one task, one per preset (a failing solve is a record, never an exception)."""
    out = []
    for preset in task.presets:
        t0 = time.perf_counter()
        try:
            out.append(_solve(task, preset))
        except QPControlError as exc:
            rec = _record(task, preset)
            rec.update(status="solver_error", runtime=time.perf_counter() - t0, primal_residual=float("inf"),
                       dual_residual=float("inf"), duality_gap=float("inf"), message=f"{type(exc).__name__}: {exc}")
            out.append(rec)
    return out


def bounded(fn: Callable[[Any], list[dict[str, Any]]], task: Any,
            failure: Callable[[Any, str, str], list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """``fn(task)`` in a thread, given up after ``task.timeout`` (for a Dask cluster, which cannot kill a task)."""
    import threading

    box: list[list[dict[str, Any]]] = []
    th = threading.Thread(target=lambda: box.append(fn(task)), daemon=True)
    th.start()
    th.join(task.timeout)
    return box[0] if box else failure(task, "timeout", f"stopped after {task.timeout:g} s")


def execute_limited(task: BenchTask) -> list[dict[str, Any]]:
    """:func:`execute` bounded by ``task.timeout`` (:func:`bounded`; the Dask cluster's target)."""
    return bounded(execute, task, failure_records)


def failure_records(task: BenchTask, status: str, message: str) -> list[dict[str, Any]]:
    """The records of a task that did not come back: not found, at the time limit."""
    out = []
    for preset in task.presets:
        rec = _record(task, preset)
        rec.update(status=status, runtime=PRESETS[preset].runtime, primal_residual=float("inf"),
                   dual_residual=float("inf"), duality_gap=float("inf"), message=message)
        out.append(rec)
    return out


def run(members: list[Member], *, solvers: list[str] | None = None, presets: tuple[str, ...] = PRESET_NAMES,
        jobs: int = 1, cluster: str | None = None,
        progress: Callable[[Any], None] | None = None) -> list[dict[str, Any]]:
    """Every task of :func:`plan` on the local worker pool (``jobs``) or a Dask cluster; the records, flat."""
    from ..executors import DaskExecutor, LocalExecutor

    tasks = plan(members, solvers, presets)
    ex: Any = DaskExecutor(cluster) if cluster else LocalExecutor(jobs)
    target = "qpcontrol.benchmark.runner:execute_limited" if cluster else "qpcontrol.benchmark.runner:execute"
    try:
        batches = ex.map(tasks, target=target, failure=failure_records, progress=progress)
    finally:
        ex.close()
    return [rec for batch in batches for rec in batch]

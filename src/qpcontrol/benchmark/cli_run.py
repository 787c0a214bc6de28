"""``qpcontrol bench``: build the test set, run the sweep and the warm-start sequences, write the report."""

from __future__ import annotations

import time
from typing import Any, Callable

from .presets import PRESET_NAMES

__all__ = ["run_bench"]


def run_bench(outdir: str, *, solvers: list[str] | None, presets: tuple[str, ...] | None, size: str, steps: int,
              jobs: int, cluster: str | None, command: str, echo: Callable[[str], None]) -> list[str]:
    """The whole benchmark (``qpcontrol bench``); the lines to print (the high-accuracy table, the report's path)."""
    from ..executors import DaskExecutor, LocalExecutor
    from ..solvers import available_solvers
    from . import report, runner, testset, warm

    t0 = time.perf_counter()
    echo(f"building the {size} test set ...")
    members = testset.build(size)
    info = testset.summary(members)
    echo(f"{info['members']} members in {time.perf_counter() - t0:.0f} s; solving ...")
    records = runner.run(members, solvers=solvers, presets=presets or PRESET_NAMES, jobs=jobs, cluster=cluster)
    warm_records: list[dict[str, Any]] = []
    if steps:
        echo(f"{len(records)} records; certifying the warm-start sequences ({steps} steps each) ...")
        seqs = [warm.mpc_sequence(steps), warm.ik_sequence(steps)]
        names = [s.name for s in available_solvers("warm_start") if solvers is None or s.name in solvers]
        tasks = [warm.SequenceTask(seq, s, start, 600.0) for seq in seqs for s in names for start in ("warm", "cold")]
        ex: Any = DaskExecutor(cluster) if cluster else LocalExecutor(jobs)
        try:
            target = "qpcontrol.benchmark.warm:" + ("run_sequence_limited" if cluster else "run_sequence")
            batches = ex.map(tasks, target=target, failure=warm.sequence_failure)
        finally:
            ex.close()
        warm_records = [r for b in batches for r in b]
    wall = time.perf_counter() - t0
    note = ("Settings: qpbenchmark's SolverSettings for the backends it knows (osqp, clarabel, daqp, highs, piqp, "
            "proxqp, quadprog, scs) under low/mid/high accuracy; the `default` preset and the backends qpbenchmark "
            "does not know (CasADi plugins, kkt) run at qpcontrol's registry settings (tight, 1e-9). runtime = the "
            "backend's setup + solve time as it reports it.")
    files = report.write(outdir, records, title=f"qpcontrol control-QP benchmark ({size} set)", command=command,
                         testset=info, warm=warm_records, wall=wall, notes=note)
    head = report.markdown_tables([r for r in records if r["preset"] == "high_accuracy"])
    return [head, f"wrote {', '.join(files)} into {outdir} ({wall:.0f} s)"]

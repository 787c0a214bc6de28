"""``qpcontrol check --report DIR``: the records of a check run in the benchmark's report format.

A check solves each file once per solver at the registry's settings; each record is judged at
the tolerances of every preset (the same solve four times over), ``found`` is the solver's own
claim, the residuals are the check's, and the errors against the reference are the check's
scaled deviations from the closed form (``x_error``) and of the objective (``f_error``).
"""

from __future__ import annotations

from typing import Any

from .metrics import RECORD_KEYS
from .presets import PRESET_NAMES

__all__ = ["to_bench_records", "write_check_report"]


def to_bench_records(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Benchmark records of the solver rows of a check run (module docstring)."""
    from ..check import CLOSED_FORM

    out = []
    for r in records:
        if r["solver"] == CLOSED_FORM or r["status"] == "skipped":
            continue
        found = r["status"] == "optimal" or "solver reported optimal" in (r.get("message") or "")
        f_ref, f = r.get("reference_objective"), r.get("objective")
        f_err = None if f_ref is None or f is None else abs(f - f_ref) / max(1.0, abs(f_ref))
        problem = r["problem"] if r.get("seed") is None else f"{r['problem']}#{r['seed']}"
        for preset in PRESET_NAMES:
            rec: dict[str, Any] = {k: None for k in RECORD_KEYS}
            rec.update(problem=problem, family=r.get("kind"), solver=r["solver"], preset=preset, found=found,
                       status=r["status"], runtime=r.get("time") or 0.0,
                       primal_residual=r.get("primal_residual") if found else float("inf"),
                       dual_residual=r.get("dual_residual") if found else float("inf"),
                       duality_gap=r.get("duality_gap") if found else float("inf"), expected=r["expected"],
                       x_error=r.get("deviation") if found else None, f_error=f_err, settings="registry",
                       message=r.get("message") or "")
            if found and rec["primal_residual"] is None:  # a multi-QP procedure (prioritised stacks): no residuals
                rec["primal_residual"] = rec["dual_residual"] = rec["duality_gap"] = float("nan")
            out.append(rec)
    return out


def write_check_report(folder: str, records: list[dict[str, Any]], command: str, wall: float | None) -> list[str]:
    """Write the benchmark report of a check run into ``folder``."""
    from . import report

    recs = to_bench_records(records)
    files = {r["problem"] for r in recs}
    info: dict[str, Any] = {"members": len(files), "families": {}, "expected": {}, "references": {"closed form": len(files)}}
    for f in files:
        fam = next(r["family"] for r in recs if r["problem"] == f)
        exp = next(r["expected"] for r in recs if r["problem"] == f)
        info["families"][fam] = info["families"].get(fam, 0) + 1
        info["expected"][exp] = info["expected"].get(exp, 0) + 1
    return report.write(folder, recs, title="qpcontrol check report", command=command, testset=info, wall=wall,
                        notes="Each solve of `check` (registry settings) judged at the tolerances of every preset.")

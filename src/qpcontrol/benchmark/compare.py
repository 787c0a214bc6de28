r"""Where our run and qpbenchmark's own run of the same set agree: success flags problem by problem.

``python -m qpcontrol.benchmark.compare OURS THEIRS [PRESET]`` reads our raw records (the
``records.parquet``/``.csv`` of ``qpcontrol bench``) and qpbenchmark's results CSV (``run`` of
``benchmarks/control_qpbenchmark.py``), keeps the solvers and problems both have (qpbenchmark
names a member ``family__parameters``), and prints per solver the success rates of both runs
(qpbenchmark's rule in both) and the problems on which the flags differ.  The two runs call the
same backends through different paths (ours: qpcontrol's adapters, with its registry settings
under ``default``; qpbenchmark's: ``qpsolvers.solve_problem``), so they may differ; the table says
where.
"""

from __future__ import annotations

import csv
import sys
from typing import Any

__all__ = ["compare", "markdown"]


def _ours(path: str) -> list[dict[str, Any]]:
    if path.endswith(".parquet"):
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pylist()
    with open(path, encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["found"] = r["found"] == "True"
        for k in ("runtime", "primal_residual", "dual_residual", "duality_gap"):
            r[k] = float(r[k]) if r[k] not in ("", "None") else float("nan")
    return rows


def compare(ours_path: str, theirs_path: str, preset: str = "high_accuracy") -> dict[str, dict[str, Any]]:
    """Per solver: both success rates over the common problems and the problems whose flags differ."""
    from .metrics import success
    from .presets import PRESETS

    p = PRESETS[preset]
    ours = {(r["problem"].replace("/", "__"), r["solver"]): success(r, p) for r in _ours(ours_path)
            if r["preset"] == preset}
    theirs: dict[tuple[str, str], bool] = {}
    with open(theirs_path, encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            if r["settings"] != preset:
                continue
            rec = {"found": r["found"] == "True", **{k: float(r[k]) if r[k] else float("nan")
                                                     for k in ("primal_residual", "dual_residual", "duality_gap")}}
            theirs[(r["problem"], r["solver"])] = success(rec, p)
    out: dict[str, dict[str, Any]] = {}
    for key in sorted(set(ours) & set(theirs)):
        prob, solver = key
        row = out.setdefault(solver, {"problems": 0, "ours": 0, "theirs": 0, "differ": []})
        row["problems"] += 1
        row["ours"] += ours[key]
        row["theirs"] += theirs[key]
        if ours[key] != theirs[key]:
            row["differ"].append(f"{prob} ({'ours' if ours[key] else 'qpbenchmark'} succeeds)")
    return out


def markdown(result: dict[str, dict[str, Any]], preset: str) -> str:
    """The comparison as a Markdown table and a list of the differing problems."""
    lines = ["| solver | problems | success % (ours) | success % (qpbenchmark) | flags differ |", "|---|---:|---:|---:|---:|"]
    for s, r in sorted(result.items()):
        n = max(1, r["problems"])
        lines.append(f"| {s} | {r['problems']} | {100 * r['ours'] / n:.1f} | {100 * r['theirs'] / n:.1f} | "
                     f"{len(r['differ'])} |")
    lines.append("")
    for s, r in sorted(result.items()):
        if r["differ"]:
            lines.append(f"- {s} ({preset}): " + "; ".join(r["differ"]))
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    preset = sys.argv[3] if len(sys.argv) > 3 else "high_accuracy"
    sys.stdout.write(markdown(compare(sys.argv[1], sys.argv[2], preset), preset))

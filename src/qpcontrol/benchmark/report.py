r"""The benchmark report: one folder with ``README.md``, performance-profile figures and the raw records.

``write(folder, records, ...)`` writes

* ``README.md``: the machine, the command, the test set's summary, and per preset one table with
  every metric of :mod:`.metrics` (success rate, qpbenchmark's correct rate, shifted-geometric-mean
  runtime and residuals normalised to the best solver, reference errors: their normalised
  shifted geometric means and their worst case, the reference-judged success and correct rates);
  then the warm-start sequences (warm against cold, the same metrics per step);
* ``profile_<preset>.png``: performance profiles, the fraction of members a solver solves within
  :math:`\tau` times the best solver's time (qpbenchmark's success), matplotlib with Agg;
* ``records.parquet`` if pyarrow is installed, else ``records.csv``: one row per record.

The figures need matplotlib (the ``plot`` extra); without it the report says so and has none.
"""

from __future__ import annotations

import csv
import math
import os
import platform
from typing import Any

import numpy as np

from .metrics import RECORD_KEYS, performance_profile, summary_table
from .presets import PRESETS

__all__ = ["write", "machine", "markdown_tables", "write_records"]

_COLS = (("solver", "solver", "{}"), ("success", "success %", "{:.1f}"), ("correct", "correct %", "{:.1f}"),
         ("runtime_shm", "runtime (shm)", "{:.2f}"), ("primal_shm", "primal (shm)", "{:.2f}"),
         ("dual_shm", "dual (shm)", "{:.2f}"), ("gap_shm", "gap (shm)", "{:.2f}"),
         ("x_error_shm", "x err (shm)", "{:.3g}"), ("x_error_worst", "x err worst", "{:.1e}"),
         ("f_error_shm", "f err (shm)", "{:.3g}"), ("f_error_worst", "f err worst", "{:.1e}"),
         ("ref_success", "ref success %", "{:.1f}"), ("ref_correct", "ref correct %", "{:.1f}"))


def machine() -> dict[str, str]:
    """CPU, cores, OS, Python and the load when the report was written."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "?"
    return {"cpu": cpu, "cores": str(os.cpu_count()), "os": platform.platform(), "python": platform.python_version(),
            "load average (1, 5, 15 min)": load}


def _fmt(v: Any, f: str) -> str:
    if isinstance(v, float) and math.isnan(v):
        return "-"
    return f.format(v)


def markdown_tables(records: list[dict[str, Any]]) -> str:
    """One Markdown table per preset (module docstring)."""
    rows = summary_table(records)
    out = []
    for preset in PRESETS:
        mine = [r for r in rows if r["preset"] == preset]
        if not mine:
            continue
        p = PRESETS[preset]
        out.append(f"### {preset} (primal, dual, gap < {p.primal:g}; time limit {p.runtime:g} s)\n")
        out.append("| " + " | ".join(c[1] for c in _COLS) + " |")
        out.append("|" + "|".join("---" if i == 0 else "---:" for i in range(len(_COLS))) + "|")
        for r in sorted(mine, key=lambda r: (-r["success"], r["runtime_shm"])):
            out.append("| " + " | ".join(_fmt(r[k], f) for k, _, f in _COLS) + " |")
        out.append("")
    return "\n".join(out)


def write_records(folder: str, records: list[dict[str, Any]], name: str = "records") -> str:
    """The raw records as Parquet (with pyarrow) or CSV; the path written."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        path = os.path.join(folder, f"{name}.csv")
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(RECORD_KEYS))
            w.writeheader()
            for r in records:
                w.writerow({k: r.get(k) for k in RECORD_KEYS})
        return path
    path = os.path.join(folder, f"{name}.parquet")
    cols = {k: [r.get(k) for r in records] for k in RECORD_KEYS}
    for k in ("runtime", "primal_residual", "dual_residual", "duality_gap", "x_error", "f_error"):
        cols[k] = [float("nan") if v is None else float(v) for v in cols[k]]
    for k in ("problem", "family", "solver", "preset", "status", "expected", "settings", "message"):
        cols[k] = ["" if v is None else str(v) for v in cols[k]]
    pq.write_table(pa.table(cols), path)
    return path


def _profiles(folder: str, records: list[dict[str, Any]], tag: str = "") -> list[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    taus = np.logspace(0, 3, 200)
    written = []
    for preset in PRESETS:
        if not any(r["preset"] == preset for r in records):
            continue
        prof = performance_profile(records, preset, taus)
        fig, ax = plt.subplots(figsize=(8, 5))
        for solver, frac in sorted(prof.items(), key=lambda kv: -kv[1][-1]):
            ax.step(taus, frac, where="post", label=solver, lw=1.4)
        ax.set_xscale("log")
        ax.set_xlabel("tau (runtime / best runtime)")
        ax.set_ylabel("fraction of problems solved")
        ax.set_ylim(0, 1.02)
        ax.set_title(f"performance profile, {preset} {tag}".strip())
        ax.legend(fontsize="x-small", ncol=2, loc="lower right")
        ax.grid(True, which="both", alpha=0.3)
        fig.tight_layout()
        name = f"profile_{preset}{'_' + tag if tag else ''}.png"
        fig.savefig(os.path.join(folder, name), dpi=100)
        plt.close(fig)
        written.append(name)
    return written


def write(folder: str, records: list[dict[str, Any]], *, title: str, command: str, testset: dict[str, Any] | None,
          warm: list[dict[str, Any]] | None = None, wall: float | None = None, notes: str = "") -> list[str]:
    """Write the report of the module docstring into ``folder`` (created); the files written."""
    os.makedirs(folder, exist_ok=True)
    files = [os.path.basename(write_records(folder, records))]
    figs = _profiles(folder, records)
    files += figs
    lines = [f"# {title}", "", f"Command: `{command}`" + (f" ({wall:.0f} s wall)" if wall else ""), "",
             "## Machine", ""]
    lines += [f"- {k}: {v}" for k, v in machine().items()]
    if notes:
        lines += ["", notes]
    if testset:
        lines += ["", "## Test set", "", f"{testset['members']} members; by family: "
                  + ", ".join(f"{k} {v}" for k, v in testset["families"].items()) + "; expected: "
                  + ", ".join(f"{k} {v}" for k, v in testset["expected"].items()) + "; references: "
                  + ", ".join(f"{k} {v}" for k, v in testset["references"].items()) + "."]
    lines += ["", "## Results per preset", "",
              "success/correct: qpbenchmark's rules (found and residuals, gap below the tolerance; found == "
              "success); shm: shifted geometric mean (shift 10) normalised to the best solver (runtime: not found "
              "counts as the time limit; residuals and errors: floored at the tolerance, not found counts as it); "
              "x/f err: scaled errors against the reference x*, f*; ref success/correct: success judged against "
              "x*, f* within the preset's tolerance.", "", markdown_tables(records)]
    if figs:
        lines += ["## Performance profiles", ""] + [f"![{f}]({f})" for f in figs] + [""]
    else:
        lines += ["(no figures: matplotlib is not installed)", ""]
    if warm:
        files.append(os.path.basename(write_records(folder, warm, "warm_records")))
        lines += ["## Warm-start sequences", "",
                  "Each solver runs the sequence through `qp.update` + `qp.solve` with its session kept (warm) "
                  "and with `warm_start=False` (cold), at qpbenchmark's high_accuracy settings; one record per "
                  "step, the same metrics per step.", ""]
        for kind in sorted({r["family"] for r in warm}):
            for start in ("warm", "cold"):
                recs = [dict(r, solver=r["solver"]) for r in warm if r["family"] == kind and r["settings"] == start]
                if not recs:
                    continue
                steps = len({r["problem"] for r in recs})
                lines += [f"### {kind}, {start} ({steps} steps)", "", markdown_tables(recs)]
                lines += _per_step_times(recs)
    with open(os.path.join(folder, "README.md"), "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    return ["README.md", *files]


def _per_step_times(recs: list[dict[str, Any]]) -> list[str]:
    """Median and 95th percentile of the per-step runtime per solver (microseconds)."""
    by: dict[str, list[float]] = {}
    for r in recs:
        by.setdefault(r["solver"], []).append(float(r["runtime"] or 0.0))
    out = ["| solver | median step [us] | p95 step [us] |", "|---|---:|---:|"]
    for s, v in sorted(by.items(), key=lambda kv: float(np.median(kv[1]))):
        out.append(f"| {s} | {1e6 * float(np.median(v)):.1f} | {1e6 * float(np.percentile(v, 95)):.1f} |")
    return out + [""]

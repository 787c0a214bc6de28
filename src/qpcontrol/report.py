"""Rendering the records of a check run: one table for a person, JSON lines for a program.

The table has one row per record: problem (``#seed`` for generated data), solver, status,
objective, the scaled deviation from the closed form, primal and dual residual, time and the
verdict; then a summary line and the message of every row that failed.  The JSON lines hold the
same records with every key of :data:`qpcontrol.check.RECORD_KEYS` (NaN written as ``null``).
"""

from __future__ import annotations

import json
from typing import Any, Iterable, TextIO

__all__ = ["render_table", "render_summary", "write_json", "render_solution", "render_solvers"]

_COLUMNS = ("problem", "solver", "status", "objective", "max dev", "primal", "dual", "time", "verdict")


def _num(v: Any, fmt: str) -> str:
    if v is None:
        return "-"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    if f != f:
        return "-"
    return format(f, fmt)


def _row(rec: dict[str, Any]) -> tuple[str, ...]:
    problem = rec["problem"] if rec.get("seed") is None else f"{rec['problem']}#{rec['seed']}"
    t = rec.get("time")
    return (problem, rec["solver"], rec["status"], _num(rec.get("objective"), ".10g"),
            _num(rec.get("deviation"), ".1e"), _num(rec.get("primal_residual"), ".1e"),
            _num(rec.get("dual_residual"), ".1e"), "-" if t is None else f"{1000 * t:.1f} ms", rec["verdict"])


def render_table(records: Iterable[dict[str, Any]]) -> str:
    """The table of the module docstring (plain text, aligned columns)."""
    rows = [_COLUMNS, *(_row(r) for r in records)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(_COLUMNS))]
    right = {3, 4, 5, 6, 7}
    lines = []
    for k, r in enumerate(rows):
        cells = [c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths))]
        lines.append("  ".join(cells).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def render_summary(records: list[dict[str, Any]], wall: float | None = None) -> str:
    """Counts per verdict, then one line per failing record with its message."""
    from .check import FAILING

    counts: dict[str, int] = {}
    for r in records:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    problems = len({(r["problem"], r["seed"]) for r in records})
    parts = ", ".join(f"{n} {v}" for v, n in sorted(counts.items()))
    head = f"{problems} problem(s), {len(records)} record(s): {parts}"
    if wall is not None:
        head += f" in {wall:.1f} s"
    bad = [r for r in records if r["verdict"] in FAILING]
    lines = [head]
    for r in bad:
        seed = "" if r["seed"] is None else f"#{r['seed']}"
        lines.append(f"  {r['verdict'].upper()}: {r['problem']}{seed} {r['solver']} ({r['status']}): {r['message']}")
    gone = [r for r in records if r["status"] == "unavailable"]
    if gone:
        why = gone[0]["message"].split(": ", 3)[-1]
        lines.append(f"  UNAVAILABLE here ({len(gone)} file(s), e.g. {gone[0]['problem']}): {why}")
    known = [r for r in records if r["verdict"] == "known issue"]
    for r in known:
        lines.append(f"  {r['problem']} {r['solver']}: {r['message']}")
    return "\n".join(lines)


def write_json(records: Iterable[dict[str, Any]], out: TextIO) -> None:
    """One JSON object per line, keys :data:`qpcontrol.check.RECORD_KEYS`."""
    from .check import RECORD_KEYS, clean

    for r in records:
        out.write(json.dumps({k: clean(r.get(k)) for k in RECORD_KEYS}) + "\n")


def render_solution(spec: Any, case: Any, rec: dict[str, Any], values: dict[str, Any] | None) -> str:
    """The solution of ``qpcontrol solve`` for a person: status, objective, diagnostics, variables."""
    import numpy as np

    lines = [f"problem    {spec.path} ({spec.kind}){'' if not spec.description else ': ' + spec.description}",
             f"solver     {rec['solver']}",
             f"status     {rec['status']}" + (f" ({rec['message']})" if rec.get("message") else ""),
             f"objective  {_num(rec.get('objective'), '.12g')}   closed form: {_num(case.objective, '.12g')}",
             f"closed form {case.closed_form}",
             f"deviation  {_num(rec.get('deviation'), '.2e')} (scaled; verdict: {rec['verdict']})"
             if rec["verdict"] != "pending" else
             "deviation  - (no closed form applies: `qpcontrol check` compares the solvers with each other)",
             "residuals  " + "  ".join(f"{k} {_num(rec.get(k + '_residual' if k != 'gap' else 'duality_gap'), '.2e')}"
                                       for k in ("primal", "dual", "gap")),
             f"time       {_num(None if rec.get('time') is None else 1000 * rec['time'], '.2f')} ms"]
    if values is not None:
        with np.printoptions(precision=6, suppress=True, linewidth=110, threshold=200):
            for name, value in values.items():
                value = np.asarray(value)
                lines.append(f"{name} {value.shape}:\n{value}")
    return "\n".join(lines)


def render_solvers(rows: list[dict[str, Any]]) -> str:
    """The table of ``qpcontrol solvers``: name, family, version, tier, capabilities."""
    cols = ("solver", "family", "version", "tier", "capabilities")
    table = [cols, *((r["name"], r["family"], r["version"], r["tier"], ", ".join(r["capabilities"])) for r in rows)]
    widths = [max(len(t[i]) for t in table) for i in range(len(cols))]
    out = []
    for k, t in enumerate(table):
        out.append("  ".join(c.ljust(w) for c, w in zip(t, widths)).rstrip())
        if k == 0:
            out.append("  ".join("-" * w for w in widths))
    return "\n".join(out)

"""Rendering the records of a check run: a matrix a person reads at a glance, the full table, JSON lines.

* :func:`render_matrix` (the default of ``qpcontrol check``): one line per problem file, one glyph
  per solver (:data:`GLYPHS`: agrees, known issue, skipped, disagrees, failed), the closed form's
  verdict and the file's counts; a legend naming the solver of each column; then the totals and
  one line per failing record with its message.
* :func:`render_table` (``--records``): one row per record: problem (``#seed`` for generated
  data), solver, status, objective, the scaled deviation from the closed form, primal and dual
  residual, time and the verdict; :func:`render_summary` then adds the known issues' reasons.
* :func:`write_json`: the same records with every key of :data:`qpcontrol.check.RECORD_KEYS`
  (NaN written as ``null``).
"""

from __future__ import annotations

import json
from typing import Any, Iterable, TextIO

__all__ = ["render_matrix", "GLYPHS", "render_table", "render_summary", "write_json", "render_solution", "render_solvers"]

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


#: the glyph of a cell of :func:`render_matrix`, by verdict (worst first where seeds repeat a cell).
GLYPHS = {"disagree": "X", "failed": "!", "known issue": "k", "pending": "?", "skipped": ".", "agree": "+"}
_WORST = tuple(GLYPHS)
#: words of the legend, in the order shown.
_LEGEND = (("+", "agrees"), ("k", "known issue"), (".", "skipped (lacks a capability)"), ("X", "disagrees"),
           ("!", "failed (error, timeout)"), (" ", "not run"))


def _column_names(k: int) -> str:
    """``a``..``z``, then ``A``..``Z``: one character per solver column."""
    chars = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
    return chars[k] if k < len(chars) else "#"


def _short_paths(paths: list[str]) -> dict[str, str]:
    """Each path without the folder prefix all share (``problems/lqg/a.toml`` -> ``lqg/a.toml``)."""
    import os

    if len(paths) < 2:
        return {p: p for p in paths}
    common = os.path.commonpath([os.path.dirname(p) or "." for p in paths]) if all(paths) else ""
    cut = len(common) + 1 if common and common != "." else 0
    return {p: p[cut:] for p in paths}


def _totals(records: list[dict[str, Any]], wall: float | None) -> str:
    counts: dict[str, int] = {}
    for r in records:
        counts[r["verdict"]] = counts.get(r["verdict"], 0) + 1
    problems = len({(r["problem"], r["seed"]) for r in records})
    parts = ", ".join(f"{n} {v}" for v, n in sorted(counts.items()))
    head = f"{problems} problem(s), {len(records)} record(s): {parts}"
    return head if wall is None else head + f" in {wall:.1f} s"


def render_matrix(records: list[dict[str, Any]], wall: float | None = None) -> str:
    """The default summary of ``qpcontrol check`` (module docstring): one line per file, one glyph per solver.

    A cell run under several seeds shows its worst verdict (disagree, failed, known issue, skipped,
    agree).  The column ``closed form`` is ``ok`` when the file's two closed forms agree, ``-``
    when it has one only, else the record's status (``invalid``, ``unavailable``, ``disagree``).
    """
    from .check import CLOSED_FORM

    files = list(dict.fromkeys(r["problem"] for r in records))
    solvers = list(dict.fromkeys(r["solver"] for r in records if r["solver"] != CLOSED_FORM))
    col = {s: k for k, s in enumerate(solvers)}
    short = _short_paths(files)
    width = max([len("problem"), *(len(short[f]) for f in files)])
    worst: dict[str, list[str | None]] = {f: [None] * len(solvers) for f in files}
    closed: dict[str, str] = {}
    counts: dict[str, dict[str, int]] = {f: {} for f in files}
    for r in records:
        f, v = r["problem"], r["verdict"]
        if r["solver"] == CLOSED_FORM:
            mark = {"agree": "ok", "reference": "-", "disagree": "disagree"}.get(v, r["status"])
            if closed.get(f) in (None, "ok", "-"):  # a failing seed outranks a good one
                closed[f] = mark
            continue
        k = col[r["solver"]]
        old = worst[f][k]
        if old is None or _WORST.index(v if v in GLYPHS else "pending") < _WORST.index(old):
            worst[f][k] = v if v in GLYPHS else "pending"
        counts[f][v] = counts[f].get(v, 0) + 1
    cells = {f: ["" if v is None else GLYPHS[v] for v in worst[f]] for f in files}
    cells = {f: [c or " " for c in row] for f, row in cells.items()}
    cw = max(len("closed form"), *(len(c) for c in closed.values())) if closed else len("closed form")
    head = f"{'problem'.ljust(width)}  {'closed form'.ljust(cw)}  {''.join(_column_names(k) for k in range(len(solvers)))}"
    lines = [head.rstrip(), "-" * len(head.rstrip())]
    for f in files:
        c = counts[f]
        note = ", ".join(f"{c[v]} {v}" for v in ("agree", "known issue", "skipped", "disagree", "failed") if c.get(v))
        lines.append(f"{short[f].ljust(width)}  {closed.get(f, '').ljust(cw)}  {''.join(cells[f])}  {note}".rstrip())
    lines.append("legend: " + "  ".join(f"{g!r} {w}" if g == " " else f"{g} {w}" for g, w in _LEGEND))
    names = [f"{_column_names(k)} {s}" for k, s in enumerate(solvers)]
    for i in range(0, len(names), 8):
        lines.append(("solvers: " if i == 0 else "         ") + "  ".join(names[i:i + 8]))
    lines.append(_totals(records, wall))
    lines += _failures(records)
    known = sum(r["verdict"] == "known issue" for r in records)
    if known:
        lines.append(f"  {known} known issue(s): the reasons are in the files' [[known_issues]]; "
                     "`--records` lists them")
    return "\n".join(lines)


def _failures(records: list[dict[str, Any]]) -> list[str]:
    """One line per failing record, and one for the files whose kind cannot run here."""
    from .check import FAILING

    lines = []
    for r in (r for r in records if r["verdict"] in FAILING):
        seed = "" if r["seed"] is None else f"#{r['seed']}"
        lines.append(f"  {r['verdict'].upper()}: {r['problem']}{seed} {r['solver']} ({r['status']}): {r['message']}")
    gone = [r for r in records if r["status"] == "unavailable"]
    if gone:
        why = gone[0]["message"].split(": ", 3)[-1]
        lines.append(f"  UNAVAILABLE here ({len(gone)} file(s), e.g. {gone[0]['problem']}): {why}")
    return lines


def render_summary(records: list[dict[str, Any]], wall: float | None = None) -> str:
    """Counts per verdict, then one line per failing record with its message and per known issue its reason."""
    lines = [_totals(records, wall), *_failures(records)]
    known = [r for r in records if r["verdict"] == "known issue"]
    for r in known:
        lines.append(f"  {r['problem']} {r['solver']}: {r['message']}")
    return "\n".join(lines)


def write_json(records: Iterable[dict[str, Any]], out: TextIO) -> None:
    """One JSON object per line, keys :data:`qpcontrol.check.RECORD_KEYS`."""
    from .check import RECORD_KEYS, clean

    for r in records:
        out.write(json.dumps({k: clean(r.get(k)) for k in RECORD_KEYS}) + "\n")


def _residual_line(rec: dict[str, Any]) -> str:
    """The residuals of an answer; of a failed solve's last iterate only as what they are (a diagnostic).

    An infeasible or unbounded problem has no answer: the numbers at the solver's last iterate (2e9 on OSQP's
    infeasible QP) describe no point of the problem, so they are not printed (``--json`` keeps them).
    """
    if rec["status"] in ("infeasible", "unbounded"):
        return f"residuals  - (no answer: the problem is {rec['status']}; --json keeps the residuals of the " \
            "solver's last iterate as diagnostics)"
    nums = "  ".join(f"{k} {_num(rec.get(k + '_residual' if k != 'gap' else 'duality_gap'), '.2e')}"
                     for k in ("primal", "dual", "gap"))
    return "residuals  " + nums + ("" if rec["status"] == "optimal" else
                                   f"  (of the point the solver returned, not an answer: {rec['status']})")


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
             _residual_line(rec),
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

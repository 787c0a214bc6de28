r"""The benchmark's metrics: qpbenchmark's, computed as qpbenchmark 2.7 computes them, and the two it lacks.

A record is one solve of one member by one solver under one preset (keys :data:`RECORD_KEYS`).

**qpbenchmark's** (``qpbenchmark.results.Results``):

* *success*: the solver says found **and** primal residual, dual residual and duality gap are each
  strictly below the preset's tolerance (a NaN residual fails);
* *success rate*: 100 x the mean success of a solver under a preset;
* *correct rate*: 100 x the mean of ``found == success`` (how often the solver's own "found" is right);
* *shifted geometric mean* with shift :math:`sh = 10`,
  :math:`\mathrm{sgm}(v) = \exp\big(\tfrac1N \sum \log(v_i + sh)\big) - sh`, of a metric per solver
  and preset, where a record not found counts as ``not_found`` (the time limit for the runtime,
  the tolerance for a residual) and residuals are floored at the tolerance; each solver's mean is
  divided by the best solver's.

**Ours** (the reference :math:`x^*, f^*` of each member, :mod:`.members`):

* *reference errors* :math:`e_x, e_f` over the members expected optimal: their shifted geometric
  means (qpbenchmark's convention: not found counts as the tolerance, floored at it, normalised to
  the best solver; a found point the reference does not fix is left out of the :math:`e_x` mean)
  and their worst case over the records found (raw, unnormalised);
* *reference-judged success*: found, the member is feasible and bounded, and
  :math:`e_x \le \varepsilon` (where the minimiser is unique) and :math:`e_f \le \varepsilon`, with
  :math:`\varepsilon` the preset's primal tolerance; the *reference-judged correct rate* is
  100 x the mean of ``found == reference-judged success``.

Everything here is plain Python and numpy on lists of dicts, so the CI slice checks it against
numbers computed by hand.
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np

from .presets import PRESETS, SHIFT, Preset

__all__ = ["RECORD_KEYS", "shgeom", "success", "ref_success", "rates", "shgeom_table", "error_worst",
           "performance_profile", "summary_table"]

#: the keys of a record (the columns of the raw CSV).
RECORD_KEYS = ("problem", "family", "solver", "preset", "found", "status", "runtime", "primal_residual",
               "dual_residual", "duality_gap", "expected", "x_error", "f_error", "settings", "message")


def shgeom(v: Iterable[float], sh: float = SHIFT) -> float:
    r"""Shifted geometric mean :math:`\exp(\frac1N\sum\log(v_i + sh)) - sh` (qpbenchmark's ``shgeom``).

    Raises
    ------
    ValueError
        On a negative value or a shift below 1 (as qpbenchmark refuses them).
    """
    a = np.asarray(list(v), dtype=float)
    if (a < 0.0).any():
        raise ValueError(f"cannot compute a shifted geometric mean of negative values: {a[a < 0.0]}")
    if sh < 1.0:
        raise ValueError(f"invalid shift {sh!r}: the shift must be >= 1")
    return float(np.exp(np.sum(np.log(a + sh)) / len(a)) - sh)


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


def success(rec: dict[str, Any], preset: Preset) -> bool:
    """Success by qpbenchmark's rule (module docstring); comparisons with NaN are false."""
    return bool(rec["found"]) and _num(rec["primal_residual"]) < preset.primal and \
        _num(rec["dual_residual"]) < preset.dual and _num(rec["duality_gap"]) < preset.gap


def ref_success(rec: dict[str, Any], preset: Preset) -> bool:
    """The reference-judged success (module docstring)."""
    if not rec["found"] or rec["expected"] != "optimal":
        return False
    ex, ef = _num(rec["x_error"]), _num(rec["f_error"])
    return (math.isnan(ex) or ex <= preset.primal) and ef <= preset.primal


def _groups(records: Iterable[dict[str, Any]]) -> dict[tuple[str, str], list[dict[str, Any]]]:
    out: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in records:
        out.setdefault((r["solver"], r["preset"]), []).append(r)
    return out


def rates(records: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, float]]:
    """Per (solver, preset): ``success``, ``correct``, ``ref_success`` and ``ref_correct`` rates in percent."""
    out = {}
    for (solver, preset), recs in _groups(records).items():
        p = PRESETS[preset]
        ok = [success(r, p) for r in recs]
        rok = [ref_success(r, p) for r in recs]
        found = [bool(r["found"]) for r in recs]
        out[(solver, preset)] = {
            "success": 100.0 * float(np.mean(ok)),
            "correct": 100.0 * float(np.mean([f == s for f, s in zip(found, ok)])),
            "ref_success": 100.0 * float(np.mean(rok)),
            "ref_correct": 100.0 * float(np.mean([f == s for f, s in zip(found, rok)])),
            "problems": float(len(recs)),
        }
    return out


def shgeom_table(records: list[dict[str, Any]], metric: str, *, not_found: str, floor: bool,
                 only_optimal: bool = False) -> dict[tuple[str, str], float]:
    """Per (solver, preset) the shifted geometric mean of ``metric`` divided by the preset's best solver's.

    Parameters
    ----------
    metric : str
        A record key (``runtime``, ``primal_residual``, ``x_error``, ...).
    not_found : {"runtime", "primal", "dual", "gap"}
        The preset's value that stands for a record not found (the time limit, or a tolerance).
    floor : bool
        Clip values from below at that same tolerance (qpbenchmark does for residuals).
    only_optimal : bool
        Average over members expected optimal only (the reference errors).
    """
    means: dict[tuple[str, str], float] = {}
    for (solver, preset), recs in _groups(records).items():
        p = PRESETS[preset]
        stand_in = getattr(p, not_found)
        vals = []
        for r in recs:
            if only_optimal and r["expected"] != "optimal":
                continue
            v = _num(r[metric]) if r["found"] else stand_in
            if only_optimal and math.isnan(v):
                continue  # the reference does not fix this point (not unique): no x error to average
            vals.append(v)
        vals_a = np.asarray(vals, dtype=float)
        if floor:
            vals_a = np.maximum(vals_a, stand_in)
        means[(solver, preset)] = shgeom(vals_a) if vals_a.size else float("nan")
    best: dict[str, float] = {}
    for (solver, preset), m in means.items():
        if not math.isnan(m):
            best[preset] = min(best.get(preset, math.inf), m)
    return {k: (m / best[k[1]] if k[1] in best and best[k[1]] > 0 else float("nan")) for k, m in means.items()}


def error_worst(records: list[dict[str, Any]], metric: str) -> dict[tuple[str, str], float]:
    """Per (solver, preset) the largest ``metric`` over the records found on members expected optimal."""
    out = {}
    for key, recs in _groups(records).items():
        vals = [_num(r[metric]) for r in recs if r["found"] and r["expected"] == "optimal"]
        vals = [v for v in vals if not math.isnan(v)]
        out[key] = max(vals) if vals else float("nan")
    return out


def performance_profile(records: list[dict[str, Any]], preset: str, taus: np.ndarray,
                        judge: str = "success") -> dict[str, np.ndarray]:
    r"""Per solver, the fraction of members solved within :math:`\tau` times the best solver's time.

    A member counts as solved by a solver if its record succeeds (``judge="success"``: qpbenchmark's
    rule; ``"ref_success"``: judged against the reference); the best time is the least runtime
    among the solvers that solved it; a member no solver solved counts as unsolved for all.
    """
    p = PRESETS[preset]
    test = success if judge == "success" else ref_success
    by_problem: dict[str, dict[str, float]] = {}
    solvers: list[str] = []
    for r in records:
        if r["preset"] != preset:
            continue
        if r["solver"] not in solvers:
            solvers.append(r["solver"])
        t = _num(r["runtime"]) if test(r, p) else math.inf
        by_problem.setdefault(r["problem"], {})[r["solver"]] = t
    out = {}
    n = max(1, len(by_problem))
    for s in solvers:
        ratios = []
        for times in by_problem.values():
            best = min(times.values())
            t = times.get(s, math.inf)
            ratios.append(t / best if math.isfinite(t) and best > 0 else (1.0 if t == best == 0 else math.inf))
        r_a = np.asarray(ratios)
        out[s] = np.array([np.sum(r_a <= tau) / n for tau in taus])
    return out


def summary_table(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (solver, preset) with every metric of the module docstring."""
    rt = rates(records)
    runtime = shgeom_table(records, "runtime", not_found="runtime", floor=False)
    prim = shgeom_table(records, "primal_residual", not_found="primal", floor=True)
    dual = shgeom_table(records, "dual_residual", not_found="dual", floor=True)
    gap = shgeom_table(records, "duality_gap", not_found="gap", floor=True)
    ex = shgeom_table(records, "x_error", not_found="primal", floor=True, only_optimal=True)
    ef = shgeom_table(records, "f_error", not_found="primal", floor=True, only_optimal=True)
    wx, wf = error_worst(records, "x_error"), error_worst(records, "f_error")
    rows = []
    for key in sorted(rt, key=lambda k: (list(PRESETS).index(k[1]), k[0])):
        rows.append({"solver": key[0], "preset": key[1], **rt[key], "runtime_shm": runtime[key],
                     "primal_shm": prim[key], "dual_shm": dual[key], "gap_shm": gap[key], "x_error_shm": ex[key],
                     "f_error_shm": ef[key], "x_error_worst": wx[key], "f_error_worst": wf[key]})
    return rows

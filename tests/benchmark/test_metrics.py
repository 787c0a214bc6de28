"""The benchmark's metrics on a tiny synthetic record set: success flags, rates and shifted geometric means worked
out by hand here (not by the code under test), then the same records through qpbenchmark's own Results."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qpcontrol.benchmark.metrics import (RECORD_KEYS, performance_profile, rates, ref_success, shgeom, shgeom_table,
                                         success, summary_table)
from qpcontrol.benchmark.presets import PRESETS
from qpcontrol.tolerances import MID, ROUNDOFF

#: a shifted geometric mean of values near 1e-9 with shift 10 keeps about 6 digits (cancellation in
#: exp(mean log(v + 10)) - 10, qpbenchmark's formula too): normalised residual means are compared at MID
CANCEL = MID.rtol

HIGH = PRESETS["high_accuracy"]
INF = float("inf")


def rec(problem, solver, found, runtime, pr, dr, gap, preset="high_accuracy", expected="optimal", ex=0.0, ef=0.0):
    r = {k: None for k in RECORD_KEYS}
    r.update(problem=problem, family="f", solver=solver, preset=preset, found=found, runtime=runtime,
             primal_residual=pr, dual_residual=dr, duality_gap=gap, expected=expected, x_error=ex, f_error=ef)
    return r


#: solver A: p1 clean, p2 dual residual 2e-9 (fails high), p3 not found; solver B: p1 exactly at the tolerance
#: (strict '<': fails), p2 clean but 1e-3 away from x*, p3 found with a NaN gap (fails)
RECORDS = [
    rec("p1", "A", True, 0.5, 1e-10, 1e-10, 1e-10, ex=1e-11, ef=1e-12),
    rec("p2", "A", True, 1.0, 1e-12, 2e-9, 1e-12, ex=1e-10, ef=1e-10),
    rec("p3", "A", False, 0.2, INF, INF, INF, expected="infeasible", ex=None, ef=None),
    rec("p1", "B", True, 0.1, 1e-9, 1e-12, 1e-12, ex=1e-12, ef=1e-12),
    rec("p2", "B", True, 0.3, 1e-12, 1e-12, 1e-12, ex=1e-3, ef=1e-6),
    rec("p3", "B", True, 0.4, 1e-12, 1e-12, float("nan"), expected="infeasible", ex=None, ef=None),
]


def test_success_flags_by_hand():
    assert [success(r, HIGH) for r in RECORDS] == [True, False, False, False, True, False]
    # against the reference: A's p1 and p2 are within 1e-9 of x*; B's p2 is 1e-3 away; p3 is infeasible
    assert [ref_success(r, HIGH) for r in RECORDS] == [True, True, False, True, False, False]
    assert success(RECORDS[1], PRESETS["mid_accuracy"]) and success(RECORDS[3], PRESETS["mid_accuracy"])


def test_rates_by_hand():
    rt = rates(RECORDS)
    a, b = rt[("A", "high_accuracy")], rt[("B", "high_accuracy")]
    assert a["success"] == pytest.approx(100 / 3) and b["success"] == pytest.approx(100 / 3)
    # correct: found == success; A: (T,T) (T,F) (F,F) -> 2 of 3; B: (T,F) (T,T) (T,F) -> 1 of 3
    assert a["correct"] == pytest.approx(200 / 3) and b["correct"] == pytest.approx(100 / 3)
    # judged against the reference: A (T,T) (T,T) (F,F) -> 3 of 3; B (T,T) (T,F) (T,F) -> 1 of 3
    assert a["ref_success"] == pytest.approx(200 / 3) and a["ref_correct"] == pytest.approx(100.0)
    assert b["ref_success"] == pytest.approx(100 / 3) and b["ref_correct"] == pytest.approx(100 / 3)


def test_shifted_geometric_mean_by_hand():
    assert shgeom([0.5, 1.0, 10.0]) == pytest.approx((10.5 * 11.0 * 20.0) ** (1 / 3) - 10.0, rel=ROUNDOFF.rtol)
    assert shgeom([0.0, 0.0]) == pytest.approx(0.0, abs=ROUNDOFF.atol)
    with pytest.raises(ValueError):
        shgeom([-1.0])
    with pytest.raises(ValueError):
        shgeom([1.0], 0.5)


def test_runtime_and_residual_tables_by_hand():
    rt = shgeom_table(RECORDS, "runtime", not_found="runtime", floor=False)
    A = (10.5 * 11.0 * 20.0) ** (1 / 3) - 10.0  # A's p3 not found: counts as the 10 s limit
    B = (10.1 * 10.3 * 10.4) ** (1 / 3) - 10.0  # B "found" p3: its own time counts
    assert rt[("B", "high_accuracy")] == 1.0
    assert rt[("A", "high_accuracy")] == pytest.approx(A / B, rel=ROUNDOFF.rtol)
    dual = shgeom_table(RECORDS, "dual_residual", not_found="dual", floor=True)
    # floored at 1e-9; A's p3 not found -> 1e-9: A = sgm(1e-9, 2e-9, 1e-9), B = sgm(1e-9, 1e-9, 1e-9)
    dA = ((10 + 1e-9) ** 2 * (10 + 2e-9)) ** (1 / 3) - 10
    dB = 1e-9
    assert dual[("A", "high_accuracy")] == pytest.approx(dA / dB, rel=CANCEL)
    ex = shgeom_table(RECORDS, "x_error", not_found="primal", floor=True, only_optimal=True)
    eB = ((10 + 1e-9) * (10 + 1e-3)) ** 0.5 - 10  # over p1, p2 (p3 expected infeasible)
    assert ex[("B", "high_accuracy")] == pytest.approx(eB / 1e-9, rel=CANCEL) and ex[("A", "high_accuracy")] == 1.0


def test_summary_worst_errors_and_profile():
    rows = {(r["solver"], r["preset"]): r for r in summary_table(RECORDS)}
    assert rows[("B", "high_accuracy")]["x_error_worst"] == 1e-3 and rows[("A", "high_accuracy")]["f_error_worst"] == 1e-10
    prof = performance_profile(RECORDS, "high_accuracy", np.array([1.0, 2.0, 100.0]))
    # p1: only A succeeds (B at the tolerance); p2: only B; p3: nobody -> A solves 1 of 3 at tau >= 1, B likewise
    assert prof["A"].tolist() == pytest.approx([1 / 3] * 3) and prof["B"].tolist() == pytest.approx([1 / 3] * 3)


def test_the_same_records_through_qpbenchmark():
    pd = pytest.importorskip("pandas")
    pytest.importorskip("qpbenchmark")
    from qpbenchmark.results import Results

    class Named:
        def __init__(self, name):
            self.name = name

    class Set:
        def __iter__(self):
            return iter([Named("p1"), Named("p2"), Named("p3")])

    res = Results(None, Set())
    cols = ["problem", "solver", "settings", "runtime", "found", "primal_residual", "dual_residual", "duality_gap"]
    res.df = pd.DataFrame([[r["problem"], r["solver"], r["preset"], r["runtime"], r["found"], r["primal_residual"],
                            r["dual_residual"], r["duality_gap"]] for r in RECORDS], columns=cols)
    tol = {"high_accuracy": 1e-9}
    ours = rates(RECORDS)
    sr = res.build_success_rate_df(tol, tol, tol)
    cr = res.build_correct_rate_df(tol, tol, tol)
    for s in ("A", "B"):
        assert sr.loc[s, "high_accuracy"] == pytest.approx(ours[(s, "high_accuracy")]["success"])
        assert cr.loc[s, "high_accuracy"] == pytest.approx(ours[(s, "high_accuracy")]["correct"])
    for metric, nf, floor in (("runtime", "runtime", False), ("dual_residual", "dual", True),
                              ("primal_residual", "primal", True)):
        theirs = res.get_shgeom_for_metric_and_settings(metric, "high_accuracy", shift=10.0,
                                                        not_found_value=HIGH.runtime if nf == "runtime" else 1e-9,
                                                        floor=1e-9 if floor else None)
        mine = shgeom_table(RECORDS, metric, not_found=nf, floor=floor)
        for s in ("A", "B"):
            assert mine[(s, "high_accuracy")] == pytest.approx(theirs[s], rel=ROUNDOFF.rtol), (metric, s)
    assert not math.isnan(sum(theirs.values()))


def test_presets_are_qpbenchmarks():
    pytest.importorskip("qpbenchmark")
    from qpcontrol.benchmark.presets import _qpbenchmark_settings, settings

    qpb = _qpbenchmark_settings()
    for name, p in PRESETS.items():
        t = qpb["tolerances"][name]
        assert (t.primal, t.dual, t.gap, t.runtime) == (p.primal, p.dual, p.gap, p.runtime)
    opts, source = settings("osqp", "high_accuracy")
    assert source == "qpbenchmark" and opts["eps_abs"] == 1e-9 and opts["eps_rel"] == 0.0
    assert settings("casadi:hpipm", "high_accuracy") == ({}, "registry") and settings("osqp", "default")[1] == "registry"

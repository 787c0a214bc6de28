"""A small slice of the benchmark end to end: members with their references, the runner's records (residuals as
qpsolvers defines them, success flags, errors against x*), the report folder, and the test-set module run by
qpbenchmark itself."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from qpcontrol.benchmark import runner
from qpcontrol.benchmark.members import Member
from qpcontrol.benchmark.metrics import success
from qpcontrol.benchmark.presets import PRESETS
from qpcontrol.tolerances import EXACT, HIGH, ROUNDOFF

HAVE_QPBENCHMARK = importlib.util.find_spec("qpbenchmark") is not None

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def members():
    from qpcontrol.benchmark.families_lq import infeasible_members, lq_members

    lq = [p.make() for p in lq_members(False) if "T5" in p.name][:2]
    bad = [p.make() for p in infeasible_members(False)]
    return lq + bad


def test_lq_reference_is_the_kkt_solution_of_the_program(members):
    """Independent of the Riccati closed form: one dense KKT solve of the equality-constrained program."""
    m = members[0]
    p = m.program
    P, C = p.P.toarray(), p.C.toarray()
    K = np.block([[P, C.T], [C, np.zeros((C.shape[0], C.shape[0]))]])
    x = np.linalg.solve(K, np.concatenate([-p.q, p.l]))[:p.n]
    assert x[m.mask] == pytest.approx(m.x_ref, abs=EXACT.atol * max(1.0, np.abs(x).max()))
    assert p.objective(x) == pytest.approx(m.f_ref, rel=EXACT.rtol)
    assert m.provenance["family"] == "lq" and m.provenance["equations"] and "T" in m.provenance["parameters"]


def test_residuals_are_qpsolvers_own(members):
    """Our residuals of a solver's point equal qpsolvers' Solution.primal_residual/dual_residual/duality_gap."""
    import qpsolvers

    from qpcontrol.solvers import solve
    from qpcontrol.solvers.qpsolvers_ import qpsolvers_form

    m = members[0]
    sol = solve(m.program, "clarabel")
    form = qpsolvers_form(m.program)
    prob = qpsolvers.Problem(form["P"], form["q"], form.get("G"), form.get("h"), form.get("A"), form.get("b"),
                             form.get("lb"), form.get("ub"))
    ref = qpsolvers.Solution(prob)
    s = m.program.row_split()
    ref.found, ref.x = True, np.asarray(sol.x)
    ref.y = np.asarray(sol.y)[s["eq"]] if s["eq"].size else None
    ref.z = np.concatenate([np.maximum(sol.y[s["upper"]], 0), -np.minimum(sol.y[s["lower"]], 0)]) \
        if s["upper"].size + s["lower"].size else None
    ref.z_box = np.asarray(sol.z) if "lb" in form else None
    pr, dr, gap = runner.qpsolvers_residuals(m.program, np.asarray(sol.x), np.asarray(sol.y), np.asarray(sol.z))
    scale = max(1.0, float(np.abs(sol.x).max()))
    assert pr == pytest.approx(ref.primal_residual(), abs=ROUNDOFF.atol * scale)
    assert dr == pytest.approx(ref.dual_residual(), abs=EXACT.atol * scale)  # the same sums in another order
    assert gap == pytest.approx(ref.duality_gap(), abs=EXACT.atol * scale ** 2)
    assert dr < HIGH.atol and gap < HIGH.atol


def test_runner_records_judge_success_and_errors(members):
    tasks = runner.plan(members, solvers=["daqp", "osqp"], presets=("high_accuracy", "default"))
    recs = [r for t in tasks for r in runner.execute(t)]
    assert len(recs) == 2 * 2 * len(members)
    for r in recs:
        m = next(mm for mm in members if mm.name == r["problem"])
        if m.expected != "optimal":  # no solver may claim a point of an infeasible or unbounded member
            assert not r["found"] and r["primal_residual"] == float("inf")
            assert not success(r, PRESETS[r["preset"]])
            continue
        assert r["found"] and r["x_error"] <= HIGH.rtol and r["f_error"] <= HIGH.rtol
        # the flag by hand: every residual below the preset's tolerance
        p = PRESETS[r["preset"]]
        by_hand = r["primal_residual"] < p.primal and r["dual_residual"] < p.dual and r["duality_gap"] < p.gap
        assert success(r, p) == by_hand
        # qpbenchmark's per-preset settings where it is installed (the bench extra), else the registry's
        assert r["settings"] == ("registry" if r["preset"] == "default" or not HAVE_QPBENCHMARK else "qpbenchmark")


def test_report_folder(tmp_path, members):
    pytest.importorskip("matplotlib")
    from qpcontrol.benchmark import report, testset

    tasks = runner.plan(members, solvers=["daqp", "quadprog"], presets=("high_accuracy",))
    recs = [r for t in tasks for r in runner.execute(t)]
    files = report.write(str(tmp_path), recs, title="t", command="c", testset=testset.summary(members))
    text = (tmp_path / "README.md").read_text()
    assert "### high_accuracy" in text and "| daqp |" in text and "| quadprog |" in text
    assert (tmp_path / "profile_high_accuracy.png").read_bytes()[:4] == b"\x89PNG"
    assert any(f.startswith("records.") for f in files)


def test_qpbenchmark_runs_the_module_unchanged(tmp_path, members, monkeypatch):
    pytest.importorskip("qpbenchmark")
    from qpbenchmark.benchmark import load_test_set
    from qpbenchmark.results import Results
    from qpbenchmark.run import run

    import qpcontrol.benchmark.testset as ts

    monkeypatch.setattr(ts, "build", lambda size="full": members)
    monkeypatch.delenv("QPCONTROL_TESTSET_FILE", raising=False)
    test_set = load_test_set(str(ROOT / "benchmarks" / "control_qpbenchmark.py"))
    assert [p.name for p in test_set] == [m.name.replace("/", "__") for m in members]
    results = Results(str(tmp_path / "r.csv"), test_set)
    run(test_set, results, only_solver="daqp", only_settings="high_accuracy")
    df = results.df.set_index("problem")
    for m in members:
        row = df.loc[m.name.replace("/", "__")]
        assert bool(row["found"]) == (m.expected == "optimal")
        if m.expected == "optimal":
            assert row["primal_residual"] < PRESETS["high_accuracy"].primal


def test_check_records_become_a_report(tmp_path):
    pytest.importorskip("matplotlib")
    from qpcontrol.benchmark.from_check import to_bench_records, write_check_report
    from qpcontrol.check import run
    from qpcontrol.problem_files import load_problem

    recs = run([load_problem(ROOT / "problems" / "qp" / "hs21.toml"),
                load_problem(ROOT / "problems" / "qp" / "infeasible.toml")], solvers=["daqp", "osqp"])
    bench = to_bench_records(recs)
    assert len(bench) == 2 * 2 * 4  # two files, two solvers, four presets
    assert {r["expected"] for r in bench} == {"optimal", "infeasible"}
    write_check_report(str(tmp_path), recs, "qpcontrol check ...", 1.0)
    assert "| daqp |" in (tmp_path / "README.md").read_text()


def test_member_without_reference_has_no_errors():
    from qpcontrol.benchmark.members import f_error, x_error

    m = Member("x", None, "infeasible", None, None, None, "by construction")
    assert np.isnan(x_error(m, np.zeros(2))) and np.isnan(f_error(m, 1.0))


def test_compare_flags_problem_by_problem(tmp_path):
    from qpcontrol.benchmark.compare import compare
    from qpcontrol.benchmark.metrics import RECORD_KEYS
    from qpcontrol.benchmark.report import write_records

    ours = []
    for prob, found, dr in (("lq/a", True, 1e-12), ("lq/b", True, 1e-6)):  # b fails high accuracy here
        r = {k: None for k in RECORD_KEYS}
        r.update(problem=prob, solver="daqp", preset="high_accuracy", found=found, runtime=1e-3, primal_residual=0.0,
                 dual_residual=dr, duality_gap=0.0, expected="optimal")
        ours.append(r)
    path = write_records(str(tmp_path), ours)
    theirs = tmp_path / "theirs.csv"
    theirs.write_text("problem,solver,settings,runtime,found,primal_residual,dual_residual,duality_gap\n"
                      "lq__a,daqp,high_accuracy,0.001,True,0,1e-12,0\nlq__b,daqp,high_accuracy,0.001,True,0,1e-12,0\n"
                      "lq__a,osqp,high_accuracy,0.001,True,0,1e-12,0\n")
    out = compare(path, str(theirs))
    assert list(out) == ["daqp"]  # osqp is in one run only
    assert out["daqp"]["problems"] == 2 and out["daqp"]["ours"] == 1 and out["daqp"]["theirs"] == 2
    assert out["daqp"]["differ"] == ["lq__b (qpbenchmark succeeds)"]


def test_highs_misses_high_accuracy_by_its_own_qp_regularisation(members):
    """Why highs succeeds on almost no member at high_accuracy (in qpbenchmark's own run too): HiGHS' QP solver adds
    ``qp_regularization_value`` (default 1e-7) to the Hessian, which qpbenchmark's SolverSettings leave alone; its
    dual residual follows that value, not our reading of its multipliers (their sign flipped is far worse)."""
    from qpcontrol.benchmark.presets import settings
    from qpcontrol.solvers import solve

    m = members[0]
    opts, source = settings("highs", "high_accuracy")
    if source != "qpbenchmark":  # without qpbenchmark installed: its SolverSettings for highs, written out
        opts = {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9, "time_limit": 10.0}
    tol = PRESETS["high_accuracy"].dual

    def dual(extra, sign=1.0):
        sol = solve(m.program, "highs", settings={**opts, **extra}, allow_nonoptimal=True)
        x, y, z = sol.x, sol.y, sol.z
        if x is None:
            x, y, z = sol.extras["raw_point"]
        return runner.qpsolvers_residuals(m.program, np.asarray(x), sign * np.asarray(y), sign * np.asarray(z))[1]

    assert dual({}) > tol  # qpbenchmark's settings: the 1e-7 regularisation shows
    assert dual({"qp_regularization_value": 1e-12}) < tol  # the same call, regularisation off: high accuracy met
    assert dual({}, sign=-1.0) > 1e3 * dual({})  # the multipliers' sign convention is right


def test_a_claim_of_optimal_on_an_infeasible_member_is_found_as_in_qpbenchmark():
    """qpbenchmark counts the backend's "found" and judges its point by the residuals, even where the problem is
    infeasible: on x0 + x1 >= 2 + gap over the unit box (infeasible by construction) no point has a primal residual
    below gap / 3 (by hand: x0 = x1 = 1 + t violates the box by t and the row by gap - 2t), so a solver that says
    "optimal" there is found, with a residual of at least gap / 3, and our status stays infeasible."""
    from qpcontrol.benchmark.testset import plan

    m = next(p for p in plan("full", ("infeasible",)) if p.name == "infeasible/box_and_row_gap1").make()
    gap = m.provenance["parameters"]["gap"]
    recs = runner.execute(runner.BenchTask(m, "daqp", ("low_accuracy",), 30.0))
    (rec,) = recs
    assert rec["status"] == "infeasible" and "solver said 'optimal'" in rec["message"]
    assert rec["found"] is True
    assert rec["primal_residual"] >= gap / 3 * (1 - EXACT.rtol)
    assert np.isnan(rec["x_error"]) and np.isnan(rec["f_error"])  # no reference to be near

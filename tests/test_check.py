"""The check engine and its executors: agreement verdicts that can fail, expected statuses, known issues, consensus,
seeds, a worker pool that survives hangs and crashes and is reused, and a Dask cluster whose records equal the
local run's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qpcontrol.check import (CLOSED_FORM, C_FACTOR, Task, clean, execute, exit_code, failure_record, finalize, plan,
                             run)
from qpcontrol.executors import LocalExecutor
from qpcontrol.problem_files import load_problem, load_text
from qpcontrol.tolerances import tier

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

HS21 = (PROBLEMS / "qp" / "hs21.toml").read_text()
FAST = ["clarabel", "osqp", "daqp", "piqp"]


def _records(spec, solvers=FAST):
    tasks = plan([spec], solvers=solvers)
    return finalize([execute(t) for t in tasks], tasks)


def test_hs21_agrees_and_a_wrong_reference_is_caught():
    recs = _records(load_text(HS21, "hs21.toml"))
    assert recs[0]["solver"] == CLOSED_FORM and sorted(r["solver"] for r in recs[1:]) == sorted(FAST)
    assert all(r["verdict"] == "agree" for r in recs[1:]), recs
    assert exit_code(recs) == 0
    # mutation: move the expected optimum by 20 C eps of the loosest tier here (mid): every solver must disagree
    shift = 20 * C_FACTOR * tier("mid").rtol
    bad = HS21.replace("x = [2.0, 0.0]", f"x = [{2.0 + shift!r}, 0.0]")
    recs = _records(load_text(bad, "hs21-mutated.toml"))
    assert all(r["verdict"] == "disagree" for r in recs[1:]), [(r["solver"], r["deviation"]) for r in recs]
    # the scaled deviation is |dx| / max(1, |x_ref|_inf)
    assert all(r["deviation"] == pytest.approx(shift / (2.0 + shift), rel=1e-3) for r in recs[1:])
    assert exit_code(recs) == 1


def test_deviation_is_measured_against_the_closed_form():
    spec = load_problem(PROBLEMS / "lqg" / "double_integrator.toml")
    rec = _records(spec, ["clarabel"])[1]
    from qpcontrol.problem_files import build_case
    from qpcontrol.solvers import solve

    case = build_case(spec)
    sol = solve(case.program, "clarabel")
    p = case.program
    x, u = sol.x[p.variables["x"]], sol.x[p.variables["u"]]
    assert rec["max_deviation"] >= max(np.abs(x - case.reference["x"]).max(), np.abs(u - case.reference["u"]).max())
    assert rec["verdict"] == "agree" and rec["deviation"] <= C_FACTOR * tier("high").rtol


def test_expected_infeasible_must_be_reported_as_such():
    recs = _records(load_problem(PROBLEMS / "qp" / "infeasible.toml"))
    assert all(r["status"] == "infeasible" and r["verdict"] == "agree" for r in recs[1:])
    wrong = load_text(HS21.replace("objective = -99.96\nx = [2.0, 0.0]", 'status = "infeasible"'), "hs21-inf.toml")
    recs = _records(wrong)
    assert all(r["status"] == "optimal" and r["verdict"] == "disagree" for r in recs[1:])


def test_known_issue_is_reported_not_counted():
    bad = HS21.replace("x = [2.0, 0.0]", "x = [2.5, 0.0]") + '\n[[known_issues]]\nsolver = "daqp"\nreason = "test"\n'
    recs = _records(load_text(bad, "k.toml"))
    by = {r["solver"]: r for r in recs}
    assert by["daqp"]["verdict"] == "known issue" and "known issue: test" in by["daqp"]["message"]
    assert by["osqp"]["verdict"] == "disagree"


def test_without_reference_the_median_objective_decides():
    text = HS21.split("[expected]")[0]
    recs = _records(load_text(text, "noref.toml"))
    assert all(r["reference_objective"] == pytest.approx(-99.96, abs=1e-6) for r in recs[1:])
    assert all(r["verdict"] == "agree" for r in recs[1:])


def test_capabilities_skip_solvers():
    recs = _records(load_problem(PROBLEMS / "qp" / "hs51.toml"), ["quadprog", "kkt", "clarabel"])
    by = {r["solver"]: r for r in recs}
    assert by["quadprog"]["verdict"] == "skipped" and "semidefinite" in by["quadprog"]["message"]
    assert by["kkt"]["verdict"] == "agree"  # equality-only, singular P: kkt can
    recs = _records(load_problem(PROBLEMS / "qp" / "hs21.toml"), ["kkt"])
    assert recs[1]["verdict"] == "skipped" and "inequality" in recs[1]["message"]


def test_plan_expands_seeds_only_for_generated_data():
    a = load_problem(PROBLEMS / "qp" / "random_planted.toml")
    b = load_problem(PROBLEMS / "qp" / "hs21.toml")
    tasks = plan([a, b], solvers=["osqp"], seeds=3)
    assert [(t.spec.path, t.seed, t.solver) for t in tasks] == [
        (a.path, 1, None), (a.path, 1, "osqp"), (a.path, 2, None), (a.path, 2, "osqp"), (a.path, 3, None),
        (a.path, 3, "osqp"), (b.path, None, None), (b.path, None, "osqp")]
    recs = [execute(t) for t in tasks]
    objs = [r["objective"] for r in recs if r["solver"] == CLOSED_FORM][:3]
    assert len(set(objs)) == 3  # three different problems
    assert all(r["verdict"] == "agree" for r in recs if r["solver"] == "osqp")


def test_pool_survives_a_hang_and_a_crash_and_is_reused():
    spec = load_text(HS21, "hs21.toml")
    tasks = [Task(spec, None, s, 3.0, i) for i, s in enumerate(["daqp", "osqp", "piqp", "clarabel", "daqp", "piqp"])]
    ex = LocalExecutor(2)
    recs = ex.map(tasks, target="tests.problem_files.faulty:hang_or_crash", failure=failure_record)
    status = [r["status"] for r in recs]
    assert status == ["optimal", "timeout", "optimal", "solver_error", "optimal", "optimal"], recs
    assert "stopped after 3 s" in recs[1]["message"] and "died" in recs[3]["message"]
    assert ex.restarts == 2  # the hung and the dead worker were replaced, nothing else was
    assert exit_code(recs) == 1


def test_workers_are_reused_across_tasks():
    spec = load_text(HS21, "hs21.toml")
    tasks = [Task(spec, None, "daqp", 30.0, i) for i in range(8)]
    recs = LocalExecutor(2).map(tasks, target="tests.problem_files.faulty:pid_of_worker", failure=failure_record)
    assert len({r["message"] for r in recs}) <= 2  # two interpreters served eight tasks


def test_workers_inherit_the_callers_environment_and_it_is_not_changed(monkeypatch):
    import os

    spec = load_text(HS21, "hs21.toml")
    tasks = [Task(spec, None, "daqp", 30.0, 0)]
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "x")
    monkeypatch.delenv("OPENBLAS_NUM_THREADS")  # unset here, restored to the suite's state afterwards
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    (rec,) = LocalExecutor(1).map(tasks, target="tests.problem_files.faulty:threads_of_worker", failure=failure_record)
    assert rec["message"] == "OPENBLAS_NUM_THREADS=None,OMP_NUM_THREADS=3"
    assert "OPENBLAS_NUM_THREADS" not in os.environ and os.environ["OMP_NUM_THREADS"] == "3"


def test_the_command_gives_its_workers_one_blas_thread_unless_the_user_chose():
    from qpcontrol.cli import worker_thread_defaults

    env = {"OMP_NUM_THREADS": "3"}
    worker_thread_defaults(env)
    assert env == {"OMP_NUM_THREADS": "3", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def test_dask_cluster_records_equal_local_ones():
    distributed = pytest.importorskip("distributed")
    specs = [load_problem(PROBLEMS / "qp" / "random_planted.toml"), load_problem(PROBLEMS / "qp" / "infeasible.toml"),
             load_problem(PROBLEMS / "lqg" / "double_integrator.toml")]
    local = run(specs, solvers=FAST, seeds=2, jobs=2)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        remote = run(specs, solvers=FAST, seeds=2, cluster=cluster.scheduler_address)
    assert len(local) == len(remote) == 2 * 5 + 5 + 5
    def strip(recs):  # every field but the wall time, NaN written as None (as in the JSON lines)
        return [{k: clean(v) for k, v in r.items() if k != "time"} for r in recs]

    assert strip(local) == strip(remote)
    assert exit_code(remote) == 0


def _rec(problem, solver, verdict, seed=None, status="optimal", message=""):
    from qpcontrol.check import RECORD_KEYS

    rec = {k: None for k in RECORD_KEYS}
    rec.update(problem=problem, solver=solver, verdict=verdict, seed=seed, status=status, message=message)
    return rec


def test_matrix_shows_one_glyph_per_cell_and_the_worst_seed():
    from qpcontrol.report import render_matrix

    recs = [_rec("p/a.toml", CLOSED_FORM, "agree", 1), _rec("p/a.toml", "osqp", "agree", 1),
            _rec("p/a.toml", "daqp", "agree", 1), _rec("p/a.toml", CLOSED_FORM, "agree", 2),
            _rec("p/a.toml", "osqp", "disagree", 2, message="deviates"), _rec("p/a.toml", "daqp", "agree", 2),
            _rec("p/b.toml", CLOSED_FORM, "reference"), _rec("p/b.toml", "osqp", "known issue"),
            _rec("p/b.toml", "daqp", "skipped", status="skipped"),
            _rec("p/c.toml", CLOSED_FORM, "failed", status="invalid", message="data.H: missing")]
    lines = render_matrix(recs).splitlines()
    assert lines[0].split() == ["problem", "closed", "form", "ab"]
    assert lines[2].split() == ["a.toml", "ok", "X+", "3", "agree,", "1", "disagree"]  # seed 2 of osqp disagrees
    assert lines[3].split()[:3] == ["b.toml", "-", "k."]
    assert lines[4].split() == ["c.toml", "invalid"]
    assert "solvers: a osqp  b daqp" in lines
    assert "4 problem(s), 10 record(s): 5 agree, 1 disagree, 1 failed, 1 known issue, 1 reference, 1 skipped" in lines
    assert "  DISAGREE: p/a.toml#2 osqp (optimal): deviates" in lines
    assert "  FAILED: p/c.toml closed-form (invalid): data.H: missing" in lines

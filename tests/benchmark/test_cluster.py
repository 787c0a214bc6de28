"""The benchmark on a Dask cluster (``qpcontrol bench --cluster``): an in-process LocalCluster (processes=False)
gives the same records as the local worker pool (every field but the runtimes), for the sweep and for the
warm-start sequences, and the command writes its report from the cluster's records."""

from __future__ import annotations

import math

import pytest
from click.testing import CliRunner

from qpcontrol.benchmark import runner, testset, warm

SOLVERS = ["daqp", "quadprog"]
TIMED = ("runtime",)


def _slice():
    keep = {"lq/T5_n2_m1_stagewise_s0", "infeasible/box_and_row_gap0", "unbounded/flat_descent_slope0"}
    return [p.make() for p in testset.plan("ci", ("lq", "infeasible")) if p.name in keep]


def _strip(recs):
    return [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items() if k not in TIMED}
            for r in recs]


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, protocol="tcp://", host="127.0.0.1",
                                  dashboard_address=None) as c:
        yield c.scheduler_address


def test_sweep_records_on_the_cluster_equal_the_local_pool(cluster):
    members = _slice()
    presets = ("default", "high_accuracy")
    local = runner.run(members, solvers=SOLVERS, presets=presets, jobs=1)
    remote = runner.run(members, solvers=SOLVERS, presets=presets, cluster=cluster)
    assert len(remote) == len(runner.plan(members, SOLVERS, presets)) * len(presets) > 0
    assert _strip(remote) == _strip(local)
    assert {r["expected"] for r in remote} == {"optimal", "infeasible", "unbounded"}


def test_warm_sequence_on_the_cluster_equals_the_local_pool(cluster):
    from qpcontrol.executors import DaskExecutor, LocalExecutor

    seq = warm.mpc_sequence(4)
    tasks = [warm.SequenceTask(seq, "osqp", start, 60.0) for start in ("warm", "cold")]
    ex = DaskExecutor(cluster)
    try:
        remote = ex.map(tasks, target="qpcontrol.benchmark.warm:run_sequence_limited", failure=warm.sequence_failure)
    finally:
        ex.close()
    local = LocalExecutor(1).map(tasks, target="qpcontrol.benchmark.warm:run_sequence", failure=warm.sequence_failure)
    flat = [r for b in remote for r in b]
    assert len(flat) == 8 and _strip(flat) == _strip([r for b in local for r in b])


def test_a_task_over_its_time_limit_is_reported_as_timeout():
    """The cluster's bound (a thread given up after the task's limit): no record of a solve, a timeout instead."""
    import time

    members = _slice()[:1]
    task = runner.BenchTask(members[0], "daqp", ("high_accuracy",), 0.05)
    recs = runner.bounded(lambda t: time.sleep(1.0) or runner.execute(t), task, runner.failure_records)
    assert [r["status"] for r in recs] == ["timeout"] and recs[0]["found"] is False


def test_bench_command_on_the_cluster_writes_its_report(cluster, tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from qpcontrol.cli import cli

    monkeypatch.setattr(testset, "build", lambda size="full", families=None: _slice())
    out = tmp_path / "report"
    res = CliRunner().invoke(cli, ["bench", str(out), "--cluster", cluster, "--solver", "osqp", "--steps", "3",
                                   "--preset", "high_accuracy"])
    assert res.exit_code == 0, res.output
    text = (out / "README.md").read_text()
    assert "| osqp |" in text and "## Warm-start sequences" in text  # the sweep and the warm sequences
    assert (out / "profile_high_accuracy.png").exists()

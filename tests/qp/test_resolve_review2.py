"""Second review of the compiled re-solve: the background machine-code build and the rebuild policy.

Ground truth: the box problem ``min ||x - c||^2, -hi <= x <= hi`` has the closed-form optimum
``clip(c, -hi, hi)``; answers are checked against it, and the fast path is recognised by the plan's
run counter.  The build tests run a child interpreter in a private ``TMPDIR`` or count the
``qpcontrol-jit`` threads.  Written by the session-4 second review; they fail on b33ce3b.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

import qpcontrol.qp.resolve as resolve
from qpcontrol import solver_tolerance
from qpcontrol._casadi_jit import jit_available
from qpcontrol.solvers.daqp_loop import BUILDS, JIT_AFTER

from .test_resolve_review import _box_qp

SOLVERS = ["daqp", "casadi:daqp"]


def _step(qp, x, rng, solver):
    n = x.size
    c, hi = 2 * rng.standard_normal(n), 0.5 + rng.random(n)
    qp.update(c=c, hi=hi)
    sol = qp.solve(solver)
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[x], np.clip(c, -hi, hi), rtol=tol.rtol, atol=tol.atol)
    return sol


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_loop_moved_to_another_thread_after_warm_up_gets_a_plan(rng, solver):
    # a common pattern: build and warm the problem in the main thread, then run the control loop in a worker
    qp, x = _box_qp()
    for _ in range(resolve.PLAN_AFTER + 2):
        _step(qp, x, rng, solver)
    first = qp._resolve.plan
    assert first is not None
    errors: list[BaseException] = []

    def loop() -> None:
        try:
            for _ in range(50):
                _step(qp, x, rng, solver)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    t = threading.Thread(target=loop)
    t.start()
    t.join()
    assert not errors, errors
    plan = qp._resolve.plan
    # observed: the main thread's plan is kept for good (a declined step keeps it), so all 50 worker steps
    # take the general path (~15x slower) and no plan is ever built for the worker thread
    assert plan is not None and plan.thread == t.ident and plan._loop.runs >= 40


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_parameter_declared_after_the_plan_lets_a_new_plan_be_built(rng, solver):
    qp, x = _box_qp()
    for _ in range(resolve.PLAN_AFTER + 2):
        _step(qp, x, rng, solver)
    assert qp._resolve.plan is not None
    qp.parameter("unused", 2, np.zeros(2))  # structure unchanged: the plan is retired (its snapshot misses it)
    for _ in range(50):
        _step(qp, x, rng, solver)
    plan = qp._resolve.plan
    # observed: the retired plan is kept (same solver, settings and version), so none is ever built again
    assert plan is not None and plan._n_params == len(qp.parameters) and plan._loop.runs >= 40


_CHILD = textwrap.dedent("""
    import os, sys, time
    import numpy as np
    from qpcontrol import QP, between, sqnorm
    from qpcontrol._casadi_jit import jit_available
    from qpcontrol.solvers.daqp_loop import JIT_AFTER
    assert jit_available()  # the probe runs (and cleans up) here, before the loop
    qp = QP(); x = qp.variable("x", 7)
    c = qp.parameter("c", 7, np.zeros(7)); hi = qp.parameter("hi", 7, np.ones(7))
    qp.minimize(sqnorm(x - c)); qp.subject_to(between(-hi, x, hi))
    rng = np.random.default_rng(0)
    for k in range(JIT_AFTER + 10):
        qp.update(c=rng.standard_normal(7), hi=np.ones(7)); qp.solve(sys.argv[1])
    tmp = os.environ["TMPDIR"]
    t0 = time.perf_counter()
    while not any(d.startswith("qpcontrol-jit-") for d in os.listdir(tmp)) and time.perf_counter() - t0 < 30:
        time.sleep(0.001)
    print("mid-build")  # exit now, while the background build runs
""")


@pytest.mark.skipif(not jit_available(), reason="no working C compiler: no background build")
@pytest.mark.parametrize("solver", SOLVERS)
def test_exiting_during_the_background_build_leaves_no_files(tmp_path, solver):
    env = dict(os.environ, TMPDIR=str(tmp_path), PYTHONPATH=os.pathsep.join(sys.path))
    out = subprocess.run([sys.executable, "-c", _CHILD, solver], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0 and "mid-build" in out.stdout, out.stderr
    left = sorted(str(p.relative_to(tmp_path)) for p in Path(tmp_path).rglob("*"))
    # observed: the daemon thread dies inside _compile, its `finally: shutil.rmtree` never runs, and the
    # generated .c, .o and .so stay in $TMPDIR/qpcontrol-jit-*/ (the module docstring: "nothing is left on disk")
    assert left == []


@pytest.mark.skipif(not jit_available(), reason="no working C compiler: no background build")
def test_background_builds_of_many_short_loops_do_not_pile_up(rng):
    # episodes of a little over JIT_AFTER steps on problems of new structure (here: new sizes) each
    peak = 0
    try:
        for n in range(2, 10):
            qp, x = _box_qp(n)
            for _ in range(JIT_AFTER + resolve.PLAN_AFTER + 2):
                _step(qp, x, rng, "daqp")
            peak = max(peak, sum(t.name == "qpcontrol-jit" for t in threading.enumerate()))
    finally:
        assert BUILDS.wait(timeout=120)  # the queued builds (the worker thread itself stays)
    # observed on b33ce3b: one thread (and one compiler process) per loop, unbounded (7 here, 17 in 20 IK
    # episodes, where the foreground steps ran 4.9x slower than with QPCONTROL_JIT=0 on this 2-core machine)
    assert peak <= 1

"""The explicit control loop (qp.loop, qpcontrol.loop) against the general path, step by step.

Ground truth: a twin of each problem, updated with the same values and solved through the general
path (``qp.solve``, which the rest of the suite checks against closed forms and every solver); and,
without limits, the closed form ``multitask_ik`` (89).  Every answer of a loop equals the twin's; every
step the loop declines is a general-path answer whose ``path`` names the reason.  Each test runs on the
interpreted functions and, where a C compiler is at hand, on their machine code (``jit=True``).
"""

from __future__ import annotations

import logging
import pickle
import threading

import numpy as np
import pytest

from qpcontrol import (
    QP, DimensionError, InputError, JointLimits, Status, UsageError, between, build_motion_rate_qp,
    build_multitask_ik_qp, get_solver, multitask_ik, sqnorm,
)
from qpcontrol._cc import compiler
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

SOLVERS = ["daqp", "casadi:daqp"]
STEPS = 40


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Machine code goes to this test's own cache directory (mode 0700, made by the loop)."""
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "cache"))


@pytest.fixture(params=["compiled", "interpreted"])
def jit(request):
    if request.param == "compiled" and compiler() is None:
        pytest.skip("no C compiler here: the interpreted variant covers the loop")
    return request.param == "compiled"


def _tier(solver):
    return EXACT if solver == "daqp" else get_solver(solver).tolerance


def _close(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    np.testing.assert_allclose(a, b, rtol=tol.rtol, atol=tol.atol * (1 + np.max(np.abs(b), initial=0)), err_msg=what)


def _same_answer(sol, ref, tol):
    assert sol.status == ref.status == Status.OPTIMAL
    _close(sol.x, ref.x, tol, "x")
    _close(sol.y, ref.y, tol, "y")
    _close(sol.z, ref.z, tol, "z")
    assert sol.objective == pytest.approx(ref.objective, rel=tol.rtol, abs=tol.atol)
    assert sol.residuals.keys() == ref.residuals.keys()
    for name in ("P", "q", "C", "l", "u", "lb", "ub"):  # the deferred program is this step's
        a, b = getattr(sol.program, name), getattr(ref.program, name)
        a, b = (a.toarray(), b.toarray()) if hasattr(b, "toarray") else (a, b)
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=name)
        fin = np.isfinite(b)
        _close(np.asarray(a)[fin], np.asarray(b)[fin], EXACT, name)


class Arm:
    """Random 7-joint tasks that drift from step to step, with limits some steps reach."""

    def __init__(self, rng, limits=True):
        self.rng = rng
        self.J = [rng.standard_normal((3, 7)), rng.standard_normal((3, 7)), np.eye(7)]
        self.Cs = [1e-3 * np.eye(3), 1e-2 * np.eye(3), np.eye(7)]
        self.W = random_spd(rng, 7) * 1e-2
        self.lim = JointLimits(dq_min=-0.6 * np.ones(7), dq_max=0.6 * np.ones(7), q_min=-2 * np.ones(7),
                               q_max=2 * np.ones(7), dt=0.1) if limits else None
        self.q = 0.5 * rng.standard_normal(7)
        self.limits = limits

    def values(self, k):
        r = self.rng
        J0 = self.J[0] + 0.05 * np.sin(0.1 * k) * np.ones((3, 7))
        J1 = self.J[1] + 0.05 * np.cos(0.1 * k) * np.eye(3, 7)
        y = [r.standard_normal(3) * 2, r.standard_normal(3) * 2, r.standard_normal(7)]
        out = {"J0": np.asfortranarray(J0)[:3], "J1": J1, "ydot0": y[0], "ydot1": y[1], "ydot2": y[2]}
        if self.limits:
            self.q = np.clip(self.q + 0.1 * r.standard_normal(7), -2.0, 2.0)
            out["q"] = self.q.copy()
        return out

    def build(self):
        v = self.values(0)
        return build_multitask_ik_qp([v["J0"], v["J1"], np.eye(7)], [v["ydot0"], v["ydot1"], v["ydot2"]], self.Cs,
                                     self.W, limits=self.lim, q=self.q if self.limits else None)


class MotionRate:
    """Motion-rate control (78): equality rows J dq = ydot with J a parameter, and a velocity box."""

    def __init__(self, rng):
        self.rng = rng
        self.J = rng.standard_normal((3, 7))
        self.W = random_spd(rng, 7)

    def values(self, k):
        return {"J": self.J + 0.1 * np.sin(0.2 * k) * np.ones((3, 7)), "ydot": 0.2 * self.rng.standard_normal(3)}

    def build(self):
        v = self.values(0)
        return build_motion_rate_qp(v["J"], v["ydot"], self.W, limits=JointLimits(dq_min=-np.ones(7),
                                                                                   dq_max=np.ones(7)))


class TwoSided:
    """Parametric two-sided rows lo <= A x <= hi (the row sides and the matrix change), no bounds."""

    def __init__(self, rng):
        self.rng = rng
        self.P = random_spd(rng, 4)

    def values(self, k):
        r = self.rng
        lo = -1.0 - r.random(3)
        return {"A": r.standard_normal((3, 4)), "lo": lo, "hi": lo + 2 * r.random(3), "c": 3 * r.standard_normal(4)}

    def build(self):
        v = self.values(0)
        qp = QP()
        x = qp.variable("x", 4)
        A, lo, hi, c = (qp.parameter(k, v[k].shape, v[k]) for k in ("A", "lo", "hi", "c"))
        qp.minimize(sqnorm(x - c, self.P))
        qp.subject_to(between(lo, A @ x, hi), name="rows")
        return qp


def _box_qp(n=3):
    """min ||x - c||^2 s.t. -hi <= x <= hi, with c and hi parameters (the optimum is clip(c, -hi, hi))."""
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter("c", n, np.zeros(n))
    hi = qp.parameter("hi", n, np.ones(n))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-hi, x, hi), name="box")
    return qp, x


def _run(case, solver, jit, steps=STEPS, check=None):
    """``steps`` loop steps, each against the twin's general solve of the same values."""
    qp, twin = case.build(), case.build()
    var = next(iter(qp.variables.values()))
    with qp.loop(solver, jit=jit) as loop:
        assert loop.info["compiled"] == jit, loop.info
        for k in range(steps):
            v = case.values(k)
            sol = loop.step(**v)
            twin.update(**v)
            ref = twin.solve(solver)
            assert ref.path == "general"
            assert sol.path == f"loop:{solver}:{'compiled' if jit else 'interpreted'}", sol.path
            _same_answer(sol, ref, _tier(solver))
            assert np.array_equal(sol[var], sol.value(var)) and np.array_equal(sol[var], sol.x[: var.size])
            if check is not None:
                check(k, v, sol)
        info = loop.info
    assert info["steps"] == steps and info["answered"] == steps and not info["fallbacks"]
    assert loop.info["closed"]
    return qp


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("case", [Arm, MotionRate, TwoSided])
def test_every_loop_answer_is_the_general_paths(rng, solver, case, jit):
    _run(case(rng), solver, jit)


@pytest.mark.parametrize("solver", SOLVERS)
def test_without_limits_the_loop_equals_the_closed_form(rng, solver, jit):
    arm = Arm(rng, limits=False)

    def check(k, v, sol):
        want = multitask_ik([v["J0"], v["J1"], np.eye(7)], [v["ydot0"], v["ydot1"], v["ydot2"]], arm.Cs, arm.W)
        _close(sol.x, want, _tier(solver), "dq against (89)")

    _run(arm, solver, jit, check=check)


@pytest.mark.parametrize("solver", SOLVERS)
def test_declined_steps_are_general_answers_with_their_reason(rng, solver, jit):
    case = TwoSided(rng)
    loop = case.build().loop(solver, jit=jit)
    twin = case.build()
    v = case.values(99)
    v["lo"] = v["hi"] + 1.0  # contradictory sides: infeasible, said by the general path without a solve
    sol = loop.step(**v)
    twin.update(**v)
    assert sol.path == "general:fallback(contradictory_sides)"
    assert sol.status == twin.solve(solver).status == Status.INFEASIBLE
    assert sol.x is None and sol.y is None and np.isnan(sol.objective)
    with pytest.raises(Exception, match="infeasible"):
        sol.raise_for_status()
    v = case.values(100)
    v["A"] = np.vstack([np.ones(4), -np.ones(4), np.zeros(4)])  # s <= -1 and -s <= -1: no point, sides consistent
    v["lo"], v["hi"] = np.array([-10.0, -10.0, -1.0]), np.array([-1.0, -1.0, 1.0])
    sol = loop.step(**v)
    assert sol.status == Status.INFEASIBLE and sol.x is None
    assert sol.path.startswith("general:fallback(") and sol.path != "general:fallback(contradictory_sides)"
    info = loop.info
    assert info["steps"] == 2 and info["answered"] == 0 and sum(info["fallbacks"].values()) == 2
    assert info["fallbacks"]["contradictory_sides"] == 1
    v = case.values(101)
    sol = loop.step(**v)  # the loop resumes
    twin.update(**v)
    _same_answer(sol, twin.solve(solver), _tier(solver))
    assert sol.path.startswith("loop:") and loop.info["answered"] == 1


def test_an_iteration_limit_is_the_general_paths_report(rng):
    """DAQP stopped by its iteration limit: the loop declines (max_iter) and reports what the general path does."""
    qp, _ = _box_qp(8)
    twin, _ = _box_qp(8)
    loop = qp.loop("daqp", settings={"iter_limit": 2})
    seen = set()
    for k in range(30):
        c = (0.5 if k % 5 else 3.0) * rng.standard_normal(8)  # every 5th step: many active bounds
        sol = loop.step(c=c)
        twin.update(c=c)
        ref = twin.solve("daqp", iter_limit=2)
        assert sol.status == ref.status, k
        if sol.path.startswith("general"):
            seen.add(sol.path)
            assert sol.path == "general:fallback(max_iter)"
        else:
            _same_answer(sol, ref, EXACT)
    assert seen == {"general:fallback(max_iter)"} and loop.info["fallbacks"]["max_iter"] >= 1


def test_a_bad_value_is_refused_by_name_and_changes_nothing(rng):
    arm = Arm(rng)
    qp = arm.build()
    loop = qp.loop("daqp")
    good = arm.values(50)
    loop.step(**good)
    before = loop.values
    bad = dict(good, J1=good["J1"].copy())
    bad["J1"][1, 2] = np.nan
    with pytest.raises(InputError, match="J1"):
        loop.step(**bad)
    with pytest.raises(DimensionError, match="ydot0"):
        loop.step(**dict(good, ydot0=np.zeros(4)))
    with pytest.raises(InputError, match="unknown parameter 'nope'"):
        loop.step(**dict(good, nope=np.zeros(3)))
    with pytest.raises(InputError, match="ydot1"):
        loop.step(ydot1=np.array(["a", "b", "c"]))
    for k, v in loop.values.items():
        np.testing.assert_array_equal(v, before[k])
    assert loop.info["steps"] == 1
    sol = loop.step(**dict(good, ydot2=good["ydot2"].tolist()))  # any array-like of the shape
    twin = arm.build()
    twin.update(**good)
    _same_answer(sol, twin.solve("daqp"), EXACT)


def test_steps_change_only_the_loop_and_the_others_keep_their_values(rng):
    arm = Arm(rng)
    qp, twin = arm.build(), arm.build()
    versions = {k: p.version for k, p in qp.parameters.items()}
    loop = qp.loop("daqp")
    v = arm.values(3)
    loop.step(**v)
    sol = loop.step(ydot0=np.ones(3))  # the others keep the values of the step before
    twin.update(**dict(v, ydot0=np.ones(3)))
    _same_answer(sol, twin.solve("daqp"), EXACT)
    assert {k: p.version for k, p in qp.parameters.items()} == versions  # the problem is not touched


@pytest.mark.parametrize("solver", SOLVERS)
def test_an_answer_is_a_snapshot_of_its_step(rng, solver):
    arm = Arm(rng)
    qp = arm.build()
    loop = qp.loop(solver)
    v = arm.values(30)
    sol = loop.step(**v)
    assert "program" not in sol.__dict__  # built only when read
    twin = arm.build()
    twin.update(**v)
    program_then = twin.compile(replay=False)
    dq, J0 = qp.variables["dq"], qp.parameters["J0"]
    expr = J0 @ dq
    want = v["J0"] @ sol.x
    for k in range(31, 34):
        loop.step(**arm.values(k))
    _close(sol.value(expr), want, EXACT, "J0 dq at the step's J0")
    for name in ("P", "q", "lb", "ub"):
        a, b = getattr(sol.program, name), getattr(program_then, name)
        _close(a.toarray() if hasattr(a, "toarray") else a, b.toarray() if hasattr(b, "toarray") else b, EXACT, name)
    for a in (sol.x, sol.y, sol.z):
        assert not a.flags.writeable
    back = pickle.loads(pickle.dumps(sol))
    np.testing.assert_array_equal(back.x, sol.x)
    assert back.residuals == sol.residuals and back.program.n == sol.program.n and back.path == sol.path
    assert back[dq].shape == (7,)


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_kept_answer_holds_few_objects_for_the_garbage_collector(rng, solver):
    """A host that keeps its answers: each adds a handful of GC-tracked objects, none of a solver wrapper.

    Ground truth: the interpreter's own list of tracked objects (``gc.get_objects``) before and after
    20 kept steps; before the loop copied DAQP's arrays each answer kept 16 (DAQP's Cython memoryviews
    among them), and every 40-odd steps a collection walked them all.
    """
    import gc

    arm = Arm(rng)
    loop = arm.build().loop(solver)
    loop.step(**arm.values(0))
    values = [arm.values(k) for k in range(1, 21)]
    gc.collect()
    gc.disable()
    try:
        before = len(gc.get_objects())
        kept = [loop.step(**v) for v in values]
        per_step = (len(gc.get_objects()) - before - 1) / len(kept)  # the list `kept` itself: 1
        types = {type(o).__name__ for sol in kept for o in gc.get_referents(*gc.get_referents(sol))}
    finally:
        gc.enable()
    assert all(sol.path.startswith("loop:") for sol in kept)
    assert per_step <= 8, per_step
    assert not types & {"memoryview", "_memoryviewslice", "managedbuffer"}, types
    base = kept[0].x.base  # a plain array, or one on an immutable bytes copy: no wrapper behind it
    assert base is None or (type(base) is bytes and not gc.is_tracked(base))


def test_reading_an_old_solution_changes_nothing(rng):
    """old[2 * x] after qp.update: that solve's values, no assign on the live parameters, the compile cache kept."""
    qp, x = _box_qp()
    qp.update(c=np.array([0.2, -0.3, 0.4]))
    old = qp.solve("daqp")
    qp.update(c=np.array([5.0, 5.0, 5.0]), hi=2 * np.ones(3))
    new = qp.solve("daqp")
    versions = {k: p.version for k, p in qp.parameters.items()}
    compiled = qp._compiled
    c = qp.parameters["c"]
    np.testing.assert_allclose(old[2 * x], [0.4, -0.6, 0.8], atol=EXACT.atol)
    np.testing.assert_allclose(old.value(x - c), [0.0, 0.0, 0.0], atol=EXACT.atol)  # c of the old solve
    np.testing.assert_allclose(new.value(x - c), [-3.0, -3.0, -3.0], atol=EXACT.atol)
    assert {k: p.version for k, p in qp.parameters.items()} == versions
    assert qp._compiled is compiled
    np.testing.assert_array_equal(c.value, [5.0, 5.0, 5.0])


def test_problems_that_cannot_loop_say_why(rng):
    qp, _ = _box_qp()
    with pytest.raises(UsageError, match="has no control loop"):
        qp.loop("osqp")
    fixed = QP()
    y = fixed.variable("y", 2)
    fixed.minimize(sqnorm(y - 1.0))
    with pytest.raises(UsageError, match="cannot loop: no parameter"):
        fixed.loop("daqp")
    weighted = QP()
    z = weighted.variable("z", 2)
    weighted.minimize(sqnorm(z - 1.0, weighted.parameter("W", 2, np.ones(2))))
    with pytest.raises(UsageError, match="weight of the objective is a parameter"):
        weighted.loop("daqp")
    big = QP()
    w = big.variable("w", 80)
    big.minimize(sqnorm(w - big.parameter("t", 80, np.zeros(80))))
    with pytest.raises(UsageError, match="80 variables"):
        big.loop("daqp")
    with pytest.raises(UsageError, match="registry's settings"):
        qp.loop("casadi:daqp", settings={"daqp": {"iter_limit": 3}})
    with pytest.raises(InputError, match="unknown DAQP setting"):
        qp.loop("daqp", settings={"nope": 1})


def test_a_closed_loop_refuses_steps_and_does_not_pickle(rng):
    qp, _ = _box_qp()
    loop = qp.loop("daqp")
    loop.close()
    loop.close()
    with pytest.raises(UsageError, match="closed"):
        loop.step(c=np.zeros(3))
    with pytest.raises(TypeError, match="does not pickle"):
        pickle.dumps(loop)


def test_two_threads_in_one_step_are_refused(rng):
    qp, _ = _box_qp()
    loop = qp.loop("daqp")
    loop._lock.acquire()  # another thread inside step
    try:
        with pytest.raises(UsageError, match="two threads"):
            loop.step(c=np.zeros(3))
    finally:
        loop._lock.release()
    out = []
    t = threading.Thread(target=lambda: out.append(loop.step(c=np.array([2.0, 0.0, -2.0]))))
    t.start()
    t.join()
    np.testing.assert_allclose(out[0].x, [1.0, 0.0, -1.0], atol=EXACT.atol)  # one caller at a time, any thread


def test_each_path_decision_is_logged(rng, caplog):
    qp, _ = _box_qp()
    with caplog.at_level(logging.DEBUG, logger="qpcontrol"):
        qp.solve("daqp")
        loop = qp.loop("daqp")
        loop.step(c=np.ones(3))
        loop.step(hi=-np.ones(3))
    text = caplog.text
    assert "general path" in text and "loop built" in text and "declined (contradictory_sides)" in text


def test_a_parameter_that_enters_no_number_is_part_of_the_snapshot(rng):
    """A parameter declared after the structure (or used only in evaluation) steps like the others."""
    qp, x = _box_qp()
    k = qp.parameter("k", (), 2.0)
    loop = qp.loop("daqp")
    sol = loop.step(c=np.array([0.1, 0.2, 0.3]), k=np.array(5.0))
    np.testing.assert_allclose(sol.value(k * x), 5.0 * np.array([0.1, 0.2, 0.3]), atol=EXACT.atol)
    later = loop.step(k=np.array(-1.0))
    np.testing.assert_allclose(sol.value(k * x), 5.0 * np.array([0.1, 0.2, 0.3]), atol=EXACT.atol)
    np.testing.assert_allclose(later.value(k * x), -np.array([0.1, 0.2, 0.3]), atol=EXACT.atol)


needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler here")


@needs_cc
@pytest.mark.parametrize("hostile", ["group-writable", "foreign owner", "symlink"])
def test_a_hostile_cache_is_not_loaded_from_and_the_interpreter_answers(rng, tmp_path, monkeypatch, hostile):
    import os

    from qpcontrol._cache import UnsafeCacheWarning

    root = tmp_path / "cache"
    real = tmp_path / "elsewhere"
    qp, _ = _box_qp()
    qp.loop("daqp", jit=True).close()  # the machine code is in the (good) cache now
    built = sorted((root / "loop").glob("*.so"))
    assert built, "a jit=True loop leaves its libraries in the cache"
    if hostile == "group-writable":
        os.chmod(root / "loop", 0o770)
    elif hostile == "foreign owner":
        monkeypatch.setattr(os, "getuid", lambda: os.stat(root).st_uid + 1)
    else:
        os.rename(root / "loop", real)
        os.symlink(real, root / "loop")
    with pytest.warns(UnsafeCacheWarning):
        loop = qp.loop("daqp", jit=True)
    info = loop.info
    assert not info["compiled"] and info["jit"].startswith("unsafe cache")
    sol = loop.step(c=np.array([2.0, 0.5, -2.0]))
    assert sol.path == "loop:daqp:interpreted"
    np.testing.assert_allclose(sol.x, [1.0, 0.5, -1.0], atol=EXACT.atol)


def test_machine_code_off_by_environment(rng, monkeypatch):
    monkeypatch.setenv("QPCONTROL_JIT", "0")
    qp, _ = _box_qp()
    loop = qp.loop("daqp", jit=True)
    assert not loop.info["compiled"] and "QPCONTROL_JIT=0" in loop.info["jit"]
    assert loop.step(c=np.zeros(3)).path == "loop:daqp:interpreted"


@needs_cc
def test_machine_code_is_built_once_and_only_in_the_cache(rng, tmp_path, monkeypatch):
    import os
    import tempfile

    from qpcontrol import _cc

    before = set(os.listdir(tempfile.gettempdir()))
    qp, _ = _box_qp()
    first = qp.loop("daqp", jit=True)
    cache = tmp_path / "cache" / "loop"
    files = sorted(p.name for p in cache.iterdir())
    assert files and all(f.endswith(".so") for f in files)  # no source or temporary file left
    assert oct(cache.stat().st_mode & 0o777) == oct(0o700)

    def no_compiler(*args):
        raise AssertionError("compiled again")

    monkeypatch.setattr(_cc, "_compile", no_compiler)
    second = qp.loop("daqp", jit=True)  # loaded from the cache, not compiled again
    assert sorted(p.name for p in cache.iterdir()) == files
    assert first.info["compiled"] and second.info["compiled"]
    assert not [f for f in set(os.listdir(tempfile.gettempdir())) - before if "loop_" in f]


def test_a_child_forked_while_a_step_runs_can_step(rng):
    """No build for a child to wait on or delete; the lock a parent's thread held is free in the child."""
    import os

    qp, _ = _box_qp()
    loop = qp.loop("daqp")
    loop._lock.acquire()  # as if another thread of the parent were inside step at the fork
    try:
        pid = os.fork()
        if pid == 0:  # the child: one step, its answer as the exit code
            code = 1
            try:
                ok = np.allclose(loop.step(c=np.array([2.0, 0.0, -2.0])).x, [1.0, 0.0, -1.0])
                code = 0 if ok else 2
            finally:
                os._exit(code)
        _, status = os.waitpid(pid, 0)
    finally:
        loop._lock.release()
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0


@pytest.mark.parametrize("solver", SOLVERS)
def test_qp_solve_is_the_general_path_on_every_call(rng, solver, tmp_path):
    """No counters: the 1st and the 100th solve take the same path, start no thread and write no file."""
    import os

    arm = Arm(rng)
    qp = arm.build()
    threads = threading.active_count()
    paths = set()
    for k in range(100):
        qp.update(**arm.values(k))
        sol = qp.solve(solver)
        assert sol.is_optimal
        paths.add(sol.path)
    assert paths == {"general"}
    assert threading.active_count() == threads
    assert not os.path.exists(tmp_path / "cache")  # nothing compiled, nothing cached


def test_a_nonlinear_program_cannot_loop():
    import casadi as ca

    from qpcontrol.qp import apply

    qp = QP()
    x = qp.variable("x", 2)
    t = qp.parameter("t", 2, np.ones(2))
    s = ca.SX.sym("s", 2)
    qp.minimize(sqnorm(apply(ca.Function("f", [s], [ca.sin(s)]), x) - t))
    with pytest.raises(UsageError, match="nonlinear program"):
        qp.loop("daqp")


@pytest.mark.parametrize("solver", SOLVERS)
def test_products_and_quotients_of_parameters_loop_as_the_general_path(rng, solver):
    """The numbers are read on symbols, so a product or quotient of parameters loops (the traced affine map of
    earlier versions refused it): every step equals the twin's general solve."""

    def build():
        qp = QP()
        x = qp.variable("x", 3)
        s, g = qp.parameter("s", (), 1.0), qp.parameter("g", 3, np.ones(3))
        J = qp.parameter("J", (2, 3), np.ones((2, 3)))
        qp.minimize(sqnorm((s * J) @ x - g[:2] * s) + sqnorm(x / (1.0 + g * g), 0.5))
        qp.subject_to(between(-np.ones(3), x, g * s + 2.0), name="box")
        qp.subject_to(((x[0] + x[1]) * s) * s <= g[0] * g[1] / s, name="row")
        return qp

    qp, twin = build(), build()
    with qp.loop(solver) as loop:
        for _ in range(8):
            v = {"s": rng.uniform(0.5, 2.0), "g": rng.uniform(0.2, 2.0, 3), "J": rng.standard_normal((2, 3))}
            sol = loop.step(**v)
            twin.update(**v)
            assert sol.path.startswith("loop:"), sol.path
            _same_answer(sol, twin.solve(solver), _tier(solver))


def test_values_beyond_huge_are_answered_by_the_general_path(rng):
    """CasADi would simplify ``x - x`` to 0 where IEEE arithmetic overflows: beyond replay.HUGE the loop declines
    (huge_values) and the general path answers, or names the overflow as the general compile does."""
    from qpcontrol.qp.replay import HUGE

    qp, twin = (QP(), QP())
    for p in (qp, twin):
        x = p.variable("x", 2)
        a = p.parameter("a", 2, np.ones(2))
        p.minimize(sqnorm(x - a * 1e-160))
        p.subject_to(x <= a * a - a * a + 1.0, name="cap")
    with qp.loop("daqp") as loop:
        sol = loop.step(a=np.array([1.0, 2 * HUGE]))  # fine numbers, a huge value: the general path answers
        twin.update(a=np.array([1.0, 2 * HUGE]))
        assert sol.path == "general:fallback(huge_values)"
        _same_answer(sol, twin.solve("daqp"), EXACT)
        with pytest.raises(InputError) as general:
            twin.update(a=np.array([1.0, 1e200]))
            twin.compile(replay=False)
        with pytest.raises(InputError, match=str(general.value).replace("[", r"\[").replace("]", r"\]")):
            loop.step(a=np.array([1.0, 1e200]))  # 1e400 - 1e400: NaN, named by the general compile
        assert loop.step(a=np.array([1.0, 2.0])).path == "loop:daqp:interpreted"

"""HierarchicalLoop as a host program uses it: threads, interrupts, values too large, odd dtypes, pickling.

The tester's defects 4, 5 and 10 (session 8).  Ground truth for the answers: the cascade of level QPs on
quadprog (another solver, another route) on the same values; for "nothing changed": the loop's next step equals
its step before the refused call, bit for bit.
"""

from __future__ import annotations

import pickle
import re
import signal
import threading

import numpy as np
import pytest

from qpcontrol.exceptions import InputError, SolveError, UsageError
from qpcontrol.laws.ik.hierarchical import HierarchyLevel, solve_hierarchical
from qpcontrol.laws.ik.hierarchical_loop import MAX_MAGNITUDE, hierarchical_loop
from qpcontrol.laws.ik.limits import JointLimits
from qpcontrol.tolerances import HIGH


def template(rng, n=7, soft=False):
    lv = [HierarchyLevel(J=rng.standard_normal((3, n)), target=rng.standard_normal(3)),
          HierarchyLevel(J=rng.standard_normal((2, n)), target=rng.standard_normal(2))]
    if soft:  # a soft inequality row: the loop has no fast structure (the general route answers every step)
        lv.append(HierarchyLevel(G=np.eye(1, n), g=np.ones(1)))
    return lv


def reference(lv, t0):
    return solve_hierarchical([HierarchyLevel(J=lv[0].J, target=t0), *lv[1:]], "quadprog").dq


def test_a_step_running_in_another_thread_is_refused_not_mixed():
    rng = np.random.default_rng(0)
    lv = template(rng)
    loop = hierarchical_loop(lv, "daqp")
    inside, go = threading.Event(), threading.Event()
    real = loop._step

    def slow(values):  # the other thread's step, held inside the loop
        inside.set()
        go.wait(10)
        return real(values)

    loop._step = slow
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("sol", loop.step(target0=np.ones(3))))
    t.start()
    assert inside.wait(10)
    with pytest.raises(UsageError, match="two threads at once"):
        loop.step(target0=np.zeros(3))
    go.set()
    t.join(10)
    del loop._step
    assert np.allclose(out["sol"].dq, reference(lv, np.ones(3)), atol=10 * HIGH.atol)
    # the refused call changed nothing: the loop still holds the other thread's values
    assert np.allclose(loop.step().dq, reference(lv, np.ones(3)), atol=10 * HIGH.atol)


def test_two_threads_stepping_get_their_own_answer_or_a_refusal():
    rng = np.random.default_rng(1)
    lv = template(rng)
    loop = hierarchical_loop(lv, "daqp")
    got, refused = [], [0]

    def run(seed):
        r = np.random.default_rng(seed)
        for _ in range(150):
            t0 = r.standard_normal(3)
            try:
                got.append((t0, loop.step(target0=t0).dq))
            except UsageError:
                refused[0] += 1

    ts = [threading.Thread(target=run, args=(s,)) for s in (2, 3)]
    for t in ts:
        t.start()
    for t in ts:
        t.join(60)
    assert len(got) + refused[0] == 300
    for t0, dq in got[::10]:
        assert np.allclose(dq, reference(lv, t0), atol=10 * HIGH.atol)


class _InterruptAfterAcquire:
    """The loop's lock, with a KeyboardInterrupt raised right after its acquire returns (a signal handler's)."""

    def __init__(self, lock):
        self.lock = lock

    def acquire(self, blocking=True):
        self.lock.acquire(blocking)
        raise KeyboardInterrupt

    def _is_owned(self):
        return self.lock._is_owned()

    def release(self):
        return self.lock.release()


def test_an_interrupt_between_acquire_and_release_does_not_keep_the_lock():
    rng = np.random.default_rng(4)
    loop = hierarchical_loop(template(rng), "daqp")
    first = loop.step()
    lock = loop._lock
    loop._lock = _InterruptAfterAcquire(lock)
    with pytest.raises(KeyboardInterrupt):
        loop.step()
    loop._lock = lock
    assert not lock._is_owned() and lock.acquire(blocking=False)
    lock.release()

    def interrupted(values):
        raise KeyboardInterrupt

    loop._step = interrupted
    with pytest.raises(KeyboardInterrupt):
        loop.step()
    del loop._step
    assert np.array_equal(loop.step().dq, first.dq)
    loop.close()  # never waits
    assert loop.info["closed"]


def test_a_signal_handler_stepping_during_a_step_is_refused():
    rng = np.random.default_rng(5)
    loop = hierarchical_loop(template(rng), "daqp")
    first = loop.step()
    real, seen = loop._step, []

    def nested(values):
        try:
            loop.step()
        except UsageError as exc:
            seen.append(str(exc))
        return real(values)

    loop._step = nested
    assert np.array_equal(loop.step().dq, first.dq)
    del loop._step
    assert seen and "during a step" in seen[0]
    assert np.array_equal(loop.step().dq, first.dq)


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="needs signal.setitimer (POSIX)")
def test_a_storm_of_interrupts_leaves_the_loop_usable():
    """The tester's t_signal.py on this loop: a handler raising every 0.5 ms (inside the library) during 400 steps."""
    rng = np.random.default_rng(6)
    lim = JointLimits(dq_min=-0.5 * np.ones(7), dq_max=0.5 * np.ones(7))
    loop = hierarchical_loop(template(rng), "daqp", limits=lim)
    first = loop.step()

    class Tick(Exception):
        pass

    def handler(signum, frame):
        # only inside the library's code (then the exception leaves through loop.step, caught below), never in
        # this test's own lines
        if "qpcontrol" in frame.f_code.co_filename and "tests" not in frame.f_code.co_filename:
            raise Tick

    old = signal.signal(signal.SIGALRM, handler)
    interrupted = 0
    try:
        signal.setitimer(signal.ITIMER_REAL, 5e-4, 5e-4)
        for _ in range(400):
            try:
                loop.step()
            except Tick:
                interrupted += 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, old)
    assert interrupted > 0
    assert not loop._lock._is_owned()
    assert np.array_equal(loop.step().dq, first.dq)


@pytest.mark.parametrize("soft", [False, True], ids=["fast_structure", "general_structure"])
@pytest.mark.parametrize("key,value", [("J0", np.full((3, 7), 1e200)), ("target0", np.full(3, 1e300)),
                                       ("target1", np.array([1.0, 2e150]))])
def test_finite_values_that_overflow_are_refused_by_name_and_change_nothing(soft, key, value):
    """pytest runs with warnings as errors: no numpy RuntimeWarning on the way either."""
    rng = np.random.default_rng(7)
    loop = hierarchical_loop(template(rng, soft=soft), "daqp", q=np.zeros(7))
    first = loop.step()
    before = {k: v.copy() for k, v in loop._values.items()}
    limit = re.escape(format(MAX_MAGNITUDE, "g"))
    with pytest.raises(InputError, match=f"`{key}` has an entry of magnitude .* beyond {limit}"):
        loop.step(target0=np.ones(3), **{key: value}) if key != "target0" else loop.step(**{key: value})
    assert all(np.array_equal(loop._values[k], v) for k, v in before.items())
    assert np.array_equal(loop.step().dq, first.dq)
    # the largest allowed magnitude: no warning; an answer, or (a soft row's squared slack ~1e300 in the cascade's
    # QP) a typed failure
    try:
        big = loop.step(target0=np.full(3, MAX_MAGNITUDE))
    except SolveError:
        assert soft
    else:
        assert np.isfinite(big.dq).all()


@pytest.mark.parametrize("soft", [False, True], ids=["fast_structure", "general_structure"])
@pytest.mark.parametrize("key,value", [("target0", np.array([1, 2, 3], dtype=object)),
                                       ("q", np.array(["2020-01-01"] * 7, dtype="datetime64[D]")),
                                       ("target0", np.array([1, 2, 3], dtype="timedelta64[s]"))],
                         ids=["object", "datetime64", "timedelta64"])
def test_object_and_datetime_arrays_are_refused_by_name(soft, key, value):
    rng = np.random.default_rng(8)
    loop = hierarchical_loop(template(rng, soft=soft), "daqp", q=np.zeros(7))
    first = loop.step()
    with pytest.raises(InputError, match=f"`{key}` must be an array of real numbers; got ndarray of dtype"):
        loop.step(**{key: value})
    assert np.array_equal(loop.step().dq, first.dq)


def test_pickling_says_what_to_do_and_that_works():
    rng = np.random.default_rng(9)
    lv = template(rng)
    lim = JointLimits(dq_min=-np.ones(7), dq_max=np.ones(7))
    loop = hierarchical_loop(lv, "daqp", limits=lim)
    with pytest.raises(TypeError, match="pickle its levels .* call hierarchical_loop again"):
        pickle.dumps(loop)
    lv2, lim2 = pickle.loads(pickle.dumps((lv, lim)))
    assert np.array_equal(hierarchical_loop(lv2, "daqp", limits=lim2).step().dq, loop.step().dq)


def test_a_closed_loop_refuses_with_and_step():
    loop = hierarchical_loop(template(np.random.default_rng(10)), "daqp")
    with loop:
        loop.step()
    with pytest.raises(UsageError, match="closed"):
        with loop:
            pass
    with pytest.raises(UsageError, match="closed"):
        loop.step()
    loop.close()  # idempotent


@pytest.mark.parametrize("what", ["J", "target", "h", "q"])
def test_solve_hierarchical_and_its_levels_refuse_values_that_overflow_by_name(what):
    """The same bound where the levels are built (HierarchyLevel) and in solve_hierarchical's h and q: an
    InputError naming the value, no numpy RuntimeWarning (warnings are errors here)."""
    n = 7
    J, t, h, q = np.eye(3, n), np.ones(3), np.zeros(n), np.zeros(n)
    huge = {"J": np.full((3, n), 1e200), "target": np.full(3, 1e300), "h": np.full(n, 1e200), "q": np.full(n, 1e160)}
    lim = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=-np.ones(n), q_max=np.ones(n), dt=0.1)
    with pytest.raises(InputError, match=f"`(level.)?{what}` has an entry of magnitude"):
        kw = dict(J=J, target=t, h=h, q=q)
        kw[what] = huge[what]
        solve_hierarchical([HierarchyLevel(J=kw["J"], target=kw["target"])], "daqp", limits=lim, h=kw["h"], q=kw["q"])

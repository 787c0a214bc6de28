"""Ctrl-C (an exception of a signal handler) inside ControlLoop.step leaves the loop usable; close() never waits.

Ground truth: the box QP min ||x - c||^2, -1 <= x <= 1, whose minimiser is clip(c, -1, 1).  The interrupts come
from a timer's signal handler (a storm, as the tester's d_ctrlc.py), and deterministically between two
parameter writes and from inside a step (close, and a step, called from there).
"""

from __future__ import annotations

import signal
import threading

import numpy as np
import pytest

from qpcontrol import QP, UsageError, between, sqnorm
from qpcontrol.solvers import solver_tolerance

ENGINES = ("daqp", "casadi:daqp")


def _loop(solver):
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    d = qp.parameter("d", 3, np.zeros(3))
    qp.minimize(sqnorm(x - c - d))
    qp.subject_to(between(-1.0, x, 1.0))
    return qp.loop(solver)


def _closes_within(loop, seconds=10.0) -> bool:
    t = threading.Thread(target=loop.close, daemon=True)
    t.start()
    t.join(seconds)
    return not t.is_alive()


@pytest.mark.skipif(not hasattr(signal, "setitimer"), reason="interval timers are POSIX")
@pytest.mark.parametrize("solver", ENGINES)
def test_a_storm_of_interrupts_leaves_the_loop_answering(solver):
    """d_ctrlc.py / t_signal.py: a timer raising KeyboardInterrupt every 0.3 ms during 3000 steps (the old
    lock leaked within ~120); afterwards every step of this single caller answers and close() returns."""
    loop = _loop(solver)
    armed = [False]

    def handler(*_):
        if armed[0]:
            raise KeyboardInterrupt

    old = signal.signal(signal.SIGALRM, handler)
    signal.setitimer(signal.ITIMER_REAL, 0.0003, 0.0003)
    hits = 0
    try:
        for k in range(3000):
            try:
                armed[0] = True
                loop.step(c=np.full(3, (k % 7) * 0.1))
                armed[0] = False
            except KeyboardInterrupt:
                armed[0] = False
                hits += 1
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0, 0)
        signal.signal(signal.SIGALRM, old)
    assert hits > 0
    for v in (np.array([0.5, 2.0, -3.0]), np.array([-0.2, 0.0, 0.7])):
        s = loop.step(c=v, d=np.zeros(3))
        assert np.abs(s.x - np.clip(v, -1, 1)).max() <= solver_tolerance(solver).atol
    assert _closes_within(loop)
    with pytest.raises(UsageError, match="closed"):
        loop.step()


@pytest.mark.parametrize("solver", ENGINES)
def test_interrupt_between_two_writes_changes_nothing(solver, monkeypatch):
    import qpcontrol.loop.control as control

    loop = _loop(solver)
    loop.step(c=np.array([0.1, 0.2, 0.3]), d=np.zeros(3))
    real = control._checked

    def interrupted(name, v, shape):
        if name == "d":
            raise KeyboardInterrupt
        return real(name, v, shape)

    monkeypatch.setattr(control, "_checked", interrupted)
    with pytest.raises(KeyboardInterrupt):
        loop.step(c=np.array([0.9, 0.9, 0.9]), d=[0.0, 0.0, 0.0])  # c written, then Ctrl-C before d
    monkeypatch.setattr(control, "_checked", real)
    assert np.array_equal(loop.values["c"], [0.1, 0.2, 0.3])
    s = loop.step()
    assert np.abs(s.x - [0.1, 0.2, 0.3]).max() <= solver_tolerance(solver).atol
    loop.close()


def test_close_does_not_wait_for_a_step_that_holds_the_lock():
    """close() from a signal handler during a step (the step's thread holds the lock) returns at once."""
    loop = _loop("daqp")
    closed_inside = []
    real_solve = loop._solve

    def solve_then_close(z):
        closed_inside.append(_closes_within(loop, 5.0))  # another thread closes while this step holds the lock
        loop.close()  # and this thread, as a signal handler would
        return real_solve(z)

    loop._solve = solve_then_close
    s = loop.step(c=np.array([0.5, 0.0, 0.0]))  # the step in progress finishes on its buffers
    assert closed_inside == [True]
    assert abs(s.x[0] - 0.5) <= solver_tolerance("daqp").atol
    assert loop.info["closed"] and loop._step is None  # released when that step returned
    with pytest.raises(UsageError, match="closed"):
        loop.step()


def test_a_step_from_a_signal_handler_during_a_step_is_refused():
    loop = _loop("daqp")
    inner = []
    real_solve = loop._solve

    def solve_reentered(z):
        with pytest.raises(UsageError, match="signal handler"):
            loop.step(c=np.ones(3))
        inner.append(True)
        return real_solve(z)

    loop._solve = solve_reentered
    s = loop.step(c=np.array([0.25, 0.0, 0.0]))
    assert inner == [True] and abs(s.x[0] - 0.25) <= solver_tolerance("daqp").atol
    loop._solve = real_solve
    assert abs(loop.step(c=np.zeros(3)).x[0]) <= solver_tolerance("daqp").atol
    loop.close()

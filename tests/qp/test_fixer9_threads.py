"""One problem called from several threads (a ROS node: a callback thread updates, a timer thread solves).

Ground truth: the closed form of the program each update describes (``x* = (a, b)`` with ``a == b`` after every
update), and the process's exit status for the crash (a child process runs the two solving threads).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from qpcontrol import QP, sqnorm
from qpcontrol.solvers import available_solvers
from qpcontrol.tolerances import MID

_SRC = os.path.dirname(os.path.dirname(os.path.abspath(__import__("qpcontrol").__file__)))

_TWO_SOLVERS = """
import sys, threading
import numpy as np
from qpcontrol import QP, sqnorm
from qpcontrol.tolerances import MID
rng = np.random.default_rng(2); A = rng.standard_normal((40, 60))
qp = QP(); x = qp.variable("x", 60, lb=-0.3, ub=0.3); qp.minimize(sqnorm(A @ x - 1)); qp.subject_to(x.sum() <= 1)
first = qp.solve(sys.argv[1]).x
bad = []
def run():
    for _ in range(40):
        s = qp.solve(sys.argv[1])
        if not s.is_optimal or np.abs(s.x - first).max() > MID.atol:
            bad.append(s.status)
ts = [threading.Thread(target=run) for _ in range(3)]
[t.start() for t in ts]; [t.join() for t in ts]
print("bad", len(bad))
"""


@pytest.mark.parametrize("solver", ["osqp", "casadi:osqp"])
def test_threads_solving_one_problem_share_its_warm_start_session_in_turn(solver):
    """Three threads warm-starting one OSQP session crashed the process (SIGSEGV); now they take turns."""
    if solver not in {s.name for s in available_solvers()}:
        pytest.skip(f"{solver} is not installed")
    env = {**os.environ, "PYTHONPATH": _SRC}
    out = subprocess.run([sys.executable, "-c", _TWO_SOLVERS, solver], capture_output=True, text=True, env=env,
                         timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["bad", "0"]


def _mixed_answers(qp, write, gap, solves=600):
    """Solve ``solves`` times while another thread calls ``write(k)`` for k = 1, 2, ...; every write describes a
    program with x* = (k, k), so an answer with x0 != x1, sol[gap] != 0 or q0 != q1 mixes two writes."""
    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    done = threading.Event()

    def writer():
        k = 0
        while not done.is_set():
            k += 1
            write(float(k))

    th = threading.Thread(target=writer)
    th.start()
    mixed = []
    try:
        for _ in range(solves):
            s = qp.solve("clarabel")
            g = s[gap]
            if not s.is_optimal or abs(s.x[0] - s.x[1]) > MID.atol or np.abs(g).max() > MID.atol \
                    or s.program.q[0] != s.program.q[1]:
                mixed.append((s.status.value, s.x.tolist(), g.tolist(), s.program.q.tolist()))
    finally:
        done.set()
        th.join()
        sys.setswitchinterval(old)
    return mixed


def test_an_update_in_another_thread_is_seen_whole_by_a_solve_and_by_its_answer():
    """Every update sets a == b, so every answer has x = (a, a) and sol[x - a] = 0 with ITS a, never a mix."""
    qp = QP()
    x = qp.variable("x", 2)
    a, b = qp.parameter("a", (), 0.0), qp.parameter("b", (), 0.0)
    qp.minimize(sqnorm(x[0] - a) + sqnorm(x[1] - b))
    qp.solve("clarabel")
    assert _mixed_answers(qp, lambda k: qp.update(a=k, b=k), x - a) == []


def test_a_parameter_value_set_in_another_thread_is_seen_whole_by_a_solve_and_by_its_answer():
    """``t.value = [k, k]`` while another thread solves: x = t and sol[x - t] = 0 with the solve's own t."""
    qp = QP()
    x = qp.variable("x", 2)
    t = qp.parameter("t", 2, [0.0, 0.0])
    qp.minimize(sqnorm(x - t))
    qp.solve("clarabel")

    def write(k):
        t.value = [k, k]

    assert _mixed_answers(qp, write, x - t) == []


def test_a_forked_child_solves_a_problem_whose_lock_a_parent_thread_held():
    """The child of a fork made while another thread holds the problem's lock gets a free lock (no deadlock)."""
    if not hasattr(os, "fork"):
        pytest.skip("no fork on this platform")
    code = """
import os, threading
import numpy as np
from qpcontrol import QP, sqnorm
qp = QP(); x = qp.variable("x", 2); qp.minimize(sqnorm(x - np.array([1.0, 2.0])))
held, release = threading.Event(), threading.Event()
def hold():
    with qp._lock:
        held.set(); release.wait()
t = threading.Thread(target=hold); t.start(); held.wait()
pid = os.fork()
if pid == 0:
    ok = np.allclose(qp.solve("clarabel").x, [1.0, 2.0], atol=1e-6)
    os._exit(0 if ok else 3)
release.set(); t.join()
_, status = os.waitpid(pid, 0)
print("child", os.waitstatus_to_exitcode(status))
"""
    env = {**os.environ, "PYTHONPATH": _SRC}
    out = subprocess.run([sys.executable, "-W", "ignore::DeprecationWarning", "-c", code], capture_output=True,
                         text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split() == ["child", "0"]

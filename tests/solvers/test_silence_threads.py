"""Solving from many threads leaves the process's streams alone (issue 17).

Ground truth: the numbered lines another thread wrote (through a logging handler on ``sys.stderr``, with
``print`` on ``sys.stdout`` and with ``os.write`` on fds 1 and 2) are all in the child process's output,
exactly once (in order on stderr, which is never captured); fds 1 and 2 are the same files before and after (``os.fstat``); nothing else was
printed (no qpOASES banner).  A fresh process, so the streams are the interpreter's own, not pytest's.
Also issue 18's item: under ``-W error`` interpreter exit after the solve paths that used to pool temporary
files reports no ``ResourceWarning``.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from qpcontrol import available_solvers

# the five and casadi:osqp (polish on: its C print is kept off by the adapter, no fd is captured)
_THREADED = ("osqp", "clarabel", "daqp", "casadi:qpoases", "highs", "casadi:osqp")
_WORKERS, _SOLVES, _LINES = 8, 200, 3000

_SCRIPT = f"""
import logging, os, sys, threading
import numpy as np
from qpcontrol import QP, between, sqnorm

SOLVERS = {_THREADED!r}
before = [os.fstat(fd) for fd in (1, 2)]


class CurrentStderr(logging.StreamHandler):
    # resolves sys.stderr at each record, as logging's last-resort handler does
    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass


log = logging.getLogger("host")
log.addHandler(CurrentStderr())
log.setLevel(logging.INFO)
log.propagate = False
stop = threading.Event()
failures = []


def chatter():
    for i in range({_LINES}):
        log.info("log line %d", i)
        print(f"print line {{i}}", flush=True)
        os.write(1, f"fd1 line {{i}}\\n".encode())
        os.write(2, f"fd2 line {{i}}\\n".encode())


def worker(k):
    target = np.array([1.0, -2.0, 0.5]) + k
    try:
        for i in range({_SOLVES}):
            solver = SOLVERS[(k + i) % len(SOLVERS)]
            qp = QP()  # a new problem each time: casadi:qpoases builds (and prints its banner) every time
            x = qp.variable("x", 3)
            qp.minimize(sqnorm(x - target))
            qp.subject_to(between(-1.0, np.array([[1.0, 1.0, 0.0]]) @ x, 1.0))
            # every other problem has no active constraint: OSQP's polish would print there (casadi:osqp from C)
            qp.subject_to(x <= (0.8 if i % 2 else 50.0))
            sol = qp.solve(solver)
            if not sol.is_optimal:
                failures.append((solver, sol.status))
    except BaseException as exc:
        failures.append(repr(exc))


talker = threading.Thread(target=chatter)
workers = [threading.Thread(target=worker, args=(k,)) for k in range({_WORKERS})]
talker.start()
for w in workers:
    w.start()
for w in workers:
    w.join()
talker.join()
after = [os.fstat(fd) for fd in (1, 2)]
same = all((a.st_ino, a.st_dev) == (b.st_ino, b.st_dev) for a, b in zip(before, after))
same = same and sys.stdout is sys.__stdout__ and sys.stderr is sys.__stderr__
print("streams unchanged" if same else f"streams moved: {{before}} -> {{after}}", flush=True)
print("failures:", failures, flush=True)
"""


def _numbered(text: str, label: str) -> list[int]:
    return [int(line.rsplit(" ", 1)[1]) for line in text.splitlines() if line.startswith(label + " line ")]


@pytest.mark.skipif(not set(_THREADED) <= {s.name for s in available_solvers()},
                    reason="needs osqp, clarabel, daqp, casadi:qpoases, highs and casadi:osqp")
def test_threads_solving_lose_no_line_and_leave_fds_1_and_2_alone():
    out = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "streams unchanged" in out.stdout, out.stdout[-2000:]
    assert "failures: []" in out.stdout, out.stdout[-2000:]
    expected = list(range(_LINES))
    assert _numbered(out.stderr, "log") == expected
    assert _numbered(out.stderr, "fd2") == expected
    # no fd is captured for these solvers: every stdout line exactly once, whole (order across threads is free)
    assert sorted(_numbered(out.stdout, "print")) == expected
    assert sorted(_numbered(out.stdout, "fd1")) == expected
    rest = [line for line in out.stdout.splitlines()
            if not line.startswith(("print line ", "fd1 line ", "streams unchanged", "failures: "))]
    assert rest == [], rest[:20]  # nothing else on stdout: in particular no qpOASES banner, no OSQP message
    rest = [line for line in out.stderr.splitlines() if not line.startswith(("log line ", "fd2 line "))]
    assert rest == [], rest[:20]


_EXIT_SCRIPT = """
import numpy as np
from qpcontrol import QP, between, sqnorm
from qpcontrol.laws.lqg import LQLimits, LQProblem, mpc
from qpcontrol.laws.ik.hierarchical import HierarchyLevel, solve_hierarchical
rng = np.random.default_rng(3)
{body}
"""


def _exit_warnings(body: str) -> str:
    out = subprocess.run([sys.executable, "-W", "error", "-c", _EXIT_SCRIPT.format(body=body)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    return out.stdout + out.stderr


_EXIT_BODIES = {
    "casadi:qpoases": """
qp = QP()
x = qp.variable("x", 3)
qp.minimize(sqnorm(x - np.array([1.0, -2.0, 0.5])))
qp.subject_to(x <= 0.8)
assert qp.solve("casadi:qpoases").is_optimal
""",
    "mpc": """
n, m, T = 3, 1, 10
p = LQProblem(A=[np.eye(n) + 0.1 * rng.standard_normal((n, n)) for _ in range(T)], a=np.zeros((T, n)),
              B=rng.standard_normal((T, n, m)), r=np.zeros((T + 1, n)),
              R=[np.eye(n)] * (T + 1), H=[np.eye(m)] * T)
assert mpc(p, rng.standard_normal(n), 3, LQLimits(u_min=-0.3, u_max=0.3), horizon=5).ok
""",
    "solve_hierarchical": """
levels = [HierarchyLevel(rng.standard_normal((2, 5)), rng.standard_normal(2)),
          HierarchyLevel(rng.standard_normal((3, 5)), rng.standard_normal(3))]
solve_hierarchical(levels, "osqp")
""",
}


@pytest.mark.parametrize("case", sorted(_EXIT_BODIES))
def test_interpreter_exit_after_a_solve_path_warns_of_no_unclosed_file(case):
    assert _exit_warnings(_EXIT_BODIES[case]) == ""

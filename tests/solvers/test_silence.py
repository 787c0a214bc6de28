"""A plain solve prints nothing: C-level banners and messages are kept off file descriptors 1 and 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from qpcontrol import QP, between, sqnorm

from ..conftest import QP_SOLVERS

_SCRIPT = """
import numpy as np
from qpcontrol import QP, available_solvers, between, sqnorm
qp = QP()
x = qp.variable("x", 3)
qp.minimize(sqnorm(x - np.array([1.0, -2.0, 0.5])))
qp.subject_to(between(-1.0, np.array([[1.0, 1.0, 0.0]]) @ x, 1.0))
qp.subject_to(x <= 0.8)
loose = QP()  # no constraint active at the optimum: OSQP's polish has nothing to do (and says so)
y = loose.variable("y", 2)
loose.minimize(sqnorm(y - 1.0))
loose.subject_to(y <= 5.0)
for s in available_solvers("inequality"):
    assert qp.solve(s.name).is_optimal, s.name
    assert qp.solve(s.name).is_optimal, s.name  # the re-solve too
    assert loose.solve(s.name).is_optimal, s.name
"""


def test_fresh_process_solving_on_every_solver_prints_nothing():
    out = subprocess.run([sys.executable, "-c", _SCRIPT], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "" and out.stderr == "", (out.stdout + out.stderr)[:2000]


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_solve_prints_nothing(solver, capfd):
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - 1.0))
    qp.subject_to(between(-0.5, np.ones((1, 2)) @ x, 0.5))
    assert qp.solve(solver).is_optimal
    assert qp.solve(solver, warm_start=False).is_optimal
    out, err = capfd.readouterr()
    assert out == "" and err == ""


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_a_failing_solve_prints_nothing_either(solver, capfd):
    """Three independent equalities on two variables: no point; CasADi's NLP plugins warn "NLP is
    overconstrained" through Python's sys.stderr at the call, which must reach the log, not the caller."""
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(np.array([[1.0, 1.0], [1.0, -1.0], [1.0, 0.0]]) @ x == np.array([1.0, 0.0, 0.75]))
    sol = qp.solve(solver)
    assert not sol.is_optimal, (solver, sol.status)
    out, err = capfd.readouterr()
    assert out == "" and err == "", (solver, out + err)

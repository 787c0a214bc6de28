"""A pickled or copied answer evaluates expressions at the parameter values of its own solve (the reviewer's r20).

Ground truth: min |x - c|^2 s.t. -1 <= x <= 1 has x* = clip(c, -1, 1), so sol[x + c] = clip(c) + c at that
solve's c, whatever the problem's parameters hold when the copy is read.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest

from qpcontrol import QP, between, sqnorm
from qpcontrol.solvers import solver_tolerance


def _problem():
    qp = QP()
    x = qp.variable("x", 2)
    c = qp.parameter("c", 2, [0.5, 3.0])
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1, x, 1))
    return qp, x


def _want(c):
    c = np.asarray(c, dtype=float)
    return np.clip(c, -1, 1) + c


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_answer_reads_its_own_solves_values(how):
    qp, x = _problem()
    tol = solver_tolerance("clarabel").atol
    sol = qp.solve("clarabel")
    kept = pickle.loads(pickle.dumps(sol)) if how == "pickle" else copy.deepcopy(sol)
    qp.update(c=np.array([9.0, 9.0]))
    for s in (sol, kept):
        assert np.abs(s[x + 2.0 * qp.parameters["c"] - qp.parameters["c"]] - _want([0.5, 3.0])).max() <= 2 * tol


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copied_loop_answer_reads_its_own_steps_values(how):
    qp, x = _problem()
    c = qp.parameters["c"]
    tol = solver_tolerance("daqp").atol
    with qp.loop("daqp") as loop:
        a = loop.step(c=np.array([0.2, -3.0]))
        kept = pickle.loads(pickle.dumps(a)) if how == "pickle" else copy.deepcopy(a)
        loop.step(c=np.array([5.0, 5.0]))
        for s in (a, kept):
            assert np.abs(s[x + c] - _want([0.2, -3.0])).max() <= 2 * tol

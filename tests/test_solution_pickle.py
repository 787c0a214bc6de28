"""A Solution pickles for every solver: the answer survives, the solver session does not."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from qpcontrol import QP, available_solvers, sqnorm
from qpcontrol.solution import RESIDUAL_KEYS

SOLVERS = [s.name for s in available_solvers()]
_INEQ = {s.name for s in available_solvers("inequality")}


def _solve(name):
    qp = QP()
    x = qp.variable("x", 3)
    c = np.array([1.0, -1.0, 2.0])
    qp.minimize(sqnorm(x - c))
    if name in _INEQ:
        qp.subject_to(x >= 0.0, name="nonneg")
    else:
        qp.subject_to(x[0] == 0.5, name="pin")
    return qp, x, qp.solve(name)


@pytest.mark.parametrize("name", SOLVERS)
def test_solution_round_trips_through_pickle(name):
    qp, x, sol = _solve(name)
    assert sol.is_optimal
    back = pickle.loads(pickle.dumps(sol))
    assert back.session is None
    assert back.status == sol.status and back.raw_status == sol.raw_status
    np.testing.assert_array_equal(back.x, sol.x)
    for key in RESIDUAL_KEYS:
        assert back.residuals[key] == sol.residuals[key] or (np.isnan(back.residuals[key]) and np.isnan(sol.residuals[key]))
    assert back.objective == sol.objective
    np.testing.assert_array_equal(back[x], sol[x])  # the evaluator survives: sol[x] still answers
    constraint = "nonneg" if name in _INEQ else "pin"
    np.testing.assert_array_equal(back.dual(constraint), sol.dual(constraint))
    # the original keeps its session: a warm re-solve still works and agrees
    assert qp.solve(name).is_optimal


def test_unpicklable_extras_are_dropped_and_named():
    _, _, sol = _solve("clarabel")
    sol.extras["handle"] = lambda: None  # a local lambda does not pickle
    back = pickle.loads(pickle.dumps(sol))
    assert "handle" not in back.extras and back.extras["unpicklable"] == ["handle"]
    assert "handle" in sol.extras  # pickling changed nothing on the original

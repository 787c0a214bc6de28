"""The LP checks that classify a failed solve prove what they claim, at the data's own scale."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, Status, between, sqnorm
from qpcontrol.solvers.classify import has_descent_ray, is_feasible

from ..conftest import QP_SOLVERS


def test_nearly_singular_but_feasible_rows_are_not_called_infeasible():
    # rows (1, 0, 0) and (1, 1e-12, 0) with right-hand side (0, 1): feasible at x = (0, 1e12, 0)
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x))
    qp.subject_to(np.array([[1.0, 0, 0], [1.0, 1e-12, 0]]) @ x == np.array([0.0, 1.0]))
    assert is_feasible(qp.compile()) is True
    assert qp.solve("kkt").is_optimal  # the exact KKT solve finds the point


def test_tiny_curvature_is_not_an_unbounded_ray():
    # min 1e-10 x^2 - x: bounded, minimiser 5e9 (HiGHS' equality P d = 0 holds at its tolerance for |d| <= 500)
    qp = QP()
    x = qp.variable("x", 1)
    qp.minimize(sqnorm(x, 1e-10) - np.ones(1) @ x)
    assert has_descent_ray(qp.compile()) is not True
    sol = qp.solve("clarabel")
    assert sol.is_optimal and sol[x][0] == pytest.approx(5e9, rel=1e-6)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_no_solver_claims_a_tiny_curvature_problem_unbounded(solver):
    qp = QP()
    x = qp.variable("x", 1)
    qp.minimize(sqnorm(x, 1e-10) - np.ones(1) @ x)
    assert qp.solve(solver).status != Status.UNBOUNDED


def test_true_infeasibility_and_unboundedness_are_still_proved():
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(between(3.0, np.ones((1, 2)) @ x, np.inf))
    qp.subject_to(np.ones((1, 2)) @ x <= 0.0)
    assert is_feasible(qp.compile()) is False
    ray = QP()
    y = ray.variable("y", 2)
    ray.minimize(sqnorm(np.array([[1.0, -1.0]]) @ y) - np.array([1.0, 1.0]) @ y)
    assert has_descent_ray(ray.compile()) is True

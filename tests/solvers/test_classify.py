"""The LP checks that classify a failed solve prove what they claim, at the data's own scale."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, Status, between, build_lq_qp, sqnorm
from qpcontrol.solvers.classify import has_descent_ray, is_feasible
from qpcontrol.tolerances import EXACT

from ..conftest import QP_SOLVERS
from ..laws.lqg.problems import random_problem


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


def test_the_lq_qps_equality_rows_are_decided_feasible_and_bounded(rng):
    # T = 400: 6412 variables, 4812 equality rows. Each row given as two opposite inequalities (the form before)
    # left HiGHS undecided ("not set"); as one ranged row it is decided. Ground truth: the controls
    # u = 0 rolled out through the dynamics by numpy is a feasible point (the rows' residual at it is
    # round-off), and the objective is bounded below on the feasible set (x is affine in u there, H_t is
    # positive definite).
    problem = random_problem(rng, n=12, m=4, T=400)
    x0 = rng.standard_normal(12)
    prog = build_lq_qp(problem, x0).compile()
    assert prog.m == 4812 and not prog.has_inequalities
    x, parts = x0, []
    for t in range(400):
        parts += [x, np.zeros(4)]
        x = problem.A[t] @ x + problem.a[t]
    point = np.concatenate(parts + [x])  # the stagewise order x0 u0 x1 u1 ... xT
    assert np.max(np.abs(prog.C @ point - prog.l)) <= EXACT.atol * max(1.0, np.max(np.abs(point)))
    assert is_feasible(prog) is True
    assert has_descent_ray(prog) is False

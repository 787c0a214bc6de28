"""The optimality checker is falsifiable: perturbing the point, flipping a multiplier or dropping r is caught."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, sqnorm
import dataclasses

from qpcontrol.solution import accepted, residuals
from qpcontrol.tolerances import EXACT
from qpcontrol.tolerances import SOLVER_EPS


@pytest.fixture
def solved():
    qp = QP()
    x = qp.variable("x", 3, lb=-1.0)
    qp.minimize(sqnorm(x - np.array([2.0, -3.0, 0.5])) + 10.0)
    qp.subject_to(np.array([[1.0, 1.0, 1.0]]) @ x <= 1.0, name="budget")
    sol = qp.solve("quadprog")
    assert accepted(sol.residuals, SOLVER_EPS)
    return sol


def test_perturbed_point_fails(solved):
    prog = solved.program
    eps = 10 * SOLVER_EPS
    moved = residuals(prog, solved.x + eps * np.array([1.0, -1.0, 1.0]), solved.y, solved.z)
    assert not accepted(moved, SOLVER_EPS)


def test_flipped_multiplier_fails(solved):
    prog = solved.program
    assert np.abs(solved.y).max() > 0.1  # the budget row is active
    flipped = residuals(prog, solved.x, -solved.y, solved.z)
    assert not accepted(flipped, SOLVER_EPS)
    assert flipped["dual_sign"] > 0.1 or flipped["dual"] > 0.1


def test_objective_includes_the_constant_and_dropping_it_is_caught(solved):
    target = np.array([2.0, -3.0, 0.5])
    by_hand = float(np.sum((solved.x - target) ** 2) + 10.0)  # the user's expression, evaluated in numpy
    assert solved.objective == pytest.approx(by_hand, rel=EXACT.rtol, abs=EXACT.atol)
    dropped = dataclasses.replace(solved.program, r=0.0)
    assert abs(dropped.objective(solved.x) - by_hand) > 1.0


def test_missing_multipliers_are_not_accepted(solved):
    assert not accepted(residuals(solved.program, solved.x, None, None))

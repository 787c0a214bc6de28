"""Errors say what is wrong and where (tester9 defects 11, 12): a bound's shape names its constraint; an overflow
in large data is the typed ``InputError`` naming the field, with no numpy warning (pytest runs with
``filterwarnings = error``, so a warning would be the exception instead).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from qpcontrol import QP, between, sqnorm
from qpcontrol.exceptions import DimensionError, InputError


def test_a_bound_of_the_wrong_shape_names_its_constraint():
    qp = QP()
    x = qp.variable("x", 5)
    with pytest.raises(DimensionError, match=r"constraint 'r': a bound of shape \(5,\) does not match the expression "
                                             r"of shape \(3,\)"):
        qp.subject_to(between(np.zeros(5), x[:3], 1), name="r")
    with pytest.raises(DimensionError, match=r"constraint 'c0': a bound of shape \(2,\)"):
        qp.subject_to(x[:3] <= np.ones(2))
    with pytest.raises(DimensionError, match=r"constraint 'y.bounds': a bound of shape \(4,\)"):
        qp.variable("y", 3, lb=np.zeros(4))
    assert qp.constraints == [] and list(qp.variables) == ["x"]


@pytest.mark.parametrize("when", ["built", "updated"])
def test_an_overflow_in_large_parameters_is_the_typed_error_and_no_warning(when):
    qp = QP()
    x = qp.variable("x", 2)
    s = qp.parameter("s", (), 1e200 if when == "built" else 1.0)
    A = qp.parameter("A", (2, 2), np.eye(2))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qp.minimize(sqnorm((A * s) @ x * s - 1) + sqnorm(x))
        if when == "updated":
            qp.solve("clarabel")
            qp.update(s=1e200)
        with pytest.raises(InputError, match="`P` has non-finite entries"):
            qp.solve("clarabel")
        with pytest.raises(InputError, match="`P` has non-finite entries"):
            qp.compile(replay=False)


def test_a_convex_badly_scaled_problem_is_a_solver_error_for_osqp_not_non_convex():
    """P = 2 (s^2 A'A + I) is a sum of squares (eigenvalues 1e133 .. 6e148 > 0): OSQP's setup failing on it is a
    numerical failure, reported as a status with no answer, never a claim that P is not PSD (tester9 defect 6)."""
    from qpcontrol.solution import Status

    A = np.random.default_rng(1).standard_normal((3, 4))
    qp = QP()
    x = qp.variable("x", 4, lb=-3, ub=3)
    qp.minimize(sqnorm((A * 1e74) @ x - 1) + sqnorm(x))
    assert np.linalg.eigvalsh(qp.compile().P.toarray())[0] > 0  # the ground truth: convex
    sol = qp.solve("osqp")
    assert sol.status is Status.SOLVER_ERROR and sol.x is None
    assert "badly scaled" in sol.message and "convexity" not in sol.message


def test_a_vouched_for_indefinite_weight_is_still_non_convex_for_osqp():
    from qpcontrol import NonConvexError

    qp = QP()
    x = qp.variable("x", 2, lb=-1, ub=1)
    qp.minimize(sqnorm(x, np.diag([1.0, -1.0]), convexity="trust"))
    with pytest.raises(NonConvexError, match="P not positive semidefinite"):
        qp.solve("osqp")

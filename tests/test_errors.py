"""Bad input gets a clear error naming the argument, and changes nothing."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol import (
    between, QP, DimensionError, InputError, NonConvexError, SolverCapabilityError, SolverNotAvailable, quad, sqnorm,
)
from qpcontrol.qp import apply
from qpcontrol.tolerances import EXACT, HIGH


def _qp():
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x - 1.0))
    return qp, x


def _fresh_result():
    qp, x = _qp()
    return qp.solve("clarabel")[x]


def test_non_symmetric_weight_named_and_input_unchanged():
    qp, x = _qp()
    W = np.eye(3)
    W[0, 1] = 1.0
    before = W.copy()
    with pytest.raises(InputError, match=r"tracking.*symmetric"):
        sqnorm(x, W, name="tracking")
    np.testing.assert_array_equal(W, before)


def test_indefinite_weight_is_non_convex():
    qp, x = _qp()
    with pytest.raises(NonConvexError, match=r"quad term|smallest eigenvalue"):
        quad(x, np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(NonConvexError, match="non-convex"):
        -sqnorm(x)


def test_psd_with_round_off_is_accepted():
    v = np.array([1.0, 2.0, 3.0])
    W = np.outer(v, v) - 1e-14 * np.eye(3)  # lambda_min ~ -1e-14
    qp, x = _qp()
    quad(x, W)


def test_nan_weight_and_bad_shapes():
    qp, x = _qp()
    with pytest.raises(InputError, match="NaN"):
        sqnorm(x, np.array([1.0, np.nan, 1.0]))
    with pytest.raises(DimensionError, match=r"\(3, 3\)"):
        sqnorm(x, np.eye(2))


def test_lo_greater_than_hi_rejected_and_problem_unchanged():
    qp, x = _qp()
    with pytest.raises(InputError, match=r"lo > hi at index 1"):
        qp.subject_to(between(np.array([0.0, 2.0, 0.0]), x, np.array([1.0, 1.0, 1.0])))
    assert qp.constraints == []
    np.testing.assert_allclose(qp.solve("clarabel")[x], _fresh_result(), atol=10 * EXACT.atol)


def test_wrong_side_infinite_bound_rejected():
    qp, x = _qp()
    with pytest.raises(InputError, match=r"\+inf"):
        qp.subject_to(x >= np.inf)


def test_unknown_solver_lists_installed():
    qp, x = _qp()
    with pytest.raises(SolverNotAvailable, match=r"'ideal' is unknown; installed solvers: \[.*osqp"):
        qp.solve("ideal")


def test_nlp_given_to_qp_solver():
    qp = QP()
    q = qp.variable("q", 2)
    z = ca.SX.sym("z", 2)
    f = ca.Function("f", [z], [ca.sin(z)])
    qp.minimize(sqnorm(apply(f, q) - 0.5))
    with pytest.raises(SolverCapabilityError, match=r"casadi:ipopt"):
        qp.solve("osqp")


def test_empty_problem():
    with pytest.raises(InputError, match="empty"):
        QP().compile()


def test_duplicate_names_and_foreign_variables():
    qp, x = _qp()
    with pytest.raises(InputError, match="already exists"):
        qp.variable("x", 2)
    other = QP()
    y = other.variable("y", 3)
    with pytest.raises(InputError, match="does not belong"):
        qp.subject_to(y <= 1)


def test_bad_parameter_update_changes_nothing():
    qp = QP()
    x = qp.variable("x", 2)
    p = qp.parameter("p", 2, [1.0, 2.0])
    qp.minimize(sqnorm(x - p))
    with pytest.raises(DimensionError, match=r"parameter `p` has shape \(2,\)"):
        qp.update(p=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="NaN"):
        qp.update(p=[np.nan, 1.0])
    np.testing.assert_allclose(qp.solve("osqp")[x], [1.0, 2.0], atol=HIGH.atol)


def test_invalid_solver_option_is_an_input_error():
    qp, x = _qp()
    with pytest.raises(InputError, match=r"OSQP.*warm_start_typo"):
        qp.solve("osqp", warm_start_typo=True)


def test_integer_data_is_cast():
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - np.array([3, 4])))
    qp.subject_to(np.array([[1, 1]]) @ x <= 5)
    a = qp.solve("quadprog")[x]
    np.testing.assert_allclose(a, [2.0, 3.0], atol=EXACT.atol)

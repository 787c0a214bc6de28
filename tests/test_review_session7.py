"""Session 7's tester sweep (items with no other home): raw numpy/Python exceptions became typed errors.

Each test fails on 2a1acda for the reason its docstring states.  Expected values are the rule itself (the
error type and the argument named) or an independent solve (numpy's least squares).
"""

from __future__ import annotations

import numpy as np
import pytest

import qpcontrol as q
from qpcontrol import QP, DimensionError, InputError, sqnorm
from qpcontrol.tolerances import HIGH


def _program():
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - 1.0))
    return qp.compile()


@pytest.mark.parametrize("call, pattern", [
    (lambda: q.solve("notaprogram", "clarabel"), r"`program` must be a QuadraticProgram or NonlinearProgram"),
    (lambda: q.solve(_program(), "osqp", settings=[1]), r"`settings` must be a dict"),
])
def test_solve_names_a_wrong_argument_instead_of_an_attribute_error(call, pattern):
    """Both raised AttributeError ('str' object has no attribute 'is_nonlinear'; 'list' ... 'items')."""
    with pytest.raises(InputError, match=pattern):
        call()


@pytest.mark.parametrize("call, name", [
    (lambda: q.quadratic_loss_minimizer([[1, 2], [3]], [0, 0], np.eye(2), np.eye(2)), "J"),
    (lambda: q.regularized_ik([[1, 2], [3]], [0, 0], np.eye(2), np.eye(2)), "J"),
])
def test_ragged_lists_are_a_dimension_error_naming_the_argument(call, name):
    """numpy's 'inhomogeneous shape' ValueError reached the caller (LQProblem already named the argument)."""
    with pytest.raises(DimensionError, match=rf"`{name}` must be a numeric array with rows of equal length"):
        call()


def test_a_ragged_constant_in_an_expression_is_a_dimension_error():
    qp = QP()
    x = qp.variable("x", 2)
    with pytest.raises(DimensionError, match="rectangular array"):
        [[1.0, 2.0], [3.0]] @ x
    A = np.array([[1.0, 2.0], [3.0, 4.0]])  # the builder is unchanged: a valid objective still solves
    qp.minimize(sqnorm(A @ x - np.array([1.0, 0.0])))
    np.testing.assert_allclose(qp.solve("clarabel")[x], np.linalg.lstsq(A, [1.0, 0.0], rcond=None)[0],
                               atol=HIGH.atol)


def test_osqp_on_a_trusted_indefinite_P_says_non_convex_not_invalid_settings():
    """The caller vouched for P (convexity='trust'); OSQP's failed factorisation read 'invalid OSQP settings {...}'."""
    import scipy.sparse as sp

    from qpcontrol import NonConvexError

    prog = q.QuadraticProgram(variables={"x": np.arange(2)}, constraints={}, P=sp.csc_matrix(np.diag([1.0, -1.0])),
                              q=np.array([0.0, 1.0]), C=sp.csc_matrix((0, 2)), l=np.zeros(0), u=np.zeros(0),
                              lb=-np.ones(2), ub=np.ones(2), convexity="trust")
    with pytest.raises(NonConvexError, match=r"P not positive semidefinite .*convexity='trust'") as info:
        q.solve(prog, "osqp")
    assert "invalid OSQP settings" not in str(info.value)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_riccati_losing_precision_on_convex_data_is_a_solver_failure(backend):
    """A = 1e30 I, B = 1e-30: S_t = H + B'VB loses positive definiteness to round-off (V ~ 1e120); the data are
    convex (H = I, R = I), so NonConvexError ('impossible for valid data', its docstring said) was wrong."""
    from qpcontrol import NonConvexError, SolverFailed, SolverNotAvailable

    p = q.LQProblem(1e30 * np.eye(3), np.zeros(3), 1e-30 * np.ones((3, 2)), np.eye(3), np.zeros(3), np.eye(2), T=50)
    try:
        q.riccati(p, backend=backend)
    except SolverNotAvailable as exc:
        pytest.skip(f"compiled backend not available here: {exc}")
    except SolverFailed as exc:
        assert not isinstance(exc, NonConvexError) and "round-off at stage t = 47" in str(exc)
    else:
        pytest.fail("riccati returned a result from a recursion float64 cannot carry")


@pytest.mark.parametrize("call, exc, pattern", [
    (lambda: q.eps_schedule("notes", 2.5), InputError, r"`m` \(the number of tasks\) must be an integer >= 1; got 2\.5"),
    (lambda: q.eps_schedule("notes", -1), InputError, r"`m` .* got -1"),  # was an empty schedule
    (lambda: q.eps_schedule("notes", True), InputError, r"`m` .* got True"),
    (lambda: q.ridge_regression(np.eye(2), np.ones(2), True), InputError, r"`lam` must be a positive number; got True"),
    (lambda: q.ridge_regression(np.eye(2), np.ones(2), np.array([0.1])), InputError, r"`lam` .*shape \(1,\)"),
    (lambda: q.Gaussian(np.zeros(0), np.zeros((0, 0))), DimensionError, r"`mean` must have at least one entry"),
    (lambda: q.LQProblem(np.eye(2), np.zeros(2), np.ones((2, 1)), np.eye(2), np.zeros(2), np.eye(1), T=10**12),
     InputError, r"`T` = 1000000000000 stages do not fit in memory"),  # was a raw MemoryError
])
def test_small_bad_values_are_refused_by_name(call, exc, pattern):
    with pytest.raises(exc, match=pattern):
        call()


def test_valid_neighbours_of_the_refused_values_still_work():
    p, pw = q.eps_schedule("notes", 3)
    np.testing.assert_array_equal(p, [2.0, 1.0, 0.0])  # p_i = m - i (after eq. 94)
    assert pw == 0.0
    X, y, lam = np.array([[1.0, 0.0], [0.5, 1.0], [0.0, 2.0]]), np.array([1.0, 0.5, -1.0]), 0.1
    ref = np.linalg.lstsq(np.vstack([X, np.sqrt(lam) * np.eye(2)]), np.r_[y, 0.0, 0.0], rcond=None)[0]
    np.testing.assert_allclose(q.ridge_regression(X, y, np.float64(lam)), ref, rtol=HIGH.rtol)


def test_warm_start_must_be_a_bool():
    """solve(warm_start='yes') was accepted (a truthy string)."""
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - 1.0))
    with pytest.raises(InputError, match=r"`warm_start` must be True or False; got 'yes'"):
        qp.solve("clarabel", warm_start="yes")
    np.testing.assert_allclose(qp.solve("clarabel", warm_start=False)[x], [1.0, 1.0], atol=HIGH.atol)

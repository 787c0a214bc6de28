"""Failure is never mistaken for an answer, and no comparison is ever lost (issue: foundation redesign, part 3)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP, InputError, Status, UsageError, between, sqnorm
from qpcontrol.tolerances import EXACT, HIGH, MID

from ..conftest import QP_SOLVERS


def test_constraints_have_no_truth_value():
    qp = QP()
    x, y = qp.variable("x", 2), qp.variable("y", 2)
    with pytest.raises(UsageError, match="no truth value"):
        bool(x == y)
    with pytest.raises(UsageError, match="no truth value"):
        x in [y]  # noqa: B015 - the membership test itself must raise
    with pytest.raises(UsageError, match="between"):
        if x <= 1.0:
            pass


def test_chained_comparison_with_two_variables_is_refused_not_dropped():
    qp = QP()
    x, y = qp.variable("x", 2), qp.variable("y", 2)
    with pytest.raises(UsageError, match=r"between\(lo, e, hi\)"):
        qp.subject_to(0 <= x <= y)
    assert qp.constraints == []  # nothing half-added


def test_between_keeps_both_sides(rng):
    qp = QP()
    x, y = qp.variable("x", 2), qp.variable("y", 2)
    qp.minimize(sqnorm(x + 5.0) + sqnorm(y - 7.0))
    qp.subject_to(x >= 0, name="lower")
    qp.subject_to(between(-np.inf, x - y, 0.0), name="upper")
    sol = qp.solve("clarabel")
    assert sol.is_optimal
    np.testing.assert_allclose(sol[x], 0.0, atol=HIGH.atol)  # the lower side was kept
    np.testing.assert_allclose(sol[y], 7.0, atol=HIGH.atol)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_contradictory_bounds_from_two_calls_are_infeasible_and_named(solver):
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x))
    qp.subject_to(x >= 1.0)
    qp.subject_to(x[2] <= 0.0)
    sol = qp.solve(solver)
    assert sol.status == Status.INFEASIBLE
    assert "x[2]" in sol.message and "1 > upper bound 0" in sol.message
    assert sol.x is None and np.isnan(sol.objective)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_failed_solve_carries_no_number_that_looks_like_an_answer(solver):
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - 1.0))
    qp.subject_to(np.ones((1, 2)) @ x >= 3.0)
    qp.subject_to(np.ones((1, 2)) @ x <= 0.0)
    sol = qp.solve(solver)
    assert sol.status == Status.INFEASIBLE, sol.message
    assert sol.x is None and sol.y is None and sol.z is None and np.isnan(sol.objective)
    with pytest.raises(Exception, match="infeasible") as info:
        sol[x]
    assert type(info.value).__name__ == "InfeasibleProblem"


def test_failed_point_does_not_warm_start_the_next_solve():
    qp = QP()
    x = qp.variable("x", 2)
    hi = qp.parameter("hi", 1, [-1.0])
    qp.minimize(sqnorm(x - 1.0))
    qp.subject_to(np.ones((1, 2)) @ x >= 0.0)
    qp.subject_to(np.ones((1, 2)) @ x <= hi)
    assert qp.solve("osqp").status == Status.INFEASIBLE
    assert qp._sessions["osqp"]["x"] is None  # OSQP's infeasible iterate is not kept
    qp.update(hi=[1.0])
    sol = qp.solve("osqp")
    assert sol.is_optimal
    np.testing.assert_allclose(sol[x], [0.5, 0.5], atol=10 * HIGH.atol)


def test_solution_is_a_snapshot_of_its_solve():
    qp = QP()
    x = qp.variable("x", 2)
    t = qp.parameter("t", 2, [1.0, 2.0])
    qp.minimize(sqnorm(x - t) + sqnorm(x))
    first = qp.solve("clarabel")
    qp.update(t=[5.0, 6.0])
    # the closed form of min |x - t|^2 + |x|^2 is x = t / 2
    np.testing.assert_allclose(first[x], [0.5, 1.0], atol=100 * EXACT.atol)
    np.testing.assert_allclose(first.value(x - t), [-0.5, -1.0], atol=100 * EXACT.atol)  # with t of that solve
    assert first.objective == pytest.approx(2 * 0.25 + 2 * 1.0, abs=100 * EXACT.atol)
    assert first.value(qp.objective) == pytest.approx(first.objective, abs=100 * EXACT.atol)
    np.testing.assert_array_equal(t.value, [5.0, 6.0])  # the problem's value is untouched
    np.testing.assert_allclose(qp.solve("clarabel")[x], [2.5, 3.0], atol=100 * EXACT.atol)


def test_one_problems_update_does_not_invalidate_anothers_compile():
    a, b = QP(), QP()
    xa, xb = a.variable("x", 2), b.variable("x", 2)
    pa = a.parameter("t", 2, [1.0, 1.0])
    a.minimize(sqnorm(xa - pa))
    b.minimize(sqnorm(xb - 2.0))
    prog_b = b.compile()
    a.update(t=[3.0, 3.0])
    assert b.compile() is prog_b
    assert a.compile() is a.compile()


@pytest.mark.parametrize("bad, message", [
    (lambda x: sqnorm(x, np.eye(2) * (1 + 1j)), "real numeric data"),
    (lambda x: sp.csr_matrix(np.eye(2) * (1 + 1j)) @ x, "complex data"),
    (lambda x: sp.csr_matrix(np.array([[np.nan, 0.0], [0.0, 1.0]])) @ x, "NaN"),
    (lambda x: sqnorm(x, sp.csr_matrix(np.array([[np.inf, 0.0], [0.0, 1.0]]))), "infinite"),
    (lambda x: x + np.array([1j, 0.0]), "complex"),
])
def test_complex_and_non_finite_data_are_rejected(bad, message):
    qp = QP()
    x = qp.variable("x", 2)
    with pytest.raises(InputError, match=message):
        bad(x)


def test_parameters_reject_complex_values():
    qp = QP()
    with pytest.raises(InputError, match="real numeric"):
        qp.parameter("c", 2, [1j, 2.0])
    p = qp.parameter("p", 2, [1.0, 2.0])
    with pytest.raises(InputError, match="real numeric"):
        qp.update(p=[1j, 0.0])
    np.testing.assert_array_equal(p.value, [1.0, 2.0])


@pytest.mark.parametrize("shape", [2.7, True, "3", (2, 1.5), None])
def test_non_integer_sizes_are_rejected(shape):
    qp = QP()
    with pytest.raises(InputError, match="integer shape"):
        qp.variable("z", shape)
    assert qp.variables == {}


def test_numpy_integer_sizes_are_accepted():
    assert QP().variable("z", np.int64(3)).shape == (3,)
    assert QP().variable("z", (np.int32(2), 3)).shape == (2, 3)


def test_convexity_tolerance_is_relative_and_can_be_trusted(rng):
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    qp = QP()
    x = qp.variable("x", 4)
    for scale in (1e-12, 1.0, 1e12):  # round-off relative to the weight's own scale is accepted at any scale
        sqnorm(x, scale * (Q * np.array([-1e-12, 1.0, 2.0, 3.0])) @ Q.T)
    with pytest.raises(InputError, match="positive semidefinite"):  # a real negative direction, even if tiny
        sqnorm(x, 1e-12 * (Q * np.array([-1e-3, 1.0, 2.0, 3.0])) @ Q.T)
    roundoff = (Q * np.array([-1.3e-5, 1.0, 5.0, 10.8])) @ Q.T  # the Maros-Meszaros case: beyond the tier
    with pytest.raises(InputError, match="convexity='trust'"):
        sqnorm(x, roundoff)
    qp.minimize(sqnorm(x, roundoff, convexity="trust") + sqnorm(x - 1.0))
    sol = qp.solve("clarabel")
    assert sol.is_optimal  # our residual checks still certify the answer
    np.testing.assert_allclose(sol[x], np.linalg.solve(roundoff + np.eye(4), np.ones(4)), rtol=0, atol=HIGH.atol)


def test_sparse_weight_convexity_check_is_a_factorisation(rng):
    n = 3000
    W = sp.diags([np.full(n - 1, -1.0), np.full(n, 2.0), np.full(n - 1, -1.0)], [-1, 0, 1], format="csr")  # PSD
    qp = QP()
    x = qp.variable("x", n)
    sqnorm(x, W)
    with pytest.raises(InputError, match="positive semidefinite"):
        sqnorm(x, W - 0.01 * sp.identity(n))


def test_nlp_residuals_report_what_was_measured():
    import casadi as ca

    from qpcontrol.qp import apply

    q = ca.SX.sym("q", 2)
    phi = ca.Function("phi", [q], [ca.vertcat(ca.sin(q[0]), q[1] ** 3)])
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(apply(phi, x) - np.array([0.5, 0.1])) + sqnorm(x - 0.2))
    sol = qp.solve("casadi:ipopt")
    assert sol.is_optimal
    assert np.isnan(sol.residuals["gap"]) and np.isnan(sol.residuals["dual_sign"])  # not computed for an NLP
    assert sol.residuals["dual"] < 1e-6 and sol.residuals["primal"] == 0.0
    # stationarity by finite differences of the objective, independently of casadi's AD
    f = lambda z: float(np.sum((np.array([np.sin(z[0]), z[1] ** 3]) - [0.5, 0.1]) ** 2) + np.sum((z - 0.2) ** 2))  # noqa: E731
    h = 1e-6
    grad = [(f(sol[x] + h * e) - f(sol[x] - h * e)) / (2 * h) for e in np.eye(2)]
    np.testing.assert_allclose(grad, 0.0, atol=10 * HIGH.atol)
    assert EXACT.rtol < 1e-6


@pytest.mark.parametrize("w", [1e-4, 1e-6, 1e-10, 1e-150])
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_tiny_objective_scale_is_judged_like_unit_scale(solver, w):
    """Wrong points on small-scale data are rejected: the primal and dual residuals are scaled by the data's own
    magnitudes (no ``1 +``).  The gap keeps ``1 +`` (see qpcontrol.solution), so at w = 1e-6 an interior-point
    solver stopped by its absolute gap tolerance may leave an active bound 4e-5 inside: the bound asserted is the
    mid tier times 10 relative, where the unscaled check let errors of 0.02 to 2 through."""
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - np.array([1.0, -2.0]), w))
    qp.subject_to(x[0] <= 0.5)
    sol = qp.solve(solver)
    if sol.is_optimal:  # the answer is [0.5, -2] whatever w; a solver may also say it did not get there
        np.testing.assert_allclose(sol[x], [0.5, -2.0], rtol=10 * MID.rtol, atol=10 * MID.atol)
    else:
        assert sol.x is None and np.isnan(sol.objective)


def test_weight_parameter_is_checked_at_update_and_nothing_changes():
    qp = QP()
    x = qp.variable("x", 2)
    W = qp.parameter("W", (2, 2), np.eye(2))
    qp.minimize(sqnorm(x - 1.0, W))
    with pytest.raises(InputError, match="positive semidefinite"):
        qp.update(W=np.diag([1.0, -1.0]))
    np.testing.assert_array_equal(W.value, np.eye(2))
    np.testing.assert_allclose(qp.solve("clarabel")[x], [1.0, 1.0], atol=HIGH.atol)


def test_rejected_constraints_keep_their_names_and_nothing_is_added():
    qp = QP()
    x = qp.variable("x", 2)
    qp.subject_to(x <= 1.0, name="lim")
    a, b = x >= -1.0, x <= 2.0
    with pytest.raises(InputError, match="'lim' already exists"):
        qp.subject_to(a, name="lim")
    with pytest.raises(InputError, match="lo > hi"):
        qp.subject_to(b, between(2.0, x, 1.0))
    assert a.name is None and b.name is None and len(qp.constraints) == 1


def test_division_by_zero_is_refused():
    qp = QP()
    x = qp.variable("x", 2)
    with pytest.raises(InputError, match="division of an expression by zero"):
        x / np.array([1.0, 0.0])


def test_objectives_are_not_constraints_and_divide_only_by_numbers():
    qp = QP()
    x = qp.variable("x", 2)
    f = sqnorm(x)
    with pytest.raises(InputError, match="quadratic constraints are not supported"):
        f <= 1.0  # noqa: B015
    with pytest.raises(InputError, match="division of an objective by zero"):
        f / 0
    with pytest.raises(InputError, match="divided by a number"):
        f / "a"
    with pytest.raises(InputError, match="scaled by a number"):
        f * [1.0, 2.0]

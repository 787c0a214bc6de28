"""The general quadratic loss (seed eqs. 69-77) and ridge regression (section 3.2).

Ground truths: dense solves of the stationarity/KKT conditions with explicit numpy inverses,
central finite differences of the loss, numpy lstsq, numpy pinv; never the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import (
    DimensionError, InputError, NonConvexError, build_hard_constraint_qp, build_quadratic_loss_qp,
    build_ridge_regression_qp, hard_constraint_minimizer, quadratic_loss_forms, quadratic_loss_minimizer,
    ridge_regression, solver_tolerance,
)
from qpcontrol.exceptions import UnknownNameError
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, MID

from ..conftest import EQ_SOLVERS
from .ik import kkt_solve

inv = np.linalg.inv
SHAPES = [(2, 5), (5, 2), (3, 3)]


def _data(rng, d, n):
    return (rng.standard_normal((d, n)), rng.standard_normal(d), random_spd(rng, n), random_spd(rng, d),
            rng.standard_normal(n))


def loss(q, J, y, W, C, h):
    """Eq. (69) with the notes' squared norms, written out independently."""
    e = y - J @ q
    return q @ W @ q + e @ inv(C) @ e - 2 * h @ W @ q


def stationary_point(J, y, W, C, h):
    """Brute force: solve the stationarity condition (J'C^-1 J + W) q = J'C^-1 y + W h densely."""
    return np.linalg.solve(J.T @ inv(C) @ J + W, J.T @ inv(C) @ y + W @ h)


def eq75(J, y, W, h):
    """(75) with explicit inverses: J_W^# = W^-1 J'(J W^-1 J')^-1."""
    P = inv(W) @ J.T @ inv(J @ inv(W) @ J.T)
    return P @ y + (np.eye(J.shape[1]) - P @ J) @ h


def close(a, b, tol=EXACT, scale=1.0):
    np.testing.assert_allclose(a, b, rtol=tol.rtol * scale, atol=tol.atol * scale)


# --------------------------------------------------------------------------- (69)-(74)
@pytest.mark.parametrize("d,n", SHAPES, ids=lambda v: str(v))
def test_five_forms_equal_each_other_and_the_stationary_point(rng, d, n):
    J, y, W, C, h = _data(rng, d, n)
    ref = stationary_point(J, y, W, C, h)
    forms = quadratic_loss_forms(J, y, W, C, h)
    for key, q in forms.as_dict().items():
        close(q, ref)
        assert forms[key] is q
    close(quadratic_loss_minimizer(J, y, W, C, h), ref)
    # the minimum property of the convex loss: every perturbation raises L
    f0 = loss(ref, J, y, W, C, h)
    for _ in range(5):
        assert loss(ref + 1e-3 * rng.standard_normal(n), J, y, W, C, h) > f0


def test_printed_gradient_of_eq69_matches_finite_differences(rng):
    """dL/dq = 2 q'W - 2 (y - Jq)'C^-1 J - 2 h'W (the line after (69)); central differences are exact on a quadratic."""
    J, y, W, C, h = _data(rng, 3, 4)
    q = rng.standard_normal(4)
    grad = 2 * W @ q - 2 * J.T @ inv(C) @ (y - J @ q) - 2 * W @ h
    step = 1e-3
    fd = np.array([(loss(q + step * e, J, y, W, C, h) - loss(q - step * e, J, y, W, C, h)) / (2 * step)
                   for e in np.eye(4)])
    close(fd, grad, scale=1e3)  # round-off of L ~ 10 divided by 2e-3


def test_forms_keyed_70_to_74_only(rng):
    forms = quadratic_loss_forms(*_data(rng, 2, 3))
    with pytest.raises(UnknownNameError, match="'70' ... '74'"):
        forms["75"]


# --------------------------------------------------------------------------- limits (75), (76)
def test_limit_C_to_0_is_eq75_linearly(rng):
    """C = c C0, c -> 0 (J full row rank): q*(c) - q75 = -c W^-1 J' G^-1 C0 G^-1 (y - Jh) + O(c^2), G = J W^-1 J'."""
    J, y, W, C0, h = _data(rng, 2, 5)
    q75 = eq75(J, y, W, h)
    G = J @ inv(W) @ J.T
    kappa = np.linalg.norm(inv(W) @ J.T @ inv(G) @ C0 @ inv(G) @ (y - J @ h))
    cs = np.geomspace(1e-1, 1e-8, 8)
    errs = np.array([np.linalg.norm(quadratic_loss_minimizer(J, y, W, c * C0, h) - q75) for c in cs])
    assert np.all(np.diff(errs) < 0)
    # err/(c kappa) = 1 + O(c) (measured -36 c): first order with the derived constant at the two smallest c
    np.testing.assert_allclose(errs[-2:] / (cs[-2:] * kappa), 1.0, rtol=MID.rtol)


def test_limit_W_to_0_full_column_rank_is_left_inverse_and_ignores_h(rng):
    """W = w W0, w -> 0 needs J of full column rank (d >= n); the limit J_C^# y (corrected (12)) does not depend on h."""
    J, y, W0, C, h = _data(rng, 5, 2)
    JC = inv(J.T @ inv(C) @ J) @ J.T @ inv(C)
    q0 = JC @ y
    close((np.eye(2) - JC @ J) @ h, np.zeros(2))  # the "nullspace term" of the notes vanishes identically
    A0 = J.T @ inv(C) @ J
    kappa = np.linalg.norm(inv(A0) @ W0 @ (h - q0))
    ws = np.geomspace(1e-1, 1e-8, 8)
    errs = np.array([np.linalg.norm(quadratic_loss_minimizer(J, y, w * W0, C, h) - q0) for w in ws])
    assert np.all(np.diff(errs) < 0)
    np.testing.assert_allclose(errs[-2:] / (ws[-2:] * kappa), 1.0, rtol=MID.rtol)  # err = kappa w (1 + O(w))


def test_limit_W_to_0_rank_deficient_has_the_nullspace_effect(rng):
    """For d < n the printed J_C^# does not exist; the limit is h + W0^-1/2 (C^-1/2 J W0^-1/2)^+ C^-1/2 (y - Jh)."""
    J, y, W0, C, h = _data(rng, 2, 4)
    assert np.linalg.matrix_rank(J.T @ inv(C) @ J) == 2 < 4  # J'C^-1 J is singular: (12) undefined
    Wh, Ch = np.real(sla.sqrtm(W0)), np.real(sla.sqrtm(C))
    lim = h + inv(Wh) @ np.linalg.pinv(inv(Ch) @ J @ inv(Wh)) @ inv(Ch) @ (y - J @ h)
    q = quadratic_loss_minimizer(J, y, 1e-8 * W0, C, h)
    close(q, lim, MID)
    h2 = h + rng.standard_normal(4)
    q2 = quadratic_loss_minimizer(J, y, 1e-8 * W0, C, h2)
    assert np.linalg.norm(q2 - q) > 0.1  # h moves the solution in the nullspace of J ...
    close(J @ q2, J @ q, MID)  # ... without changing the task


def test_eq76_identities_at_finite_lambda_and_sigma(rng):
    J, y, W, C, h = _data(rng, 2, 4)
    n, lam, sigma = 4, 0.3, 2.5
    K = J.T @ inv(J @ J.T + lam * C)
    close(quadratic_loss_minimizer(J, y, lam * np.eye(n), C, h), K @ y + (np.eye(n) - K @ J) @ h)
    L = inv(J.T @ J + sigma * W) @ J.T
    close(quadratic_loss_minimizer(J, y, W, sigma * np.eye(2), h), L @ y + (np.eye(n) - L @ J) @ h)


# --------------------------------------------------------------------------- (77)
def test_hard_constraint_closed_form_is_the_kkt_solution_of_77(rng):
    J, y, W, _, h = _data(rng, 2, 5)
    ref = kkt_solve(2 * W, -2 * W @ h, J, y)
    close(hard_constraint_minimizer(J, y, W, h), ref)
    close(eq75(J, y, W, h), ref)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_hard_constraint_qp_equals_eq75_on_every_solver(rng, solver):
    J, y, W, _, h = _data(rng, 2, 5)
    sol = build_hard_constraint_qp(J, y, W, h).solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol.x, eq75(J, y, W, h), rtol=tol.rtol, atol=tol.atol)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_quadratic_loss_qp_equals_closed_form_on_every_solver(rng, solver):
    J, y, W, C, h = _data(rng, 3, 4)
    qp = build_quadratic_loss_qp(J, y, W, C, h)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    ref = stationary_point(J, y, W, C, h)
    np.testing.assert_allclose(sol[qp.variables["q"]], ref, rtol=tol.rtol, atol=tol.atol)
    assert sol.objective == pytest.approx(loss(ref, J, y, W, C, h), rel=tol.rtol, abs=tol.atol)


def test_quadratic_loss_qp_updates_in_place(rng):
    J, y, W, C, h = _data(rng, 3, 4)
    qp = build_quadratic_loss_qp(J, y, W, C, h)
    for _ in range(3):
        J, y, h = rng.standard_normal((3, 4)), rng.standard_normal(3), rng.standard_normal(4)
        qp.update(J=J, y=y, h=h)
        sol = qp.solve("osqp")
        tol = solver_tolerance("osqp")
        np.testing.assert_allclose(sol.x, stationary_point(J, y, W, C, h), rtol=tol.rtol, atol=tol.atol)


# --------------------------------------------------------------------------- ridge
@pytest.mark.parametrize("d,n", [(8, 3), (3, 8)], ids=["tall", "wide"])
@pytest.mark.parametrize("form", ["auto", "primal", "dual"])
def test_ridge_regression_against_augmented_lstsq(rng, d, n, form):
    X, y, lam = rng.standard_normal((d, n)), rng.standard_normal(d), 0.7
    ref = np.linalg.lstsq(np.vstack([X, np.sqrt(lam) * np.eye(n)]), np.concatenate([y, np.zeros(n)]), rcond=None)[0]
    close(ridge_regression(X, y, lam, form=form), ref)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_ridge_regression_qp_on_every_solver(rng, solver):
    X, y, lam = rng.standard_normal((6, 3)), rng.standard_normal(6), 0.7
    ref = np.linalg.lstsq(np.vstack([X, np.sqrt(lam) * np.eye(3)]), np.concatenate([y, np.zeros(3)]), rcond=None)[0]
    qp = build_ridge_regression_qp(X, y, lam)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["beta"]], ref, rtol=tol.rtol, atol=tol.atol)


# --------------------------------------------------------------------------- bad input
def _bad_cases(rng):
    J, y, W, C, h = _data(rng, 2, 3)
    W_ind = W - 2 * np.max(np.linalg.eigvalsh(W)) * np.outer([1, 0, 0], [1, 0, 0])
    y_nan = y.copy()
    y_nan[1] = np.nan
    return [
        ("y", (J, np.ones(3), W, C, h), DimensionError, r"`y` must have shape \(2,\).*`J` has shape \(2, 3\)"),
        ("W shape", (J, y, np.eye(2), C, h), DimensionError, r"`W` must have shape \(3, 3\)"),
        ("W indefinite", (J, y, W_ind, C, h), NonConvexError, r"`W` must be symmetric positive definite"),
        ("C singular", (J, y, W, np.zeros((2, 2)), h), NonConvexError, r"`C` must be symmetric positive definite"),
        ("y NaN", (J, y_nan, W, C, h), InputError, r"`y\[1\]` is NaN"),
        ("h", (J, y, W, C, np.ones(2)), DimensionError, r"`h` must have shape \(3,\)"),
    ]


@pytest.mark.parametrize("case", range(6))
@pytest.mark.parametrize("fn", [quadratic_loss_minimizer, quadratic_loss_forms, build_quadratic_loss_qp])
def test_bad_input_is_rejected_and_inputs_unchanged(rng, case, fn):
    _, args, exc, pattern = _bad_cases(rng)[case]
    before = [np.array(a, copy=True) for a in args]
    with pytest.raises(exc, match=pattern):
        fn(*args)
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("fn", [hard_constraint_minimizer, build_hard_constraint_qp])
def test_hard_constraint_rejects_bad_input(rng, fn):
    J, y, W, _, h = _data(rng, 2, 3)
    with pytest.raises(NonConvexError, match="`W` must be symmetric positive definite"):
        fn(J, y, -W, h)
    with pytest.raises(DimensionError, match=r"`y` must have shape \(2,\)"):
        fn(J, np.ones(4), W, h)


def test_singular_hard_constraint_raises_and_points_to_the_soft_law(rng):
    J = np.array([[1.0, 2.0, 0.5], [2.0, 4.0, 1.0]])  # rank 1
    y, W = np.array([1.0, 2.0]), np.eye(3)
    before = J.copy()
    with pytest.raises(InputError, match=r"rank 1 < 2 rows.*quadratic_loss_minimizer"):
        hard_constraint_minimizer(J, y, W)
    np.testing.assert_array_equal(J, before)


def test_ridge_rejects_bad_lambda_and_form(rng):
    X, y = rng.standard_normal((4, 2)), rng.standard_normal(4)
    for lam in (0.0, -1.0):
        with pytest.raises(InputError, match="`lam` must be positive"):
            ridge_regression(X, y, lam)
        with pytest.raises(InputError, match="`lam` must be positive"):
            build_ridge_regression_qp(X, y, lam)
    with pytest.raises(InputError, match="`form` must be"):
        ridge_regression(X, y, 1.0, form="normal")
    with pytest.raises(DimensionError, match=r"`y` must have shape \(4,\)"):
        ridge_regression(X, y[:3], 1.0)

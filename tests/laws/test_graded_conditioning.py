r"""Graded ill-conditioning of every closed form of seed section 3 (eqs. 69-96) against exact rationals.

Ground truth: :mod:`tests.laws.exact` — ``fractions.Fraction`` Gaussian elimination on the exact normal
equations / KKT system of the rationalised float data, exact and so independent of the conditioning.
Data: Jacobians ``U diag(1 ... 1/cond) V^T`` with ``cond`` from 1e2 to 1e12, weights ``W`` and ``C``
scaled from 1e-16 to 1e16.  A backward-stable method is within ``STABLE_FACTOR * cond * eps`` of the
truth (``cond`` the problem's condition number, :func:`tests.laws.exact.stack_condition` /
:func:`~tests.laws.exact.hard_condition`); the normal equations (70)-(74), kept by name in
:func:`~qpcontrol.quadratic_loss_forms`, square it and fail the same bound (the last tests), so the family
would have caught issue 18's wrong numbers.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import scipy.linalg as sla

import qpcontrol as qc
from qpcontrol.laws._fast_path import clear_memo
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import STABLE_FACTOR

from . import exact as ex

EPS = float(np.finfo(float).eps)
CONDS = [1e2, 1e6, 1e9, 1e12]
#: (scale of W, scale of C): a regulariser from negligible to dominant, a task from near-hard to negligible
WEIGHTS = [(1e-16, 1.0), (1e-14, 1.0), (1.0, 1.0), (1e16, 1.0), (1.0, 1e-16), (1e-8, 1e8), (1e8, 1e16)]
SHAPES = [(6, 3), (3, 6), (5, 5)]


def within(got, ref, cond):
    err = ex.relative_error(got, ref)
    assert err <= STABLE_FACTOR * cond * EPS, f"relative error {err:.2e} > {STABLE_FACTOR} * cond {cond:.2e} * eps"


def soft_case(seed, d, n, cond, w, c, with_h):
    rng = np.random.default_rng(seed)
    J = ex.graded_matrix(rng, d, n, cond)
    return (J, rng.standard_normal(d), w * random_spd(rng, n), c * random_spd(rng, d),
            rng.standard_normal(n) if with_h else None)


SOFT = [pytest.param(k, d, n, cond, w, c, k % 2 == 1, id=f"{d}x{n}-cond{cond:.0e}-W{w:.0e}-C{c:.0e}")
        for k, ((d, n), cond, (w, c)) in enumerate(itertools.product(SHAPES, CONDS, WEIGHTS))]


@pytest.mark.parametrize("seed,d,n,cond,w,c,with_h", SOFT)
def test_soft_constraint_forms_are_backward_stable(seed, d, n, cond, w, c, with_h):
    """(69) by quadratic_loss_minimizer (fast path: arrays; full path: lists) and regularized_ik (84), one kernel."""
    J, y, W, C, h = soft_case(seed, d, n, cond, w, c, with_h)
    ref = ex.soft(J, y, W, C, h)
    kappa = ex.stack_condition(J, y, W, C, ref, h)
    clear_memo()
    within(qc.quadratic_loss_minimizer(J, y, W, C, h), ref, kappa)  # validates and memoises the weights
    within(qc.quadratic_loss_minimizer(J, y, W, C, h), ref, kappa)  # the fast path
    within(qc.quadratic_loss_minimizer(J.tolist(), y.tolist(), W, C, None if h is None else h.tolist()), ref, kappa)
    within(qc.regularized_ik(J, y, W, C, h), ref, kappa)


@pytest.mark.parametrize("cond", CONDS)
@pytest.mark.parametrize("dims,n", [((2, 4), 4), ((1, 2), 5)], ids=["rows>=n", "rows<n"])
def test_multitask_is_backward_stable(cond, dims, n):
    """(89) of two tasks of very different covariances (the stack (90)): fast path and full path."""
    rng = np.random.default_rng(int(cond) % 97 + n)
    Js = [ex.graded_matrix(rng, d, n, cond) for d in dims]
    ys = [rng.standard_normal(d) for d in dims]
    Cs = [1e-12 * random_spd(rng, dims[0]), random_spd(rng, dims[1])]
    W, h = 1e-10 * random_spd(rng, n), rng.standard_normal(n)
    J, y, C = np.vstack(Js), np.concatenate(ys), sla.block_diag(*Cs)
    ref = ex.soft(J, y, W, C, h)
    kappa = ex.stack_condition(J, y, W, C, ref, h)
    clear_memo()
    for _ in range(2):  # cold, then memoised
        within(qc.multitask_ik(Js, ys, Cs, W, h), ref, kappa)
    within(qc.multitask_ik([a.tolist() for a in Js], ys, Cs, W, h, form="stacked"), ref, kappa)


@pytest.mark.parametrize("cond", CONDS)
@pytest.mark.parametrize("lam", [1e-12, 1e-6, 1.0, 1e6])
@pytest.mark.parametrize("d,n", [(8, 4), (4, 8)])
def test_ridge_regression_is_backward_stable(cond, lam, d, n):
    rng = np.random.default_rng(d * 10 + n)
    X, y = ex.graded_matrix(rng, d, n, cond), rng.standard_normal(d)
    ref = ex.soft(X, y, lam * np.eye(n), np.eye(d))
    within(qc.ridge_regression(X, y, lam), ref, ex.stack_condition(X, y, lam * np.eye(n), np.eye(d), ref))


HARD = [pytest.param(k, d, n, cond, w, id=f"{d}x{n}-cond{cond:.0e}-W{w:.0e}")
        for k, ((d, n), cond, w) in enumerate(itertools.product([(2, 5), (3, 3), (4, 7)], CONDS, [1e-16, 1.0, 1e16]))]


@pytest.mark.parametrize("seed,d,n,cond,w", HARD)
def test_hard_constraint_forms_are_backward_stable(seed, d, n, cond, w):
    """(75)/(77) by hard_constraint_minimizer, (79) by motion_rate (h = -W^-1 grad H, never formed), (82) by
    motion_rate_step with a linear phi; references from the exact KKT system."""
    rng = np.random.default_rng(seed)
    J, y = ex.graded_matrix(rng, d, n, cond), rng.standard_normal(d)
    W, h, g = w * random_spd(rng, n), rng.standard_normal(n), rng.standard_normal(n)
    kappa = ex.hard_condition(J, W)
    within(qc.hard_constraint_minimizer(J, y, W, h), ex.hard(J, y, W, h), kappa)
    h_of_g = ex.to_float(ex.solve(ex.rational(W), ex.rational(-g)))  # exact -W^-1 grad H, rounded once
    within(qc.motion_rate(J, y, W, g), ex.hard(J, y, W, h_of_g), kappa + ex.condition(W))
    q0 = rng.standard_normal(n)
    step = qc.motion_rate_step(lambda q: J @ q, lambda q: J, q0, y, W, h)
    within(step - q0, ex.hard(J, y - J @ q0, W, h), kappa)


@pytest.mark.parametrize("cond", CONDS)
@pytest.mark.parametrize("m_scale", [1e-6, 1.0, 1e6])
def test_operational_space_is_backward_stable(cond, m_scale):
    """(96) with T = J M^-1 from the exact solve of M, then the exact KKT system of (95)."""
    rng = np.random.default_rng(int(np.log10(cond)) * 7 + int(np.log10(m_scale) + 6))
    d, n = 3, 6
    J, Jdot = ex.graded_matrix(rng, d, n, cond), rng.standard_normal((d, n))
    qd, yddot, F, h = (rng.standard_normal(k) for k in (n, d, n, n))
    M, H = m_scale * random_spd(rng, n), random_spd(rng, n)
    T = ex.transpose(ex.solve(ex.rational(M), ex.transpose(ex.rational(J))))  # J M^-1, exact
    b = ex.sub(ex.sub(ex.rational(yddot), ex.matmul(ex.rational(Jdot), ex.rational(qd))),
               ex.matmul(T, ex.rational(F)))
    ref = ex.hard(ex.to_float(T), ex.to_float(b), H, h)
    got = qc.operational_space(J, Jdot, qd, yddot, M, F, H, h)
    within(got, ref, ex.hard_condition(ex.to_float(T), H) * ex.condition(M))


@pytest.mark.parametrize("cond", CONDS)
@pytest.mark.parametrize("w", [1e-16, 1.0, 1e16])
def test_prioritized_ik_compatible_tasks_is_the_hard_constraint(cond, w):
    """Compatible levels (stacked Jacobian of full row rank): (93)-(94) is (75) of the stack, exactly."""
    rng = np.random.default_rng(int(np.log10(cond)) + 3)
    n = 6
    J = ex.graded_matrix(rng, 4, n, cond)
    Js, ys = [J[:2], J[2:]], [rng.standard_normal(2), rng.standard_normal(2)]
    W, h = w * random_spd(rng, n), rng.standard_normal(n)
    ref = ex.hard(J, np.concatenate(ys), W, h)
    within(qc.prioritized_ik(Js, ys, W, h, rcond=0.0).dq, ref, ex.hard_condition(J, W))


@pytest.mark.parametrize("cond", CONDS)
def test_prioritized_ik_and_eps_limit_conflicting_tasks(cond):
    """Two conflicting levels (d1 + d2 > n): J1 q = y1 exactly, then the least squares of level 2 on its null
    space; reference from the exact KKT system.  eps_limit's limit is that solution, and eps_regularized_ik
    at eps = 1e-6 is the exact minimiser of (88) with C_i = eps^p_i I (the corrected schedule)."""
    rng = np.random.default_rng(int(np.log10(cond)))
    n = 4
    J1, J2 = ex.graded_matrix(rng, 2, n, cond), rng.standard_normal((4, n))
    y1, y2 = rng.standard_normal(2), rng.standard_normal(4)
    ref = ex.lexicographic2(J1, y1, J2, y2)
    A1 = J1
    Z = sla.null_space(J1)
    r2 = J2 @ ref - y2
    k2 = ex.condition(J2 @ Z)
    kappa = ex.condition(A1) * (1 + k2 * (1 + k2 * np.linalg.norm(r2) / (np.linalg.norm(J2 @ Z, 2) * np.linalg.norm(ref))))
    within(qc.prioritized_ik([J1, J2], [y1, y2], rcond=0.0).dq, ref, kappa)
    res = qc.eps_limit([J1, J2], [y1, y2], eps=[1e-2, 1e-4], rcond=0.0)
    within(res.limit, ref, kappa)
    e = 1e-6
    J, y = np.vstack([J1, J2]), np.r_[y1, y2]
    C = sla.block_diag(e ** 2 * np.eye(2), e * np.eye(4))
    W = np.eye(n)
    ref_e = ex.soft(J, y, W, C)
    within(qc.eps_regularized_ik([J1, J2], [y1, y2], e, rcond=0.0), ref_e, ex.stack_condition(J, y, W, C, ref_e))


# ---------------------------------------------------------------------- the family discriminates
@pytest.mark.parametrize("sigmas,w", [((1.0, 1e-3, 1e-7), 1e-16), ((1.0, 1e-3, 1e-6), 1e-14)])
def test_issue_18_cases_and_the_normal_equations_fail_the_same_bound(sigmas, w):
    """Issue 18's cases: J = U diag(sigmas) V^T (6 x 3), W = w I, C = I.  The default is within the bound
    (and within 1e-9 of the truth, where the normal equations lost 1.4e-4 and 2.7e-5); the printed forms
    (70)-(74), kept for teaching, square the condition number and fail it."""
    rng = np.random.default_rng(18)
    U, _ = np.linalg.qr(rng.standard_normal((6, 6)))
    V, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    J = U[:, :3] @ np.diag(sigmas) @ V.T
    y, W, C = rng.standard_normal(6), w * np.eye(3), np.eye(6)
    ref = ex.soft(J, y, W, C)
    kappa = ex.stack_condition(J, y, W, C, ref)
    clear_memo()
    for got in (qc.quadratic_loss_minimizer(J, y, W, C), qc.quadratic_loss_minimizer(J, y, W, C),
                qc.quadratic_loss_minimizer(J.tolist(), y, W, C)):
        within(got, ref, kappa)
        assert ex.relative_error(got, ref) < 1e-9
    forms = qc.quadratic_loss_forms(J, y, W, C)
    for key in ("70", "72", "74"):
        assert ex.relative_error(forms[key], ref) > STABLE_FACTOR * kappa * EPS, key
    assert ex.relative_error(qc.multitask_ik([J], [y], [C], W, form="sum"), ref) > STABLE_FACTOR * kappa * EPS


def test_ridge_printed_forms_fail_where_the_default_holds():
    """Issue 18: ridge at cond(X) = 1e6, lam = 1e-12 lost 8.3e-6 by (X'X + lam I); the QR of the stack keeps it."""
    rng = np.random.default_rng(6)
    X, y = ex.graded_matrix(rng, 8, 4, 1e6), rng.standard_normal(8)
    lam = 1e-12
    ref = ex.soft(X, y, lam * np.eye(4), np.eye(8))
    bound = STABLE_FACTOR * ex.stack_condition(X, y, lam * np.eye(4), np.eye(8), ref) * EPS
    assert ex.relative_error(qc.ridge_regression(X, y, lam), ref) <= bound
    assert ex.relative_error(qc.ridge_regression(X, y, lam, form="primal"), ref) > bound

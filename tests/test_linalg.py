"""Woodbury identities (section 1, eq. 10, eq. 38) and the weighted pseudo-inverses (11), (12), (85)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from qpcontrol.exceptions import InputError
from qpcontrol.linalg import (
    nullspace_projector, regularized_pinv, regularized_pinv_dual, weighted_pinv_left, weighted_pinv_right,
    woodbury_special,
)
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH

TOL = dict(rtol=10 * EXACT.rtol, atol=EXACT.atol)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(d=st.integers(1, 5), n=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_woodbury_and_eq10(d, n, seed):
    r = np.random.default_rng(seed)
    J, W, C = r.standard_normal((d, n)), random_spd(r, n), random_spd(r, d)
    inv = np.linalg.inv  # independent ground truth: explicit inverses
    primal = regularized_pinv(J, W, C)
    np.testing.assert_allclose(primal, inv(J.T @ inv(C) @ J + W) @ J.T @ inv(C), **TOL)
    np.testing.assert_allclose(regularized_pinv_dual(J, W, C), primal, **TOL)
    # eq. (10): I - (J'C^-1J + W)^-1 J'C^-1 J = (J'C^-1J + W)^-1 W
    np.testing.assert_allclose(nullspace_projector(J, primal), inv(J.T @ inv(C) @ J + W) @ W, **TOL)


def test_eq38(rng):
    A, B = random_spd(rng, 4), random_spd(rng, 4)
    np.testing.assert_allclose(woodbury_special(A, B), np.linalg.inv(np.linalg.inv(A) + B), **TOL)


def test_eq11_right_inverse_and_limit(rng):
    J, W = rng.standard_normal((2, 5)), random_spd(rng, 5)
    P = weighted_pinv_right(J, W)
    np.testing.assert_allclose(J @ P, np.eye(2), **TOL)
    # C -> 0 limit of the regularised inverse (eq. 75)
    np.testing.assert_allclose(regularized_pinv_dual(J, W, 1e-10 * np.eye(2)), P, rtol=10 * HIGH.rtol, atol=HIGH.atol)
    with pytest.raises(InputError, match="full row rank 2"):
        weighted_pinv_right(np.ones((2, 5)), W)


def test_eq12_corrected_left_inverse_and_limit(rng):
    J, C = rng.standard_normal((5, 2)), random_spd(rng, 5)
    P = weighted_pinv_left(J, C)
    np.testing.assert_allclose(P @ J, np.eye(2), **TOL)
    np.testing.assert_allclose(regularized_pinv(J, 1e-10 * np.eye(2), C), P, rtol=10 * HIGH.rtol, atol=HIGH.atol)
    with pytest.raises(InputError, match="full column rank 2"):
        weighted_pinv_left(np.ones((5, 2)), C)


def test_eq12_as_printed_is_ill_shaped(rng):
    """The printed (J C^-1 J^T)^-1 J^T C^-1 does not typecheck for d != n (errata E2)."""
    J, C = rng.standard_normal((5, 2)), random_spd(rng, 5)
    with pytest.raises(ValueError):
        np.linalg.inv(J @ np.linalg.inv(C) @ J.T) @ J.T @ np.linalg.inv(C)


@pytest.mark.parametrize("cond", [1e6, 1e10])
def test_woodbury_forms_agree_when_ill_conditioned(rng, cond):
    """Both solve-based forms stay within cond * eps of each other (no explicit inverses)."""
    from qpcontrol.linalg import woodbury_dual, woodbury_primal

    J, W, C = rng.standard_normal((3, 6)), random_spd(rng, 6, cond), random_spd(rng, 3, cond)
    a, b = woodbury_primal(J, W, C), woodbury_dual(J, W, C)
    assert np.max(np.abs(a - b)) <= 1e-15 * cond * 100 * max(1.0, np.max(np.abs(a)))


# ---- backward stability of the pseudo-inverses against exact rationals (tests/laws/exact.py) ----------------------

from .laws import exact as ex  # noqa: E402
from qpcontrol.tolerances import STABLE_FACTOR  # noqa: E402

EPS = float(np.finfo(float).eps)
GRADED = [(d, n, cond, w, c) for d, n in [(3, 6), (6, 3), (4, 4)] for cond in [1e2, 1e6, 1e10]
          for w, c in [(1.0, 1.0), (1e-12, 1.0), (1.0, 1e-12), (1e8, 1e-8)]]


def _columns_within(got, refs, kappas):
    for i, (ref, kappa) in enumerate(zip(refs, kappas)):
        err = ex.relative_error(got[:, i], ref)
        assert err <= STABLE_FACTOR * kappa * EPS, f"column {i}: error {err:.2e} > {STABLE_FACTOR} * {kappa:.2e} * eps"


@pytest.mark.parametrize("d,n,cond,w,c", GRADED, ids=[f"{d}x{n}-cond{k:.0e}-W{w:.0e}-C{c:.0e}" for d, n, k, w, c in GRADED])
def test_regularized_pinv_is_backward_stable(d, n, cond, w, c):
    """Column i of J#_WC is the minimiser of (69) with y = e_i: within STABLE_FACTOR * kappa * eps of the exact one."""
    rng = np.random.default_rng(d * 100 + n + int(np.log10(cond)))
    J, W, C = ex.graded_matrix(rng, d, n, cond), w * random_spd(rng, n), c * random_spd(rng, d)
    refs = [ex.soft(J, e, W, C) for e in np.eye(d)]
    kappas = [ex.stack_condition(J, e, W, C, r) for e, r in zip(np.eye(d), refs)]
    _columns_within(regularized_pinv(J, W, C), refs, kappas)


@pytest.mark.parametrize("cond", [1e2, 1e6, 1e10])
def test_weighted_pinv_right_is_backward_stable(cond):
    """Column i of J#_W (eq. 11) is the minimum-W-norm solution of J q = e_i (77): exact rationals as reference."""
    rng = np.random.default_rng(int(np.log10(cond)))
    J, W = ex.graded_matrix(rng, 3, 7, cond), 1e-6 * random_spd(rng, 7, 1e4)
    refs = [ex.hard(J, e, W) for e in np.eye(3)]
    _columns_within(weighted_pinv_right(J, W), refs, [ex.hard_condition(J, W)] * 3)


@pytest.mark.parametrize("cond", [1e2, 1e6, 1e10])
def test_weighted_pinv_left_is_backward_stable(cond):
    """J#_C (eq. 12 corrected) by QR of L_C^-1 J: within the least-squares condition (Wedin) of the exact one."""
    rng = np.random.default_rng(7 + int(np.log10(cond)))
    J, C = ex.graded_matrix(rng, 7, 3, cond), random_spd(rng, 7, 1e3)
    refs = [ex.soft(J, e, np.zeros((3, 3)), C) for e in np.eye(7)]
    Lc = np.linalg.cholesky(C)
    A = np.linalg.solve(Lc, J)
    s = np.linalg.svd(A, compute_uv=False)
    kappa = s[0] / s[-1]
    kappas = [kappa * (1 + kappa * np.linalg.norm(A @ r - np.linalg.solve(Lc, e)) / (s[0] * np.linalg.norm(r)))
              + np.linalg.cond(Lc) for e, r in zip(np.eye(7), refs)]
    _columns_within(weighted_pinv_left(J, C), refs, kappas)


def test_the_bound_catches_the_normal_equations():
    """The normal equations (J'C^-1 J + W)^-1 J'C^-1 by Cholesky exceed the same bound on a graded case."""
    rng = np.random.default_rng(5)
    J, W, C = ex.graded_matrix(rng, 6, 3, 1e10), 1e-12 * random_spd(rng, 3), random_spd(rng, 6)
    refs = [ex.soft(J, e, W, C) for e in np.eye(6)]
    kappas = [ex.stack_condition(J, e, W, C, r) for e, r in zip(np.eye(6), refs)]
    normal = np.linalg.solve(J.T @ np.linalg.solve(C, J) + W, np.linalg.solve(C, J).T)
    with pytest.raises(AssertionError):
        _columns_within(normal, refs, kappas)

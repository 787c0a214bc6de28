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

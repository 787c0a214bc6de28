"""The shared solve of the section-3 closed forms (laws/_loss_kernels.py: spd_solve through LAPACK dpotrf/dpotrs).

Ground truth: numpy's LU solve (numpy.linalg.solve); the errors are typed and name the matrix; inputs unchanged.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import InputError
from qpcontrol.laws._loss_kernels import spd_solve
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from . import exact


@pytest.mark.parametrize("layout", ["C", "F"])
@pytest.mark.parametrize("rhs", [(), (3,)], ids=["vector", "matrix"])
def test_spd_solve_equals_numpy_solve(rng, layout, rhs):
    S = np.asarray(random_spd(rng, 6, cond=1e4), order=layout)
    B = rng.standard_normal((6, *rhs))
    before = S.copy(), B.copy()
    X = spd_solve(S, B, "S")
    assert X.shape == B.shape
    np.testing.assert_allclose(X, np.linalg.solve(S, B), rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_array_equal(S, before[0])
    np.testing.assert_array_equal(B, before[1])


def test_spd_solve_uses_the_lower_triangle(rng):
    S = random_spd(rng, 4)
    b = rng.standard_normal(4)
    junk = np.tril(S) + np.triu(rng.standard_normal((4, 4)), 1)
    np.testing.assert_allclose(spd_solve(junk, b, "S"), np.linalg.solve(S, b), rtol=EXACT.rtol, atol=EXACT.atol)


def test_spd_solve_empty_system():
    assert spd_solve(np.zeros((0, 0)), np.zeros((0, 2)), "S").shape == (0, 2)


@pytest.mark.parametrize("case", ["indefinite", "singular", "NaN", "inf rhs"])
def test_spd_solve_rejects_with_a_typed_error_naming_the_matrix(rng, case):
    S, b = random_spd(rng, 4), rng.standard_normal(4)
    if case == "indefinite":
        S[2, 2] = -1.0
    elif case == "singular":
        S = np.outer(b, b)
    elif case == "NaN":
        S[1, 1] = np.nan  # this LAPACK's dpotrf factors a NaN diagonal with info = 0
    else:
        b[0] = np.inf
    before = S.copy(), b.copy()
    msg = r"`J\^T C\^-1 J \+ W` is singular or not positive definite" if case in ("indefinite", "singular") \
        else r"`J\^T C\^-1 J \+ W` or its right-hand side has NaN or infinite entries"
    with pytest.raises(InputError, match=msg):
        spd_solve(S, b, "J^T C^-1 J + W")
    np.testing.assert_array_equal(S, before[0])
    np.testing.assert_array_equal(b, before[1])


def test_near_overflow_data_gives_an_answer_or_a_typed_error_and_no_warning():
    """Weights near 1e-308 (inverses near 1e308) and Jacobians near 1e200: the closed forms and the QP
    builders either answer or raise an InputError naming the overflow; no RuntimeWarning leaks (the suite
    turns warnings into errors)."""
    import qpcontrol as qc

    n = 3
    tiny, ones = 1e-308 * np.eye(n), np.ones(n)
    # C -> 0: the task is met exactly (the limit (75)), here dq = y for J = I
    np.testing.assert_allclose(qc.regularized_ik(np.eye(n), ones, np.eye(n), tiny), ones, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(qc.regularized_ik(np.eye(n).tolist(), [1.0] * n, np.eye(n), tiny), ones, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(qc.multitask_ik([np.eye(n), np.eye(n)], [ones, np.zeros(n)], [tiny, np.eye(n)],
                                               np.eye(n)), ones, rtol=EXACT.rtol, atol=EXACT.atol)
    with pytest.raises(InputError, match="non-finite"):
        qc.build_regularized_ik_qp(np.eye(n), ones, np.eye(n), tiny).solve("daqp")
    # J ~ 1e200: the normal equations overflow, the QR of the whitened stack does not: q = 1e200 / (1e400 + 1)
    big = qc.quadratic_loss_minimizer(1e200 * np.eye(n), ones, np.eye(n), np.eye(n))
    np.testing.assert_allclose(big, exact.soft(1e200 * np.eye(n), ones, np.eye(n), np.eye(n)), rtol=EXACT.rtol, atol=0)
    lo, hi = qc.JointLimits(q_min=-1e308 * ones, q_max=1e308 * ones, dt=1e-10).box(n, np.zeros(n))
    assert np.all(lo == -np.inf) and np.all(hi == np.inf)  # (q_lim - q) / dt saturates: no limit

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

"""Infinite horizon (the stationary limit of seed eqs. 24-27): doubling against scipy and the recursion."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from qpcontrol import SolverFailed
from qpcontrol.laws.lqg._compiled import compiler
from qpcontrol.laws.lqg.dare import dare
from qpcontrol.laws.lqg.problem import LQProblem
from qpcontrol.laws.lqg.riccati import riccati
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_recursion_converges_to_scipy_dare(rng, backend):
    """A has eigenvalues outside the unit circle: the numpy path lost symmetry and drifted (V[0] off by 7)."""
    if backend == "compiled" and compiler() is None:
        pytest.skip("no C compiler")
    n, m = 4, 2
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    R, H = random_spd(rng, n), random_spd(rng, m)
    ref = solve_discrete_are(A, B, R, H)
    p = LQProblem(A, np.zeros(n), B, R, np.zeros(n), H, T=400)
    assert np.max(np.abs(np.linalg.eigvals(A))) > 1
    np.testing.assert_allclose(riccati(p, backend=backend).V[0], ref, rtol=HIGH.rtol, atol=HIGH.atol)
    d = dare(A, B, R, H)
    np.testing.assert_allclose(d.V, ref, rtol=EXACT.rtol, atol=EXACT.atol)
    assert d.residual < EXACT.atol * max(1, np.abs(ref).max())
    rho = np.max(np.abs(np.linalg.eigvals(A - B @ np.linalg.solve(H + B.T @ ref @ B, B.T @ ref @ A))))
    assert d.spectral_radius == pytest.approx(rho, rel=EXACT.rtol) and rho < 1


def test_double_integrator_is_not_a_false_alarm():
    """A Jordan block at 1 (eigenvalues computed as 1 +- 1e-8) is stabilisable and detectable."""
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]])
    R, H = np.diag([1.0, 0.0]), np.eye(1)
    d = dare(A, B, R, H)
    np.testing.assert_allclose(d.V, solve_discrete_are(A, B, R, H), rtol=EXACT.rtol * 100, atol=EXACT.atol)


def _unchanged(args, before):
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)


def test_unstabilisable_pair_is_named():
    A = np.diag([2.0, 0.5])
    B = np.array([[0.0], [1.0]])  # the unstable mode is not controllable
    args = (A, B, np.eye(2), np.eye(1))
    before = [x.copy() for x in args]
    with pytest.raises(SolverFailed, match=r"\(A, B\) is not stabilisable: the eigenvalue 2 of A .* uncontrollable"):
        dare(*args)
    _unchanged(args, before)


def test_undetectable_pair_is_named_not_returned():
    """(A, R^1/2) not detectable: the minimal solution has residual 0 but leaves the unstable mode alone."""
    A, B, R, H = np.diag([2.0, 0.5]), np.eye(2), np.diag([0.0, 1.0]), np.eye(2)
    args = (A, B, R, H)
    before = [x.copy() for x in args]
    # independent ground truth: the long-horizon recursion's V (the minimal solution) is not stabilising
    V = riccati(LQProblem(A, np.zeros(2), B, R, np.zeros(2), H, T=200), backend="numpy").V[0]
    K = np.linalg.solve(H + B.T @ V @ B, B.T @ V @ A)
    assert np.max(np.abs(np.linalg.eigvals(A - B @ K))) == pytest.approx(2.0, rel=EXACT.rtol)
    with pytest.raises(SolverFailed, match=r"not stabilising \(closed-loop spectral radius 2 >= 1\): "
                                           r"\(A, R\^1/2\) is not detectable: the eigenvalue 2 of A"):
        dare(*args)
    _unchanged(args, before)


def test_bad_input():
    from qpcontrol import DimensionError, InputError

    with pytest.raises(DimensionError, match=r"`A` must be a square"):
        dare(np.ones((2, 3)), np.ones((2, 1)), np.eye(2), np.eye(1))
    with pytest.raises(DimensionError, match=r"`B` must have shape \(2, \*\)"):
        dare(np.eye(2), np.ones((3, 1)), np.eye(2), np.eye(1))
    with pytest.raises(InputError, match=r"`tol` must be > 0"):
        dare(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(1), tol=-1.0)
    with pytest.raises(InputError, match=r"`max_iter` must be an integer >= 1"):
        dare(np.eye(2), np.ones((2, 1)), np.eye(2), np.eye(1), max_iter=2.5)

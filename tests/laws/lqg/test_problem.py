"""LQProblem (seed eqs. 17-18): validation, broadcasting over time, and bad input named."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from qpcontrol import DimensionError, InputError, NonConvexError, QPControlError
from qpcontrol.laws.lqg.problem import LQProblem
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

N, M = 2, 1


def _data(**over):
    d = dict(A=np.eye(N), a=np.zeros(N), B=np.ones((N, M)), R=np.eye(N), r=np.zeros(N), H=np.eye(M), T=4)
    d.update(over)
    return d


def _rejects(exc, pattern, **over):
    """LQProblem(**data) raises `exc` matching `pattern`, and leaves every argument as it was."""
    data = _data(**over)
    before = copy.deepcopy(data)
    with pytest.raises(exc, match=pattern) as info:
        LQProblem(**data)
    assert isinstance(info.value, QPControlError)
    for key, value in before.items():
        if isinstance(value, (np.ndarray, list, tuple)):
            np.testing.assert_equal(data[key], value)
        else:
            assert data[key] == value
    return info.value


def test_constant_data_broadcast_and_copied(rng):
    A = rng.standard_normal((N, N))
    p = LQProblem(**_data(A=A))
    assert p.A.shape == (4, N, N) and p.R.shape == (5, N, N) and p.Q.shape == (4, N, N)
    np.testing.assert_array_equal(p.A[3], A)
    A[0, 0] += 1.0
    assert p.A[3][0, 0] != A[0, 0]  # a copy, not a view
    with pytest.raises(ValueError):
        p.A[0][0, 0] = 1.0  # read-only


def test_nested_list_matrix_is_a_constant_not_a_sequence():
    p = LQProblem(**_data(A=[[1.0, 0.1], [0.0, 1.0]], T=3))
    assert p.T == 3
    np.testing.assert_array_equal(p.A[2], [[1.0, 0.1], [0.0, 1.0]])


def test_time_varying_data_stacked(rng):
    Rs = [random_spd(rng, N) for _ in range(5)]
    p = LQProblem(**_data(R=Rs, T=None, A=[np.eye(N)] * 4))
    assert p.T == 4
    np.testing.assert_allclose(p.R, np.array(Rs), rtol=EXACT.rtol, atol=EXACT.atol)


def test_numpy_integer_horizon_accepted():
    assert LQProblem(**_data(T=np.int64(3))).T == 3


@pytest.mark.parametrize("T", ["3", 2.5, 3.0, True, 0, -1, None])
def test_bad_horizon(T):
    pattern = "constant over time" if T is None else r"`T` must be an integer >= 1"
    _rejects(InputError, pattern, T=T)


def test_wrong_A_is_blamed_not_B():
    err = _rejects(DimensionError, r"^`A` must have shape \(2, 2\), the state dimension n = 2", A=np.eye(3))
    assert "`B`" in str(err) and "`a`" in str(err)  # ... of the arguments that agree


def test_wrong_B_rows_are_blamed():
    _rejects(DimensionError, r"^`B` must have shape \(2, m\)", B=np.ones((N + 1, M)))


def test_non_square_A():
    _rejects(DimensionError, r"`A` must be a square", A=np.ones((N, N + 1)))


def test_ragged_A():
    _rejects(DimensionError, r"`A` must be a rectangular matrix.*ragged.*\(2,\), \(1,\)", A=[[1.0, 2.0], [3.0]])


def test_sequence_of_matrices_of_different_sizes():
    _rejects(DimensionError, r"`A\[2\]` must have shape \(2, 2\)", A=[np.eye(N), np.eye(N), np.eye(3), np.eye(N)])


@pytest.mark.parametrize("bad", ["abc", np.array([[1 + 1j, 0], [0, 1]]), [[1.0, "x"], [0.0, 1.0]]])
def test_non_numeric_and_complex_data(bad):
    _rejects(InputError, r"`A.*` must be real numeric data", A=bad)


def test_nan_named_by_entry():
    A = np.eye(N)
    A[1, 0] = np.nan
    _rejects(InputError, r"`A\[1, 0\]` is NaN", A=A)
    As = [np.eye(N)] * 4
    As = [a.copy() for a in As]
    As[2][0, 1] = np.inf
    _rejects(InputError, r"`A\[2\]\[0, 1\]` is infinite", A=As)


def test_definiteness_named_by_stage():
    _rejects(NonConvexError, r"^`H` must be symmetric positive definite", H=-np.eye(M))
    _rejects(NonConvexError, r"^`R\[1\]` must be symmetric positive semidefinite",
             R=[np.eye(N), -np.eye(N), np.eye(N), np.eye(N), np.eye(N)])
    _rejects(NonConvexError, r"^`Q` must be symmetric positive semidefinite", Q=-np.eye(N))
    R = [np.eye(N) for _ in range(5)]
    R[3] = np.array([[1.0, 0.5], [0.0, 1.0]])
    _rejects(InputError, r"^`R\[3\]` must be symmetric", R=R)


def test_horizon_mismatch():
    _rejects(DimensionError, "`A` implies horizon 3 but `T` is 4", A=[np.eye(N)] * 3)
    _rejects(DimensionError, "different horizons", A=[np.eye(N)] * 3, R=[np.eye(N)] * 5, T=None)
    _rejects(DimensionError, "empty sequence", A=[])


def test_stage_cost_is_eq18(rng):
    p = LQProblem(**_data(R=random_spd(rng, N), r=rng.standard_normal(N), H=random_spd(rng, M)))
    x, u = rng.standard_normal(N), rng.standard_normal(M)
    expected = x @ p.R[1] @ x - 2 * p.r[1] @ x + u @ p.H[1] @ u
    assert p.stage_cost(1, x, u) == pytest.approx(expected, rel=EXACT.rtol)
    assert p.stage_cost(p.T, x) == pytest.approx(x @ p.R[4] @ x - 2 * p.r[4] @ x, rel=EXACT.rtol)
    with pytest.raises(InputError, match=r"`t` must be in \[0, 4\]"):
        p.stage_cost(5, x, u)
    with pytest.raises(InputError, match="`t` must be an integer"):
        p.stage_cost(1.5, x, u)
    with pytest.raises(DimensionError, match="`x` must have shape"):
        p.stage_cost(1, np.zeros(3), u)
    with pytest.raises(InputError, match="`u` is needed"):
        p.stage_cost(1, x)

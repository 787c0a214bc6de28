"""Quadratic terms: the contribution to P and the objective's value (qp/quadratic.py)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP, InputError, sqnorm
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH


def _pattern(M):
    M = sp.csc_matrix(M)
    return sp.csc_matrix((np.ones(M.nnz), M.indices, M.indptr), shape=M.shape)


def test_P_has_a_symmetric_pattern_when_round_off_cancels_one_side():
    """M'WM computes G_01 and G_10 as different sums: here one is exactly 0 and the other 5.6e-17.

    A sparse product drops the exact zero, which left P with an unsymmetric pattern that
    casadi's conic plugins refuse (``H_.is_symmetric()``).
    """
    M = np.array([[0.125, 0.875], [0.25, -0.5]])
    W = np.array([[3.0, 0.3], [0.3, 3.0]])
    y = np.array([1.0, -2.0])
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(M @ x - y, W))
    P = qp.compile(replay=False).P
    assert abs(_pattern(P) - _pattern(P).T).sum() == 0
    assert abs(P - P.T).sum() == 0  # exactly symmetric
    np.testing.assert_allclose(P.toarray(), 2 * M.T @ W @ M, rtol=0, atol=EXACT.atol)
    sol = qp.solve("casadi:qpoases")
    assert sol.is_optimal, sol.message
    np.testing.assert_allclose(sol[x], np.linalg.solve(M, y), rtol=HIGH.rtol, atol=HIGH.atol)


def test_value_of_an_objective_with_a_stagewise_parametric_weight(rng):
    qp = QP()
    X = qp.variable("X", (3, 2))
    Ws = qp.parameter("Ws", (3, 2, 2), np.stack([random_spd(rng, 2) for _ in range(3)]))
    qp.minimize(sqnorm(X - 1.0, Ws) + sqnorm(X))
    sol = qp.solve("clarabel")
    Xs = sol[X]
    ref = sum((Xs[t] - 1.0) @ Ws.value[t] @ (Xs[t] - 1.0) for t in range(3)) + float(np.sum(Xs ** 2))
    assert sol.value(qp.objective) == pytest.approx(ref, rel=EXACT.rtol, abs=EXACT.atol)
    assert sol.objective == pytest.approx(ref, rel=HIGH.rtol, abs=HIGH.atol)


@pytest.mark.parametrize("op", ["mul", "div"])
def test_objective_scaled_by_a_numeric_string_is_refused(op):
    """numpy would parse "2" as 2.0; an objective scales only by real numbers."""
    qp = QP()
    x = qp.variable("x", 2)
    f = sqnorm(x)
    scale = f.terms[0].scale
    with pytest.raises(InputError, match=r"an objective can only be (scaled|divided) by a number \(a real scalar\)"):
        f * "2" if op == "mul" else f / "2"
    assert f.terms[0].scale == scale

"""Affine expressions: every construct against plain numpy evaluation at random points."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP, DimensionError, InputError
from qpcontrol.qp import batch_matmul, concatenate, expr_sum, hstack, stack, vstack
from qpcontrol.tolerances import ROUNDOFF


def _value(qp, e, point):
    return qp.evaluate(e, point)


@pytest.fixture
def setup(rng):
    qp = QP()
    x = qp.variable("x", (4, 3))
    u = qp.variable("u", 3)
    qp.minimize(0.0)
    pt = {"x": rng.standard_normal((4, 3)), "u": rng.standard_normal(3)}
    return qp, x, u, pt


def test_indexing_and_slicing(setup):
    qp, x, u, pt = setup
    X = pt["x"]
    for e, ref in [(x[1], X[1]), (x[1:], X[1:]), (x[:, 2], X[:, 2]), (x[2, 1], X[2, 1]), (x[::-1], X[::-1]),
                   (x.T, X.T), (x.flatten(), X.ravel()), (x.reshape(3, 4), X.reshape(3, 4))]:
        np.testing.assert_allclose(_value(qp, e, pt), ref, rtol=0, atol=ROUNDOFF.atol)


def test_matmul_both_sides_dense_and_sparse(setup, rng):
    qp, x, u, pt = setup
    X, U = pt["x"], pt["u"]
    M = rng.standard_normal((5, 3))
    L = rng.standard_normal((2, 4))
    cases = [
        (M @ u, M @ U), (sp.csr_matrix(M) @ u, M @ U), (u @ M.T, U @ M.T), (L @ x, L @ X), (x @ M.T, X @ M.T),
        (sp.csc_matrix(L) @ x, L @ X), (U @ u, U @ U), (x @ U, X @ U), (np.ones(4) @ x, np.ones(4) @ X),
    ]
    for e, ref in cases:
        np.testing.assert_allclose(_value(qp, e, pt), ref, rtol=10 * ROUNDOFF.rtol, atol=10 * ROUNDOFF.atol)


def test_arithmetic_broadcast_and_sums(setup):
    qp, x, u, pt = setup
    X, U = pt["x"], pt["u"]
    cases = [
        (2 * x - x / 4 + 1.5, 2 * X - X / 4 + 1.5), (x + u, X + U), (-u + x[0], -U + X[0]),
        (x * np.arange(3.0), X * np.arange(3.0)), (x.sum(), X.sum()), (x.sum(axis=0), X.sum(0)),
        (x.sum(axis=1), X.sum(1)), (expr_sum([x[t] for t in range(4)]), X.sum(0)),
        (vstack([u, x[0]]), np.vstack([U, X[0]])), (hstack([u, x[1]]), np.hstack([U, X[1]])),
        (concatenate([x, u.reshape(1, 3)]), np.concatenate([X, U[None]])), (stack([u, u], axis=1), np.stack([U, U], 1)),
    ]
    for e, ref in cases:
        np.testing.assert_allclose(_value(qp, e, pt), ref, rtol=10 * ROUNDOFF.rtol, atol=10 * ROUNDOFF.atol)


def test_batch_matmul(setup, rng):
    qp, x, u, pt = setup
    As = rng.standard_normal((4, 2, 3))
    np.testing.assert_allclose(_value(qp, batch_matmul(As, x), pt), np.einsum("tij,tj->ti", As, pt["x"]), atol=10 * ROUNDOFF.atol)


def test_expressions_store_only_used_columns(setup):
    qp, x, u, pt = setup
    e = np.ones((3, 3)) @ x[2]
    assert e.cols.size == 3  # x[2] only, not all 12 entries of x


def test_shape_mismatch_names_both_shapes(setup):
    qp, x, u, pt = setup
    with pytest.raises(DimensionError, match=r"\(4, 3\).*\(2,\)|\(2,\).*\(4, 3\)"):
        x + np.ones(2)
    with pytest.raises(DimensionError, match=r"\(5, 2\).*\(3,\)"):
        np.ones((5, 2)) @ u
    with pytest.raises(InputError, match="not affine"):
        u @ u


def test_strict_comparisons_and_truth_value_refused(setup):
    qp, x, u, pt = setup
    with pytest.raises(TypeError, match="<="):
        u < 1
    with pytest.raises(TypeError, match="truth value"):
        bool(u + 1)


def test_nan_constant_refused(setup):
    qp, x, u, pt = setup
    with pytest.raises(InputError, match="NaN"):
        u + np.array([1.0, np.nan, 0.0])


def test_a_parametric_constant_times_an_expression_either_way_round(rng):
    """``c[0] * x[0]`` and ``x[0] * c[0]`` (c a parameter): the same product, the constant is the factor."""
    from qpcontrol import QP, sqnorm

    values = []
    for flip in (False, True):
        qp = QP()
        x = qp.variable("x", 2)
        c = qp.parameter("c", 2, np.array([2.0, 3.0]))
        e = c[0] * x[0] if flip else x[0] * c[0]
        qp.minimize(sqnorm(e - 1.0) + sqnorm(x[1] - c[1]))
        qp.update(c=np.array([4.0, -1.0]))
        values.append(qp.solve("daqp").x)
    np.testing.assert_allclose(values[0], [0.25, -1.0], atol=1e-12)
    np.testing.assert_allclose(values[1], values[0], atol=1e-12)

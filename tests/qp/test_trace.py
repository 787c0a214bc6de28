"""The traced form of each kernel against the kernels themselves, at the values of the trace and after updates.

Ground truth: the general path's value of the expression (``current(e)``, the kernels of
``qp/affine_ops.py`` on scipy.sparse), compared as dense matrices over the union of columns.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP
from qpcontrol.qp import batch_matmul, concatenate, hstack, vstack
from qpcontrol.qp.affine_map import Tape
from qpcontrol.qp.expressions import current
from qpcontrol.qp.sparse_ops import union_sorted
from qpcontrol.qp.trace import Tracer, Unsupported, ranges
from qpcontrol.tolerances import EXACT


def _dense(cols_all, cols, M, size):
    D = np.zeros((size, cols_all.size))
    if cols.size:
        D[:, np.searchsorted(cols_all, cols)] = sp.csr_matrix(M).toarray()
    return D


def _compare(tape, node, e):
    z = tape.vector()
    tape.run(z)
    ce = current(e)
    assert node.shape == ce.shape
    cols = union_sorted(node.cols, ce.cols)
    M_node = sp.csr_matrix((node.data.eval(z), node.indices, node.indptr), shape=(node.size, node.cols.size))
    got, want = _dense(cols, node.cols, M_node, node.size), _dense(cols, ce.cols, ce.M, ce.size)
    scale = 1.0 + np.max(np.abs(want), initial=0.0)
    np.testing.assert_allclose(got, want, rtol=0, atol=EXACT.atol * scale)
    np.testing.assert_allclose(node.const.eval(z), ce.const, rtol=0, atol=EXACT.atol * (1 + np.max(np.abs(ce.const))))


def _cases():
    """(name, builder(qp) -> expression); every parameter is refreshed with random values between checks."""
    def p(qp, name, shape, rng):
        return qp.parameter(name, shape, rng.standard_normal(shape))

    return [
        ("param @ x", lambda qp, x, X, rng: p(qp, "J", (3, 4), rng) @ x),
        ("param @ X (kron)", lambda qp, x, X, rng: p(qp, "J", (2, 4), rng) @ X),
        ("x @ param", lambda qp, x, X, rng: x @ p(qp, "R", (4, 2), rng)),
        ("X @ param (kron of the transpose)", lambda qp, x, X, rng: X @ p(qp, "R", (5, 2), rng)),
        ("X @ vector param", lambda qp, x, X, rng: X @ p(qp, "v", 5, rng)),
        ("vector param @ X", lambda qp, x, X, rng: p(qp, "v", 4, rng) @ X),
        ("target - J x", lambda qp, x, X, rng: p(qp, "y", 3, rng) - p(qp, "J", (3, 4), rng) @ x),
        ("param * x", lambda qp, x, X, rng: p(qp, "w", 4, rng) * x),
        ("x * param (broadcast)", lambda qp, x, X, rng: X * p(qp, "w", 5, rng)),
        ("x / param", lambda qp, x, X, rng: x / (3.0 + np.abs(rng.standard_normal()) + p(qp, "s", 4, rng) * 0.1)),
        ("(lo - q[i]) / dt", lambda qp, x, X, rng: (np.ones(2) - p(qp, "q", 4, rng)[[0, 2]]) / 0.01 + x[[0, 2]]),
        ("J (x - q) : bilinear constant", lambda qp, x, X, rng: p(qp, "J", (3, 4), rng) @ (x - p(qp, "q", 4, rng))),
        ("(J x) * scalar param", lambda qp, x, X, rng: (p(qp, "J", (3, 4), rng) @ x) * p(qp, "s", (), rng)),
        ("(2 J) @ x: parametric constant matrix", lambda qp, x, X, rng: (2.0 * p(qp, "J", (3, 4), rng)) @ x),
        ("W @ (y - J x)", lambda qp, x, X, rng: rng.standard_normal((2, 3)) @ (p(qp, "y", 3, rng)
                                                                             - p(qp, "J", (3, 4), rng) @ x)),
        ("sparse @ (J x)", lambda qp, x, X, rng: sp.random(2, 3, density=0.7, random_state=1, format="csr")
         @ (p(qp, "J", (3, 4), rng) @ x)),
        ("vstack", lambda qp, x, X, rng: vstack([p(qp, "J", (3, 4), rng) @ x, x[:3] + p(qp, "y", 3, rng)])),
        ("hstack", lambda qp, x, X, rng: hstack([p(qp, "A", (3, 2), rng) @ X[:2], X[1:] * 2.0])),
        ("concatenate with a parameter", lambda qp, x, X, rng: concatenate([p(qp, "J", (3, 4), rng) @ x,
                                                                            p(qp, "y", 2, rng)])),
        ("sum, axis sum, transpose, reshape, index", lambda qp, x, X, rng: (
            (p(qp, "A", (3, 2), rng) @ X[:2]).T.sum(axis=1) + (p(qp, "J", (3, 4), rng) @ x).sum()
            + (p(qp, "B", (2, 3), rng) @ X[1:]).reshape(10)[::2])),
        ("batch_matmul with parametric matrices", lambda qp, x, X, rng: batch_matmul(p(qp, "A", (4, 3, 5), rng), X[:4])),
        ("batch_matmul of a parametric expression", lambda qp, x, X, rng: batch_matmul(
            rng.standard_normal((3, 2, 5)), X[1:] - p(qp, "Y", (3, 5), rng))),
        ("batch_matmul, both parametric", lambda qp, x, X, rng: batch_matmul(
            p(qp, "A", (3, 2, 5), rng), X[1:] - p(qp, "Y", (3, 5), rng))),
    ]


@pytest.mark.parametrize("name, build", _cases(), ids=[c[0] for c in _cases()])
def test_traced_kernel_equals_the_kernel_before_and_after_updates(rng, name, build):
    qp = QP()
    x, X = qp.variable("x", 4), qp.variable("X", (4, 5))
    e = build(qp, x, X, rng)
    assert e.is_parametric
    tape = Tape()
    node = Tracer(tape).node(e)
    _compare(tape, node, e)
    for _ in range(3):
        qp.update(**{k: rng.standard_normal(v.shape) for k, v in qp.parameters.items()
                     if k != "s" or v.shape == ()})
        if "s" in qp.parameters and qp.parameters["s"].shape != ():
            qp.update(s=rng.uniform(0.5, 1.0, 4))
        _compare(tape, node, e)


def test_an_exact_zero_in_a_parameter_keeps_its_entry(rng):
    """The pattern is structural: a zero value is stored, so a later non-zero has a place."""
    qp = QP()
    x = qp.variable("x", 3)
    J = qp.parameter("J", (2, 3), np.zeros((2, 3)))
    e = J @ x - 1.0
    tape = Tape()
    node = Tracer(tape).node(e)
    assert node.nnz == 6
    qp.update(J=rng.standard_normal((2, 3)))
    _compare(tape, node, e)


def test_a_recipe_without_a_rule_is_unsupported():
    qp = QP()
    x = qp.variable("x", 2)
    e = qp.parameter("y", 2, np.ones(2)) - x
    e.op = lambda *a: None  # not a kernel of affine_ops
    with pytest.raises(Unsupported, match="no tracing rule"):
        Tracer(Tape()).node(e)


def test_ranges_is_the_concatenation_of_aranges(rng):
    starts, counts = rng.integers(0, 20, 6), rng.integers(0, 4, 6)
    want = np.concatenate([np.arange(s, s + c) for s, c in zip(starts, counts)])
    np.testing.assert_array_equal(ranges(starts, counts), want)

r"""The symbolic form of each kernel and of each parametric term, against independent numbers.

Ground truths: the general path's value of an expression (``current(e)``, the kernels of
``qp/affine_ops.py`` on scipy.sparse), compared as dense matrices over the union of columns, at the
values of the reading and after updates; and a task term's part of the program,
:math:`2sM^\top W M`, :math:`2sM^\top W d`, :math:`s\,d^\top W d` (eq. 88), computed densely with numpy.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP, sqnorm
from qpcontrol.qp import batch_matmul, concatenate, hstack, vstack
from qpcontrol.qp.expressions import current
from qpcontrol.qp.quadratic import check_weight
from qpcontrol.qp.sparse_ops import union_sorted
from qpcontrol.qp.symbolic import Symbolic, Unsupported
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT


def _dense(cols_all, cols, M, size):
    D = np.zeros((size, cols_all.size))
    if cols.size:
        D[:, np.searchsorted(cols_all, cols)] = sp.csr_matrix(M).toarray()
    return D


def _values(s, sym):
    """The symbolic ``M`` (a scipy matrix with its structural pattern) and ``d`` at the parameters' current values."""
    import casadi as ca

    z = np.concatenate([np.ravel(p.value) for p, _ in s.params])
    f = ca.Function("f", [s.z], [sym.M, sym.d])
    M, d = f(z)
    sparsity = sym.M.sparsity()
    M = sp.csc_matrix((np.asarray(ca.vec(M.nz[:])).ravel() if M.nnz() else np.zeros(0), sparsity.row(),
                       sparsity.colind()), shape=M.shape)
    return M, np.asarray(ca.DM(d)).ravel()


def _compare(s, sym, e):
    ce = current(e)
    assert sym.shape == ce.shape
    M, d = _values(s, sym)
    cols = union_sorted(sym.cols, ce.cols)
    got, want = _dense(cols, sym.cols, M, sym.size), _dense(cols, ce.cols, ce.M, ce.size)
    np.testing.assert_allclose(got, want, rtol=0, atol=EXACT.atol * (1.0 + np.max(np.abs(want), initial=0.0)))
    np.testing.assert_allclose(d, ce.const, rtol=0, atol=EXACT.atol * (1 + np.max(np.abs(ce.const))))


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
def test_each_kernel_read_on_symbols_equals_the_kernel_before_and_after_updates(rng, name, build):
    qp = QP()
    x, X = qp.variable("x", 4), qp.variable("X", (4, 5))
    e = build(qp, x, X, rng)
    assert e.is_parametric
    s = Symbolic()
    sym = s.node(e)
    _compare(s, sym, e)
    for _ in range(3):
        qp.update(**{k: rng.standard_normal(v.shape) for k, v in qp.parameters.items()
                     if k != "s" or v.shape == ()})
        if "s" in qp.parameters and qp.parameters["s"].shape != ():
            qp.update(s=rng.uniform(0.5, 1.0, 4))
        _compare(s, sym, e)


def test_an_exact_zero_in_a_parameter_keeps_its_entry(rng):
    """The pattern is structural: a zero value is stored, so a later non-zero has a place."""
    qp = QP()
    x = qp.variable("x", 3)
    J = qp.parameter("J", (2, 3), np.zeros((2, 3)))
    e = J @ x - 1.0
    s = Symbolic()
    sym = s.node(e)
    assert sym.M.nnz() == 6
    qp.update(J=rng.standard_normal((2, 3)))
    _compare(s, sym, e)


def test_a_recipe_without_a_rule_is_unsupported():
    qp = QP()
    x = qp.variable("x", 2)
    e = qp.parameter("y", 2, np.ones(2)) - x
    e.op = lambda *a: None  # not a kernel of affine_ops
    with pytest.raises(Unsupported, match="no symbolic rule"):
        Symbolic().node(e)


def _dense_term(qp, e, W, s):
    """``(P, q, r)`` of ``s * e' W e`` over the problem's flat x, densely with numpy from the kernels' ``current(e)``."""
    ce = current(e)
    prog = qp.compile(replay=False)
    n = prog.n
    M = np.zeros((ce.size, n))
    M[:, qp._assembled()[1](ce.cols)] = sp.csr_matrix(ce.M).toarray()
    Wd = np.diag(W) if np.ndim(W) == 1 else (W.toarray() if sp.issparse(W) else np.asarray(W))
    Wd = Wd if np.ndim(Wd) == 2 else Wd * np.eye(ce.size)
    return 2 * s * M.T @ Wd @ M, 2 * s * M.T @ Wd @ ce.const, s * ce.const @ Wd @ ce.const


@pytest.mark.parametrize("weight", ["scalar", "diagonal", "dense", "stage-wise parameter"])
def test_a_parametric_term_gives_eq_88_exactly_symmetric(rng, weight):
    T, k = 6, 3
    qp = QP()
    X = qp.variable("X", (T + 1, k))
    A = qp.parameter("A", (T, k, k), rng.standard_normal((T, k, k)))
    Y = qp.parameter("Y", (T, k), rng.standard_normal((T, k)))
    e = batch_matmul(A, X[:-1]) - X[1:] + Y
    W = {"scalar": 2.5, "diagonal": rng.uniform(0.5, 2, T * k), "dense": random_spd(rng, T * k),
         "stage-wise parameter": qp.parameter("W", (T, k, k), np.stack([random_spd(rng, k) for _ in range(T)]))}[weight]
    qp.minimize(0.7 * sqnorm(e, W))
    for i in range(3):
        if i:
            qp.update(A=rng.standard_normal((T, k, k)), Y=rng.standard_normal((T, k)))
        prog = qp.compile()
        assert qp.replays
        Wv = check_weight(W, T * k, "t", (T, k)) if weight.endswith("parameter") else W
        P0, q0, r0 = _dense_term(qp, e, Wv, 0.7)
        P = prog.P.toarray()
        np.testing.assert_allclose(P, P0, rtol=0, atol=EXACT.atol * (1 + np.abs(P0).max()))
        np.testing.assert_array_equal(P, P.T)  # exactly symmetric
        np.testing.assert_allclose(prog.q, q0, rtol=0, atol=EXACT.atol * (1 + np.abs(q0).max()))
        assert prog.r == pytest.approx(r0, rel=EXACT.rtol, abs=EXACT.atol)
    if weight.endswith("parameter"):  # a full (T, k, k) weight of X[1:] - A X[:-1]: per-stage blocks of (x_t, x_t+1)
        rows, cols = prog.P.nonzero()
        assert np.all(np.abs(rows // k - cols // k) <= 1)

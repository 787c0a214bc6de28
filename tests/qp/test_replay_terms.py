"""The replayed quadratic terms against 2 s M'WM, 2 s M'W d and s d'Wd computed densely with numpy."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP
from qpcontrol.qp import batch_matmul
from qpcontrol.qp.affine_map import Tape
from qpcontrol.qp.expressions import current
from qpcontrol.qp.layout import ColumnMap
from qpcontrol.qp.numbers import CasadiOps, NumpyOps, term_numbers
from qpcontrol.qp.quadratic import Term
from qpcontrol.qp.replay_terms import DenseGroup, Outputs, SparseTerm
from qpcontrol.qp.trace import Tracer
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT


def _dense_truth(e, W, s, n, cmap):
    ce = current(e)
    M = np.zeros((ce.size, n))
    M[:, cmap(ce.cols)] = sp.csr_matrix(ce.M).toarray()
    Wd = np.diag(W) if np.ndim(W) == 1 else (W.toarray() if sp.issparse(W) else np.asarray(W))
    Wd = Wd if np.ndim(Wd) == 2 else Wd * np.eye(ce.size)
    return 2 * s * M.T @ Wd @ M, 2 * s * M.T @ Wd @ ce.const, s * ce.const @ Wd @ ce.const


def _assemble(piece, y, n, ops=NumpyOps):
    P, q = np.zeros((n, n)), np.zeros(n)
    if ops is CasadiOps:  # the same definition on CasADi symbols of y, evaluated at y
        import casadi as ca

        ys = ca.SX.sym("y", y.size)
        f = ca.Function("piece", [ys], list(term_numbers(CasadiOps, piece, ys)))
        p, qloc, r = (np.asarray(ca.DM(v)).ravel() for v in f(y))
        r = float(r[0])
    else:
        p, qloc, r = term_numbers(ops, piece, y)
    np.add.at(P, (piece.P_rows, piece.P_cols), p)
    q[piece.q_pos] += qloc
    return P, q, r


@pytest.mark.parametrize("weight", ["scalar", "diagonal", "dense"])
@pytest.mark.parametrize("kind", ["dense group", "dense group on casadi", "sparse term"])
def test_term_contributions(rng, weight, kind):
    T, k = 6, 3
    qp = QP()
    X = qp.variable("X", (T + 1, k))
    A = qp.parameter("A", (T, k, k), rng.standard_normal((T, k, k)))
    Y = qp.parameter("Y", (T, k), rng.standard_normal((T, k)))
    e = batch_matmul(A, X[:-1]) - X[1:] + Y
    W = {"scalar": 2.5, "diagonal": rng.uniform(0.5, 2, T * k), "dense": random_spd(rng, T * k)}[weight]
    term = Term(e, W, 0.7, "t")
    cmap = ColumnMap([X], None)
    tape = Tape()
    node = Tracer(tape).node(e)
    out = Outputs()
    dense = kind.startswith("dense group")
    piece = DenseGroup([(term, node, W)], cmap, out) if dense else SparseTerm(term, node, W, cmap, out)
    A_map, c = out.finish(tape.width, 0)
    for _ in range(3):
        qp.update(A=rng.standard_normal((T, k, k)), Y=rng.standard_normal((T, k)))
        z = tape.vector()
        tape.run(z)
        y = A_map @ z + c
        P, q, r = _assemble(piece, y, cmap.n, CasadiOps if kind.endswith("casadi") else NumpyOps)
        P0, q0, r0 = _dense_truth(e, W, 0.7, cmap.n, cmap)
        scale = 1 + np.abs(P0).max()
        np.testing.assert_allclose(P, P0, rtol=0, atol=EXACT.atol * scale)
        np.testing.assert_array_equal(P, P.T)  # exactly symmetric
        np.testing.assert_allclose(q, q0, rtol=0, atol=EXACT.atol * (1 + np.abs(q0).max()))
        assert r == pytest.approx(r0, rel=EXACT.rtol, abs=EXACT.atol)


@pytest.mark.parametrize("kind", ["dense group", "sparse term"])
def test_a_stagewise_weight_keeps_its_block_diagonal_pattern(rng, kind):
    """The entries a piece writes into P are those of M' W M for a full (T, k, k) weight: per-stage blocks only
    (the dense group used to write its whole union of columns), and its values are the dense truth's."""
    T, k = 5, 3
    qp = QP()
    X = qp.variable("X", (T, k))
    Y = qp.parameter("Y", (T, k), rng.standard_normal((T, k)))
    Wp = qp.parameter("W", (T, k, k), np.stack([random_spd(rng, k) for _ in range(T)]))
    e = X - Y
    term = Term(e, Wp, 1.0, "t")
    from qpcontrol.qp.quadratic import check_weight

    W = check_weight(Wp, T * k, "t", (T, k))
    cmap = ColumnMap([X], None)
    tape = Tape()
    node = Tracer(tape).node(e)
    out = Outputs()
    dense = kind.startswith("dense group")
    piece = DenseGroup([(term, node, W)], cmap, out) if dense else SparseTerm(term, node, W, cmap, out)
    A_map, c = out.finish(tape.width, 0)
    z = tape.vector()
    tape.run(z)
    P, q, r = _assemble(piece, A_map @ z + c, cmap.n)
    assert piece.P_rows.size == T * k * k
    np.testing.assert_array_equal(piece.P_rows // k, piece.P_cols // k)
    P_ref, q_ref, r_ref = _dense_truth(e, W, 1.0, cmap.n, cmap)
    np.testing.assert_allclose(P, P_ref, rtol=0, atol=EXACT.atol * (1 + np.abs(P_ref).max()))
    np.testing.assert_allclose(q, q_ref, rtol=0, atol=EXACT.atol * (1 + np.abs(q_ref).max()))

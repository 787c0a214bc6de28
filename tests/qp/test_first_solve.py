"""The fast paths of a first solve (issue 19): each against an independent construction of the same thing.

The matrix-weight term, joins of variable slices, sums on disjoint columns, the column map of sorted
columns, the dense-constant CSR, the diagonal-block PSD check, the replay traced at the first update,
OSQP's form of a program, and the single-threaded dot product.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

from qpcontrol import QP, InputError, NonConvexError, sqnorm
from qpcontrol._arith import vdot
from qpcontrol.qp import hstack, vstack
from qpcontrol.qp.layout import ColumnMap
from qpcontrol.qp.sparse_ops import to_csr
from qpcontrol.solvers import osqp_
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import PSD_RTOL, ROUNDOFF


def _dense_stagewise(rng, T, k, zeros=True):
    W = np.stack([random_spd(rng, k) for _ in range(T)])
    if zeros:
        W[:, 0, 1:] = W[:, 1:, 0] = 0.0  # exact zeros the pattern must not keep
        if T > 1:
            W[1] = np.diag(np.diag(W[1]))
    return W


@pytest.mark.parametrize("kind", ["stagewise", "dense"])
def test_P_of_a_variable_with_a_matrix_weight_is_2sW(rng, kind):
    """``s * ||x||_W`` adds ``2 s W`` to P (its nonzeros only): against scipy's block_diag, and the general product."""
    T, k, s = 4, 3, 0.75
    W = _dense_stagewise(rng, T, k) if kind == "stagewise" else _dense_stagewise(rng, 1, T * k)[0]
    fast, general = QP(), QP()
    x, y = fast.variable("x", (T, k)), general.variable("x", (T, k))
    fast.minimize(s * sqnorm(x, W))
    general.minimize(s * sqnorm(1.0 * y, W))  # a scaled copy is not a plain selection: the general M'WM product
    P, Pg = fast.compile().P, general.compile().P
    Ws = 0.5 * (W + np.swapaxes(W, -1, -2))  # the weight is symmetrised when the term is made
    ref = 2 * s * (sla.block_diag(*Ws) if kind == "stagewise" else Ws)
    np.testing.assert_array_equal(P.toarray(), ref)
    assert P.nnz == np.count_nonzero(ref)
    for part in ("indptr", "indices", "data"):
        np.testing.assert_array_equal(getattr(P, part), getattr(Pg, part))


def test_shifted_selection_keeps_the_fast_path(rng):
    """``||x - c||_W`` is a selection plus a constant: its P, q and r are those of the expanded square."""
    T, k = 3, 2
    W, c = _dense_stagewise(rng, T, k, zeros=False), rng.standard_normal((T, k))
    W = 0.5 * (W + np.swapaxes(W, -1, -2))
    qp = QP()
    x = qp.variable("x", (T, k))
    qp.minimize(sqnorm(x - c, W))
    prog = qp.compile()
    Wb = sla.block_diag(*W)
    np.testing.assert_allclose(prog.P.toarray(), 2 * Wb, rtol=0, atol=ROUNDOFF.atol)
    np.testing.assert_allclose(prog.q, -2 * Wb @ c.ravel(), rtol=ROUNDOFF.rtol, atol=ROUNDOFF.atol)
    assert prog.r == pytest.approx(c.ravel() @ Wb @ c.ravel(), rel=ROUNDOFF.rtol)


def test_joins_of_variable_slices_are_the_stacked_values(rng):
    """hstack/vstack of slices (repeated, reversed declaration order, shifted) evaluate as numpy's stacks."""
    qp = QP()
    x, u = qp.variable("x", (4, 3)), qp.variable("u", (3, 2))
    c = rng.standard_normal((3, 3))
    exprs = {
        "stage": hstack([x[:-1], u]),
        "reversed": hstack([u, x[1:] + c]),
        "repeated": vstack([x[1:], x[:-1]]),
        "both": hstack([x[:-1], u, x[1:]]),
    }
    qp.minimize(sqnorm(x) + sqnorm(u))
    xv, uv = rng.standard_normal((4, 3)), rng.standard_normal((3, 2))
    at = {"x": xv, "u": uv}
    want = {
        "stage": np.hstack([xv[:-1], uv]),
        "reversed": np.hstack([uv, xv[1:] + c]),
        "repeated": np.vstack([xv[1:], xv[:-1]]),
        "both": np.hstack([xv[:-1], uv, xv[1:]]),
    }
    for name, e in exprs.items():
        assert np.all(np.diff(e.cols) > 0), name  # the expression invariant: sorted distinct columns
        np.testing.assert_array_equal(qp.evaluate(e, at), want[name], err_msg=name)


def test_sums_on_disjoint_columns_either_way_round(rng):
    qp = QP()
    x, u = qp.variable("x", (3, 2)), qp.variable("u", (3, 2))
    A, B = rng.standard_normal((2, 2)), rng.standard_normal((2, 2))
    xv, uv = rng.standard_normal((3, 2)), rng.standard_normal((3, 2))
    at = {"x": xv, "u": uv}
    for e, want in ((x @ A + u @ B, xv @ A + uv @ B), (u @ B + x @ A, uv @ B + xv @ A),
                    (x[1:] - x[:-1] + u[:-1], xv[1:] - xv[:-1] + uv[:-1])):
        np.testing.assert_allclose(qp.evaluate(e, at), want, rtol=ROUNDOFF.rtol, atol=ROUNDOFF.atol)
        assert np.all(np.diff(e.cols) > 0)


def test_column_map_of_sorted_and_shuffled_columns(rng):
    """The per-variable slices of sorted columns give the positions an explicit dictionary gives."""
    qp = QP()
    x, u, w = qp.variable("x", (3, 2)), qp.variable("u", 4), qp.variable("w", 2)
    qp.set_layout([u, w, x])  # a permuted layout
    cmap = ColumnMap([x, u, w], qp._layout)
    natural = np.concatenate([v.cols for v in (x, u, w)])
    table = dict(zip(natural.tolist(), qp._layout.tolist()))
    cols = np.sort(rng.choice(natural, 7, replace=False))
    np.testing.assert_array_equal(cmap(cols), [table[c] for c in cols.tolist()])
    shuffled = rng.permutation(cols)
    np.testing.assert_array_equal(cmap(shuffled), [table[c] for c in shuffled.tolist()])
    other = QP().variable("y", 2)
    for bad in (np.sort(np.concatenate([cols, other.cols])), np.concatenate([other.cols, cols])):
        with pytest.raises(InputError, match="does not belong to this problem"):
            cmap.check(bad)
    with pytest.raises(InputError, match="does not belong to this problem"):
        qp.subject_to(x[0] + other <= 1.0)


def test_dense_constant_to_csr_is_scipys(rng):
    a = rng.standard_normal((4, 7))
    a[a < 0.3] = 0.0
    a[0, 0] = -0.0
    for m in (a, a[1], np.zeros((2, 3))):
        got, want = to_csr(m), sp.csr_matrix(np.atleast_2d(m))
        assert got.shape == want.shape and got.has_canonical_format
        for part in ("indptr", "indices", "data"):
            np.testing.assert_array_equal(getattr(got, part), getattr(want, part))


def test_diagonal_stagewise_blocks_checked_as_the_factorisation_would():
    """Diagonal blocks: accepted exactly where the shifted Cholesky of the dense check succeeds."""
    T, k = 3, 2
    W = np.stack([np.diag([1.0, 2.0])] * T)
    inside = W.copy()
    inside[1, 1, 1] = -0.5 * PSD_RTOL  # within the round-off allowance (2 PSD_RTOL of the block's scale)
    outside = W.copy()
    outside[2, 0, 0] = -1e-6
    for weights, ok in ((W, True), (inside, True), (outside, False)):
        margin = 2.0 * PSD_RTOL * np.abs(weights).max(axis=(1, 2))
        try:
            np.linalg.cholesky(weights + margin[:, None, None] * np.eye(k))
            chol_ok = True
        except np.linalg.LinAlgError:
            chol_ok = False
        assert chol_ok == ok
        qp = QP()
        x = qp.variable("x", (T, k))
        if ok:
            qp.minimize(sqnorm(x, weights))
        else:
            with pytest.raises(NonConvexError, match="block 2 is not PSD"):
                sqnorm(x, weights)


def test_the_replay_is_traced_at_the_first_update_on_the_compiled_program(rng):
    qp = QP()
    x = qp.variable("x", 3)
    t = qp.parameter("t", 3, rng.standard_normal(3))
    qp.minimize(sqnorm(x - 1.0, random_spd(rng, 3)))
    qp.subject_to(x[:2] == t[:2], name="pin")
    first = qp.compile()
    assert qp._traced is None and qp._replay_due  # a problem solved once never traces it
    sol = qp.solve("osqp")
    np.testing.assert_allclose(sol[x][:2], t.value[:2], rtol=0, atol=1e-8)
    qp.update(t=rng.standard_normal(3))
    assert qp._traced is not None and qp.replays
    prog = qp.compile()
    assert prog.P is first.P and prog.C is first.C  # only l and u depend on t
    ref = qp.compile(replay=False)
    np.testing.assert_array_equal(prog.l, ref.l)
    np.testing.assert_array_equal(prog.u, ref.u)


def test_osqp_form_is_the_upper_triangle_and_the_stacked_bounds(rng):
    """Against scipy's own triu and vstack, with and without bounded columns."""
    for bounded in (False, True):
        qp = QP()
        x = qp.variable("x", 4, lb=-1.0 if bounded else None)
        qp.minimize(sqnorm(x, random_spd(rng, 4)))
        qp.subject_to(rng.standard_normal((2, 4)) @ x == rng.standard_normal(2))
        prog = qp.compile()
        Pu, _, A, l, u = osqp_.osqp_form(prog)
        cols = prog.bounded_columns()
        E = sp.csc_matrix((np.ones(cols.size), (np.arange(cols.size), cols)), shape=(cols.size, 4))
        for got, want in ((Pu, sp.triu(prog.P, format="csc")), (A, sp.vstack([prog.C, E], format="csc"))):
            assert got.has_sorted_indices
            np.testing.assert_array_equal(got.toarray(), want.toarray())
            assert got.nnz == want.nnz
        assert (A is prog.C) == (not bounded)
        np.testing.assert_array_equal(l, np.concatenate([prog.l, prog.lb[cols]]))
        np.testing.assert_array_equal(u, np.concatenate([prog.u, prog.ub[cols]]))
    D = sp.csc_matrix(np.diag([1.0, 2.0, 3.0]))
    assert osqp_._upper(D)[0] is D  # an upper triangular P is passed as it is


def test_vdot_is_the_exact_inner_product_to_round_off(rng):
    a, b = rng.standard_normal(20001), rng.standard_normal(20001)
    exact = float(sum(Fraction(float(p)) * Fraction(float(q)) for p, q in zip(a, b)))
    assert vdot(a, b) == pytest.approx(exact, rel=ROUNDOFF.rtol, abs=ROUNDOFF.atol * np.abs(a * b).sum())

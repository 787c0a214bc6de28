r"""Small dense kernels of the strict-priority certificate (:mod:`~qpcontrol.laws.ik._hier_daqp`).

A rank-revealing QR and a rank (LAPACK's column-pivoted Householder QR called directly: numpy's ``svd`` and
``qr`` spend most of their time outside LAPACK at these sizes), and the non-negative least squares
:math:`\min_{\mu\ge0}\|g_z + C\mu\|` that gives the multipliers of the joints at a limit: QR based with
scipy's NNLS where a sign is wrong (:func:`_nnls_residual`, the general case), in closed form for one row
(:func:`_row_nnls`) and by enumeration of the supports for at most three columns (:func:`_small_nnls`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dgeqp3 as _dgeqp3, dorgqr as _dorgqr, dtrtrs as _dtrtrs

__all__: list[str] = []  # private kernels, imported by name

F64 = NDArray[np.float64]


def _rrqr(B: F64, scale: float, rcond: float) -> tuple[int, F64, F64, NDArray[np.int32]]:
    r"""Rank-revealing QR of ``B`` (f, m): ``(rank, Q (f, f) orthogonal, R, pivots)``, :math:`B P = Q R`.

    LAPACK's column-pivoted Householder QR (``dgeqp3``, then ``dorgqr`` for
    the complete :math:`Q`), called directly: on these sizes numpy's
    ``svd``/``qr`` spend most of their 20–70 µs outside LAPACK.  The rank
    counts the :math:`|R_{ii}|` above ``rcond * scale`` (pivoting orders them
    decreasingly); the first ``rank`` columns of :math:`Q` span the range.
    """
    f, m = B.shape
    if m < f:  # zero columns: identity reflectors, pivoted last; dorgqr then gives the complete Q
        work = np.zeros((f, f))
        work[:, :m] = B
    else:
        work = B
    qr, piv, tau, _, _ = _dgeqp3(work)
    t = rcond * scale
    rank = 0
    if scale > 0:
        for i in range(min(f, m)):
            if abs(qr[i, i]) <= t:
                break
            rank += 1
    Q = _dorgqr(qr[:, :f], tau[:f])[0]
    return rank, Q, qr, piv - 1


def _rank(B: F64, scale: float, rcond: float) -> int:
    """The rank of ``B`` as :func:`_rrqr` counts it (column-pivoted QR), without forming ``Q``."""
    qr = _dgeqp3(B)[0]
    t = rcond * scale
    rank = 0
    for i in range(min(B.shape)):
        if abs(qr[i, i]) <= t:
            break
        rank += 1
    return rank


def _nnls_residual(gz: F64, C: F64) -> tuple[float, F64]:
    r""":math:`\min_{\mu\ge0}\|g_z + C\mu\|` and its :math:`\mu` (a basic least squares first, NNLS if a sign is wrong)."""
    m = C.shape[1]
    if m == 0:
        return _norm(gz), np.zeros(0)
    rank, Q, R, piv = _rrqr(C, _norm(C), 1e-12)
    c = Q.T @ gz
    mu = np.zeros(m)
    if rank:
        mu[piv[:rank]] = _dtrtrs(R[:rank, :rank], -c[:rank])[0]
    if mu.min() >= 0.0:
        return _norm(c[rank:]), mu
    from scipy.optimize import nnls

    mu = nnls(C, -gz)[0]
    return _norm(gz + C @ mu), mu


def _row_nnls(gz: F64, C: F64) -> tuple[float, F64]:
    r""":math:`\min_{\mu\ge0}|g + c^\top\mu|` for one row ``C`` = :math:`c^\top` (a level with one free direction).

    Zero where some :math:`c_i` has the sign opposite to :math:`g` (:math:`\mu_i = -g/c_i` on the largest such
    :math:`|c_i|`), else :math:`|g|` at :math:`\mu = 0`; the residual is recomputed from :math:`\mu`.
    """
    g = float(gz[0])
    c = C[0]
    mu = np.zeros(c.size)
    opp = -c if g > 0.0 else c  # entries > 0: the columns that push g towards zero
    i = int(np.argmax(opp))
    if g != 0.0 and opp[i] > 0.0:
        mu[i] = -g / float(c[i])
    return abs(g + float(c @ mu)), mu


def _small_nnls(gz: F64, C: F64, bound: float) -> tuple[float, F64] | None:
    r""":math:`\min_{\mu\ge0}\|g_z + C\mu\|` for at most three columns by enumeration of the supports, or ``None``.

    Each support :math:`S` of independent columns gives the least squares :math:`\mu_S` of
    :math:`C_S \mu_S = -g_z` (its :math:`|S| \times |S|` Gram system, by Cramer's rule in Python floats:
    numpy and LAPACK calls cost more than the arithmetic at these sizes); the non-negative one of least
    residual is the NNLS optimum (Caratheodory: an optimum has a support of independent columns).  The
    residual of the answer is recomputed directly, :math:`\|g_z + C\mu\|`, so an inaccurate Gram solve can
    only refuse: ``None`` (the caller then asks :func:`_nnls_residual`, QR based) wherever that residual is
    above ``bound`` or a Gram system is nearly singular.
    """
    p = C.shape[1]
    G = (C.T @ C).tolist()
    r = (C.T @ gz).tolist()
    best: tuple[float, list[float]] | None = None
    if p <= 2:  # the same enumeration written out (the common case: one or two joints at a limit)
        cands = []
        for i in range(p):  # one column: mu_i = -r_i / G_ii where that is >= 0
            if G[i][i] > 0.0 and -r[i] >= 0.0:
                m = -r[i] / G[i][i]
                cands.append((-r[i] * m, [m if j == i else 0.0 for j in range(p)]))
        if p == 2:
            det = G[0][0] * G[1][1] - G[0][1] * G[1][0]
            if det > 1e-12 * G[0][0] * G[1][1]:
                m0 = (-r[0] * G[1][1] + G[0][1] * r[1]) / det
                m1 = (-G[0][0] * r[1] + G[1][0] * r[0]) / det
                if m0 >= 0.0 and m1 >= 0.0:
                    cands.append((-r[0] * m0 - r[1] * m1, [m0, m1]))
        best = max(cands, key=lambda v: v[0]) if cands else None
    for mask in range(1, 1 << p) if p > 2 else ():
        S = [i for i in range(p) if mask >> i & 1]
        a = [[G[i][j] for j in S] for i in S]
        c = [-r[i] for i in S]
        if len(S) == 1:
            if a[0][0] <= 0.0:
                continue
            m = [c[0] / a[0][0]]
        elif len(S) == 2:
            det = a[0][0] * a[1][1] - a[0][1] * a[1][0]
            if det <= 1e-12 * a[0][0] * a[1][1]:
                continue
            m = [(c[0] * a[1][1] - a[0][1] * c[1]) / det, (a[0][0] * c[1] - a[1][0] * c[0]) / det]
        else:
            (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
            det = a00 * (a11 * a22 - a12 * a21) - a01 * (a10 * a22 - a12 * a20) + a02 * (a10 * a21 - a11 * a20)
            if det <= 1e-12 * a00 * a11 * a22:
                continue
            c0, c1, c2 = c
            m = [(c0 * (a11 * a22 - a12 * a21) - a01 * (c1 * a22 - a12 * c2) + a02 * (c1 * a21 - a11 * c2)) / det,
                 (a00 * (c1 * a22 - a12 * c2) - c0 * (a10 * a22 - a12 * a20) + a02 * (a10 * c2 - c1 * a20)) / det,
                 (a00 * (a11 * c2 - c1 * a21) - a01 * (a10 * c2 - c1 * a20) + c0 * (a10 * a21 - a11 * a20)) / det]
        if min(m) < 0.0:
            continue
        val = sum(ci * mi for ci, mi in zip(c, m))  # ||g||^2 - ||g + C mu||^2 at the support's least squares
        if best is None or val > best[0]:
            best = (val, [m[S.index(i)] if i in S else 0.0 for i in range(p)])
    mu = np.zeros(p) if best is None else np.array(best[1])
    res = _norm(gz + C @ mu)
    return (res, mu) if res <= bound else None


def _norm(a: F64) -> float:
    """Frobenius / Euclidean norm (one dot product: cheaper than ``numpy.linalg.norm`` on small arrays)."""
    f = a if a.ndim == 1 else a.ravel()
    return math.sqrt(f @ f)

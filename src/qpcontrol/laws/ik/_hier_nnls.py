r"""Small dense kernels of the strict-priority certificate (:mod:`~qpcontrol.laws.ik._hier_daqp`).

A rank-revealing QR and a rank (LAPACK's column-pivoted Householder QR called directly: numpy's ``svd`` and
``qr`` spend most of their time outside LAPACK at these sizes), and the non-negative least squares
:math:`\min_{\mu\ge0}\|g_z + C\mu\|` that gives the multipliers of the joints at a limit: QR based with
scipy's NNLS where a sign is wrong (:func:`_nnls_residual`; the loop's fast verdict has its own, in CasADi
symbols: :mod:`~qpcontrol.laws.ik._hier_nnls_sx`).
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


def _norm(a: F64) -> float:
    """Frobenius / Euclidean norm (one dot product: cheaper than ``numpy.linalg.norm`` on small arrays)."""
    f = a if a.ndim == 1 else a.ravel()
    return math.sqrt(f @ f)

r"""Shared kernels of the quadratic-loss laws of seed section 3 (eqs. 69-96).

Argument checks with one message template, and the three solves every law
of section 3 reduces to, on validated arrays:

* the soft-constraint minimiser of (69), in form (72) (an ``(n, n)`` Cholesky
  solve, used when ``n <= d``) or (74) (a ``(d, d)`` Cholesky solve, when ``d < n``);
* the hard-constraint minimiser (75) of (77), computed in the ``W``-scaled
  coordinates :math:`p = L^\top q` (:math:`W = L L^\top`) as the minimum-norm
  solution of :math:`(J L^{-\top}) p = y - Jh` by a QR factorisation, which does
  not square the condition number of ``J`` as :math:`(J W^{-1} J^\top)^{-1}` would;
* the precision :math:`C^{-1}` that a QP needs as the weight of a soft term.

No explicit inverse of a data matrix is formed for a closed form.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import lapack
from numpy.typing import NDArray

from .._validation import as_matrix, as_symmetric, as_vector
from ..exceptions import DimensionError, InputError

__all__ = ["check_matrix", "check_vector", "check_weight", "check_h", "soft_args", "hard_args", "soft_minimizer",
           "hard_minimizer", "precision", "spd_solve"]

F64 = NDArray[np.float64]
_dpotrf, _dpotrs = lapack.dpotrf, lapack.dpotrs


def check_matrix(value: Any, name: str, shape: tuple[int | None, int | None], context: str = "") -> F64:
    """A finite float copy of a 2-D matrix of ``shape`` (``None`` = any); ``context`` explains the shape."""
    try:
        return as_matrix(value, name, shape)
    except DimensionError as exc:
        raise DimensionError(f"{exc}{' (' + context + ')' if context else ''}") from None


def check_vector(value: Any, name: str, size: int, context: str = "") -> F64:
    """A finite float copy of a vector of ``size`` entries; ``context`` explains the size."""
    try:
        return as_vector(value, name, size)
    except DimensionError as exc:
        raise DimensionError(f"{exc}{' (' + context + ')' if context else ''}") from None


def check_weight(value: Any, name: str, size: int, context: str = "") -> F64:
    """A symmetric positive definite ``(size, size)`` copy (``NonConvexError`` otherwise)."""
    try:
        return as_symmetric(value, name, size, definite="pd")
    except DimensionError as exc:
        raise DimensionError(f"{exc}{' (' + context + ')' if context else ''}") from None


def check_h(value: Any, name: str, n: int, context: str = "") -> F64:
    """The nullspace target ``h`` (zeros when ``None``)."""
    return np.zeros(n) if value is None else check_vector(value, name, n, context)


def hard_args(J: Any, y: Any, W: Any, h: Any, *, jname: str = "J", yname: str = "y", hname: str = "h"
              ) -> tuple[F64, F64, F64, F64]:
    """Validated ``(J, y, W, h)`` of a hard-constraint law: ``J`` (d, n), ``y`` (d,), SPD ``W`` (n, n), ``h`` (n,)."""
    Jm = check_matrix(J, jname, (None, None))
    d, n = Jm.shape
    ctx = f"`{jname}` has shape {Jm.shape}"
    return Jm, check_vector(y, yname, d, ctx), check_weight(W, "W", n, ctx), check_h(h, hname, n, ctx)


def soft_args(J: Any, y: Any, W: Any, C: Any, h: Any, *, jname: str = "J", yname: str = "y"
              ) -> tuple[F64, F64, F64, F64, F64]:
    """Validated ``(J, y, W, C, h)`` of a soft-constraint law (``C`` SPD (d, d) is required)."""
    Jm, ym, Wm, hm = hard_args(J, y, W, h, jname=jname, yname=yname)
    if C is None:
        raise InputError("`C` (the task covariance, SPD (d, d)) is required")
    return Jm, ym, Wm, check_weight(C, "C", Jm.shape[0], f"`{jname}` has shape {Jm.shape}"), hm


def spd_solve(S: F64, B: F64, name: str) -> F64:
    """Solve ``S X = B`` for symmetric positive definite ``S`` (its lower triangle) by Cholesky.

    LAPACK ``dpotrf``/``dpotrs`` with ``info`` checked: the same factorisation as scipy's
    ``cho_factor``/``cho_solve`` without their wrappers' cost (about 20 us of a 7 x 7 solve
    here, against 2 us).  Non-finite data (an overflow in a product of validated inputs) is
    rejected first: this LAPACK's ``dpotrf`` factors a NaN diagonal without complaint.
    """
    if S.shape[0] == 0:
        return np.zeros(B.shape)
    if not (np.isfinite(S).all() and np.isfinite(B).all()):
        raise InputError(f"`{name}` or its right-hand side has NaN or infinite entries (an overflow?); "
                         "expected finite data")
    L, info = _dpotrf(S, lower=1)
    if info == 0:
        X, info = _dpotrs(L, B, lower=1)
    if info != 0:
        raise InputError(f"`{name}` is singular or not positive definite")
    return X


def precision(C: F64, name: str = "C") -> F64:
    """:math:`C^{-1}` by a Cholesky solve against the identity, symmetrised (the weight of a soft QP term)."""
    P = spd_solve(C, np.eye(C.shape[0]), name)
    out = 0.5 * P + 0.5 * P.T  # symmetrised without overflow (P + P' can overflow where P does not)
    if not np.isfinite(out).all():  # C^-1 itself overflowed: C is too close to singular to weigh a QP term
        raise InputError(f"`{name}` is too close to singular: its inverse (the QP weight of the term) overflows")
    return out


@np.errstate(over="ignore", invalid="ignore")  # an overflow reaches spd_solve, which names it
def soft_minimizer(J: F64, y: F64, W: F64, C: F64, h: F64) -> F64:
    r"""Minimiser of (69), :math:`h + J^\sharp_{WC}(y - Jh)`, in form (72) if ``n <= d`` else (74)."""
    d, n = J.shape
    r = y - J @ h
    if n <= d:
        CiJ = spd_solve(C, J, "C")  # (d, n) = C^-1 J
        return h + spd_solve(J.T @ CiJ + W, CiJ.T @ r, "J^T C^-1 J + W")  # (72)
    WiJt = spd_solve(W, J.T, "W")  # (n, d) = W^-1 J^T
    return h + WiJt @ spd_solve(J @ WiJt + C, r, "J W^-1 J^T + C")  # (74)


def hard_minimizer(J: F64, y: F64, W: F64, h: F64, *, jname: str, remedy: str) -> F64:
    r"""Minimiser (75) of (77), :math:`h + J^\sharp_W (y - Jh)`; ``J`` must have full row rank.

    With :math:`W = L L^\top` and :math:`B = J L^{-\top}`, the step is
    :math:`q - h = L^{-\top} B^+ (y - Jh)`, :math:`B^+ = Q R^{-\top}` from
    :math:`B^\top = QR`.  The rank of ``B`` (= rank of ``J``) is decided by
    numpy's rule (``matrix_rank``: singular values below
    :math:`\sigma_{\max}\max(d, n)\,\varepsilon`).

    Raises
    ------
    InputError
        If ``J`` has rank below ``d``; the message names ``jname`` and ``remedy``.
    """
    d, n = J.shape
    L = np.linalg.cholesky(W)
    # numpy's LU solve on the triangular factors: backward stable like a triangular solve, and it avoids
    # scipy's solve_triangular, whose per-call cost was seen to jump to milliseconds on this loaded machine
    Bt = np.linalg.solve(L, J.T)  # (n, d) = L^-1 J^T = B^T
    rank = int(np.linalg.matrix_rank(Bt))
    if rank < d:
        raise InputError(
            f"`{jname}` of shape {J.shape} has rank {rank} < {d} rows: the hard task constraint is singular "
            f"(no solution, or the pseudo-inverse (11) does not exist); {remedy}"
        )
    Q, R = np.linalg.qr(Bt)  # Q (n, d), R (d, d)
    p = Q @ np.linalg.solve(R.T, y - J @ h)  # B^+ (y - Jh) = Q R^-T (y - Jh)
    return h + np.linalg.solve(L.T, p)

r"""Matrix identities of section 1 of the seed notes (the Woodbury identity, eqs. 10, 38) and the weighted pseudo-inverses (eqs. 11, 12, 85).

No function forms the normal equations: the pseudo-inverses are computed from the whitened stack
(Cholesky factors :math:`W = L_W L_W^\top`, :math:`C = L_C L_C^\top`, then a Householder QR and
triangular solves), which is backward stable in the condition of that stack, not of its square.  The
Woodbury special case (38) is computed as its right-hand side states it, by Cholesky solves.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ._validation import as_matrix, as_symmetric
from .exceptions import InputError

__all__ = [
    "regularized_pinv",
    "regularized_pinv_dual",
    "weighted_pinv_right",
    "weighted_pinv_left",
    "woodbury_special",
    "woodbury_primal",
    "woodbury_dual",
    "nullspace_projector",
]


def _spd_solve(S: NDArray[np.float64], B: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    try:
        return sla.cho_solve(sla.cho_factor(S, lower=True), B)
    except np.linalg.LinAlgError:
        raise InputError(f"`{name}` is singular or not positive definite") from None


def _task_shapes(J: ArrayLike, W: ArrayLike | None, C: ArrayLike | None):
    Jm = as_matrix(J, "J")
    d, n = Jm.shape
    Wm = as_symmetric(W, "W", n, definite="pd") if W is not None else None
    Cm = as_symmetric(C, "C", d, definite="pd") if C is not None else None
    return Jm, Wm, Cm


def _chol(S: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    """The lower Cholesky factor of SPD ``S``."""
    try:
        return np.asarray(np.linalg.cholesky(S), dtype=np.float64)
    except np.linalg.LinAlgError:
        raise InputError(f"`{name}` is singular or not positive definite") from None


def _triangular_r(A: NDArray[np.float64], what: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The economic QR ``A = QR`` of a tall ``A``; ``R`` nonsingular in floating point, else ``InputError``."""
    Q, R = sla.qr(A, mode="economic")
    diag = np.abs(np.diag(R))
    if diag.size and not diag.min() > np.finfo(float).eps * diag.max() * max(A.shape):
        raise InputError(f"{what} is singular to working precision (its QR has a zero pivot)")
    return Q, R


def _primal(Jm: NDArray[np.float64], Wm: NDArray[np.float64] | None, Cm: NDArray[np.float64]) -> NDArray[np.float64]:
    r"""``(J' C^-1 J + W)^-1 J' C^-1`` as the least-squares solution of the whitened stack (``W`` may be ``None``).

    Column :math:`i` minimises :math:`\|L_C^{-1}(Jx - e_i)\|^2 + \|L_W^\top x\|^2`: with the stack
    :math:`A = (L_C^{-1}J;\ L_W^\top) = QR` and :math:`B = (L_C^{-1};\ 0)`, the answer is :math:`R^{-1}Q^\top B`.
    """
    Lc = _chol(Cm, "C")
    CiJ = sla.solve_triangular(Lc, Jm, lower=True)  # L_C^-1 J
    Ci = sla.solve_triangular(Lc, np.eye(Lc.shape[0]), lower=True)  # L_C^-1
    if Wm is None:
        A, B = CiJ, Ci
    else:
        n = Jm.shape[1]
        A, B = np.vstack([CiJ, _chol(Wm, "W").T]), np.vstack([Ci, np.zeros((n, Ci.shape[1]))])
    Q, R = _triangular_r(A, "the whitened stack (L_C^-1 J; L_W^T)")
    return sla.solve_triangular(R, Q.T @ B)


def _dual(Jm: NDArray[np.float64], Wm: NDArray[np.float64], Cm: NDArray[np.float64] | None) -> NDArray[np.float64]:
    r"""``W^-1 J' (J W^-1 J' + C)^-1`` from the QR of the whitened dual stack (``C`` may be ``None``).

    With :math:`G^\top = (L_W^{-1}J^\top;\ L_C^\top) = QR` (so :math:`J W^{-1} J^\top + C = R^\top R`) and
    :math:`Q_1` the first ``n`` rows of ``Q`` (:math:`L_W^{-1}J^\top = Q_1 R`), the answer is
    :math:`L_W^{-\top} Q_1 R^{-\top}`.
    """
    Lw = _chol(Wm, "W")
    n = Jm.shape[1]
    WiJt = sla.solve_triangular(Lw, Jm.T, lower=True)  # L_W^-1 J^T
    Gt = WiJt if Cm is None else np.vstack([WiJt, _chol(Cm, "C").T])
    Q, R = _triangular_r(Gt, "the whitened dual stack (L_W^-1 J^T; L_C^T)")
    return sla.solve_triangular(Lw.T, sla.solve_triangular(R, Q[:n].T).T, lower=False)


def _require_rank(Jm: NDArray[np.float64], rank: int, what: str, fn: str) -> None:
    got = int(np.linalg.matrix_rank(Jm))
    if got < rank:
        raise InputError(f"{fn} needs J of full {what} rank {rank}; got rank {got} (use regularized_pinv for rank-deficient J)")


def regularized_pinv(J: ArrayLike, W: ArrayLike, C: ArrayLike) -> NDArray[np.float64]:
    r"""Regularised pseudo-inverse, primal form: :math:`J^\sharp_{WC} = (J^\top C^{-1} J + W)^{-1} J^\top C^{-1}`.

    Left-hand side of the Woodbury identity of section 1 and eq. (85); an
    ``(n, n)`` problem, computed by QR of the whitened stack (module docstring).  Exists for any full-rank or rank-deficient ``J`` when
    ``W`` and ``C`` are symmetric positive definite.

    Parameters
    ----------
    J : array_like, shape (d, n)
    W : array_like, shape (n, n)
        Symmetric positive definite metric on ``q``.
    C : array_like, shape (d, d)
        Symmetric positive definite task covariance.

    Raises
    ------
    DimensionError, NonConvexError
    """
    return _primal(*_task_shapes(J, W, C))


def regularized_pinv_dual(J: ArrayLike, W: ArrayLike, C: ArrayLike) -> NDArray[np.float64]:
    r"""Regularised pseudo-inverse, dual form: :math:`W^{-1} J^\top (J W^{-1} J^\top + C)^{-1}` (a ``(d, d)`` problem).

    Equal to :func:`regularized_pinv` by the Woodbury identity (section 1, eq. 85).

    Raises
    ------
    DimensionError, NonConvexError
    """
    return _dual(*_task_shapes(J, W, C))


def weighted_pinv_right(J: ArrayLike, W: ArrayLike) -> NDArray[np.float64]:
    r"""Eq. (11): :math:`J^\sharp_W = W^{-1} J^\top (J W^{-1} J^\top)^{-1}`, a right inverse (:math:`J J^\sharp_W = I_d`).

    Exists iff ``J`` has full row rank ``d`` (``d <= n``); it is the limit
    :math:`C \to 0` of :func:`regularized_pinv` and the minimiser of
    :math:`\|q\|_W` subject to :math:`Jq = y` (eqs. 75, 77).

    Raises
    ------
    InputError
        If ``J`` does not have full row rank.
    """
    Jm, Wm, _ = _task_shapes(J, W, None)
    _require_rank(Jm, Jm.shape[0], "row", "weighted_pinv_right")
    return _dual(Jm, Wm, None)


def weighted_pinv_left(J: ArrayLike, C: ArrayLike) -> NDArray[np.float64]:
    r"""Eq. (12), corrected: :math:`J^\sharp_C = (J^\top C^{-1} J)^{-1} J^\top C^{-1}`, a left inverse (:math:`J^\sharp_C J = I_n`).

    The notes print :math:`(J C^{-1} J^\top)^{-1} J^\top C^{-1}`, whose
    shapes do not even agree (``C`` is ``d x d``); the form here is the limit
    :math:`W \to 0` of :func:`regularized_pinv` (errata E2).  Exists iff ``J``
    has full column rank ``n`` (``d >= n``).

    Raises
    ------
    InputError
        If ``J`` does not have full column rank.
    """
    Jm, _, Cm = _task_shapes(J, None, C)
    _require_rank(Jm, Jm.shape[1], "column", "weighted_pinv_left")
    return _primal(Jm, None, Cm)


def woodbury_special(A: ArrayLike, B: ArrayLike) -> NDArray[np.float64]:
    r"""Eq. (38): :math:`(A^{-1} + B)^{-1} = A - A (A + B^{-1})^{-1} A` for SPD ``A``, ``B``; returns the right side.

    Raises
    ------
    DimensionError, NonConvexError
    """
    Am = as_symmetric(A, "A", definite="pd")
    Bm = as_symmetric(B, "B", Am.shape[0], definite="pd")
    Binv = _spd_solve(Bm, np.eye(Bm.shape[0]), "B")
    out = Am - Am @ _spd_solve(Am + Binv, Am, "A + B^-1")
    return 0.5 * (out + out.T)


def nullspace_projector(J: ArrayLike, Jpinv: ArrayLike) -> NDArray[np.float64]:
    r"""Null-space projector :math:`I_n - J^\sharp J` for a pseudo-inverse ``Jpinv`` of ``J`` (eqs. 71, 75, 93)."""
    Jm = as_matrix(J, "J")
    P = as_matrix(Jpinv, "Jpinv", (Jm.shape[1], Jm.shape[0]))
    return np.eye(Jm.shape[1]) - P @ Jm


#: the left side of the Woodbury identity of section 1, :math:`(J^\top C^{-1} J + W)^{-1} J^\top C^{-1}`.
woodbury_primal = regularized_pinv
#: the right side of the Woodbury identity of section 1, :math:`W^{-1} J^\top (J W^{-1} J^\top + C)^{-1}`.
woodbury_dual = regularized_pinv_dual

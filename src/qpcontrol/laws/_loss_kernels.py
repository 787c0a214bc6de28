r"""Shared kernels of the quadratic-loss laws of seed section 3 (eqs. 69-96).

Argument checks with one message template, and the three solves every law
of section 3 reduces to, on validated arrays:

* the soft-constraint minimiser of (69) as one least-squares problem of the whitened stack
  (:func:`whitened_minimizer`, a Householder QR; never the normal equations of (70)-(74), which
  square the condition number);
* the hard-constraint minimiser (75) of (77), computed in the ``W``-scaled
  coordinates :math:`p = L^\top q` (:math:`W = L L^\top`) as the minimum-norm
  solution of :math:`(J L^{-\top}) p = y - Jh` by a QR factorisation, which does
  not square the condition number of ``J`` as :math:`(J W^{-1} J^\top)^{-1}` would;
* the precision :math:`C^{-1}` that a QP needs as the weight of a soft term.

No explicit inverse of a data matrix is formed for a closed form.

**The whitening.**  With :math:`W = L_W L_W^\top` and :math:`C = L_C L_C^\top` (Cholesky,
:math:`L` lower triangular), :math:`\|v\|_{C^{-1}} = \|L_C^{-1} v\|^2` and, completing the square in
(69), :math:`\|q\|_W - 2h^\top W q = \|L_W^\top (q - h)\|^2 - \|h\|_W`.  So (69) is, up to a constant,

.. math::
    \min_q\ \Big\| \begin{pmatrix} L_C^{-1} J \\ L_W^\top \end{pmatrix} q
    - \begin{pmatrix} L_C^{-1} y \\ L_W^\top h \end{pmatrix} \Big\|^2,

whose normal equations are (70).  A Householder QR of this stack is backward stable: the answer
is the exact minimiser for data perturbed by a few round-offs, so its error is within a small
multiple of the least-squares condition number of the stack times eps (the normal equations'
is the *square* of the stack's condition number).  Where :math:`d < n` the same problem is solved
in its dual, minimum-norm form (74) without forming :math:`J W^{-1} J^\top + C`:
with :math:`B = L_C^{-1} J L_W^{-\top}` and :math:`s = L_C^{-1}(y - Jh)`, the step
:math:`p = L_W^\top (q - h)` is the first block of the minimum-norm solution of
:math:`(B \;\; I_d)(p; e) = s`, i.e. :math:`p = Q_1 R^{-\top} s` from the QR
factorisation :math:`(B^\top; I_d) = QR` (a :math:`(n + d) \times d` QR).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import lapack
from numpy.typing import NDArray

from .._validation import as_matrix, as_symmetric, as_vector
from ..exceptions import DimensionError, InputError

__all__ = ["check_matrix", "check_vector", "check_weight", "check_h", "soft_args", "hard_args", "soft_minimizer",
           "hard_minimizer", "precision", "spd_solve", "cholesky_factor", "whitened_minimizer", "stack_lstsq",
           "min_norm_step"]

F64 = NDArray[np.float64]
_dpotrf, _dpotrs = lapack.dpotrf, lapack.dpotrs
_dtrtrs, _dgeqrf, _dormqr = lapack.dtrtrs, lapack.dgeqrf, lapack.dormqr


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


def cholesky_factor(S: F64, name: str) -> F64:
    """The lower Cholesky factor of SPD ``S`` (its lower triangle; the upper triangle of the result is zero)."""
    if S.shape[0] == 0:
        return np.zeros((0, 0))
    if not np.isfinite(S).all():
        raise InputError(f"`{name}` has NaN or infinite entries (an overflow?); expected finite data")
    L, info = _dpotrf(S, lower=1, clean=1)
    if info != 0:
        raise InputError(f"`{name}` is singular or not positive definite")
    return L


def _finite_or_raise(arrays: tuple[F64, ...], what: str) -> None:
    if not all(np.isfinite(a).all() for a in arrays):
        raise InputError(f"{what} has NaN or infinite entries (an overflow?); expected finite data")


def _tri_solve(T: F64, B: F64, *, lower: bool, trans: bool, what: str) -> F64:
    """``T^{-1} B`` or ``T^{-T} B`` for triangular ``T`` (LAPACK ``dtrtrs``: backward stable); ``B`` 1-D or 2-D."""
    if T.shape[0] == 0:
        return np.zeros(B.shape)
    X, info = _dtrtrs(T, B if B.ndim == 2 else B[:, None], lower=int(lower), trans=int(trans))
    if info != 0:
        raise InputError(f"{what} is singular (a zero on the diagonal of its triangular factor)")
    return X if B.ndim == 2 else X[:, 0]


def stack_lstsq(S: F64, n: int, what: str) -> F64:
    r"""The least-squares solution of ``S[:, :n] x ~ S[:, n:]`` by a Householder QR of the augmented ``S``.

    ``S`` has at least ``n + 1`` rows; the QR of ``[A | b]`` leaves :math:`R` and :math:`Q^	op b` in its
    leading rows, and :math:`x = R^{-1} (Q^	op b)_{1:n}` (Golub & Van Loan, sec. 5.3).  Backward stable.
    """
    qr, _, _, info = _dgeqrf(S)
    if info != 0:  # pragma: no cover - only for illegal arguments
        raise InputError(f"{what}: QR factorisation failed (info {info})")
    x = _tri_solve(qr[:n, :n], qr[:n, n:], lower=False, trans=False, what=what)
    _finite_or_raise((x,), what)
    return x


def min_norm_step(B: F64, s: F64, what: str) -> F64:
    r"""The ``p`` of :math:`\min_p \|p\|^2 + \|Bp - s\|^2` for ``B`` (d, n), ``d < n``, as a minimum-norm problem.

    :math:`(p; e)` is the minimum-norm solution of :math:`(B \;\; I_d)(p; e) = s`; with
    :math:`(B^	op; I_d) = QR` (Householder, :math:`(n + d) 	imes d`) it is :math:`Q R^{-	op} s`.
    Backward stable; never forms :math:`B B^	op + I`.
    """
    d, n = B.shape
    K = np.empty((n + d, d))
    K[:n] = B.T
    K[n:] = np.eye(d)
    qr, tau, _, info = _dgeqrf(K)
    if info != 0:  # pragma: no cover - only for illegal arguments
        raise InputError(f"{what}: QR factorisation failed (info {info})")
    c = np.zeros((n + d, 1))
    c[:d, 0] = _tri_solve(qr[:d, :d], s, lower=False, trans=True, what=what)
    qc, _, info = _dormqr("L", "N", qr, tau, c, max(1, 4 * (n + d)))
    if info != 0:  # pragma: no cover - only for illegal arguments
        raise InputError(f"{what}: applying Q failed (info {info})")
    return qc[:n, 0]


@np.errstate(over="ignore", invalid="ignore")  # an overflow is checked and named below
def whitened_minimizer(A: F64, b: F64, U: F64, h: F64 | None, what: str = "the whitened stack") -> F64:
    r""":math:`rg\min_x \|Ax - b\|^2 + \|U(x - h)\|^2` for upper triangular nonsingular ``U`` (n, n), by QR.

    ``A`` (d, n) and ``b`` (d,) are the whitened task rows :math:`L_C^{-1} J`, :math:`L_C^{-1} y`,
    ``U`` is :math:`L_W^	op` (module docstring).  ``d >= n``: the QR of the stack
    :math:`(A \;|\; b;\ U \;|\; Uh)`; ``d < n``: the minimum-norm form (:func:`min_norm_step`) with
    :math:`B = A U^{-1}`, :math:`s = b - Ah`, :math:`x = h + U^{-1} p`.  ``h=None`` means zero.
    """
    d, n = A.shape
    if n == 0 or d == 0:  # no unknowns, or no task: the regulariser alone, q = h
        return np.zeros(n) if h is None else h.copy()
    if d >= n:
        S = np.empty((d + n, n + 1))
        S[:d, :n], S[:d, n] = A, b
        S[d:, :n], S[d:, n] = U, 0.0 if h is None else U @ h
        _finite_or_raise((S,), what)
        return stack_lstsq(S, n, what)[:, 0]
    Bt = _tri_solve(U, A.T, lower=False, trans=True, what="W")  # (n, d) = U^-T A^T = B^T
    s = b if h is None else b - A @ h
    _finite_or_raise((Bt, s), what)
    x = _tri_solve(U, min_norm_step(Bt.T, s, what), lower=False, trans=False, what="W")
    if h is not None:
        x = x + h
    _finite_or_raise((x,), what)
    return x


def soft_minimizer(J: F64, y: F64, W: F64, C: F64, h: F64) -> F64:
    r"""Minimiser of (69) by a QR of the whitened stack :math:`(L_C^{-1} J;\ L_W^	op)` (module docstring)."""
    d, n = J.shape
    Lc = cholesky_factor(C, "C")
    with np.errstate(over="ignore", invalid="ignore"):
        A = _tri_solve(Lc, np.column_stack([J, y]), lower=True, trans=False, what="C")  # L_C^-1 [J | y]
    _finite_or_raise((A,), "`C^-1/2 J` (the whitened task)")
    U = cholesky_factor(W, "W").T
    return whitened_minimizer(A[:, :n], A[:, n], U, h, "the whitened stack (L_C^-1 J; L_W^T)")


def hard_minimizer(J: F64, y: F64, W: F64, h: F64 | None, *, jname: str, remedy: str,
                   grad: F64 | None = None) -> F64:
    r"""Minimiser (75) of (77), :math:`h + J^\sharp_W (y - Jh)`; ``J`` must have full row rank.

    With :math:`W = L L^\top`, :math:`z = L^\top q` and :math:`B = J L^{-\top}`, (77) is
    :math:`\min \|z - L^\top h\|^2` s.t. :math:`Bz = y`.  From the complete QR
    :math:`B^\top = (Q_1\ Q_2)(R; 0)` the solution splits into its row-space and null-space parts,

    .. math::
        z = Q_1 R^{-\top} y + Q_2 Q_2^\top L^\top h, \qquad q = L^{-\top} z,

    each computed on its own, so a large ``h`` never cancels against the correction
    :math:`J^\sharp_W (y - Jh)` as the printed residual form does (with :math:`W = 10^{-16} I` in
    (79), :math:`h = -W^{-1}\nabla H` is :math:`10^{16}` times the answer).  ``grad`` instead of ``h``:
    the target :math:`h = -W^{-1}\nabla H` of (79), whitened as :math:`L^\top h = -L^{-1}\nabla H`
    without forming ``h``.  The rank of ``B`` (= rank of ``J``) is decided by numpy's SVD rule
    (``matrix_rank``: singular values below :math:`\sigma_{\max}\max(d, n)\,\varepsilon`).

    Raises
    ------
    InputError
        If ``J`` has rank below ``d``; the message names ``jname`` and ``remedy``.
    """
    d, n = J.shape
    L = cholesky_factor(W, "W")
    Bt = _tri_solve(L, J.T, lower=True, trans=False, what="W")  # (n, d) = L^-1 J^T = B^T
    rank = int(np.linalg.matrix_rank(Bt)) if d else 0
    if rank < d:
        raise InputError(
            f"`{jname}` of shape {J.shape} has rank {rank} < {d} rows: the hard task constraint is singular "
            f"(no solution, or the pseudo-inverse (11) does not exist); {remedy}"
        )
    zh: F64 | None = None
    if grad is not None:
        zh = -_tri_solve(L, grad, lower=True, trans=False, what="W")  # L^T h = -L^-1 grad
    elif h is not None:
        zh = L.T @ h
    Q, R = np.linalg.qr(Bt, mode="complete")  # Q (n, n), R (n, d)
    z = Q[:, :d] @ _tri_solve(R[:d], y, lower=False, trans=True, what=f"`{jname}`") if d else np.zeros(n)
    if zh is not None:
        Q2 = Q[:, d:]
        z = z + Q2 @ (Q2.T @ zh)
    q = _tri_solve(L, z, lower=True, trans=True, what="W")  # L^-T z
    _finite_or_raise((q,), f"the solution of the hard constraint `{jname}` q = y")
    return q

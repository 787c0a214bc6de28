r"""The general quadratic loss of seed section 3.1 (eqs. 69-77) and ridge regression (section 3.2).

For :math:`J \in \mathbb R^{d\times n}`, :math:`y \in \mathbb R^d`, symmetric
positive definite :math:`W` (n x n) and :math:`C` (d x d), and :math:`h \in \mathbb R^n`,

.. math::
    L(q) = \|q\|_W + \|y - Jq\|_{C^{-1}} - 2 h^\top W q \qquad (69)

with the notes' convention :math:`\|v\|_A = v^\top A v` (a *squared* norm; errata E13).
Setting the gradient :math:`2Wq - 2J^\top C^{-1}(y - Jq) - 2Wh` to zero gives
(70); the Woodbury identity and eq. (10) give the equivalent forms (71)-(74):

.. math::
    q^* &= (J^\top C^{-1} J + W)^{-1}(J^\top C^{-1} y + W h) && (70)\\
        &= h + (J^\top C^{-1} J + W)^{-1} J^\top C^{-1}(y - Jh) && (72)\\
        &= h + W^{-1} J^\top (J W^{-1} J^\top + C)^{-1}(y - Jh). && (74)

Limits (each shown numerically in ``tests/laws/test_quadratic_loss.py``):

* :math:`C \to 0` (needs ``J`` of full row rank): (75),
  :math:`q^* = h + J^\sharp_W (y - Jh)`, the solution of the hard-constraint problem (77);
  the error is linear in :math:`\|C\|`;
* :math:`W \to 0` (needs ``J`` of full column rank): :math:`q^* = J^\sharp_C y` with the
  corrected (12) (errata E2); then :math:`I - J^\sharp_C J = 0` and ``h`` has *no* effect
  (errata E14);
* :math:`W = \lambda I` and :math:`C = \sigma I`: the identities (76), exact at finite :math:`\lambda, \sigma`.

Ridge regression, :math:`\min_\beta \|y - X\beta\| + \lambda\|\beta\|`, is (76) with
:math:`J = X`, :math:`C = I`, :math:`W = \lambda I`, :math:`h = 0`:
:math:`\beta^* = (X^\top X + \lambda I)^{-1} X^\top y = X^\top (X X^\top + \lambda I)^{-1} y`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_scalar
from ..exceptions import InputError, UnknownNameError
from ..qp import QP, sqnorm
from ._fast_path import soft_fast
from ._loss_kernels import (
    check_matrix, check_vector, hard_args, hard_minimizer, precision, soft_args, soft_minimizer, spd_solve,
    whitened_minimizer,
)

__all__ = [
    "QuadraticLossForms",
    "quadratic_loss_minimizer",
    "quadratic_loss_forms",
    "hard_constraint_minimizer",
    "ridge_regression",
    "build_quadratic_loss_qp",
    "build_hard_constraint_qp",
    "build_ridge_regression_qp",
]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class QuadraticLossForms:
    r"""The minimiser of (69) computed in each of the printed forms (70)-(74).

    Attributes
    ----------
    eq70, eq71, eq72, eq73, eq74 : ndarray, shape (n,)
        :math:`q^*` as (70) ... (74) print it; index with ``forms["70"]`` too.
    """

    eq70: F64
    eq71: F64
    eq72: F64
    eq73: F64
    eq74: F64

    def __getitem__(self, key: str) -> F64:
        if key not in ("70", "71", "72", "73", "74"):
            raise UnknownNameError(f"forms are keyed '70' ... '74'; got {key!r}")
        return getattr(self, f"eq{key}")

    def as_dict(self) -> dict[str, F64]:
        """The five forms keyed ``"70"`` ... ``"74"``."""
        return {k: self[k] for k in ("70", "71", "72", "73", "74")}


def quadratic_loss_minimizer(J: ArrayLike, y: ArrayLike, W: ArrayLike, C: ArrayLike,
                             h: ArrayLike | None = None) -> F64:
    r"""The minimiser :math:`q^*` of the general quadratic loss (69).

    Computed as one least-squares problem of the whitened stack
    :math:`\min_q \|(L_C^{-1} J;\ L_W^\top) q - (L_C^{-1} y;\ L_W^\top h)\|^2` (:math:`C = L_C L_C^\top`,
    :math:`W = L_W L_W^\top`; its normal equations are (70)) by a Householder QR when ``n <= d``, and in
    its minimum-norm dual form (74) by a QR of size ``(n + d, d)`` when ``d < n``
    (:mod:`qpcontrol.laws._loss_kernels`).  Backward stable: the error is within a small multiple of the
    stack's least-squares condition number times eps, where the printed forms (70)-(74)
    (:func:`quadratic_loss_forms`) square that condition number.
    Implements eqs. (69)-(74) of the seed notes; see docs/errata.md E13.

    Parameters
    ----------
    J : array_like, shape (d, n)
    y : array_like, shape (d,)
    W : array_like, shape (n, n)
        Symmetric positive definite metric on ``q``.
    C : array_like, shape (d, d)
        Symmetric positive definite covariance of the soft constraint :math:`y \approx Jq`.
    h : array_like, shape (n,), optional
        Target of the term :math:`-2 h^\top W q` (default 0).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    DimensionError
        If the shapes do not agree with ``J``.
    NonConvexError
        If ``W`` or ``C`` is not symmetric positive definite.
    InputError
        On NaN or infinite data or a non-symmetric weight.

    Notes
    -----
    Plain float64 arrays with a ``W`` and ``C`` seen before take the fast path of
    :mod:`qpcontrol.laws._fast_path` (weights validated and factored once, memoised by
    content); every other call, and any the fast path cannot finish, runs the full validation,
    so bad input raises the same error either way.
    """
    fast = soft_fast(J, y, W, C, h)  # memoised weights, full validation as the fallback
    if fast is not None:
        return fast
    Jm, ym, Wm, Cm, hm = soft_args(J, y, W, C, h)
    return soft_minimizer(Jm, ym, Wm, Cm, hm)


def quadratic_loss_forms(J: ArrayLike, y: ArrayLike, W: ArrayLike, C: ArrayLike,
                         h: ArrayLike | None = None) -> QuadraticLossForms:
    r"""All five printed forms (70)-(74) of the minimiser of (69), each computed literally (by solves).

    For teaching and tests: these are the normal equations and their Woodbury duals, which square the
    condition number of the problem (at ``cond(J) = 1e6`` with ``W = 1e-14 I`` they lose about four digits
    more than :func:`quadratic_loss_minimizer`, the backward-stable default).

    With :math:`A = J^\top C^{-1} J + W` and :math:`K = W^{-1} J^\top (J W^{-1} J^\top + C)^{-1}`:
    (70) :math:`A^{-1}(J^\top C^{-1} y + Wh)`; (71) :math:`A^{-1} J^\top C^{-1} y + (I - A^{-1} J^\top C^{-1} J) h`;
    (72) :math:`A^{-1} J^\top C^{-1}(y - Jh) + h`; (73) :math:`K y + (I - K J) h`; (74) :math:`K (y - Jh) + h`.
    Implements eqs. (70)-(74) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`quadratic_loss_minimizer`.
    """
    Jm, ym, Wm, Cm, hm = soft_args(J, y, W, C, h)
    n = Jm.shape[1]
    CiJ = spd_solve(Cm, Jm, "C")  # C^-1 J
    A = Jm.T @ CiJ + Wm
    primal = lambda rhs: spd_solve(A, rhs, "J^T C^-1 J + W")  # noqa: E731
    WiJt = spd_solve(Wm, Jm.T, "W")
    K = spd_solve(Jm @ WiJt + Cm, WiJt.T, "J W^-1 J^T + C").T  # (n, d)
    return QuadraticLossForms(
        eq70=primal(CiJ.T @ ym + Wm @ hm),
        eq71=primal(CiJ.T @ ym) + (np.eye(n) - primal(CiJ.T @ Jm)) @ hm,
        eq72=primal(CiJ.T @ (ym - Jm @ hm)) + hm,
        eq73=K @ ym + (np.eye(n) - K @ Jm) @ hm,
        eq74=K @ (ym - Jm @ hm) + hm,
    )


def hard_constraint_minimizer(J: ArrayLike, y: ArrayLike, W: ArrayLike, h: ArrayLike | None = None) -> F64:
    r"""Eq. (75): :math:`q^* = J^\sharp_W y + (I - J^\sharp_W J) h = h + J^\sharp_W (y - Jh)`, the solution of (77).

    (77) is :math:`\min_q \|q\|_W - 2h^\top W q` subject to :math:`Jq = y`; it has a
    unique solution for every ``y`` iff ``J`` has full row rank ``d`` (errata E15).
    Computed without forming :math:`(J W^{-1} J^\top)^{-1}` (see
    :mod:`qpcontrol.laws._loss_kernels`).  Implements eqs. (75), (77) of the seed notes.

    Raises
    ------
    InputError
        If ``J`` does not have full row rank (use :func:`quadratic_loss_minimizer`
        with a small ``C`` instead), or on bad data.
    DimensionError, NonConvexError
        On shapes that do not agree with ``J`` or a ``W`` that is not SPD.
    """
    Jm, ym, Wm, hm = hard_args(J, y, W, h)
    return hard_minimizer(Jm, ym, Wm, hm, jname="J",
                          remedy="relax the constraint with quadratic_loss_minimizer(J, y, W, C, h) and a small C")


def ridge_regression(X: ArrayLike, y: ArrayLike, lam: float, *, form: str = "auto") -> F64:
    r"""Ridge regression (section 3.2): :math:`\beta^* = \arg\min \|y - X\beta\| + \lambda \|\beta\|`.

    ``form="auto"`` (the default): the least-squares problem of the stack
    :math:`\min_\beta \|(X;\ \sqrt\lambda I_n)\beta - (y;\ 0)\|^2` by a Householder QR when
    :math:`n \le d`, or its minimum-norm dual (a QR of :math:`(X^\top/\sqrt\lambda;\ I_d)`) when
    :math:`d < n` (:func:`~qpcontrol.laws._loss_kernels.whitened_minimizer`): backward stable, its error
    within a small multiple of the stack's condition number times eps.  The printed forms, for
    teaching and tests (they square the condition number: at :math:`\mathrm{cond}(X) = 10^6`,
    :math:`\lambda = 10^{-12}` they lose about ten digits more than ``auto``):
    ``form="primal"``: :math:`(X^\top X + \lambda I_n)^{-1} X^\top y`;
    ``form="dual"``: the notes' :math:`X^\top (X X^\top + \lambda I_d)^{-1} y` (eq. (76) with
    :math:`C = I_d`, :math:`W = \lambda I_n`, :math:`h = 0`).

    Parameters
    ----------
    X : array_like, shape (d, n)
        ``d`` samples of ``n`` inputs.
    y : array_like, shape (d,)
    lam : float
        Ridge :math:`\lambda > 0` (a normal float: a subnormal has lost its precision).
    form : {"auto", "primal", "dual"}

    Raises
    ------
    InputError
        If ``lam <= 0`` or subnormal, ``form`` is unknown, or on bad data.
    DimensionError
        If ``y`` does not have ``d`` entries.
    """
    Xm = check_matrix(X, "X", (None, None))
    d, n = Xm.shape
    ym = check_vector(y, "y", d, f"`X` has shape {Xm.shape}")
    lv = _ridge(lam)
    if form not in ("auto", "primal", "dual"):
        raise InputError(f"`form` must be 'auto', 'primal' or 'dual'; got {form!r}")
    if form == "primal":
        return spd_solve(Xm.T @ Xm + lv * np.eye(n), Xm.T @ ym, "X^T X + lam I")
    if form == "dual":
        return Xm.T @ spd_solve(Xm @ Xm.T + lv * np.eye(d), ym, "X X^T + lam I")
    return whitened_minimizer(Xm, ym, np.sqrt(lv) * np.eye(n), None, "the stack (X; sqrt(lam) I)")


def _ridge(lam: Any) -> float:
    if isinstance(lam, (bool, np.bool_)) or np.ndim(lam) != 0:
        raise InputError(f"`lam` must be a positive number; got {lam!r} ({type(lam).__name__}, shape {np.shape(lam)})")
    lv = as_scalar(lam, "lam")
    if not lv > 0:
        raise InputError(f"`lam` must be positive (a ridge); got {lv!r}")
    if lv < np.finfo(float).tiny:
        raise InputError(f"`lam` must be a normal float (>= {np.finfo(float).tiny:.3g}); got the subnormal {lv!r}, "
                         "which has lost its precision")
    return lv


def build_quadratic_loss_qp(J: ArrayLike, y: ArrayLike, W: ArrayLike, C: ArrayLike,
                            h: ArrayLike | None = None) -> QP:
    r"""The loss (69) as an unconstrained QP: variable ``q``; parameters ``J``, ``y``, ``h``.

    Objective ``sqnorm(q, W) + sqnorm(y - J q, C^-1) - 2 (W h)' q``, equal to (69)
    itself (``sol.objective`` is :math:`L(q^*)`).  ``qp.update(J=..., y=..., h=...)``
    changes the data in place; ``W`` and ``C`` are fixed at build time.
    Implements eq. (69) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`quadratic_loss_minimizer`.
    """
    Jm, ym, Wm, Cm, hm = soft_args(J, y, W, C, h)
    d, n = Jm.shape
    qp = QP()
    q = qp.variable("q", n)
    Jp, yp, hp = qp.parameter("J", (d, n), Jm), qp.parameter("y", d, ym), qp.parameter("h", n, hm)
    qp.minimize(sqnorm(q, Wm, name="regulariser ||q||_W") + sqnorm(yp - Jp @ q, precision(Cm), name="task")
                - 2 * ((hp @ Wm) @ q))
    return qp


def build_hard_constraint_qp(J: ArrayLike, y: ArrayLike, W: ArrayLike, h: ArrayLike | None = None) -> QP:
    r"""Problem (77) as an equality-constrained QP: variable ``q``; parameters ``J``, ``y``, ``h``.

    :math:`\min_q \|q\|_W - 2h^\top W q` subject to ``J q == y`` (constraint ``"constraint"``);
    its solution is (75) when ``J`` has full row rank.  Implements eq. (77) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        On shapes that do not agree with ``J``, a ``W`` that is not SPD, or bad data.
    """
    Jm, ym, Wm, hm = hard_args(J, y, W, h)
    d, n = Jm.shape
    qp = QP()
    q = qp.variable("q", n)
    Jp, yp, hp = qp.parameter("J", (d, n), Jm), qp.parameter("y", d, ym), qp.parameter("h", n, hm)
    qp.minimize(sqnorm(q, Wm, name="||q||_W") - 2 * ((hp @ Wm) @ q))
    qp.subject_to(Jp @ q == yp, name="constraint")
    return qp


def build_ridge_regression_qp(X: ArrayLike, y: ArrayLike, lam: float) -> QP:
    r"""Ridge regression (section 3.2) as a QP: variable ``beta``; parameters ``X``, ``y``.

    Objective :math:`\|y - X\beta\| + \lambda\|\beta\|` (squared norms, the notes' convention).

    Raises
    ------
    InputError, DimensionError
        As :func:`ridge_regression`.
    """
    Xm = check_matrix(X, "X", (None, None))
    d, n = Xm.shape
    ym = check_vector(y, "y", d, f"`X` has shape {Xm.shape}")
    lv = _ridge(lam)
    qp = QP()
    beta = qp.variable("beta", n)
    Xp, yp = qp.parameter("X", (d, n), Xm), qp.parameter("y", d, ym)
    qp.minimize(sqnorm(yp - Xp @ beta, name="squared error") + sqnorm(beta, lv, name="ridge"))
    return qp

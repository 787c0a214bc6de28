r"""Regularised (singularity-robust) inverse kinematics (seed section 3.4, eqs. 83-87).

.. math::
    \dot q^* = \arg\min_{\dot q}\ \|\dot q\|_W + \|\dot y - J\dot q\|_{C^{-1}} - 2h^\top W\dot q \qquad (83)

    \dot q^* = J^\sharp_{WC}\dot y + (I_n - J^\sharp_{WC} J) h, \qquad
    J^\sharp_{WC} = (J^\top C^{-1} J + W)^{-1} J^\top C^{-1} = W^{-1}J^\top (J W^{-1} J^\top + C)^{-1}
    \qquad (84)\text{-}(85)

(the loss (69) with :math:`q \to \dot q`, :math:`y \to \dot y`).  It exists for every ``J``,
singular or not, and is bounded uniformly in ``J``: with :math:`B = C^{-1/2} J W^{-1/2}`,
:math:`W^{1/2}(\dot q^* - h) = (B^\top B + I)^{-1} B^\top C^{-1/2}(\dot y - Jh)` and
:math:`\|(B^\top B + I)^{-1} B^\top\|_2 = \max_\sigma \sigma/(1 + \sigma^2) \le 1/2`, so

.. math::
    \|\dot q^* - h\|_W \le \tfrac12 \|\dot y - Jh\|_{C^{-1}}, \qquad
    \|\dot q^* - h\|_2 \le \frac{\|\dot y - Jh\|_2}{2\sqrt{\lambda_{\min}(W)\,\lambda_{\min}(C)}},

attained when :math:`B` has a singular value 1 along the task error.  The hard-constraint law
(79) instead grows like :math:`1/\sigma_{\min}(J)` near a singularity.

Discrete time (86)-(87), :math:`\hat\phi` linearised at :math:`q_{t-1}`:
:math:`q_t = q_{t-1} + J^\sharp_{WC}[y_t - \phi(q_{t-1})] + (I_n - J^\sharp_{WC} J) h`.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import InputError
from ...qp import QP, apply, sqnorm
from .._fast_path import soft_fast
from .._loss_kernels import check_weight, precision, soft_args, soft_minimizer
from ._common import add_step_limits, add_velocity_limits, check_limits, evaluate_map, linearized_error, step_args
from .limits import JointLimits

__all__ = ["regularized_ik", "regularized_ik_step", "build_regularized_ik_qp", "build_regularized_ik_step_qp"]

F64 = NDArray[np.float64]


def regularized_ik(J: ArrayLike, ydot: ArrayLike, W: ArrayLike, C: ArrayLike, h: ArrayLike | None = None) -> F64:
    r"""Eq. (84): :math:`\dot q^* = J^\sharp_{WC}\dot y + (I - J^\sharp_{WC}J)h`, the minimiser of (83).

    Computed as (72) (``n <= d``) or (74) (``d < n``); bounded for every ``J`` (module
    docstring).  Implements eqs. (83)-(85) of the seed notes.

    Parameters
    ----------
    J : array_like, shape (d, n)
        Task Jacobian (any rank).
    ydot : array_like, shape (d,)
    W : array_like, shape (n, n)
        Symmetric positive definite metric on :math:`\dot q`.
    C : array_like, shape (d, d)
        Symmetric positive definite task covariance (the regulariser).
    h : array_like, shape (n,), optional
        Nullspace target (default 0).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    DimensionError
        If ``ydot``, ``W``, ``C`` or ``h`` do not match ``J``.
    NonConvexError
        If ``W`` or ``C`` is not symmetric positive definite.
    InputError
        On NaN/Inf data.

    Notes
    -----
    Plain float64 arrays with a ``W`` and ``C`` seen before take the fast path of
    :mod:`qpcontrol.laws._fast_path` (weights validated and factored once, memoised by
    content); every other call, and any the fast path cannot finish, runs the full validation,
    so bad input raises the same error either way.
    """
    fast = soft_fast(J, ydot, W, C, h)  # memoised weights, full validation as the fallback
    if fast is not None:
        return fast
    return soft_minimizer(*soft_args(J, ydot, W, C, h, yname="ydot"))


def regularized_ik_step(phi: Any, J: Any, q_prev: ArrayLike, y_t: ArrayLike, W: ArrayLike, C: ArrayLike,
                        h: ArrayLike | None = None, *, at: ArrayLike | None = None) -> F64:
    r"""Eq. (87): :math:`q_t = q_{t-1} + J^\sharp_{WC}[y_t - \phi(q_{t-1})] + (I - J^\sharp_{WC}J)h`.

    ``at`` linearises :math:`\phi` at another point (as :func:`~qpcontrol.motion_rate_step`).
    Implements eqs. (86)-(87) of the seed notes.

    Parameters
    ----------
    phi, J : casadi.Function or callable
        Task map (d,) and its Jacobian (d, n).
    q_prev : array_like, shape (n,)
    y_t : array_like, shape (d,)
    W : array_like, shape (n, n)
    C : array_like, shape (d, d)
    h : array_like, shape (n,), optional
    at : array_like, shape (n,), optional

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    DimensionError, NonConvexError, InputError
        On mismatched shapes, weights that are not SPD, or failing/non-finite maps.
    """
    qv, yv, Wm, hv, av = step_args(q_prev, y_t, W, h, at)
    Cm = check_weight(C, "C", yv.size, f"`y_t` has {yv.size} entries")
    Jm, e = linearized_error(phi, J, qv, yv, av)
    return qv + soft_minimizer(Jm, e, Wm, Cm, hv)


def build_regularized_ik_qp(J: ArrayLike, ydot: ArrayLike, W: ArrayLike, C: ArrayLike, h: ArrayLike | None = None,
                            *, limits: JointLimits | None = None, q: ArrayLike | None = None) -> QP:
    r"""Problem (83) as a QP: variable ``dq``; parameters ``J``, ``ydot``, ``h`` (and ``q``).

    Objective ``sqnorm(dq, W) + sqnorm(ydot - J dq, C^-1) - 2 (W h)' dq`` (equal to (83)),
    no equality constraint; ``limits`` as in :func:`~qpcontrol.build_motion_rate_qp`
    (position limits need ``q``, which becomes the parameter ``q``).  Build once, then
    ``qp.update(J=..., ydot=..., q=...)`` and re-solve per control step.
    Implements eq. (83) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`regularized_ik`, and for ``limits`` that do not fit or lack ``q``.
    """
    Jm, ym, Wm, Cm, hm = soft_args(J, ydot, W, C, h, yname="ydot")
    d, n = Jm.shape
    lim = check_limits(limits, n, q)
    qp = QP()
    dq = qp.variable("dq", n)
    Jp, yp, hp = qp.parameter("J", (d, n), Jm), qp.parameter("ydot", d, ym), qp.parameter("h", n, hm)
    qp.minimize(sqnorm(dq, Wm, name="||dq||_W") + sqnorm(yp - Jp @ dq, precision(Cm), name="task")
                - 2 * ((hp @ Wm) @ dq))
    if lim is not None:
        qpar = qp.parameter("q", n, as_vector(q, "q", n)) if lim.needs_q else None
        add_velocity_limits(qp, dq, lim, qpar)
    return qp


def build_regularized_ik_step_qp(phi: Any, J: Any, q_prev: ArrayLike, y_t: ArrayLike, W: ArrayLike, C: ArrayLike,
                                 h: ArrayLike | None = None, *, limits: JointLimits | None = None,
                                 exact: bool = False) -> QP:
    r"""Problem (86) as a QP: variable ``q`` (:math:`q_t`); parameters ``q_prev``, ``y``, ``h`` (+ ``J``, ``phi``).

    Objective :math:`\|q - q_{t-1}\|_W + \|y_t - \hat\phi(q)\|_{C^{-1}} - 2h^\top W q` with
    :math:`\hat\phi(q) = \phi(q_{t-1}) + J(q_{t-1})(q - q_{t-1})` from the parameters ``phi`` and ``J``;
    with ``exact=True`` the exact :math:`\phi(q)` through :func:`qpcontrol.apply` (an NLP;
    ``qp.linearize(at={"q": q_prev})`` gives (86)).  ``limits`` as in
    :func:`~qpcontrol.build_motion_rate_step_qp`.  Implements eq. (86) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`regularized_ik_step`; ``InputError`` if ``exact`` and ``phi`` is not a casadi Function.
    """
    qv, yv, Wm, hv, _ = step_args(q_prev, y_t, W, h, None)
    n, d = qv.size, yv.size
    Cm = check_weight(C, "C", d, f"`y_t` has {d} entries")
    lim = check_limits(limits, n, qv)
    qp = QP()
    q = qp.variable("q", n)
    qpp, yp, hp = qp.parameter("q_prev", n, qv), qp.parameter("y", d, yv), qp.parameter("h", n, hv)
    if exact:
        if not isinstance(phi, ca.Function):
            raise InputError(f"exact=True needs `phi` as a casadi.Function; got {type(phi).__name__}")
        evaluate_map(phi, qv, "phi", (d,))
        task = sqnorm(apply(phi, q) - yp, precision(Cm), name="task")
    else:
        Jm, e = linearized_error(phi, J, qv, yv, None)
        Jp, php = qp.parameter("J", (d, n), Jm), qp.parameter("phi", d, yv - e)
        task = sqnorm(yp - php - Jp @ (q - qpp), precision(Cm), name="task")
    qp.minimize(sqnorm(q - qpp, Wm, name="||q - q_prev||_W") + task - 2 * ((hp @ Wm) @ q))
    if lim is not None:
        add_step_limits(qp, q, lim, qpp)
    return qp

r"""Motion rate control, i.e. pseudo-inverse kinematics (seed section 3.3, eqs. 78-82).

Velocity form: given the task Jacobian :math:`J` (d x n, full row rank), a task velocity
:math:`\dot y` and the gradient :math:`\nabla H(q)` of a joint-space potential,

.. math::
    \dot q^* = \arg\min_{\dot q}\ \|\dot q\|_W + 2\nabla H^\top \dot q
    \ \text{ s.t. }\ J\dot q = \dot y \qquad (78)

    \dot q^* = J^\sharp_W \dot y - (I_n - J^\sharp_W J) W^{-1}\nabla H, \qquad (79)

which is (75) with :math:`h = -W^{-1}\nabla H` (then :math:`-2h^\top W\dot q = 2\nabla H^\top \dot q`):
the nullspace motion descends :math:`H`, :math:`\nabla H^\top \dot q^* \le 0` when :math:`\dot y = 0`.

Discrete time: (80) is :math:`\min_{q_t} \|q_t - q_{t-1}\|_W - 2h^\top W q_t` s.t. :math:`\phi(q_t) = y_t`;
linearising :math:`\phi` at :math:`q_{t-1}` gives (81) and its solution (82),

.. math:: q_t = q_{t-1} + J^\sharp_W [y_t - \phi(q_{t-1})] + (I_n - J^\sharp_W J) h. \qquad (82)

One step (82) does not satisfy :math:`\phi(q_t) = y_t`.  Re-linearising at the latest
iterate :math:`a` with the objective still anchored at :math:`q_{t-1}` (``at=a``) converges to the
solution of (80), linearly: it is the SQP iteration that omits the constraint curvature
:math:`\sum_i \mu_i \nabla^2\phi_i` from the Hessian (errata E16).

``J`` must have full row rank; at a singular configuration the hard constraint
is singular and the law raises, pointing to :func:`~qpcontrol.regularized_ik` (eqs. 83-85).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import InputError
from ...qp import QP, apply, sqnorm
from .._loss_kernels import hard_args, hard_minimizer
from ._common import add_step_limits, add_velocity_limits, check_limits, evaluate_map, linearized_error, step_args
from .limits import JointLimits

__all__ = ["motion_rate", "motion_rate_step", "build_motion_rate_qp", "build_motion_rate_step_qp"]

F64 = NDArray[np.float64]

_REMEDY = ("use regularized_ik (eqs. 83-85), which relaxes the task constraint and stays bounded "
           "at and near singular configurations")


def motion_rate(J: ArrayLike, ydot: ArrayLike, W: ArrayLike, grad_H: ArrayLike | None = None) -> F64:
    r"""Eq. (79): :math:`\dot q^* = J^\sharp_W \dot y - (I - J^\sharp_W J) W^{-1} \nabla H`, the solution of (78).

    Implements eqs. (78)-(79) of the seed notes (eq. (75) with :math:`h = -W^{-1}\nabla H`);
    see docs/errata.md E15.

    Parameters
    ----------
    J : array_like, shape (d, n)
        Task Jacobian of full row rank ``d <= n``.
    ydot : array_like, shape (d,)
        Task velocity.
    W : array_like, shape (n, n)
        Symmetric positive definite metric of :math:`\|\dot q\|_W`.
    grad_H : array_like, shape (n,), optional
        Gradient of the joint-space potential :math:`H(q)` (default 0).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    InputError
        If ``J`` is rank-deficient (a singular configuration; the message points to
        :func:`~qpcontrol.regularized_ik`), or on NaN/Inf data.
    DimensionError
        If ``ydot``, ``W`` or ``grad_H`` do not match ``J``.
    NonConvexError
        If ``W`` is not symmetric positive definite.
    """
    Jm, ym, Wm, gm = hard_args(J, ydot, W, grad_H, yname="ydot", hname="grad_H")
    return hard_minimizer(Jm, ym, Wm, None, jname="J", remedy=_REMEDY, grad=gm)


def motion_rate_step(phi: Any, J: Any, q_prev: ArrayLike, y_t: ArrayLike, W: ArrayLike,
                     h: ArrayLike | None = None, *, at: ArrayLike | None = None) -> F64:
    r"""Eq. (82): one linearised step :math:`q_t = q_{t-1} + J^\sharp_W[y_t - \phi(q_{t-1})] + (I - J^\sharp_W J)h`.

    With ``at = a`` the constraint of (80) is linearised at ``a`` instead of
    :math:`q_{t-1}` (the objective stays anchored at :math:`q_{t-1}`):
    :math:`q_t = q_{t-1} + h + J(a)^\sharp_W\,[y_t - \phi(a) - J(a)(q_{t-1} - a) - J(a) h]`.
    Iterating ``a <- q_t`` converges to the solution of (80) (module docstring).
    Implements eqs. (80)-(82) of the seed notes; see docs/errata.md E16.

    Parameters
    ----------
    phi, J : casadi.Function or callable
        :math:`q \mapsto \phi(q)` (d,) and :math:`q \mapsto J(q)` (d, n), e.g. ``PlanarArm.fk``, ``.jacobian``.
    q_prev : array_like, shape (n,)
    y_t : array_like, shape (d,)
        Task target.
    W : array_like, shape (n, n)
        Symmetric positive definite metric.
    h : array_like, shape (n,), optional
        Nullspace displacement target (default 0).
    at : array_like, shape (n,), optional
        Linearisation point (default ``q_prev``).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    InputError
        If ``J(a)`` is rank-deficient (points to :func:`~qpcontrol.regularized_ik_step`), or
        ``phi``/``J`` fail or return non-finite values.
    DimensionError
        If ``phi(q)``/``J(q)`` or the arguments do not have matching shapes.
    NonConvexError
        If ``W`` is not symmetric positive definite.
    """
    qv, yv, Wm, hv, av = step_args(q_prev, y_t, W, h, at)
    Jm, e = linearized_error(phi, J, qv, yv, av)
    return qv + hard_minimizer(Jm, e, Wm, hv, jname="J(q)", remedy=_REMEDY.replace("regularized_ik", "regularized_ik_step"))


def build_motion_rate_qp(J: ArrayLike, ydot: ArrayLike, W: ArrayLike, grad_H: ArrayLike | None = None, *,
                         limits: JointLimits | None = None, q: ArrayLike | None = None) -> QP:
    r"""Problem (78) as a QP: variable ``dq``; parameters ``J``, ``ydot``, ``grad_H`` (and ``q``).

    :math:`\min \|\dot q\|_W + 2\nabla H^\top \dot q` s.t. ``J @ dq == ydot`` (constraint ``"task"``),
    plus ``limits`` (:class:`JointLimits`, constraints ``limits.dq``, ``limits.q_min``, ``limits.q_max``).
    With position limits the configuration ``q`` is required and becomes the parameter ``q``:
    ``qp.update(J=..., ydot=..., q=...)`` then re-solves in place.  Implements eq. (78) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`motion_rate`, and for ``limits`` that do not fit ``n`` joints or lack ``q``.
    """
    Jm, ym, Wm, gm = hard_args(J, ydot, W, grad_H, yname="ydot", hname="grad_H")
    d, n = Jm.shape
    lim = check_limits(limits, n, q)
    qp = QP()
    dq = qp.variable("dq", n)
    Jp, yp, gp = qp.parameter("J", (d, n), Jm), qp.parameter("ydot", d, ym), qp.parameter("grad_H", n, gm)
    qp.minimize(sqnorm(dq, Wm, name="||dq||_W") + 2 * (gp @ dq))
    qp.subject_to(Jp @ dq == yp, name="task")
    if lim is not None:
        qpar = qp.parameter("q", n, as_vector(q, "q", n)) if lim.needs_q else None
        add_velocity_limits(qp, dq, lim, qpar)
    return qp


def build_motion_rate_step_qp(phi: Any, J: Any, q_prev: ArrayLike, y_t: ArrayLike, W: ArrayLike,
                              h: ArrayLike | None = None, *, limits: JointLimits | None = None,
                              exact: bool = False) -> QP:
    r"""Problem (81) (or (80) with ``exact=True``) as a QP: variable ``q`` (the posture :math:`q_t`).

    Objective :math:`\|q - q_{t-1}\|_W - 2h^\top W q`; parameters ``q_prev``, ``y`` (:math:`y_t`), ``h``.
    ``exact=False``: constraint ``"task"`` ``J @ (q - q_prev) == y - phi`` with the parameters ``J``
    (:math:`J(q_{t-1})`) and ``phi`` (:math:`\phi(q_{t-1})`), evaluated here; update all of them per step.
    ``exact=True``: the nonlinear constraint :math:`\phi(q) = y_t` through :func:`qpcontrol.apply` (an
    NLP, e.g. for ``casadi:ipopt``); ``phi`` must be a ``casadi.Function`` and ``qp.linearize(at=...)``
    gives (81).  ``limits`` (with ``dt`` the step duration) become ``limits.q``, ``limits.dq_min``,
    ``limits.dq_max``.  Implements eqs. (80)-(81) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`motion_rate_step`; ``InputError`` if ``exact`` and ``phi`` is not a casadi Function.
    """
    qv, yv, Wm, hv, _ = step_args(q_prev, y_t, W, h, None)
    n, d = qv.size, yv.size
    lim = check_limits(limits, n, qv)
    qp = QP()
    q = qp.variable("q", n)
    qpp, yp, hp = qp.parameter("q_prev", n, qv), qp.parameter("y", d, yv), qp.parameter("h", n, hv)
    qp.minimize(sqnorm(q - qpp, Wm, name="||q - q_prev||_W") - 2 * ((hp @ Wm) @ q))
    if exact:
        if not isinstance(phi, ca.Function):
            raise InputError(f"exact=True needs `phi` as a casadi.Function; got {type(phi).__name__}")
        evaluate_map(phi, qv, "phi", (d,))
        qp.subject_to(apply(phi, q) == yp, name="task")
    else:
        Jm, e = linearized_error(phi, J, qv, yv, None)
        Jp, php = qp.parameter("J", (d, n), Jm), qp.parameter("phi", d, yv - e)
        qp.subject_to(Jp @ (q - qpp) == yp - php, name="task")
    if lim is not None:
        add_step_limits(qp, q, lim, qpp)
    return qp

r"""Optimal dynamic control, incl. operational space control (seed section 3.7, eqs. 95-96).

Dynamics :math:`\ddot q = M^{-1}(u + F)`, task :math:`\ddot y = J\ddot q + \dot J\dot q`; with
:math:`T = J M^{-1}` the problem and its solution are

.. math::
    u^* = \arg\min_u\ \|u\|_H - 2h^\top H u \ \text{ s.t. }\ \ddot y - \dot J\dot q - T(u + F) = 0 \qquad (95)

    u^* = T^\sharp_H(\ddot y - \dot J\dot q - TF) + (I_n - T^\sharp_H T)h, \qquad
    T^\sharp_H = H^{-1}T^\top (T H^{-1} T^\top)^{-1} \qquad (96)

i.e. (75) with :math:`q \to u`, :math:`y \to b = \ddot y - \dot J\dot q - TF`, :math:`J \to T`.  It needs
``J`` of full row rank (errata E15).

**Special case** :math:`H = M^{-1}` (checked; "operational space control", as the notes say):
:math:`T^\sharp_{M^{-1}} = M T^\top (T M T^\top)^{-1} = J^\top \Lambda` with the task-space inertia
:math:`\Lambda = (J M^{-1} J^\top)^{-1}`, so

.. math::
    u^* = J^\top\Lambda(\ddot y - \dot J\dot q) - J^\top\Lambda J M^{-1} F + (I_n - J^\top \bar J^\top) h,
    \qquad \bar J = M^{-1} J^\top \Lambda,

Khatib's operational space control law: the task force :math:`\Lambda(\ddot y - \dot J\dot q) + \Lambda J M^{-1}(-F)`
mapped by :math:`J^\top`, and the nullspace torque projected by the dynamically consistent
:math:`I - J^\top\bar J^\top` (it produces no task acceleration, :math:`J M^{-1}(I - J^\top \bar J^\top) = 0`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_array, as_vector
from ..exceptions import DimensionError, InputError
from ..qp import QP, between, sqnorm
from ._loss_kernels import check_h, check_matrix, check_vector, check_weight, hard_minimizer, spd_solve

__all__ = ["operational_space", "operational_space_parameters", "build_operational_space_qp"]

F64 = NDArray[np.float64]

_REMEDY = ("the task acceleration cannot be imposed; remove dependent task rows or relax the task "
           "with quadratic_loss_minimizer(T, b, H, C, h), T and b from operational_space_parameters")


def _osc_args(J: Any, Jdot: Any, qdot: Any, yddot: Any, M: Any, F: Any) -> tuple[F64, F64]:
    r"""Validated data reduced to ``(T, b)``: :math:`T = J M^{-1}`, :math:`b = \ddot y - \dot J\dot q - T F`."""
    Jm = check_matrix(J, "J", (None, None))
    d, n = Jm.shape
    ctx = f"`J` has shape {Jm.shape}"
    Jd = check_matrix(Jdot, "Jdot", (d, n), ctx)
    qd = check_vector(qdot, "qdot", n, ctx)
    ydd = check_vector(yddot, "yddot", d, ctx)
    Mm = check_weight(M, "M", n, ctx)
    Fv = check_vector(F, "F", n, ctx)
    T = spd_solve(Mm, Jm.T, "M").T  # (d, n) = J M^-1 (M symmetric)
    return T, ydd - Jd @ qd - T @ Fv


def operational_space(J: ArrayLike, Jdot: ArrayLike, qdot: ArrayLike, yddot: ArrayLike, M: ArrayLike,
                      F: ArrayLike, H: ArrayLike, h: ArrayLike | None = None) -> F64:
    r"""Eq. (96): the torque :math:`u^*` of (95) that imposes the task acceleration ``yddot`` at least cost :math:`\|u\|_H`.

    With ``H = M^-1`` it is operational space control (module docstring).
    Implements eqs. (95)-(96) of the seed notes; see docs/errata.md E15.

    Parameters
    ----------
    J, Jdot : array_like, shape (d, n)
        Task Jacobian (full row rank) and its time derivative.
    qdot : array_like, shape (n,)
    yddot : array_like, shape (d,)
        Desired task acceleration.
    M : array_like, shape (n, n)
        Symmetric positive definite mass matrix.
    F : array_like, shape (n,)
        Bias force in the notes' convention :math:`\ddot q = M^{-1}(u + F)`.
    H : array_like, shape (n, n)
        Symmetric positive definite torque metric.
    h : array_like, shape (n,), optional
        Nullspace torque target (default 0).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    InputError
        If ``J`` is rank-deficient (the constraint of (95) is singular), or on NaN/Inf data.
    DimensionError
        If shapes do not match ``J``.
    NonConvexError
        If ``M`` or ``H`` is not symmetric positive definite.
    """
    T, b = _osc_args(J, Jdot, qdot, yddot, M, F)
    n = T.shape[1]
    Hm = check_weight(H, "H", n, f"`J` has {n} columns")
    return hard_minimizer(T, b, Hm, check_h(h, "h", n, f"`J` has {n} columns"), jname="T = J M^-1", remedy=_REMEDY)


def operational_space_parameters(J: ArrayLike, Jdot: ArrayLike, qdot: ArrayLike, yddot: ArrayLike, M: ArrayLike,
                                 F: ArrayLike, H: ArrayLike | None = None, h: ArrayLike | None = None
                                 ) -> dict[str, F64]:
    r"""Parameter values of :func:`build_operational_space_qp` for the data of one control step.

    Returns ``{"T": J M^-1, "b": yddot - Jdot qdot - T F}`` plus ``"H"`` and ``"h"`` if given,
    for ``qp.update(**operational_space_parameters(...))``.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`operational_space`.
    """
    T, b = _osc_args(J, Jdot, qdot, yddot, M, F)
    n = T.shape[1]
    out = {"T": T, "b": b}
    if H is not None:
        out["H"] = check_weight(H, "H", n, f"`J` has {n} columns")
    if h is not None:
        out["h"] = check_h(h, "h", n, f"`J` has {n} columns")
    return out


def build_operational_space_qp(J: ArrayLike, Jdot: ArrayLike, qdot: ArrayLike, yddot: ArrayLike, M: ArrayLike,
                               F: ArrayLike, H: ArrayLike, h: ArrayLike | None = None, *,
                               u_min: ArrayLike | None = None, u_max: ArrayLike | None = None) -> QP:
    r"""Problem (95) as a QP: variable ``u``; parameters ``T``, ``b``, ``H``, ``h``.

    Objective :math:`\|u\|_H - 2h^\top H u` (``H`` is a parameter, so that ``H = M^{-1}`` can
    follow the configuration), constraint ``"task"``: ``T @ u == b`` with
    :math:`T = J M^{-1}`, :math:`b = \ddot y - \dot J\dot q - TF` (the constraint of (95)).
    The natural limit of a torque law is a box ``u_min <= u <= u_max`` (constraint
    ``"torque_limits"``; ``±inf`` entries allowed).  Per control step:
    ``qp.update(**operational_space_parameters(J, Jdot, qdot, yddot, M, F, H))``.
    Implements eq. (95) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`operational_space`, and for torque bounds of the wrong size, NaN or ``u_min > u_max``.
    """
    T, b = _osc_args(J, Jdot, qdot, yddot, M, F)
    d, n = T.shape
    ctx = f"`J` has {n} columns"
    Hm = check_weight(H, "H", n, ctx)
    hm = check_h(h, "h", n, ctx)
    bounds = []
    for name, v, fill in (("u_min", u_min, -np.inf), ("u_max", u_max, np.inf)):
        if v is None:
            bounds.append(np.full(n, fill))
            continue
        arr = as_array(v, name, finite=False)  # real numeric only: a string or a complex bound names the argument
        try:
            bounds.append(np.full(n, arr.item()) if arr.ndim == 0 else as_vector(arr, name, n, finite=False))
        except DimensionError as exc:
            raise DimensionError(f"{exc} ({ctx})") from None
    for name, arr in zip(("u_min", "u_max"), bounds):
        if np.isnan(arr).any():
            raise InputError(f"`{name}[{int(np.flatnonzero(np.isnan(arr))[0])}]` is NaN")
    bad = np.flatnonzero(bounds[0] > bounds[1])
    if bad.size:
        i = int(bad[0])
        raise InputError(f"`u_min[{i}]` = {bounds[0][i]:.6g} exceeds `u_max[{i}]` = {bounds[1][i]:.6g}")
    qp = QP()
    u = qp.variable("u", n)
    Tp, bp = qp.parameter("T", (d, n), T), qp.parameter("b", d, b)
    Hp, hp = qp.parameter("H", (n, n), Hm), qp.parameter("h", n, hm)
    qp.minimize(sqnorm(u, Hp, name="||u||_H") - 2 * ((hp @ Hp) @ u))
    qp.subject_to(Tp @ u == bp, name="task")
    if u_min is not None or u_max is not None:
        qp.subject_to(between(bounds[0], u, bounds[1]), name="torque_limits")
    return qp

r"""A planar n-link arm of uniform rods with CasADi kinematics and dynamics.

Joint angles are relative; link ``i`` has absolute angle :math:`\theta_i = \sum_{j \le i} q_j`,
length :math:`l_i`, mass :math:`m_i`, centre of mass at :math:`l_i/2` and inertia
:math:`m_i l_i^2 / 12`.  Everything is derived symbolically by CasADi, never by hand:

* forward kinematics :math:`\phi(q)` (end effector, or any link tip), Jacobian
  :math:`J = \partial\phi/\partial q` by automatic differentiation;
* the Lagrangian :math:`L = \tfrac12 \dot q^\top M(q)\dot q - U(q)`: :math:`M` is the Hessian of the
  kinetic energy in :math:`\dot q`; the bias force in the notes' convention
  :math:`\ddot q = M^{-1}(u + F)` (section 3.7) is
  :math:`F(q,\dot q) = -\big(\tfrac{\partial (M\dot q)}{\partial q}\dot q - \tfrac{\partial T}{\partial q} + \tfrac{\partial U}{\partial q}\big)`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from .._validation import as_vector
from ..exceptions import InputError
from .base import ModelFunction, RobotModel, gravity_magnitude

__all__ = ["PlanarArm"]


@dataclass(frozen=True)
class PlanarArm(RobotModel):
    r"""A planar arm of ``len(lengths)`` uniform rods (module docstring).

    Attributes
    ----------
    fk : casadi.Function
        ``q -> (x, y)`` of the end effector (eq. notation :math:`\phi`).
    jacobian : casadi.Function
        ``q -> J (2, n)``.
    jacobian_dot : casadi.Function
        ``(q, qd) -> dJ/dt (2, n)`` (the :math:`\dot J` of eq. 95).
    mass_matrix : casadi.Function
        ``q -> M (n, n)``.
    bias : casadi.Function
        ``(q, qd) -> F (n,)`` with :math:`\ddot q = M^{-1}(u + F)`.

    A call with numeric inputs checks them (:class:`~qpcontrol.models.base.ModelFunction`: the
    size, NaN, infinite values); CasADi symbols pass through.

    Parameters
    ----------
    lengths : sequence of float
        Link lengths [m], finite and > 0 (at least one link).
    masses : sequence of float, optional
        Link masses [kg], finite and > 0; 1 each by default.
    gravity : float
        Magnitude of gravity along :math:`-y` [m/s^2], finite and >= 0.

    Raises
    ------
    InputError
        If a length, mass or ``gravity`` is NaN, infinite, out of range or not real numeric data.
    DimensionError
        If ``masses`` does not have one entry per link, or ``gravity`` is not a scalar.
    """

    lengths: Sequence[float]
    masses: Sequence[float] | None = None
    gravity: float = 9.81
    fk: ca.Function = field(init=False, repr=False)
    jacobian: ca.Function = field(init=False, repr=False)
    jacobian_dot: ca.Function = field(init=False, repr=False)
    mass_matrix: ca.Function = field(init=False, repr=False)
    bias: ca.Function = field(init=False, repr=False)

    def __post_init__(self) -> None:
        L = as_vector(self.lengths, "lengths")
        if L.size < 1:
            raise InputError("`lengths` must hold at least one link length; got none")
        if np.any(L <= 0):
            raise InputError(f"`lengths` must be positive; got {L.tolist()}")
        Mv = np.ones(L.size) if self.masses is None else as_vector(self.masses, "masses", L.size)
        if np.any(Mv <= 0):
            raise InputError(f"`masses` must be positive; got {Mv.tolist()}")
        g = gravity_magnitude(self.gravity)
        object.__setattr__(self, "lengths", tuple(L.tolist()))
        object.__setattr__(self, "masses", tuple(Mv.tolist()))
        object.__setattr__(self, "gravity", g)
        n = L.size
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        theta = ca.cumsum(q)
        tip = ca.SX.zeros(2)
        T_kin, U = 0, 0
        for i in range(n):
            d = ca.vertcat(ca.cos(theta[i]), ca.sin(theta[i]))
            com = tip + 0.5 * L[i] * d
            tip = tip + L[i] * d
            vcom = ca.jtimes(com, q, qd)
            thd = ca.sum1(qd[: i + 1])
            T_kin = T_kin + 0.5 * Mv[i] * ca.dot(vcom, vcom) + 0.5 * (Mv[i] * L[i] ** 2 / 12) * thd**2
            U = U + Mv[i] * g * com[1]
        J = ca.jacobian(tip, q)
        M = ca.hessian(T_kin, qd)[0]
        Mqd = ca.mtimes(M, qd)
        coriolis = ca.mtimes(ca.jacobian(Mqd, q), qd) - ca.gradient(T_kin, q)
        F = -(coriolis + ca.gradient(U, q))
        functions = {"fk": ca.Function("phi", [q], [tip], ["q"], ["y"]),
                     "jacobian": ca.Function("J", [q], [J], ["q"], ["J"]),
                     "jacobian_dot": ca.Function("Jdot", [q, qd], [ca.jtimes(J, q, qd)], ["q", "qd"], ["Jdot"]),
                     "mass_matrix": ca.Function("M", [q], [M], ["q"], ["M"]),
                     "bias": ca.Function("F", [q, qd], [F], ["q", "qd"], ["F"])}
        for name, f in functions.items():
            object.__setattr__(self, name, ModelFunction(f))

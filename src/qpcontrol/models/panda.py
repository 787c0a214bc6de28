r"""The 7-joint Franka Emika Panda arm with CasADi kinematics and dynamics, from its published parameters.

The parameters (:mod:`qpcontrol.models.panda_parameters`) are those of the ``panda.urdf`` of the
``example-robot-data`` package, written once as data, so nothing but CasADi is needed at run
time.  The model follows that URDF exactly:

* the seven revolute joints ``panda_joint1`` ... ``panda_joint7``, base frame ``panda_link0``,
  gravity along the base frame's :math:`-z`;
* the **flange** ``panda_link8`` is the end effector of :attr:`Panda.fk`, :attr:`Panda.pose` and
  :attr:`Panda.jacobian`: the fixed joint ``panda_joint8``, 0.107 m along link 7's :math:`z`, with
  link 7's orientation.  The hand's frame (``panda_hand``, turned by :math:`-\pi/4` about the
  flange's :math:`z`) and its tool centre point are *not* the end effector;
* with ``hand=True`` (the default, the robot as the URDF describes it) the hand and both fingers,
  held closed (the URDF's prismatic finger joints at 0), are rigid payload of link 7 and enter
  :math:`M` and :math:`F`; ``hand=False`` is the bare arm with nothing on its flange.

Kinematics by chained transforms; the geometric Jacobian's linear rows by automatic
differentiation, its angular rows the joint axes in the base frame; :math:`\dot J` by a
directional derivative along :math:`\dot q`; :math:`M(q)` by the composite-rigid-body algorithm and
the bias force by recursive Newton--Euler (:mod:`qpcontrol.models.serial_chain`), in the notes'
convention of section 3.7, :math:`\ddot q = M^{-1}(u + F)` (eq. 95):
:math:`F(q,\dot q) = -(C(q,\dot q)\dot q + g(q))`, the same sign as
:class:`~qpcontrol.models.planar_arm.PlanarArm`.  Joint friction and damping of the URDF's
``<dynamics>`` tags are not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..exceptions import InputError
from . import panda_parameters as P
from .base import RobotModel, gravity_magnitude
from .serial_chain import RigidBody, SerialChain, lump_bodies, rpy_matrix

__all__ = ["Panda"]

F64 = NDArray[np.float64]


def _inertia_matrix(ixx: float, ixy: float, ixz: float, iyy: float, iyz: float, izz: float) -> F64:
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def _body(b: P.BodyParameters) -> RigidBody:
    return RigidBody(b.mass, np.array(b.com, dtype=float), _inertia_matrix(*b.inertia))


def _payload() -> RigidBody:
    """Hand and closed fingers as one body in link 7's frame (flange offset, hand and finger placements)."""
    R_hand, t_hand = rpy_matrix(P.HAND_RPY), np.array(P.FLANGE_XYZ)
    hand = _body(P.HAND).moved(R_hand, t_hand)
    fingers = [_body(f).moved(R_hand, R_hand @ np.array(P.FINGER_XYZ) + t_hand) for f in P.FINGERS]
    return lump_bodies([hand, *fingers])


def _readonly(values: tuple[float, ...] | list[float]) -> F64:
    arr = np.array(values, dtype=np.float64)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Panda(RobotModel):
    r"""The Franka Emika Panda arm (module docstring): seven revolute joints, end effector the flange.

    Parameters
    ----------
    hand : bool
        Carry the Franka hand with closed fingers as payload of link 7 (default), or nothing.
    gravity : float
        Magnitude of gravity along the base frame's :math:`-z` [m/s^2], finite and >= 0.

    Attributes
    ----------
    fk : casadi.Function
        ``q -> p (3,)``: the flange position (:math:`\phi` of the notes) in the base frame [m].
    pose : casadi.Function
        ``q -> T (4, 4)``: the flange's homogeneous transform in the base frame.
    jacobian : casadi.Function
        ``q -> J (6, 7)``: the flange's geometric Jacobian in the base frame, linear rows first
        (:math:`v = J_{1:3}\dot q`, :math:`\omega = J_{4:6}\dot q`).
    jacobian_dot : casadi.Function
        ``(q, qd) -> dJ/dt (6, 7)`` (the :math:`\dot J` of eq. 95), so that the flange's linear and
        angular acceleration are :math:`J\ddot q + \dot J\dot q`.
    mass_matrix : casadi.Function
        ``q -> M (7, 7)``, symmetric positive definite.
    bias : casadi.Function
        ``(q, qd) -> F (7,)`` with :math:`\ddot q = M^{-1}(u + F)`, :math:`F = -(C\dot q + g)`.
    q_min, q_max : ndarray, shape (7,)
        Joint position limits [rad] (the URDF's ``<limit lower upper>``); read-only.
    dq_max : ndarray, shape (7,)
        Joint speed limits [rad/s] (``<limit velocity>``; the lower limit is ``-dq_max``); read-only.
    tau_max : ndarray, shape (7,)
        Joint torque limits [N m] (``<limit effort>``); read-only.
    q_neutral : ndarray, shape (7,)
        The "ready" posture, inside every limit and away from singularities; read-only.

    Notes
    -----
    All outputs are dense, so ``Function.buffer()`` can bind them to preallocated numpy arrays
    (column-major for the matrices).  Function outputs hold no validation; :meth:`evaluate` does.

    Raises
    ------
    InputError
        If ``gravity`` is not a finite real number >= 0 (NaN, infinite, negative, a string;
        ``DimensionError`` if not a scalar) or ``hand`` is not a bool.
    """

    FUNCTIONS: ClassVar[tuple[str, ...]] = ("fk", "pose", "jacobian", "jacobian_dot", "mass_matrix", "bias")

    hand: bool = True
    gravity: float = 9.81
    fk: ca.Function = field(init=False, repr=False, compare=False)
    pose: ca.Function = field(init=False, repr=False, compare=False)
    jacobian: ca.Function = field(init=False, repr=False, compare=False)
    jacobian_dot: ca.Function = field(init=False, repr=False, compare=False)
    mass_matrix: ca.Function = field(init=False, repr=False, compare=False)
    bias: ca.Function = field(init=False, repr=False, compare=False)
    q_min: F64 = field(init=False, repr=False, compare=False)
    q_max: F64 = field(init=False, repr=False, compare=False)
    dq_max: F64 = field(init=False, repr=False, compare=False)
    tau_max: F64 = field(init=False, repr=False, compare=False)
    q_neutral: F64 = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.hand, (bool, np.bool_)):
            raise InputError(f"`hand` must be a bool; got {self.hand!r}")
        g = gravity_magnitude(self.gravity)
        object.__setattr__(self, "hand", bool(self.hand))
        object.__setattr__(self, "gravity", g)
        joints = P.ARM_JOINTS
        links = [_body(b) for b in P.ARM_LINKS]
        if self.hand:
            links[-1] = lump_bodies([links[-1], _payload()])
        chain = SerialChain(
            rotations=tuple(rpy_matrix(j.rpy) for j in joints),
            translations=tuple(np.array(j.xyz, dtype=float) for j in joints),
            axes=tuple(np.array(j.axis, dtype=float) for j in joints),
            links=tuple(links),
        )
        n = chain.n
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        R7, p7 = chain.link_frames(q)[-1]
        p = p7 + R7 @ ca.DM(P.FLANGE_XYZ)  # the flange panda_link8: link 7's axes
        T = ca.vertcat(ca.horzcat(R7, p), ca.DM([[0.0, 0.0, 0.0, 1.0]]))
        J = ca.vertcat(ca.jacobian(p, q), chain.joint_axes(q))
        M = chain.mass_matrix(q)
        F = -chain.inverse_dynamics(q, qd, ca.SX.zeros(n), np.array([0.0, 0.0, -g]))

        def fun(name: str, inputs: list[ca.SX], out: ca.SX, out_name: str) -> ca.Function:
            return ca.Function(name, inputs, [ca.densify(out)], ["q", "qd"][: len(inputs)], [out_name])

        object.__setattr__(self, "fk", fun("phi", [q], p, "y"))
        object.__setattr__(self, "pose", fun("pose", [q], T, "T"))
        object.__setattr__(self, "jacobian", fun("J", [q], J, "J"))
        object.__setattr__(self, "jacobian_dot", fun("Jdot", [q, qd], ca.jtimes(J, q, qd), "Jdot"))
        object.__setattr__(self, "mass_matrix", fun("M", [q], M, "M"))
        object.__setattr__(self, "bias", fun("F", [q, qd], F, "F"))
        object.__setattr__(self, "q_min", _readonly([j.lower for j in joints]))
        object.__setattr__(self, "q_max", _readonly([j.upper for j in joints]))
        object.__setattr__(self, "dq_max", _readonly([j.velocity for j in joints]))
        object.__setattr__(self, "tau_max", _readonly([j.effort for j in joints]))
        object.__setattr__(self, "q_neutral", _readonly(P.Q_NEUTRAL))

r"""A serial arm with CasADi kinematics and dynamics, built from an :class:`~qpcontrol.models.arm_description.ArmDescription`.

The model of :func:`qpcontrol.models.from_urdf` and of :class:`~qpcontrol.models.Panda`:
kinematics by chained transforms; the geometric Jacobian's linear rows by automatic
differentiation, its angular rows the revolute joints' axes in the base frame (zero for a
prismatic joint); :math:`\dot J` by a directional derivative along :math:`\dot q`; :math:`M(q)` by
the composite-rigid-body algorithm and the bias force by recursive Newton--Euler
(:mod:`qpcontrol.models.serial_chain`), in the notes' convention of section 3.7,
:math:`\ddot q = M^{-1}(u + F)` (eq. 95): :math:`F(q,\dot q) = -(C(q,\dot q)\dot q + g(q))`, with
gravity along the base frame's :math:`-z`.  Joint friction and damping (a URDF's ``<dynamics>``)
are not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..exceptions import InputError
from .arm_description import ArmDescription
from .base import ModelFunction, RobotModel, gravity_magnitude

__all__ = ["ChainModel", "SerialArm"]

F64 = NDArray[np.float64]


def _readonly(values: tuple[float, ...] | list[float]) -> F64:
    arr = np.array(values, dtype=np.float64)
    arr.setflags(write=False)
    return arr


def _midpoint(lo: float, hi: float) -> float:
    return 0.0 if not (np.isfinite(lo) and np.isfinite(hi)) else 0.5 * (lo + hi)


@dataclass(frozen=True)
class ChainModel(RobotModel):
    r"""What every serial-arm model has (module docstring); :class:`SerialArm` and ``Panda`` fill it in.

    Attributes
    ----------
    fk : casadi.Function
        ``q -> p (3,)``: the tip link's origin (:math:`\phi` of the notes) in the base frame [m].
    pose : casadi.Function
        ``q -> T (4, 4)``: the tip link's homogeneous transform in the base frame.
    jacobian : casadi.Function
        ``q -> J (6, n)``: the tip's geometric Jacobian in the base frame, linear rows first
        (:math:`v = J_{1:3}\dot q`, :math:`\omega = J_{4:6}\dot q`).
    jacobian_dot : casadi.Function
        ``(q, qd) -> dJ/dt (6, n)`` (the :math:`\dot J` of eq. 95), so that the tip's linear and
        angular acceleration are :math:`J\ddot q + \dot J\dot q`.
    mass_matrix : casadi.Function
        ``q -> M (n, n)``, symmetric positive definite.
    bias : casadi.Function
        ``(q, qd) -> F (n,)`` with :math:`\ddot q = M^{-1}(u + F)`, :math:`F = -(C\dot q + g)`.
    q_min, q_max : ndarray, shape (n,)
        Joint position limits [rad or m] (``<limit lower upper>``; infinite for continuous joints).
    dq_max : ndarray, shape (n,)
        Joint speed limits [rad/s or m/s] (``<limit velocity>``; the lower limit is ``-dq_max``).
    tau_max : ndarray, shape (n,)
        Joint effort limits [N m or N] (``<limit effort>``).
    q_neutral : ndarray, shape (n,)
        A posture inside the limits (for a URDF: the middle of each joint's range, 0 for a
        continuous joint).
    joint_names, joint_types : tuple of str
        The joints, base to tip.
    description : ArmDescription
        The reduced chain the functions are built from (joints, lumped bodies, tip offset).

    Notes
    -----
    All outputs are dense, so ``Function.buffer()`` can bind them to preallocated numpy arrays
    (column-major for the matrices).  A call with numeric inputs checks them
    (:class:`~qpcontrol.models.base.ModelFunction`: the size, NaN, infinite values) and CasADi
    symbols pass through; the buffer interface does no checking.  The limit arrays are read-only.
    """

    FUNCTIONS: ClassVar[tuple[str, ...]] = ("fk", "pose", "jacobian", "jacobian_dot", "mass_matrix", "bias")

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
    joint_names: tuple[str, ...] = field(init=False, repr=False, compare=False)
    joint_types: tuple[str, ...] = field(init=False, repr=False, compare=False)

    def _install(self, desc: ArmDescription, g: float, q_neutral: tuple[float, ...] | None = None) -> None:
        """Build the functions of ``desc`` under gravity ``g`` along the base's -z and set every attribute."""
        chain = desc.chain()
        n = chain.n
        q, qd = ca.SX.sym("q", n), ca.SX.sym("qd", n)
        R_last, p_last = chain.link_frames(q)[-1]
        R_tip, t_tip = np.array(desc.tip_rotation), np.array(desc.tip_translation)
        p = p_last + R_last @ ca.DM(t_tip) if np.any(t_tip) else p_last
        R = R_last if np.array_equal(R_tip, np.eye(3)) else R_last @ ca.DM(R_tip)
        T = ca.vertcat(ca.horzcat(R, p), ca.DM([[0.0, 0.0, 0.0, 1.0]]))
        J = ca.vertcat(ca.jacobian(p, q), chain.joint_axes(q))
        M = chain.mass_matrix(q)
        F = -chain.inverse_dynamics(q, qd, ca.SX.zeros(n), np.array([0.0, 0.0, -g]))

        def fun(name: str, inputs: list[ca.SX], out: ca.SX, out_name: str) -> ModelFunction:
            return ModelFunction(ca.Function(name, inputs, [ca.densify(out)], ["q", "qd"][: len(inputs)], [out_name]))

        values = {
            "fk": fun("phi", [q], p, "y"), "pose": fun("pose", [q], T, "T"), "jacobian": fun("J", [q], J, "J"),
            "jacobian_dot": fun("Jdot", [q, qd], ca.jtimes(J, q, qd), "Jdot"), "mass_matrix": fun("M", [q], M, "M"),
            "bias": fun("F", [q, qd], F, "F"),
            "q_min": _readonly(desc.lower), "q_max": _readonly(desc.upper), "dq_max": _readonly(desc.velocity),
            "tau_max": _readonly(desc.effort),
            "q_neutral": _readonly(q_neutral or [_midpoint(lo, hi) for lo, hi in zip(desc.lower, desc.upper)]),
            "joint_names": desc.joint_names, "joint_types": desc.joint_types,
        }
        for name, value in values.items():
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class SerialArm(ChainModel):
    r"""A serial arm from its :class:`ArmDescription` (what :func:`~qpcontrol.models.from_urdf` returns).

    Parameters
    ----------
    description : ArmDescription
        The reduced chain (:func:`~qpcontrol.models.arm_description.describe_chain`).
    gravity : float
        Magnitude of gravity along the base frame's :math:`-z` [m/s^2], finite and >= 0.

    Attributes
    ----------
    base, tip : str
        The base link (the base frame) and the tip link (the end effector of ``fk``, ``pose``,
        ``jacobian``).

    See :class:`ChainModel` for the functions and limits.

    Raises
    ------
    InputError
        If ``gravity`` is not a finite real number >= 0 (``DimensionError`` if not a scalar), or
        ``description`` is not an :class:`ArmDescription`.
    """

    description: ArmDescription
    gravity: float = 9.81

    def __post_init__(self) -> None:
        if not isinstance(self.description, ArmDescription):
            raise InputError(f"`description` must be an ArmDescription; got {type(self.description).__name__}")
        g = gravity_magnitude(self.gravity)
        object.__setattr__(self, "gravity", g)
        self._install(self.description, g)

    def __repr__(self) -> str:
        d = self.description
        return (f"SerialArm({d.robot!r}: {d.base!r} -> {d.tip!r}, {d.n} joints {list(d.joint_names)}, "
                f"gravity={self.gravity})")

    @property
    def base(self) -> str:
        """The base link: the frame of every output."""
        return self.description.base

    @property
    def tip(self) -> str:
        """The tip link: the end effector."""
        return self.description.tip

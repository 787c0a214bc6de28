r"""The 7-joint Franka Emika Panda arm with CasADi kinematics and dynamics: one instance of the URDF arm model.

The Panda's parameters (:mod:`qpcontrol.models.panda_parameters`) are those of the ``panda.urdf``
of the ``example-robot-data`` package, written once as the records a URDF is read into, so
nothing but CasADi is needed at run time; the model is the one :func:`~qpcontrol.models.from_urdf`
builds from that file (:func:`~qpcontrol.models.arm_description.describe_chain` from
``panda_link0`` to ``panda_link8``, then :class:`~qpcontrol.models.arm.ChainModel`):

* the seven revolute joints ``panda_joint1`` ... ``panda_joint7``, base frame ``panda_link0``,
  gravity along the base frame's :math:`-z`;
* the **flange** ``panda_link8`` is the end effector of :attr:`Panda.fk`, :attr:`Panda.pose` and
  :attr:`Panda.jacobian`: the fixed joint ``panda_joint8``, 0.107 m along link 7's :math:`z`, with
  link 7's orientation.  The hand's frame (``panda_hand``, turned by :math:`-\pi/4` about the
  flange's :math:`z`) and its tool centre point are *not* the end effector;
* with ``hand=True`` (the default, the robot as the URDF describes it) the hand and both fingers,
  held closed (the URDF's prismatic finger joints at 0), are rigid payload of link 7 and enter
  :math:`M` and :math:`F`; ``hand=False`` is the bare arm with nothing on its flange.

The functions are those of :class:`~qpcontrol.models.arm.ChainModel`, in the notes' convention of
section 3.7, :math:`\ddot q = M^{-1}(u + F)` (eq. 95), :math:`F(q,\dot q) = -(C(q,\dot q)\dot q + g(q))`,
the same sign as :class:`~qpcontrol.models.planar_arm.PlanarArm`.  Joint friction and damping of
the URDF's ``<dynamics>`` tags are not modelled.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..exceptions import InputError
from . import panda_parameters as P
from .arm import ChainModel
from .arm_description import ArmDescription, describe_chain
from .base import gravity_magnitude

__all__ = ["Panda"]


@dataclass(frozen=True)
class Panda(ChainModel):
    r"""The Franka Emika Panda arm (module docstring): seven revolute joints, end effector the flange.

    Parameters
    ----------
    hand : bool
        Carry the Franka hand with closed fingers as payload of link 7 (default), or nothing.
    gravity : float
        Magnitude of gravity along the base frame's :math:`-z` [m/s^2], finite and >= 0.

    Attributes
    ----------
    q_neutral : ndarray, shape (7,)
        The "ready" posture, inside every limit and away from singularities; read-only.

    See :class:`~qpcontrol.models.arm.ChainModel` for ``fk``, ``pose``, ``jacobian`` (6, 7),
    ``jacobian_dot``, ``mass_matrix``, ``bias``, the limits (7,) and the joint names.

    Raises
    ------
    InputError
        If ``gravity`` is not a finite real number >= 0 (NaN, infinite, negative, a string;
        ``DimensionError`` if not a scalar) or ``hand`` is not a bool.
    """

    hand: bool = True
    gravity: float = 9.81
    description: ArmDescription = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.hand, (bool, np.bool_)):
            raise InputError(f"`hand` must be a bool; got {self.hand!r}")
        g = gravity_magnitude(self.gravity)
        object.__setattr__(self, "hand", bool(self.hand))
        object.__setattr__(self, "gravity", g)
        tree = P.PANDA if self.hand else P.PANDA.without(set(P.HAND_LINKS))
        desc = describe_chain(tree, "panda_link0", "panda_link8")
        object.__setattr__(self, "description", desc)
        self._install(desc, g, P.Q_NEUTRAL)

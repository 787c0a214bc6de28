r"""Published kinematic, inertial and limit parameters of the Franka Emika Panda, written once as data.

The values are those of the ``panda.urdf`` shipped by the ``example-robot-data`` package
(``robots/panda_description/urdf/panda.urdf``; the file is the same in versions 5.0.0 and 6.0.0),
which are Franka's published parameters; ``tests/models/test_panda.py`` checks every number below
against that file when the package is installed (it is in the ``dev`` extra, never a runtime
dependency).

Frames follow the URDF: each revolute joint ``panda_joint{i}`` sits at ``origin`` (translation
``xyz``, then the fixed rotation ``rpy`` = :math:`R_z(\text{yaw}) R_y(\text{pitch}) R_x(\text{roll})`)
in the frame of its parent link and turns its child link about ``axis`` (every axis is the child
frame's :math:`z`).  The chain ends with fixed joints: ``panda_joint8`` to the flange
``panda_link8`` (0.107 m along link 7's :math:`z`), ``panda_hand_joint`` to the hand (turned by
:math:`-\pi/4` about :math:`z`), and the two finger joints, prismatic in the URDF, which a
7-joint model holds closed (finger position 0).  Inertias are about the centre of mass, in axes
parallel to the link frame (every inertial ``rpy`` of the file is zero).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "JointParameters", "BodyParameters", "ARM_JOINTS", "ARM_LINKS", "FLANGE_XYZ", "HAND_RPY", "HAND",
    "FINGER_XYZ", "FINGERS", "Q_NEUTRAL",
]


@dataclass(frozen=True)
class JointParameters:
    """One revolute joint: its origin in the parent link's frame, its axis and its ``<limit>`` tag."""

    name: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float  # [rad]
    upper: float  # [rad]
    velocity: float  # [rad/s]
    effort: float  # [N m]


@dataclass(frozen=True)
class BodyParameters:
    """A rigid body's inertial data in its frame: mass, centre of mass, inertia about the centre of mass.

    ``inertia`` is ``(ixx, ixy, ixz, iyy, iyz, izz)`` as in a URDF ``<inertia>`` tag.
    """

    name: str
    mass: float  # [kg]
    com: tuple[float, float, float]  # [m]
    inertia: tuple[float, float, float, float, float, float]  # [kg m^2]


_HALF_PI = 1.5707963267948966
_Z = (0.0, 0.0, 1.0)
_O = (0.0, 0.0, 0.0)

#: the seven revolute joints, base to tip
ARM_JOINTS: tuple[JointParameters, ...] = (
    JointParameters("panda_joint1", (0.0, 0.0, 0.333), _O, _Z, -2.8973, 2.8973, 2.175, 87.0),
    JointParameters("panda_joint2", (0.0, 0.0, 0.0), (-_HALF_PI, 0.0, 0.0), _Z, -1.7628, 1.7628, 2.175, 87.0),
    JointParameters("panda_joint3", (0.0, -0.316, 0.0), (_HALF_PI, 0.0, 0.0), _Z, -2.8973, 2.8973, 2.175, 87.0),
    JointParameters("panda_joint4", (0.0825, 0.0, 0.0), (_HALF_PI, 0.0, 0.0), _Z, -3.0718, -0.0698, 2.175, 87.0),
    JointParameters("panda_joint5", (-0.0825, 0.384, 0.0), (-_HALF_PI, 0.0, 0.0), _Z, -2.8973, 2.8973, 2.61, 12.0),
    JointParameters("panda_joint6", (0.0, 0.0, 0.0), (_HALF_PI, 0.0, 0.0), _Z, -0.0175, 3.7525, 2.61, 12.0),
    JointParameters("panda_joint7", (0.088, 0.0, 0.0), (_HALF_PI, 0.0, 0.0), _Z, -2.8973, 2.8973, 2.61, 12.0),
)

#: the moving links ``panda_link1`` ... ``panda_link7`` (``panda_link0`` is the fixed base, ``panda_link8`` massless)
ARM_LINKS: tuple[BodyParameters, ...] = (
    BodyParameters("panda_link1", 4.970684, (0.003875, 0.002081, -0.04762),
                   (0.70337, -0.000139, 0.006772, 0.70661, 0.019169, 0.009117)),
    BodyParameters("panda_link2", 0.646926, (-0.003141, -0.02872, 0.003495),
                   (0.007962, -0.003925, 0.010254, 0.02811, 0.000704, 0.025995)),
    BodyParameters("panda_link3", 3.228604, (2.7518e-02, 3.9252e-02, -6.6502e-02),
                   (0.037242, -0.004761, -0.011396, 0.036155, -0.012805, 0.01083)),
    BodyParameters("panda_link4", 3.587895, (-5.317e-02, 1.04419e-01, 2.7454e-02),
                   (0.025853, 0.007796, -0.001332, 0.019552, 0.008641, 0.028323)),
    BodyParameters("panda_link5", 1.225946, (-1.1953e-02, 4.1065e-02, -3.8437e-02),
                   (0.035549, -0.002117, -0.004037, 0.029474, 0.000229, 0.008627)),
    BodyParameters("panda_link6", 1.666555, (6.0149e-02, -1.4117e-02, -1.0517e-02),
                   (0.001964, 0.000109, -0.001158, 0.004354, 0.000341, 0.005433)),
    BodyParameters("panda_link7", 0.735522, (1.0517e-02, -4.252e-03, 6.1597e-02),
                   (0.012516, -0.000428, -0.001196, 0.010027, -0.000741, 0.004815)),
)

#: ``panda_joint8`` (fixed): the flange ``panda_link8`` in link 7's frame, no rotation
FLANGE_XYZ: tuple[float, float, float] = (0.0, 0.0, 0.107)
#: ``panda_hand_joint`` (fixed): the hand in the flange's frame, no translation
HAND_RPY: tuple[float, float, float] = (0.0, 0.0, -0.7853981633974483)
HAND = BodyParameters("panda_hand", 0.73, (-0.01, 0.0, 0.03), (0.001, 0.0, 0.0, 0.0025, 0.0, 0.0017))
#: ``panda_finger_joint1``/``2`` (prismatic along +y / -y, held at 0): the fingers in the hand's frame
FINGER_XYZ: tuple[float, float, float] = (0.0, 0.0, 0.0584)
_I_FINGER = (2.3749999999999997e-06, 0.0, 0.0, 2.3749999999999997e-06, 0.0, 7.5e-07)
FINGERS: tuple[BodyParameters, ...] = (
    BodyParameters("panda_leftfinger", 0.015, _O, _I_FINGER),
    BodyParameters("panda_rightfinger", 0.015, _O, _I_FINGER),
)

#: the usual "ready" posture (inside every limit, away from singularities)
Q_NEUTRAL: tuple[float, ...] = (0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966,
                                0.7853981633974483)

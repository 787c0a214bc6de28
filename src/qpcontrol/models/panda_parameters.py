r"""The Franka Emika Panda's kinematic tree, inertials and limits, written once as data (a :class:`RobotTree`).

The values are those of the ``panda.urdf`` shipped by the ``example-robot-data`` package
(``robots/panda_description/urdf/panda.urdf``; the file is the same in versions 5.0.0 and 6.0.0),
which are Franka's published parameters, written as the records
:func:`~qpcontrol.models.from_urdf` reads a URDF into (:mod:`qpcontrol.models.robot_tree`), so
the Panda is built by the same reduction and recursions as any URDF arm with nothing but CasADi at
run time.  ``tests/models/test_panda.py`` checks that this tree equals the one read from that
file when the package is installed (it is in the ``dev`` extra, never a runtime dependency).

Frames follow the URDF: each revolute joint ``panda_joint{i}`` sits at ``origin`` (translation
``xyz``, then the fixed rotation ``rpy`` = :math:`R_z(\text{yaw}) R_y(\text{pitch}) R_x(\text{roll})`)
in the frame of its parent link and turns its child link about ``axis`` (every axis is the child
frame's :math:`z`).  The chain ends with fixed joints: ``panda_joint8`` to the flange
``panda_link8`` (0.107 m along link 7's :math:`z`), ``panda_hand_joint`` to the hand (turned by
:math:`-\pi/4` about :math:`z`), ``panda_hand_tcp_joint`` to the tool centre point, and the two
finger joints, prismatic (the second one mimics the first).  Inertias are about the centre of
mass, in axes parallel to the link frame (every inertial ``rpy`` of the file is zero).
"""

from __future__ import annotations

from .robot_tree import Inertial, JointSpec, LinkSpec, RobotTree

__all__ = ["PANDA", "HAND_LINKS", "Q_NEUTRAL"]

_HALF_PI = 1.5707963267948966
_Z = (0.0, 0.0, 1.0)
_O = (0.0, 0.0, 0.0)


def _link(name: str, mass: float, com: tuple[float, float, float],
          inertia: tuple[float, float, float, float, float, float]) -> LinkSpec:
    return LinkSpec(name, Inertial(mass, com, _O, inertia))


def _arm_joint(i: int, xyz: tuple[float, float, float], roll: float, lower: float, upper: float, velocity: float,
               effort: float) -> JointSpec:
    return JointSpec(f"panda_joint{i}", "revolute", f"panda_link{i - 1}", f"panda_link{i}", xyz, (roll, 0.0, 0.0),
                     _Z, lower, upper, velocity, effort)


_I_FINGER = (2.3749999999999997e-06, 0.0, 0.0, 2.3749999999999997e-06, 0.0, 7.5e-07)
_MASSLESS = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

#: the Panda with its hand, as the URDF describes it
PANDA = RobotTree("panda", links=(
    _link("panda_link0", 0.629769, (-0.041018, -0.00014, 0.049974), (0.00315, 8.2904e-07, 0.00015, 0.00388, 8.2299e-06,
                                                                      0.004285)),
    _link("panda_link1", 4.970684, (0.003875, 0.002081, -0.04762), (0.70337, -0.000139, 0.006772, 0.70661, 0.019169,
                                                                     0.009117)),
    _link("panda_link2", 0.646926, (-0.003141, -0.02872, 0.003495), (0.007962, -0.003925, 0.010254, 0.02811, 0.000704,
                                                                      0.025995)),
    _link("panda_link3", 3.228604, (0.027518, 0.039252, -0.066502), (0.037242, -0.004761, -0.011396, 0.036155,
                                                                      -0.012805, 0.01083)),
    _link("panda_link4", 3.587895, (-0.05317, 0.104419, 0.027454), (0.025853, 0.007796, -0.001332, 0.019552, 0.008641,
                                                                     0.028323)),
    _link("panda_link5", 1.225946, (-0.011953, 0.041065, -0.038437), (0.035549, -0.002117, -0.004037, 0.029474,
                                                                       0.000229, 0.008627)),
    _link("panda_link6", 1.666555, (0.060149, -0.014117, -0.010517), (0.001964, 0.000109, -0.001158, 0.004354, 0.000341,
                                                                       0.005433)),
    _link("panda_link7", 0.735522, (0.010517, -0.004252, 0.061597), (0.012516, -0.000428, -0.001196, 0.010027,
                                                                      -0.000741, 0.004815)),
    _link("panda_link8", 0.0, _O, _MASSLESS),
    _link("panda_hand", 0.73, (-0.01, 0.0, 0.03), (0.001, 0.0, 0.0, 0.0025, 0.0, 0.0017)),
    _link("panda_hand_tcp", 0.0, _O, _MASSLESS),
    _link("panda_leftfinger", 0.015, _O, _I_FINGER),
    _link("panda_rightfinger", 0.015, _O, _I_FINGER),
), joints=(
    _arm_joint(1, (0.0, 0.0, 0.333), 0.0, -2.8973, 2.8973, 2.175, 87.0),
    _arm_joint(2, _O, -_HALF_PI, -1.7628, 1.7628, 2.175, 87.0),
    _arm_joint(3, (0.0, -0.316, 0.0), _HALF_PI, -2.8973, 2.8973, 2.175, 87.0),
    _arm_joint(4, (0.0825, 0.0, 0.0), _HALF_PI, -3.0718, -0.0698, 2.175, 87.0),
    _arm_joint(5, (-0.0825, 0.384, 0.0), -_HALF_PI, -2.8973, 2.8973, 2.61, 12.0),
    _arm_joint(6, _O, _HALF_PI, -0.0175, 3.7525, 2.61, 12.0),
    _arm_joint(7, (0.088, 0.0, 0.0), _HALF_PI, -2.8973, 2.8973, 2.61, 12.0),
    JointSpec("panda_joint8", "fixed", "panda_link7", "panda_link8", (0.0, 0.0, 0.107)),
    JointSpec("panda_hand_joint", "fixed", "panda_link8", "panda_hand", _O, (0.0, 0.0, -0.7853981633974483)),
    JointSpec("panda_hand_tcp_joint", "fixed", "panda_hand", "panda_hand_tcp", (0.0, 0.0, 0.1034)),
    JointSpec("panda_finger_joint1", "prismatic", "panda_hand", "panda_leftfinger", (0.0, 0.0, 0.0584), _O,
              (0.0, 1.0, 0.0), 0.0, 0.04, 0.2, 100.0),
    JointSpec("panda_finger_joint2", "prismatic", "panda_hand", "panda_rightfinger", (0.0, 0.0, 0.0584), _O,
              (0.0, -1.0, 0.0), 0.0, 0.04, 0.2, 100.0, "panda_finger_joint1"),
))

#: the links of the hand (the subtree below the flange ``panda_link8``)
HAND_LINKS = frozenset({"panda_hand", "panda_hand_tcp", "panda_leftfinger", "panda_rightfinger"})

#: the usual "ready" posture (inside every limit, away from singularities)
Q_NEUTRAL: tuple[float, ...] = (0.0, -0.7853981633974483, 0.0, -2.356194490192345, 0.0, 1.5707963267948966,
                                0.7853981633974483)

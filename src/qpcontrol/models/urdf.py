r"""Any serial arm from its URDF: :func:`from_urdf`.

The URDF is read with the standard library's :mod:`xml.etree.ElementTree`
(:mod:`qpcontrol.models.urdf_xml`: no dependency beyond CasADi at run time, and no mesh or
``package://`` URI is ever resolved), reduced to the serial chain from ``base`` to ``tip`` with
every rigidly carried body lumped in (:mod:`qpcontrol.models.arm_description`), and built into
CasADi functions by the recursions of :mod:`qpcontrol.models.serial_chain`
(:class:`~qpcontrol.models.arm.SerialArm`).
"""

from __future__ import annotations

import os
from typing import Sequence

from .arm import SerialArm
from .arm_description import describe_chain
from .urdf_xml import parse_urdf, read_source

__all__ = ["from_urdf"]


def from_urdf(source: str | os.PathLike[str], *, base: str | None = None, tip: str | None = None,
              joints: Sequence[str] | None = None, gravity: float = 9.81) -> SerialArm:
    r"""The CasADi model of the serial chain from ``base`` to ``tip`` of a URDF robot.

    Parameters
    ----------
    source : str or path-like
        A URDF file, or the URDF's XML text itself (a string starting with ``<``).
    base : str, optional
        The link whose frame is the base frame (fixed; gravity along its :math:`-z`).  Default:
        the URDF's root link.
    tip : str, optional
        The end effector's link (``fk``, ``pose``, ``jacobian`` are its frame's).  Default: the
        only leaf below ``base``; with several, the error lists them.
    joints : sequence of str, optional
        Keep only these moving chain joints (base to tip); the chain's other moving joints are
        held at position 0.  Default: all of them.
    gravity : float
        Magnitude of gravity along the base frame's :math:`-z` [m/s^2], finite and >= 0.

    Returns
    -------
    SerialArm
        With ``fk``, ``pose``, ``jacobian`` (linear rows first), ``jacobian_dot``, ``mass_matrix``,
        ``bias`` (:math:`F = -(C\dot q + g)`, eq. 95's convention), the limits ``q_min``, ``q_max``,
        ``dq_max``, ``tau_max`` from the ``<limit>`` tags, ``joint_names``, ``n``, as
        :class:`~qpcontrol.models.Panda` (which is this function's model of its own URDF).

    Notes
    -----
    Revolute, continuous and prismatic joints move; fixed joints are rigid.  Units and
    conventions are the URDF's: a joint at ``origin`` (``xyz``, then ``rpy`` as
    :math:`R_z R_y R_x`) in its parent link's frame, moving its child about / along ``axis`` in
    the child's frame; a link's inertia about its centre of mass, in the axes of its
    ``<inertial><origin rpy>``.

    **Branches.**  Links fixed to a moving link, the links below the tip, and every branch that
    leaves the chain at a moving link are lumped into that link as rigid payload (their mass,
    centre of mass and inertia combined exactly); a branch's own moving joints (a gripper's
    fingers) are held at position 0 (a mimic joint at its offset).  What hangs from the base, or
    sits above it, does not move and does not enter the dynamics.  A mimic joint on the chain,
    or a branch joint following a chain joint, is refused.  Joint friction and damping
    (``<dynamics>``) are not modelled.

    Raises
    ------
    URDFError
        (an :class:`~qpcontrol.exceptions.InputError`) naming the element and attribute: an
        unreadable file, malformed XML or numbers, NaN or infinite values, a missing required
        element (``<limit>`` of a revolute or prismatic joint, ``<mass>``), an unsupported joint
        type, duplicate names, a kinematic loop, a ``base``/``tip`` that is not a link or a tip not
        below the base, several leaves and no ``tip``, a ``joints`` entry off the chain, a mimic
        joint on the chain, a moving link without an inertial or with zero mass.
    InputError
        If ``gravity`` is not a finite number >= 0.
    """
    text, label = read_source(source)
    tree = parse_urdf(text, label)
    return SerialArm(describe_chain(tree, base, tip, joints), gravity)

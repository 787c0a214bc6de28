r"""A robot's kinematic tree as plain records: links with their inertials, joints with origin, axis and limits.

This is what a URDF says about a robot's kinematics and dynamics, and nothing else (no meshes,
materials, collision shapes, transmissions or simulator tags): :func:`qpcontrol.models.from_urdf`
reads a file into a :class:`RobotTree` (:mod:`qpcontrol.models.urdf_xml`), and the Panda's
parameters are shipped as one (:mod:`qpcontrol.models.panda_parameters`).  Conventions are the
URDF's:

* a joint sits at ``origin`` (translation ``xyz`` [m], then the fixed rotation ``rpy``,
  :math:`R_z(\text{yaw}) R_y(\text{pitch}) R_x(\text{roll})`) in its parent link's frame, and moves
  its child link about / along ``axis`` (a unit vector in the joint's, i.e. the child's, frame);
* a link's ``inertial`` gives its mass [kg], the pose of its inertial frame in the link frame
  (``xyz`` is the centre of mass) and the inertia [kg m^2] about the centre of mass in the
  inertial frame's axes, as ``(ixx, ixy, ixz, iyy, iyz, izz)``.

A :class:`RobotTree` checks its structure when built: unique names, every joint between two known
links, at most one parent joint per link (a second one closes a kinematic loop), exactly one root.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import InputError
from .serial_chain import RigidBody, rpy_matrix

__all__ = ["URDFError", "Inertial", "LinkSpec", "JointSpec", "RobotTree", "JOINT_TYPES", "MOVING_TYPES"]

Vec3 = tuple[float, float, float]

#: the joint types a model takes: the moving ones and ``fixed``
MOVING_TYPES = ("revolute", "continuous", "prismatic")
JOINT_TYPES = (*MOVING_TYPES, "fixed")


class URDFError(InputError):
    """A robot description that cannot be a serial-chain model; the message names the element and attribute."""


@dataclass(frozen=True)
class Inertial:
    """A link's ``<inertial>``: mass, the inertial frame in the link frame, inertia about the centre of mass."""

    mass: float  # [kg]
    xyz: Vec3  # [m] the centre of mass in the link frame
    rpy: Vec3  # [rad] the inertial frame's axes in the link frame
    inertia: tuple[float, float, float, float, float, float]  # [kg m^2] ixx ixy ixz iyy iyz izz

    def body(self) -> RigidBody:
        r"""The body in the link frame: centre of mass ``xyz``, inertia :math:`R I R^\top` with :math:`R` = ``rpy``."""
        ixx, ixy, ixz, iyy, iyz, izz = self.inertia
        I = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        R = rpy_matrix(self.rpy)
        return RigidBody(float(self.mass), np.array(self.xyz, dtype=float), R @ I @ R.T)


@dataclass(frozen=True)
class LinkSpec:
    """A link: its name and its inertial data (None: the file gives none, a massless frame)."""

    name: str
    inertial: Inertial | None = None


@dataclass(frozen=True)
class JointSpec:
    """A joint of :data:`JOINT_TYPES` between two links (module docstring for the conventions).

    ``lower``/``upper`` are position limits ([rad] or [m]; infinite for a continuous joint),
    ``velocity`` and ``effort`` the speed [rad/s, m/s] and effort [N m, N] limits (infinite where
    the file gives none).  ``mimic`` names the joint this one follows, as
    ``multiplier * q_mimic + offset``.
    """

    name: str
    type: str
    parent: str
    child: str
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    axis: Vec3 = (1.0, 0.0, 0.0)
    lower: float = -np.inf
    upper: float = np.inf
    velocity: float = np.inf
    effort: float = np.inf
    mimic: str | None = None
    mimic_multiplier: float = 1.0
    mimic_offset: float = 0.0

    @property
    def moving(self) -> bool:
        """True for a revolute, continuous or prismatic joint."""
        return self.type in MOVING_TYPES


@dataclass(frozen=True)
class RobotTree:
    """A robot's links and joints (module docstring); the structure is checked on construction.

    Raises
    ------
    URDFError
        For a duplicate link or joint name, a joint whose parent or child is not a link, a link
        with two parent joints (a kinematic loop), no root or several roots, or an unknown joint type.
    """

    name: str
    links: tuple[LinkSpec, ...]
    joints: tuple[JointSpec, ...]

    def __post_init__(self) -> None:
        _unique([lk.name for lk in self.links], "link")
        _unique([j.name for j in self.joints], "joint")
        names = {lk.name for lk in self.links}
        parent_of: dict[str, str] = {}
        for j in self.joints:
            if j.type not in JOINT_TYPES:
                raise URDFError(f"joint {j.name!r}: type {j.type!r} is not supported; expected one of {list(JOINT_TYPES)}")
            for role in ("parent", "child"):
                if getattr(j, role) not in names:
                    raise URDFError(f"joint {j.name!r}: <{role} link={getattr(j, role)!r}> is not a link of the robot")
            if j.child in parent_of:
                raise URDFError(f"joint {j.name!r}: link {j.child!r} already has the parent joint "
                                f"{parent_of[j.child]!r}; a second parent closes a kinematic loop, which a tree "
                                "(and a serial chain) cannot have")
            parent_of[j.child] = j.name
        roots = [lk.name for lk in self.links if lk.name not in parent_of]
        if len(roots) != 1:
            what = "no root link: every link has a parent joint, so the joints form a loop" if not roots else \
                f"several root links {roots} (links without a parent joint): the robot is not one connected tree"
            raise URDFError(f"robot {self.name!r}: {what}")
        for lk in self.links:  # walking up from every link must reach the root (no cycle among the joints)
            seen, at = set(), lk.name
            while at in parent_of:
                if at in seen:
                    raise URDFError(f"joint {parent_of[at]!r}: the joints above link {at!r} form a kinematic loop")
                seen.add(at)
                at = self.joint(parent_of[at]).parent

    def link(self, name: str) -> LinkSpec:
        """The link called ``name``."""
        return next(lk for lk in self.links if lk.name == name)

    def joint(self, name: str) -> JointSpec:
        """The joint called ``name``."""
        return next(j for j in self.joints if j.name == name)

    @property
    def root(self) -> str:
        """The one link without a parent joint."""
        children = {j.child for j in self.joints}
        return next(lk.name for lk in self.links if lk.name not in children)

    def parent_joint(self, link: str) -> JointSpec | None:
        """The joint whose child is ``link`` (None for the root)."""
        return next((j for j in self.joints if j.child == link), None)

    def child_joints(self, link: str) -> list[JointSpec]:
        """The joints whose parent is ``link``, in file order."""
        return [j for j in self.joints if j.parent == link]

    def leaves_below(self, link: str) -> list[str]:
        """The links without children in the subtree of ``link``, in file order."""
        below, stack = [], [link]
        while stack:
            at = stack.pop()
            below.append(at)
            stack.extend(j.child for j in self.child_joints(at))
        parents = {j.parent for j in self.joints}
        return [lk.name for lk in self.links if lk.name in below and lk.name not in parents]

    def without(self, links: set[str]) -> RobotTree:
        """The same robot without ``links`` and the joints to them (they must be whole subtrees)."""
        return RobotTree(self.name, tuple(lk for lk in self.links if lk.name not in links),
                         tuple(j for j in self.joints if j.child not in links))


def _unique(names: list[str], what: str) -> None:
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise URDFError(f"{what} {name!r} is defined twice; {what} names must be unique")
        seen.add(name)

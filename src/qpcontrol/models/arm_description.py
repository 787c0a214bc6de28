r"""The serial chain between two links of a robot tree, with every rigidly carried body lumped in: an :class:`ArmDescription`.

:func:`describe_chain` turns a :class:`~qpcontrol.models.robot_tree.RobotTree` (a URDF's
content) into the constant data of the recursions of :mod:`qpcontrol.models.serial_chain`:

* the **chain** is the path of joints from ``base`` down to ``tip``; its revolute, continuous and
  prismatic joints are the model's joints, in order (``joints`` may keep only some of them: the
  others are held at position 0, like fixed joints);
* fixed joints (and held ones) on the chain are folded into the placement of the next moving
  joint; those after the last moving joint give the tip's fixed offset;
* every link that moves rigidly with a moving link is **lumped** into it (masses, centres of mass
  and inertias combined exactly, :func:`~qpcontrol.models.serial_chain.lump_bodies`): the links
  after it on the chain up to the next moving joint, the links below the tip, and every branch
  that leaves the chain at a moving link.  A branch's own moving joints (a gripper's fingers) are
  held at position 0, a mimic joint at its offset: the branch is rigid payload at that posture.
  Links that do not move with any joint (the base and what hangs from it, or links above the
  base) do not enter the dynamics;
* a ``mimic`` joint on the chain, or a branch joint that follows a chain joint, is refused: its
  motion is not an independent coordinate, and this model has no coupled joints.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from ..tolerances import PSD_RTOL
from .robot_tree import JointSpec, RobotTree, URDFError
from .serial_chain import RigidBody, SerialChain, skew_matrix, lump_bodies, rpy_matrix

__all__ = ["ArmDescription", "describe_chain"]

F64 = NDArray[np.float64]
Mat3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]
Vec3 = tuple[float, float, float]


def _m(a: F64) -> Mat3:
    return tuple(tuple(float(x) for x in row) for row in a)  # type: ignore[return-value]


def _v(a: F64) -> Vec3:
    return tuple(float(x) for x in a)  # type: ignore[return-value]


@dataclass(frozen=True)
class ArmDescription:
    """The reduced chain (module docstring): plain tuples, so equal descriptions compare equal.

    Attributes
    ----------
    robot, base, tip : str
        The robot's name and the base and tip links (the model's base frame and end effector).
    joint_names, joint_types : tuple of str
        The model's joints, base to tip (types ``revolute``, ``continuous``, ``prismatic``).
    rotations, translations : tuple
        Joint :math:`i`'s placement :math:`(E_i, p_i)` in moving link :math:`i-1`'s frame.
    axes : tuple
        Unit joint axes in the moving link's frame.
    masses, coms, inertias : tuple
        Moving link :math:`i` with its payload: mass [kg], centre of mass [m] and inertia about it
        [kg m^2], in its frame.
    tip_rotation, tip_translation : tuple
        The tip link's frame in the last moving link's frame.
    lower, upper, velocity, effort : tuple of float
        The joints' ``<limit>`` values (position limits infinite for continuous joints).
    held : tuple of str
        The joints held at a fixed position (chain joints not kept, branch joints).
    lumped : tuple of tuple of str
        For each moving link, the links lumped into it (itself first).
    """

    robot: str
    base: str
    tip: str
    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    rotations: tuple[Mat3, ...]
    translations: tuple[Vec3, ...]
    axes: tuple[Vec3, ...]
    masses: tuple[float, ...]
    coms: tuple[Vec3, ...]
    inertias: tuple[Mat3, ...]
    tip_rotation: Mat3
    tip_translation: Vec3
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]
    held: tuple[str, ...] = ()
    lumped: tuple[tuple[str, ...], ...] = ()

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def chain(self) -> SerialChain:
        """The recursions' data (:class:`~qpcontrol.models.serial_chain.SerialChain`) as numpy arrays."""
        return SerialChain(
            rotations=tuple(np.array(R) for R in self.rotations),
            translations=tuple(np.array(t) for t in self.translations),
            axes=tuple(np.array(a) for a in self.axes),
            links=tuple(RigidBody(m, np.array(c), np.array(I)) for m, c, I in zip(self.masses, self.coms, self.inertias)),
            prismatic=tuple(t == "prismatic" for t in self.joint_types),
        )


# ------------------------------------------------------------------------------------------- transforms
Transform = tuple[F64, F64]
_IDENTITY: Transform = (np.eye(3), np.zeros(3))


def _compose(a: Transform, b: Transform) -> Transform:
    """``b`` given in ``a``'s frame, expressed in the frame ``a`` is given in (the identity exactly skipped)."""
    if a[0] is _IDENTITY[0] and a[1] is _IDENTITY[1]:
        return b
    return a[0] @ b[0], a[0] @ b[1] + a[1]


def _joint_transform(j: JointSpec, q: float = 0.0) -> Transform:
    """The child's frame in the parent's with the joint at position ``q`` (its origin at ``q = 0``)."""
    E, p = rpy_matrix(j.rpy), np.array(j.xyz, dtype=float)
    if q == 0.0 or not j.moving:
        return E, p
    a = np.array(j.axis, dtype=float)
    if j.type == "prismatic":
        return E, p + q * (E @ a)
    K = skew_matrix(a)
    return E @ (np.eye(3) + np.sin(q) * K + (1 - np.cos(q)) * K @ K), p


# ------------------------------------------------------------------------------------------- the reduction
def _known(tree: RobotTree, name: object, what: str) -> str:
    names = [lk.name for lk in tree.links]
    if not isinstance(name, str):
        raise URDFError(f"`{what}` must be a link name (a string); got {name!r}")
    if name not in names:
        near = difflib.get_close_matches(name, names, n=3)
        hint = f" (did you mean {near}?)" if near else ""
        raise URDFError(f"`{what}`: {name!r} is not a link of robot {tree.name!r}{hint}; its links: {names}")
    return name


def _path(tree: RobotTree, base: str, tip: str) -> list[JointSpec]:
    path: list[JointSpec] = []
    at = tip
    while at != base:
        j = tree.parent_joint(at)
        if j is None:
            above = [tip] + [p.parent for p in path]
            raise URDFError(f"`tip` {tip!r} is not below `base` {base!r}: the links from the tip up to the root are "
                            f"{above}")
        path.append(j)
        at = j.parent
    return path[::-1]


def _kept(path: list[JointSpec], joints: Sequence[str] | None) -> list[str]:
    moving = [j.name for j in path if j.moving]
    if joints is None:
        return moving
    if isinstance(joints, str) or not all(isinstance(n, str) for n in joints):
        raise URDFError(f"`joints` must be a sequence of joint names; got {joints!r}")
    names = list(joints)
    for n in names:
        if n not in moving:
            raise URDFError(f"`joints`: {n!r} is not a moving joint of the chain; its moving joints, base to tip: "
                            f"{moving}")
    if len(set(names)) != len(names) or names != [n for n in moving if n in names]:
        raise URDFError(f"`joints` must list distinct chain joints from base to tip; got {names}, chain order {moving}")
    return names


def _check_mimic(path: list[JointSpec]) -> None:
    for j in path:
        if j.moving and j.mimic is not None:
            raise URDFError(f"joint {j.name!r} <mimic joint={j.mimic!r}> is on the chain: mimic (coupled) joints are "
                            "not supported; choose a chain without it (`base`, `tip`)")


def describe_chain(tree: RobotTree, base: str | None = None, tip: str | None = None,
                   joints: Sequence[str] | None = None) -> ArmDescription:
    """Reduce ``tree`` to the serial chain from ``base`` (default: the root) to ``tip`` (default: the only leaf).

    Raises
    ------
    URDFError
        For an unknown link name, no tip given where the base has several leaves below it (the
        message lists them), a tip not below the base, no moving joint between them, a ``joints``
        entry that is not a moving chain joint, a mimic joint on the chain or a branch joint that
        follows one, a moving link without mass (no ``<inertial>`` on it or on anything it carries,
        or total mass 0) and an inertia that is not positive semidefinite.
    """
    base = tree.root if base is None else _known(tree, base, "base")
    if tip is None:
        leaves = [lk for lk in tree.leaves_below(base) if lk != base]
        if len(leaves) != 1:
            raise URDFError(f"`tip`: the robot {tree.name!r} has {len(leaves)} leaf links below {base!r}; name the "
                            f"end effector as tip=..., one of {leaves}")
        tip = leaves[0]
    tip = _known(tree, tip, "tip")
    if tip == base:
        raise URDFError(f"`tip` {tip!r} is the base itself; it must be a link below it")
    path = _path(tree, base, tip)
    _check_mimic(path)
    kept = _kept(path, joints)
    if not kept:
        raise URDFError(f"no moving joint between `base` {base!r} and `tip` {tip!r}: the chain {[j.name for j in path]} "
                        "is rigid")
    frames: dict[str, tuple[int, Transform]] = {base: (0, _IDENTITY)}  # link -> (moving link, pose in it)
    placements, chain_joints, held = [], [], []
    seg, T = 0, _IDENTITY
    for j in path:
        Tj = _compose(T, _joint_transform(j))
        if j.name in kept:
            placements.append(Tj)
            chain_joints.append(j)
            seg, T = seg + 1, _IDENTITY
        else:
            T = Tj
            if j.moving:
                held.append(j.name)
        frames[j.child] = (seg, T)
    on_path = {j.name for j in path}
    stack = [lk for lk in frames]
    while stack:  # the branches: held joints, their links carried by the moving link they leave from
        link = stack.pop(0)
        s, T = frames[link]
        for j in tree.child_joints(link):
            if j.name in on_path:
                continue
            if j.moving and j.mimic in kept and s > 0:
                raise URDFError(f"joint {j.name!r} <mimic joint={j.mimic!r}>: a branch joint that follows a chain "
                                "joint moves its links relative to the chain; coupled joints are not supported")
            q_held = j.mimic_offset if j.moving and j.mimic is not None else 0.0
            if j.moving:
                held.append(j.name)
            frames[j.child] = (s, _compose(T, _joint_transform(j, q_held)))
            stack.append(j.child)
    bodies: list[list[RigidBody]] = [[] for _ in kept]
    lumped: list[list[str]] = [[j.child] for j in chain_joints]
    for lk in tree.links:  # file order: the lumping order is the file's
        if lk.name not in frames or frames[lk.name][0] == 0:
            continue
        s, (R, t) = frames[lk.name]
        if lk.name != chain_joints[s - 1].child:
            lumped[s - 1].append(lk.name)
        if lk.inertial is None:
            continue
        body = lk.inertial.body()
        _check_inertia(lk.name, body)
        bodies[s - 1].append(body if R is _IDENTITY[0] else body.moved(R, t))
    links = [_moving_body(j, b, names) for j, b, names in zip(chain_joints, bodies, lumped)]
    tip_R, tip_t = frames[tip][1]
    return ArmDescription(
        robot=tree.name, base=base, tip=tip,
        joint_names=tuple(j.name for j in chain_joints), joint_types=tuple(j.type for j in chain_joints),
        rotations=tuple(_m(R) for R, _ in placements), translations=tuple(_v(t) for _, t in placements),
        axes=tuple(_v(np.array(j.axis)) for j in chain_joints),
        masses=tuple(float(b.mass) for b in links), coms=tuple(_v(b.com) for b in links),
        inertias=tuple(_m(b.inertia) for b in links),
        tip_rotation=_m(tip_R), tip_translation=_v(tip_t),
        lower=tuple(j.lower for j in chain_joints), upper=tuple(j.upper for j in chain_joints),
        velocity=tuple(j.velocity for j in chain_joints), effort=tuple(j.effort for j in chain_joints),
        held=tuple(held), lumped=tuple(tuple(n) for n in lumped))


def _check_inertia(link: str, body: RigidBody) -> None:
    I = body.inertia
    lam = float(np.linalg.eigvalsh(I)[0])
    if lam < -PSD_RTOL * max(1.0, float(np.max(np.abs(I)))):
        raise URDFError(f"link {link!r} <inertia>: must be positive semidefinite; its smallest eigenvalue is {lam:.3g}")


def _moving_body(j: JointSpec, bodies: list[RigidBody], names: list[str]) -> RigidBody:
    carried = f" (with the links it carries: {names[1:]})" if len(names) > 1 else ""
    if not bodies:
        raise URDFError(f"link {j.child!r}: moved by joint {j.name!r}, it has no <inertial>{carried}; a moving link "
                        "needs a mass and an inertia")
    body = bodies[0] if len(bodies) == 1 else lump_bodies(bodies)
    if not body.mass > 0:
        raise URDFError(f"link {j.child!r} <mass value>: moved by joint {j.name!r}, its mass is 0{carried}; a moving "
                        "link needs a positive mass")
    return body

"""The ``robot`` key of problem files: a named robot (``"planar3"``, ``"panda"``) or an arm from a URDF beside the file.

``robot = {urdf = "arms/two_link.urdf", tip = "tool"}`` loads the serial chain of that URDF with
:func:`qpcontrol.models.from_urdf` (optional ``base``, ``tip``, ``joints`` as there).  The path is
relative to the problem file's folder and must stay inside it: an absolute path, or one that
leaves the folder (``..``, a link pointing out), is refused naming ``data.robot.urdf``, as is a
URDF that does not load (the message carries the URDF's own error).  Validation resolves the
value to a :class:`UrdfRobot` (plain, picklable data with the file's digest), from which
:func:`make_robot` builds the model.
"""

from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

from .schema import Key, fail, regular

__all__ = ["ROBOTS", "URDF_KEYS", "UrdfRobot", "robot_key", "resolve_robot", "make_robot", "robot_dof", "is_spatial",
           "has_limits", "robot_label"]

#: the named robots: planar arms of 2-4 unit links, the Franka Panda
ROBOTS = ("planar2", "planar3", "planar4", "panda")

#: the keys of ``robot = {urdf = ..., ...}``
URDF_KEYS = (
    Key("urdf", "str", "a URDF file, relative to this file's folder and inside it", '"robots/two_link.urdf"'),
    Key("tip", "str", "the end-effector link (default: the only leaf)", '"tool"', default=None),
    Key("base", "str", "the base link (default: the root)", '"base"', default=None),
    Key("joints", "list[str]", "keep only these chain joints, base to tip (default: all)", '["shoulder", "elbow"]',
        default=None),
)


def robot_key(meaning: str, default: Any = None, example: str = '"planar3"') -> Key:
    """The ``robot`` key of a kind: a name among :data:`ROBOTS` or a ``{urdf = ...}`` table."""
    return Key("robot", "robot", meaning, example, default=default, choices=ROBOTS, keys=URDF_KEYS,
               in_template=default is None)


@dataclass(frozen=True)
class UrdfRobot:
    """A validated ``robot = {urdf = ...}``: the resolved file, its SHA-1, the chain's links and joints."""

    path: str
    written: str
    digest: str
    tip: str | None = None
    base: str | None = None
    joints: tuple[str, ...] | None = None

    def __str__(self) -> str:
        return f"{self.written}" + (f" (tip {self.tip})" if self.tip else "")


def resolve_robot(value: Any, file: str, where: str = "data.robot") -> str | UrdfRobot:
    """A validated ``robot`` value: a name unchanged, a URDF table as a :class:`UrdfRobot` (module docstring).

    Raises
    ------
    ProblemFileError
        For a path that is absolute or leaves the problem file's folder, a file that cannot be
        read, or a URDF that does not give a model (``<file>: data.robot.urdf: ...``).
    """
    if not isinstance(value, dict):
        return value
    written = value["urdf"]
    folder = Path(file).parent
    if PurePath(written).is_absolute() or written.startswith("~"):
        raise fail(file, f"{where}.urdf", f"must be a path relative to this file's folder; got the absolute path "
                   f"{written!r}")
    path = (folder / written).resolve()
    if not path.is_relative_to(folder.resolve()):
        raise fail(file, f"{where}.urdf", f"must stay inside this file's folder {str(folder)!r}; {written!r} leaves it")
    regular(file, path, f"{where}.urdf", written)
    try:
        blob = path.read_bytes()
    except OSError as exc:
        raise fail(file, f"{where}.urdf", f"cannot read {written!r}: {exc.strerror or exc}") from None
    joints = value.get("joints")
    robot = UrdfRobot(str(path), written, hashlib.sha1(blob).hexdigest(), value.get("tip"), value.get("base"),
                      None if joints is None else tuple(joints))
    from ..models import URDFError

    try:
        make_robot(robot)
    except URDFError as exc:
        raise fail(file, f"{where}.urdf", f"{written!r} gives no model: {exc}") from None
    return robot


@functools.lru_cache(maxsize=32)
def _urdf_model(robot: UrdfRobot) -> Any:
    from ..models import from_urdf

    return from_urdf(robot.path, base=robot.base, tip=robot.tip, joints=robot.joints)


def make_robot(robot: str | UrdfRobot) -> Any:
    """The robot model of a validated ``robot`` value (``planarN``: N unit links of unit mass; ``panda``; a URDF)."""
    if isinstance(robot, UrdfRobot):
        return _urdf_model(robot)  # the digest is part of the key: an edited file is read again
    from .. import Panda, PlanarArm

    if robot == "panda":
        return Panda()
    return PlanarArm([1.0] * int(robot.removeprefix("planar")))


def robot_dof(robot: str | UrdfRobot) -> int:
    """Number of joints."""
    if isinstance(robot, UrdfRobot):
        return int(make_robot(robot).n)
    return 7 if robot == "panda" else int(robot.removeprefix("planar"))


def is_spatial(robot: str | UrdfRobot) -> bool:
    """True for a 3-D arm (position rows x, y, z and the orientation rows of ``pose``); False for a planar arm."""
    return isinstance(robot, UrdfRobot) or robot == "panda"


def has_limits(robot: str | UrdfRobot) -> bool:
    """True if the robot has published joint limits (the Panda, a URDF's ``<limit>`` tags)."""
    return is_spatial(robot)


def robot_label(robot: str | UrdfRobot) -> str:
    """The robot as a person reads it in a title."""
    return str(robot)

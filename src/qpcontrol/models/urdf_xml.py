"""Read a URDF document into a :class:`~qpcontrol.models.robot_tree.RobotTree` with the standard library's XML parser.

Parsed with :mod:`xml.etree.ElementTree` (no new dependency: the model needs ``<link>``,
``<inertial>``, ``<joint>`` and their attributes, nothing that a URDF library adds).  Only the
elements the model needs are read: ``<visual>``, ``<collision>``, ``<material>``, ``<gazebo>``,
``<transmission>`` and the rest are ignored, and mesh file names (``package://...``) are never
resolved or opened.  A document that declares XML entities is refused (ElementTree does not fetch
external entities; refusing the declarations keeps entity expansion out as well), and so is an
unexpanded xacro file.

Every number is checked where it is read: a malformed number, the wrong count in a vector
attribute, NaN or an infinite value (a limit may be infinite only where the file leaves it out)
are errors naming the element, its name and the attribute.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

from .robot_tree import JOINT_TYPES, Inertial, JointSpec, LinkSpec, RobotTree, URDFError

__all__ = ["parse_urdf", "read_source"]


def read_source(source: str | os.PathLike[str]) -> tuple[str, str]:
    """``(text, label)`` of a URDF given as a path or as the XML itself (a string starting with ``<``).

    Raises
    ------
    URDFError
        If the file cannot be read, or ``source`` is neither a path nor a string.
    """
    if isinstance(source, str) and source.lstrip().startswith("<"):
        # XML allows nothing before its declaration; a triple-quoted string starting with a newline has some
        return source.lstrip(), "<urdf string>"
    if isinstance(source, str) and not source.strip():
        raise URDFError("`source` is empty; expected a path to a URDF file or the URDF's XML text")
    if not isinstance(source, (str, os.PathLike)):
        raise URDFError(f"`source` must be a path to a URDF file or the URDF's XML text; got {type(source).__name__}")
    path = Path(source)
    try:
        return path.read_text(encoding="utf-8"), str(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise URDFError(f"`source`: cannot read the URDF file {str(path)!r}: {getattr(exc, 'strerror', None) or exc}") \
            from None


def parse_urdf(text: str, label: str = "<urdf string>") -> RobotTree:
    """The robot tree of the URDF document ``text`` (``label`` names it in messages).

    Raises
    ------
    URDFError
        For malformed XML (with line and column), a root element other than ``<robot>``, entity
        declarations or xacro markup, a missing name or required attribute, a bad number, an
        unknown joint type, and the structural errors of :class:`RobotTree`.
    """
    if "<!ENTITY" in text:
        raise URDFError(f"{label}: declares XML entities (<!ENTITY ...>); a URDF needs none, and they are refused")
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        line, col = exc.position
        raise URDFError(f"{label}:{line}:{col}: malformed XML: {exc}") from None
    if root.tag != "robot":
        raise URDFError(f"{label}: the root element is <{root.tag}>; a URDF's is <robot>")
    if any(str(el.tag).startswith("{") and "xacro" in str(el.tag) for el in root.iter()):
        raise URDFError(f"{label}: contains xacro markup (<xacro:...>); expand it first "
                        "(`xacro file.urdf.xacro > file.urdf`)")
    links = tuple(_link(el) for el in root.findall("link"))
    joints = tuple(_joint(el) for el in root.findall("joint"))
    return RobotTree(root.get("name") or "robot", links, joints)


def _name(el: ET.Element) -> str:
    name = el.get("name")
    if not name:
        raise URDFError(f"a <{el.tag}> element without a name attribute")
    return name


def _number(where: str, text: str | None, *, default: float | None = None, infinite: bool = False) -> float:
    if text is None:
        if default is None:
            raise URDFError(f"{where}: missing (a number is required)")
        return default
    try:
        v = float(text)
    except ValueError:
        raise URDFError(f"{where}: malformed number {text!r}") from None
    if math.isnan(v) or (math.isinf(v) and not infinite):
        raise URDFError(f"{where}: must be a finite number; got {text!r}")
    return v


def _vector(where: str, text: str | None, default: tuple[float, float, float]) -> tuple[float, float, float]:
    if text is None:
        return default
    parts = text.split()
    if len(parts) != 3:
        raise URDFError(f"{where}: expected 3 numbers; got {len(parts)} ({text!r})")
    x, y, z = (_number(where, p) for p in parts)
    return (x, y, z)


def _origin(where: str, el: ET.Element | None) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    zero = (0.0, 0.0, 0.0)
    if el is None:
        return zero, zero
    return _vector(f"{where} <origin xyz>", el.get("xyz"), zero), _vector(f"{where} <origin rpy>", el.get("rpy"), zero)


def _link(el: ET.Element) -> LinkSpec:
    name = _name(el)
    inertial = el.find("inertial")
    if inertial is None:
        return LinkSpec(name)
    where = f"link {name!r}"
    xyz, rpy = _origin(f"{where} <inertial>", inertial.find("origin"))
    mass_el, inertia_el = inertial.find("mass"), inertial.find("inertia")
    if mass_el is None or inertia_el is None:
        raise URDFError(f"{where}: <inertial> needs both <mass> and <inertia>")
    mass = _number(f"{where} <mass value>", mass_el.get("value"))
    if mass < 0:
        raise URDFError(f"{where} <mass value>: must be >= 0; got {mass!r}")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    ixx, ixy, ixz, iyy, iyz, izz = (_number(f"{where} <inertia {k}>", inertia_el.get(k)) for k in keys)
    return LinkSpec(name, Inertial(mass, xyz, rpy, (ixx, ixy, ixz, iyy, iyz, izz)))


def _joint(el: ET.Element) -> JointSpec:
    name = _name(el)
    where = f"joint {name!r}"
    kind = el.get("type")
    if kind not in JOINT_TYPES:
        raise URDFError(f"{where} <joint type>: {kind!r} is not supported; expected one of {list(JOINT_TYPES)} "
                        "(floating and planar joints are not serial-chain joints)")
    ends: dict[str, str] = {}
    for role in ("parent", "child"):
        sub = el.find(role)
        link = None if sub is None else sub.get("link")
        if not link:
            raise URDFError(f"{where}: missing <{role} link=...>")
        ends[role] = link
    xyz, rpy = _origin(where, el.find("origin"))
    spec = JointSpec(name, kind, ends["parent"], ends["child"], xyz, rpy)
    if kind == "fixed":
        return spec
    axis_el = el.find("axis")
    axis = _vector(f"{where} <axis xyz>", None if axis_el is None else axis_el.get("xyz"), (1.0, 0.0, 0.0))
    norm = math.sqrt(sum(a * a for a in axis))
    if norm < 1e-9:
        raise URDFError(f"{where} <axis xyz>: must be a nonzero vector; got {axis}")
    axis = (axis[0] / norm, axis[1] / norm, axis[2] / norm)
    lim = el.find("limit")
    if lim is None and kind != "continuous":
        raise URDFError(f"{where}: missing <limit> (required for {kind} joints: lower, upper, velocity, effort)")
    inf = math.inf
    if lim is None:
        lower, upper, velocity, effort = -inf, inf, inf, inf
    else:
        velocity = _number(f"{where} <limit velocity>", lim.get("velocity"), default=inf, infinite=True)
        effort = _number(f"{where} <limit effort>", lim.get("effort"), default=inf, infinite=True)
        if kind == "continuous":  # the URDF ignores position limits of a continuous joint
            lower, upper = -inf, inf
        else:
            lower = _number(f"{where} <limit lower>", lim.get("lower"), default=0.0)
            upper = _number(f"{where} <limit upper>", lim.get("upper"), default=0.0)
            if lower > upper:
                raise URDFError(f"{where} <limit>: lower = {lower!r} > upper = {upper!r}")
        for attr, v in (("velocity", velocity), ("effort", effort)):
            if v < 0:
                raise URDFError(f"{where} <limit {attr}>: must be >= 0; got {v!r}")
    mimic = el.find("mimic")
    if mimic is None:
        return JointSpec(name, kind, spec.parent, spec.child, xyz, rpy, axis, lower, upper, velocity, effort)
    followed = mimic.get("joint")
    if not followed:
        raise URDFError(f"{where}: <mimic> without a joint attribute")
    return JointSpec(name, kind, spec.parent, spec.child, xyz, rpy, axis, lower, upper, velocity, effort, followed,
                     _number(f"{where} <mimic multiplier>", mimic.get("multiplier"), default=1.0),
                     _number(f"{where} <mimic offset>", mimic.get("offset"), default=0.0))

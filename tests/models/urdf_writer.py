"""A RobotTree written out as URDF text (for Pinocchio to read the package's own parameters, and round trips)."""

from __future__ import annotations

import math

from qpcontrol.models import RobotTree


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _limit(x: float) -> str:
    return repr(float(x)) if math.isfinite(x) else ""


def write_urdf(tree: RobotTree) -> str:
    """URDF text of ``tree``: every number written with ``repr`` (exact round trip)."""
    parts = [f'<robot name="{tree.name}">']
    for lk in tree.links:
        if lk.inertial is None:
            parts.append(f'<link name="{lk.name}"/>')
            continue
        b = lk.inertial
        ixx, ixy, ixz, iyy, iyz, izz = b.inertia
        parts.append(f'<link name="{lk.name}"><inertial><origin xyz="{_fmt(b.xyz)}" rpy="{_fmt(b.rpy)}"/>'
                     f'<mass value="{b.mass!r}"/><inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" '
                     f'iyz="{iyz!r}" izz="{izz!r}"/></inertial></link>')
    for j in tree.joints:
        body = (f'<origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/><parent link="{j.parent}"/>'
                f'<child link="{j.child}"/>')
        if j.moving:
            body += f'<axis xyz="{_fmt(j.axis)}"/>'
            attrs = {"lower": j.lower, "upper": j.upper, "velocity": j.velocity, "effort": j.effort}
            if j.type == "continuous":
                attrs = {k: v for k, v in attrs.items() if k in ("velocity", "effort")}
            body += "<limit " + " ".join(f'{k}="{_limit(v)}"' for k, v in attrs.items() if _limit(v)) + "/>"
            if j.mimic is not None:
                body += f'<mimic joint="{j.mimic}" multiplier="{j.mimic_multiplier!r}" offset="{j.mimic_offset!r}"/>'
        parts.append(f'<joint name="{j.name}" type="{j.type}">{body}</joint>')
    parts.append("</robot>")
    return "\n".join(parts)

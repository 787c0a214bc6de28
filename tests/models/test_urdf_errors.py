"""from_urdf on bad robot descriptions: one typed error (URDFError, an InputError) naming the element and attribute."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol.exceptions import InputError, QPControlError
from qpcontrol.models import URDFError, from_urdf

INERTIAL = ('<inertial><origin xyz="0.1 0 0"/><mass value="{m}"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>')


def arm(*, l2="", j2_type="revolute", j2_origin='xyz="0.3 0 0" rpy="0 0 0"', j2_extra="", m1="1.0", extra="",
        j1_limit='<limit lower="-1" upper="1" velocity="2" effort="10"/>', mesh=""):
    """A 2-joint arm base -> a -> b -> tip; the keywords replace one part by a bad one."""
    return f"""<?xml version="1.0"?>
<robot name="bad">
  <link name="base"/>
  <link name="a">{INERTIAL.format(m=m1)}{mesh}</link>
  <link name="b">{l2 or INERTIAL.format(m="0.5")}</link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/>{j1_limit}</joint>
  <joint name="j2" type="{j2_type}"><parent link="a"/><child link="b"/><origin {j2_origin}/><axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" velocity="2" effort="10"/>{j2_extra}</joint>
  <joint name="jt" type="fixed"><parent link="b"/><child link="tip"/><origin xyz="0.2 0 0"/></joint>
  {extra}
</robot>"""


def test_the_template_is_good():
    model = from_urdf(arm())
    assert model.n == 2 and model.joint_names == ("j1", "j2") and model.tip == "tip"


def test_mesh_uris_are_never_resolved():
    """package:// and file:// meshes that do not exist anywhere: irrelevant to the model, never opened."""
    mesh = ('<visual><geometry><mesh filename="package://nowhere/meshes/a.dae"/></geometry></visual>'
            '<collision><geometry><mesh filename="file:///nonexistent/a.stl"/></geometry></collision>')
    assert from_urdf(arm(mesh=mesh)).n == 2


BAD = [
    ("no-inertial", {"l2": " "}, r"link 'b': moved by joint 'j2', it has no <inertial>"),
    ("zero-mass", {"m1": "0"}, r"link 'a' <mass value>: moved by joint 'j1', its mass is 0"),
    ("negative-mass", {"m1": "-1"}, r"link 'a' <mass value>: must be >= 0; got -1\.0"),
    ("nan-mass", {"m1": "nan"}, r"link 'a' <mass value>: must be a finite number; got 'nan'"),
    ("inf-mass", {"m1": "inf"}, r"link 'a' <mass value>: must be a finite number; got 'inf'"),
    ("malformed", {"j2_origin": 'xyz="0.3 0,0 0"'}, r"joint 'j2' <origin xyz>: malformed number '0,0'"),
    ("count", {"j2_origin": 'xyz="0.3 0"'}, r"joint 'j2' <origin xyz>: expected 3 numbers; got 2"),
    ("nan-rpy", {"j2_origin": 'rpy="0 NaN 0"'}, r"joint 'j2' <origin rpy>: must be a finite number; got 'NaN'"),
    ("unknown-type", {"j2_type": "hinge"}, r"joint 'j2' <joint type>: 'hinge' is not supported"),
    ("floating", {"j2_type": "floating"}, r"joint 'j2' <joint type>: 'floating' is not supported"),
    ("mimic", {"j2_extra": '<mimic joint="j1" multiplier="2"/>'}, r"joint 'j2' <mimic joint='j1'> is on the chain"),
    ("no-limit", {"j1_limit": ""}, r"joint 'j1': missing <limit> \(required for revolute joints"),
    ("lower>upper", {"j1_limit": '<limit lower="1" upper="-1" velocity="2" effort="10"/>'},
     r"joint 'j1' <limit>: lower = 1\.0 > upper = -1\.0"),
    ("nan-limit", {"j1_limit": '<limit lower="-1" upper="nan" velocity="2" effort="10"/>'},
     r"joint 'j1' <limit upper>: must be a finite number"),
    ("loop", {"extra": '<joint name="back" type="fixed"><parent link="b"/><child link="a"/></joint>'},
     r"joint 'back': link 'a' already has the parent joint 'j1'; a second parent closes a kinematic loop"),
    ("unknown-child", {"extra": '<joint name="x" type="fixed"><parent link="b"/><child link="ghost"/></joint>'},
     r"joint 'x': <child link='ghost'> is not a link of the robot"),
    ("duplicate", {"extra": '<link name="a"/>'}, r"link 'a' is defined twice"),
    ("two-roots", {"extra": '<link name="lonely"/>'}, r"several root links \['base', 'lonely'\]"),
    ("inertia-not-psd", {"l2": '<inertial><mass value="1"/><inertia ixx="0.01" ixy="0.5" ixz="0" iyy="0.01" '
                               'iyz="0" izz="0.01"/></inertial>'},
     r"link 'b' <inertia>: must be positive semidefinite; its smallest eigenvalue is -0\.49"),
    ("inertia-missing", {"l2": '<inertial><mass value="1"/></inertial>'},
     r"link 'b': <inertial> needs both <mass> and <inertia>"),
    ("inertia-attr", {"l2": '<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0"/>'
                            '</inertial>'}, r"link 'b' <inertia izz>: missing"),
]


@pytest.mark.parametrize("kwargs, pattern", [(k, p) for _, k, p in BAD], ids=[i for i, _, _ in BAD])
def test_bad_file(kwargs, pattern):
    with pytest.raises(URDFError, match=pattern) as info:
        from_urdf(arm(**kwargs))
    assert isinstance(info.value, InputError) and isinstance(info.value, QPControlError)


@pytest.mark.parametrize("text, pattern", [
    ("<robot name='x'><link name='a'></robot>", r"<urdf string>:1:\d+: malformed XML"),
    ("<sdf><model/></sdf>", r"the root element is <sdf>; a URDF's is <robot>"),
    ('<!DOCTYPE r [<!ENTITY e "x">]><robot name="x"/>', r"declares XML entities"),
    ('<robot xmlns:xacro="http://www.ros.org/wiki/xacro" name="x"><xacro:macro name="m"/></robot>',
     r"contains xacro markup"),
    ("<robot name='x'><link/></robot>", r"a <link> element without a name attribute"),
], ids=["malformed-xml", "not-robot", "entity", "xacro", "nameless"])
def test_bad_document(text, pattern):
    with pytest.raises(URDFError, match=pattern):
        from_urdf(text)


def test_unreadable_path(tmp_path):
    with pytest.raises(URDFError, match=r"`source`: cannot read the URDF file .*missing\.urdf"):
        from_urdf(tmp_path / "missing.urdf")
    with pytest.raises(URDFError, match=r"`source` must be a path to a URDF file or the URDF's XML text; got int"):
        from_urdf(3)  # type: ignore[arg-type]


def test_several_leaves_are_listed():
    text = arm(extra='<link name="camera"/><joint name="c" type="fixed"><parent link="a"/><child link="camera"/>'
                     '</joint>')
    with pytest.raises(URDFError, match=r"has 2 leaf links below 'base'; name the end effector as tip=\.\.\., "
                       r"one of \['tip', 'camera'\]"):
        from_urdf(text)
    assert from_urdf(text, tip="tip").n == 2


@pytest.mark.parametrize("kwargs, pattern", [
    ({"tip": "tpi"}, r"`tip`: 'tpi' is not a link of robot 'bad' \(did you mean \['tip'\]\?\)"),
    ({"base": "b", "tip": "a"}, r"`tip` 'a' is not below `base` 'b': the links from the tip up to the root are "
                                r"\['a', 'base'\]"),
    ({"tip": "base"}, r"`tip` 'base' is the base itself"),
    ({"base": "b", "tip": "tip"}, r"no moving joint between `base` 'b' and `tip` 'tip'"),
    ({"joints": ["j3"]}, r"`joints`: 'j3' is not a moving joint of the chain; its moving joints, base to tip: "
                         r"\['j1', 'j2'\]"),
    ({"joints": ["j2", "j1"]}, r"`joints` must list distinct chain joints from base to tip"),
    ({"joints": "j1"}, r"`joints` must be a sequence of joint names; got 'j1'"),
    ({"base": 3}, r"`base` must be a link name \(a string\); got 3"),
], ids=["unknown-tip", "not-below", "tip-is-base", "rigid", "joint-off-chain", "joint-order", "joints-str", "base-int"])
def test_bad_chain(kwargs, pattern):
    with pytest.raises(URDFError, match=pattern):
        from_urdf(arm(), **kwargs)


def test_branch_mimic_of_a_chain_joint_is_refused_held_branch_is_payload():
    finger = ('<link name="f">' + INERTIAL.format(m="0.1") + '</link><joint name="jf" type="prismatic">'
              '<parent link="b"/><child link="f"/><axis xyz="0 1 0"/><limit lower="0" upper="0.1" velocity="1" '
              'effort="5"/>{mimic}</joint>')
    held = from_urdf(arm(extra=finger.format(mimic="")), tip="tip")
    assert held.description.held == ("jf",) and held.description.lumped[1] == ("b", "tip", "f")
    with pytest.raises(URDFError, match=r"joint 'jf' <mimic joint='j2'>: a branch joint that follows a chain joint"):
        from_urdf(arm(extra=finger.format(mimic='<mimic joint="j2"/>')), tip="tip")


def test_bad_gravity():
    with pytest.raises(InputError, match=r"`gravity` is NaN"):
        from_urdf(arm(), gravity=float("nan"))


def test_joint_axis_is_normalised_and_zero_axis_refused():
    text = arm().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 2 0"/>')
    np.testing.assert_array_equal(from_urdf(text).description.axes[1], (0.0, 1.0, 0.0))
    with pytest.raises(URDFError, match=r"joint 'j2' <axis xyz>: must be a nonzero vector"):
        from_urdf(arm().replace('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'))

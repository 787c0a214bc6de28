"""Problem files with ``robot = {urdf = "...", tip = "..."}``: the URDF beside the file, confined to its folder.

Ground truth for the robot's numbers: Pinocchio's Jacobian, mass matrix and bias of the same URDF (its own parser
and algorithms), and the closed forms written out here in numpy.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from qpcontrol import ProblemFileError
from qpcontrol.problem_files import build_case, load_problem, load_text
from qpcontrol.problem_files.load import resolve_data
from qpcontrol.problem_files.kinds import get_kind
from qpcontrol.problem_files.robots import UrdfRobot, make_robot
from qpcontrol.tolerances import EXACT, KINEMATICS

ROBOTS = Path(__file__).resolve().parents[1] / "problems" / "robots"

IK = """kind = "regularized_ik"
[data]
robot = {robot}
q = [0.3, 0.4, 0.1, 0.5, -0.6, 0.2]
map = "{map}"
ydot = {ydot}
W = 0.01
C = 0.001
"""


@pytest.fixture
def folder(tmp_path):
    """A problem folder with our six-link URDF in a subfolder."""
    (tmp_path / "arms").mkdir()
    shutil.copy(ROBOTS / "six_link_prismatic.urdf", tmp_path / "arms" / "six.urdf")
    return tmp_path


def _write(folder, robot, map="pose", ydot="[0.05, -0.02, 0.03, 0.0, 0.1, -0.05]", name="p.toml"):
    path = folder / name
    path.write_text(IK.format(robot=robot, map=map, ydot=ydot))
    return path


@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio", reason="Pinocchio is in the dev extra: pip install -e '.[dev]'")


def test_urdf_robot_gives_pinocchios_jacobian_and_the_closed_form(folder, pin):
    from tests.models.pinocchio_reference import pin_chain, pin_values

    spec = load_problem(_write(folder, '{urdf = "arms/six.urdf", tip = "tool"}'))
    data = resolve_data(get_kind(spec.kind), spec.path, spec.raw_data, None)
    robot = data["robot"]
    assert isinstance(robot, UrdfRobot) and robot.written == "arms/six.urdf" and robot.tip == "tool"
    q = np.array([0.3, 0.4, 0.1, 0.5, -0.6, 0.2])
    arm = make_robot(robot)
    J = pin_values(pin, pin_chain(pin, folder / "arms" / "six.urdf", arm.joint_names), "tool", q, np.zeros(6))["jacobian"]
    np.testing.assert_allclose(data["J"], J, rtol=KINEMATICS.rtol, atol=KINEMATICS.atol)
    case = build_case(spec)
    ydot = np.array([0.05, -0.02, 0.03, 0.0, 0.1, -0.05])
    want = np.linalg.solve(J.T @ J / 0.001 + 0.01 * np.eye(6), J.T @ ydot / 0.001)  # (84), C = 1e-3 I, W = 1e-2 I
    np.testing.assert_allclose(case.reference["dq"], want, rtol=EXACT.rtol, atol=EXACT.atol)


def test_osc_file_uses_the_urdf_dynamics(pin):
    from tests.models.pinocchio_reference import pin_chain, pin_values

    spec = load_problem(ROBOTS / "osc_six_link.toml")
    case = build_case(spec)
    d = spec.raw_data
    q, qd, yddot = (np.array(d[k]) for k in ("q", "qd", "yddot"))
    arm = make_robot(case.extras["robot"])
    v = pin_values(pin, pin_chain(pin, ROBOTS / "six_link_prismatic.urdf", arm.joint_names), "tool", q, qd)
    J, Jd, M, F = v["jacobian"][:3], v["jacobian_dot"][:3], v["mass_matrix"], v["bias"]
    Minv = np.linalg.inv(M)
    # (96) with H = M^-1, h = 0: u = Lambda (yddot - Jdot qd - J M^-1 F), Lambda = (J M^-1 J')^-1, then J' Lambda
    lam = np.linalg.inv(J @ Minv @ J.T)
    u = J.T @ lam @ (yddot - Jd @ qd - J @ Minv @ F)
    scale = max(1.0, float(np.abs(u).max()))
    np.testing.assert_allclose(case.reference["u"], u, rtol=EXACT.rtol, atol=EXACT.atol * scale)


def test_limits_robot_are_the_urdf_limit_tags(folder):
    path = folder / "lim.toml"
    path.write_text(IK.format(robot='{urdf = "arms/six.urdf", tip = "tool"}', map="position",
                              ydot="[0.05, -0.02, 0.03]") + "limits = {robot = true, dt = 0.1}\n")
    spec = load_problem(path)
    case = build_case(spec)
    lo, hi = case.extras["box"]
    arm = make_robot(resolve_data(get_kind(spec.kind), spec.path, spec.raw_data, None)["robot"])
    q = np.array([0.3, 0.4, 0.1, 0.5, -0.6, 0.2])
    np.testing.assert_array_equal(hi, np.minimum(arm.dq_max, (arm.q_max - q) / 0.1))
    np.testing.assert_array_equal(lo, np.maximum(-arm.dq_max, (arm.q_min - q) / 0.1))


@pytest.mark.parametrize("robot, pattern", [
    ('{urdf = "../six.urdf"}', r"data\.robot\.urdf: must stay inside this file's folder .*'\.\./six\.urdf' leaves it"),
    ('{urdf = "arms/../../six.urdf"}', r"data\.robot\.urdf: must stay inside this file's folder"),
    ('{urdf = "/etc/passwd"}', r"data\.robot\.urdf: must be a path relative to this file's folder; got the absolute "
                               r"path '/etc/passwd'"),
    ('{urdf = "~/x.urdf"}', r"data\.robot\.urdf: must be a path relative to this file's folder"),
    ('{urdf = "arms/none.urdf"}', r"data\.robot\.urdf: cannot read 'arms/none\.urdf'"),
    ('{urdf = "arms/six.urdf"}', r"data\.robot\.urdf: 'arms/six\.urdf' gives no model: `tip`: the robot "
                                 r"'six_link_prismatic' has 2 leaf links below 'world'.*\['camera', 'tool'\]"),
    ('{urdf = "arms/six.urdf", tip = "tol"}', r"data\.robot\.urdf: .*`tip`: 'tol' is not a link"),
    ('{urdf = "arms/six.urdf", tpi = "tool"}', r"data\.robot\.tpi: unknown key \(did you mean 'tip'\?\)"),
    ('{tip = "tool"}', r"data\.robot\.urdf: missing required key"),
    ("3", r"data\.robot: expected a robot name or a table \{urdf = \.\.\.\}; got the number 3"),
    ('"pnada"', r"data\.robot: unknown value 'pnada' \(did you mean 'panda'\?\)"),
], ids=["dotdot", "dotdot-inside", "absolute", "home", "missing", "several-leaves", "bad-tip", "unknown-key",
        "no-urdf", "number", "typo"])
def test_bad_robot_is_refused_naming_the_key(folder, robot, pattern):
    with pytest.raises(ProblemFileError, match=pattern):
        load_problem(_write(folder, robot))


def test_a_link_leaving_the_folder_is_refused(folder, tmp_path_factory):
    outside = tmp_path_factory.mktemp("outside") / "six.urdf"
    shutil.copy(ROBOTS / "six_link_prismatic.urdf", outside)
    os.symlink(outside, folder / "arms" / "link.urdf")
    with pytest.raises(ProblemFileError, match=r"data\.robot\.urdf: must stay inside this file's folder"):
        load_problem(_write(folder, '{urdf = "arms/link.urdf", tip = "tool"}'))


def test_planar_robot_still_refuses_3d_tasks_and_urdf_arms_take_them(folder):
    with pytest.raises(ProblemFileError, match=r"data\.map: task 'pose' needs a 3-D robot"):
        load_text(IK.format(robot='"planar3"', map="pose", ydot="[0.1]").replace(
            "q = [0.3, 0.4, 0.1, 0.5, -0.6, 0.2]", "q = [0.3, 0.4, 0.1]"), str(folder / "x.toml"))
    assert load_problem(_write(folder, '{urdf = "arms/six.urdf", tip = "tool"}', map="z", ydot="[0.1]")).kind == \
        "regularized_ik"


def test_a_wrong_size_q_names_the_urdf_robot(folder):
    path = folder / "q.toml"
    path.write_text(IK.format(robot='{urdf = "arms/six.urdf", tip = "tool"}', map="position", ydot="[0.1, 0, 0]")
                    .replace("q = [0.3, 0.4, 0.1, 0.5, -0.6, 0.2]", "q = [0.3, 0.4]"))
    with pytest.raises(ProblemFileError, match=r"data\.q: must have shape \(6,\) for robot 'arms/six\.urdf \(tip tool\)'"):
        load_problem(path)


@pytest.mark.parametrize("name", sorted(p.name for p in ROBOTS.glob("*.toml")))
def test_our_problem_files_build(name):
    case = build_case(load_problem(ROBOTS / name))
    assert isinstance(case.extras["robot"], UrdfRobot)


def test_an_edited_urdf_changes_the_digest_and_the_model(folder):
    """Per-process caches are keyed by the spec's digest (and models by the URDF's): editing only the URDF counts."""
    path = _write(folder, '{urdf = "arms/six.urdf", tip = "tool"}')

    def load():
        spec = load_problem(path)
        robot = resolve_data(get_kind(spec.kind), spec.path, spec.raw_data, None)["robot"]
        return spec.digest, make_robot(robot).description.masses[2]

    before = load()
    urdf = folder / "arms" / "six.urdf"
    urdf.write_text(urdf.read_text().replace('<mass value="0.25"/>', '<mass value="0.35"/>'))
    after = load()
    assert before[0] != after[0]
    assert after[1] - before[1] == pytest.approx(0.1)  # the camera is payload of the telescope: a new model

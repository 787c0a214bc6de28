"""from_urdf against Pinocchio on the serial arms of example-robot-data and on our own URDFs (issue 22's targets).

At 20 random configurations (uniform within the limits; continuous joints in [-pi, pi]) and velocities (within
the speed limits, capped at 3): fk, pose, J, Jdot and Jdot qd within KINEMATICS (1e-12), M and F = -(C qd + g)
within EXACT (1e-10), both relative to the output's scale.  Pinocchio reads the file with its own parser; the
joints off the chain are locked at 0 in its model, as from_urdf holds them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qpcontrol.models import from_urdf
from qpcontrol.tolerances import EXACT, KINEMATICS

from .pinocchio_reference import ERD_ARMS, erd_file, pin_chain, pin_values

N_STATES = 20
OURS = Path(__file__).resolve().parents[2] / "problems" / "robots"
KINEMATIC = ("fk", "pose", "jacobian", "jacobian_dot", "jdot_qd")


@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio", reason="Pinocchio is in the dev extra: pip install -e '.[dev]'")


def states(rng, arm, k=N_STATES):
    """``k`` states: positions uniform within the limits ([-pi, pi] where infinite), speeds within min(dq_max, 3)."""
    lo = np.where(np.isfinite(arm.q_min), arm.q_min, -np.pi)
    hi = np.where(np.isfinite(arm.q_max), arm.q_max, np.pi)
    v = np.minimum(arm.dq_max, 3.0)
    return [(rng.uniform(lo, hi), rng.uniform(-v, v)) for _ in range(k)]


def ours(arm, name, q, qd):
    if name == "jdot_qd":
        return arm.evaluate("jacobian_dot", q, qd) @ qd
    return arm.evaluate(name, *((q, qd) if name in ("jacobian_dot", "bias") else (q,)))


def assert_matches_pinocchio(pin, arm, model, rng):
    for q, qd in states(rng, arm):
        for name, want in pin_values(pin, model, arm.tip, q, qd).items():
            tol = KINEMATICS if name in KINEMATIC else EXACT
            scale = max(1.0, float(np.abs(want).max()))
            np.testing.assert_allclose(ours(arm, name, q, qd), want, rtol=tol.rtol, atol=tol.atol * scale,
                                       err_msg=f"{name} at q={q.tolist()}, qd={qd.tolist()}")


@pytest.mark.parametrize("relative, tip", [(f, t) for _, f, t in ERD_ARMS], ids=[i for i, _, _ in ERD_ARMS])
def test_example_robot_data_arms(pin, rng, relative, tip):
    path = erd_file(relative)
    arm = from_urdf(path, tip=tip)
    assert_matches_pinocchio(pin, arm, pin_chain(pin, path, arm.joint_names), rng)


@pytest.mark.parametrize("name, tip, n", [("two_link.urdf", None, 2), ("six_link_prismatic.urdf", "tool", 6)])
def test_our_urdfs(pin, rng, name, tip, n):
    """Our URDFs exercise what the arms above do not: a prismatic joint, inertial rpy, a tilted axis, a branch."""
    arm = from_urdf(OURS / name, tip=tip)
    assert arm.n == n
    assert_matches_pinocchio(pin, arm, pin_chain(pin, OURS / name, arm.joint_names), rng)


def test_six_link_structure():
    arm = from_urdf(OURS / "six_link_prismatic.urdf", tip="tool")
    assert arm.joint_types == ("revolute", "revolute", "prismatic", "revolute", "revolute", "continuous")
    assert arm.description.lumped[2] == ("telescope", "camera")  # the camera branch is payload of the telescope
    assert (arm.q_min[5], arm.q_max[5]) == (-np.inf, np.inf)  # continuous
    assert (arm.q_min[2], arm.q_max[2], arm.dq_max[2], arm.tau_max[2]) == (0.0, 0.3, 0.25, 200.0)
    assert np.all(arm.q_min <= arm.q_neutral) and np.all(arm.q_neutral <= arm.q_max)
    assert arm == from_urdf((OURS / "six_link_prismatic.urdf").read_text(), tip="tool")  # a path or the XML itself
    assert arm != from_urdf(OURS / "six_link_prismatic.urdf", tip="tool", gravity=1.62)
    assert repr(arm) == ("SerialArm('six_link_prismatic': 'world' -> 'tool', 6 joints ['yaw', 'pitch', 'extend', "
                         "'wrist_tilt', 'wrist_bend', 'wrist_roll'], gravity=9.81)")


def test_locked_joints_equal_pinocchio_reduced_model(pin, rng):
    """joints=...: the chain's other joints held at 0, as Pinocchio's buildReducedModel holds them."""
    path = OURS / "six_link_prismatic.urdf"
    keep = ("yaw", "pitch", "wrist_tilt", "wrist_bend")
    arm = from_urdf(path, tip="tool", joints=keep)
    assert arm.joint_names == keep and arm.description.held == ("extend", "wrist_roll")
    assert_matches_pinocchio(pin, arm, pin_chain(pin, path, keep), rng)


def test_base_below_the_root_is_the_root_model_seen_from_the_base(rng):
    """base="mount": the world model's outputs expressed in the mount's frame (a fixed transform), same dynamics
    about the joints (what hangs from the base does not move)."""
    path = OURS / "six_link_prismatic.urdf"
    world, mount = from_urdf(path, tip="tool"), from_urdf(path, base="mount", tip="tool")
    X = np.linalg.inv(world.evaluate("pose", np.zeros(6)) @ np.linalg.inv(mount.evaluate("pose", np.zeros(6))))
    R = X[:3, :3]
    for q, qd in states(rng, world, 3):
        tol = KINEMATICS
        np.testing.assert_allclose(mount.evaluate("pose", q), X @ world.evaluate("pose", q), rtol=tol.rtol,
                                   atol=tol.atol)
        J, Jm = world.evaluate("jacobian", q), mount.evaluate("jacobian", q)
        np.testing.assert_allclose(Jm, np.vstack([R @ J[:3], R @ J[3:]]), rtol=tol.rtol, atol=tol.atol)
        np.testing.assert_allclose(mount.evaluate("mass_matrix", q), world.evaluate("mass_matrix", q),
                                   rtol=EXACT.rtol, atol=EXACT.atol)
        # the mount is turned about z only, so gravity along -z is the same in both frames
        np.testing.assert_allclose(mount.evaluate("bias", q, qd), world.evaluate("bias", q, qd), rtol=EXACT.rtol,
                                   atol=EXACT.atol)


def test_talos_left_arm_from_the_whole_robot(pin, rng):
    """base="torso_2_link" in the whole Talos (legs, torso, head, right arm off the chain): the 7-joint left arm,
    against Pinocchio on the same file with every other joint locked, its outputs seen from the torso frame."""
    path = erd_file("talos_data/robots/talos_reduced.urdf")
    arm = from_urdf(path, base="torso_2_link", tip="arm_left_7_link")
    assert arm.joint_names == tuple(f"arm_left_{i}_joint" for i in range(1, 8))
    model = pin_chain(pin, path, arm.joint_names)
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    X = data.oMf[model.getFrameId("torso_2_link")].homogeneous  # the torso in Pinocchio's world (the root)
    np.testing.assert_array_equal(X[:3, :3], np.eye(3))  # upright: gravity is along the torso's -z too
    B = np.kron(np.eye(2), X[:3, :3])
    for q, qd in states(rng, arm):
        want = pin_values(pin, model, arm.tip, q, qd)
        got = {"pose": X @ arm.evaluate("pose", q), "jacobian": B @ arm.evaluate("jacobian", q),
               "jacobian_dot": B @ arm.evaluate("jacobian_dot", q, qd),
               "mass_matrix": arm.evaluate("mass_matrix", q), "bias": arm.evaluate("bias", q, qd)}
        for name, value in got.items():
            tol = KINEMATICS if name in KINEMATIC else EXACT
            scale = max(1.0, float(np.abs(want[name]).max()))
            np.testing.assert_allclose(value, want[name], rtol=tol.rtol, atol=tol.atol * scale, err_msg=name)

"""Pinocchio as the independent reference of the URDF arm models: its model of a URDF's chain, values at a state.

Pinocchio (``pin``, dev extra) reads the same URDF with its own parser (urdfdom) and computes with its own
algorithms (spatial algebra, CRBA, RNEA); nothing of qpcontrol is used.  The chain's model in Pinocchio is the
whole URDF with every joint off the chain locked at 0 (``buildReducedModel``), which is what ``from_urdf`` holds
them at; continuous joints are (cos, sin) pairs in Pinocchio's configuration.
"""

from __future__ import annotations

import importlib.metadata
from pathlib import Path

import numpy as np
import pytest

ERD_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"

#: the serial arms of example-robot-data checked against Pinocchio: (id, file, tip)
ERD_ARMS = [
    ("panda", "panda_description/urdf/panda.urdf", "panda_link8"),
    ("ur5", "ur_description/urdf/ur5_robot.urdf", "tool0"),
    ("ur10", "ur_description/urdf/ur10_robot.urdf", "tool0"),
    ("kinova", "kinova_description/robots/kinova.urdf", "j2s6s200_end_effector"),
    ("xarm7", "xarm_description/urdf/xarm7.urdf", "link_eef"),
    ("z1", "z1_description/urdf/z1.urdf", "gripperMover"),
    ("so100", "so_arm_description/urdf/so100.urdf", "jaw"),
    ("talos_left_arm", "talos_data/robots/talos_left_arm.urdf", "arm_left_7_link"),
]


def erd_file(relative: str) -> Path:
    """A file of the example-robot-data wheel (dev extra); skip with the install command where it is absent."""
    try:
        root = Path(str(importlib.metadata.distribution("example-robot-data").locate_file(ERD_ROBOTS)))
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (it is in the dev extra: pip install -e '.[dev]')")
    path = root / relative
    if not path.is_file():
        pytest.skip(f"example-robot-data is installed but has no {relative}")
    return path


def pin_chain(pin, urdf: Path | str, joint_names, *, xml: bool = False, gravity: float = 9.81):
    """Pinocchio's model of ``urdf`` with every joint but ``joint_names`` locked at 0 (its neutral configuration)."""
    full = pin.buildModelFromXML(urdf) if xml else pin.buildModelFromUrdf(str(urdf))
    full.gravity.linear = np.array([0.0, 0.0, -gravity])
    lock = [i for i in range(1, full.njoints) if full.names[i] not in joint_names]
    model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
    assert [model.names[i] for i in range(1, model.njoints)] == list(joint_names)
    return model


def pin_configuration(model, q):
    """Pinocchio's configuration vector for joint positions ``q`` (a continuous joint as cos, sin)."""
    out = np.zeros(model.nq)
    for i, qi in enumerate(q):
        j = model.joints[i + 1]
        if j.nq == 2:
            out[j.idx_q:j.idx_q + 2] = np.cos(qi), np.sin(qi)
        else:
            out[j.idx_q] = qi
    return out


def pin_values(pin, model, tip: str, q, qd) -> dict[str, np.ndarray]:
    """fk, pose, J, Jdot, Jdot qd, M and F = -(C qd + g) of ``tip`` at ``(q, qd)``, world frame (LOCAL_WORLD_ALIGNED)."""
    data = model.createData()
    qp = pin_configuration(model, q)
    fid = model.getFrameId(tip)
    pin.framesForwardKinematics(model, data, qp)
    T = data.oMf[fid].homogeneous.copy()
    J = pin.computeFrameJacobian(model, data, qp, fid, pin.LOCAL_WORLD_ALIGNED)
    pin.computeJointJacobiansTimeVariation(model, data, qp, qd)
    pin.updateFramePlacements(model, data)
    Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    pin.forwardKinematics(model, data, qp, qd, np.zeros(model.nv))
    acc = pin.getFrameClassicalAcceleration(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    M = np.triu(pin.crba(model, data, qp))  # Pinocchio fills the upper triangle
    M = M + np.triu(M, 1).T
    nle = pin.nonLinearEffects(model, data, qp, qd)  # C qd + g
    return {"pose": T, "fk": T[:3, 3], "jacobian": J, "jacobian_dot": Jdot,
            "jdot_qd": np.concatenate([acc.linear, acc.angular]), "mass_matrix": M, "bias": -nle}

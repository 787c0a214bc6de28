"""The Panda IK case of ``benchmarks/bench_ik.py`` for the tests: targets, gains, limits, task velocities."""

from __future__ import annotations

import numpy as np

import qpcontrol as qc

DT = 0.01  # control period [s]
GAIN_POS, GAIN_ORI, GAIN_POST = 20.0, 20.0, 2.0  # task gains [1/s]


class PandaBenchCase:
    """Flange position and orientation targets off the neutral posture, the posture target, half-speed limits."""

    def __init__(self) -> None:
        self.robot = robot = qc.Panda()
        self.q0 = np.array(robot.q_neutral)
        T0 = np.array(robot.pose(self.q0))
        axis = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
        K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        self.p_d = T0[:3, 3] + np.array([0.15, -0.1, 0.1])
        self.R_d = (np.eye(3) + np.sin(0.4) * K + (1 - np.cos(0.4)) * K @ K) @ T0[:3, :3]
        self.limits = qc.JointLimits(dq_min=-0.5 * robot.dq_max, dq_max=0.5 * robot.dq_max, q_min=robot.q_min,
                                     q_max=robot.q_max, dt=DT)

    def tasks(self, q: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(J, [ydot_position, ydot_orientation, ydot_posture])`` at ``q`` (gain times error)."""
        T, J = np.array(self.robot.pose(q)), np.array(self.robot.jacobian(q))
        S = self.R_d @ T[:3, :3].T
        S = S - S.T
        return J, [GAIN_POS * (self.p_d - T[:3, 3]), 0.5 * GAIN_ORI * S[[2, 0, 1], [1, 2, 0]],
                   GAIN_POST * (self.q0 - q)]

"""Task costs (eqs. 47-49, 66-68) against the exact task errors they expand."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import PlanarArm
from qpcontrol.laws.lqg.task_costs import (
    DynamicTask, dynamic_task_costs, kinematic_task_costs, task_cost_gradient,
)
from qpcontrol.tolerances import EXACT

from .problems import exact_gradient, reaching_tasks

T = 10


def test_task_costs_eq48_49_are_the_quadratic_expansion(rng):
    """x'Rx - 2r'x equals ||y* - phi(q_hat) - J (q - q_hat)||^2_{C^-1} up to a constant in q."""
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)[:1]
    q_hat = rng.standard_normal((T + 1, 3))
    R, r = kinematic_task_costs(tasks, q_hat)
    t = T
    J = arm.evaluate("jacobian", q_hat[t])
    y = arm.evaluate("fk", q_hat[t])
    C_inv = 1e3 * np.eye(2)

    def exact(qv):
        e = np.array([0.3, 0.9]) - y - J @ (qv - q_hat[t])
        return e @ C_inv @ e

    q1, q2 = rng.standard_normal(3), rng.standard_normal(3)
    quad = lambda qv: qv @ R[t] @ qv - 2 * r[t] @ qv  # noqa: E731
    assert quad(q1) - quad(q2) == pytest.approx(exact(q1) - exact(q2), rel=EXACT.rtol)


def test_dynamic_task_costs_eq67_68(rng):
    arm = PlanarArm([0.5, 0.4])
    task = DynamicTask(arm.fk, [0.5, 0.2], [0.1, -0.1], rho=10.0, nu=2.0)
    q_hat = rng.standard_normal((3, 2))
    R, r = dynamic_task_costs([task], q_hat)
    J, y = arm.evaluate("jacobian", q_hat[1]), arm.evaluate("fk", q_hat[1])
    x1, x2 = rng.standard_normal(4), rng.standard_normal(4)

    def exact(x):
        q, qd = x[:2], x[2:]
        return 10 * np.sum((np.array([0.5, 0.2]) - y - J @ (q - q_hat[1])) ** 2) + 2 * np.sum((np.array([0.1, -0.1]) - J @ qd) ** 2)

    quad = lambda x: x @ R[1] @ x - 2 * r[1] @ x  # noqa: E731
    assert quad(x1) - quad(x2) == pytest.approx(exact(x1) - exact(x2), rel=EXACT.rtol)


def test_exact_cost_gradient_against_casadi_ad(rng):
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)
    q = rng.standard_normal((T + 1, 3))
    H = 10 * np.eye(3) + np.diag([1.0, 2.0, 3.0])
    g, scale = task_cost_gradient(tasks, H, q)
    ref = exact_gradient(tasks, H, q)
    np.testing.assert_allclose(g, ref, rtol=EXACT.rtol, atol=EXACT.atol * max(1.0, scale))


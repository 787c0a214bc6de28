"""Task costs (eqs. 47-49, 66-68) and the iterated linearisation against CasADi's NLP on the exact problem."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol import QP, Status, apply, sqnorm
from qpcontrol.laws.tasks import (
    DynamicTask, KinematicTask, dynamic_task_costs, kinematic_task_costs, solve_kinematic_tasks, task_cost,
)
from qpcontrol.robots import PlanarArm

T = 10


def _reaching_tasks(arm):
    """Reach (0.3, 0.9) at the final step, pass near (0.8, 0.5) at t = 5; a weak posture task throughout."""
    target = np.zeros((T + 1, 2))
    prec = np.zeros(T + 1)
    target[T], prec[T] = [0.3, 0.9], 1e3
    target[5], prec[5] = [0.8, 0.5], 1e2
    q = ca.SX.sym("q", 3)
    posture = ca.Function("posture", [q], [q])
    return [KinematicTask(arm.fk, target, prec), KinematicTask(posture, np.zeros(3), 1e-2)]


def test_task_costs_eq48_49_are_the_quadratic_expansion(rng):
    """x'Rx - 2r'x equals ||y* - phi(q_hat) - J (q - q_hat)||^2_{C^-1} up to a constant in q."""
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = _reaching_tasks(arm)[:1]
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
    assert quad(q1) - quad(q2) == pytest.approx(exact(q1) - exact(q2), rel=1e-10)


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
    assert quad(x1) - quad(x2) == pytest.approx(exact(x1) - exact(x2), rel=1e-10)


def test_iterated_linearisation_matches_nlp_on_exact_problem():
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = _reaching_tasks(arm)
    q0 = np.array([0.2, 0.4, 0.3])
    H = 10 * np.eye(3)
    gn = solve_kinematic_tasks(tasks, q0, H, T)
    assert gn.converged, gn.costs[-5:]
    assert all(b <= a + 1e-12 for a, b in zip(gn.costs, gn.costs[1:]))
    assert np.linalg.norm(arm.evaluate("fk", gn.q[T]) - [0.3, 0.9]) < 0.02  # reached, up to the soft cost

    # the exact nonlinear problem through the DSL, solved by IPOPT from the initial posture
    qp = QP()
    q = qp.variable("q", (T + 1, 3))
    terms = sqnorm(q[1:] - q[:-1], np.broadcast_to(H, (T, 3, 3)))
    for t in range(1, T + 1):
        for task in tasks:
            f, tgt, P = task.resolved(T)
            if np.any(P[t]):
                terms = terms + sqnorm(apply(task.phi, q[t]) - tgt[t], P[t])
    qp.minimize(terms)
    qp.subject_to(q[0] == q0)
    sol = qp.solve("casadi:ipopt", initial={"q": np.tile(q0, (T + 1, 1))})
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[q], gn.q, atol=1e-7)
    assert sol.objective == pytest.approx(task_cost(tasks, H, gn.q), rel=1e-9)

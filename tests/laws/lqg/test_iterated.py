"""The iterated linearisation (eqs. 45-49) against CasADi's NLP solver on the exact nonlinear problem."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol import QP, DimensionError, InputError, PlanarArm, Status, get_solver, sqnorm
from qpcontrol.qp import apply
from qpcontrol.laws.lqg.iterated import solve_kinematic_tasks
from qpcontrol.laws.lqg.task_costs import KinematicTask, task_cost
from qpcontrol.tolerances import EXACT

from .problems import exact_gradient, reaching_tasks

T = 10


def test_iterated_linearisation_matches_nlp_on_exact_problem():
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)
    q0 = np.array([0.2, 0.4, 0.3])
    H = 10 * np.eye(3)
    gn = solve_kinematic_tasks(tasks, q0, H, T)
    assert gn.converged and not gn.stalled, gn.costs[-5:]
    roundoff = 8 * np.finfo(float).eps * max(gn.costs)
    assert all(b <= a + roundoff for a, b in zip(gn.costs, gn.costs[1:]))
    assert np.linalg.norm(arm.evaluate("fk", gn.q[T]) - [0.3, 0.9]) < 0.02  # reached to 2 cm (a soft cost)
    # converged means the first-order condition: the gradient by CasADi's AD of the exact cost is small
    g = exact_gradient(tasks, H, gn.q)
    assert np.max(np.abs(g)) <= gn.gradient_tolerance + EXACT.atol
    assert gn.gradient_norm == pytest.approx(np.max(np.abs(g)), rel=EXACT.rtol, abs=EXACT.atol)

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
    tol = get_solver("casadi:ipopt").tolerance
    np.testing.assert_allclose(sol[q], gn.q, rtol=tol.rtol, atol=tol.atol)
    assert sol.objective == pytest.approx(task_cost(tasks, H, gn.q), rel=tol.rtol)


def test_stalled_line_search_is_not_converged():
    """A task map with a jump just ahead of q: no step fraction down to MIN_STEP decreases the exact cost.

    The old rule accepted the cost increase once alpha < 1e-6 and, because alpha * |step| < tol there, reported
    convergence with a gradient of 20; now the step is refused and the result says stalled, not converged.
    """
    z = ca.SX.sym("q", 1)
    jump = ca.Function("jump", [z], [z + ca.if_else(z > 1e-12, 1.0, 0.0)])  # its AD Jacobian is 1 everywhere
    target, precision = np.array([[0.0], [1e-5]]), np.array([0.0, 1e6])
    tasks = [KinematicTask(jump, target, precision)]
    q0, H = np.zeros(1), np.eye(1)
    sol = solve_kinematic_tasks(tasks, q0, H, 1)
    assert not sol.converged and sol.stalled
    assert sol.iterations == 0 and sol.costs == [pytest.approx(1e6 * 1e-10, rel=EXACT.rtol)]
    np.testing.assert_array_equal(sol.q, 0.0)  # the increase was not accepted
    # gradient at q_1 = 0 by hand: -2 * precision * (target - phi(0)) = -20
    assert sol.gradient_norm == pytest.approx(20.0, rel=EXACT.rtol)
    np.testing.assert_array_equal(q0, 0.0)


def test_bad_input():
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)
    q0, H = np.zeros(3), np.eye(3)
    with pytest.raises(InputError, match=r"`T` must be an integer >= 1"):
        solve_kinematic_tasks(tasks, q0, H, 2.5)
    with pytest.raises(InputError, match=r"`tol` must be > 0"):
        solve_kinematic_tasks(tasks, q0, H, T, tol=0.0)
    with pytest.raises(DimensionError, match=r"`q_init` must have shape \(11, 3\)"):
        solve_kinematic_tasks(tasks, q0, H, T, q_init=np.zeros((T, 3)))
    q_init = np.ones((T + 1, 3))
    solve_kinematic_tasks(tasks, q0, H, T, q_init=q_init, max_iter=1)
    np.testing.assert_array_equal(q_init, 1.0)  # copied, not overwritten with q0


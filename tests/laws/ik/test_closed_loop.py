"""Closed-loop IK: a robot tracks a moving target for 200 steps with the law's QP built once and re-solved
(``qp.update(J=..., ydot=..., q=...)``, warm-started) at every step.

With inactive limits each step equals the closed form (84) / (79); with active limits the postures never
leave the box and each step equals the brute-force (active-set enumeration) solution of the bounded QP.
``ROBOTS`` is the list to extend with other models exposing ``fk``/``jacobian`` CasADi functions and ``dof``.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import (
    JointLimits, Panda, PlanarArm, build_motion_rate_qp, build_regularized_ik_qp, motion_rate, regularized_ik,
    solver_tolerance,
)

from ...conftest import QP_SOLVERS
from . import box_qp_by_enumeration

inv = np.linalg.inv
ROBOTS = [pytest.param(lambda: PlanarArm([0.5, 0.4, 0.3]), id="planar3")]
SOLVERS = [s for s in ("osqp", "daqp") if s in QP_SOLVERS]  # ADMM and active set; each run is 200 solves
STEPS, DT, GAIN = 200, 0.01, 5.0


@pytest.fixture(params=ROBOTS)
def robot(request):
    return request.param()


def value(f, q):
    out = np.asarray(f(q), dtype=float)
    return out.ravel() if out.ndim == 2 and out.shape[1] == 1 else out


def target(t):
    """A circle inside the planar arm's reach, and its velocity."""
    w = 1.5
    return (np.array([0.6, 0.4]) + 0.15 * np.array([np.cos(w * t), np.sin(w * t)]),
            0.15 * w * np.array([-np.sin(w * t), np.cos(w * t)]))


def run(robot, law, solver, limits, W, C):
    """Simulate; yields per step (q, J, ydot, dq from the QP)."""
    n = robot.dof
    q = np.array([0.2, 0.9, 0.6])[:n]
    y0, yd0 = target(0.0)
    J = value(robot.jacobian, q)
    ydot = yd0 + GAIN * (y0 - value(robot.fk, q))
    if law == "regularized":
        qp = build_regularized_ik_qp(J, ydot, W, C, limits=limits, q=q)
    else:
        qp = build_motion_rate_qp(J, ydot, W, limits=limits, q=q)
    dq_var = qp.variables["dq"]
    for k in range(STEPS):
        y_star, yd_star = target(k * DT)
        J = value(robot.jacobian, q)
        ydot = yd_star + GAIN * (y_star - value(robot.fk, q))
        qp.update(J=J, ydot=ydot, q=q)
        sol = qp.solve(solver)
        assert sol.is_optimal, f"step {k}: {sol.message}"
        dq = sol[dq_var]
        yield q, J, ydot, dq
        q = q + DT * dq


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("law", ["regularized", "motion_rate"])
def test_tracking_with_inactive_limits_equals_the_closed_form_each_step(robot, law, solver):
    n = robot.dof
    W, C = np.diag(np.linspace(1.0, 2.0, n)), 1e-3 * np.eye(2)
    limits = JointLimits(dq_min=-50 * np.ones(n), dq_max=50 * np.ones(n), q_min=-10 * np.ones(n), q_max=10 * np.ones(n),
                         dt=DT)
    tol = solver_tolerance(solver)
    errors = []
    for q, J, ydot, dq in run(robot, law, solver, limits, W, C):
        closed = regularized_ik(J, ydot, W, C) if law == "regularized" else motion_rate(J, ydot, W)
        lo, hi = limits.box(n, q)
        assert np.all(closed < hi) and np.all(closed > lo)  # the limits are inactive
        np.testing.assert_allclose(dq, closed, rtol=tol.rtol, atol=tol.atol)
        errors.append(np.linalg.norm(target(len(errors) * DT)[0] - value(robot.fk, q)))
    assert errors[-1] < errors[0]


@pytest.mark.parametrize("solver", SOLVERS)
def test_tracking_with_active_limits_never_violates_them(robot, solver):
    n = robot.dof
    W, C = np.eye(n), 1e-3 * np.eye(2)
    q_max = np.full(n, np.inf)
    q_max[1:3] = [1.2, 1.0]  # unlimited, the elbow and the wrist would bend to 1.46 and 1.15
    limits = JointLimits(dq_min=-1.0 * np.ones(n), dq_max=1.0 * np.ones(n), q_min=-np.full(n, np.pi), q_max=q_max,
                         dt=DT)
    tol = solver_tolerance(solver)
    Cinv = inv(C)
    active_steps = 0
    postures = []
    for q, J, ydot, dq in run(robot, "regularized", solver, limits, W, C):
        lo, hi = limits.box(n, q)
        assert np.all(dq <= hi + tol.atol) and np.all(dq >= lo - tol.atol)
        P, c = 2 * (W + J.T @ Cinv @ J), -2 * J.T @ Cinv @ ydot
        ref, active = box_qp_by_enumeration(P, c, lo, hi)
        np.testing.assert_allclose(dq, ref, rtol=tol.rtol, atol=tol.atol * 10)
        active_steps += active > 0
        postures.append(q + DT * dq)
    postures = np.array(postures)
    assert active_steps >= STEPS // 4  # the limits really bind
    assert np.all(postures <= limits.q_max + tol.atol) and np.all(postures >= limits.q_min - tol.atol)


@pytest.mark.parametrize("solver", SOLVERS)
def test_panda_tracks_a_moving_target_within_its_joint_limits(solver):
    """The 7-DoF arm: the flange follows a circle for 200 steps; one QP (its own position and velocity limits,
    a velocity box tightened so that it binds) built once; inactive steps equal the closed form (84); every
    posture stays inside the published joint limits; the first binding steps equal the enumeration."""
    arm = Panda()
    n = arm.dof
    fk = lambda q: value(arm.fk, q)  # noqa: E731
    jac = lambda q: value(arm.jacobian, q)[:3]  # noqa: E731 - the position rows: the flange task
    q = arm.q_neutral.copy()
    center = fk(q)
    w, radius = 1.5, 0.1

    def goal(t):
        return (center + radius * np.array([np.cos(w * t) - 1.0, np.sin(w * t), 0.0]),
                radius * w * np.array([-np.sin(w * t), np.cos(w * t), 0.0]))

    limits = JointLimits(dq_min=-0.15 * arm.dq_max, dq_max=0.15 * arm.dq_max, q_min=arm.q_min, q_max=arm.q_max, dt=DT)
    W, C = np.eye(n), 1e-4 * np.eye(3)
    tol = solver_tolerance(solver)
    y, yd = goal(0.0)
    qp = build_regularized_ik_qp(jac(q), yd + GAIN * (y - fk(q)), W, C, limits=limits, q=q)
    binding, errors = 0, []
    for k in range(STEPS):
        y, yd = goal(k * DT)
        J, ydot = jac(q), yd + GAIN * (y - fk(q))
        qp.update(J=J, ydot=ydot, q=q)
        sol = qp.solve(solver)
        assert sol.is_optimal, f"step {k}: {sol.message}"
        dq = sol[qp.variables["dq"]]
        lo, hi = limits.box(n, q)
        assert np.all(dq <= hi + tol.atol) and np.all(dq >= lo - tol.atol)
        closed = regularized_ik(J, ydot, W, C)
        if np.all(closed < hi) and np.all(closed > lo):
            np.testing.assert_allclose(dq, closed, rtol=tol.rtol, atol=tol.atol)
        else:
            binding += 1
            if binding <= 10:  # 3^7 active sets per enumeration: the first ten binding steps are checked
                Cinv = inv(C)
                ref, _ = box_qp_by_enumeration(2 * (W + J.T @ Cinv @ J), -2 * J.T @ Cinv @ ydot, lo, hi)
                np.testing.assert_allclose(dq, ref, rtol=tol.rtol, atol=10 * tol.atol)
        q = q + DT * dq
        assert np.all(q <= arm.q_max + tol.atol) and np.all(q >= arm.q_min - tol.atol)
        errors.append(float(np.linalg.norm(goal((k + 1) * DT)[0] - fk(q))))
    assert binding >= 1  # the velocity box binds at least once
    assert max(errors[STEPS // 2:]) < 0.01  # tracked to a centimetre

"""Optimal dynamic control / operational space control (seed eqs. 95-96) on robot models.

Ground truths: the simulated acceleration M^-1 (u + F) pushed through J and Jdot (and finite differences
of the forward kinematics), dense KKT solves with numpy inverses, Khatib's formulas with explicit
Lambda = (J M^-1 J')^-1, and active-set enumeration for the torque box.  ``ROBOTS`` is the list to extend
when another model (e.g. a 7-DoF arm with the same ``fk``/``jacobian``/``jacobian_dot``/``mass_matrix``/``bias``
CasADi functions) is available.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import (
    DimensionError, InputError, NonConvexError, Panda, PlanarArm, build_operational_space_qp, operational_space,
    operational_space_parameters, solver_tolerance,
)
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, MID

from ..conftest import EQ_SOLVERS, QP_SOLVERS
from .ik import box_qp_by_enumeration, kkt_solve

inv = np.linalg.inv

class PandaFlange:
    """The Panda with the flange position as the task (the position rows of its 6 x 7 Jacobian)."""

    def __init__(self) -> None:
        self.arm = Panda()
        self.dof = self.arm.dof
        self.fk = self.arm.fk
        self.mass_matrix, self.bias = self.arm.mass_matrix, self.arm.bias

    def jacobian(self, q):
        return np.asarray(self.arm.jacobian(q))[:3]

    def jacobian_dot(self, q, qd):
        return np.asarray(self.arm.jacobian_dot(q, qd))[:3]


ROBOTS = [pytest.param(lambda: PlanarArm([0.5, 0.4, 0.3], masses=[1.0, 0.8, 0.5]), id="planar3"),
          pytest.param(PandaFlange, id="panda")]
#: known solver issues on the Panda's torque box (measured here), strict.  casadi's HPIPM stopped at its
#: iteration limit at a point our residuals did not certify (M(q) spans 3 decades) until its adapter handed
#: it the program in units of its own primal and gradient magnitudes (solvers/casadi_conic.py)
PANDA_TORQUE_BOX_FAILS: set[str] = set()


@pytest.fixture(params=ROBOTS)
def robot(request):
    return request.param()


def value(f, *args):
    out = np.asarray(f(*args), dtype=float)
    return out.ravel() if out.ndim == 2 and out.shape[1] == 1 else out


def state(robot, rng):
    """Data of one control step: J, Jdot, qdot, yddot, M, F at a random state, plus q."""
    n = robot.dof
    q, qd = rng.uniform(-1, 1, n), rng.standard_normal(n)
    J = value(robot.jacobian, q)
    return dict(J=J, Jdot=value(robot.jacobian_dot, q, qd), qdot=qd, yddot=rng.standard_normal(J.shape[0]),
                M=value(robot.mass_matrix, q), F=value(robot.bias, q, qd)), q


def kkt_95(s, H, h):
    T = s["J"] @ inv(s["M"])
    b = s["yddot"] - s["Jdot"] @ s["qdot"] - T @ s["F"]
    return kkt_solve(2 * H, -2 * H @ h, T, b)


def test_task_acceleration_is_achieved(robot, rng):
    s, q = state(robot, rng)
    n = robot.dof
    H, h = random_spd(rng, n), rng.standard_normal(n)
    u = operational_space(**s, H=H, h=h)
    qdd = np.linalg.solve(s["M"], u + s["F"])  # simulate the dynamics
    np.testing.assert_allclose(s["J"] @ qdd + s["Jdot"] @ s["qdot"], s["yddot"], rtol=EXACT.rtol, atol=EXACT.atol)
    # independent of the model's Jdot: d^2/dt^2 phi(q + qd t + qdd t^2/2) at t = 0 by central differences
    tau = 1e-4
    path = lambda t: q + s["qdot"] * t + 0.5 * qdd * t**2  # noqa: E731
    fd = (value(robot.fk, path(tau)) - 2 * value(robot.fk, path(0.0)) + value(robot.fk, path(-tau))) / tau**2
    np.testing.assert_allclose(fd, s["yddot"], rtol=MID.rtol, atol=MID.atol)


def test_closed_form_is_the_kkt_solution_of_95(robot, rng):
    s, _ = state(robot, rng)
    H, h = random_spd(rng, robot.dof), rng.standard_normal(robot.dof)
    np.testing.assert_allclose(operational_space(**s, H=H, h=h), kkt_95(s, H, h), rtol=EXACT.rtol, atol=EXACT.atol)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_qp_on_every_solver(robot, rng, solver):
    s, _ = state(robot, rng)
    H, h = random_spd(rng, robot.dof), rng.standard_normal(robot.dof)
    qp = build_operational_space_qp(**s, H=H, h=h)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["u"]], kkt_95(s, H, h), rtol=tol.rtol, atol=tol.atol)


def test_H_equal_M_inverse_is_operational_space_control(robot, rng):
    """H = M^-1: u = J'Lambda (yddot - Jdot qdot) - J'Lambda J M^-1 F + (I - J' Jbar') h, Jbar = M^-1 J'Lambda."""
    s, _ = state(robot, rng)
    n, h = robot.dof, rng.standard_normal(robot.dof)
    M, J = s["M"], s["J"]
    Minv = inv(M)
    Lam = inv(J @ Minv @ J.T)
    Jbar = Minv @ J.T @ Lam
    N_T = np.eye(n) - J.T @ Jbar.T
    khatib = J.T @ Lam @ (s["yddot"] - s["Jdot"] @ s["qdot"]) - J.T @ Lam @ J @ Minv @ s["F"] + N_T @ h
    u = operational_space(**s, H=Minv, h=h)
    np.testing.assert_allclose(u, khatib, rtol=EXACT.rtol * np.linalg.cond(M), atol=EXACT.atol * np.linalg.cond(M))
    np.testing.assert_allclose(J @ Jbar, np.eye(J.shape[0]), rtol=EXACT.rtol, atol=EXACT.atol)  # a generalised inverse
    np.testing.assert_allclose(J @ Minv @ N_T, 0, atol=EXACT.atol)  # nullspace torque: no task acceleration
    sol = build_operational_space_qp(**s, H=Minv, h=h).solve("clarabel")
    tol = solver_tolerance("clarabel")
    np.testing.assert_allclose(sol.x, khatib, rtol=tol.rtol, atol=tol.atol)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_torque_box_respected_and_optimal(robot, rng, solver, request):
    if isinstance(robot, PandaFlange) and solver in PANDA_TORQUE_BOX_FAILS:
        request.applymarker(pytest.mark.xfail(reason=f"{solver} fails on the Panda's torque box (measured)",
                                              strict=True))
    s, _ = state(robot, rng)
    n = robot.dof
    H, h = random_spd(rng, n), np.zeros(n)
    u = operational_space(**s, H=H, h=h)
    j = int(np.argmax(np.abs(u)))
    u_max = np.full(n, np.inf)
    u_min = np.full(n, -np.inf)
    (u_max if u[j] > 0 else u_min)[j] = 0.5 * u[j]
    T = s["J"] @ inv(s["M"])
    b = s["yddot"] - s["Jdot"] @ s["qdot"] - T @ s["F"]
    ref, active = box_qp_by_enumeration(2 * H, -2 * H @ h, u_min, u_max, T, b)
    assert active == 1
    qp = build_operational_space_qp(**s, H=H, h=h, u_min=u_min, u_max=u_max)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    x = sol[qp.variables["u"]]
    assert np.all(x <= u_max + tol.atol) and np.all(x >= u_min - tol.atol)
    np.testing.assert_allclose(x, ref, rtol=tol.rtol, atol=tol.atol)


def test_qp_built_once_tracks_in_a_simulation_loop(robot, rng):
    """OSC (H = M^-1) on a moving state: qp.update(**operational_space_parameters(...)) per step, never rebuilt."""
    n, dt = robot.dof, 1e-3
    q, qd = rng.uniform(-1, 1, n), np.zeros(n)

    def data(q, qd, t):
        J = value(robot.jacobian, q)
        return dict(J=J, Jdot=value(robot.jacobian_dot, q, qd), qdot=qd,
                    yddot=np.array([np.cos(t), np.sin(t), np.cos(2 * t)])[: J.shape[0]], M=value(robot.mass_matrix, q),
                    F=value(robot.bias, q, qd))

    s = data(q, qd, 0.0)
    qp = build_operational_space_qp(**s, H=inv(s["M"]))
    tol = solver_tolerance("clarabel")
    for k in range(50):
        s = data(q, qd, k * dt)
        Minv = inv(s["M"])
        qp.update(**operational_space_parameters(**s, H=Minv))
        sol = qp.solve("clarabel")
        assert sol.is_optimal, sol.message
        u = sol[qp.variables["u"]]
        np.testing.assert_allclose(u, kkt_95(s, Minv, np.zeros(n)), rtol=tol.rtol, atol=tol.atol)
        qdd = np.linalg.solve(s["M"], u + s["F"])
        np.testing.assert_allclose(s["J"] @ qdd + s["Jdot"] @ qd, s["yddot"], rtol=tol.rtol, atol=tol.atol)
        qd = qd + dt * qdd
        q = q + dt * qd


def test_bad_input(robot, rng):
    s, _ = state(robot, rng)
    n = robot.dof
    H = random_spd(rng, n)
    before = {k: v.copy() for k, v in s.items()}
    with pytest.raises(NonConvexError, match="`M` must be symmetric positive definite"):
        operational_space(**{**s, "M": -s["M"]}, H=H)
    with pytest.raises(NonConvexError, match="`H` must be symmetric positive definite"):
        build_operational_space_qp(**s, H=H - 100 * np.eye(n))
    d = s["J"].shape[0]
    with pytest.raises(DimensionError, match=rf"`Jdot` must have shape \({d}, {n}\).*`J` has shape \({d}, {n}\)"):
        operational_space(**{**s, "Jdot": s["Jdot"][:, :2]}, H=H)
    with pytest.raises(DimensionError, match=rf"`F` must have shape \({n},\)"):
        operational_space(**{**s, "F": s["F"][:2]}, H=H)
    with pytest.raises(InputError, match=r"`yddot\[0\]` is NaN"):
        operational_space(**{**s, "yddot": np.concatenate([[np.nan], np.zeros(d - 1)])}, H=H)
    J_bad = s["J"].copy()
    J_bad[-1] = 2 * J_bad[0]
    with pytest.raises(InputError, match=rf"`T = J M\^-1`.*rank {d - 1} < {d}"):
        operational_space(**{**s, "J": J_bad}, H=H)
    lo, hi, nan_hi = np.zeros(n), np.ones(n), np.ones(n)
    lo[1], nan_hi[2] = 2.0, np.nan
    with pytest.raises(InputError, match=r"`u_min\[1\]` = 2 exceeds `u_max\[1\]` = 1"):
        build_operational_space_qp(**s, H=H, u_min=lo, u_max=hi)
    with pytest.raises(InputError, match=r"`u_max\[2\]` is NaN"):
        build_operational_space_qp(**s, H=H, u_max=nan_hi)
    with pytest.raises(DimensionError, match=rf"`u_max` must have shape \({n},\)"):
        build_operational_space_qp(**s, H=H, u_max=hi[:-1])
    # a string or complex bound (was numpy's bare ValueError / TypeError; issue 18)
    for bad in ("low", [1j, 0], [1j] + [0] * (n - 1)):
        with pytest.raises(InputError, match=r"`u_min` must be real numeric data"):
            build_operational_space_qp(**s, H=H, u_min=bad)
    with pytest.raises(InputError, match=r"`u_max` must be real numeric data"):
        build_operational_space_qp(**s, H=H, u_max="high")
    for k, v in s.items():
        np.testing.assert_array_equal(v, before[k])

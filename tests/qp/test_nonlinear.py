"""casadi functions in the DSL: the NLP path and its linearisation (eqs. 80-81)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol import QP, Status, sqnorm
from qpcontrol.qp import apply
from qpcontrol.tolerances import EXACT


def _arm():
    q = ca.SX.sym("q", 2)
    phi = ca.vertcat(ca.cos(q[0]) + ca.cos(q[0] + q[1]), ca.sin(q[0]) + ca.sin(q[0] + q[1]))
    return ca.Function("phi", [q], [phi])


@pytest.mark.parametrize("solver", ["casadi:ipopt", "casadi:sqpmethod"])
def test_nonlinear_constraint_reaches_target(solver):
    phi = _arm()
    y = np.array([1.2, 0.7])
    q_prev = np.array([0.3, 0.8])
    qp = QP()
    q = qp.variable("q", 2)
    qp.minimize(sqnorm(q - q_prev))
    qp.subject_to(apply(phi, q) == y, name="reach")
    sol = qp.solve(solver, initial={"q": q_prev})  # x = 0 is a singular (stretched) posture
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(np.asarray(phi(sol[q])).ravel(), y, atol=10 * EXACT.atol)
    assert sol.dual("reach").shape == (2,)


def test_linearized_problem_matches_eq_82(rng):
    """The linearised QP (81) has the closed form q_prev + J^# (y - phi(q_prev)) (82, h = 0, W = I)."""
    phi = _arm()
    q_prev = np.array([0.3, 0.8, ])
    y = np.array([1.2, 0.7])
    qp = QP()
    q = qp.variable("q", 2)
    qp.minimize(sqnorm(q - q_prev))
    qp.subject_to(apply(phi, q) == y)
    lin = qp.linearize(at={"q": q_prev})
    sol = lin.solve("clarabel")
    z = ca.SX.sym("z", 2)
    Jf = ca.Function("J", [z], [ca.jacobian(phi(z), z)])
    J = np.asarray(Jf(q_prev))
    e = y - np.asarray(phi(q_prev)).ravel()
    ref = q_prev + J.T @ np.linalg.solve(J @ J.T, e)
    np.testing.assert_allclose(sol[q], ref, atol=100 * EXACT.atol)


def test_nonlinear_sqnorm_objective():
    phi = _arm()
    qp = QP()
    q = qp.variable("q", 2, lb=-np.pi, ub=np.pi)
    qp.minimize(sqnorm(apply(phi, q) - np.array([0.0, 1.5]), 100.0) + sqnorm(q, 1e-3))
    sol = qp.solve("casadi:ipopt")
    assert sol.status == Status.OPTIMAL
    assert np.linalg.norm(np.asarray(phi(sol[q])).ravel() - [0.0, 1.5]) < 1e-3
    assert sol.objective == pytest.approx(sol.value(qp.objective), rel=10 * EXACT.rtol)


@pytest.mark.parametrize("side", ["left", "right"])
def test_a_parameter_in_a_nonlinear_term_follows_updates(side):
    """The target enters sin(z) - t; after qp.update(t=...) the NLP has the new target (it was frozen)."""
    s = ca.SX.sym("s", 2)
    f = ca.Function("f", [s], [ca.sin(s)])
    qp = QP()
    z = qp.variable("z", 2)
    t = qp.parameter("t", 2, np.zeros(2))
    qp.minimize(sqnorm(apply(f, z) - t if side == "left" else t - apply(f, z)) + 1e-6 * sqnorm(z))
    np.testing.assert_allclose(qp.solve("casadi:ipopt")[z], 0.0, atol=1e-9)
    qp.update(t=[0.1, 0.2])
    sol = qp.solve("casadi:ipopt")
    assert sol.is_optimal, sol.message
    # the stationary point of (sin z - t)^2 + 1e-6 z^2 near arcsin(t), by a scalar Newton solve per entry
    ref = np.arcsin([0.1, 0.2])
    for _ in range(50):
        g = 2 * (np.sin(ref) - [0.1, 0.2]) * np.cos(ref) + 2e-6 * ref
        h = 2 * np.cos(ref) ** 2 - 2 * (np.sin(ref) - [0.1, 0.2]) * np.sin(ref) + 2e-6
        ref = ref - g / h
    np.testing.assert_allclose(sol[z], ref, atol=1e-7)

"""Default solver settings (solvers/registry.py) on the case that exposed them: the Panda IK QP of bench_ik.py.

Ground truths: for the limited QP, the exact solution by numpy (a dense solve of the free block given an
active set, then checked: inside the box and every active bound's multiplier of the right sign, which makes
it the unique optimum of the strictly convex QP); for the unconstrained QP, numpy.linalg.solve of the normal
equations (89).
"""

from __future__ import annotations

import numpy as np
import pytest

import qpcontrol as qc
from qpcontrol import available_solvers, get_solver

ALL = [s.name for s in available_solvers()]
CS = [1e-4 * np.eye(3), 1e-3 * np.eye(3), np.eye(7)]  # bench_ik.py's task covariances
W = 1e-3 * np.eye(7)


def bench_configurations(steps):
    """(J_position, J_orientation, task velocities, q, limits) along bench_ik.py's closed loop (limited QP, DAQP)."""
    from tests.panda_bench_case import DT as dt
    from tests.panda_bench_case import PandaBenchCase

    case = PandaBenchCase()
    lim = case.limits
    q, qp, out = case.q0.copy(), None, []
    for _ in range(steps):
        J, ys = case.tasks(q)
        out.append((J[:3].copy(), J[3:].copy(), ys, q.copy(), lim))
        if qp is None:
            qp = qc.build_multitask_ik_qp([J[:3], J[3:], np.eye(7)], ys, CS, W, limits=lim, q=q)
        else:
            qp.update(J0=J[:3], J1=J[3:], ydot0=ys[0], ydot1=ys[1], ydot2=ys[2], q=q)
        q = q + dt * qp.solve("daqp", raise_on_failure=True)[qp.variables["dq"]]
    return out


def normal_equations(Jp, Jo, ys):
    A, g = W.copy(), np.zeros(7)
    for J, y, C in zip((Jp, Jo, np.eye(7)), ys, CS):
        Ci = np.linalg.inv(C)
        A += J.T @ Ci @ J
        g += J.T @ Ci @ y
    return A, g


def exact_box_solution(A, g, lo, hi, guess):
    """argmin 1/2 x'Ax - g'x over lo <= x <= hi, from the active set of ``guess``; asserted to be optimal.

    Where ``guess`` comes from does not matter: the point is checked (feasible, multipliers of the right sign).
    """
    at_lo, at_hi = np.isclose(guess, lo, rtol=0, atol=1e-7), np.isclose(guess, hi, rtol=0, atol=1e-7)
    act = at_lo | at_hi
    x = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    free = ~act
    x[free] = np.linalg.solve(A[np.ix_(free, free)], g[free] - A[np.ix_(free, act)] @ x[act])
    grad = A @ x - g
    scale = float(np.abs(g).max())
    assert np.all(x >= lo) and np.all(x <= hi)
    assert np.all(grad[at_lo] >= -1e-12 * scale) and np.all(grad[at_hi] <= 1e-12 * scale)  # multipliers' signs
    return x


@pytest.fixture(scope="module")
def configurations():
    return bench_configurations(20)


@pytest.mark.skipif("clarabel" not in ALL, reason="clarabel not installed")
def test_clarabel_defaults_meet_the_high_tier_on_the_limited_panda_qp(configurations):
    """tol_gap_rel = 1e-9 was relative to an objective of ~2.5e4: step 12 came out 1.9e-6 off the exact answer."""
    tol = get_solver("clarabel").tolerance
    Jp, Jo, ys, q, lim = configurations[0]
    qp = qc.build_multitask_ik_qp([Jp, Jo, np.eye(7)], ys, CS, W, limits=lim, q=q)
    guess = qc.build_multitask_ik_qp([Jp, Jo, np.eye(7)], ys, CS, W, limits=lim, q=q)  # an active set to verify
    dq = qp.variables["dq"]
    active = 0
    for Jp, Jo, ys, q, lim in configurations:
        for p in (qp, guess):
            p.update(J0=Jp, J1=Jo, ydot0=ys[0], ydot1=ys[1], ydot2=ys[2], q=q)
        x = qp.solve("clarabel", raise_on_failure=True)[dq]
        lo, hi = lim.box(7, q)
        ref = exact_box_solution(*normal_equations(Jp, Jo, ys), lo, hi, guess.solve("daqp")[guess.variables["dq"]])
        active += int(np.sum(np.isclose(ref, lo) | np.isclose(ref, hi)))
        np.testing.assert_allclose(x, ref, rtol=0, atol=tol.atol * max(1.0, float(np.abs(ref).max())))
    assert active > 0  # the limits bind


@pytest.mark.skipif("casadi:proxqp" not in ALL, reason="casadi:proxqp not installed")
def test_casadi_proxqp_defaults_converge_on_the_unconstrained_panda_qp(configurations):
    """eps_abs = 1e-12 with eps_rel = 0 ran to max_iter on this QP; the point must also be the normal equations' one."""
    tol = get_solver("casadi:proxqp").tolerance
    Jp, Jo, ys, _, _ = configurations[0]
    qp = qc.build_multitask_ik_qp([Jp, Jo, np.eye(7)], ys, CS, W)
    dq = qp.variables["dq"]
    for Jp, Jo, ys, _, _ in configurations[:10]:
        qp.update(J0=Jp, J1=Jo, ydot0=ys[0], ydot1=ys[1], ydot2=ys[2])
        sol = qp.solve("casadi:proxqp")
        assert sol.is_optimal, sol.message
        ref = np.linalg.solve(*normal_equations(Jp, Jo, ys))
        np.testing.assert_allclose(sol[dq], ref, rtol=0, atol=tol.atol * max(1.0, float(np.abs(ref).max())))

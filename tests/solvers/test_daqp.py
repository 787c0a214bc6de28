"""The DAQP adapter (called directly): infinite sides, semidefinite least squares, inputs untouched."""

from __future__ import annotations

import numpy as np
import pytest

import qpcontrol as qc
from qpcontrol.solvers.daqp_ import daqp_form

daqp = pytest.importorskip("daqp")
TOL = qc.solver_tolerance("daqp")


def test_infinite_sides_equal_daqps_own_infinity(rng):
    """The adapter passes ``inf`` sides unclipped; DAQP documents |b| >= 1e30 as no side: the same answers."""
    for _ in range(100):
        n, m = 5, 3
        M = rng.standard_normal((n, n))
        H, f, A = M @ M.T + 0.1 * np.eye(n), 3 * rng.standard_normal(n), rng.standard_normal((m, n))
        bu, bl = rng.random(n + m), -rng.random(n + m)
        bu[rng.random(n + m) < 0.4], bl[rng.random(n + m) < 0.4] = np.inf, -np.inf
        sense = np.zeros(n + m, dtype=np.int32)
        x1, _, e1, i1 = daqp.solve(H, f, A, bu.copy(), bl.copy(), sense.copy())
        x2, _, e2, i2 = daqp.solve(H, f, A, np.minimum(bu, 1e30), np.maximum(bl, -1e30), sense.copy())
        assert e1 == e2
        np.testing.assert_array_equal(x1, x2)
        np.testing.assert_array_equal(i1["lam"], i2["lam"])


def test_the_adapter_leaves_the_program_and_daqps_inputs_as_they_were(rng):
    """The session's dense form is refilled, never the program's arrays (read-only), and DAQP writes none."""
    qp = qc.QP()
    x = qp.variable("x", 4, lb=-np.ones(4), ub=np.ones(4))
    t = qp.parameter("t", 4, 3 * rng.standard_normal(4))
    qp.minimize(qc.sqnorm(x - t))
    qp.subject_to(x[:2].sum() == 0.5, name="row")
    for _ in range(4):
        qp.update(t=3 * rng.standard_normal(4))
        prog = qp.compile()
        before = [np.array(a) for a in (prog.q, prog.l, prog.u, prog.lb, prog.ub)]
        sol = qp.solve("daqp")
        assert sol.is_optimal
        for a, b in zip((prog.q, prog.l, prog.u, prog.lb, prog.ub), before):
            np.testing.assert_array_equal(a, b)
        form = sol.session["form"]
        inputs = daqp_form(prog, form)  # what the adapter hands DAQP
        copies = [np.array(a) for a in inputs]
        daqp.solve(*inputs)
        for a, b in zip(inputs, copies):
            np.testing.assert_array_equal(a, b)


def test_semidefinite_box_least_squares_is_solved_exactly(rng):
    """A rank-3 least squares on 7 variables with active bounds (the hierarchical IK's first level): DAQP's
    proximal iterations must run to the exact answer, the one of the normal equations on the free set."""
    for _ in range(20):
        J = rng.standard_normal((3, 7))
        y = 3 * rng.standard_normal(3)
        lo, hi = -0.3 * np.ones(7), 0.3 * np.ones(7)
        qp = qc.QP()
        x = qp.variable("dq", 7, lb=lo, ub=hi)
        qp.minimize(qc.sqnorm(J @ x - y))
        sol = qp.solve("daqp")
        assert sol.is_optimal
        dq = sol[x]
        # independent check: on the bounds DAQP reports active, the free part solves the reduced normal equations
        # in the least-squares sense (projected gradient zero on the free set, right signs on the active ones)
        g = 2 * J.T @ (J @ dq - y)
        at_hi, at_lo = np.isclose(dq, hi, atol=1e-12), np.isclose(dq, lo, atol=1e-12)
        free = ~(at_hi | at_lo)
        assert np.all(np.abs(g[free]) <= TOL.atol * max(1.0, np.abs(g).max()))
        assert np.all(g[at_hi] <= TOL.atol) and np.all(g[at_lo] >= -TOL.atol)


#: the Panda flange-position level of the hierarchical IK at step 36 of the bench's loop (tests/laws/ik/
#: test_hierarchical.py), where DAQP's automatic proximal stopping test stopped at a task error of 2.9e-6
PANDA_J = np.array([
    [0.0984385754835124, 0.3408043225684051, 0.05144732173855841, -0.04057864250678504, 0.003887482854584044,
     0.060263393169517676, 0.0],
    [0.45025447856355727, 0.08864501909088372, 0.5523943087049752, -0.0699910896805156, 0.05980011780840602,
     0.023855470487828052, 0.0],
    [0.0, -0.4109753620614744, 0.08863563088417392, 0.5023153282266295, -0.013564152522635932,
     0.12244280285709117, 0.0]])
PANDA_Y = np.array([0.13272176058767737, -0.031228490329753555, 0.10275738406342105])
PANDA_BOX = np.array([1.0875, 1.0875, 1.0875, 1.0875, 1.305, 1.305, 1.305])


def test_the_measured_semidefinite_level_reaches_a_zero_task_error():
    """y is in the range of J inside the box, so the optimum has zero task error (lstsq says the
    minimum-norm solution is inside the box); DAQP's answer must reach it."""
    dq_min_norm = np.linalg.lstsq(PANDA_J, PANDA_Y, rcond=None)[0]
    assert np.all(np.abs(dq_min_norm) < PANDA_BOX)  # a point with zero error is feasible
    qp = qc.QP()
    x = qp.variable("dq", 7, lb=-PANDA_BOX, ub=PANDA_BOX)
    qp.minimize(qc.sqnorm(PANDA_J @ x - PANDA_Y))
    sol = qp.solve("daqp")
    assert sol.is_optimal
    assert np.linalg.norm(PANDA_J @ sol[x] - PANDA_Y) <= TOL.atol * np.abs(PANDA_Y).max()


def test_daqp_does_not_offer_warm_starts():
    assert not qc.get_solver("daqp").can("warm_start")

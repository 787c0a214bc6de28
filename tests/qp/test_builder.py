"""Building, compiling and solving: the standard form, constraints, duals, layout, parameters."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings, strategies as st

from qpcontrol import QP, get_solver, between, quad, sqnorm
from qpcontrol.qp import stagewise_layout
from qpcontrol.tolerances import EXACT, HIGH, MID, ROUNDOFF

from qpcontrol.testing import random_spd


def test_objective_value_includes_constants(rng):
    qp = QP()
    x = qp.variable("x", 3)
    W = random_spd(rng, 3)
    y = rng.standard_normal(3)
    qp.minimize(sqnorm(x - y, W) + 2.0 * np.ones(3) @ x + 7.25)
    sol = qp.solve("clarabel")
    xs = sol[x]
    ref = (xs - y) @ W @ (xs - y) + 2 * xs.sum() + 7.25
    assert sol.objective == pytest.approx(ref, rel=EXACT.rtol, abs=EXACT.atol)
    assert sol.value(qp.objective) == pytest.approx(ref, rel=EXACT.rtol, abs=EXACT.atol)
    # closed form of the unconstrained minimiser: W (x - y) + 1 = 0
    np.testing.assert_allclose(xs, y - np.linalg.solve(W, np.ones(3)), rtol=HIGH.rtol, atol=HIGH.atol)


def test_chained_double_sided_constraint_is_one_row_pair(rng):
    qp = QP()
    dq = qp.variable("dq", 4)
    A = rng.standard_normal((2, 4))
    qp.minimize(sqnorm(dq - 3.0))
    (c,) = qp.subject_to(between(-1.0, A @ dq, 1.0), name="box")
    prog = qp.compile()
    assert prog.m == 2 and np.all(prog.l == -1) and np.all(prog.u == 1)
    (b,) = qp.subject_to(between(-0.5, dq, 0.5), name="bounds")
    prog = qp.compile()
    assert prog.m == 2  # the selection became variable bounds
    np.testing.assert_array_equal(prog.lb, -0.5)
    np.testing.assert_array_equal(prog.ub, 0.5)
    sol = qp.solve("piqp")
    assert sol.dual("bounds").shape == (4,)


def test_duals_sign_and_sensitivity():
    # min (x-2)^2 s.t. x <= hi (hi = 1): multiplier 2 (upper side active, positive) = -d obj / d hi
    qp = QP()
    x = qp.variable("x", 1)
    hi = qp.parameter("hi", 1, [1.0])
    qp.minimize(sqnorm(x - 2.0))
    qp.subject_to(np.ones((1, 1)) @ x <= hi, name="cap")
    qp.subject_to(x >= -5.0, name="floor")
    delta = 1e-4
    for s in ("osqp", "clarabel", "casadi:qpoases", "casadi:ipopt"):
        tol = get_solver(s).tolerance
        qp.update(hi=[1.0])
        sol = qp.solve(s)
        np.testing.assert_allclose(sol.dual("cap"), [2.0], rtol=tol.rtol, atol=tol.atol)
        np.testing.assert_allclose(sol.dual("floor"), [0.0], atol=tol.atol)
        qp.update(hi=[1.0 + delta])
        moved = qp.solve(s)
        # sensitivity: the objective falls at the rate of the multiplier (exactly 2 delta - delta^2 here)
        slope = (sol.objective - moved.objective) / delta
        assert slope == pytest.approx(sol.dual("cap")[0], abs=delta + tol.atol / delta)


def test_equality_duals_match_kkt(rng):
    qp = QP()
    x = qp.variable("x", 5)
    A = rng.standard_normal((2, 5))
    b = rng.standard_normal(2)
    qp.minimize(sqnorm(x))
    qp.subject_to(A @ x == b, name="eq")
    lam = np.linalg.solve(A @ A.T, b)  # x = A' mu with mu = (AA')^-1 b; stationarity 2x + A' y = 0
    for s in ("kkt", "osqp", "clarabel", "quadprog", "casadi:qrqp"):
        sol = qp.solve(s)
        np.testing.assert_allclose(sol[x], A.T @ lam, rtol=HIGH.rtol, atol=100 * EXACT.atol)
        np.testing.assert_allclose(sol.dual("eq"), -2 * lam, rtol=10 * HIGH.rtol, atol=HIGH.atol)


def test_stagewise_layout_orders_columns(rng):
    qp = QP()
    x = qp.variable("x", (4, 2))
    u = qp.variable("u", (3, 1))
    qp.minimize(sqnorm(x) + sqnorm(u))
    qp.set_layout(stagewise_layout(x, u))
    prog = qp.compile()
    assert prog.variables["x"][1].tolist() == [3, 4]
    assert prog.variables["u"][:, 0].tolist() == [2, 5, 8]


def test_parameters_update_in_place_and_warm_start(rng):
    qp = QP()
    x = qp.variable("x", 3)
    y = qp.parameter("y", 3, np.zeros(3))
    J = qp.parameter("J", (2, 3), rng.standard_normal((2, 3)))
    qp.minimize(sqnorm(x - y) + sqnorm(J @ x, 10.0))
    qp.subject_to(x <= 0.7, name="cap")
    for trial in range(3):
        target = rng.standard_normal(3)
        Jv = rng.standard_normal((2, 3))
        qp.update(y=target, J=Jv)
        warm = qp.solve("osqp")
        cold = QP()
        xc = cold.variable("x", 3)
        cold.minimize(sqnorm(xc - target) + sqnorm(Jv @ xc, 10.0))
        cold.subject_to(xc <= 0.7)
        np.testing.assert_allclose(warm[x], cold.solve("clarabel")[xc], atol=get_solver("osqp").tolerance.atol)
    # a warm re-solve of the unchanged problem starts at the optimum: OSQP keeps its factorisation and stops at
    # its first termination check (every 25 iterations by default), where a cold solve needs more
    again = qp.solve("osqp")
    cold_again = qp.solve("osqp", warm_start=False)
    assert again.session["solver"] is warm.session["solver"]
    assert again.iterations < cold_again.iterations
    np.testing.assert_allclose(again[x], cold_again[x], atol=get_solver("osqp").tolerance.atol)


def test_repeat_solve_is_deterministic(rng):
    qp = QP()
    x = qp.variable("x", 4)
    qp.minimize(sqnorm(x - rng.standard_normal(4), random_spd(rng, 4)))
    qp.subject_to(x >= 0)
    a, b = qp.solve("daqp"), qp.solve("daqp")
    np.testing.assert_allclose(a[x], b[x], atol=100 * ROUNDOFF.atol)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(n=st.integers(1, 6), m=st.integers(0, 4), seed=st.integers(0, 10_000))
def test_compile_matches_direct_construction(n, m, seed):
    """Random problems built with the DSL compile to the P, q, A, l, u written by hand."""
    r = np.random.default_rng(seed)
    W = random_spd(r, n)
    M = r.standard_normal((m, n))
    c = r.standard_normal(n)
    d = r.standard_normal(n)
    lo, hi = -r.random(m) - 0.1, r.random(m) + 0.1
    qp = QP()
    x = qp.variable("x", n)
    qp.minimize(sqnorm(x - d, W) + c @ x + 3.0)
    if m:
        qp.subject_to(between(lo, M @ x, hi))
    prog = qp.compile()
    np.testing.assert_allclose(prog.P.toarray(), 2 * W, atol=100 * ROUNDOFF.atol)
    np.testing.assert_allclose(prog.q, -2 * W @ d + c, atol=100 * ROUNDOFF.atol)
    assert prog.r == pytest.approx(d @ W @ d + 3.0, rel=100 * ROUNDOFF.rtol)
    if m:
        np.testing.assert_allclose(prog.C.toarray(), M, atol=ROUNDOFF.atol)
        np.testing.assert_allclose(prog.l, lo)
        np.testing.assert_allclose(prog.u, hi)


@settings(max_examples=15, deadline=None, derandomize=True)
@given(n=st.integers(2, 6), m=st.integers(1, 4), seed=st.integers(0, 10_000))
def test_same_optimum_as_cvxpy(n, m, seed):
    cp = pytest.importorskip("cvxpy")
    r = np.random.default_rng(seed)
    W = random_spd(r, n)
    d = r.standard_normal(n)
    G = r.standard_normal((m, n))
    h = r.random(m)
    qp = QP()
    x = qp.variable("x", n)
    qp.minimize(quad(x - d, W))
    qp.subject_to(G @ x <= h)
    ours = qp.solve("clarabel")
    xc = cp.Variable(n)
    prob = cp.Problem(cp.Minimize(cp.quad_form(xc - d, W)), [G @ xc <= h])
    prob.solve(solver="CLARABEL")
    assert ours.objective == pytest.approx(prob.value, rel=10 * HIGH.rtol, abs=HIGH.atol)
    np.testing.assert_allclose(ours[x], xc.value, atol=MID.atol)


def test_sparse_and_dense_weights_agree(rng):
    res = []
    W = random_spd(rng, 5)
    d = rng.standard_normal(5)
    for w in (W, sp.csr_matrix(W)):
        qp = QP()
        x = qp.variable("x", 5)
        qp.minimize(sqnorm(x - d, w))
        qp.subject_to(x <= 0.1)
        res.append(qp.solve("piqp")[x])
    np.testing.assert_allclose(res[0], res[1], atol=100 * EXACT.atol)

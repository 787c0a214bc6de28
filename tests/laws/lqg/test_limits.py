"""Constrained LQ (LQLimits + build_lq_qp(limits=)) on every solver against independent ground truths.

Ground truths: the Riccati recursion (inactive limits); an exact dense KKT solve of the equality
QP given by the active set, whose multiplier signs and slack prove it optimal (active limits);
cvxpy and qpmpc on the same problems; direct evaluation of the constraints.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from qpcontrol import (
    QP, DimensionError, InputError, LQLimits, LQProblem, Status, available_solvers, between, build_lq_qp, get_solver,
    riccati, rollout, sqnorm,
)
from qpcontrol.tolerances import EXACT, HIGH

from ...conftest import QP_SOLVERS
from .problems import random_problem

INFEASIBILITY = [s.name for s in available_solvers("infeasibility_detection")]
#: proxqp reaches infeasibility only through its iteration limit (100000 by default: 11 s here); the
#: LP check then names the status
CAP_ITERATIONS = {"proxqp": {"max_iter": 1000}, "casadi:proxqp": {"proxqp": {"max_iter": 1000}}}


# ----------------------------------------------------------------------------- ground truth helpers
def exact_kkt(prog, x_ref, margin):
    """The exact optimum of ``prog`` with the active set read off ``x_ref`` (any solver's point).

    Rows and bounds within ``margin`` of a side are taken active and imposed as equalities; the
    equality QP is solved by one dense numpy KKT solve.  Returns ``(x, y, z, active)`` with the
    multipliers in the program's convention (``P x + q + C'y + z = 0``, positive at an upper side).
    The caller checks the certificate (:func:`certify`): the point is optimal iff it is feasible
    and every multiplier has the sign of its side.
    """
    P, C = prog.P.toarray(), prog.C.toarray()
    l, u, lb, ub = prog.l, prog.u, prog.lb, prog.ub
    Cx = C @ x_ref
    eq = l == u
    row_hi = ~eq & (np.abs(Cx - u) <= margin)
    row_lo = ~eq & (np.abs(Cx - l) <= margin)
    fixed = fixed_columns(prog)  # a bound on an entry an equality row fixes is implied, never imposed
    b_hi = ~fixed & (np.abs(x_ref - ub) <= margin)
    b_lo = ~fixed & (np.abs(x_ref - lb) <= margin)
    rows = np.flatnonzero(eq | row_hi | row_lo)
    rhs_rows = np.where(row_lo, l, u)[rows]
    cols = np.flatnonzero(b_hi | b_lo)
    rhs_cols = np.where(b_lo, lb, ub)[cols]
    n = prog.n
    G = np.vstack([C[rows], np.eye(n)[cols]])
    g = np.concatenate([rhs_rows, rhs_cols])
    K = np.block([[P, G.T], [G, np.zeros((G.shape[0], G.shape[0]))]])
    sol = np.linalg.solve(K, np.concatenate([-prog.q, g]))
    x, lam = sol[:n], sol[n:]
    y = np.zeros(prog.m)
    y[rows] = lam[:rows.size]
    z = np.zeros(n)
    z[cols] = lam[rows.size:]
    active = {"row_hi": row_hi, "row_lo": row_lo, "b_hi": b_hi, "b_lo": b_lo}
    return x, y, z, active


def fixed_columns(prog):
    """Columns set by an equality row with a single entry (``x_0 = x̂_0``): their bounds are implied."""
    C = prog.C.tocsr()
    single = (np.diff(C.indptr) == 1) & (prog.l == prog.u)
    out = np.zeros(prog.n, bool)
    out[C.indices[C.indptr[:-1][single]]] = True
    return out


def certify(prog, x, y, z, active):
    """Smallest slack of the inactive sides and smallest multiplier magnitude (with sign) of the active ones."""
    Cx = prog.C.toarray() @ x
    eq = prog.l == prog.u
    resid = np.abs(prog.P.toarray() @ x + prog.q + prog.C.toarray().T @ y + z).max()
    inactive_rows = ~eq & ~active["row_hi"] & ~active["row_lo"]
    fixed = fixed_columns(prog)
    assert np.all(x[fixed] <= prog.ub[fixed] + EXACT.atol) and np.all(x[fixed] >= prog.lb[fixed] - EXACT.atol)
    slack = np.concatenate([(prog.u - Cx)[inactive_rows & np.isfinite(prog.u)],
                            (Cx - prog.l)[inactive_rows & np.isfinite(prog.l)],
                            (prog.ub - x)[~fixed & ~active["b_hi"] & np.isfinite(prog.ub)],
                            (x - prog.lb)[~fixed & ~active["b_lo"] & np.isfinite(prog.lb)]])
    signed = np.concatenate([y[active["row_hi"]], -y[active["row_lo"]], z[active["b_hi"]], -z[active["b_lo"]]])
    return resid, float(slack.min(initial=np.inf)), float(signed.min(initial=np.inf)), int(signed.size)


def active_set(prog, x, tol):
    """Which rows and bounds are at a side, from a point alone."""
    Cx = prog.C @ x
    eq = prog.l == prog.u
    return (tuple(np.flatnonzero(~eq & (np.abs(Cx - prog.u) <= tol))),
            tuple(np.flatnonzero(~eq & (np.abs(Cx - prog.l) <= tol))),
            tuple(np.flatnonzero(np.abs(x - prog.ub) <= tol)), tuple(np.flatnonzero(np.abs(x - prog.lb) <= tol)))


def pd_problem(rng, n=4, m=2, T=8):
    """A random time-varying problem with every R_t PD (every solver accepts it)."""
    return random_problem(rng, n=n, m=m, T=T, singular_R=False)


def active_limits(p, traj):
    """Limits that bind the unconstrained trajectory: input box, one state box, one polytope row, a terminal box."""
    umax = np.abs(traj.u).max(axis=0)
    E = np.zeros((1, p.n))
    E[0, 0] = 1.0
    F = np.zeros((1, p.m))
    F[0, 0] = 0.5
    return LQLimits(u_min=-0.6 * umax, u_max=0.6 * umax, x_max=np.r_[np.inf, 0.8 * traj.x[:, 1].max(),
                                                                    np.full(p.n - 2, np.inf)],
                    E=E, F=F, f=[0.7 * (traj.x[:-1, 0] + 0.5 * traj.u[:, 0]).max()],
                    terminal_min=np.r_[traj.x[-1, 0] + 0.3, np.full(p.n - 1, -np.inf)])


@pytest.fixture
def active_case(rng):
    """A problem whose limits bind, with the exact optimum and its certificate (checked here once)."""
    p = pd_problem(rng)
    x0 = rng.standard_normal(p.n)
    traj = rollout(p, x0, riccati(p))
    lim = active_limits(p, traj)
    qp = build_lq_qp(p, x0, limits=lim)
    prog = qp.compile()
    ref = qp.solve("daqp")  # an active-set solver suggests the active set; the KKT solve decides
    assert ref.is_optimal, ref.message
    x, y, z, act = exact_kkt(prog, ref.x, 1e-9 * (1 + np.abs(ref.x).max()))
    resid, slack, signed, n_active = certify(prog, x, y, z, act)
    # the certificate: stationary, strictly feasible off the active set, multipliers of the right sign
    assert resid <= EXACT.atol and slack > 1e-4 and signed > 1e-4 and n_active >= 4, (resid, slack, signed, n_active)
    return p, x0, lim, qp, prog, (x, y, z, act)


# ----------------------------------------------------------------------------- inactive limits = Riccati
def _inactive(p, traj):
    big = 2 * np.abs(traj.x).max() + 1
    ubig = 2 * np.abs(traj.u).max() + 1
    return LQLimits(u_min=-ubig, u_max=ubig, x_min=-big, x_max=big, E=np.ones((1, p.n)), F=np.ones((1, p.m)),
                    f=[p.n * big + p.m * ubig], terminal_min=-big, terminal_max=big)


@pytest.mark.parametrize("layout", ["stagewise", "blocked"])
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_inactive_limits_give_the_riccati_trajectory(rng, solver, layout):
    p = pd_problem(rng)
    x0 = rng.standard_normal(p.n)
    res = riccati(p)
    traj = rollout(p, x0, res)
    qp = build_lq_qp(p, x0, layout, limits=_inactive(p, traj))
    sol = qp.solve(solver)
    tol = get_solver(solver).tolerance
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[qp.variables["u"]], traj.u, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(sol[qp.variables["x"]], traj.x, rtol=tol.rtol, atol=tol.atol * 10)
    assert sol.objective == pytest.approx(res.value(0, x0), rel=tol.rtol, abs=tol.atol * 10)
    # no limit is active: every multiplier of a limit is zero (to the solver's tier, scaled by the duals' size)
    scale = 1 + np.abs(sol.y).max()
    for name in ("u_min", "u_max", "x_min", "x_max", "terminal_min", "terminal_max"):
        assert np.abs(sol.dual(name)).max() <= tol.atol * 10 * scale, name


def test_inactive_limits_to_round_off_with_an_exact_solver(rng):
    """An interior-point/active-set answer polished by the active-set KKT solve equals Riccati to round-off."""
    p = pd_problem(rng)
    x0 = rng.standard_normal(p.n)
    traj = rollout(p, x0, riccati(p))
    qp = build_lq_qp(p, x0, limits=_inactive(p, traj))
    prog = qp.compile()
    sol = qp.solve("daqp")
    x, y, z, act = exact_kkt(prog, sol.x, 1e-9)
    assert not any(a.any() for a in act.values())
    np.testing.assert_allclose(x[prog.variables["u"]], traj.u, rtol=EXACT.rtol, atol=EXACT.atol)


# ----------------------------------------------------------------------------- active limits
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_active_limits_every_solver_finds_the_certified_optimum(active_case, solver):
    p, x0, lim, qp, prog, (x, y, z, act) = active_case
    sol = qp.solve(solver)
    tol = get_solver(solver).tolerance
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol.x, x, rtol=tol.rtol, atol=tol.atol * 10)
    scale = 1 + np.abs(y).max()
    np.testing.assert_allclose(sol.y, y, rtol=tol.rtol, atol=tol.atol * 10 * scale)
    np.testing.assert_allclose(sol.z, z, rtol=tol.rtol, atol=tol.atol * 10 * scale)
    # the same active set as the exact optimum, read from the solver's point alone
    want = (tuple(np.flatnonzero(act["row_hi"])), tuple(np.flatnonzero(act["row_lo"])),
            tuple(np.flatnonzero(act["b_hi"])), tuple(np.flatnonzero(act["b_lo"])))
    assert active_set(prog, sol.x, 1e3 * tol.atol) == want
    # our own residuals and gap, recomputed here from the program, certify the point
    Px = prog.P @ sol.x
    assert np.abs(Px + prog.q + prog.C.T @ sol.y + sol.z).max() <= tol.atol * 10 * scale
    Cx = prog.C @ sol.x
    assert max(np.max(Cx - prog.u), np.max(prog.l - Cx), np.max(sol.x - prog.ub), np.max(prog.lb - sol.x)) \
        <= tol.atol * 10
    fin_u, fin_l = np.isfinite(prog.u), np.isfinite(prog.l)
    fin_ub, fin_lb = np.isfinite(prog.ub), np.isfinite(prog.lb)
    dual_obj = (prog.u[fin_u] @ np.maximum(sol.y, 0)[fin_u] - prog.l[fin_l] @ np.maximum(-sol.y, 0)[fin_l]
                + prog.ub[fin_ub] @ np.maximum(sol.z, 0)[fin_ub] - prog.lb[fin_lb] @ np.maximum(-sol.z, 0)[fin_lb])
    gap = abs(sol.x @ Px + prog.q @ sol.x + dual_obj)
    assert gap <= tol.atol * 100 * (1 + abs(sol.objective)), gap


def test_active_limits_bind_the_right_constraints(active_case):
    """The certified optimum saturates inputs, meets the state box and polytope, and leaves Riccati."""
    p, x0, lim, qp, prog, (x, y, z, act) = active_case
    u = x[prog.variables["u"]]
    xs = x[prog.variables["x"]]
    traj = rollout(p, x0, riccati(p))
    assert np.isclose(np.abs(u), np.asarray(lim.u_max)).any()  # input saturation
    assert np.all(u <= lim.u_max + EXACT.atol) and np.all(u >= lim.u_min - EXACT.atol)
    assert np.all(xs <= lim.x_max + EXACT.atol)
    assert np.all(xs[:-1] @ lim.E.T + u @ lim.F.T <= lim.f + EXACT.atol)
    assert xs[-1, 0] >= lim.terminal_min[0] - EXACT.atol
    assert np.abs(u - traj.u).max() > 1e-2


def test_cvxpy_gives_the_same_constrained_optimum(active_case):
    cp = pytest.importorskip("cvxpy")
    p, x0, lim, qp, prog, (x, y, z, act) = active_case
    T, n, m = p.T, p.n, p.m
    X, U = cp.Variable((T + 1, n)), cp.Variable((T, m))
    cost = sum(cp.quad_form(X[t], p.R[t]) - 2 * p.r[t] @ X[t] for t in range(T + 1))
    cost += sum(cp.quad_form(U[t], p.H[t]) for t in range(T))
    cons = [X[0] == x0]
    cons += [X[t + 1] == p.A[t] @ X[t] + p.a[t] + p.B[t] @ U[t] for t in range(T)]
    cons += [U <= np.broadcast_to(lim.u_max, (T, m)), U >= np.broadcast_to(lim.u_min, (T, m))]
    cons += [X[:, 1] <= lim.x_max[1], X[:-1] @ lim.E.T + U @ lim.F.T <= lim.f, X[T, 0] >= lim.terminal_min[0]]
    cp.Problem(cp.Minimize(cost), cons).solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                                              tol_feas=1e-12)
    np.testing.assert_allclose(U.value, x[prog.variables["u"]], rtol=HIGH.rtol, atol=HIGH.atol)
    np.testing.assert_allclose(X.value, x[prog.variables["x"]], rtol=HIGH.rtol, atol=HIGH.atol)


def test_time_varying_limits_one_row_per_stage(rng):
    """Per-stage input boxes: each stage's own box is met and binds where it is tight."""
    p = pd_problem(rng)
    x0 = rng.standard_normal(p.n)
    traj = rollout(p, x0, riccati(p))
    u_max = np.abs(traj.u) * np.where(np.arange(p.T)[:, None] % 2 == 0, 0.5, 3.0) + 1e-3
    qp = build_lq_qp(p, x0, limits=LQLimits(u_min=-u_max, u_max=u_max))
    prog = qp.compile()
    sol = qp.solve("piqp")
    x, y, z, act = exact_kkt(prog, sol.x, 1e-7)
    resid, slack, signed, _ = certify(prog, x, y, z, act)
    assert resid <= EXACT.atol and slack > 0 and signed > 0
    u = x[prog.variables["u"]]
    assert np.all(np.abs(u) <= u_max + EXACT.atol)
    tight = np.isclose(np.abs(u), u_max, rtol=0, atol=1e-9)
    assert tight[::2].any() and not tight[1::2].all()


# ----------------------------------------------------------------------------- qpmpc, a real client
def test_qpmpc_condensed_qp_gives_the_same_inputs(rng):
    """qpmpc (condensed QP via qpsolvers) on the same problem with scalar weights, at tight tolerances."""
    qpmpc = pytest.importorskip("qpmpc")
    n, m, T = 4, 2, 10
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    x0, goal = rng.standard_normal(n), rng.standard_normal(n)
    xref = rng.standard_normal((T, n))
    w_x, w_T, w_u, u_bound = 1.0, 10.0, 0.1, 0.3
    # ours: R_t = w_x I (t < T), R_T = w_T I; r_t = w_x x_ref_t, r_T = w_T goal; H = w_u I; no drift
    p = LQProblem(A, np.zeros(n), B, [w_x * np.eye(n)] * T + [w_T * np.eye(n)],
                  np.vstack([w_x * xref, w_T * goal]), w_u * np.eye(m), T=T)
    qp = build_lq_qp(p, x0, limits=LQLimits(u_min=-u_bound, u_max=u_bound))
    sol = qp.solve("piqp")
    assert sol.is_optimal
    ours = sol[qp.variables["u"]]
    assert np.isclose(np.abs(ours), u_bound).any()  # the box binds
    # qpmpc: the same costs halved (qpsolvers minimises 1/2 U'PU + q'U), inputs in C_k x_k + D_k u_k <= e_k
    problem = qpmpc.MPCProblem(transition_state_matrix=A, transition_input_matrix=B, ineq_state_matrix=None,
                               ineq_input_matrix=np.vstack([np.eye(m), -np.eye(m)]),
                               ineq_vector=np.full(2 * m, u_bound), nb_timesteps=T, terminal_cost_weight=w_T,
                               stage_state_cost_weight=w_x, stage_input_cost_weight=w_u, initial_state=x0,
                               goal_state=goal, target_states=xref.ravel())
    plan = qpmpc.solve_mpc(problem, solver="clarabel", sparse=True, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    assert plan.inputs is not None
    np.testing.assert_allclose(plan.inputs, ours, rtol=HIGH.rtol, atol=HIGH.atol)
    plan = qpmpc.solve_mpc(problem, solver="daqp")  # active-set: exact at its defaults
    np.testing.assert_allclose(plan.inputs, ours, rtol=HIGH.rtol, atol=HIGH.atol)


# ----------------------------------------------------------------------------- soft state limits
def _hard_and_soft(rng):
    p = pd_problem(rng)
    x0 = rng.standard_normal(p.n)
    traj = rollout(p, x0, riccati(p))
    x_max = np.r_[np.inf, 0.7 * traj.x[1:, 1].max(), np.full(p.n - 2, np.inf)]
    return p, x0, x_max


def test_exact_penalty_soft_limits_equal_the_hard_solution(rng):
    p, x0, x_max = _hard_and_soft(rng)
    hard = build_lq_qp(p, x0, limits=LQLimits(x_max=x_max))
    hs = hard.solve("piqp")
    assert hs.is_optimal
    lam = np.abs(hs.dual("x_max")).max()
    assert lam > 1e-3  # the hard limit binds
    soft = build_lq_qp(p, x0, limits=LQLimits(x_max=x_max, soft_l1=2 * lam + 1))
    ss = soft.solve("piqp")
    assert ss.is_optimal
    tol = get_solver("piqp").tolerance
    np.testing.assert_allclose(ss[soft.variables["u"]], hs[hard.variables["u"]], rtol=tol.rtol, atol=tol.atol * 10)
    assert np.max(ss[soft.variables["slack"]]) <= tol.atol * 10


def test_quadratic_penalty_reports_the_violation_as_slack(rng):
    p, x0, x_max = _hard_and_soft(rng)
    rho = 5.0
    soft = build_lq_qp(p, x0, limits=LQLimits(x_max=x_max, soft_l2=rho))
    # an active-set solver: the slack's bound s >= 0 is weakly active off the limit (zero multiplier),
    # where interior-point slacks stay at sqrt(mu) instead of 0
    sol = soft.solve("daqp")
    assert sol.is_optimal
    xs, s = sol[soft.variables["x"]], sol[soft.variables["slack"]]
    violation = np.maximum(xs[:, 1] - x_max[1], 0.0)  # the slack is indexed by the bounded entries, (t, 1)
    tol = get_solver("daqp").tolerance
    np.testing.assert_allclose(s, violation, rtol=tol.rtol, atol=tol.atol * 10)
    assert violation.max() > 1e-3
    # the optimum of the penalised problem by a dense numpy KKT solve; stationarity in s: 2 rho s = y
    prog = soft.compile()
    x, y, z, act = exact_kkt(prog, sol.x, EXACT.atol)
    resid, slack, signed, _ = certify(prog, x, y, z, act)
    assert resid <= EXACT.atol and slack > 0 and signed >= 0
    np.testing.assert_allclose(sol.x, x, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(2 * rho * x[prog.variables["slack"]], y[prog.constraints["x_max"].index],
                               rtol=EXACT.rtol, atol=EXACT.atol)


def test_soft_limits_make_an_infeasible_start_state_feasible(rng):
    p, x0, x_max = _hard_and_soft(rng)
    x_max = x_max.copy()
    x_max[1] = x0[1] - 0.5  # x_0 itself violates the limit
    hard = build_lq_qp(p, x0, limits=LQLimits(x_max=x_max)).solve("osqp")
    assert hard.status == Status.INFEASIBLE
    qp = build_lq_qp(p, x0, limits=LQLimits(x_max=x_max, soft_l1=10.0, soft_l2=1.0))
    sol = qp.solve("osqp")
    assert sol.is_optimal
    assert sol[qp.variables["slack"]][0] == pytest.approx(0.5, abs=get_solver("osqp").tolerance.atol * 10)


# ----------------------------------------------------------------------------- terminal set
def test_terminal_point_is_reached_and_equals_the_dense_kkt_solution(rng):
    p = pd_problem(rng)
    x0, target = rng.standard_normal(p.n), rng.standard_normal(p.n)
    qp = build_lq_qp(p, x0, limits=LQLimits(terminal=target))
    sol = qp.solve("kkt")  # equality-only: the project's dense KKT backend ...
    prog = qp.compile()
    x, *_ = exact_kkt(prog, sol.x, 0.0)  # ... and numpy's solve of the same KKT system
    np.testing.assert_allclose(sol.x, x, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(sol[qp.variables["x"]][-1], target, atol=EXACT.atol)
    # the terminal target is a parameter: a new target re-solves in place
    target2 = rng.standard_normal(p.n)
    qp.update(terminal=target2)
    np.testing.assert_allclose(qp.solve("kkt")[qp.variables["x"]][-1], target2, atol=EXACT.atol)


@pytest.mark.parametrize("solver", INFEASIBILITY)
def test_unreachable_terminal_set_is_reported_infeasible(rng, solver):
    p = pd_problem(rng, T=4)
    x0 = rng.standard_normal(p.n)
    lim = LQLimits(u_min=-1e-3, u_max=1e-3, terminal_min=np.full(p.n, 50.0))
    sol = build_lq_qp(p, x0, limits=lim).solve(solver, **CAP_ITERATIONS.get(solver, {}))
    assert sol.status == Status.INFEASIBLE, (sol.status, sol.message)
    assert sol.x is None


# ----------------------------------------------------------------------------- HPIPM structure and bounds
def test_stagewise_rows_belong_to_their_stage(active_case):
    """Every row of the stagewise layout touches only its stage's variables, in HPIPM's order."""
    p, x0, lim, qp, prog, _ = active_case
    s = prog.structure
    nx, nu, ng = s["nx"], s["nu"], s["ng"]
    assert sum(nx) + sum(nu) == prog.n and sum(nx[1:]) + sum(ng) == prog.m
    C = prog.C.tocsr()
    col0 = np.concatenate([[0], np.cumsum(np.add(nx, nu))])
    row = 0
    for k in range(s["N"] + 1):
        if k < s["N"]:  # the gap rows: x_k, u_k and x_{k+1}
            for i in range(nx[k + 1]):
                cols = C.indices[C.indptr[row]:C.indptr[row + 1]]
                assert cols.min() >= col0[k] and cols.max() < col0[k + 1] + nx[k + 1]
                row += 1
        for i in range(ng[k]):  # the stage's own rows: x_k, u_k only
            cols = C.indices[C.indptr[row]:C.indptr[row + 1]]
            assert cols.min() >= col0[k] and cols.max() < col0[k + 1]
            row += 1
    # the boxes are variable bounds, not rows
    assert np.isfinite(prog.ub[prog.variables["u"]]).all() and np.isfinite(prog.lb[prog.variables["u"]]).all()


def _scaled(p, lim, s):
    """The same problem in other units: drift, references, limits (and the start state) times ``s``."""
    import dataclasses

    fields = {f: getattr(lim, f) * s for f in ("u_min", "u_max", "x_min", "x_max", "f", "terminal_min", "terminal_max")
              if getattr(lim, f) is not None}
    return LQProblem(p.A, p.a * s, p.B, p.R, p.r * s, p.H), dataclasses.replace(lim, **fields)


@pytest.mark.parametrize("case", ["unit data", "large bounds", "placeholder boxes"])
def test_hpipm_stops_by_its_own_test_at_tight_tolerance(active_case, case):
    """The limits reach HPIPM as bounds, and the program reaches it in units of its own magnitudes with CasADi's
    stand-in for missing sides at 1e3 of them: HPIPM stops by its own test (status 0) at the exact optimum, on
    unit data, on the same problem in units a million times smaller (a pure change of units: the optimum is the
    unit one times 1e6), and with inactive +-1e6 boxes on every state (boxes meaning "no limit" must not set the
    scale).  At CasADi's own stand-in (1e8 of the scale) it runs to its iteration limit on the first two, where
    only our residuals certify the point."""
    if "casadi:hpipm" not in {s.name for s in available_solvers()}:
        pytest.skip("casadi:hpipm is not available")
    p, x0, lim, qp, prog, (x, y, z, act) = active_case
    scale = 1e6 if case == "large bounds" else 1.0
    ps, lims = _scaled(p, lim, scale)
    if case == "placeholder boxes":
        import dataclasses

        x_max = np.where(np.isfinite(lims.x_max), lims.x_max, 1e6)
        lims = dataclasses.replace(lims, x_min=-1e6, x_max=x_max)
    qps = build_lq_qp(ps, x0 * scale, limits=lims)
    sol = qps.solve("casadi:hpipm", warm_start=False)
    assert sol.is_optimal and sol.raw_status == 0 and sol.iterations < 30, (sol.raw_status, sol.iterations)
    np.testing.assert_allclose(sol.x / scale, x, rtol=HIGH.rtol, atol=HIGH.atol)
    if case != "placeholder boxes":
        capped = qps.solve("casadi:hpipm", warm_start=False, inf=1e8)
        assert capped.raw_status == 1 and capped.iterations == 30


def test_hpipm_moves_a_binding_stand_in_bound_out(rng):
    """A free variable whose optimum lies beyond 1e3 times the bound scale (x_1 = 5e4 with |x_0| <= 1): the
    stand-in side would bind, so the adapter solves again with it 1e4 times further out; the answer is the
    closed form, never the clipped point.  A caller's own stand-in that binds is reported, not returned."""
    if "casadi:hpipm" not in {s.name for s in available_solvers()}:
        pytest.skip("casadi:hpipm is not available")
    qp = QP()
    v = qp.variable("v", 2)
    target = np.array([3.0, 5e4])
    qp.minimize(sqnorm(v - target))
    qp.subject_to(between(-1.0, v[0], 1.0))
    sol = qp.solve("casadi:hpipm")
    assert sol.is_optimal, sol.message
    np.testing.assert_allclose(sol[v], [1.0, 5e4], rtol=HIGH.rtol, atol=HIGH.atol * 5e4)
    clipped = qp.solve("casadi:hpipm", warm_start=False, inf=10.0)
    assert not clipped.is_optimal and re.search(r"stand-in bound .* binds the answer", clipped.message)


# ----------------------------------------------------------------------------- bad input
def test_bad_limits_are_rejected_with_named_messages():
    with pytest.raises(InputError, match=r"`limits.u_min\[1\]` = 2 exceeds `limits.u_max\[1\]` = 1"):
        LQLimits(u_min=[0.0, 2.0], u_max=[1.0, 1.0])
    with pytest.raises(InputError, match=r"`limits.u_min` = 1 exceeds `limits.u_max` = 0"):
        LQLimits(u_min=1.0, u_max=0.0)  # scalar sides escaped the order check (issue 18)
    with pytest.raises(InputError, match=r"`limits.terminal_min` = 2 exceeds `limits.terminal_max` = -1"):
        LQLimits(terminal_min=2.0, terminal_max=-1.0)
    with pytest.raises(InputError, match=r"`limits.x_max\[0, 2\]` is NaN"):
        LQLimits(x_max=np.array([[0.0, 1.0, np.nan]]))
    with pytest.raises(InputError, match=r"`limits.u_min` has \+inf"):
        LQLimits(u_min=np.inf)
    with pytest.raises(InputError, match=r"`limits.x_max` has -inf"):
        LQLimits(x_max=[-np.inf, 1.0])
    with pytest.raises(InputError, match=r"`limits.f\[0\]` is infinite"):
        LQLimits(E=np.ones((1, 2)), f=[np.inf])
    with pytest.raises(InputError, match=r"needs `limits.f`"):
        LQLimits(E=np.ones((1, 2)))
    with pytest.raises(InputError, match=r"`limits.f` needs `limits.E`"):
        LQLimits(f=[1.0])
    with pytest.raises(InputError, match=r"not both"):
        LQLimits(terminal=[0.0, 0.0], terminal_max=1.0)
    with pytest.raises(InputError, match=r"soften the state box"):
        LQLimits(u_max=1.0, soft_l1=1.0)
    with pytest.raises(InputError, match=r"`limits.soft_l2` must be >= 0"):
        LQLimits(x_max=1.0, soft_l2=-1.0)
    with pytest.raises(InputError, match=r"`limits.soft_l1` is NaN"):
        LQLimits(x_max=1.0, soft_l1=np.nan)
    with pytest.raises(InputError, match=r"real numeric data"):
        LQLimits(u_max="big")
    with pytest.raises(DimensionError, match=r"`limits.u_max` must have at most 2 dimensions"):
        LQLimits(u_max=np.ones((2, 2, 2)))


def test_limits_of_the_wrong_shape_for_the_problem_are_named(rng):
    p = pd_problem(rng)  # n = 4, m = 2, T = 8
    x0 = rng.standard_normal(p.n)
    cases = [
        (LQLimits(u_max=np.ones(3)), r"`limits.u_max` must be a scalar, a vector of shape \(2,\) or one row per "
                                     r"stage t = 0 .. T-1, shape \(8, 2\); got shape \(3,\)"),
        (LQLimits(x_min=np.zeros((8, 4))), r"`limits.x_min` .* shape \(9, 4\); got shape \(8, 4\)"),
        (LQLimits(E=np.ones((2, 3)), f=[1.0, 1.0]), r"`limits.E` must have shape \(2, 4\) or .* \(8, 2, 4\)"),
        (LQLimits(F=np.ones((1, 2)), f=np.ones((7, 1))), r"`limits.f` must have shape \(k,\) or one row per stage"),
        (LQLimits(terminal=np.zeros(3)), r"`limits.terminal` must have shape \(4,\); got shape \(3,\)"),
    ]
    for lim, msg in cases:
        with pytest.raises(InputError, match=msg):
            build_lq_qp(p, x0, limits=lim)
    with pytest.raises(InputError, match=r"`limits.u_min\[7, 0\]` = 0 exceeds `limits.u_max\[7, 0\]` = -1"):
        LQLimits(u_min=0.0, u_max=np.r_[np.ones((7, 2)), -np.ones((1, 2))])  # per-stage rows, stage 7 empty
    with pytest.raises(InputError, match=r"`limits` must be an LQLimits; got dict"):
        build_lq_qp(p, x0, limits={"u_max": 1.0})


def test_rejected_limits_change_nothing(rng):
    """Inputs are copied: mutating them after construction changes nothing, and a rejected call leaves them as they were."""
    p = pd_problem(rng)
    x0 = rng.standard_normal(p.n)
    u_max = np.full(p.m, 0.2)
    u_max_copy = u_max.copy()
    lim = LQLimits(u_min=-u_max, u_max=u_max)
    u_max[0] = 100.0  # the limits hold their own copy
    assert lim.u_max[0] == 0.2
    with pytest.raises(ValueError):
        lim.u_max[0] = 5.0  # read-only
    bad = np.array([0.3, np.nan])
    with pytest.raises(InputError):
        LQLimits(u_max=bad)
    assert np.isnan(bad[1]) and bad[0] == 0.3
    sol_a = build_lq_qp(p, x0, limits=lim).solve("piqp")
    with pytest.raises(DimensionError):
        build_lq_qp(p, x0, limits=LQLimits(u_max=np.ones(5)))
    sol_b = build_lq_qp(p, x0, limits=lim).solve("piqp")
    np.testing.assert_array_equal(sol_a.x, sol_b.x)
    assert u_max_copy[0] == 0.2 and np.all(np.abs(sol_a.x[sol_a.program.variables["u"]]) <= 0.2 + HIGH.atol)

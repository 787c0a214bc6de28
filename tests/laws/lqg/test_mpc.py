"""Receding-horizon MPC (mpc()) against independent ground truths, step by step.

Ground truths: the Riccati policy of each window problem (inactive limits); a cold, freshly built
window QP whose optimum is certified by an exact dense KKT solve (active limits: every applied input);
the nominal dynamics propagated with numpy; direct evaluation of the limits along the closed loop.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import (
    DimensionError, InfeasibleProblem, InputError, LQLimits, LQProblem, PlanarArm, SolverFailed, SolverNotAvailable,
    Status, available_solvers, build_lq_qp, get_solver, mpc, riccati,
)
from qpcontrol.laws.lqg import dynamic_process
from qpcontrol.tolerances import EXACT

from ...conftest import QP_SOLVERS
from .problems import random_problem
from .test_limits import certify, exact_kkt

#: the module (the package re-exports the function under the same name)
mpc_module = importlib.import_module("qpcontrol.laws.lqg.mpc")


def window(p: LQProblem, k: int, N: int) -> LQProblem:
    """Stages k .. k+N-1 of ``p`` with R_{k+N}, r_{k+N} as terminal cost (the definition in mpc's docstring)."""
    return LQProblem(p.A[k:k + N], p.a[k:k + N], p.B[k:k + N], p.R[k:k + N + 1], p.r[k:k + N + 1], p.H[k:k + N], T=N)


def window_limits(lim: LQLimits, p: LQProblem, k: int, N: int) -> LQLimits:
    s = lim.resolve(p.T, p.n, p.m)
    return LQLimits(u_min=s.u_lo[k:k + N], u_max=s.u_hi[k:k + N], x_min=s.x_lo[k:k + N + 1], x_max=s.x_hi[k:k + N + 1],
                    terminal_min=lim.terminal_min, terminal_max=lim.terminal_max, terminal=lim.terminal)


def propagate(p: LQProblem, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    x = [x0]
    for t, ut in enumerate(u):
        x.append(p.A[t] @ x[-1] + p.a[t] + p.B[t] @ ut)
    return np.array(x)


def exact_window_input(p, lim, k, N, xk):
    """u_k of a cold window QP built from scratch, certified optimal by an exact KKT solve."""
    qp = build_lq_qp(window(p, k, N), xk, limits=window_limits(lim, p, k, N))
    prog = qp.compile()
    sol = qp.solve("daqp")
    assert sol.is_optimal, sol.message
    x, y, z, act = exact_kkt(prog, sol.x, 1e-9 * (1 + np.abs(sol.x).max()))
    resid, slack, signed, _ = certify(prog, x, y, z, act)
    assert resid <= EXACT.atol and slack > 0 and signed > 0, (resid, slack, signed)
    return x[prog.variables["u"]][0], int(act["b_hi"].sum() + act["b_lo"].sum())


# ----------------------------------------------------------------------------- inactive limits = Riccati
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_inactive_limits_apply_the_riccati_policy_of_each_window(rng, solver):
    p = random_problem(rng, n=4, m=2, T=10, singular_R=False)
    x0 = rng.standard_normal(p.n)
    steps, N = 4, 7
    res = mpc(p, x0, steps, LQLimits(u_min=-1e3, u_max=1e3, x_min=-1e3, x_max=1e3), solver=solver, horizon=N)
    tol = get_solver(solver).tolerance
    assert res.ok and res.status == (Status.OPTIMAL,) * steps
    assert set(res.parametric) == {"A", "B", "a", "R", "r", "H"}  # the random problem varies in time
    x = x0
    for k in range(steps):
        want = riccati(window(p, k, N)).policy(0, x)
        np.testing.assert_allclose(res.u[k], want, rtol=tol.rtol, atol=tol.atol * 10)
        x = p.A[k] @ x + p.a[k] + p.B[k] @ want
    np.testing.assert_allclose(res.x, propagate(p, x0, res.u), rtol=EXACT.rtol, atol=EXACT.atol)
    assert res.violation.max() == 0.0 and res.slack.max() == 0.0


def test_time_varying_diagonal_weights_replay_and_give_the_exact_windows(rng, monkeypatch):
    """Diagonal R_t, H_t that vary in time are updated as their diagonals: the window QP replays (no full
    re-assembly per step), and every applied input is that of the cold, KKT-certified window QP."""
    n, m, T = 4, 2, 12
    p = LQProblem(A=[np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)],
                  a=0.1 * rng.standard_normal((T, n)), B=rng.standard_normal((T, n, m)),
                  R=[np.diag(rng.uniform(0.5, 2, n)) for _ in range(T + 1)], r=rng.standard_normal((T + 1, n)),
                  H=[np.diag(rng.uniform(0.5, 2, m)) for _ in range(T)])
    lim = LQLimits(u_min=-0.3, u_max=0.3)
    built = []
    real = mpc_module.lq_qp
    monkeypatch.setattr(mpc_module, "lq_qp", lambda *a, **k: built.append(real(*a, **k)) or built[-1])
    x0 = rng.standard_normal(n)
    steps, N = 5, 8
    res = mpc(p, x0, steps, lim, solver="daqp", horizon=N)
    assert res.ok and {"R", "H"} <= set(res.parametric)
    assert built[0].replays and built[0].parameters["R"].shape == (N + 1, n)
    tol = get_solver("daqp").tolerance
    for k in range(steps):
        want, _ = exact_window_input(p, lim, k, N, res.x[k])
        np.testing.assert_allclose(res.u[k], want, rtol=tol.rtol, atol=tol.atol)


def test_full_horizon_first_step_is_the_riccati_policy_to_round_off(rng):
    """One step over the whole horizon, no limits: the QP's first input is eq. (24) (active-set solver, exact)."""
    p = random_problem(rng, n=4, m=2, T=10, singular_R=False)
    x0 = rng.standard_normal(p.n)
    res = mpc(p, x0, 1, solver="daqp")
    np.testing.assert_allclose(res.u[0], riccati(p).policy(0, x0), rtol=EXACT.rtol, atol=EXACT.atol)
    assert res.horizon == p.T and res.parametric == ()


# ----------------------------------------------------------------------------- closed loops with active limits
def mass_chain(T: int, masses: int = 3, dt: float = 0.1) -> LQProblem:
    """Masses on unit springs (time-invariant), forces on the first and last, exact zero-order hold, tracking."""
    n, m = 2 * masses, 2
    K = 2 * np.eye(masses) - np.eye(masses, k=1) - np.eye(masses, k=-1)
    Ac = np.block([[np.zeros((masses, masses)), np.eye(masses)], [-K, -0.1 * np.eye(masses)]])
    Bc = np.zeros((n, m))
    Bc[masses, 0] = Bc[n - 1, 1] = 1.0
    Z = np.zeros((n + m, n + m))
    Z[:n, :n], Z[:n, n:] = Ac, Bc
    E = sla.expm(Z * dt)
    ts = np.arange(T + 1) * dt
    xref = np.zeros((T + 1, n))
    xref[:, :masses] = 1.5 * np.sin(0.8 * ts[:, None] + np.arange(masses))
    W = np.diag(np.r_[np.full(masses, 10.0), np.full(masses, 0.1)])
    return LQProblem(E[:n, :n], np.zeros(n), E[:n, n:], W, xref @ W, 0.05 * np.eye(m), T=T)


CHAIN_STEPS, CHAIN_N = 12, 15


@pytest.fixture(scope="module")
def chain_case():
    """The chain, its limits and the exact closed loop: each step's certified cold window optimum applied."""
    p = mass_chain(T=30)
    x0 = np.zeros(p.n)
    lim = LQLimits(u_min=-1.0, u_max=1.0, x_max=np.r_[0.2, np.full(p.n - 1, np.inf)])
    xs, us = [x0], []
    for k in range(CHAIN_STEPS):
        uk, _ = exact_window_input(p, lim, k, CHAIN_N, xs[-1])
        us.append(uk)
        xs.append(p.A[k] @ xs[-1] + p.a[k] + p.B[k] @ uk)
    return p, x0, lim, np.array(xs), np.array(us)


@pytest.mark.parametrize("solver", ["osqp", "clarabel", "piqp", "casadi:hpipm", "daqp", "casadi:qpoases"])
def test_mass_chain_closed_loop_saturates_and_keeps_its_limits(chain_case, solver):
    p, x0, lim, x_exact, u_exact = chain_case
    steps, N = CHAIN_STEPS, CHAIN_N
    res = mpc(p, x0, steps, lim, solver=solver, horizon=N)
    tol = get_solver(solver).tolerance
    assert res.ok, res.message
    assert res.parametric == ("r",)  # time-invariant chain: only the reference moves
    saturated = np.isclose(np.abs(res.u), 1.0, rtol=0, atol=tol.atol * 10)
    assert saturated.sum() >= 3  # input saturation visible
    assert res.violation.max() <= tol.atol * 10  # the hard state limit holds along the closed loop
    assert (np.abs(res.x[:, 0] - 0.2) <= tol.atol * 10).sum() >= 2  # ... and binds
    np.testing.assert_allclose(res.u, u_exact, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(res.x, x_exact, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(res.x, propagate(p, x0, res.u), rtol=EXACT.rtol, atol=EXACT.atol)


@pytest.mark.skipif("casadi:hpipm" not in {s.name for s in available_solvers()}, reason="casadi:hpipm not installed")
def test_hpipm_stops_by_its_own_test_along_the_closed_loop(chain_case):
    """The window QPs reach HPIPM with real bounds and the adapter's scale-aware stand-in: it stops by its own
    tight test (1e-9 residuals, 1e-12 complementarity) instead of its iteration limit, at the exact closed loop.
    Robust mode (the default) stalls at the limit on some windows (certified by our residuals), balance mode on
    none here; at CasADi's own stand-in (1e8 of the bound scale) a window runs to the limit at a point whose
    residuals pass but whose x is 1.7e-6 from the exact optimum (outside the high tier): the forward-error
    certificate reports it inaccurate (issue 18; before, it was certified) and the loop stops there."""
    p, x0, lim, x_exact, u_exact = chain_case
    tol = get_solver("casadi:hpipm").tolerance
    runs = {name: mpc(p, x0, CHAIN_STEPS, lim, solver="casadi:hpipm", horizon=CHAIN_N, **opts)
            for name, opts in [("default", {}), ("robust", {"hpipm": {"mode": "robust"}}),
                               ("balance", {"hpipm": {"mode": "balance"}}),
                               ("casadi", {"inf": 1e8, "on_failure": "stop"})]}
    casadi = runs.pop("casadi")
    assert not casadi.ok and "refinement step" in casadi.message, casadi.message
    assert casadi.failed_step is not None
    for name, res in runs.items():
        assert res.ok, (name, res.message)
        np.testing.assert_allclose(res.u, u_exact, rtol=tol.rtol, atol=tol.atol * 10, err_msg=name)
    limit = 30  # the registry's iter_max for HPIPM
    assert sum(i < limit for i in runs["robust"].iterations) >= CHAIN_STEPS - 2, runs["robust"].iterations
    assert sum(i < limit for i in runs["default"].iterations) >= CHAIN_STEPS - 2, runs["default"].iterations
    assert max(runs["balance"].iterations) < limit, runs["balance"].iterations


@pytest.mark.skipif("casadi:hpipm" not in {s.name for s in available_solvers()}, reason="casadi:hpipm not installed")
def test_a_window_that_fails_in_speed_mode_is_solved_again_at_the_robust_settings(chain_case, monkeypatch):
    """mpc() tries HPIPM's speed mode first; a window that is not a verified optimum there (here: forced by an
    iteration limit of 2) is solved again at the caller's settings, and the loop is the exact one."""
    import sys

    mpc_module = sys.modules["qpcontrol.laws.lqg.mpc"]  # the package exports the function under the same name
    p, x0, lim, x_exact, u_exact = chain_case
    monkeypatch.setattr(mpc_module, "WINDOW_HPIPM", {"hpipm": {"mode": "speed", "iter_max": 2}})
    res = mpc(p, x0, CHAIN_STEPS, lim, solver="casadi:hpipm", horizon=CHAIN_N)
    tol = get_solver("casadi:hpipm").tolerance
    assert res.ok, res.message
    np.testing.assert_allclose(res.u, u_exact, rtol=tol.rtol, atol=tol.atol * 10)
    assert min(res.iterations) > 2  # every window's answer came from the second, robust solve
    robust = mpc(p, x0, CHAIN_STEPS, lim, solver="casadi:hpipm", horizon=CHAIN_N, hpipm={"mode": "robust"})
    # both attempts are counted: the failed speed solve's 2 iterations plus the robust solve's own
    assert list(res.iterations) == [2 + i for i in robust.iterations]


def test_linearised_planar_arm_closed_loop_saturates_torques():
    """A two-link arm linearised at a posture (M and the bias force frozen), torque box, joint-angle box."""
    arm = PlanarArm([1.0, 0.8])
    q_star = np.array([0.3, 0.6])
    M = arm.evaluate("mass_matrix", q_star)
    F = arm.evaluate("bias", q_star, np.zeros(2))
    T, tau, d = 40, 0.05, 2
    proc = dynamic_process(T, tau, M, F)
    goal = np.r_[q_star + np.array([0.5, -0.4]), 0.0, 0.0]
    Wq = np.diag([100.0, 100.0, 1.0, 1.0])
    p = proc.problem(np.broadcast_to(Wq, (T + 1, 2 * d, 2 * d)), np.broadcast_to(Wq @ goal, (T + 1, 2 * d)),
                     0.01 * np.eye(d))
    u_hold = -F  # torques that hold the posture against gravity
    lim = LQLimits(u_min=u_hold - 3.0, u_max=u_hold + 3.0, x_max=np.r_[q_star[0] + 0.45, np.inf, np.inf, np.inf])
    x0 = np.r_[q_star, 0.0, 0.0]
    steps, N = 20, 20
    res = mpc(p, x0, steps, lim, solver="piqp", horizon=N)
    tol = get_solver("piqp").tolerance
    assert res.ok, res.message
    assert np.isclose(np.abs(res.u - u_hold), 3.0, rtol=0, atol=tol.atol * 10).any()  # torque saturation
    assert res.violation.max() <= tol.atol * 10
    for k in range(0, steps, 5):  # spot checks against the certified cold window QP
        want, _ = exact_window_input(p, lim, k, N, res.x[k])
        np.testing.assert_allclose(res.u[k], want, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(res.x, propagate(p, x0, res.u), rtol=EXACT.rtol, atol=EXACT.atol)
    assert abs(res.x[-1, 1] - goal[1]) < abs(x0[1] - goal[1])  # it moves toward the goal


def test_time_varying_limits_are_updated_per_window(rng):
    """Per-stage input boxes slide with the windows (parameters over the finite entries)."""
    p = random_problem(rng, n=4, m=2, T=12, singular_R=False)
    x0 = rng.standard_normal(p.n)
    u_max = np.where(np.arange(p.T)[:, None] % 3 == 0, 0.05, 0.5) * np.ones((p.T, p.m))
    lim = LQLimits(u_min=-u_max, u_max=u_max)
    steps, N = 5, 6
    res = mpc(p, x0, steps, lim, solver="piqp", horizon=N)
    assert res.ok and {"u_min", "u_max"} <= set(res.parametric)
    tol = get_solver("piqp").tolerance
    assert np.all(np.abs(res.u) <= u_max[:steps] + tol.atol * 10)
    for k in range(steps):
        want, _ = exact_window_input(p, lim, k, N, res.x[k])
        np.testing.assert_allclose(res.u[k], want, rtol=tol.rtol, atol=tol.atol * 10)


def test_soft_limits_report_the_slack_and_the_violation(rng):
    p = mass_chain(T=30)
    x0 = np.r_[0.0, 1.2, np.zeros(p.n - 2)]  # starts beyond the (soft) limit
    lim = LQLimits(u_min=-1.0, u_max=1.0, x_max=np.r_[np.inf, 0.9, np.full(p.n - 2, np.inf)], soft_l1=1.0,
                   soft_l2=10.0)
    res = mpc(p, x0, 8, lim, solver="daqp", horizon=12)
    assert res.ok
    assert res.violation[0] == pytest.approx(0.3, abs=EXACT.atol)
    assert res.slack[0] >= 0.3 - EXACT.atol  # the plan's slack covers the start state's violation
    with pytest.raises(InfeasibleProblem):  # the same start with hard limits
        mpc(p, x0, 8, LQLimits(u_min=-1.0, u_max=1.0, x_max=lim.x_max), solver="daqp", horizon=12)


# ----------------------------------------------------------------------------- failures are never applied
def test_infeasible_start_state_is_reported_infeasible():
    p = mass_chain(T=20)
    x0 = np.r_[0.0, 1.2, np.zeros(p.n - 2)]
    lim = LQLimits(u_min=-1.0, u_max=1.0, x_max=np.r_[np.inf, 0.9, np.full(p.n - 2, np.inf)])
    x0_copy = x0.copy()
    with pytest.raises(InfeasibleProblem, match=r"MPC step 0: .* 'infeasible': the state x\[0\] violates the hard "
                                                r"state limits \(x\[0\]\[1\] = 1.2 outside \[-inf, 0.9\]\): "
                                                r"infeasible start state") as info:
        mpc(p, x0, 5, lim, solver="osqp", horizon=10)
    assert info.value.status == "infeasible"
    run = info.value.result
    assert run.completed == 0 and run.failed_step == 0 and run.status == (Status.INFEASIBLE,) and run.u.shape == (0, 2)
    np.testing.assert_array_equal(x0, x0_copy)
    # a state inside the box from which no input keeps it there: moving fast toward the limit
    x_fast = np.r_[0.0, 0.85, np.zeros(p.n // 2 - 2), 0.0, 5.0, np.zeros(p.n // 2 - 2)]
    stop = mpc(p, x_fast, 5, lim, solver="osqp", horizon=10, on_failure="stop")
    assert not stop.ok and stop.failed_step == 0 and stop.status[-1] == Status.INFEASIBLE
    assert "no input sequence within the limits" in stop.message and stop.completed == 0


def test_a_run_that_becomes_infeasible_stops_at_that_step(rng):
    """A state limit that tightens at t = 6 cannot be met: steps 0..k-1 are applied, step k is not."""
    p = mass_chain(T=25)
    x0 = np.r_[0.0, 0.5, np.zeros(p.n - 2)]
    x_max = np.full((p.T + 1, p.n), np.inf)
    x_max[:, 1] = np.where(np.arange(p.T + 1) < 6, 1.0, -2.0)
    lim = LQLimits(u_min=-0.2, u_max=0.2, x_max=x_max)
    res = mpc(p, x0, 8, lim, solver="piqp", horizon=4, on_failure="stop")
    assert not res.ok
    k = res.failed_step
    assert k is not None and k > 0
    assert res.status[:k] == (Status.OPTIMAL,) * k and res.status[k] == Status.INFEASIBLE
    assert res.completed == k and res.x.shape == (k + 1, p.n) and len(res.times) == k + 1
    np.testing.assert_allclose(res.x, propagate(p, x0, res.u), rtol=EXACT.rtol, atol=EXACT.atol)


def test_unreachable_terminal_set_is_named():
    p = mass_chain(T=20)
    x0 = np.zeros(p.n)
    lim = LQLimits(u_min=-0.01, u_max=0.01, terminal=np.r_[3.0, np.zeros(p.n - 1)])
    with pytest.raises(InfeasibleProblem, match=r"MPC step 0: .*'infeasible': the terminal set cannot be reached "
                                                r"from x\[0\] within 5 steps under the limits"):
        mpc(p, x0, 3, lim, solver="clarabel", horizon=5)


def test_a_failed_solve_is_never_applied():
    """OSQP capped at 5 iterations: the step fails with its status and nothing is applied."""
    p = mass_chain(T=20)
    lim = LQLimits(u_min=-1.0, u_max=1.0)
    with pytest.raises(SolverFailed, match=r"MPC step 0: .* status 'max_iter'") as info:
        mpc(p, np.zeros(p.n), 5, lim, solver="osqp", horizon=10, max_iter=5)
    assert info.value.result.completed == 0 and info.value.result.status == (Status.MAX_ITER,)
    res = mpc(p, np.zeros(p.n), 5, lim, solver="osqp", horizon=10, max_iter=5, on_failure="stop")
    assert res.failed_step == 0 and res.u.shape == (0, p.m) and res.x.shape == (1, p.n)


# ----------------------------------------------------------------------------- built once, warm-started
def test_the_qp_is_built_once_and_warm_started(monkeypatch):
    p = mass_chain(T=30)
    lim = LQLimits(u_min=-1.0, u_max=1.0)
    calls = []
    real = mpc_module.lq_qp

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(mpc_module, "lq_qp", counting)
    steps, N = 10, 15
    res = mpc(p, np.zeros(p.n), steps, lim, solver="osqp", horizon=N)
    assert len(calls) == 1 and res.ok
    # a warm-started step needs fewer OSQP iterations than a cold solve of the same window
    cold = [build_lq_qp(window(p, k, N), res.x[k], limits=window_limits(lim, p, k, N)).solve("osqp").iterations
            for k in range(1, steps)]
    assert np.mean(res.iterations[1:]) < np.mean(cold), (res.iterations, cold)


# ----------------------------------------------------------------------------- bad input
def test_bad_arguments_are_named_and_nothing_is_solved(rng):
    p = random_problem(rng, n=4, m=2, T=10, singular_R=False)
    x0 = rng.standard_normal(p.n)
    x0_copy = x0.copy()
    with pytest.raises(InputError, match=r"`steps` \+ `horizon` - 1 = 12 exceeds the problem's horizon T = 10"):
        mpc(p, x0, 5, horizon=8)
    with pytest.raises(InputError, match=r"`steps` = 11 exceeds the problem's horizon T = 10"):
        mpc(p, x0, 11)
    with pytest.raises(InputError, match=r"`steps` must be an integer >= 1; got 0"):
        mpc(p, x0, 0)
    with pytest.raises(InputError, match=r"`horizon` must be an integer >= 1; got 2.5"):
        mpc(p, x0, 2, horizon=2.5)
    with pytest.raises(InputError, match=r"`on_failure` must be 'raise' or 'stop'; got 'ignore'"):
        mpc(p, x0, 2, on_failure="ignore")
    with pytest.raises(InputError, match=r"`limits` must be an LQLimits; got float"):
        mpc(p, x0, 2, 1.0)
    with pytest.raises(InputError, match=r"mpc\(\) takes an LQProblem; got dict"):
        mpc({}, x0, 2)
    with pytest.raises(DimensionError, match=r"`x0` must have shape \(4,\); got shape \(3,\)"):
        mpc(p, x0[:3], 2)
    with pytest.raises(InputError, match=r"`x0\[1\]` is NaN"):
        mpc(p, np.r_[0.0, np.nan, 0.0, 0.0], 2)
    with pytest.raises(DimensionError, match=r"`limits.u_max` must be a scalar"):
        mpc(p, x0, 2, LQLimits(u_max=np.ones(3)))
    with pytest.raises(SolverNotAvailable, match=r"solver 'ideal' is unknown"):
        mpc(p, x0, 2, solver="ideal")
    u_max = np.where(np.arange(p.T)[:, None] < 3, np.inf, 1.0) * np.ones((p.T, p.m))
    with pytest.raises(InputError, match=r"`limits.u_max` changes which entries are bounded"):
        mpc(p, x0, 3, LQLimits(u_max=u_max), horizon=3)
    np.testing.assert_array_equal(x0, x0_copy)

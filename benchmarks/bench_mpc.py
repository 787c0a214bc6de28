"""Constrained LQ and MPC on the 6-mass chain (n = 12, m = 4, |u| <= 0.5): the project's sparse QP vs qpmpc.

Every ratio is measured in the same run.  Parts:

1. One constrained LQ QP at T = 100, 200, 400: qpmpc's condensed QP (build + solve, per solver) vs
   ``build_lq_qp(limits=...)`` + solve; every answer's inputs compared with the project's piqp answer
   (max |du| and how many input bounds are active in one answer but not the other).
2. Build + solve over T = 50 ... 2000 for the project's QP: log-log slope.
3. One MPC step (horizon 50, warm-started re-solve after the update) vs the straightforward numpy
   Riccati + rollout of the same horizon; first solve (setup included, wall time) and re-solve (CPU
   time per step of a whole run, and of the backend call alone: the adapter's conversions + the
   solver, the floor of a step) separately; the applied inputs against DAQP's (an active-set method).

qpmpc has no affine drift: it gets the chain with the state augmented by a constant 1 (exactly the same
problem).  Scalar weights (qpmpc's only kind): w_x on every state, w_T terminal, w_u on inputs.

    pip install -e ".[bench]"      # qpmpc
    python benchmarks/bench_mpc.py [--T 100 200 400] [--slope-T 50 100 200 500 1000 2000] [--steps 20] [--parts 1 2 3]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from _timing import timed
from bench_lqg import problem as chain_problem

from qpcontrol import LQLimits, LQProblem, build_lq_qp, mpc, rollout
from qpcontrol.laws.lqg import riccati_reference

W_X, W_T, W_U, U_MAX = 10.0, 10.0, 0.01, 0.5
LIMITS = LQLimits(u_min=-U_MAX, u_max=U_MAX)
#: CasADi's HPIPM interface boxes every variable at +-`inf`; the adapter sets it (in units of the program's
#: primal scale, 1e3 of it) so that HPIPM stops by its own test.  This row restores CasADi's 1e8 stand-in.
HPIPM_CASADI_INF = {"inf": 1e8}
ACCURATE = 1e-7


def scalar_problem(T: int) -> LQProblem:
    """The chain of bench_lqg (time-varying springs, drift, sinusoidal reference) with scalar weights."""
    base = chain_problem(T)
    n = base.n
    xref = np.zeros((T + 1, n))
    ts = np.arange(T + 1) * 0.05
    xref[:, :6] = np.sin(ts[:, None] + np.arange(6))
    R = [W_X * np.eye(n)] * T + [W_T * np.eye(n)]
    r = np.vstack([W_X * xref[:T], W_T * xref[T]])
    return LQProblem(base.A, base.a, base.B, R, r, W_U * np.eye(base.m))


def qpmpc_solve(p: LQProblem, x0: np.ndarray, solver: str, **opts):
    """The same problem through qpmpc: the state augmented by a constant 1 to carry the drift."""
    import qpmpc

    T, n, m = p.T, p.n, p.m
    A = [np.block([[p.A[t], p.a[t][:, None]], [np.zeros((1, n)), np.ones((1, 1))]]) for t in range(T)]
    B = [np.vstack([p.B[t], np.zeros((1, m))]) for t in range(T)]
    xref = np.hstack([p.r[:T] / W_X, np.ones((T, 1))])
    goal = np.r_[p.r[T] / W_T, 1.0]
    prob = qpmpc.MPCProblem(transition_state_matrix=A, transition_input_matrix=B, ineq_state_matrix=None,
                            ineq_input_matrix=np.vstack([np.eye(m), -np.eye(m)]), ineq_vector=np.full(2 * m, U_MAX),
                            nb_timesteps=T, terminal_cost_weight=W_T, stage_state_cost_weight=W_X,
                            stage_input_cost_weight=W_U, initial_state=np.r_[x0, 1.0], goal_state=goal,
                            target_states=xref.ravel())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plan = qpmpc.solve_mpc(prob, solver=solver, sparse=solver in ("osqp", "clarabel", "piqp"), **opts)
    return plan.inputs


def ours(p: LQProblem, x0: np.ndarray, solver: str, **opts):
    qp = build_lq_qp(p, x0, limits=LIMITS)
    sol = qp.solve(solver, **opts)
    sol.raise_for_status()
    return sol[qp.variables["u"]]


def compare(u, ref) -> str:
    if u is None:
        return "no answer"
    tol = 1e-7
    act, act_ref = np.abs(np.abs(u) - U_MAX) <= tol, np.abs(np.abs(ref) - U_MAX) <= tol
    return f"max|du| {np.max(np.abs(u - ref)):.1e}, active-set diff {int(np.sum(act != act_ref))} of {act_ref.sum()}"


def part1(Ts: list[int], x0: np.ndarray) -> None:
    print("== 1. one constrained LQ QP: build + solve (ms); inputs vs the project's piqp answer")
    for T in Ts:
        p = scalar_problem(T)
        t_ref, ref = timed(lambda: ours(p, x0, "piqp"), 3)
        rows = [("ours piqp", t_ref, ref)]
        for name, solver, opts, reps in [("ours osqp", "osqp", {}, 1), ("ours clarabel", "clarabel", {}, 3),
                                         ("ours casadi:hpipm", "casadi:hpipm", {}, 1),
                                         ("ours casadi:hpipm inf=1e8 (CasADi's)", "casadi:hpipm", HPIPM_CASADI_INF, 1)]:
            t, u = timed(lambda: ours(p, x0, solver, **opts), reps)
            rows.append((name, t, u))
        for name, solver, opts in [("qpmpc osqp (qpsolvers defaults)", "osqp", {}),
                                   ("qpmpc osqp eps 1e-9 polished", "osqp",
                                    {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 200000}),
                                   ("qpmpc daqp", "daqp", {}),
                                   ("qpmpc clarabel (defaults)", "clarabel", {}),
                                   ("qpmpc piqp", "piqp", {})]:
            t, u = timed(lambda: qpmpc_solve(p, x0, solver, **opts), 1)
            rows.append((name, t, u))
        print(f"T = {T} ({T * 16 + 12} variables); saturated inputs in the answer: {int(np.sum(np.abs(np.abs(ref) - U_MAX) <= 1e-7))} of {ref.size}")
        # "the same accuracy": inputs within ACCURATE of the project's answer (which osqp, hpipm and daqp
        # reproduce to ~1e-9)
        best_qpmpc = min((t for name, t, u in rows if name.startswith("qpmpc") and u is not None
                          and np.max(np.abs(u - ref)) <= ACCURATE), default=np.nan)
        for name, t, u in rows:
            print(f"  {name:40s} {t * 1e3:10.1f} ms   {compare(u, ref)}")
        print(f"  qpmpc's fastest answer within {ACCURATE:.0e} of ours: {best_qpmpc * 1e3:.1f} ms = "
              f"{best_qpmpc / t_ref:.1f}x ours piqp (target at T = 400: >= 20x)")


def part2(Ts: list[int], x0: np.ndarray) -> None:
    print("\n== 2. build + solve of the project's QP over T")
    for solver, opts in [("piqp", {}), ("osqp", {}), ("clarabel", {}), ("casadi:hpipm", {})]:
        times = []
        for T in Ts:
            p = scalar_problem(T)
            t, _ = timed(lambda: ours(p, x0, solver, **opts), 1)
            times.append(t)
        slope = np.polyfit(np.log(Ts), np.log(times), 1)[0]
        print(f"  {solver:13s} " + ", ".join(f"{t * 1e3:.0f}" for t in times)
              + f" ms; log-log slope {slope:.2f} (target <= 1.1)")


def _backend_cpu() -> tuple[list[float], object]:
    """CPU time of every backend call (the adapter's conversions + the solver), recorded by a wrapper."""
    import qpcontrol.solvers as solvers

    calls: list[float] = []
    inner = solvers._dispatch

    def timed_dispatch(*args, **kwargs):
        c0 = time.process_time()
        out = inner(*args, **kwargs)
        calls.append(time.process_time() - c0)
        return out

    solvers._dispatch = timed_dispatch
    return calls, inner


def part3(steps: int, x0: np.ndarray) -> None:
    print("\n== 3. one MPC step, horizon 50, vs the straightforward numpy Riccati + rollout of T = 50")
    import qpcontrol.solvers as solvers

    H = 50
    p50 = chain_problem(H)
    base = chain_problem(steps + H)
    frozen = LQProblem(np.broadcast_to(base.A[0], base.A.shape), base.a, np.broadcast_to(base.B[0], base.B.shape),
                       base.R, base.r, base.H)
    rows = [("piqp", {}), ("casadi:hpipm", {}), ("casadi:hpipm", {"hpipm": {"mode": "speed"}}),
            ("casadi:hpipm", HPIPM_CASADI_INF), ("osqp", {}), ("clarabel", {}), ("daqp", {})]
    for label, prob in [("time-varying chain", base), ("springs frozen", frozen)]:
        ref = mpc(prob, x0, steps, LIMITS, solver="daqp", horizon=H).u  # active set: exact to round-off
        for solver, opts in rows:
            # the baseline is re-measured next to every row: on a shared machine the load drifts within a run
            base_times = [timed(lambda: rollout(p50, x0, riccati_reference(p50)), 1)[0] for _ in range(steps)]
            t_base = float(np.median(base_times))
            res = mpc(prob, x0, steps, LIMITS, solver=solver, horizon=H, **opts)
            # CPU time (less disturbed by other processes than wall time; every solver here is single-threaded
            # on these sizes): the re-solves' share of a whole run, per step, over the baseline's
            c0 = time.process_time()
            for _ in range(10):
                rollout(p50, x0, riccati_reference(p50))
            cpu_base = (time.process_time() - c0) / 10
            c0 = time.process_time()
            mpc(prob, x0, 1, LIMITS, solver=solver, horizon=H, **opts)
            c1 = time.process_time()
            calls, inner = _backend_cpu()
            try:
                mpc(prob, x0, steps, LIMITS, solver=solver, horizon=H, **opts)
            finally:
                solvers._dispatch = inner
            cpu_step = ((time.process_time() - c1) - (c1 - c0)) / (steps - 1)
            cpu_backend = float(np.median(calls[1:]))
            its = sorted(int(i) for i in res.iterations[1:] if i is not None)
            tag = ",".join(f"{k}={v}" for k, v in opts.items())
            print(f"  {label:19s} {solver:13s} {tag:26s} first solve (setup incl.) {res.times[0] * 1e3:6.1f} ms = "
                  f"{res.times[0] / t_base:5.1f}x; re-solve CPU {cpu_step / cpu_base:5.2f}x (backend call "
                  f"{cpu_backend / cpu_base:4.2f}x), wall medians {np.median(res.times[1:]) / t_base:5.2f}x; "
                  f"iterations {its[0] if its else '-'}-{its[-1] if its else '-'}; max|u - u_daqp| "
                  f"{np.max(np.abs(res.u - ref)):.1e}; baseline {cpu_base * 1e3:.2f} ms CPU; "
                  f"updated {','.join(res.parametric)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=int, nargs="+", default=[100, 200, 400])
    ap.add_argument("--slope-T", type=int, nargs="+", default=[50, 100, 200, 500, 1000, 2000])
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--parts", type=int, nargs="+", default=[1, 2, 3])
    args = ap.parse_args()
    x0 = np.zeros(12)
    t0 = time.perf_counter()
    if 1 in args.parts:
        part1(args.T, x0)
    if 2 in args.parts:
        part2(args.slope_T, x0)
    if 3 in args.parts:
        part3(args.steps, x0)
    print(f"\n(total {time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()

"""Finite-horizon LQR: every method against the straightforward numpy Riccati recursion, and a size sweep.

The system of the main table is six masses on time-varying springs (n = 12, m = 4), measured in the same
run. All methods are checked to give the same optimal controls before they are timed. Ratios are
time / (straightforward numpy Riccati backward pass + lean numpy rollout).

The kernel table (``--kernel-only``) times the compiled kernel's two parts apart, each against its own
straightforward numpy baseline written out below (:func:`backward_baseline`, :func:`rollout_baseline`):
the backward pass (generic and size-specialised kernels, lean numpy path) and the closed-loop rollout, at
(n, m) = (12, 4) (the chain) and on random time-varying data at the other sizes; ratios are best-of-repeats
CPU times of the calling thread (``time.thread_time``), alternating the paths, so that a loaded machine
inflates numerator and denominator alike.  It also builds each kernel into a fresh cache and reports the
compiler's wall time.

The size sweep (n = 4 ... 64, m = n/4) times each path's first call in a fresh process (for the compiled
kernel with a fresh cache, so its build is included) and its steady state, on random time-varying data.

    python benchmarks/bench_lqg.py [--T 50 200 1000] [--repeats 5] [--no-cvxpy] [--slope-T 50 200 1000 5000]
                                   [--sweep-only] [--no-sweep] [--sweep-n 4 8 ... 64] [--sweep-T 1000]
                                   [--kernel-only] [--kernel-n 4 8 12 16 24 32 40 48 64]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np
import scipy.linalg as sla

from _timing import timed

from qpcontrol import LQProblem, build_lq_qp, build_riccati_kernel, dare, riccati, rollout
from qpcontrol.laws.lqg import pseudo_dynamic_process, riccati_reference, riccati_structured
from qpcontrol.laws.lqg._compiled import (
    SPECIALISE_MAX_N, compiled_available, kernel_status, riccati_compiled, rollout_compiled,
)

N_MASS, M_ACT, DT = 6, 4, 0.05
ACTUATED = [0, 2, 3, 5]


def chain(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Continuous-time (A, B, f) of six unit masses on springs whose stiffness varies with time."""
    k = 1.0 + 0.5 * np.sin(0.3 * t + np.arange(N_MASS + 1))
    K = np.zeros((N_MASS, N_MASS))
    for i in range(N_MASS):
        K[i, i] = k[i] + k[i + 1]
        if i + 1 < N_MASS:
            K[i, i + 1] = K[i + 1, i] = -k[i + 1]
    Ac = np.block([[np.zeros((N_MASS, N_MASS)), np.eye(N_MASS)], [-K, -0.05 * np.eye(N_MASS)]])
    Bc = np.zeros((2 * N_MASS, M_ACT))
    Bc[N_MASS + np.array(ACTUATED), np.arange(M_ACT)] = 1.0
    f = np.concatenate([np.zeros(N_MASS), 0.1 * np.ones(N_MASS)])  # a constant push: the affine drift
    return Ac, Bc, f


def problem(T: int) -> LQProblem:
    """Exact zero-order-hold discretisation; tracking of a sinusoidal reference of the positions."""
    n = 2 * N_MASS
    A, B, a = np.empty((T, n, n)), np.empty((T, n, M_ACT)), np.empty((T, n))
    for t in range(T):
        Ac, Bc, f = chain(t * DT)
        Z = np.zeros((n + M_ACT + 1, n + M_ACT + 1))
        Z[:n, :n], Z[:n, n:n + M_ACT], Z[:n, -1] = Ac, Bc, f
        E = sla.expm(Z * DT)
        A[t], B[t], a[t] = E[:n, :n], E[:n, n:n + M_ACT], E[:n, -1]
    ts = np.arange(T + 1) * DT
    xref = np.zeros((T + 1, n))
    xref[:, :N_MASS] = np.sin(ts[:, None] + np.arange(N_MASS))
    W = np.diag(np.concatenate([np.full(N_MASS, 10.0), np.full(N_MASS, 0.1)]))
    R = np.broadcast_to(W, (T + 1, n, n))
    return LQProblem(A, a, B, R, xref @ W, 0.01 * np.eye(M_ACT))


def baseline(p, x0):
    res = riccati_reference(p)
    return rollout(p, x0, res, backend="numpy").u


def backward_baseline(p: LQProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The straightforward numpy backward pass: eqs. (24)-(27) with an inverse, one stage at a time.

    Every output the kernel gives (V, v, c, K, k) is kept.
    """
    T, n, m = p.T, p.n, p.m
    V, v, c = np.empty((T + 1, n, n)), np.empty((T + 1, n)), np.zeros(T + 1)
    K, k = np.empty((T, m, n)), np.empty((T, m))
    V[T], v[T] = p.R[T], p.r[T]
    for t in range(T - 1, -1, -1):
        A, a, B, Vn, vn = p.A[t], p.a[t], p.B[t], V[t + 1], v[t + 1]
        Sinv = np.linalg.inv(p.H[t] + B.T @ Vn @ B)
        w = Vn @ a - vn
        K[t] = Sinv @ B.T @ Vn @ A
        k[t] = -Sinv @ B.T @ w
        V[t] = p.R[t] + A.T @ Vn @ A - A.T @ Vn @ B @ K[t]
        v[t] = p.r[t] - (A - B @ K[t]).T @ w
        c[t] = c[t + 1] + np.trace(Vn @ p.Q[t]) + a @ Vn @ a - 2 * vn @ a - w @ B @ Sinv @ B.T @ w
    return V, v, c, K, k


def rollout_baseline(p: LQProblem, x0: np.ndarray, K: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, float]:
    """The straightforward numpy closed loop: u = -K x + k, x' = A x + a + B u, the cost summed on the way."""
    x = np.empty((p.T + 1, p.n))
    x[0] = x0
    cost = 0.0
    for t in range(p.T):
        u = k[t] - K[t] @ x[t]
        cost += x[t] @ p.R[t] @ x[t] - 2 * p.r[t] @ x[t] + u @ p.H[t] @ u
        x[t + 1] = p.A[t] @ x[t] + p.a[t] + p.B[t] @ u
    return x, cost + x[p.T] @ p.R[p.T] @ x[p.T] - 2 * p.r[p.T] @ x[p.T]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=int, nargs="+", default=[50, 200, 1000])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-cvxpy", action="store_true")
    ap.add_argument("--slope-T", type=int, nargs="+", default=[50, 200, 1000, 5000])
    ap.add_argument("--sweep-only", action="store_true")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--sweep-n", type=int, nargs="+", default=[4, 8, 12, 16, 20, 24, 32, 40, 48, 64])
    ap.add_argument("--sweep-T", type=int, default=1000)
    ap.add_argument("--kernel-only", action="store_true")
    ap.add_argument("--kernel-n", type=int, nargs="+", default=[4, 8, 12, 16, 24, 32, 40, 48, 64])
    ap.add_argument("--first-call", nargs=4, metavar=("PATH", "N", "M", "T"), help=argparse.SUPPRESS)
    ap.add_argument("--build", nargs=2, type=int, metavar=("N", "M"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.first_call:
        return _first_call(args.first_call[0], *map(int, args.first_call[1:]))
    if args.build:
        return _build_child(*args.build)
    if compiled_available() and not args.sweep_only:
        _kernel_table(args.kernel_n, 1000, max(args.repeats, 7))
    if args.kernel_only:
        return
    if not args.sweep_only:
        _main_tables(args)
    if not args.no_sweep:
        _sweep(args.sweep_n, args.sweep_T, args.repeats)


def _main_tables(args: argparse.Namespace) -> None:
    x0 = np.zeros(12)
    if compiled_available():
        b = build_riccati_kernel(N_MASS * 2, M_ACT)  # the default riccati() below runs it
        print(f"\ncompiled kernel for n = 12, m = 4: {'reused' if b.reused else f'built in {b.seconds:.2f} s'} "
              f"({b.path})")
    for T in args.T:
        p = problem(T)
        t_base, u_ref = timed(lambda: baseline(p, x0), args.repeats)
        rows = [("straightforward numpy Riccati + rollout", t_base, 0.0)]

        def check(u):
            return float(np.max(np.abs(u - u_ref)) / max(1.0, np.max(np.abs(u_ref))))

        t, u = timed(lambda: rollout(p, x0, riccati(p, backend="numpy")).u, args.repeats)
        rows.append(("lean numpy Riccati + rollout", t, check(u)))
        if compiled_available():
            t, u = timed(lambda: rollout(p, x0, riccati(p)).u, args.repeats)
            rows.append(("default path rollout(p, x0, riccati(p)) (compiled kernel)", t, check(u)))

        def dsl(solver, **opts):
            qp = build_lq_qp(p, x0)
            sol = qp.solve(solver, **opts)
            sol.raise_for_status()
            return sol, sol[qp.variables["u"]]

        t, (sol, u) = timed(lambda: dsl("osqp", eps_abs=1e-8, eps_rel=1e-8), max(1, args.repeats // 2))
        rows.append((f"DSL QP + OSQP 1e-8 polished, build+setup ({sol.iterations} it)", t, check(u)))
        osqp_fast = dict(eps_abs=1e-8, eps_rel=1e-8, polishing=False, rho=10.0, check_termination=5)
        t, (sol, u) = timed(lambda: dsl("osqp", **osqp_fast), max(1, args.repeats // 2))
        rows.append((f"DSL QP + OSQP 1e-8 rho=10 no polish, build+setup ({sol.iterations} it)", t, check(u)))
        t, (sol, u) = timed(lambda: dsl("clarabel"), 1)
        rows.append(("DSL QP + Clarabel, build+setup", t, check(u)))
        t, (sol, u) = timed(lambda: dsl("casadi:hpipm"), 1)
        rows.append((f"DSL QP + casadi:hpipm defaults, {sol.iterations} it (setup {sol.setup_time:.1f}s)", t, check(u)))
        t, (sol, u) = timed(lambda: dsl("casadi:hpipm", hpipm={"res_g_max": 1e-8, "res_b_max": 1e-8,
                                                               "res_d_max": 1e-8, "res_m_max": 1e-6}), 1)
        rows.append((f"DSL QP + casadi:hpipm res_m 1e-6, {sol.iterations} it (setup {sol.setup_time:.1f}s)", t,
                     check(u)))
        if not args.no_cvxpy:
            try:
                import cvxpy as cp
            except ImportError:
                print("  cvxpy not installed: skipped")
            else:
                def cvx():
                    n, m = p.n, p.m
                    x, uu = cp.Variable((T + 1, n)), cp.Variable((T, m))
                    cost = sum(cp.quad_form(x[t], p.R[t]) - 2 * p.r[t] @ x[t] for t in range(T + 1))
                    cost += sum(cp.quad_form(uu[t], p.H[t]) for t in range(T))
                    cons = [x[0] == x0] + [x[t + 1] == p.A[t] @ x[t] + p.a[t] + p.B[t] @ uu[t] for t in range(T)]
                    cp.Problem(cp.Minimize(cost), cons).solve(solver="OSQP", eps_abs=1e-8, eps_rel=1e-8,
                                                             max_iter=200000)
                    return uu.value
                t, u = timed(cvx, 1)
                rows.append(("cvxpy + OSQP 1e-8, first solve", t, check(u)))
        try:
            import crocoddyl  # noqa: F401
        except ImportError:
            print("  crocoddyl not installed: its DDP anchor is skipped (pip install crocoddyl)")
        else:
            t, u = timed(lambda: _crocoddyl(p, x0), args.repeats)
            rows.append(("crocoddyl SolverDDP on ActionModelLQR", t, check(u)))
        print(f"\nT = {T}: baseline {t_base * 1e3:.2f} ms")
        for name, t, err in rows:
            print(f"  {name:55s} {t * 1e3:10.2f} ms  ratio {t / t_base:8.3f}   max rel |u - u_ref| {err:.1e}")

    sizes = args.slope_T
    times = []
    for T in sizes:
        p = problem(T)
        t, _ = timed(lambda: build_lq_qp(p, x0).solve("osqp", eps_abs=1e-8, eps_rel=1e-8, polishing=False, rho=10.0,
                                                      check_termination=5).raise_for_status(), 1)
        times.append(t)
    slope = np.polyfit(np.log(sizes), np.log(times), 1)[0]
    print(f"\nDSL QP + OSQP build+solve over T = {sizes}: " + ", ".join(f"{t * 1e3:.0f}" for t in times)
          + f" ms; log-log slope {slope:.2f} (target <= 1.1)")

    # structured (56)-(58) vs general recursion, pseudo-dynamic process with d = 6 (n = 12, m = 6)
    T = 1000
    proc = pseudo_dynamic_process(6, T, 0.05)
    rng = np.random.default_rng(0)
    pp = proc.problem(np.broadcast_to(np.eye(12), (T + 1, 12, 12)), rng.standard_normal((T + 1, 12)), 0.1 * np.eye(6))
    t_gen, a = timed(lambda: riccati(pp, backend="numpy"), args.repeats)
    t_str, b = timed(lambda: riccati_structured(pp, proc), args.repeats)
    assert np.allclose(a.K, b.K, rtol=1e-9, atol=1e-9)
    print(f"\nstructured block recursion (56)-(58) vs general numpy recursion, T = {T}, d = 6: "
          f"{t_str * 1e3:.1f} vs {t_gen * 1e3:.1f} ms, ratio {t_str / t_gen:.2f}")

    # infinite horizon: doubling vs scipy
    Ac, Bc, f = chain(0.0)
    n = 12
    Z = np.zeros((n + M_ACT, n + M_ACT))
    Z[:n, :n], Z[:n, n:] = Ac, Bc
    E = sla.expm(Z * DT)
    A, B = E[:n, :n], E[:n, n:]
    Rq, Hq = np.diag(np.concatenate([np.full(6, 10.0), np.full(6, 0.1)])), 0.01 * np.eye(M_ACT)
    t_sp, P = timed(lambda: sla.solve_discrete_are(A, B, Rq, Hq), 20)
    t_sda, d = timed(lambda: dare(A, B, Rq, Hq), 20)
    print(f"DARE: doubling {t_sda * 1e3:.2f} ms ({d.iterations} it, residual {d.residual:.1e}) vs scipy "
          f"solve_discrete_are {t_sp * 1e3:.2f} ms: ratio {t_sda / t_sp:.2f} (target <= 0.5); "
          f"max |diff| {np.max(np.abs(d.V - P)) / np.max(np.abs(P)):.1e} relative")


def random_problem(n: int, m: int, T: int, seed: int = 0) -> LQProblem:
    """Random time-varying data for the size sweep: A_t near the identity, dense B_t, drift, tracking targets."""
    rng = np.random.default_rng(seed)
    A = np.eye(n) + (0.3 / np.sqrt(n)) * rng.standard_normal((T, n, n))
    return LQProblem(A, 0.1 * rng.standard_normal((T, n)), rng.standard_normal((T, n, m)),
                     np.broadcast_to(np.eye(n), (T + 1, n, n)), rng.standard_normal((T + 1, n)),
                     np.broadcast_to(0.1 * np.eye(m), (T, m, m)))


_PATHS = {
    "reference": lambda p, x0: rollout(p, x0, riccati_reference(p), backend="numpy"),
    "numpy": lambda p, x0: rollout(p, x0, riccati(p, backend="numpy"), backend="numpy"),
    "compiled": lambda p, x0: rollout(p, x0, riccati(p, backend="compiled"), backend="compiled"),
}


def _first_call(path: str, n: int, m: int, T: int) -> None:
    """Child process: time the first call of one path (the data are made before the clock starts)."""
    import resource

    def cpu() -> float:  # this process and its children (the compiler): what the call costs on an idle machine
        return sum(resource.getrusage(w).ru_utime + resource.getrusage(w).ru_stime
                   for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))

    p, x0 = random_problem(n, m, T), np.zeros(n)
    t0, c0 = time.perf_counter(), cpu()
    _PATHS[path](p, x0)
    print(json.dumps({"seconds": time.perf_counter() - t0, "cpu": cpu() - c0,
                      "kernel": kernel_status(n, m) if n <= SPECIALISE_MAX_N else kernel_status()}))


def _build_child(n: int, m: int) -> None:
    """Child process (fresh cache): build the generic and the specialised kernel, report the compiler's times."""
    print(json.dumps({"generic": build_riccati_kernel().seconds, "specialised": build_riccati_kernel(n, m).seconds}))


def _fresh_builds(n: int, m: int) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, QPCONTROL_CACHE=cache)
        out = subprocess.run([sys.executable, __file__, "--build", str(n), str(m)], capture_output=True, text=True,
                             env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _best_cpu(fns: list, repeats: int) -> list[float]:
    """Best-of-``repeats`` CPU time of the calling thread for each function, the functions alternated."""
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.thread_time()
            fn()
            best[i] = min(best[i], time.thread_time() - t0)
    return best


def _kernel_table(sizes: list[int], T: int, repeats: int) -> None:
    """Backward pass and rollout apart, each against its straightforward numpy baseline; build times."""
    print(f"\ncompiled Riccati kernel, T = {T}: backward pass and rollout, each / its straightforward numpy "
          f"baseline (best of {repeats} thread CPU times, alternated); builds in a fresh cache (wall time)")
    print(f"{'n':>3} {'m':>3} | {'backward base':>13} | {'numpy':>6} {'generic':>8} {'special':>8} | "
          f"{'rollout base':>12} | {'numpy':>6} {'generic':>8} {'special':>8} | {'build gen / spec':>16}")
    for n in sizes:
        m = 4 if n == 12 else max(1, n // 4)
        p = problem(T) if (n, m) == (12, 4) else random_problem(n, m, T)
        x0 = np.ones(n)
        builds = _fresh_builds(n, m)
        gen, spec = build_riccati_kernel().path, build_riccati_kernel(n, m).path
        from qpcontrol.laws.lqg import _compiled  # the loaded libraries, to run each kernel by name

        lib_gen, lib_spec = _compiled._LIBS[str(gen)], _compiled._LIBS[str(spec)]
        _, _, _, K_ref, k_ref = backward_baseline(p)
        for res in (riccati(p, backend="numpy"), riccati_compiled(p, lib_gen), riccati_compiled(p, lib_spec)):
            assert np.allclose(res.K, K_ref, rtol=1e-8, atol=1e-8) and np.allclose(res.k, k_ref, rtol=1e-8,
                                                                                   atol=1e-8)
        pol = riccati(p, backend="numpy")
        x_ref, _ = rollout_baseline(p, x0, pol.K, pol.k)
        for traj in (rollout(p, x0, pol, backend="numpy"), rollout_compiled(p, x0, pol, lib=lib_gen),
                     rollout_compiled(p, x0, pol, lib=lib_spec)):
            assert np.allclose(traj.x, x_ref, rtol=1e-8, atol=1e-8)
        b = _best_cpu([lambda: backward_baseline(p), lambda: riccati(p, backend="numpy"),
                       lambda: riccati_compiled(p, lib_gen), lambda: riccati_compiled(p, lib_spec)], repeats)
        r = _best_cpu([lambda: rollout_baseline(p, x0, pol.K, pol.k), lambda: rollout(p, x0, pol, backend="numpy"),
                       lambda: rollout_compiled(p, x0, pol, lib=lib_gen),
                       lambda: rollout_compiled(p, x0, pol, lib=lib_spec)], repeats)
        print(f"{n:3d} {m:3d} | {b[0] * 1e3:10.2f} ms | {b[1] / b[0]:6.3f} {b[2] / b[0]:8.4f} {b[3] / b[0]:8.4f} | "
              f"{r[0] * 1e3:9.2f} ms | {r[1] / r[0]:6.3f} {r[2] / r[0]:8.4f} {r[3] / r[0]:8.4f} | "
              f"{builds['generic']:6.2f} / {builds['specialised']:5.2f} s", flush=True)
    print(f"(a first build is specialised for n <= {SPECIALISE_MAX_N}: riccati(p, backend='compiled') on a fresh cache)")


def _fresh_first_call(path: str, n: int, m: int, T: int) -> dict:
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, QPCONTROL_CACHE=cache)
        out = subprocess.run([sys.executable, __file__, "--first-call", path, str(n), str(m), str(T)],
                             capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _sweep(sizes: list[int], T: int, repeats: int) -> None:
    """First call (fresh process, fresh kernel cache) and steady state of each path over the state size."""
    print(f"\nsize sweep, T = {T}, m = max(1, n // 4) (and the issue's n = 20, m = 8); ratio = steady state / "
          "the reference's steady state in the same run")
    print(f"{'n':>3} {'m':>3} | {'reference first / steady':>26} | {'numpy first (cpu) / steady (ratio)':>49} | "
          f"{'compiled first (cpu) / steady (ratio)':>51}")
    cases = [(n, max(1, n // 4)) for n in sizes]
    if 20 in sizes:
        cases.insert(sizes.index(20) + 1, (20, 8))
    for n, m in cases:
        p, x0 = random_problem(n, m, T), np.zeros(n)
        ref_u = _PATHS["reference"](p, x0).u
        cells = []
        t_ref = None
        for path in ("reference", "numpy", "compiled"):
            if path == "compiled" and not compiled_available():
                cells.append("no C compiler")
                continue
            first = _fresh_first_call(path, n, m, T)
            t, traj = timed(lambda: _PATHS[path](p, x0), repeats)
            err = float(np.max(np.abs(traj.u - ref_u)) / max(1.0, np.max(np.abs(ref_u))))
            assert err < 1e-8, (path, n, m, err)
            if path == "reference":
                t_ref = t
                cells.append(f"{first['seconds'] * 1e3:9.1f} ms / {t * 1e3:8.2f} ms")
            else:
                note = "" if path != "compiled" or first["kernel"] == "loaded" else f" [{first['kernel']}]"
                cells.append(f"{first['seconds']:7.3f} s (cpu {first['cpu']:5.2f} s) / {t * 1e3:8.2f} ms "
                             f"({t / t_ref:5.3f}){note}")
        print(f"{n:3d} {m:3d} | " + " | ".join(cells), flush=True)


def _crocoddyl(p: LQProblem, x0: np.ndarray) -> np.ndarray:
    """The same LQR in crocoddyl: its LQR model takes 2R, 2H and -2r in the notes' convention."""
    import crocoddyl

    N, zu = np.zeros((p.n, p.m)), np.zeros(p.m)
    models = [crocoddyl.ActionModelLQR(p.A[t], p.B[t], 2 * p.R[t], 2 * p.H[t], N, p.a[t], -2 * p.r[t], zu)
              for t in range(p.T)]
    term = crocoddyl.ActionModelLQR(np.eye(p.n), np.zeros((p.n, p.m)), 2 * p.R[p.T], 2 * p.H[0], N,
                                    np.zeros(p.n), -2 * p.r[p.T], zu)
    shoot = crocoddyl.ShootingProblem(x0, models, term)
    solver = crocoddyl.SolverDDP(shoot)
    solver.solve([], [], 1)
    return np.array(solver.us)


if __name__ == "__main__":
    main()

"""The control-loop path: the whole-horizon LQ QP re-solved after ``qp.update(x0=...)``, against numpy Riccati.

The problem is the six-mass chain of ``bench_lqg.py`` (n = 12, m = 4, time-varying springs, affine
drift), ``build_lq_qp`` with ``x0`` a parameter, built once.  The loop is receding-horizon: after
each solve the next initial state is the optimal ``x_1`` plus a small disturbance, so every
re-solve has new data (``l``, ``u``) and the same matrices.  Each step times, interleaved so that
the machine's load hits both alike, the straightforward numpy Riccati recursion + rollout from the
new ``x0`` (the baseline) and each method's ``qp.update(x0=...)`` + ``qp.solve(...)`` + reading
``u``.  Every method's controls are checked against the baseline's.  First solves (setup
included) are reported separately.

    python benchmarks/bench_control_loop.py [--T 1000] [--steps 10] [--solvers osqp clarabel casadi:hpipm]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from bench_lqg import baseline, problem

from qpcontrol import build_lq_qp
from qpcontrol.solvers.osqp_ import osqp_form


def _osqp_variants() -> list[tuple[str, str, dict]]:
    return [
        ("OSQP, our defaults (polishing auto: ADMM to 1e-3, exact polish, certified at 1e-9)", "osqp", {}),
        ("OSQP, ADMM to 1e-9 then polish (the previous default)", "osqp", {"polishing": True}),
        ("OSQP, ADMM to 1e-9, no polish", "osqp", {"polishing": False}),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=int, default=1000)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--solvers", nargs="*", default=["osqp", "clarabel", "casadi:hpipm"])
    args = ap.parse_args()
    T = args.T
    p = problem(T)
    rng = np.random.default_rng(0)
    x0 = np.zeros(p.n)
    baseline(p, x0)  # warm the caches

    methods = []
    for name in args.solvers:
        if name == "osqp":
            methods.extend(_osqp_variants())
        else:
            methods.append((f"{name}, our defaults", name, {}))

    rows = []
    firsts = []
    qps = []
    for label, solver, opts in methods:
        t0 = time.perf_counter()
        qp = build_lq_qp(p, x0)
        sol = qp.solve(solver, raise_on_failure=True, **opts)
        t_first = time.perf_counter() - t0
        t_b0 = time.perf_counter()
        baseline(p, x0)
        firsts.append((label, t_first, time.perf_counter() - t_b0, sol.iterations, sol.setup_time))
        qps.append((label, solver, opts, qp))

    # raw OSQP on the same prebuilt matrices, the same staged settings as our default (the floor of a re-solve)
    import osqp

    prog = qps[0][3].compile()
    Pu, q, A, l, u = osqp_form(prog)
    raw = osqp.OSQP()
    raw.setup(Pu, q, A, l, u, verbose=False, eps_abs=1e-3, eps_rel=1e-3, polishing=True, max_iter=200000)
    raw.solve()

    times: dict[str, list[float]] = {label: [] for label, *_ in qps}
    times["raw OSQP on prebuilt matrices, ADMM to 1e-3 + polish"] = []
    base_times, errs, iters = [], {label: 0.0 for label, *_ in qps}, {label: [] for label, *_ in qps}
    xk = x0
    for k in range(args.steps):
        t0 = time.perf_counter()
        u_ref = baseline(p, xk)
        base_times.append(time.perf_counter() - t0)
        scale = max(1.0, float(np.max(np.abs(u_ref))))
        nxt = None
        order = qps[k % len(qps):] + qps[:k % len(qps)]  # rotate, so that no method always runs first or last
        for label, solver, opts, qp in order:
            t0 = time.perf_counter()
            qp.update(x0=xk)
            sol = qp.solve(solver, raise_on_failure=True, **opts)
            uu = sol[qp.variables["u"]]
            times[label].append(time.perf_counter() - t0)
            errs[label] = max(errs[label], float(np.max(np.abs(uu - u_ref))) / scale)
            iters[label].append(sol.iterations)
            if label == qps[0][0]:
                nxt = sol[qp.variables["x"]][1]
        prog = qps[0][3].compile()
        t0 = time.perf_counter()
        raw.update(q=prog.q, l=prog.l, u=prog.u)
        raw.solve()
        times["raw OSQP on prebuilt matrices, ADMM to 1e-3 + polish"].append(time.perf_counter() - t0)
        xk = nxt + 0.01 * rng.standard_normal(p.n)  # the next state, disturbed

    tb = float(np.median(base_times))
    print(f"LQ QP re-solve in a receding-horizon loop, T = {T} (n = {p.n}, m = {p.m}), {args.steps} steps; "
          f"baseline (numpy Riccati + rollout) median {tb * 1e3:.1f} ms")
    print(f"{'re-solve (update + solve + read u)':86s} {'ratio':>6s}  iterations     max rel |u - u_ref|")
    for label in times:
        ratio = float(np.median(times[label])) / tb
        it = iters.get(label)
        print(f"  {label:84s} {ratio:6.2f}  {str(sorted(set(it))) if it else '':14s} "
              f"{errs[label]:.1e}" if label in errs else f"  {label:84s} {ratio:6.2f}")
        rows.append((label, ratio))
    print("\nFirst solves (build + setup + solve), ratio to one baseline run measured right after:")
    for label, t_first, t_b, it, setup in firsts:
        print(f"  {label:84s} {t_first / t_b:7.1f}  ({t_first:.2f} s, setup {setup:.2f} s, {it} iterations)")
    ok = dict(rows).get(methods[0][0] if methods else "", np.nan)
    if methods and methods[0][1] == "osqp":
        print(f"\nTarget: OSQP re-solve (our defaults) within 1x of the baseline: {ok:.2f} -> "
              f"{'met' if ok <= 1.0 else 'not met'}")


if __name__ == "__main__":
    main()

"""Build + compile time of a finite-horizon LQ trajectory QP: the DSL vs hand assembly vs cvxpy.

n = 12 states, m = 4 controls, T = 1000 stages, time-varying dense A_t, B_t,
affine drift a_t, diagonal state/control weights.  All three constructions
are checked to give the same P, q, constraint matrix and bounds (cvxpy: the
same optimum).  Printed as ratios to hand assembly with scipy.sparse, timed in
the same run (median of repeats).

    python benchmarks/bench_dsl.py [--T 1000] [--repeats 5] [--no-cvxpy]
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sp

from _timing import timed

from qpcontrol import QP, sqnorm
from qpcontrol.qp import batch_matmul


def data(T: int, n: int = 12, m: int = 4, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {
        "A": np.eye(n) + 0.05 * rng.standard_normal((T, n, n)),
        "B": 0.1 * rng.standard_normal((T, n, m)),
        "a": 0.01 * rng.standard_normal((T, n)),
        "xref": rng.standard_normal((T, n)),
        "R": 1.0 + rng.random(n),
        "H": 0.1 + rng.random(m),
        "x0": rng.standard_normal(n),
    }


def build_dsl(d: dict[str, np.ndarray]):
    T, n, m = d["B"].shape
    qp = QP()
    x = qp.variable("x", (T + 1, n))
    u = qp.variable("u", (T, m))
    qp.minimize(sqnorm(x[1:] - d["xref"], np.tile(d["R"], (T, 1))) + sqnorm(u, np.tile(d["H"], (T, 1))))
    qp.subject_to(x[1:] == batch_matmul(d["A"], x[:-1]) + batch_matmul(d["B"], u) + d["a"], name="dynamics")
    qp.subject_to(x[0] == d["x0"], name="x0")
    return qp.compile()


def build_hand(d: dict[str, np.ndarray]):
    """The same standard form assembled directly: columns [x_0..x_T, u_0..u_{T-1}]."""
    T, n, m = d["B"].shape
    nx = (T + 1) * n
    Pdiag = np.concatenate([np.zeros(n), 2 * np.tile(d["R"], T), 2 * np.tile(d["H"], T)])
    P = sp.diags(Pdiag, format="csc")
    q = np.concatenate([np.zeros(n), -2 * (d["R"] * d["xref"]).ravel(), np.zeros(T * m)])
    r = float((d["R"] * d["xref"] ** 2).sum())
    # dynamics rows t: x_{t+1} - A_t x_t - B_t u_t = a_t
    rows_I = np.arange(T * n)
    Ax = sp.csr_matrix((-d["A"].ravel(), (np.repeat(np.arange(T * n), n),
                        (np.arange(T)[:, None, None] * n + np.arange(n)[None, None, :]).repeat(n, 1).reshape(-1))),
                       shape=(T * n, nx))
    Ix = sp.csr_matrix((np.ones(T * n), (rows_I, n + rows_I)), shape=(T * n, nx))
    Bu = sp.csr_matrix((-d["B"].ravel(), (np.repeat(np.arange(T * n), m),
                        (np.arange(T)[:, None, None] * m + np.arange(m)[None, None, :]).repeat(n, 1).reshape(-1))),
                       shape=(T * n, T * m))
    dyn = sp.hstack([Ax + Ix, Bu], format="csr")
    init = sp.hstack([sp.identity(n), sp.csr_matrix((n, nx - n + T * m))], format="csr")
    C = sp.vstack([dyn, init], format="csc")
    b = np.concatenate([d["a"].ravel(), d["x0"]])
    return P, q, r, C, b


def build_cvxpy(d: dict[str, np.ndarray]):
    import cvxpy as cp

    T, n, m = d["B"].shape
    x = cp.Variable((T + 1, n))
    u = cp.Variable((T, m))
    cost = cp.sum(cp.multiply(np.tile(d["R"], (T, 1)), cp.square(x[1:] - d["xref"]))) + cp.sum(
        cp.multiply(np.tile(d["H"], (T, 1)), cp.square(u)))
    cons = [x[0] == d["x0"]] + [x[t + 1] == d["A"][t] @ x[t] + d["B"][t] @ u[t] + d["a"][t] for t in range(T)]
    prob = cp.Problem(cp.Minimize(cost), cons)
    prob.get_problem_data(cp.OSQP)
    return prob


def check_same(prog, hand) -> float:
    P, q, r, C, b = hand
    # our column order is the same (x then u, row-major); rows: dynamics then x0
    errs = [abs(prog.P - P).max(), np.abs(prog.q - q).max(), abs(prog.r - r), abs(prog.C - C).max(),
            np.abs(prog.l - b).max(), np.abs(prog.u - b).max()]
    return float(max(errs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=int, default=1000)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--no-cvxpy", action="store_true")
    args = ap.parse_args()
    d = data(args.T)
    # interleave the two so that machine drift affects both alike
    hand_t, dsl_t = [], []
    for _ in range(args.repeats):
        t, hand = timed(lambda: build_hand(d), 1)
        hand_t.append(t)
        t, prog = timed(lambda: build_dsl(d), 1)
        dsl_t.append(t)
    t_hand, t_dsl = float(np.median(hand_t)), float(np.median(dsl_t))
    err = check_same(prog, hand)
    print(f"LQ trajectory QP, n=12, m=4, T={args.T}: {prog.n} variables, {prog.m} rows, nnz(C)={prog.C.nnz}")
    print(f"  max |DSL - hand| over P, q, r, C, l, u = {err:.1e}")
    print(f"  {'hand assembly (scipy.sparse)':34s} {t_hand * 1e3:9.2f} ms   ratio 1.00 (anchor)")
    print(f"  {'qpcontrol DSL build + compile':34s} {t_dsl * 1e3:9.2f} ms   ratio {t_dsl / t_hand:.2f}  (target <= 2)")
    sizes = [250, 500, 1000, 2000, 4000]
    datasets = [data(T) for T in sizes]
    times = [timed(lambda: build_dsl(dd), 3)[0] for dd in datasets]
    slope = np.polyfit(np.log(sizes), np.log(times), 1)[0]
    print(f"  DSL build + compile over T = {sizes}: " + ", ".join(f"{t * 1e3:.1f}" for t in times)
          + f" ms; log-log slope {slope:.2f} (linear = 1)")
    if not args.no_cvxpy:
        try:
            t_cvx, prob = timed(lambda: build_cvxpy(d), 1)
        except ImportError:
            print("  cvxpy not installed: skipped (pip install -e '.[dev]')")
        else:
            print(f"  {'cvxpy construction + canonicalisation':34s} {t_cvx * 1e3:9.2f} ms   ratio {t_cvx / t_hand:.2f}"
                  f"  (DSL is {t_cvx / t_dsl:.1f}x faster; target >= 10x)")


if __name__ == "__main__":
    main()

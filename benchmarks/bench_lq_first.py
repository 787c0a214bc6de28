"""The DSL's first solve of the LQ QP against Riccati and a hand-built OSQP, and its re-solve (issue 19).

One run measures, on the six-mass chain of ``bench_lqg.py`` (n = 12, m = 4, T = 1000 by default):

- the anchor: the straightforward numpy Riccati backward pass + rollout (``bench_lqg.baseline``);
- a hand-built OSQP: ``P``, ``q``, ``A``, ``l``, ``u`` of the same QP (stage-wise columns
  ``x0 u0 x1 ... xT``, rows ``[gap_0, x_0 = x̂_0, gap_1, ...]``) built directly with numpy index
  arithmetic and ``scipy.sparse``, then ``osqp.OSQP().setup(...)`` + ``solve()`` at the settings
  our default resolves to (:func:`qpcontrol.solvers.osqp_.resolved`), and reading ``u``;
- the DSL: ``build_lq_qp(p, x0)`` + ``qp.solve("osqp")`` + ``sol[u]``, the build included.

The three run in rotating order in each round, each started with the previous answer released and
no garbage pending (``gc.collect()`` before the clock starts); ratios are medians over the rounds of
per-round ratios (wall time; the CPU time of the process is printed beside it).  The DSL's time is split
into build, compile, our solver adapter (standard form -> OSQP's form, result), OSQP's setup,
OSQP's solve and our certificate (residuals), measured by wrapping those functions in a second
pass.  Before timing, the hand-built matrices are checked equal to the DSL's and both answers
against Riccati's controls.

The re-solve: a receding-horizon sequence of initial states (the Riccati trajectory's ``x_1`` plus
a disturbance, made before the clock starts), each step ``qp.update(x0=...)`` + ``qp.solve("osqp")``
+ ``sol[u]`` against the hand-built solver's ``update(l=..., u=...)`` (a new ``x0`` moves only the
sides) + ``solve()`` + reading ``u``, alternated.  Its split, in a second pass: our update (validation
and the new parameter values), the replay of the numbers, our adapter (the OSQP session's checks, the
vectors handed over, the start point), OSQP's ``update``, OSQP's ``solve``, our certificate (residuals
and forward error) and the rest (the ``Solution``, its evaluator and ``sol[u]``).

    python benchmarks/bench_lq_first.py [--T 1000] [--rounds 7] [--steps 20]
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import sys
import time
from collections import defaultdict
from typing import Any, Callable, Iterator

import numpy as np
import scipy.sparse as sp

from bench_lqg import baseline, problem

import qpcontrol.solvers as solvers_layer
from qpcontrol import LQProblem, build_lq_qp
from qpcontrol.solvers import osqp_ as osqp_adapter
from qpcontrol.solvers.registry import get_solver, merge_settings


def hand_matrices(p: LQProblem, x0: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray]:
    """``(P upper, q, A, b)`` of the LQ QP in the stage-wise layout, ``l = u = b``, built directly.

    Columns ``x_t`` at ``t (n + m)``, ``u_t`` at ``t (n + m) + n``; the objective
    ``sum x'R x - 2 r'x + sum u'H u`` is ``1/2 z'Pz + q'z`` with ``P = blockdiag(2R_0, 2H_0, ..., 2R_T)``
    (the blocks' nonzero entries, upper triangle); rows ``[A_0 x_0 + B_0 u_0 - x_1 = -a_0, x_0 = x̂_0,
    A_t x_t + B_t u_t - x_{t+1} = -a_t (t >= 1)]``.
    """
    T, n, m = p.T, p.n, p.m
    s = n + m
    N = T * s + n
    # P: the upper triangles of the blocks, as COO triplets
    R = np.asarray(p.R)
    H = np.asarray(p.H)
    tr, ir, jr = np.nonzero(np.triu(R))
    th, ih, jh = np.nonzero(np.triu(H))
    rows = np.concatenate([tr * s + ir, th * s + n + ih])
    cols = np.concatenate([tr * s + jr, th * s + n + jh])
    vals = np.concatenate([2.0 * R[tr, ir, jr], 2.0 * H[th, ih, jh]])
    Pu = sp.csc_matrix((vals, (rows, cols)), shape=(N, N))
    q = np.zeros(N)
    q.reshape(-1)[: T * s].reshape(T, s)[:, :n] = -2.0 * np.asarray(p.r)[:T]
    q[T * s:] = -2.0 * np.asarray(p.r)[T]
    # A: per stage t, the row block of gap_t ([A_t  B_t  -I] on columns x_t, u_t, x_{t+1})
    row_of = np.where(np.arange(T) == 0, 0, n * (np.arange(T) + 1))  # gap_0 first, then x0, then gap_1 ...
    blk = np.concatenate([np.asarray(p.A), np.asarray(p.B), -np.broadcast_to(np.eye(n), (T, n, n))], axis=2)
    col_of = np.concatenate([np.arange(s), s + np.arange(n)])  # columns of [x_t u_t x_{t+1}] from t s
    keep = blk != 0
    t_i, i_i, j_i = np.nonzero(keep)
    ar = np.concatenate([row_of[t_i] + i_i, n + np.arange(n)])
    ac = np.concatenate([t_i * s + col_of[j_i], np.arange(n)])
    av = np.concatenate([blk[keep], np.ones(n)])
    A = sp.csc_matrix((av, (ar, ac)), shape=(T * n + n, N))
    b = np.empty(T * n + n)
    a = np.asarray(p.a)
    b[:n] = -a[0]
    b[n:2 * n] = x0
    b[2 * n:] = -a[1:].ravel()
    return Pu, q, A, b


def hand_first(p: LQProblem, x0: np.ndarray, settings: dict[str, Any]) -> tuple[Any, np.ndarray, dict]:
    """Build, set up and solve the hand-built OSQP; ``(solver, u, data)``."""
    import osqp

    Pu, q, A, b = hand_matrices(p, x0)
    m = osqp.OSQP()
    m.setup(Pu, q, A, b, b, **settings)
    res = m.solve(raise_error=False)
    s = p.n + p.m
    u = res.x[: p.T * s].reshape(p.T, s)[:, p.n:].copy()
    return m, u, {"q": q, "b": b, "Pu": Pu, "A": A, "status": res.info.status, "iter": res.info.iter}


def hand_resolve(m: Any, p: LQProblem, data: dict, x0: np.ndarray) -> np.ndarray:
    """The hand-built re-solve after a new initial state: new ``l = u`` (``q`` unchanged), update, solve, read ``u``."""
    b = data["b"].copy()
    b[p.n:2 * p.n] = x0
    m.update(l=b, u=b)
    res = m.solve(raise_error=False)
    s = p.n + p.m
    return res.x[: p.T * s].reshape(p.T, s)[:, p.n:].copy()


def dsl_first(p: LQProblem, x0: np.ndarray) -> tuple[Any, np.ndarray, Any]:
    qp = build_lq_qp(p, x0)
    sol = qp.solve("osqp")
    return qp, sol[qp.variables["u"]], sol


@contextlib.contextmanager
def split_timers(acc: dict[str, float], extra: tuple[tuple[Any, str, str], ...] = ()) -> Iterator[None]:
    """Wrap OSQP's setup and solve, our certificate and ``extra`` (``(owner, name, label)``); times into ``acc``.

    An inner wrapped call's time is taken out of the outer one's.
    """
    import osqp

    targets = [(osqp.OSQP, "setup", "OSQP setup"), (osqp.OSQP, "solve", "OSQP solve"),
               (osqp_adapter, "certificate", "certificate"), (solvers_layer, "residuals", "certificate"),
               (solvers_layer, "forward_error", "certificate"), (sys.modules[__name__], "hand_matrices", "build"),
               *extra]
    saved = []
    inner = [0.0]  # time of the wrapped calls made inside the current one
    for owner, name, label in targets:
        fn = getattr(owner, name, None)
        if fn is None:  # not in this version of the code (a before/after run on an older tree)
            continue
        saved.append((owner, name, fn))

        def wrapper(*a: Any, _fn: Callable = fn, _label: str = label, **k: Any) -> Any:
            outer, inner[0] = inner[0], 0.0
            t0 = time.perf_counter()
            try:
                return _fn(*a, **k)
            finally:
                took = time.perf_counter() - t0
                acc[_label] += took - inner[0]
                inner[0] = outer + took

        setattr(owner, name, wrapper)
    try:
        yield
    finally:
        for owner, name, fn in saved:
            setattr(owner, name, fn)


def _timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    """Wall and process CPU time of ``fn()``, started with no garbage pending (collected before the clock starts)."""
    gc.collect()
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    p, x0 = problem(args.T), np.zeros(12)
    info = get_solver("osqp")
    prog0 = build_lq_qp(p, x0).compile()
    settings, staged = osqp_adapter.resolved(merge_settings(info.defaults, {}), prog0)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"LQ QP, n = {p.n}, m = {p.m}, T = {p.T}: {prog0.n} variables, {prog0.m} rows, nnz(C) = {prog0.C.nnz}; "
          f"OSQP settings (ours resolved, the hand-built's too): {settings}; certified at {staged}")

    # the same matrices, the same answers
    Pu, q, A, b = hand_matrices(p, x0)
    Pu_d, q_d, A_d, l_d, u_d = osqp_adapter.osqp_form(prog0)
    diff = max(abs(Pu - Pu_d).max(), np.abs(q - q_d).max(), abs(A - A_d).max(), np.abs(b - l_d).max(),
               np.abs(b - u_d).max())
    assert Pu.nnz == Pu_d.nnz and A.nnz == A_d.nnz and diff == 0.0, (Pu.nnz, Pu_d.nnz, A.nnz, A_d.nnz, diff)
    u_ref = baseline(p, x0)
    scale = max(1.0, float(np.max(np.abs(u_ref))))
    _, u_h, hd = hand_first(p, x0, settings)
    _, u_q, sol = dsl_first(p, x0)
    err_h, err_q = (float(np.max(np.abs(u - u_ref))) / scale for u in (u_h, u_q))
    print(f"  hand-built and DSL matrices identical (nnz P {Pu.nnz}, A {A.nnz}); max rel |u - u_riccati|: "
          f"hand {err_h:.1e} ({hd['status']}, {hd['iter']} it), DSL {err_q:.1e} ({sol.status}, {sol.iterations} it)")
    assert err_h < 1e-6 and err_q < 1e-8

    # first solves, rotating order
    methods: dict[str, Callable[[], Any]] = {
        "riccati": lambda: baseline(p, x0),
        "hand": lambda: hand_first(p, x0, settings),
        "dsl": lambda: dsl_first(p, x0),
    }
    wall: dict[str, list[float]] = defaultdict(list)
    cpu: dict[str, list[float]] = defaultdict(list)
    names = list(methods)
    for k in range(args.rounds):
        for name in names[k % 3:] + names[: k % 3]:
            w, c, _ = _timed(methods[name])
            del _  # the previous answer (its solver's workspace) is not kept alive into the next timing
            wall[name].append(w)
            cpu[name].append(c)

    def ratio(d: dict[str, list[float]], a: str, b: str) -> float:
        return float(np.median(np.array(d[a]) / np.array(d[b])))

    print(f"\nfirst solve, {args.rounds} rounds (median of per-round ratios; wall / process CPU)")
    for name, label in (("riccati", "straightforward numpy Riccati + rollout"),
                        ("hand", "hand-built OSQP: build + setup + solve + read u"),
                        ("dsl", "DSL: build_lq_qp + qp.solve('osqp') + sol[u]")):
        print(f"  {label:52s} {np.median(wall[name]) * 1e3:8.1f} ms  / Riccati {ratio(wall, name, 'riccati'):5.2f} "
              f"(cpu {ratio(cpu, name, 'riccati'):5.2f})  / hand {ratio(wall, name, 'hand'):5.2f} "
              f"(cpu {ratio(cpu, name, 'hand'):5.2f})")
    print("  targets: DSL <= 2.5 x Riccati, <= 1.2 x hand-built")

    # the split, in a second pass (wrapping costs a few microseconds a call)
    parts: dict[str, list[float]] = defaultdict(list)
    hparts: dict[str, list[float]] = defaultdict(list)
    for _ in range(args.rounds):
        acc: dict[str, float] = defaultdict(float)
        qp = sol = out = None  # nothing of the previous round alive into this one's timing
        gc.collect()
        with split_timers(acc):
            t0 = time.perf_counter()
            qp = build_lq_qp(p, x0)
            t1 = time.perf_counter()
            qp.compile()
            t2 = time.perf_counter()
            sol = qp.solve("osqp")
            sol[qp.variables["u"]]
            t3 = time.perf_counter()
        parts["build"].append(t1 - t0)
        parts["compile"].append(t2 - t1)
        for key in ("OSQP setup", "OSQP solve", "certificate"):
            parts[key].append(acc[key])
        parts["adapter + Solution (the rest)"].append(t3 - t2 - sum(acc.values()))
        parts["total"].append(t3 - t0)
        acc = defaultdict(float)
        qp = sol = None
        gc.collect()
        with split_timers(acc):
            t0 = time.perf_counter()
            out = hand_first(p, x0, settings)
            t1 = time.perf_counter()
        del out  # released after the clock stops, as the DSL's answer is
        for key in ("build", "OSQP setup", "OSQP solve"):
            hparts[key].append(acc[key])
        hparts["adapter + Solution (the rest)"].append(t1 - t0 - sum(acc.values()))
        hparts["total"].append(t1 - t0)
    print("\nsplit (medians, ms; the rest of the hand-built: OSQP() and reading u): part | DSL | hand-built")
    for key in ("build", "compile", "adapter + Solution (the rest)", "OSQP setup", "OSQP solve", "certificate",
                "total"):
        h = f"{np.median(hparts[key]) * 1e3:8.2f}" if key in hparts else "       -"
        print(f"  {key:32s} {np.median(parts[key]) * 1e3:8.2f} {h}")

    # re-solve after update(x0)
    qp, _, _ = dsl_first(p, x0)
    m, _, hd = hand_first(p, x0, settings)
    rng = np.random.default_rng(0)
    xs, xk = [], x0
    for _ in range(args.steps):
        xk = riccati_next(p, xk) + 0.01 * rng.standard_normal(p.n)
        xs.append(xk)
    uvar = qp.variables["u"]
    rw: dict[str, list[float]] = defaultdict(list)
    rc: dict[str, list[float]] = defaultdict(list)
    errs = {"dsl": 0.0, "hand": 0.0}
    for k, xk in enumerate(xs):
        u_ref = baseline(p, xk)
        scale = max(1.0, float(np.max(np.abs(u_ref))))

        def dsl_step(xk: np.ndarray = xk) -> np.ndarray:
            qp.update(x0=xk)
            return qp.solve("osqp")[uvar]

        steps = {"dsl": dsl_step, "hand": lambda xk=xk: hand_resolve(m, p, hd, xk)}
        for name in (("dsl", "hand") if k % 2 == 0 else ("hand", "dsl")):
            w, c, u = _timed(steps[name])
            rw[name].append(w)
            rc[name].append(c)
            errs[name] = max(errs[name], float(np.max(np.abs(u - u_ref))) / scale)
    print(f"\nre-solve after update(x0), {args.steps} steps alternated (medians)")
    print(f"  hand-built update(l, u) + solve + read u      {np.median(rw['hand']) * 1e3:8.2f} ms  "
          f"max rel |u - u_riccati| {errs['hand']:.1e}")
    print(f"  DSL qp.update(x0) + qp.solve + sol[u]         {np.median(rw['dsl']) * 1e3:8.2f} ms  "
          f"max rel |u - u_riccati| {errs['dsl']:.1e}")
    print(f"  DSL / hand: {ratio(rw, 'dsl', 'hand'):.3f} (cpu {ratio(rc, 'dsl', 'hand'):.3f})  (target <= 1.0)")
    resolve_split(qp, m, p, hd, xs)
    print(f"load average {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


def resolve_split(qp: Any, m: Any, p: LQProblem, hd: dict, xs: list[np.ndarray]) -> None:
    """The re-solve's split (second pass over the same states, alternated): medians in ms, DSL and hand-built."""
    import osqp

    from qpcontrol.qp.builder import QP
    from qpcontrol.qp.replay import Replay

    extra = ((QP, "update", "update (validation, values)"), (Replay, "program", "replay (the numbers)"),
             (osqp_adapter, "solve", "adapter (session, vectors, start)"), (osqp.OSQP, "update", "OSQP update"),
             (osqp.OSQP, "warm_start", "OSQP warm_start"))
    uvar = qp.variables["u"]
    parts: dict[str, list[float]] = defaultdict(list)
    hparts: dict[str, list[float]] = defaultdict(list)
    for k, xk in enumerate(xs):
        for name in (("dsl", "hand") if k % 2 == 0 else ("hand", "dsl")):
            acc: dict[str, float] = defaultdict(float)
            gc.collect()
            with split_timers(acc, extra):
                t0 = time.perf_counter()
                if name == "dsl":
                    qp.update(x0=xk)
                    qp.solve("osqp")[uvar]
                else:
                    hand_resolve(m, p, hd, xk)
                total = time.perf_counter() - t0
            rec = parts if name == "dsl" else hparts
            for key, v in acc.items():
                rec[key].append(v)
            rec["the rest (Solution, evaluator, sol[u]; hand: b, reading u)"].append(total - sum(acc.values()))
            rec["total"].append(total)
    print("\nre-solve split (medians, ms; each part without the wrapped parts inside it): part | DSL | hand-built")
    keys = [e[2] for e in extra] + ["OSQP solve", "certificate",
                                    "the rest (Solution, evaluator, sol[u]; hand: b, reading u)", "total"]
    for key in keys:
        cell = [f"{np.median(d[key]) * 1e3:8.3f}" if d.get(key) else "       -" for d in (parts, hparts)]
        print(f"  {key:58s} {cell[0]} {cell[1]}")


def riccati_next(p: LQProblem, x0: np.ndarray) -> np.ndarray:
    """``x_1`` of the optimal trajectory from ``x0`` (the next state of a receding-horizon loop)."""
    from qpcontrol import riccati, rollout

    return rollout(p, x0, riccati(p, backend="numpy"), backend="numpy").x[1]


if __name__ == "__main__":
    main()

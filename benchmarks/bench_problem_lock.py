"""What the problem's lock costs (``qpcontrol.qp.guard``): each locked method against its bare body, interleaved.

Every public method of :class:`~qpcontrol.QP` holds the problem's re-entrant lock; ``functools.wraps`` keeps the
bare body as ``__wrapped__``.  On a 6-variable DAQP problem, ``update`` and ``solve`` are timed both ways in
alternating batches (the machine's load hits both alike); the report is the medians and their ratio.

    python benchmarks/bench_problem_lock.py [--repeats 9]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from qpcontrol import QP, sqnorm


def _per_call(f, n: int) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    qp = QP()
    x = qp.variable("x", 6, lb=-1, ub=1)
    t = qp.parameter("t", 6, np.zeros(6))
    qp.minimize(sqnorm(rng.standard_normal((6, 6)) @ x - t))
    qp.solve("daqp")
    qp.update(t=np.ones(6))
    qp.solve("daqp")
    v = np.ones(6)
    cases = {
        "update": (lambda: QP.update(qp, t=v), lambda: QP.update.__wrapped__(qp, t=v), 400),
        "solve": (lambda: QP.solve(qp, "daqp"), lambda: QP.solve.__wrapped__(qp, "daqp"), 100),
    }
    for name, (locked, bare, n) in cases.items():
        a, b = [], []
        for _ in range(args.repeats):
            a.append(_per_call(locked, n))
            b.append(_per_call(bare, n))
        ma, mb = float(np.median(a)) * 1e6, float(np.median(b)) * 1e6
        print(f"qp.{name:7s} locked {ma:9.2f} us   bare {mb:9.2f} us   ratio {ma / mb:.3f}   (medians of "
              f"{args.repeats} x {n} calls)")


if __name__ == "__main__":
    main()

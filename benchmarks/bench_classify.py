"""The LP classification of a failed solve (issue: classify) against the solve it follows.

For each horizon ``T`` the LQ QP of ``tests/laws/lqg`` (``random_problem``: n = 12, m = 4, time-varying
``A_t, B_t``, every third state weight zero; equality rows only) is built once, then timed:

- the anchor: ``solve(prog, "osqp")`` (the solve a classification would follow), median of ``--repeats``;
- ``is_feasible(prog)`` and ``has_descent_ray(prog)`` of :mod:`qpcontrol.solvers.classify`;
- with ``--before FILE``, the same two functions of another version of that module (for example
  ``git show eb60727:src/qpcontrol/solvers/classify.py > /tmp/classify_before.py``), loaded from the file.

Each size runs in its own process (``--one T``), so that a crash of HiGHS in one size is reported as that
size's result ("crashed, signal N") and not the end of the run.  Ratios are to the anchor of the same process.

    python benchmarks/bench_classify.py [--T 100 400 1000 1700] [--repeats 3] [--before FILE]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from _timing import timed

HERE = Path(__file__).resolve().parent


def _module(path: str) -> Any:
    spec = importlib.util.spec_from_file_location("qpcontrol.solvers._classify_before", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def one(T: int, repeats: int, before: str | None) -> dict[str, Any]:
    """Time the anchor and the LPs at horizon ``T`` in this process."""
    sys.path.insert(0, str(HERE.parent))
    from tests.laws.lqg.problems import random_problem

    from qpcontrol import build_lq_qp, solvers
    from qpcontrol.solvers import classify

    rng = np.random.default_rng(0)
    prog = build_lq_qp(random_problem(rng, n=12, m=4, T=T), rng.standard_normal(12)).compile()
    anchor, sol = timed(lambda: solvers.solve(prog, "osqp"), repeats)
    out: dict[str, Any] = {"T": T, "size": prog.n + prog.m, "anchor": anchor, "anchor_status": str(sol.status)}
    mods = [("after", classify)] + ([("before", _module(before))] if before else [])
    for label, mod in mods:
        for name in ("is_feasible", "has_descent_ray"):
            t0 = time.perf_counter()
            verdict = getattr(mod, name)(prog)
            out[f"{label}.{name}"] = (time.perf_counter() - t0, verdict)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--T", type=int, nargs="+", default=[100, 400, 1000, 1700])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--before", default=None, help="another classify.py to time beside this one")
    ap.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one is not None:
        print(json.dumps(one(args.one, args.repeats, args.before)))
        return
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")
    for T in args.T:
        cmd = [sys.executable, __file__, "--one", str(T), "--repeats", str(args.repeats)]
        cmd += ["--before", args.before] if args.before else []
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            print(f"T = {T}: crashed (return code {run.returncode}); {run.stderr.strip().splitlines()[-1:]}")
            continue
        r = json.loads(run.stdout.strip().splitlines()[-1])
        row = [f"T = {T:5d}, n + m = {r['size']:6d}: osqp {r['anchor']:.3f} s ({r['anchor_status']})"]
        for key, (t, verdict) in ((k, v) for k, v in r.items() if "." in k):
            row.append(f"{key} {t:.3f} s = {t / r['anchor']:.2f}x ({verdict})")
        print("; ".join(row), flush=True)


if __name__ == "__main__":
    main()

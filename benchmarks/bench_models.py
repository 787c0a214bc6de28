"""Robot models from URDF files: build time, and evaluation through ``Function.buffer()`` against the Panda of bf54039.

Anchors measured in the same run: the mass matrix ``M`` and the bias ``F`` of the Panda as it was built at commit
bf54039 (hand-written parameters and model, before it became an instance of ``from_urdf``), loaded from their
serialized CasADi functions (``benchmarks/data/panda_bf54039_*.casadi``).  Against them, interleaved in rounds:

* ``Panda()`` now (the shipped tree through ``describe_chain`` and the same recursions);
* ``from_urdf`` of example-robot-data's ``panda.urdf`` (tip ``panda_link8``) and of other arms there, where installed;
* ``from_urdf`` of our six-joint arm with a prismatic joint (``problems/robots/six_link_prismatic.urdf``).

Each evaluation: ``run()`` of a ``Function.buffer()`` bound once to preallocated numpy arrays, the median over
``--calls`` calls per round at one state, the median over ``--rounds`` rounds in a shuffled order.  The build
time is the median of ``--builds`` calls of ``from_urdf`` on the 7-joint panda.urdf (parse, reduction, CasADi
graphs; the issue's target is 0.5 s).  Every model's M and F are first checked equal to the anchor's (Panda) or
finite (the others).

    python benchmarks/bench_models.py [--calls 20000] [--rounds 7] [--builds 10]
"""

from __future__ import annotations

import argparse
import importlib.metadata
import random
import time
from pathlib import Path

import casadi as ca
import numpy as np

from qpcontrol.models import Panda, from_urdf

HERE = Path(__file__).resolve().parent
ERD = "cmeel.prefix/share/example-robot-data/robots"
OTHERS = {"ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0"), "xarm7": ("xarm_description/urdf/xarm7.urdf", None),
          "kinova": ("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector")}


def _erd(relative: str) -> Path | None:
    try:
        path = Path(str(importlib.metadata.distribution("example-robot-data").locate_file(ERD))) / relative
    except importlib.metadata.PackageNotFoundError:
        return None
    return path if path.is_file() else None


def _bound(f: ca.Function, args: list[np.ndarray]):
    """``run`` of ``f.buffer()`` bound to ``args`` and a preallocated output, with everything it points into."""
    out = np.zeros(f.numel_out(0))
    fb, run = f.buffer()
    for i, a in enumerate(args):
        fb.set_arg(i, memoryview(a))
    fb.set_res(0, memoryview(out))
    return run, out, (f, fb, args)  # the buffer holds raw pointers: keep the function and the arrays alive


def _per_call(run, calls: int) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        run()
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000)
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--builds", type=int, default=10)
    args = ap.parse_args()

    models: dict[str, tuple[ca.Function, ca.Function]] = {
        "bf54039 Panda (anchor)": tuple(ca.Function.load(str(HERE / "data" / f"panda_bf54039_{k}.casadi"))
                                        for k in ("mass_matrix", "bias")),
        "Panda()": (Panda().mass_matrix, Panda().bias),
    }
    panda_urdf = _erd("panda_description/urdf/panda.urdf")
    if panda_urdf is not None:
        arm = from_urdf(panda_urdf, tip="panda_link8")
        models["from_urdf(panda.urdf)"] = (arm.mass_matrix, arm.bias)
    for name, (rel, tip) in OTHERS.items():
        path = _erd(rel)
        if path is not None:
            arm = from_urdf(path, tip=tip)
            models[f"from_urdf({name}, n={arm.n})"] = (arm.mass_matrix, arm.bias)
    six = from_urdf(HERE.parent / "problems" / "robots" / "six_link_prismatic.urdf", tip="tool")
    models["from_urdf(six_link_prismatic)"] = (six.mass_matrix, six.bias)

    rng = np.random.default_rng(0)
    bound = {}
    for label, (M, F) in models.items():
        n = M.numel_in(0)
        q, qd = np.ascontiguousarray(rng.uniform(-1, 1, n)), np.ascontiguousarray(rng.uniform(-1, 1, n))
        bound[(label, "M")] = _bound(M, [q])
        bound[(label, "F")] = _bound(F, [q, qd])
        for key in ("M", "F"):
            run, out, _ = bound[(label, key)]
            run()
            assert np.all(np.isfinite(out)), label
    anchor, now = "bf54039 Panda (anchor)", "Panda()"
    for key in ("M", "F"):  # same state for the anchor and the Panda: the same numbers
        q = np.ascontiguousarray(np.linspace(-0.5, 0.5, 7))
        qd = np.ascontiguousarray(np.linspace(0.3, -0.3, 7))
        outs = []
        for label in (anchor, now):
            f = models[label][0 if key == "M" else 1]
            outs.append(np.array(f(q) if key == "M" else f(q, qd)))
        np.testing.assert_allclose(outs[1], outs[0], rtol=1e-14, atol=1e-14 * max(1.0, np.abs(outs[0]).max()))

    times: dict[tuple[str, str], list[float]] = {k: [] for k in bound}
    order = list(bound)
    for _ in range(args.rounds):
        random.Random(len(times[order[0]])).shuffle(order)
        for k in order:
            times[k].append(_per_call(bound[k][0], args.calls))
    med = {k: float(np.median(v)) for k, v in times.items()}

    build = []
    if panda_urdf is not None:
        for _ in range(args.builds):
            t0 = time.perf_counter()
            from_urdf(panda_urdf, tip="panda_link8")
            build.append(time.perf_counter() - t0)

    print(f"Function.buffer() run(), median of {args.rounds} rounds x {args.calls} calls [us]; ratio to the "
          "bf54039 Panda in the same run")
    print(f"{'model':34s} {'M [us]':>8s} {'ratio':>6s} {'F [us]':>8s} {'ratio':>6s}  (spread M, F: min-max us)")
    for label in models:
        m, f = med[(label, "M")], med[(label, "F")]
        sm, sf = times[(label, "M")], times[(label, "F")]
        print(f"{label:34s} {m:8.2f} {m / med[(anchor, 'M')]:6.2f} {f:8.2f} {f / med[(anchor, 'F')]:6.2f}  "
              f"({min(sm):.2f}-{max(sm):.2f}, {min(sf):.2f}-{max(sf):.2f})")
    if build:
        print(f"from_urdf(panda.urdf) build: median {1e3 * np.median(build):.1f} ms, max {1e3 * max(build):.1f} ms "
              f"over {len(build)} builds (target 500 ms)")


if __name__ == "__main__":
    main()

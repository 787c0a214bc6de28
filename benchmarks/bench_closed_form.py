"""The closed-form IK laws against the arithmetic floor: ratios to a bare ``numpy.linalg.solve`` of the same system.

The step of ``benchmarks/bench_ik.py`` without the kinematics: three tasks of the 7-DoF Panda (flange
position 3 x 7, orientation 3 x 7, posture 7 x 7, eq. 88 of the seed notes), the Jacobians as the
row blocks of one column-major 6 x 7 array (the layout ``Function.buffer()`` leaves them in), fresh
task velocities, constant covariances and ``W``.  For each configuration of a fixed set, in one
interleaved loop:

* ``bare solve``: ``numpy.linalg.solve(A, b)`` of the step's 7 x 7 normal equations (A, b prebuilt), the
  arithmetic floor of the old method (the laws now solve the backward-stable QR of the whitened stack,
  16 x 8 for the three tasks, which costs about the same);
* ``multitask_ik``: ``qpcontrol.multitask_ik(Js, ydots, Cs, W)`` (eq. 89), validation included;
* the same with ``W`` scaled by a factor within round-off of 1, different at every call, so the
  memo of validated weights misses every time (the cost of the first call with new weights);
* ``multitask_ik`` on the position and orientation tasks only (6 rows < 7 joints; the label keeps its old
  name "form 74": since issue 18 every row is the QR of the whitened stack, here 13 x 8, never the
  normal equations);
* ``regularized_ik``: ``qpcontrol.regularized_ik(J, ydot, W, C)`` (eq. 84) on the 6-row pose task;
* ``quadratic_loss_minimizer``: the same data through eq. (69).

Every answer is compared with ``numpy.linalg.lstsq`` of the whitened stacked system (the max relative
difference is printed; the bare solve's too, for scale) before the timing.  Median microseconds
per call over ``--calls`` calls; the ratios are to the bare solve measured in the same run.

    python benchmarks/bench_closed_form.py [--calls 20000] [--configs 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import qpcontrol as qc

C_POS, C_ORI, C_POST = 1e-4 * np.eye(3), 1e-3 * np.eye(3), 1.0 * np.eye(7)  # as in bench_ik.py
W = 1e-3 * np.eye(7)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20000, help="calls per method")
    ap.add_argument("--configs", type=int, default=50)
    args = ap.parse_args()

    rng = np.random.default_rng(8)
    robot = qc.Panda()
    q0 = np.array(robot.q_neutral)
    I7 = np.eye(7)
    Cs = [C_POS, C_ORI, C_POST]
    C6 = np.diag(np.r_[np.diag(C_POS), np.diag(C_ORI)])
    data = []
    for _ in range(args.configs):
        q = q0 + 0.3 * rng.standard_normal(7)
        J = np.asfortranarray(np.asarray(robot.jacobian(q), dtype=float))  # the buffer() layout
        ys = [rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(7)]
        A, b = W.copy(), np.zeros(7)
        for Ji, y, C in zip((J[:3], J[3:], I7), ys, Cs):
            A += Ji.T @ np.linalg.solve(C, Ji)
            b += Ji.T @ np.linalg.solve(C, y)
        A6 = W + J.T @ np.linalg.solve(C6, J)
        b6 = J.T @ np.linalg.solve(C6, np.concatenate(ys[:2]))
        # the reference: least squares on the whitened stack (the covariances and W are diagonal here)
        rows = [J[:3] / np.sqrt(np.diag(C_POS))[:, None], J[3:] / np.sqrt(np.diag(C_ORI))[:, None],
                I7 / np.sqrt(np.diag(C_POST))[:, None], np.sqrt(W)]
        rhs = [ys[0] / np.sqrt(np.diag(C_POS)), ys[1] / np.sqrt(np.diag(C_ORI)), ys[2] / np.sqrt(np.diag(C_POST)),
               np.zeros(7)]
        ref3 = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        ref1 = np.linalg.lstsq(np.vstack(rows[:2] + rows[3:]), np.concatenate(rhs[:2] + rhs[3:]), rcond=None)[0]
        data.append((J, ys, A, b, A6, b6, ref3, ref1))

    fresh = iter(1.0 + 1e-15 * np.arange(1, 10 ** 7))  # W's bytes change, its value (to round-off) does not
    methods = {
        "bare numpy.linalg.solve, 7x7 normal equations": lambda d: np.linalg.solve(d[2], d[3]),
        "multitask_ik (89), 3 tasks": lambda d: qc.multitask_ik([d[0][:3], d[0][3:], I7], d[1], Cs, W),
        "multitask_ik, a new W every call (memo miss)": lambda d: qc.multitask_ik(
            [d[0][:3], d[0][3:], I7], d[1], Cs, W * next(fresh)),
        "multitask_ik, position + orientation (form 74)": lambda d: qc.multitask_ik(
            [d[0][:3], d[0][3:]], d[1][:2], Cs[:2], W),
        "regularized_ik (84), 6-row pose task": lambda d: qc.regularized_ik(d[0], np.concatenate(d[1][:2]), W, C6),
        "quadratic_loss_minimizer (69), same data": lambda d: qc.quadratic_loss_minimizer(
            d[0], np.concatenate(d[1][:2]), W, C6),
    }
    truth = {
        "bare numpy.linalg.solve, 7x7 normal equations": lambda d: d[6],
        "multitask_ik (89), 3 tasks": lambda d: d[6],
        "multitask_ik, a new W every call (memo miss)": lambda d: d[6],
        "multitask_ik, position + orientation (form 74)": lambda d: d[7],
        "regularized_ik (84), 6-row pose task": lambda d: d[7],
        "quadratic_loss_minimizer (69), same data": lambda d: d[7],
    }
    errs = {}
    for name, fn in methods.items():  # check every answer first (and warm every cache)
        errs[name] = max(float(np.max(np.abs(fn(d) - truth[name](d))) / max(1.0, float(np.max(np.abs(truth[name](d))))))
                         for d in data)
    times: dict[str, list[float]] = {name: [] for name in methods}
    perf = time.perf_counter
    for k in range(args.calls):  # interleaved: every method sees the same load
        d = data[k % len(data)]
        for name, fn in methods.items():
            t0 = perf()
            fn(d)
            times[name].append(perf() - t0)
    med = {name: float(np.median(t)) for name, t in times.items()}
    base = med["bare numpy.linalg.solve, 7x7 normal equations"]
    print(f"Closed-form IK laws, Panda Jacobians at {len(data)} configurations, {args.calls} calls each "
          f"(median per call, interleaved)")
    print(f"{'method':50s} {'us/call':>9s} {'/solve':>8s}  max rel diff to lstsq")
    for name in methods:
        print(f"{name:50s} {med[name] * 1e6:9.2f} {med[name] / base:8.2f}  {errs[name]:.1e}")


if __name__ == "__main__":
    main()

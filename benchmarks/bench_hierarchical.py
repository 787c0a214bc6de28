"""One strict-priority IK step of the 7-DoF Panda, three tasks as three levels, kinematics included, in one run.

The levels are the flange position (3 x 7), its orientation (3 x 7) and a posture (7 x 7), highest
priority first; the hard limits are bench_ik's (half the velocity limits, position limits over one
period).  A step evaluates the kinematics and the task velocities in one CasADi call
(``bench_ik.TaskKinematics``) and answers by

* ``hierarchical_loop(..., solver="daqp").step(...)``: DAQP's hierarchical mode in one call, certified
  level by level (the cascade where it is not; the table counts those steps): on this structure two
  CasADi calls around the DAQP call (``_hier_fast``), and the same loop built with ``jit=True`` (its
  CasADi functions as machine code, in the per-user cache);
* ``solve_hierarchical(levels, "daqp")`` per call (the levels built every step), the same route;
* ``solve_hierarchical(levels, "daqp", cascade=True)``: the cascade of level QPs (the reference, and
  the route of issue 19's "today");
* the anchors in the same run: pink's weighted step on the same tasks and limits (``bench_ik``'s
  setup, DAQP inside), the closed form (89) ``multitask_ik`` (weighted, not prioritised).

Every answer of the fast routes is checked against the cascade's on the same configurations before
any time is taken.  Median microseconds per step over the same configurations, in interleaved
rounds; then the per-step latency (p50 / p99 / max) of 10 000 consecutive ``loop.step`` calls of a
closed loop whose target switches every 250 steps (so the limits keep binding).  Targets are ratios
in this run.

    python benchmarks/bench_hierarchical.py [--steps 100] [--repeats 10] [--budget 3] [--latency 10000] [--no-pink]
    python benchmarks/bench_hierarchical.py --breakdown 4000   # where a step's time goes, piece by piece
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

import qpcontrol as qc
from bench_ik import C_ORI, C_POS, C_POST, DT, W, Targets, TaskKinematics, Timer, panda_case, pink_stepper, rot
from qpcontrol.laws.ik.hierarchical_loop import hierarchical_loop
from qpcontrol.tolerances import HIGH

LIM_SCALE = 0.5  # the velocity box is half the Panda's limits, as in bench_ik


def levels_at(tk: TaskKinematics) -> list[qc.HierarchyLevel]:
    """The three levels at the task kinematics' current state."""
    return [qc.HierarchyLevel(J=tk.J[:3], target=tk.yp, name="position"),
            qc.HierarchyLevel(J=tk.J[3:], target=tk.yo, name="orientation"),
            qc.HierarchyLevel(J=np.eye(7), target=tk.yq, name="posture")]


def values_at(tk: TaskKinematics, q: np.ndarray | None) -> dict[str, np.ndarray]:
    """``loop.step`` values at the task kinematics' current state (``q`` for position limits)."""
    out = dict(J0=tk.J[:3], J1=tk.J[3:], target0=tk.yp, target1=tk.yo, target2=tk.yq)
    if q is not None:
        out["q"] = q
    return out


def closed_loop(robot: qc.Panda, tk: TaskKinematics, targets: list[Targets], lim: qc.JointLimits | None,
                steps: int, switch: int, jit: bool = False
                ) -> tuple[np.ndarray, np.ndarray, dict[str, int], dict[str, Any], np.ndarray]:
    """A closed loop on ``loop.step``: ``(configurations, per-step seconds, path counts, loop.info, general)``.

    ``general[k]``: step ``k`` went to the general route (read from ``loop.info`` after the timed span).
    """
    q = np.array(robot.q_neutral)
    tk.retarget(targets[0])
    tk(q)
    loop = hierarchical_loop(levels_at(tk), "daqp", limits=lim, q=q if lim is not None else None, jit=jit)
    qs, times, paths, general = [], [], {}, []
    seen = loop.info["general_steps"]
    clock = time.perf_counter
    for k in range(steps):
        if k % switch == 0:
            tk.retarget(targets[(k // switch) % len(targets)])
        qs.append(q.copy())
        t0 = clock()
        tk(q)
        sol = loop.step(**values_at(tk, q if lim is not None else None))
        t1 = clock()
        times.append(t1 - t0)
        now = loop.info["general_steps"]
        general.append(now > seen)
        seen = now
        key = sol.path.split("(")[0]
        paths[key] = paths.get(key, 0) + 1
        q = q + DT * sol.dq
    info = loop.info
    loop.close()
    return np.array(qs), np.array(times), paths, info, np.array(general, dtype=bool)


class Retargetable(TaskKinematics):
    """bench_ik's TaskKinematics with the targets as inputs, so a closed loop can switch them."""

    def __init__(self, robot: qc.Panda, targets: Targets):
        import casadi as ca

        from qpcontrol._casadi_buffer import buffered
        from bench_ik import GAIN_ORI, GAIN_POS, GAIN_POST

        q, p, R, qp = ca.MX.sym("q", 7), ca.MX.sym("p", 3), ca.MX.sym("R", 3, 3), ca.MX.sym("qp", 7)
        T, J = robot.pose(q), robot.jacobian(q)
        E = R @ T[:3, :3].T
        S = E - E.T
        f = ca.Function("tasks", [q, p, R, qp], [J, GAIN_POS * (p - T[:3, 3]),
                                                 (0.5 * GAIN_ORI) * ca.vertcat(S[2, 1], S[0, 2], S[1, 0]),
                                                 GAIN_POST * (qp - q)])
        try:
            f = f.expand()
        except RuntimeError:
            pass
        self.q, self._p, self._R, self._qp = np.zeros(7), np.zeros(3), np.zeros(9), np.zeros(7)
        self._J, self.yp, self.yo, self.yq = np.zeros(42), np.zeros(3), np.zeros(3), np.zeros(7)
        self._fb, self._run = buffered(f, [self.q, self._p, self._R, self._qp], [self._J, self.yp, self.yo, self.yq])
        self.J = self._J.reshape(6, 7, order="F")
        self.retarget(targets)

    def retarget(self, targets: Targets) -> None:
        """Aim at ``targets`` from the next evaluation on."""
        self._p[:] = targets.p
        self._R[:] = np.asarray(targets.R).reshape(-1, order="F")
        self._qp[:] = targets.q_post


def breakdown(steps: int) -> None:
    """Where a ``loop.step`` spends its time: each piece wrapped by a timer (``--breakdown STEPS``).

    Mean microseconds per step over ``steps`` steps of the closed loop (after 300 steps of warm-up), without
    and with limits, interpreted and ``jit=True``.  The wrappers add their own cost and the means take the
    machine's preemptions in: the table says where the time goes, the medians above how much a step takes.
    """
    import collections

    import daqp

    import qpcontrol.laws.ik._hier_fast as hf
    import qpcontrol.laws.ik.hierarchical_loop as hl
    from qpcontrol.laws.ik._hier_cert_sx import SxCertificate

    clock = time.perf_counter
    acc: dict[str, float] = collections.defaultdict(float)
    saved = []
    inside = [""]  # "general_" while the general route runs: its DAQP calls are counted apart

    def wrap(owner: Any, name: str, key: str) -> None:
        f = getattr(owner, name)
        saved.append((owner, name, f))

        def timed(*a: Any, **k: Any) -> Any:
            t0 = clock()
            if key == "general":
                inside[0] = "general_"
            try:
                out = f(*a, **k)
            finally:
                if key == "general":
                    inside[0] = ""
            acc[(inside[0] if key == "call" else "") + key] += clock() - t0
            return out

        setattr(owner, name, timed)

    wrap(daqp, "solve", "call")
    wrap(SxCertificate, "evaluate_bound", "cert_sx")
    wrap(hf, "certify", "certify")
    wrap(hf.SxPrepare, "run", "prep")
    wrap(hf.FastStep, "solve", "fast")
    wrap(hl, "daqp_solution", "general")
    wrap(hl.HierarchicalLoop, "_install", "set")
    robot, _, q0, T0, near, lim = panda_case(LIM_SCALE)
    far = Targets(T0[:3, 3] + np.array([-0.1, 0.2, -0.15]), rot(np.array([0.0, 1.0, 1.0]), -0.5) @ T0[:3, :3], q0)
    tk = Retargetable(robot, near)
    try:
        for limited in (False, True):
            for jit in (False, True):
                L = lim if limited else None
                q = np.array(robot.q_neutral)
                tk.retarget(near)
                tk(q)
                loop = hierarchical_loop(levels_at(tk), "daqp", limits=L, q=q if limited else None, jit=jit)
                for _ in range(300):  # warm-up (first calls), not counted
                    tk(q)
                    q = q + DT * loop.step(**values_at(tk, q if limited else None)).dq
                q = np.array(robot.q_neutral)
                acc.clear()
                total = kin = 0.0
                for k in range(steps):
                    if k % 250 == 0:
                        tk.retarget([near, far][(k // 250) % 2])
                    t0 = clock()
                    tk(q)
                    t1 = clock()
                    sol = loop.step(**values_at(tk, q if limited else None))
                    total += clock() - t0
                    kin += t1 - t0
                    q = q + DT * sol.dq
                a = dict(acc)
                rows = [("kinematics (the bench's CasADi call)", kin), ("install the values", a["set"]),
                        ("preparation: SX call (rotation, box, flags)", a["prep"]),
                        ("daqp.solve (the C call and its wrapper)", a.get("call", 0.0)),
                        ("certificate: SX call", a.get("cert_sx", 0.0)),
                        ("certificate: exact numpy (unsure steps)", a.get("certify", 0.0)),
                        ("outcomes and the Solution", a["fast"] - a.get("call", 0.0) - a.get("cert_sx", 0.0)
                         - a.get("certify", 0.0)),
                        ("general route (steps the fast one refused)", a.get("general", 0.0)),
                        ("dispatch", total - kin - a["set"] - a["prep"] - a["fast"] - a.get("general", 0.0)),
                        ("total", total)]
                print(f"\n{'limits' if limited else 'no limits'}, jit={jit} (compiled: {loop.info['compiled']}), "
                      f"mean us per step over {steps} steps; fallbacks {loop.info['fallbacks']}")
                for name, v in rows:
                    print(f"  {name:44s} {v / steps * 1e6:7.1f}")
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=10, help="interleaved timing rounds")
    ap.add_argument("--budget", type=float, default=3.0, help="seconds of timing per method at most (>= 10 steps)")
    ap.add_argument("--latency", type=int, default=10000, help="consecutive loop.step calls for p50/p99/max")
    ap.add_argument("--no-pink", action="store_true")
    ap.add_argument("--breakdown", type=int, default=0, metavar="STEPS",
                    help="only the per-piece time of loop.step over STEPS closed-loop steps")
    args = ap.parse_args()
    if args.breakdown:
        breakdown(args.breakdown)
        return

    robot, kin, q0, T0, near, lim = panda_case(LIM_SCALE)
    far = Targets(T0[:3, 3] + np.array([-0.1, 0.2, -0.15]), rot(np.array([0.0, 1.0, 1.0]), -0.5) @ T0[:3, :3], q0)
    tk = Retargetable(robot, near)
    qs, _, _, _, _ = closed_loop(robot, tk, [near], lim, args.steps, args.steps + 1)  # the configurations timed
    tk.retarget(near)
    I7 = np.eye(7)
    Cs = [C_POS, C_ORI, C_POST]
    timer = Timer(qs, args.repeats, args.budget)
    notes: dict[str, str] = {}

    # ---- the routes, checked against the cascade first ----------------------------------------------------------
    for limited in (False, True):
        L = lim if limited else None
        tag = "limits" if limited else "no limits"
        tk(qs[0])
        loop = hierarchical_loop(levels_at(tk), "daqp", limits=L, q=qs[0] if limited else None)
        jloop = hierarchical_loop(levels_at(tk), "daqp", limits=L, q=qs[0] if limited else None, jit=True)
        if not jloop.info["compiled"]:
            print(f"jit=True loop stays interpreted: {jloop.info['jit']}")

        def step(q: np.ndarray, loop: Any = loop, limited: bool = limited) -> Any:
            tk(q)
            return loop.step(**values_at(tk, q if limited else None))

        def jstep(q: np.ndarray, step: Any = step, jloop: Any = jloop) -> Any:
            return step(q, jloop)

        def per_call(q: np.ndarray, L: Any = L, limited: bool = limited, cascade: bool = False) -> Any:
            tk(q)
            return qc.solve_hierarchical(levels_at(tk), "daqp", limits=L, q=q if limited else None, cascade=cascade)

        def cascade(q: np.ndarray, per_call: Any = per_call) -> Any:
            return per_call(q, cascade=True)

        ref = [cascade(q).dq for q in qs]
        for label, fn in ((f"loop.step daqp, {tag}", step), (f"loop.step daqp jit=True, {tag}", jstep),
                          (f"solve_hierarchical daqp per call, {tag}", per_call)):
            outs = [fn(q) for q in qs]
            err = max(float(np.max(np.abs(o.dq - r))) for o, r in zip(outs, ref))
            fast = sum(o.path == "hierarchical:daqp" for o in outs)
            ok = err <= 10 * HIGH.atol * max(1.0, float(np.max(np.abs(ref))))
            notes[label] = (f"{fast}/{len(outs)} steps certified (others: cascade); max |diff| to the cascade "
                            f"{err:.0e}" + ("" if ok else "  MISMATCH"))
            timer.add(label, fn)
        timer.add(f"solve_hierarchical daqp cascade=True (reference), {tag}", cascade)

    def closed(q: np.ndarray) -> np.ndarray:
        tk(q)
        return qc.multitask_ik([tk.J[:3], tk.J[3:], I7], [tk.yp, tk.yo, tk.yq], Cs, W)

    CLOSED = "closed form multitask_ik (89), weighted"
    timer.add(CLOSED, closed)

    pink_step = None if args.no_pink else pink_stepper(robot, LIM_SCALE, near.R, near.p, q0)
    PINK = "pink solve_ik daqp, limits (weighted)"
    if pink_step is None:
        print("pink not run (pip install -e '.[bench]' installs pin-pink and example-robot-data)")
    else:
        timer.add(PINK, pink_step)

    got = timer.run()
    t = {k: v[0] for k, v in got.items()}
    print(f"\nStrict-priority IK step, Panda, 3 levels, {len(qs)} configurations x {args.repeats} interleaved rounds "
          "(median per step, kinematics included)")
    anchor = PINK if PINK in t else CLOSED
    print(f"{'method':66s} {'us/step':>9s} {'/' + ('pink' if anchor == PINK else 'closed'):>8s}  note")
    for label in timer.methods:
        sec, count = got[label]
        print(f"{label + f' ({count} steps)':66s} {sec * 1e6:9.1f} {sec / t[anchor]:8.2f}  {notes.get(label, '')}")

    # ---- latency of a closed loop ---------------------------------------------------------------------------------
    print(f"\nLatency of {args.latency} consecutive loop.step calls (closed loop, target switched every 250 steps, "
          "kinematics included)")
    print(f"{'loop':30s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s}  routes")
    lat = {}
    for limited, jit in ((False, False), (True, False), (False, True), (True, True)):
        _, times, paths, info, general = closed_loop(robot, tk, [near, far], lim if limited else None, args.latency,
                                                     250, jit)
        p50, p99, mx = (float(np.percentile(times, 50)) * 1e6, float(np.percentile(times, 99)) * 1e6,
                        float(times.max()) * 1e6)
        lat[limited, jit] = p50
        name = "daqp, " + ("limits" if limited else "no limits") + (", jit" if jit else "")
        print(f"{name:30s} {p50:8.1f} {p99:8.1f} {mx:8.1f}  {paths}")
        if general.any():  # where the slowest steps come from: the general route (DAQP's first answer refused)
            slow = np.argsort(times)[-int(general.sum()):]
            print(f"{'':30s} {int(general.sum())} steps on the general route, {int(general[slow].sum())} of them among "
                  f"the {slow.size} slowest; the fast route alone: p99 {np.percentile(times[~general], 99) * 1e6:.1f}, "
                  f"max {times[~general].max() * 1e6:.1f} us")
        for why, count in sorted(info["fallbacks"].items(), key=lambda kv: -kv[1])[:3]:
            print(f"{'':30s} fallback x{count}: {why[:100]}")
        if info["last_fallback"]:
            print(f"{'':30s} last: {info['last_fallback'][:110]}")

    print("\nTargets (ratios and figures of this run; the machine may be shared):")
    t_lim = min(t["loop.step daqp, limits"], t["loop.step daqp jit=True, limits"])
    t_free = min(t["loop.step daqp, no limits"], t["loop.step daqp jit=True, no limits"])
    print(f"  loop.step with limits {t_lim * 1e6:.0f} us (target <= 150 us): {'met' if t_lim <= 150e-6 else 'not met'}")
    print(f"  loop.step without limits {t_free * 1e6:.0f} us (target <= 100 us): "
          f"{'met' if t_free <= 100e-6 else 'not met'}")
    if PINK in t:
        r = t_lim / t[PINK]
        print(f"  loop.step with limits / pink's weighted step = {r:.2f} (target <= 1): {'met' if r <= 1 else 'not met'}")
    casc = t["solve_hierarchical daqp cascade=True (reference), limits"]
    print(f"  cascade / loop.step, limits = {casc / t_lim:.1f}x; latency p50 limits {lat[True, False]:.0f} us "
          f"(jit {lat[True, True]:.0f}), no limits {lat[False, False]:.0f} us (jit {lat[False, True]:.0f})")


if __name__ == "__main__":
    main()

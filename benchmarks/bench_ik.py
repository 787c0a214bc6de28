"""One IK control step of the 7-DoF Panda, three tasks, kinematics included: every method in one run.

The tasks are the flange position (3 x 7), its orientation (3 x 7) and a posture (7 x 7), weighted
as in eq. (88) of the seed notes.  A step evaluates the kinematics at the current configuration
(``qpcontrol.Panda``'s ``pose`` and ``jacobian`` CasADi Functions through ``Function.buffer()``),
forms the three task velocities, and computes the joint velocity by

* the closed form ``qpcontrol.multitask_ik`` (eq. 89);
* the DSL QP ``qpcontrol.build_multitask_ik_qp``, built once, then ``qp.update(...)`` +
  ``qp.solve(solver)`` per step (the general path), on every installed solver, without and with joint
  limits (velocity box and position limits, some of them binding);
* the same QP as an explicit control loop, ``loop = qp.loop(solver, jit=True)`` built once, then
  ``loop.step(...)`` per step, on ``daqp`` and ``casadi:daqp``; and the latency of 10 000 consecutive
  steps right after the loop's creation (p50, p99, maximum);
* ``qpcontrol.solve_hierarchical`` (the three tasks as strict priorities, limits hard);
* pink's ``solve_ik`` on the same tasks and limits (example-robot-data's panda.urdf through
  Pinocchio, fingers locked), with the same QP solver, where ``pin-pink`` is installed
  (``pip install -e ".[bench]"``).

Anchors measured in the same run: the bare kinematics (the two ``buffer()`` evaluations), a bare
``numpy.linalg.solve`` of the step's 7 x 7 normal equations and a bare ``daqp.solve`` on the
step's prebuilt matrices.  Every QP answer is checked (against the closed form without limits,
against DAQP's answer with them, on a second pass: a loop's steady state) before its time is
reported.  Median microseconds per step over the same sequence of configurations for every method,
timed in interleaved rounds (every method once per round) so that the machine's drift falls on all
alike; targets are ratios in this run.

    python benchmarks/bench_ik.py [--steps 100] [--repeats 10] [--solvers daqp osqp ...] [--budget 3] [--no-pink]
                                  [--latency 10000] [--no-jit]
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import itertools
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

import qpcontrol as qc
from qpcontrol._casadi_buffer import buffered
from qpcontrol.solvers.daqp_ import daqp_form
from qpcontrol.tolerances import EXACT

try:
    import resource  # per-thread context switches (Unix)
except ImportError:  # pragma: no cover - Windows
    resource = None  # type: ignore[assignment]

DT = 0.01  # control period [s]
GAIN_POS, GAIN_ORI, GAIN_POST = 20.0, 20.0, 2.0  # task gains [1/s]
C_POS, C_ORI, C_POST = 1e-4 * np.eye(3), 1e-3 * np.eye(3), 1.0 * np.eye(7)  # task covariances (eq. 88)
W = 1e-3 * np.eye(7)  # metric of the joint velocity
ERD_PANDA = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"


class Kinematics:
    """``pose(q)`` and ``jacobian(q)`` through ``Function.buffer()``: arrays bound once, one ``run()`` each."""

    def __init__(self, robot: qc.Panda):
        self.q = np.zeros(7)
        self._T, self._J = np.zeros(16), np.zeros(42)
        self._keep = []
        self._runs = []
        for f, out in ((robot.pose, self._T), (robot.jacobian, self._J)):
            fb, run = buffered(f, [self.q], [out])
            self._keep.append(fb)
            self._runs.append(run)
        self.T = self._T.reshape(4, 4, order="F")  # views on the column-major buffers
        self.J = self._J.reshape(6, 7, order="F")

    def __call__(self, q: np.ndarray) -> None:
        """Evaluate both functions at ``q``: the results land in ``T`` and ``J``."""
        self.q[:] = q
        for run in self._runs:
            run()


class TaskKinematics:
    """The Jacobian and the three task velocities of :class:`Targets` in one CasADi call through ``buffer()``.

    The same arithmetic as ``Kinematics`` followed by ``Targets.velocities`` (checked against it in
    :func:`main`), compiled with the kinematics: what a control loop does with CasADi kinematics.
    """

    def __init__(self, robot: qc.Panda, targets: Targets):
        import casadi as ca

        q = ca.MX.sym("q", 7)
        T, J = robot.pose(q), robot.jacobian(q)
        E = ca.DM(targets.R) @ T[:3, :3].T
        S = E - E.T
        yo = (0.5 * GAIN_ORI) * ca.vertcat(S[2, 1], S[0, 2], S[1, 0])
        yp = GAIN_POS * (ca.DM(targets.p) - T[:3, 3])
        yq = GAIN_POST * (ca.DM(targets.q_post) - q)
        f = ca.Function("tasks", [q], [J, yp, yo, yq])
        try:
            f = f.expand()
        except RuntimeError:  # keep the MX function if it does not expand
            pass
        self.q = np.zeros(7)
        self._J, self.yp, self.yo, self.yq = np.zeros(42), np.zeros(3), np.zeros(3), np.zeros(7)
        self._fb, self._run = buffered(f, [self.q], [self._J, self.yp, self.yo, self.yq])
        self.J = self._J.reshape(6, 7, order="F")

    def __call__(self, q: np.ndarray) -> None:
        """Evaluate at ``q``: the results land in ``J``, ``yp``, ``yo``, ``yq``."""
        self.q[:] = q
        self._run()


class Targets:
    """Desired flange pose and posture; the three task velocities at the kinematics' current state."""

    def __init__(self, p: np.ndarray, R: np.ndarray, q_post: np.ndarray):
        self.p, self.R, self.q_post = p, R, q_post

    def velocities(self, kin: Kinematics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, orientation and posture task velocities (gain times error)."""
        T = kin.T
        E = self.R @ T[:3, :3].T  # orientation error R_d R'; its small-angle rotation vector is vee(E - E')/2
        S = E - E.T
        return (GAIN_POS * (self.p - T[:3, 3]), (0.5 * GAIN_ORI) * S[[2, 0, 1], [1, 2, 0]],
                GAIN_POST * (self.q_post - kin.q))


def rot(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def trajectory(robot: qc.Panda, kin: Kinematics, targets: Targets, lim: qc.JointLimits, steps: int) -> np.ndarray:
    """Configurations of a closed loop (limited QP on DAQP, integrated with DT) from the neutral posture."""
    q = np.array(robot.q_neutral)
    kin(q)
    yp, yo, yq = targets.velocities(kin)
    qp = qc.build_multitask_ik_qp([kin.J[:3], kin.J[3:], np.eye(7)], [yp, yo, yq], [C_POS, C_ORI, C_POST], W,
                                  limits=lim, q=q)
    dq = qp.variables["dq"]
    out = []
    for _ in range(steps):
        out.append(q.copy())
        kin(q)
        yp, yo, yq = targets.velocities(kin)
        qp.update(J0=kin.J[:3], J1=kin.J[3:], ydot0=yp, ydot1=yo, ydot2=yq, q=q)
        q = q + DT * qp.solve("daqp", raise_on_failure=True)[dq]
    return np.array(out)


class Timer:
    """Per-step times of several methods, measured in interleaved rounds over the same configurations.

    Each round runs every method once over all configurations, in a new random order, so that a slow
    spell of the machine (timings here drift by tens of percent over seconds) and the method that ran
    just before fall on all methods alike; the figure of a method is its median step over all rounds.
    """

    def __init__(self, qs: np.ndarray, rounds: int, budget: float):
        self.qs, self.rounds, self.budget = qs, rounds, budget
        self.methods: dict[str, Callable[[np.ndarray], Any]] = {}

    def add(self, label: str, step: Callable[[np.ndarray], Any]) -> None:
        """Time ``step(q)`` under ``label`` (its outputs are checked before, by the caller)."""
        self.methods[label] = step

    def run(self) -> dict[str, tuple[float, int]]:
        """``label -> (median seconds per step, steps timed)``; a method stops after ``budget`` seconds in all."""
        times: dict[str, list[float]] = {k: [] for k in self.methods}
        spent = dict.fromkeys(self.methods, 0.0)
        clock = time.perf_counter
        order = np.random.default_rng(0)
        labels = list(self.methods)
        for _ in range(self.rounds):
            # a new order every round: what ran just before a method (BLAS threads still spinning after a large
            # solver's LAPACK calls, caches filled by another library) falls on every method alike
            for label in order.permutation(labels):
                step = self.methods[label]
                if spent[label] > self.budget and len(times[label]) >= 10:
                    continue
                out = times[label]
                for q in self.qs:
                    t0 = clock()
                    step(q)
                    out.append(clock() - t0)
                spent[label] += sum(out[-len(self.qs):])
        return {k: (float(np.median(v)), len(v)) for k, v in times.items()}


def outputs(step: Callable[[np.ndarray], Any], qs: np.ndarray, passes: int = 2) -> list[Any]:
    """The outputs of ``step`` over ``qs`` on its last of ``passes`` passes (the first ones warm it up)."""
    for _ in range(passes - 1):
        for q in qs:
            step(q)
    return [step(q) for q in qs]


def panda_case(lim_scale: float) -> tuple[Any, Any, np.ndarray, np.ndarray, Any, Any]:
    """The benchmarked case, shared with bench_hierarchical.py: ``(robot, kin, q0, T0, targets, limits)``.

    The Panda at its neutral configuration ``q0`` (flange pose ``T0``), a pose target 0.2 m and 0.4 rad away,
    and velocity limits at ``lim_scale`` of the published ones with the joint ranges.
    """
    robot = qc.Panda()
    kin = Kinematics(robot)
    q0 = np.array(robot.q_neutral)
    kin(q0)
    T0 = kin.T.copy()
    targets = Targets(T0[:3, 3] + np.array([0.15, -0.1, 0.1]), rot(np.array([1.0, 1.0, 0.0]), 0.4) @ T0[:3, :3], q0)
    lim = qc.JointLimits(dq_min=-lim_scale * robot.dq_max, dq_max=lim_scale * robot.dq_max, q_min=robot.q_min,
                         q_max=robot.q_max, dt=DT)
    return robot, kin, q0, T0, targets, lim


def pink_stepper(robot: Any, lim_scale: float, R: np.ndarray, p: np.ndarray, q0: np.ndarray) -> Any:
    """The anchor of this benchmark and of bench_hierarchical.py: pink's weighted step, ``q -> dq``.

    Towards the pose ``(R, p)`` and the posture ``q0``; ``None`` where pink is not installed.
    """
    pk = pink_setup(robot, lim_scale)
    if pk is None:
        return None
    pink, config, (ee, post) = pk
    import pinocchio as pin

    ee.set_target(pin.SE3(R, p))
    post.set_target(q0)

    def pink_step(q: np.ndarray) -> np.ndarray:
        config.update(q)
        return pink.solve_ik(config, [ee, post], DT, solver="daqp", damping=W[0, 0] * DT * DT, safety_break=False)

    return pink_step


def pink_setup(robot: qc.Panda, lim_scale: float) -> tuple[Any, Any, Any] | None:
    """The pink Configuration and tasks on example-robot-data's panda.urdf (fingers locked), or None."""
    try:
        import pink
        import pinocchio as pin
        from pink.tasks import FrameTask, PostureTask
        path = Path(str(importlib.metadata.distribution("example-robot-data").locate_file(ERD_PANDA)))
    except (ImportError, importlib.metadata.PackageNotFoundError):
        return None
    if not path.is_file():
        return None
    full = pin.buildModelFromUrdf(str(path))
    fingers = [full.getJointId(f"panda_finger_joint{k}") for k in (1, 2)]
    model = pin.buildReducedModel(full, fingers, np.zeros(full.nq))
    model.velocityLimit = model.velocityLimit * lim_scale  # the same velocity box as ours
    data = model.createData()
    config = pink.Configuration(model, data, np.array(robot.q_neutral))
    # pink's cost is 1/2 |J dq_step + e|^2_{c^2}; ours |ydot - J dq|^2_{C^-1} with dq_step = DT dq: the same
    # weights up to a common factor when c^2 = C^-1 (its frame errors are in the flange's local frame)
    ee = FrameTask("panda_link8", position_cost=float(1 / np.sqrt(C_POS[0, 0])),
                   orientation_cost=float(1 / np.sqrt(C_ORI[0, 0])), gain=GAIN_POS * DT)
    post = PostureTask(cost=float(1 / np.sqrt(C_POST[0, 0])), gain=GAIN_POST * DT)
    return pink, config, (ee, post)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=10, help="interleaved timing rounds")
    ap.add_argument("--budget", type=float, default=3.0, help="seconds of timing per method at most (>= 10 steps)")
    ap.add_argument("--solvers", nargs="*", default=None)
    ap.add_argument("--no-pink", action="store_true")
    ap.add_argument("--latency", type=int, default=10_000, help="consecutive loop steps timed after creation")
    ap.add_argument("--no-jit", action="store_true", help="loops without machine code")
    args = ap.parse_args()

    lim_scale = 0.5
    robot, kin, q0, T0, targets, lim = panda_case(lim_scale)
    qs = trajectory(robot, kin, targets, lim, args.steps)
    Cs = [C_POS, C_ORI, C_POST]
    I7 = np.eye(7)
    timer = Timer(qs, args.repeats, args.budget)
    notes: dict[str, str] = {}

    # ---- anchors ----------------------------------------------------------------------------------
    normal, pre_daqp = [], []
    qp_lim = qc.build_multitask_ik_qp([kin.J[:3], kin.J[3:], I7], list(targets.velocities(kin)), Cs, W, limits=lim,
                                      q=q0)
    for q in qs:
        kin(q)
        yp, yo, yq = targets.velocities(kin)
        A, b = W.copy(), np.zeros(7)
        for J, y, C in zip((kin.J[:3], kin.J[3:], I7), (yp, yo, yq), Cs):
            Ci = np.linalg.inv(C)
            A += J.T @ Ci @ J
            b += J.T @ Ci @ y
        normal.append((A, b))
        qp_lim.update(J0=kin.J[:3], J1=kin.J[3:], ydot0=yp, ydot1=yo, ydot2=yq, q=q)
        pre_daqp.append(daqp_form(qp_lim.compile()))
    import daqp

    it_normal, it_daqp = itertools.cycle(normal), itertools.cycle(pre_daqp)  # one system per configuration, in order
    KIN, SOLVE, DAQP = ("bare kinematics (pose + jacobian, buffer())", "bare numpy.linalg.solve, 7x7 normal equations",
                        "bare daqp.solve on prebuilt matrices (limits)")
    timer.add(KIN, kin)
    timer.add(SOLVE, lambda q: np.linalg.solve(*next(it_normal)))
    timer.add(DAQP, lambda q: daqp.solve(*next(it_daqp))[0])

    # ---- closed form --------------------------------------------------------------------------------
    tk = TaskKinematics(robot, targets)
    for q in qs[:5]:  # the compiled task velocities are those of Kinematics + Targets.velocities
        kin(q)
        tk(q)
        for a, b in zip(targets.velocities(kin), (tk.yp, tk.yo, tk.yq)):
            np.testing.assert_allclose(a, b, rtol=EXACT.rtol, atol=EXACT.atol)
        np.testing.assert_allclose(kin.J, tk.J, rtol=EXACT.rtol, atol=EXACT.atol)
    timer.add("kinematics + task velocities, one buffer() call", tk)

    def closed(q: np.ndarray) -> np.ndarray:
        tk(q)
        return qc.multitask_ik([tk.J[:3], tk.J[3:], I7], [tk.yp, tk.yo, tk.yq], Cs, W)

    CLOSED = "closed form multitask_ik (89), kinematics included"
    ref_arr = np.array(outputs(closed, qs, 1))
    timer.add(CLOSED, closed)

    # ---- the DSL QP as a re-solve, every solver ---------------------------------------------------------
    names = [s.name for s in qc.available_solvers()] if args.solvers is None else args.solvers
    lim_ref = None
    loops: list[Any] = []
    latency: dict[str, Any] = {}
    for limited in (False, True):
        for name in (["daqp"] + [n for n in names if n != "daqp"]) if limited else names:  # daqp first: the reference
            info = qc.get_solver(name)
            if limited and not info.can("inequality"):
                continue
            kin(q0)
            qp = qc.build_multitask_ik_qp([kin.J[:3], kin.J[3:], I7], list(targets.velocities(kin)), Cs, W,
                                          limits=lim if limited else None, q=q0 if limited else None)
            dq = qp.variables["dq"]

            def step(q: np.ndarray, qp: Any = qp, dq: Any = dq, name: str = name, limited: bool = limited) -> Any:
                tk(q)
                if limited:
                    qp.update(J0=tk.J[:3], J1=tk.J[3:], ydot0=tk.yp, ydot1=tk.yo, ydot2=tk.yq, q=q)
                else:
                    qp.update(J0=tk.J[:3], J1=tk.J[3:], ydot0=tk.yp, ydot1=tk.yo, ydot2=tk.yq)
                sol = qp.solve(name)
                return sol[dq] if sol.is_optimal else None

            label = f"DSL QP {'limits' if limited else 'no limits'} {name}"
            try:
                outs = outputs(step, qs)  # the second pass: the steady state of a re-solve
            except qc.QPControlError as exc:
                notes[label] = f"failed: {type(exc).__name__}: {str(exc)[:200]}"
                continue
            ok = [o for o in outs if o is not None]
            truth = lim_ref if limited else ref_arr
            if len(ok) < len(outs) or truth is None:
                note = f"{len(outs) - len(ok)} of {len(outs)} not optimal" if len(ok) < len(outs) else ""
            else:
                err = float(np.max(np.abs(np.array(outs) - truth)) / max(1.0, float(np.max(np.abs(truth)))))
                tol = info.tolerance
                note = f"max rel diff {err:.0e}" + ("" if err <= 10 * max(tol.atol, tol.rtol) else "  MISMATCH")
            if limited and name == "daqp":
                lim_ref = np.array(outs)
                active = int(np.sum(np.isclose(np.abs(lim_ref), lim_scale * robot.dq_max, rtol=1e-9)
                                    | np.isclose(qs + DT * lim_ref, robot.q_max, rtol=1e-9)
                                    | np.isclose(qs + DT * lim_ref, robot.q_min, rtol=1e-9)))
                note = f"{active} active bounds over {len(outs)} steps"
            notes[label] = note
            timer.add(label, step)
            if name not in ("daqp", "casadi:daqp"):
                continue
            # ---- the same problem as an explicit control loop ----------------------------------------------
            loop = qp.loop(name, jit=not args.no_jit)
            loops.append(loop)

            def loop_step(q: np.ndarray, loop: Any = loop, dq: Any = dq, limited: bool = limited) -> Any:
                tk(q)
                if limited:
                    sol = loop.step(J0=tk.J[:3], J1=tk.J[3:], ydot0=tk.yp, ydot1=tk.yo, ydot2=tk.yq, q=q)
                else:
                    sol = loop.step(J0=tk.J[:3], J1=tk.J[3:], ydot0=tk.yp, ydot1=tk.yo, ydot2=tk.yq)
                return sol[dq] if sol.is_optimal else None

            llabel = f"loop.step {'limits' if limited else 'no limits'} {name}"
            louts = outputs(loop_step, qs)
            err = float(np.max(np.abs(np.array(louts) - np.array(outs))) / max(1.0, float(np.max(np.abs(outs)))))
            tol = info.tolerance
            info_l = loop.info
            notes[llabel] = (f"vs qp.solve {err:.0e}" + ("" if err <= 10 * max(tol.atol, tol.rtol) else "  MISMATCH")
                             + f"; {'machine code' if info_l['compiled'] else 'interpreted: ' + info_l['jit']}"
                             + f", built in {1e3 * info_l['build_time']:.0f} ms, {sum(info_l['fallbacks'].values())}"
                             f" fallbacks")
            timer.add(llabel, loop_step)
            if limited:
                latency[name] = latency_of(loop_step, qs, args.latency, qp.loop(name, jit=not args.no_jit))
                # the anchor's tail measured right after, in the same state of the machine: fixed work of the
                # same kind (the bare kinematics and the bare daqp.solve on the prebuilt matrices)
                latency[f"{name} anchor"] = latency_of(lambda q, _: (kin(q), daqp.solve(*next(it_daqp))), qs,
                                                      args.latency, _NoLoop())

    # ---- hierarchical ---------------------------------------------------------------------------------
    for hname in ("daqp", "piqp"):
        for limited in (False, True):
            def hier(q: np.ndarray, limited: bool = limited, hname: str = hname) -> np.ndarray:
                tk(q)
                levels = [qc.HierarchyLevel(J=tk.J[:3], target=tk.yp, name="position"),
                          qc.HierarchyLevel(J=tk.J[3:], target=tk.yo, name="orientation"),
                          qc.HierarchyLevel(J=I7, target=tk.yq, name="posture")]
                return qc.solve_hierarchical(levels, hname, limits=lim if limited else None,
                                             q=q if limited else None).dq

            label = f"solve_hierarchical {hname} {'limits' if limited else 'no limits'}"
            try:
                outputs(hier, qs, 1)
            except qc.QPControlError as exc:
                notes[label] = f"failed: {str(exc)[:90]}"
                continue
            timer.add(label, hier)

    # ---- pink ----------------------------------------------------------------------------------------------
    pink_step = None if args.no_pink else pink_stepper(robot, lim_scale, targets.R, targets.p, q0)
    PINK = "pink solve_ik daqp, limits"
    if pink_step is None:
        print("pink not run (pip install -e '.[bench]' installs pin-pink and example-robot-data)")
    else:
        outputs(pink_step, qs, 1)
        timer.add(PINK, pink_step)

    # ---- timing, table and targets ------------------------------------------------------------------------
    got = timer.run()
    t = {k: v[0] for k, v in got.items()}
    t_closed = t[CLOSED]
    print(f"\nOne IK step, Panda, 3 tasks, {len(qs)} configurations x {args.repeats} interleaved rounds "
          "(median per step)")
    print(f"{'method':62s} {'us/step':>9s} {'/closed':>8s}  note")
    for label in list(timer.methods) + [k for k in notes if k not in timer.methods]:
        sec, count = got.get(label, (np.nan, 0))
        shown = f"{label} ({count} steps)" if count else label
        print(f"{shown:62s} {sec * 1e6:9.1f} {sec / t_closed:8.2f}  {notes.get(label, '')}")
    r1 = t_closed / (t[SOLVE] + t[KIN])
    print("\nTargets (ratios measured in this run):")
    print(f"  closed-form step / (bare solve + bare kinematics) = {r1:.2f}  (target <= 3): "
          f"{'met' if r1 <= 3 else 'not met'}")
    for route in ("daqp", "casadi:daqp"):  # DAQP through the daqp package, and the one CasADi bundles
        t_qp = t.get(f"DSL QP limits {route}", np.nan)
        t_loop = t.get(f"loop.step limits {route}", np.nan)
        if not np.isfinite(t_loop):
            print(f"  {route}: not run")
            continue
        r2 = t_loop / (t[DAQP] + t[KIN])
        print(f"  loop.step with limits ({route}) / (bare daqp + bare kinematics) = {r2:.2f}  (target <= 3): "
              f"{'met' if r2 <= 3 else 'not met'}")
        print(f"  qp.update + qp.solve with limits ({route}) / (bare daqp + bare kinematics) = "
              f"{t_qp / (t[DAQP] + t[KIN]):.2f}  (the general path)")
        if PINK in t:
            r3 = t[PINK] / t_loop
            print(f"  pink step (daqp) / loop.step with limits ({route}) = {r3:.2f}  (target >= 4): "
                  f"{'met' if r3 >= 4 else 'not met'}")
        else:
            print("  pink step / loop.step: pink not installed, not measured")
    if latency:
        print(f"\nLatency of {args.latency} consecutive loop.step calls (limits, kinematics included) right after "
              "qp.loop(...):")
        print(f"{'solver':20s} {'clock':6s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s} {'p99/p50':>8s}  targets (p99 <= 2 p50, "
              "max <= 1 ms)")
        for route, (lat, _) in latency.items():
            for row, clock_name in ((0, "wall"), (1, "cpu")):
                p50, p99, mx = (float(np.percentile(lat[row], k)) * 1e6 for k in (50, 99, 100))
                if route.endswith(" anchor"):
                    loop_lat = latency[route[:-len(" anchor")]][0][row]
                    tail = float(np.percentile(loop_lat, 99) / np.percentile(loop_lat, 50))
                    verdict = f"the loop's p99/p50 is {tail / (p99 / p50):.2f} x the anchor's"
                else:
                    verdict = "met" if p99 <= 2 * p50 and mx <= 1000.0 else "not met"
                print(f"{route:20s} {clock_name:6s} {p50:8.1f} {p99:8.1f} {mx:8.1f} {p99 / p50:8.2f}  {verdict}")
        print("(wall: what the caller waits, including the spells this process waits for a core on a loaded machine; "
              "cpu: the thread's own time in the step; anchor: the bare kinematics + bare daqp.solve on prebuilt "
              "matrices, the same 10 000 steps right after the loop's: the machine's own tail for fixed work)")
        print("\nWhat the slowest 1 % of those steps had in common:")
        for route, (lat, collections) in latency.items():
            if route.endswith(" anchor"):
                continue
            switched = lat[2] > 0
            slow = lat[0] >= np.percentile(lat[0], 99)
            if np.isnan(lat[2]).any():
                print(f"  {route}: {collections} garbage collections; no per-thread context-switch count here")
                continue
            quiet = lat[0][~switched]
            p99q = float(np.percentile(quiet, 99)) * 1e6 if quiet.size else float("nan")
            print(f"  {route}: {collections} garbage collections during the steps; {int(switched.sum())} steps "
                  f"switched out by the OS, {int((slow & switched).sum())} of the {int(slow.sum())} slowest; "
                  f"steps not switched out: p99 {p99q:.1f} us = {p99q / (float(np.percentile(quiet, 50)) * 1e6):.2f} p50")
    for loop in loops:
        loop.close()


class _NoLoop:
    """What :func:`latency_of` closes after an anchor's steps: nothing."""

    def close(self) -> None:
        pass


def latency_of(loop_step: Callable[..., Any], qs: np.ndarray, count: int, loop: Any) -> tuple[np.ndarray, int]:
    """Each of ``count`` consecutive ``loop_step(q, loop)`` (``qs`` cycled), and the collector's runs meanwhile.

    Returns ``(out, collections)``: ``out`` of shape (3, count) holds the wall and thread-CPU seconds of
    each step and whether the thread was switched out during it (its context switches, counted by
    ``getrusage`` outside the timed span; NaN where the platform has no per-thread count);
    ``collections`` counts the cyclic garbage collector's runs during the steps (``gc.callbacks``).  The
    loop was created just before.  On a shared machine the wall time includes the spells the process waits
    for a core; the CPU time of the thread is what the step itself costs.
    """
    clock, cpu = time.perf_counter, time.thread_time
    who = getattr(resource, "RUSAGE_THREAD", None)
    usage = resource.getrusage if who is not None else None
    out = np.empty((3, count))
    n = len(qs)
    runs = []

    def seen(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            runs.append(info["generation"])

    gc.callbacks.append(seen)
    try:
        for k in range(count):
            q = qs[k % n]
            r0 = usage(who) if who is not None else None
            t0, c0 = clock(), cpu()
            loop_step(q, loop)
            out[0, k], out[1, k] = clock() - t0, cpu() - c0
            if r0 is not None:
                r1 = usage(who)
                out[2, k] = (r1.ru_nvcsw - r0.ru_nvcsw) + (r1.ru_nivcsw - r0.ru_nivcsw)
            else:
                out[2, k] = np.nan
    finally:
        gc.callbacks.remove(seen)
    loop.close()
    return out, len(runs)

if __name__ == "__main__":
    main()

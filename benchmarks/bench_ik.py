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
  steps right after the loop's creation (p50, p99, maximum), taken apart: step i of the loop against
  step i of the anchor on the same configuration (the loop's own part), by DAQP iteration count, against
  controls with the work held fixed, and beside the gaps this machine puts into any running thread;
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
                                  [--latency 10000] [--no-jit] [--cpu N]
"""

from __future__ import annotations

import argparse
import gc
import importlib.metadata
import itertools
import os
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
    ap.add_argument("--cpu", type=int, default=None,
                    help="pin this process to that CPU before anything runs (the benchmark's choice, as taskset -c)")
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})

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
                latency[name] = latency_of(lambda k, lp: lp.step_of(qs[k % len(qs)]), args.latency,
                                           _Recorder(qp.loop(name, jit=not args.no_jit), tk, args.latency))
                # the anchor's tail measured right after, in the same state of the machine: the bare kinematics and
                # the bare daqp.solve on the prebuilt matrices of the same configuration, step for step
                latency[f"{name} anchor"] = latency_of(
                    lambda k, _: (kin(qs[k % len(qs)]), daqp.solve(*pre_daqp[k % len(qs)]))[1], args.latency,
                    _Recorder(None, None, args.latency))
                # controls with the work held fixed: the loop on one configuration, step after step, and fixed numpy
                # work of the loop's median duration; their tails are the machine's for work of that size
                q_fixed = qs[len(qs) // 2]
                latency[f"{name} one configuration"] = latency_of(lambda k, lp: lp.step_of(q_fixed), args.latency,
                                                                  _Recorder(qp.loop(name, jit=not args.no_jit), tk,
                                                                            args.latency))
                spin = fixed_work(float(np.median(latency[name][0][1])))
                latency[f"{name} fixed work"] = latency_of(lambda k, _: spin(), args.latency,
                                                           _Recorder(None, None, args.latency))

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
        for route, (lat, _, _) in latency.items():
            if route.endswith(CONTROLS):
                continue
            for row, clock_name in ((0, "wall"), (1, "cpu")):
                p50, p99, mx = _pct(lat[row])
                if route.endswith(" anchor"):
                    loop_lat = latency[route[:-len(" anchor")]][0][row]
                    tail = float(np.percentile(loop_lat, 99) / np.percentile(loop_lat, 50))
                    verdict = f"the loop's p99/p50 is {tail / (p99 / p50):.2f} x the anchor's"
                else:
                    verdict = "met" if p99 <= 2 * p50 and mx <= 1000.0 else "not met"
                print(f"{route:20s} {clock_name:6s} {p50:8.1f} {p99:8.1f} {mx:8.1f} {p99 / p50:8.2f}  {verdict}")
        print("(wall: what the caller waits, including the spells this process waits for a core on a loaded machine; "
              "cpu: the thread's own time in the step; anchor: the bare kinematics + bare daqp.solve on prebuilt "
              "matrices, the same steps right after the loop's: the machine's own tail for fixed work)")
        print("\nWhat the slowest 1 % of those steps had in common:")
        for route, (lat, collections, _) in latency.items():
            if route.endswith((" anchor",) + CONTROLS):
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
        print_split(latency, pre_daqp)
    for loop in loops:
        loop.close()


#: the latency runs that are controls, not loops: printed by :func:`print_split` only
CONTROLS = (" one configuration", " fixed work")


class _Recorder:
    """What a latency run steps (a loop, or nothing for the anchor) and what each step answered.

    :meth:`keep` is called after each timed step, outside the timed span: DAQP's iteration count
    (-1 where the engine reports none) and the point, into arrays allocated before the run.
    """

    def __init__(self, loop: Any, tk: TaskKinematics | None, count: int, n: int = 7):
        self.loop, self.tk = loop, tk
        self.iterations = np.full(count, -1, dtype=np.int64)
        self.x = np.full((count, n), np.nan)

    def step_of(self, q: np.ndarray) -> Any:
        """One ``loop.step`` at ``q``, kinematics included (the limited problem's parameters)."""
        tk = self.tk
        assert tk is not None
        tk(q)
        return self.loop.step(J0=tk.J[:3], J1=tk.J[3:], ydot0=tk.yp, ydot1=tk.yo, ydot2=tk.yq, q=q)

    def keep(self, k: int, answer: Any) -> None:
        """Record step ``k``'s answer: a ``Solution``, ``daqp.solve``'s ``(x, fval, exitflag, info)``, or None."""
        if answer is None:  # fixed work: nothing to record
            return
        if isinstance(answer, tuple):
            self.iterations[k] = answer[3]["iterations"]
            self.x[k] = answer[0]
        else:
            self.iterations[k] = -1 if answer.iterations is None else answer.iterations
            if answer.is_optimal:
                self.x[k] = answer.x

    def close(self) -> None:
        if self.loop is not None:
            self.loop.close()


def latency_of(step: Callable[[int, Any], Any], count: int, rec: _Recorder) -> tuple[np.ndarray, int, _Recorder]:
    """Each of ``count`` consecutive ``step(k, rec)``, the collector's runs meanwhile, and the record of the answers.

    Returns ``(out, collections, rec)``: ``out`` of shape (3, count) holds the wall and thread-CPU seconds of
    each step and whether the thread was switched out during it (its context switches, counted by
    ``getrusage`` outside the timed span; NaN where the platform has no per-thread count);
    ``collections`` counts the cyclic garbage collector's runs during the steps (``gc.callbacks``); ``rec``
    holds each step's iteration count and point (:meth:`_Recorder.keep`, outside the timed span).  The
    loop was created just before.  On a shared machine the wall time includes the spells the process waits
    for a core; the CPU time of the thread is what the step itself costs.
    """
    clock, cpu = time.perf_counter, time.thread_time
    who = getattr(resource, "RUSAGE_THREAD", None)
    usage = resource.getrusage if who is not None else None
    out = np.empty((3, count))
    runs = []

    def seen(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            runs.append(info["generation"])

    gc.callbacks.append(seen)
    try:
        for k in range(count):
            r0 = usage(who) if who is not None else None
            t0, c0 = clock(), cpu()
            answer = step(k, rec)
            out[0, k], out[1, k] = clock() - t0, cpu() - c0
            if r0 is not None:
                r1 = usage(who)
                out[2, k] = (r1.ru_nvcsw - r0.ru_nvcsw) + (r1.ru_nivcsw - r0.ru_nivcsw)
            else:
                out[2, k] = np.nan
            rec.keep(k, answer)
    finally:
        gc.callbacks.remove(seen)
    rec.close()
    return out, len(runs), rec


def fixed_work(seconds: float, size: int = 2048) -> Callable[[], None]:
    """A step of fixed work lasting about ``seconds``: ``r`` in-place numpy products on a 16 KB array, ``r`` calibrated.

    No allocation, no branch on data: what the machine does to a piece of Python and C work of that size.
    """
    a = np.ones(size)
    c = 1.0 + 2.0 ** -40

    def run(r: int) -> None:
        for _ in range(r):
            np.multiply(a, c, out=a)

    t = []
    for _ in range(200):
        t0 = time.thread_time()
        run(10)
        t.append(time.thread_time() - t0)
    reps = max(1, round(10 * seconds / float(np.median(t))))
    return lambda: run(reps)


def machine_gaps(seconds: float = 1.0, threshold: float = 5e-6) -> np.ndarray:
    """The spells a running thread loses on this machine: gaps above ``threshold`` between two clock reads.

    Spins for ``seconds`` reading ``time.perf_counter`` and returns each gap's ``(time, length)`` in
    seconds (shape (k, 2)): the timer tick, interrupts, the hypervisor; what fixed work of any kind meets.
    """
    clock = time.perf_counter
    gaps = []
    last = clock()
    end = last + seconds
    while last < end:
        t = clock()
        if t - last > threshold:
            gaps.append((t, t - last))
        last = t
    return np.array(gaps).reshape(-1, 2)


def active_bounds(x: np.ndarray, data: tuple[Any, ...]) -> int:
    """How many of DAQP's sides ``(bl, bu)`` of ``data = (H, f, A, bu, bl, sense)`` the point ``x`` sits on."""
    _, _, A, bu, bl, _ = data
    v = np.concatenate([x, A @ x]) if A.size else x  # the bounds' and the rows' activities, as DAQP stacks them
    tol = EXACT.atol + EXACT.rtol * np.maximum(np.abs(bu), np.abs(bl))
    tol = np.where(np.isfinite(tol), tol, EXACT.atol)[:v.size]
    return int(((np.abs(v - bu[:v.size]) <= tol) | (np.abs(v - bl[:v.size]) <= tol)).sum())


def _pct(v: np.ndarray) -> tuple[float, float, float]:
    """p50, p99 and max of ``v`` (seconds) in microseconds."""
    return tuple(float(np.percentile(v, k)) * 1e6 for k in (50, 99, 100))  # type: ignore[return-value]


def print_split(latency: dict[str, Any], pre_daqp: list[tuple[Any, ...]]) -> None:
    """The loop's own part of each step (loop step i minus anchor step i, the same data) and its tail by work class.

    Step ``i`` of the loop and step ``i`` of the anchor solve the same configuration (``qs`` cycled), so
    ``loop_i - anchor_i`` is what the loop adds to the same DAQP solve and kinematics, plus the noise of
    both measurements.  A class of steps is the steps with the same DAQP iteration count (the anchor's,
    on the same data): equal work for DAQP.  Each configuration recurs ``count / len(qs)`` times, so its
    median over those recurrences is the step's cost without the machine's noise.
    """
    n = len(pre_daqp)
    print("\nWhat the tail is made of (loop step i - anchor step i: the same configuration, the same DAQP problem):")
    for route in [r for r in latency if f"{r} anchor" in latency]:
        lat, _, rec = latency[route]
        alat, _, arec = latency[f"{route} anchor"]
        count = lat.shape[1]
        cfg = np.arange(count) % n
        it = arec.iterations
        act = np.array([active_bounds(arec.x[k], pre_daqp[cfg[k]]) for k in range(count)])
        lact = np.array([active_bounds(rec.x[k], pre_daqp[cfg[k]]) if np.isfinite(rec.x[k]).all() else -1
                         for k in range(count)])
        same_it = "n/a (the engine reports no count)" if (rec.iterations < 0).all() else \
            f"{100 * np.mean(rec.iterations == it):.1f} %"
        print(f"  {route}: DAQP iterations per step {it.min()}-{it.max()} (the anchor's), active sides "
              f"{act.min()}-{act.max()}; the loop's steps with the anchor's iteration count: {same_it}, with its "
              f"active sides: {100 * np.mean(lact == act):.1f} %")
        print(f"  {'':4s}{'clock':6s} {'part':34s} {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s} {'p99/p50':>8s}")
        for row, clock_name in ((0, "wall"), (1, "cpu")):
            L, A = lat[row], alat[row]
            medL = np.array([np.median(L[cfg == c]) for c in range(n)])
            medA = np.array([np.median(A[cfg == c]) for c in range(n)])
            parts = (("loop step", L), ("anchor step", A), ("loop's own part, per step", L - A),
                     ("loop's own part, per configuration", (medL - medA)[cfg]),
                     ("loop step, its configuration's median", medL[cfg]),
                     ("loop step minus that median (noise)", L - medL[cfg] + float(np.median(L))))
            for label, v in parts:
                p50, p99, mx = _pct(v)
                print(f"  {'':4s}{clock_name:6s} {label:34s} {p50:8.1f} {p99:8.1f} {mx:8.1f} {p99 / p50:8.2f}")
        print(f"  {'':4s}by DAQP iteration count (cpu clock; classes of >= 1 % of the steps):")
        print(f"  {'':4s}{'iterations':>10s} {'steps':>6s} {'active':>7s} {'loop p50':>9s} {'p99/p50':>8s} "
              f"{'anchor p50':>10s} {'p99/p50':>8s} {'own p50':>8s} {'own p99':>8s}")
        L, A = lat[1], alat[1]
        for value in np.unique(it):
            sel = it == value
            if sel.sum() < count // 100:
                continue
            lp50, lp99, _ = _pct(L[sel])
            ap50, ap99, _ = _pct(A[sel])
            op50, op99, _ = _pct(L[sel] - A[sel])
            acts = np.unique(act[sel])
            shown = f"{acts[0]}" if acts.size == 1 else f"{acts[0]}-{acts[-1]}"
            print(f"  {'':4s}{value:10d} {int(sel.sum()):6d} {shown:>7s} {lp50:9.1f} {lp99 / lp50:8.2f} "
                  f"{ap50:10.1f} {ap99 / ap50:8.2f} {op50:8.1f} {op99:8.1f}")
        print(f"  {'':4s}the work held fixed (cpu clock): {'p50 us':>8s} {'p99 us':>8s} {'max us':>8s} {'p99/p50':>8s} "
              f"{'p99-p50 us':>10s}")
        for label, key in ((f"the loop, {n} configurations", route),
                           ("the loop, one configuration", f"{route} one configuration"),
                           ("fixed numpy work, the loop's p50", f"{route} fixed work"),
                           (f"the anchor, {n} configurations", f"{route} anchor")):
            if key in latency:
                p50, p99, mx = _pct(latency[key][0][1])
                print(f"  {'':4s}{label:33s} {p50:8.1f} {p99:8.1f} {mx:8.1f} {p99 / p50:8.2f} {p99 - p50:10.1f}")
    gaps = machine_gaps()
    rate = gaps.shape[0]
    if rate:
        g50, g90, gmx = (float(np.percentile(gaps[:, 1], k)) * 1e6 for k in (50, 90, 100))
        every = float(np.median(np.diff(gaps[:, 0]))) * 1e3 if rate > 1 else float("nan")
        print(f"  this machine stops a running thread {rate} times a second (gaps > 5 us between two clock reads, "
              f"typically every {every:.2f} ms): p50 {g50:.1f} us, p90 {g90:.1f} us, max {gmx:.1f} us; a step of "
              f"T us contains one with probability about T x {rate / 1e6:.4f}")
        for route in [r for r in latency if f"{r} anchor" in latency]:
            t50 = float(np.median(latency[route][0][1])) * 1e6
            print(f"    {route}: p50 {t50:.1f} us, {100 * t50 * rate / 1e6:.1f} % of the steps contain a gap")
    else:
        print("  no gap > 5 us in 1 s of spinning")
    print("(noise: each step minus its configuration's median over its recurrences, shifted by the loop's p50: "
          "what is left when the work is held fixed; fixed numpy work: in-place products on a 16 KB array, as many "
          "as last the loop's median step: no allocation, no branch)")


if __name__ == "__main__":
    main()

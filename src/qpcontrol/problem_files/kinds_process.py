r"""Kinds of seed sections 2.3-2.7: the kinematic, pseudo-dynamic and dynamic processes with task costs.

A robot (``planar2``/``planar3``/``planar4``: planar arms of unit links; ``panda``: the 7-DoF
Franka arm; ``{urdf = "...", tip = "..."}``: a serial arm from its URDF beside the file,
:mod:`qpcontrol.problem_files.robots`) and its task maps (``position``: the end effector, :math:`\phi(q)`; ``joints``: the
configuration itself, a posture task) give the task costs linearised at the initial
configuration :math:`\hat q_t = q_0`:

* ``kinematic_process``: (45)-(49), :math:`q_{t+1} = q_t + u_t`, costs
  :math:`R_t = \sum_i J_i^\top C_i^{-1} J_i`, :math:`r_t = \sum_i J_i^\top C_i^{-1}(y^*_{i,t} - \phi_i(\hat q) + J_i\hat q)`;
* ``pseudo_dynamic_process``: (52)-(55) with (66)-(68), corrected :math:`B = (\tau^2, \tau)^\top` (errata E10);
* ``dynamic_process``: (59)-(62) with (66)-(68), :math:`M = M(q_0)`, :math:`F = F(q_0, \dot q_0)`.

A task is active at every step ``1..T`` (``target``) or only at its via-points (``via``; its
precision is 0 elsewhere).  The program is the whole-horizon QP of the resulting LQ problem; the
closed form is the Riccati rollout, and for the second-order processes the block recursion
(56)-(58)/(63)-(65) as corrected (errata E12) is the cross-check.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .kinds import Case, Kind
from .robots import is_spatial, make_robot, resolve_robot, robot_dof, robot_key, robot_label
from .schema import Key, fail

__all__ = ["KINDS", "make_robot", "task_map"]

MAPS = ("position", "joints")


def task_map(robot: Any, name: str) -> Any:
    """The casadi Function of a task map: the robot's end-effector position, or the identity on ``q``."""
    import casadi as ca

    if name == "position":
        return robot.fk
    q = ca.SX.sym("q", robot.dof)
    return ca.Function("joints", [q], [q], ["q"], ["y"])


def _map_size(robot: Any, map_name: str) -> int:
    if map_name == "joints":
        return robot_dof(robot)
    return 3 if is_spatial(robot) else 2


_VIA = (
    Key("t", "int", "the step at which the target holds (1..T)", "10", minimum=0),
    Key("target", "vector", "the task value wanted at that step", "[1.2, 1.5]", shape=("*",)),
)


def _task_keys(second_order: bool) -> tuple[Key, ...]:
    keys = [
        Key("map", "str", "the task variable: the end effector's position or the joint configuration", '"position"',
            choices=MAPS),
        Key("target", "vector", "the task value wanted at every step 1..T (or give via)", "[1.2, 1.5]", default=None,
            shape=("*",), in_template=True),
        Key("via", "tables", "via-points: targets at single steps (the task is inactive elsewhere)", "", default=None,
            keys=_VIA),
        Key("precision", "float", "precision of the task (C^-1 = precision * I; rho of eq. 66)", "100.0",
            default=1.0, minimum=0.0),
    ]
    if second_order:
        keys += [
            Key("velocity_target", "vector", "the task velocity wanted (eq. 66; default 0)", "[0.0, 0.0]",
                default=None, shape=("*",)),
            Key("nu", "float", "precision of the task velocity (nu of eq. 66)", "0.0", default=0.0, minimum=0.0),
        ]
    return tuple(keys)


def _keys(kind: str) -> tuple[Key, ...]:
    second = kind != "kinematic_process"
    keys = [
        robot_key("the robot: planar arms of 2-4 unit links, the 7-DoF Franka Panda, or an arm from its URDF",
                  default="planar3"),
        Key("q0", "vector", "initial configuration (also the linearisation point of the task maps)",
            "[0.3, 0.6, 0.9]", shape=("d",)),
        Key("T", "int", "horizon (steps)", "20", minimum=1, maximum=10_000),
        # torques against gravity need a small H in the template: with H = 1, tau = 0.1 OSQP and SCS stop at
        # their iteration limit on the planar3 template (measured here)
        Key("H", "weight", "control cost u'Hu (positive definite; a number means that multiple of I)",
            "0.001" if kind == "dynamic_process" else "1.0", shape=("d", "d"), definite="pd"),
    ]
    if second:
        keys += [
            Key("qd0", "vector", "initial joint velocity (default 0)", "[0.0, 0.0, 0.0]", default=None, shape=("d",)),
            Key("tau", "float", "the time step tau [s]", "0.05", minimum=1e-9),
            Key("W", "weight", "precision of the position noise of eq. (52)/(59) (default: none)", "1000.0",
                default=None, shape=("d", "d"), definite="pd"),
            Key("integrator", "str", "semi-implicit (eq. 52: q_{t+1} = q_t + tau qd_{t+1}) or explicit "
                "(q_{t+1} = q_t + tau qd_t, the case eqs. 56-58 are written for)", '"semi-implicit"',
                default="semi-implicit", choices=("semi-implicit", "explicit")),
        ]
    keys += [
        Key("Q", "matrix", "process-noise covariance (of q, or of the velocity for the second-order processes)",
            "[[0.001, 0.0, 0.0], [0.0, 0.001, 0.0], [0.0, 0.0, 0.001]]", default=None, shape=("d", "d"),
            definite="psd"),
        Key("tasks", "tables", "the task costs ([[data.tasks]] entries)", "", keys=_task_keys(second)),
    ]
    return tuple(keys)


def _finish(data: dict[str, Any], file: str) -> dict[str, Any]:
    data = {**data, "robot": resolve_robot(data["robot"], file)}
    robot, T = data["robot"], data["T"]
    dof = _map_size(robot, "joints")
    if data["q0"].size != dof:
        raise fail(file, "data.q0", f"must have shape ({dof},) for robot {robot_label(robot)!r}; got "
                   f"{data['q0'].shape}")
    for i, task in enumerate(data["tasks"]):
        where = f"data.tasks[{i}]"
        k = _map_size(robot, task["map"])
        if (task.get("target") is None) == (task.get("via") is None):
            raise fail(file, where, "give exactly one of `target` (every step) and `via` (single steps)")
        for key in ("target", "velocity_target"):
            v = task.get(key)
            if v is not None and v.size != k:
                raise fail(file, f"{where}.{key}", f"must have shape ({k},) for map {task['map']!r} of robot "
                           f"{robot_label(robot)!r}; got {v.shape}")
        for j, via in enumerate(task.get("via") or []):
            if not 1 <= via["t"] <= T:
                raise fail(file, f"{where}.via[{j}].t", f"must be a step in 1..{T}; got {via['t']}")
            if via["target"].size != k:
                raise fail(file, f"{where}.via[{j}].target", f"must have shape ({k},) for map {task['map']!r}; "
                           f"got {via['target'].shape}")
    return data


def _schedule(task: dict[str, Any], T: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Targets (T+1, k) and the steps where the task is active (T+1,) of one task."""
    target, active = np.zeros((T + 1, k)), np.zeros(T + 1, dtype=bool)
    if task.get("via") is None:
        target[:] = task["target"]
        active[1:] = True
    else:
        for via in task["via"]:
            target[via["t"]] = via["target"]
            active[via["t"]] = True
    return target, active


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b), initial=0.0) / max(1.0, float(np.max(np.abs(b), initial=0.0))))


def _build(kind: str, data: dict[str, Any]) -> Case:
    from .. import (DynamicTask, KinematicTask, build_lq_qp, dynamic_process, dynamic_task_costs,
                    kinematic_process, kinematic_task_costs, pseudo_dynamic_process, riccati, riccati_structured,
                    rollout)

    robot = make_robot(data["robot"])
    T, d, q0 = data["T"], robot.dof, data["q0"]
    qhat = np.tile(q0, (T + 1, 1))
    H = np.broadcast_to(data["H"], (T, d, d))
    schedules = []
    for task in data["tasks"]:
        phi = task_map(robot, task["map"])
        schedules.append((task, phi, *_schedule(task, T, phi.numel_out(0))))
    if kind == "kinematic_process":
        proc = kinematic_process(d, T, data.get("Q"))
        R, r = kinematic_task_costs([KinematicTask(phi, tgt, np.where(on, task["precision"], 0.0))
                                     for task, phi, tgt, on in schedules], qhat)
        x0 = q0
    else:
        qd0 = data.get("qd0", np.zeros(d))
        if kind == "pseudo_dynamic_process":
            proc = pseudo_dynamic_process(d, T, data["tau"], data.get("W"), data.get("Q"), data["integrator"])
        else:
            M = robot.evaluate("mass_matrix", q0)
            F = robot.evaluate("bias", q0, qd0)
            proc = dynamic_process(T, data["tau"], M, F, data.get("W"), data.get("Q"), data["integrator"])
        tasks = [DynamicTask(phi, tgt, task.get("velocity_target", np.zeros(tgt.shape[1])),
                             np.where(on, task["precision"], 0.0), np.where(on, task["nu"], 0.0))
                 for task, phi, tgt, on in schedules]
        R, r = dynamic_task_costs(tasks, qhat)
        x0 = np.concatenate([q0, qd0])
    R[0], r[0] = 0.0, 0.0  # x_0 is given: its cost is a constant
    prob = proc.problem(R, r, H)
    # the QP is the noise-free problem: same policy, value without the noise terms tr(V_{t+1} Q_t)
    res = riccati(prob.with_noise(np.zeros_like(prob.Q)))
    traj = rollout(prob, x0, res)
    J0 = res.value(0, x0)
    if kind == "kinematic_process":
        cross = abs(traj.cost - J0) / max(1.0, abs(J0))
        what = "Riccati rollout of the kinematic process (eqs. 24-27, 45-49)"
    else:
        st = riccati_structured(prob.with_noise(np.zeros_like(prob.Q)), proc)
        cross = max(_rel(st.K, res.K), _rel(st.V, res.V), _rel(st.k, res.k))
        what = "Riccati rollout (eqs. 24-27); cross-check: the block recursion (56)-(58)/(63)-(65), corrected"
    prog = build_lq_qp(prob, x0).compile()
    extras = {"x": traj.x, "u": traj.u, "robot": data["robot"], "d": d,
              "targets": [(task["map"], tgt, on) for task, _, tgt, on in schedules]}
    return Case(prog, {"x": traj.x, "u": traj.u}, J0, what, cross_check=cross, extras=extras)


def _plot(case: Case, solution: Any, fig: Any) -> None:
    """The arm along the closed-form trajectory with its targets, and the joint trajectories.

    Equal aspect and metres; each target's miss is written beside it (soft tasks trade precision against the
    control cost).
    """
    from ..teaching.figures import joint_positions

    d, name = case.extras["d"], case.extras["robot"]
    x = case.extras["x"][:, :d]
    robot = make_robot(name)
    if is_spatial(name):
        ax = fig.add_subplot(1, 2, 1, projection="3d")
    else:
        ax = fig.add_subplot(1, 2, 1)
    ee = np.array([robot.evaluate("fk", q) for q in x])
    if not is_spatial(name):
        lengths = np.asarray(getattr(robot, "lengths", np.ones(d)), dtype=float)
        for k, t in enumerate(range(0, x.shape[0], max(1, x.shape[0] // 6))):
            pts = joint_positions(x[t], lengths)
            ax.plot(pts[:, 0], pts[:, 1], "-o", color="0.6", lw=1, ms=3, label="arm (every few steps)" if k == 0 else None)
        ax.plot(0, 0, "ks", ms=7)
    ax.plot(*ee.T, "b-", label="end effector (closed form)")
    if solution is not None:
        qs = np.asarray(solution["x"])[:, :d]
        ax.plot(*np.array([robot.evaluate("fk", q) for q in qs]).T, "r--", label="QP solution")
    misses: list[float] = []
    for mapname, tgt, on in case.extras["targets"]:
        if mapname == "position":
            ax.plot(*tgt[on].T, "k*", ms=10, label="targets" if not misses else None)
            for k in np.flatnonzero(on).tolist():
                miss = float(np.linalg.norm(ee[k] - tgt[k]))
                misses.append(miss)
                if not is_spatial(name):
                    ax.annotate(f"t = {k}: miss {miss:.2f} m", tgt[k], textcoords="offset points", xytext=(6, 6),
                                fontsize="x-small")
    if not is_spatial(name):
        ax.set(aspect="equal", xlabel="x [m]", ylabel="y [m]")
    ax.legend(fontsize="x-small", loc="lower left")
    note = f" (largest miss {max(misses):.2f} m: the tasks are soft)" if misses and max(misses) > 0.01 else ""
    ax.set_title(f"{robot_label(name)}: task space{note}", fontsize="small")
    ax2 = fig.add_subplot(1, 2, 2)
    for i in range(d):
        ax2.plot(x[:, i], label=f"q{i + 1}")
    ax2.set_xlabel("time step t")
    ax2.set_ylabel("joint angle [rad]")
    ax2.legend(fontsize="small")


def _kind(name: str, summary: str, eqs: str) -> Kind:
    return Kind(name, summary, eqs, _keys(name), lambda data, expected: _build(name, data), finish=_finish,
                plot=_plot)


KINDS = [
    _kind("kinematic_process", "kinematic control q_{t+1} = q_t + u_t with task costs, against Riccati",
          "(45)-(49)"),
    _kind("pseudo_dynamic_process", "the pseudo-dynamic process (accelerations as controls) with task costs",
          "(52)-(58), (66)-(68)"),
    _kind("dynamic_process", "the dynamic process (torques, M and F of the robot at q0) with task costs",
          "(59)-(68)"),
]

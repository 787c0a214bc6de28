r"""Kinds of seed section 3 (eqs. 69-96): the quadratic loss, ridge regression, the IK laws and operational space control.

Every kind takes its task Jacobians written as matrices, or from a robot at a configuration
(``robot``, ``q``: a named robot or ``{urdf = "...", tip = "..."}``; task maps ``position``,
``pose`` (3-D arms: position and orientation rows),
``joints``, or one row ``x``/``y``/``z``), and optional joint limits.  The program is the law's
own QP builder (``build_<law>_qp``); the closed form is the law itself, and a second, dense numpy
solve written here is the cross-check.  Where the limits are active at the closed-form answer,
the closed form no longer applies: the solvers are then compared with each other (their median
objective), and a file whose limits admit no velocity at all expects ``infeasible``.

* ``quadratic_loss`` (69)-(74), ``ridge`` (section 3.2), ``motion_rate`` (78)-(79),
  ``regularized_ik`` (83)-(85), ``multitask_ik`` (88)-(90);
* ``prioritized_ik`` (93)-(94) and ``hierarchical`` (the same stack with joint limits): each solver
  runs :func:`qpcontrol.solve_hierarchical`, the lexicographic sequence of QPs; cross-check: a
  lexicographic least-squares solve by null-space bases written here;
* ``eps_limit``: the law (89) with :math:`C_i = \varepsilon^{p_i} I` along :math:`\varepsilon \to 0`
  (the claim after eq. 94); the solvers take the QP at ``qp_eps``; ``qpcontrol plot`` draws the
  convergence curve on log-log axes;
* ``operational_space`` (95)-(96): the torque QP, ``H = M^{-1}`` by default.

Its schema needs nothing; its builders need the section-3 laws in ``qpcontrol``: while they are
missing, a file of these kinds is reported as unavailable (:func:`missing_laws`), not as an error.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from .kinds import Case, Kind
from .robots import has_limits, is_spatial, make_robot, resolve_robot, robot_dof, robot_key, robot_label
from .schema import REQUIRED, Key, check_sides, fail

__all__ = ["KINDS", "LAWS"]

#: the section-3 names this module needs from ``qpcontrol``.
LAWS = ("quadratic_loss_minimizer", "build_quadratic_loss_qp", "ridge_regression", "build_ridge_regression_qp",
        "motion_rate", "build_motion_rate_qp", "regularized_ik", "build_regularized_ik_qp", "multitask_ik",
        "build_multitask_ik_qp", "prioritized_ik", "solve_hierarchical", "HierarchyLevel", "build_prioritized_ik_qp",
        "eps_limit", "eps_regularized_ik", "eps_schedule", "operational_space", "build_operational_space_qp",
        "JointLimits")


class _Laws:
    """The section-3 laws, looked up on first use (the schema above them needs none)."""

    def __getitem__(self, name: str) -> Any:
        return getattr(importlib.import_module("qpcontrol"), name)


L = _Laws()

MAPS = ("position", "pose", "joints", "x", "y", "z")


# ------------------------------------------------------------------------------------------- keys
def _robot_keys(need_q: bool = False) -> list[Key]:
    return [
        robot_key("take the Jacobians from this robot at configuration q (instead of writing J)"),
        Key("q", "vector", "the configuration (for robot Jacobians and position limits)", "[0.3, 0.6, 0.9]",
            default=None, shape=("n",), in_template=True),
    ]


_LIMITS = Key("limits", "table", "joint limits of the step (JointLimits): velocity box, position box over dt", "",
              default=None, keys=(
                  Key("dq_min", "vector", "lower joint-velocity bounds (-inf: none)", "[-1.0, -1.0, -1.0]",
                      default=None, shape=("n",), finite=False),
                  Key("dq_max", "vector", "upper joint-velocity bounds (inf: none)", "[1.0, 1.0, 1.0]", default=None,
                      shape=("n",), finite=False),
                  Key("q_min", "vector", "lower joint-position bounds, applied to q + dt dq", "[-2.0, -2.0, -2.0]",
                      default=None, shape=("n",), finite=False),
                  Key("q_max", "vector", "upper joint-position bounds", "[2.0, 2.0, 2.0]", default=None,
                      shape=("n",), finite=False),
                  Key("dt", "float", "the step duration", "1.0", default=1.0, minimum=1e-9),
                  Key("robot", "bool", "use the robot's published limits (q_min, q_max, dq_max of the Panda or of "
                      "the URDF's <limit> tags)", "true",
                      default=False),
              ))


def _single_task_keys(soft: bool, target: str = "ydot") -> list[Key]:
    keys = [
        Key("map", "str", "the task of the robot's Jacobian (with robot and q)", '"position"', default="position",
            choices=MAPS),
        Key("J", "matrix", "the task Jacobian (instead of robot and q)", "[[1.0, 0.5, 0.2], [0.0, 1.0, 0.4]]",
            default=None, shape=("d", "n")),
        Key(target, "vector", "the desired task velocity", "[0.1, -0.2]", shape=("d",)),
        Key("W", "weight", "metric of the joint velocities (positive definite; a number: that multiple of I)", "1.0",
            shape=("n", "n"), definite="pd"),
    ]
    if soft:
        keys.append(Key("C", "weight", "covariance of the task error (positive definite)", "0.01", shape=("d", "d"),
                        definite="pd"))
    return keys


_H = Key("h", "vector", "null-space motion h (default 0)", "[0.0, 0.0, 0.0]", default=None, shape=("n",))

_TASK = (
    Key("map", "str", "the task of the robot's Jacobian (with robot and q)", '"position"', default="position",
        choices=MAPS),
    Key("J", "matrix", "the task Jacobian (instead of robot and q)", "[[1.0, 0.5, 0.2]]", default=None,
        shape=("*", "n")),
    Key("ydot", "vector", "the desired task velocity", "[0.1, -0.2]", shape=("*",)),
    Key("C", "weight", "covariance of the task error (multitask_ik only; positive definite)", "0.01", default=None,
        shape=("*", "*"), definite="pd"),
)
_TASKS = Key("tasks", "tables", "the tasks, highest priority first ([[data.tasks]] entries)", "", keys=_TASK)
_W_OPT = Key("W", "weight", "metric of the joint velocities (default I)", "1.0", default=None, shape=("n", "n"),
             definite="pd")


# ------------------------------------------------------------------------------------ helpers
def _jacobian(robot: Any, q: np.ndarray, task: str) -> np.ndarray:
    J = robot.evaluate("jacobian", q)
    n = J.shape[1]
    if task == "joints":
        return np.eye(n)
    rows = {"position": slice(0, J.shape[0] if J.shape[0] == 2 else 3), "pose": slice(0, 6),
            "x": slice(0, 1), "y": slice(1, 2), "z": slice(2, 3)}[task]
    return J[rows]


def _resolve_J(data: dict[str, Any], entry: dict[str, Any], file: str, where: str) -> np.ndarray:
    if entry.get("J") is not None:
        return np.asarray(entry["J"])
    if data.get("robot") is None or data.get("q") is None:
        raise fail(file, f"{where}.J" if where else "data.J", "give J, or robot and q for the robot's Jacobian")
    robot = data["robot"]
    task = entry.get("map", "position")
    if task in ("pose", "z") and not is_spatial(robot):
        raise fail(file, f"{where}.map" if where else "data.map", f"task {task!r} needs a 3-D robot ('panda' or a "
                   "URDF arm)")
    return _jacobian(make_robot(robot), data["q"], task)


def _finish_robot(data: dict[str, Any], file: str) -> dict[str, Any]:
    robot = data.get("robot")
    if robot is not None:
        robot = resolve_robot(robot, file)
        data = {**data, "robot": robot}
        dof = robot_dof(robot)
        if data.get("q") is None:
            raise fail(file, "data.q", f"robot {robot_label(robot)!r} needs its configuration q")
        if data["q"].size != dof:
            raise fail(file, "data.q", f"must have shape ({dof},) for robot {robot_label(robot)!r}; got "
                       f"{data['q'].shape}")
    lim = data.get("limits")
    if lim is not None and lim.get("robot") and (robot is None or not has_limits(robot)):
        raise fail(file, "data.limits.robot", "only the robot 'panda' and URDF arms have published limits")
    check_sides(file, lim, "dq_min", "dq_max", "data.limits")
    check_sides(file, lim, "q_min", "q_max", "data.limits")
    return data


def _robot_unused(data: dict[str, Any], file: str, why: str) -> None:
    """Refuse a robot no part of the problem uses (its Jacobian replaced by J, no published limits asked for)."""
    lim = data.get("limits") or {}
    if data.get("robot") is not None and not lim.get("robot"):
        raise fail(file, "data.robot", f"is not used: {why}; give J, or robot and q, not both")


def _finish_single(data: dict[str, Any], file: str) -> dict[str, Any]:
    if data.get("J") is not None:
        _robot_unused(data, file, "data.J is the task Jacobian, so the robot's at q would be ignored")
    data = _finish_robot(data, file)
    J = _resolve_J(data, data, file, "")
    for key in ("ydot", "y"):
        if key in data and data[key].size != J.shape[0]:
            raise fail(file, f"data.{key}", f"must have shape ({J.shape[0]},) for the task Jacobian; got {data[key].shape}")
    if data.get("C") is not None and data["C"].shape[0] != J.shape[0]:
        raise fail(file, "data.C", f"must have shape {(J.shape[0],) * 2}; got {data['C'].shape}")
    return {**data, "J": J}


def _finish_tasks(data: dict[str, Any], file: str) -> dict[str, Any]:
    if data["tasks"] and all(t.get("J") is not None for t in data["tasks"]):
        _robot_unused(data, file, "every task gives its own J, so the robot's Jacobians would be ignored")
    data = _finish_robot(data, file)
    tasks = []
    for i, t in enumerate(data["tasks"]):
        where = f"data.tasks[{i}]"
        J = _resolve_J(data, t, file, where)
        if t["ydot"].size != J.shape[0]:
            raise fail(file, f"{where}.ydot", f"must have shape ({J.shape[0]},) for its Jacobian; got {t['ydot'].shape}")
        C = t.get("C")
        if C is not None and C.ndim == 0:
            C = float(C) * np.eye(J.shape[0])
        if C is not None and C.shape != (J.shape[0],) * 2:
            raise fail(file, f"{where}.C", f"must have shape {(J.shape[0],) * 2}; got {C.shape}")
        tasks.append({**t, "J": J, "C": C})
    return {**data, "tasks": tasks}


def _limits(data: dict[str, Any]) -> Any:
    lim = data.get("limits")
    if lim is None:
        return None
    kw = {k: lim.get(k) for k in ("dq_min", "dq_max", "q_min", "q_max")}
    if lim.get("robot"):
        r = make_robot(data["robot"])
        kw = {"dq_min": -r.dq_max, "dq_max": r.dq_max, "q_min": r.q_min, "q_max": r.q_max,
              **{k: v for k, v in kw.items() if v is not None}}
    return L["JointLimits"](dt=lim["dt"], **kw)


def _inside(limits: Any, n: int, q: Any, x: np.ndarray) -> bool:
    """True if the closed-form step ``x`` respects the limits (then the closed form is the reference)."""
    if limits is None:
        return True
    lo, hi = limits.box(n, q)
    tol = 1e-9 * max(1.0, float(np.max(np.abs(x))))
    return bool(np.all(x >= lo - tol) and np.all(x <= hi + tol))


def _case(prog: Any, var: str, x: np.ndarray, what: str, cross: float | None, limits: Any = None, q: Any = None,
          expected: dict[str, Any] | None = None, extras: dict[str, Any] | None = None) -> Case:
    """A case compared with the closed form ``x`` of variable ``var``, or by consensus where limits cut it off."""
    extras = {"x": x, "var": var, **(extras or {})}
    if limits is not None:
        extras["box"] = limits.box(x.size, q)
    if expected and expected.get("status", "optimal") != "optimal":
        return Case(prog, {}, None, f"{what}; the file expects {expected['status']}", extras=extras)
    flat = np.zeros(prog.n)
    flat[prog.variables[var].ravel()] = np.ravel(x)
    if _inside(limits, x.size, q, x):
        return Case(prog, {var: x}, prog.objective(flat), what, cross_check=cross, extras=extras)
    return Case(prog, {}, None, f"{what}: violated by the active limits, so the solvers' median objective is the "
                "reference", extras=extras)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b), initial=0.0) / max(1.0, float(np.max(np.abs(b), initial=0.0))))


def _arm(data: dict[str, Any], targets: list[np.ndarray]) -> dict[str, Any]:
    """What the picture of an IK case needs: the robot, its configuration and the task velocities."""
    return {"robot": data.get("robot"), "q": data.get("q"), "targets": targets}


def _h(data: dict[str, Any], n: int) -> np.ndarray:
    return data.get("h", np.zeros(n))


# ------------------------------------------------------------------------------------- builders
def _build_quadratic_loss(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    J, y, W, C = data["J"], data["y"], data["W"], data["C"]
    h = _h(data, J.shape[1])
    x = L["quadratic_loss_minimizer"](J, y, W, C, h)
    Ci = np.linalg.inv(C)
    dense = np.linalg.solve(J.T @ Ci @ J + W, J.T @ Ci @ y + W @ h)  # eq. (70), written out
    prog = L["build_quadratic_loss_qp"](J, y, W, C, h).compile()
    return _case(prog, "q", x, "quadratic_loss_minimizer (eqs. 70-74); cross-check: (70) by numpy", _rel(dense, x),
                 expected=expected)


def _ridge_generate(rnd: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    return {"X": rng.standard_normal((rnd["d"], rnd["n"])), "y": rng.standard_normal(rnd["d"])}


def _build_ridge(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    X, y, lam = data["X"], data["y"], data["lam"]
    x = L["ridge_regression"](X, y, lam)
    n = X.shape[1]
    aug = np.linalg.lstsq(np.vstack([X, np.sqrt(lam) * np.eye(n)]), np.concatenate([y, np.zeros(n)]), rcond=None)[0]
    prog = L["build_ridge_regression_qp"](X, y, lam).compile()
    var = next(iter(prog.variables))
    return _case(prog, var, x, "ridge_regression (section 3.2); cross-check: least squares on [X; sqrt(lam) I]",
                 _rel(aug, x), expected=expected)


def _kkt_eq(W: np.ndarray, g: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The minimiser of x'Wx + 2 g'x subject to A x = b, by one dense KKT solve."""
    n, m = W.shape[0], A.shape[0]
    K = np.block([[W, A.T], [A, np.zeros((m, m))]])
    return np.linalg.lstsq(K, np.concatenate([-g, b]), rcond=None)[0][:n]


def _build_motion_rate(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    J, yd, W = data["J"], data["ydot"], data["W"]
    gH = data.get("grad_H", np.zeros(J.shape[1]))
    lim, q = _limits(data), data.get("q")
    x = L["motion_rate"](J, yd, W, gH)
    prog = L["build_motion_rate_qp"](J, yd, W, gH, limits=lim, q=q).compile()
    return _case(prog, "dq", x, "motion_rate (eq. 79); cross-check: the KKT system of (78) by numpy",
                 _rel(_kkt_eq(W, gH, J, yd), x), lim, q, expected, _arm(data, [yd]))


def _build_regularized(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    J, yd, W, C = data["J"], data["ydot"], data["W"], data["C"]
    h = _h(data, J.shape[1])
    lim, q = _limits(data), data.get("q")
    x = L["regularized_ik"](J, yd, W, C, h)
    Ci = np.linalg.inv(C)
    dense = np.linalg.solve(J.T @ Ci @ J + W, J.T @ Ci @ yd + W @ h)
    prog = L["build_regularized_ik_qp"](J, yd, W, C, h, limits=lim, q=q).compile()
    return _case(prog, "dq", x, "regularized_ik (eqs. 84-85); cross-check: the normal equations by numpy",
                 _rel(dense, x), lim, q, expected, _arm(data, [yd]))


def _build_multitask(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    tasks = data["tasks"]
    Js, yds = [t["J"] for t in tasks], [t["ydot"] for t in tasks]
    Cs = [t["C"] if t.get("C") is not None else np.eye(t["J"].shape[0]) for t in tasks]
    n = Js[0].shape[1]
    W, h = data["W"], _h(data, n)
    lim, q = _limits(data), data.get("q")
    x = L["multitask_ik"](Js, yds, Cs, W, h)
    A = sum(Jt.T @ np.linalg.solve(C, Jt) for Jt, C in zip(Js, Cs)) + W
    b = sum(Jt.T @ np.linalg.solve(C, yd) for Jt, yd, C in zip(Js, yds, Cs)) + W @ h
    prog = L["build_multitask_ik_qp"](Js, yds, Cs, W, h, limits=lim, q=q).compile()
    return _case(prog, "dq", x, "multitask_ik (eq. 89); cross-check: the summed normal equations (90) by numpy",
                 _rel(np.linalg.solve(A, b), x), lim, q, expected, _arm(data, yds))


def _lexicographic(Js: list[np.ndarray], yds: list[np.ndarray], W: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Lexicographic least squares by null-space bases (SVD), then min ||x - h||_W: independent of (93)."""
    n = W.shape[0]
    x, Z = np.zeros(n), np.eye(n)
    for J, y in zip(Js, yds):
        if Z.shape[1] == 0:
            break
        A = J @ Z
        z = np.linalg.lstsq(A, y - J @ x, rcond=None)[0]
        x = x + Z @ z
        U, s, Vt = np.linalg.svd(A)
        rank = int(np.sum(s > 1e-10 * max(1.0, s.max(initial=0.0))))
        Z = Z @ Vt[rank:].T
    if Z.shape[1]:
        x = x + Z @ np.linalg.solve(Z.T @ W @ Z, Z.T @ W @ (h - x))
    return x


class _Hierarchical:
    """The per-solver procedure of the prioritised kinds: ``solve_hierarchical`` with that solver."""

    def __init__(self, levels: list[Any], W: np.ndarray, h: np.ndarray, limits: Any, q: Any) -> None:
        self.levels, self.W, self.h, self.limits, self.q = levels, W, h, limits, q

    def __call__(self, solver: str) -> dict[str, np.ndarray]:
        sol = L["solve_hierarchical"](self.levels, solver, limits=self.limits, q=self.q, W=self.W, h=self.h)
        return {"dq": np.asarray(sol.dq)}

    def objective(self, values: dict[str, np.ndarray]) -> float:
        """The last level's objective ``(dq - h)' W (dq - h)``, the same for the closed form and every solver."""
        e = values["dq"] - self.h
        return float(e @ self.W @ e)


def _build_prioritized(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    tasks = data["tasks"]
    Js, yds = [t["J"] for t in tasks], [t["ydot"] for t in tasks]
    n = Js[0].shape[1]
    W = data.get("W", np.eye(n))
    h = _h(data, n)
    lim, q = _limits(data), data.get("q")
    levels = [L["HierarchyLevel"](J=J, target=y, name=f"task {i}") for i, (J, y) in enumerate(zip(Js, yds))]
    x = np.asarray(L["prioritized_ik"](Js, yds, W, h).dq)
    prog = L["build_prioritized_ik_qp"](levels, limits=lim, q=q).compile()  # level 1: for the capabilities
    run = _Hierarchical(levels, W, h, lim, q)
    cross = _rel(_lexicographic(Js, yds, W, h), x)
    what = "prioritized_ik (eqs. 93-94); cross-check: lexicographic least squares by null-space bases"
    if expected.get("status", "optimal") != "optimal":
        case = Case(prog, {}, None, what)
    elif _inside(lim, n, q, x):
        case = Case(prog, {"dq": x}, run.objective({"dq": x}), what, cross_check=cross)
    else:
        case = Case(prog, {}, None, f"{what}: violated by the active limits, so the solvers' median objective is the "
                    "reference")
    case.extras.update(x=x, var="dq", runner=run, objective_of=run.objective, **_arm(data, yds))
    if lim is not None:
        case.extras["box"] = lim.box(n, q)
    return case


def _build_eps(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    tasks = data["tasks"]
    Js, yds = [t["J"] for t in tasks], [t["ydot"] for t in tasks]
    n = Js[0].shape[1]
    W = data.get("W", np.eye(n))
    h = _h(data, n)
    eps = np.asarray(data["eps"], dtype=float)
    res = L["eps_limit"](Js, yds, W, h, eps=eps, schedule=data["schedule"])
    e = data.get("qp_eps", float(eps[0]))
    p, pW = L["eps_schedule"](data["schedule"], len(Js))
    Cs = [e ** pi * np.eye(J.shape[0]) for pi, J in zip(p, Js)]
    x = np.asarray(L["eps_regularized_ik"](Js, yds, e, W, h, schedule=data["schedule"]))
    law89 = L["multitask_ik"](Js, yds, Cs, e ** pW * W, h)
    prog = L["build_multitask_ik_qp"](Js, yds, Cs, e ** pW * W, h).compile()
    return _case(prog, "dq", x, f"eps_regularized_ik at eps = {e:g} (claim after eq. 94); cross-check: law (89) with "
                 "C_i = eps^p_i I", _rel(law89, x), expected=expected,
                 extras={"eps": res.eps, "distances": res.distances, "order": res.order, "schedule": data["schedule"],
                         "schedules": _both_schedules(Js, yds, W, h, eps, data["schedule"])})


def _both_schedules(Js: list, yds: list, W: Any, h: Any, eps: Any, schedule: Any) -> dict[str, tuple[Any, float]]:
    """For the plot: the distance curves of the notes' and the corrected schedule (E22), when a named one is used."""
    if not isinstance(schedule, str):
        return {}
    out = {}
    for name in ("notes", "corrected"):
        r = L["eps_limit"](Js, yds, W, h, eps=eps, schedule=name)
        out[name] = (r.distances, r.order)
    return out


def _finish_eps(data: dict[str, Any], file: str) -> dict[str, Any]:
    data = _finish_tasks(data, file)
    eps = np.asarray(data["eps"], dtype=float)
    if eps.ndim != 1 or eps.size < 2 or np.any(eps <= 0) or np.any(eps >= 1) or np.any(np.diff(eps) >= 0):
        raise fail(file, "data.eps", f"must be at least two strictly decreasing values in (0, 1); got {eps.tolist()}")
    return data


def _build_osc(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    robot = make_robot(data["robot"])
    q, qd = data["q"], data.get("qd", np.zeros(data["q"].size))
    J = _jacobian(robot, q, data["map"])
    rows = J.shape[0]
    Jfull = robot.evaluate("jacobian_dot", q, qd)
    Jdot = Jfull[:rows] if data["map"] != "joints" else np.zeros_like(J)
    M, F = robot.evaluate("mass_matrix", q), robot.evaluate("bias", q, qd)
    H = np.linalg.inv(M) if data.get("H") is None else data["H"]
    H = 0.5 * (H + H.T)
    h = _h(data, J.shape[1])
    yddot = data["yddot"]
    if yddot.size != rows:
        raise fail("<problem>", "data.yddot", f"must have shape ({rows},) for map {data['map']!r}")
    u = L["operational_space"](J, Jdot, qd, yddot, M, F, H, h)
    T = J @ np.linalg.inv(M)
    b = yddot - Jdot @ qd - T @ F
    prog = L["build_operational_space_qp"](J, Jdot, qd, yddot, M, F, H, h, u_min=data.get("u_min"),
                                           u_max=data.get("u_max")).compile()
    lim = None
    if data.get("u_min") is not None or data.get("u_max") is not None:
        lim = L["JointLimits"](dq_min=data.get("u_min"), dq_max=data.get("u_max"))
    return _case(prog, "u", u, "operational_space (eq. 96); cross-check: the KKT system of (95) by numpy",
                 _rel(_kkt_eq(H, -H @ h, T, b), u), lim, None, expected, {"robot": data["robot"]})


def _finish_osc(data: dict[str, Any], file: str) -> dict[str, Any]:
    data = _finish_robot(data, file)
    if data["map"] in ("pose", "z") and not is_spatial(data["robot"]):
        raise fail(file, "data.map", f"task {data['map']!r} needs a 3-D robot ('panda' or a URDF arm)")
    check_sides(file, data, "u_min", "u_max")
    robot = make_robot(data["robot"])
    J = _jacobian(robot, data["q"], data["map"])
    rank = np.linalg.matrix_rank(J)
    if rank < J.shape[0]:
        s = np.linalg.svd(J, compute_uv=False)
        raise fail(file, "data.q", f"is a singular configuration of robot {robot_label(data['robot'])!r} for map "
                   f"{data['map']!r}: its task Jacobian ({J.shape[0]}x{J.shape[1]}) has rank {rank} < {J.shape[0]} "
                   f"(smallest singular value {s[-1]:.3g}), so the task acceleration (95)-(96) cannot be imposed; "
                   "choose another q or fewer task rows")
    return data


# ----------------------------------------------------------------------------------------- plots
def _plot_arm(case: Case, values: Any, fig: Any) -> None:
    """The arm at q with its task velocities (planar robots, equal aspect, metres), and the joint velocities."""
    from ..teaching.figures import joint_positions

    x = np.asarray(case.extras["x"]).ravel()
    got = None if values is None else np.asarray(values.get(case.extras.get("var", "dq"), x)).ravel()
    robot, q = case.extras.get("robot"), case.extras.get("q")
    planar = robot is not None and not is_spatial(robot) and q is not None
    ax = fig.add_subplot(1, 2 if planar else 1, 2 if planar else 1)
    idx = np.arange(x.size)
    ax.bar(idx - 0.2, x, width=0.4, label="closed form")
    if got is not None:
        ax.bar(idx + 0.2, got, width=0.4, label="QP solution")
    box = case.extras.get("box")
    if box is not None:
        for lo, hi, i in zip(*box, idx):
            ax.plot([i - 0.45, i + 0.45], [lo, lo], "k-", lw=1)
            ax.plot([i - 0.45, i + 0.45], [hi, hi], "k-", lw=1)
        ax.plot([], [], "k-", lw=1, label="limits")
        finite = np.concatenate([x, *(b[np.isfinite(b)] for b in box)])
        ax.set_ylim(1.3 * min(finite.min(), 0), 1.3 * max(finite.max(), 0) + 1e-12)
    ax.set_xticks(idx, [str(i + 1) for i in idx])
    ax.set_xlabel("joint")
    ax.set_ylabel("torque u [N m]" if case.extras.get("var") == "u" else "joint velocity dq [rad/s]")
    ax.legend(fontsize="small")
    if not planar or robot is None or q is None:
        return
    model = make_robot(robot)
    arm = fig.add_subplot(1, 2, 1)
    lengths = np.asarray(getattr(model, "lengths", np.ones(np.size(q))), dtype=float)
    pts = joint_positions(q, lengths)
    arm.plot(pts[:, 0], pts[:, 1], "-o", color="0.4", lw=3, label="arm at q")
    arm.plot(0, 0, "ks", ms=7)
    J = model.evaluate("jacobian", q)
    tip = pts[-1]
    arrows = [(ydot, "k", 0.012, "task velocity") for ydot in case.extras.get("targets", []) if ydot.size == 2]
    arrows.append((J @ x, "C0", 0.008, "closed form J dq"))
    if got is not None:
        arrows.append((J @ got, "C1", 0.004, "QP solution J dq"))
    ends = [pts]
    for v, color, width, label in arrows:
        arm.arrow(*tip, *v, color=color, width=width, length_includes_head=True, label=label)
        ends.append((tip + v)[None, :])
    # equal aspect on a box that holds the arm and every arrow, at least 60 % of the reach in each direction, so that
    # a stretched arm is not squashed into a strip
    allp = np.vstack(ends)
    reach = float(np.sum(lengths))
    centre = 0.5 * (allp.min(axis=0) + allp.max(axis=0))
    half = np.maximum(0.5 * (allp.max(axis=0) - allp.min(axis=0)), 0.3 * reach) + 0.1 * reach
    arm.set(xlim=(centre[0] - half[0], centre[0] + half[0]), ylim=(centre[1] - half[1], centre[1] + half[1]),
            aspect="equal", xlabel="x [m]", ylabel="y [m] (task velocities in m/s)")
    arm.legend(fontsize="small", loc="best")
    smin = np.linalg.svd(J, compute_uv=False)[-1]
    arm.set_title(f"{robot} at q: smallest singular value of J = {smin:.2g}")


def _plot_eps(case: Case, solution: Any, fig: Any) -> None:
    """The eps -> 0 convergence curves on log-log axes: the file's schedule and, for a named one, the other (E22)."""
    ax = fig.add_subplot(1, 1, 1)
    e = case.extras["eps"]
    curves = case.extras.get("schedules") or {str(case.extras["schedule"]): (case.extras["distances"],
                                                                               case.extras["order"])}
    for name, (d, order) in curves.items():
        pos = d > 0
        mine = " (this file)" if name == case.extras["schedule"] else ""
        ax.loglog(e[pos], d[pos], "o-" if mine else "s--", label=f"schedule {name!r}{mine}: fitted order {order:.2f}")
    ax.set_xlabel("eps")
    ax.set_ylabel("distance to prioritized IK (93)-(94)")
    ax.set_title("the notes' schedule levels off (a damped last task, E22); the corrected one converges")
    ax.invert_xaxis()
    ax.legend(fontsize="small")


# ----------------------------------------------------------------------------------------- kinds
_QL_RANDOM = (Key("seed", "int", "seed of the generator", "3", minimum=0),
              Key("d", "int", "rows of X (samples)", "20", default=20, minimum=1, maximum=20_000),
              Key("n", "int", "columns of X (features)", "5", default=5, minimum=1, maximum=1_000))

KINDS = [
    Kind("quadratic_loss", "the general quadratic loss (69): its minimiser (70)-(74) against the QP", "(69)-(74)",
         (Key("J", "matrix", "the linear map", "[[1.0, 0.5, 0.2], [0.0, 1.0, 0.4]]", shape=("d", "n")),
          Key("y", "vector", "the target", "[0.1, -0.2]", shape=("d",)),
          Key("W", "weight", "metric of q (positive definite)", "1.0", shape=("n", "n"), definite="pd"),
          Key("C", "weight", "covariance of y - Jq (positive definite)", "0.01", shape=("d", "d"), definite="pd"),
          _H), _build_quadratic_loss, plot=_plot_arm),
    Kind("ridge", "ridge regression (section 3.2) against its QP", "(76)",
         (Key("X", "matrix", "the input data", "[[1.0, 0.0], [0.5, 1.0], [0.2, 0.3]]", shape=("d", "n"), generated=True),
          Key("y", "vector", "the outputs", "[1.0, 0.5, 0.0]", shape=("d",), generated=True),
          Key("lam", "float", "the ridge lambda", "0.1", minimum=1e-12)), _build_ridge, _QL_RANDOM, _ridge_generate),
    Kind("motion_rate", "pseudo-inverse kinematics (79) against the equality-constrained QP (78)", "(78)-(79)",
         (*_robot_keys(), *_single_task_keys(False),
          Key("grad_H", "vector", "gradient of the joint-space potential (default 0)", "[0.0, 0.0, 0.0]",
              default=None, shape=("n",)), _LIMITS), _build_motion_rate, finish=_finish_single, plot=_plot_arm),
    Kind("regularized_ik", "singularity-robust IK (84)-(85) against the QP (83)", "(83)-(87)",
         (*_robot_keys(), *_single_task_keys(True), _H, _LIMITS), _build_regularized, finish=_finish_single,
         plot=_plot_arm),
    Kind("multitask_ik", "several regularised tasks (89) against the QP (88)", "(88)-(92)",
         (*_robot_keys(), _TASKS, Key("W", "weight", "metric of the joint velocities", "0.01", shape=("n", "n"),
                                       definite="pd"), _H, _LIMITS), _build_multitask, finish=_finish_tasks,
         plot=_plot_arm),
    Kind("prioritized_ik", "prioritised IK (93)-(94) against the lexicographic QPs of solve_hierarchical", "(93)-(94)",
         (*_robot_keys(), _TASKS, _W_OPT, _H), _build_prioritized, finish=_finish_tasks, plot=_plot_arm),
    Kind("hierarchical", "the prioritised stack with joint limits, by solve_hierarchical on every solver",
         "(93)-(94)", (*_robot_keys(), _TASKS, _W_OPT, _H, _LIMITS), _build_prioritized, finish=_finish_tasks,
         plot=_plot_arm),
    Kind("eps_limit", "the regularised law with C_i = eps^p_i I as eps -> 0 (the claim after eq. 94)", "(89), (93)-(94)",
         (*_robot_keys(), _TASKS, _W_OPT, _H,
          Key("eps", "vector", "strictly decreasing values of eps in (0, 1)", "[0.01, 0.001, 0.0001, 1e-05]",
              shape=("*",)),
          Key("schedule", "str", "the exponents: the notes' p_i = m - i, or the corrected p_i = m - i + 1",
              '"corrected"', default="corrected", choices=("notes", "corrected")),
          Key("qp_eps", "float", "the eps of the QP every solver gets (default: the largest)", "0.01", default=None,
              minimum=1e-12)), _build_eps, finish=_finish_eps, plot=_plot_eps),
    Kind("operational_space", "operational space control (96) against the torque QP (95)", "(95)-(96)",
         (robot_key("the robot", default=REQUIRED, example='"planar2"'),
          Key("q", "vector", "the configuration", "[0.4, 1.2]", shape=("n",)),
          Key("qd", "vector", "the joint velocity (default 0)", "[0.0, 0.0]", default=None, shape=("n",)),
          Key("map", "str", "the task", '"position"', default="position", choices=MAPS),
          Key("yddot", "vector", "the desired task acceleration", "[0.5, -0.5]", shape=("*",)),
          Key("H", "weight", "the torque metric (default M^-1: operational space control)", "1.0", default=None,
              shape=("n", "n"), definite="pd"),
          _H,
          Key("u_min", "vector", "lower torque bounds", "[-50.0, -50.0]", default=None, shape=("n",), finite=False),
          Key("u_max", "vector", "upper torque bounds", "[50.0, 50.0]", default=None, shape=("n",), finite=False)),
         _build_osc, finish=_finish_osc, plot=_plot_arm),
]

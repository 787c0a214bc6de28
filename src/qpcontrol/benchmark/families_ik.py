r"""Test-set families of seed section 3: the IK laws, the levels of a prioritised stack, OSC, the eps-sweep.

Each member is a problem file written in memory (the kinds of :mod:`qpcontrol.problem_files.kinds_ik`)
and built like any file, so its closed form is the law's own; where joint limits bind, the
certified active set is the reference (:func:`.members.from_case`).

* ``motion_rate`` (78)-(79), ``regularized_ik`` (83)-(85), ``multitask_ik`` (88)-(90): planar arms
  with 2-4 links and the Panda, at random and near-singular configurations, with and without a
  joint-velocity box that binds (half the largest closed-form joint speed);
* ``quadratic_loss`` (69)-(74) and ``ridge`` (section 3.2) from their generators;
* ``hier_level`` (93)-(94): each level QP of the strict-priority solve, written here:
  level :math:`k` is :math:`\min \|J_k \dot q - \dot y_k\|^2` s.t. :math:`J_i \dot q = J_i \dot q^*_{k-1}`
  (:math:`i < k`) and the limits, the last level :math:`\min \|\dot q - h\|^2` on the whole stack;
  over-determined and conflicting stacks included (their equality rows are dependent);
* ``osc`` (95)-(96): operational space control with loose and binding torque limits;
* ``eps_sweep`` (89): the QP of the eps-regularised stack at each eps of the sweep.
"""

from __future__ import annotations

from functools import partial
from typing import Any, Iterator

import numpy as np

from ..problem_files.active_set import CertificationFailed
from .members import Member, Planned, from_case, infeasible_or_raise

__all__ = ["ik_members", "level_members", "osc_members", "eps_members", "loss_members", "ROBOTS"]

#: the robots of the IK families (planar arms and the Panda).
ROBOTS = ("planar2", "planar3", "planar4", "panda")

_DOF = {"planar2": 2, "planar3": 3, "planar4": 4, "panda": 7}
_PANDA_HOME = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])


def _lit(v: Any) -> str:
    """A TOML literal of a number or (nested) array."""
    if isinstance(v, str):
        return f'"{v}"'
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        return repr(float(a))
    return "[" + ", ".join(_lit(x) for x in a) + "]"


def _toml(kind: str, data: dict[str, Any], tasks: list[dict[str, Any]] | None = None,
          limits: dict[str, Any] | None = None, expected: str | None = None) -> str:
    lines = [f'kind = "{kind}"', "[data]", *(f"{k} = {_lit(v)}" for k, v in data.items())]
    if limits:
        lines.append("limits = {" + ", ".join(f"{k} = {_lit(v)}" for k, v in limits.items()) + "}")
    for t in tasks or []:
        lines += ["[[data.tasks]]", *(f"{k} = {_lit(v)}" for k, v in t.items())]
    if expected:
        lines += ["[expected]", f'status = "{expected}"']
    return "\n".join(lines) + "\n"


def _member(name: str, text: str, params: dict[str, Any], equations: list[int], family: str,
            expected: str = "optimal") -> Member:
    from ..problem_files import build_case, load_text

    case = build_case(load_text(text, name + ".toml"))
    prov = {"family": family, "parameters": params, "seed": params.get("seed"), "equations": equations}
    try:
        return from_case(name, case, expected, prov)
    except CertificationFailed as exc:
        return infeasible_or_raise(name, case.program, prov, exc)


def _config(robot: str, rng: np.random.Generator, singular: bool) -> np.ndarray:
    n = _DOF[robot]
    if robot == "panda":
        q = _PANDA_HOME + 0.3 * rng.standard_normal(n)
        if singular:
            q[3] = -1e-3  # the elbow stretched: the position rows lose rank
        return q
    if singular:
        return np.concatenate([[rng.uniform(-1, 1)], np.full(n - 1, 1e-3)])
    return rng.uniform(-1.2, 1.2, n)


def _task(robot: str) -> tuple[str, int]:
    return ("pose", 6) if robot == "panda" else ("position", 2)


def _closed_speed(text: str) -> float:
    """The largest joint speed of the law's closed form (sizes a velocity box that binds)."""
    from ..problem_files import build_case, load_text

    case = build_case(load_text(text, "probe.toml"))
    return float(np.max(np.abs(case.extras["x"])))


def _ik_data(law: str, robot: str, singular: bool) -> tuple[dict[str, Any], list[dict[str, Any]] | None, int]:
    seed = 10 * len(robot) + int(singular)
    rng = np.random.default_rng(seed)
    q = _config(robot, rng, singular)
    n = _DOF[robot]
    mp, d = _task(robot)
    ydot = 0.3 * rng.standard_normal(d)
    data: dict[str, Any] = {"robot": robot, "q": q}
    tasks = None
    if law == "multitask_ik":
        data["W"] = 0.01
        tasks = [{"map": mp, "ydot": ydot, "C": 0.001}, {"map": "joints", "ydot": 0.1 * rng.standard_normal(n),
                                                        "C": 1.0}]
    else:
        data.update(map=mp, ydot=ydot, W=1.0)
        if law == "regularized_ik":
            data["C"] = 0.01
        else:
            data["grad_H"] = 0.05 * rng.standard_normal(n)
    return data, tasks, seed


_IK_LAWS = (("motion_rate", [78, 79]), ("regularized_ik", [83, 84, 85]), ("multitask_ik", [88, 89, 90]))


def _ik_member(name: str, law: str, robot: str, singular: bool, limits: bool, eqs: list[int]) -> Member:
    data, tasks, seed = _ik_data(law, robot, singular)
    free = _toml(law, data, tasks)
    params = {"law": law, "robot": robot, "configuration": "singular" if singular else "random",
              "q": np.asarray(data["q"]).tolist(), "seed": seed}
    if not limits:
        return _member(name, free, params, eqs, law)
    cap = 0.5 * _closed_speed(free)
    n = _DOF[robot]
    lim = {"dq_min": np.full(n, -cap), "dq_max": np.full(n, cap)}
    return _member(name, _toml(law, data, tasks, lim), {**params, "dq_max": cap}, eqs, law)


def ik_members(full: bool = True) -> Iterator[Planned]:
    """``motion_rate``, ``regularized_ik`` and ``multitask_ik`` (module docstring)."""
    for law, eqs in _IK_LAWS:
        for robot in (ROBOTS if full else ("planar3",)):
            for singular in (False, True):
                tag = "singular" if singular else "random"
                for limits in (False, True):
                    name = f"{law}/{robot}_{tag}" + ("_limits" if limits else "")
                    yield Planned(name, law, {"robot": robot, "configuration": tag, "limits": limits},
                                  partial(_ik_member, name, law, robot, singular, limits, eqs))


def _loss_member(name: str, kind: str, seed: int) -> Member:
    if kind == "ridge":
        text = f'kind = "ridge"\n[data]\nrandom = {{seed = {seed}, d = 12, n = 5}}\nlam = 0.1\n'
        eqs = [69, 70, 71]
    else:
        rng = np.random.default_rng(seed)
        J, y = rng.standard_normal((12, 5)), rng.standard_normal(12)
        text, eqs = _toml("quadratic_loss", {"J": J, "y": y, "W": 1.0, "C": 0.1}), [69, 70, 71, 72, 73, 74]
    return _member(name, text, {"d": 12, "n": 5, "seed": seed}, eqs, kind)


def loss_members(full: bool = True) -> Iterator[Planned]:
    """``quadratic_loss`` and ``ridge`` from their generators."""
    for seed in ((1, 2, 3) if full else (1,)):
        for kind in ("quadratic_loss", "ridge"):
            name = f"{kind}/random_d12_n5_s{seed}"
            yield Planned(name, kind, {"d": 12, "n": 5, "seed": seed}, partial(_loss_member, name, kind, seed))


def _stack(robot: str, rng: np.random.Generator, q: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Jacobians and targets of a two- or three-task stack (position/pose, a conflicting one, the joints)."""
    from ..problem_files.kinds_process import make_robot

    r = make_robot(robot)
    n = _DOF[robot]
    Jp = np.asarray(r.jacobian(q)) if robot != "panda" else np.asarray(r.jacobian(q))[:6]
    Js = [Jp[:2] if robot != "panda" else Jp[:3], np.eye(n)]
    ys = [0.2 * rng.standard_normal(Js[0].shape[0]), 0.3 * rng.standard_normal(n)]
    if robot != "planar2":  # a conflicting middle task: the x row of the first, asked to move the other way
        Js.insert(1, Js[0][:1])
        ys.insert(1, -ys[0][:1] + 0.1)
    return Js, ys


def _level_qp(Js: list[np.ndarray], ys: list[np.ndarray], k: int, fixed: list[np.ndarray], lo: Any, hi: Any) -> Any:
    from .. import QP, sqnorm

    n = Js[0].shape[1]
    qp = QP()
    dq = qp.variable("dq", n, lb=lo, ub=hi)
    qp.minimize(sqnorm(Js[k] @ dq - ys[k]) if k < len(Js) else sqnorm(dq))
    for i, yi in enumerate(fixed):
        qp.subject_to(Js[i] @ dq == yi, name=f"level{i}")
    return qp.compile()


def _level_chain(robot: str, limited: bool) -> list[Member]:
    """Every level QP of one stack, in order (level k's equality rows fix the certified answers above it)."""
    from ..problem_files.active_set import certified_solve
    from ..problem_files.kinds import Case

    seed = 40 + len(robot)
    rng = np.random.default_rng(seed)
    q = _config(robot, rng, False)
    Js, ys = _stack(robot, rng, q)
    if len(Js) != _tasks(robot):  # the plan lists _tasks(robot) + 1 levels without building the stack
        raise RuntimeError(f"{robot}: _stack gave {len(Js)} tasks, _tasks says {_tasks(robot)}")
    n = Js[0].shape[1]
    lo, hi = (np.full(n, -0.15), np.full(n, 0.15)) if limited else (None, None)
    fixed: list[np.ndarray] = []
    out = []
    for k in range(len(Js) + 1):
        prog = _level_qp(Js, ys, k, fixed, lo, hi)
        name = f"hier_level/{robot}_{'limits' if limited else 'free'}_level{k}"
        params = {"robot": robot, "limits": limited, "level": k, "tasks": len(Js), "seed": seed,
                  "overdetermined": sum(J.shape[0] for J in Js) > n}
        cert = certified_solve(prog)
        case = Case(prog, {}, None, "certified level")
        if not limited:  # the lexicographic optimum of the whole stack fixes every level's value
            from .. import prioritized_ik

            dq = np.asarray(prioritized_ik(Js, ys, np.eye(n), np.zeros(n)).dq)
            value = float(np.sum((Js[k] @ dq - ys[k]) ** 2)) if k < len(Js) else float(dq @ dq)
            case = Case(prog, {"dq": dq} if k == len(Js) else {}, value, "prioritized_ik (93)-(94) at this level")
        out.append(from_case(name, case, "optimal", {"family": "hier_level", "parameters": params, "seed": seed,
                                                     "equations": [93, 94]}))
        if k < len(Js):
            fixed.append(Js[k] @ cert.x)
    return out


def _tasks(robot: str) -> int:
    """The stack's task count (:func:`_stack`): the position/pose, a conflicting task except on planar2, the joints."""
    return 2 if robot == "planar2" else 3


def level_members(full: bool = True) -> Iterator[Planned]:
    """Each level QP of strict-priority stacks, with and without limits (module docstring; each stack built once)."""
    chains: dict[tuple[str, bool], list[Member]] = {}

    def level(robot: str, limited: bool, k: int) -> Member:
        if (robot, limited) not in chains:
            chains[robot, limited] = _level_chain(robot, limited)
        return chains[robot, limited][k]

    for robot in (ROBOTS if full else ("planar3",)):
        for limited in (False, True):
            for k in range(_tasks(robot) + 1):
                name = f"hier_level/{robot}_{'limits' if limited else 'free'}_level{k}"
                yield Planned(name, "hier_level", {"robot": robot, "limits": limited, "level": k},
                              partial(level, robot, limited, k))


def _osc_member(name: str, robot: str, seed: int, scale: float) -> Member:
    from ..problem_files import build_case, load_text

    rng = np.random.default_rng(60 + seed)
    n = _DOF[robot]
    q = _config(robot, rng, False)
    yddot = rng.standard_normal(3 if robot == "panda" else 2)
    base = {"robot": robot, "q": q, "qd": 0.1 * rng.standard_normal(n), "yddot": yddot}
    tau = build_case(load_text(_toml("operational_space", base), "probe.toml")).extras["x"]
    cap = scale * float(np.max(np.abs(tau)))
    data = {**base, "u_min": np.full(n, -cap), "u_max": np.full(n, cap)}
    return _member(name, _toml("operational_space", data), {"robot": robot, "torque_limit": cap, "seed": 60 + seed},
                   [95, 96], "osc")


def osc_members(full: bool = True) -> Iterator[Planned]:
    """Operational space control (95)-(96) with loose and binding torque limits."""
    for robot in (("planar2", "planar3", "panda") if full else ("planar2",)):
        for seed in ((1, 2) if full else (1,)):
            for tight, scale in (("loose", 2.0), ("tight", 0.5)):
                name = f"osc/{robot}_{tight}_s{seed}"
                yield Planned(name, "osc", {"robot": robot, "torque_limit": tight, "seed": 60 + seed},
                              partial(_osc_member, name, robot, seed, scale))


#: the eps of the sweep; below 1e-5 the closed form (89) and the certified KKT solve part by more than
#: C * EXACT (conditioning ~ eps^-2).
EPS_SWEEP = (0.1, 0.01, 1e-3, 1e-4, 1e-5)


def _eps_member(name: str, robot: str, eps: float) -> Member:
    rng = np.random.default_rng(80)
    q = _config(robot, rng, False)
    mp, d = _task(robot)
    n = _DOF[robot]
    data = {"robot": robot, "q": q, "eps": [eps * 10, eps] if eps < 0.1 else [eps, eps / 10],
            "schedule": "corrected", "qp_eps": eps}
    tasks = [{"map": mp, "ydot": 0.2 * np.ones(d)}, {"map": "joints", "ydot": 0.1 * np.ones(n)}]
    return _member(name, _toml("eps_limit", data, tasks), {"robot": robot, "eps": eps, "schedule": "corrected"},
                   [89, 93, 94], "eps_sweep")


def eps_members(full: bool = True) -> Iterator[Planned]:
    """The QP of (89) at each eps of the sweep (planar3 and the Panda)."""
    for robot in (("planar3", "panda") if full else ("planar3",)):
        for eps in (EPS_SWEEP if full else (0.1, 1e-3)):
            name = f"eps_sweep/{robot}_eps{eps:.0e}"
            yield Planned(name, "eps_sweep", {"robot": robot, "eps": eps}, partial(_eps_member, name, robot, eps))

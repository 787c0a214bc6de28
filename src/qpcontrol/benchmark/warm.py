r"""Warm-start benchmark: sequences of at least 1 000 consecutive related QPs, each solver kept warm.

Two sequences, each one QP built once through the DSL and changed through its parameters:

* ``mpc``: the double integrator tracking :math:`p^*(t) = \sin(2\pi t / 200)` under
  :math:`|u| \le 1.5` and :math:`|v| \le 0.8`, window :math:`N = 15` (the QP of
  :func:`qpcontrol.laws.lqg.qp.lq_qp` with parameters ``x0`` and ``r``);
* ``ik``: a planar three-link arm following a circle with the regularised IK law (83) and a
  joint-velocity box (:func:`qpcontrol.build_regularized_ik_qp`, parameters ``J`` and ``ydot``).

The reference of every step is the certified active-set solve of that step's program, and the
sequence of parameters is the one of the **certified** closed loop, so every solver meets the
same QPs in the same order.  A solver runs the sequence with ``qp.update(...)`` + ``qp.solve(solver)``
(its session, hence its warm start, kept from step to step) and once more cold
(``warm_start=False``); each step is a record of :mod:`.metrics` (``preset`` = ``high_accuracy``,
whose settings the solver gets; ``settings`` = ``warm`` or ``cold``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .members import Member
from .metrics import RECORD_KEYS
from .presets import PRESETS, settings

__all__ = ["Sequence", "mpc_sequence", "ik_sequence", "build_qp", "run_sequence", "run_sequence_limited",
           "sequence_failure", "SEQUENCES"]

SEQUENCES = ("mpc", "ik")


@dataclass(frozen=True)
class Sequence:
    """A recipe (``kind``, ``steps``) and, per step, the parameter values and the certified reference."""

    kind: str
    steps: int
    params: list[dict[str, np.ndarray]]
    x_ref: list[np.ndarray]
    f_ref: list[float]

    @property
    def path(self) -> str:
        """The executors' grouping key."""
        return f"warm/{self.kind}"


def _mpc_data(steps: int) -> tuple[Any, Any, int]:
    from .. import LQLimits, LQProblem

    N = 15
    T = steps + N
    t = np.arange(T + 1)
    target = np.stack([np.sin(2 * np.pi * t / 200), np.zeros(T + 1)], axis=1)
    R = np.diag([1.0, 0.1])
    p = LQProblem(np.array([[1.0, 0.1], [0.0, 1.0]]), np.zeros(2), np.array([[0.005], [0.1]]), R, target @ R, np.array([[0.01]]),
                  T=T)
    return p, LQLimits(u_min=[-1.5], u_max=[1.5], x_min=[-10.0, -0.8], x_max=[10.0, 0.8]), N


def build_qp(kind: str, steps: int) -> Any:
    """The sequence's QP at step 0 (a fresh DSL object; every solver builds its own)."""
    if kind == "mpc":
        from .. import LQProblem
        from ..laws.lqg.qp import lq_qp

        p, lim, N = _mpc_data(steps)
        win = LQProblem(p.A[:N], p.a[:N], p.B[:N], p.R[:N + 1], p.r[:N + 1], p.H[:N], T=N)
        return lq_qp(win, np.zeros(2), "stagewise", lim.resolve(p.T, 2, 1).window(0, N), frozenset({"r"}))
    from .. import JointLimits, build_regularized_ik_qp

    arm, q0 = _arm()
    J = np.asarray(arm.jacobian(q0))[:2]
    return build_regularized_ik_qp(J, np.zeros(2), np.eye(3), 1e-3 * np.eye(2),
                                   limits=JointLimits(dq_min=-0.5 * np.ones(3), dq_max=0.5 * np.ones(3)))


def _arm() -> tuple[Any, np.ndarray]:
    from ..problem_files.kinds_process import make_robot

    return make_robot("planar3"), np.array([0.3, 0.9, 0.9])


def _proposal(prog: Any, previous: np.ndarray | None) -> np.ndarray | None:
    """A working-set proposal for the certificate: DAQP's answer (verified, never trusted), else the last step's."""
    from ..solvers import solve

    sol = solve(prog, "daqp")
    return np.asarray(sol.x) if sol.x is not None else previous


def _certified_step(qp: Any, vals: dict[str, np.ndarray], start: np.ndarray | None, params: list[Any],
                    xs: list[Any], fs: list[Any]) -> tuple[Any, Any]:
    """Update ``qp`` to ``vals``, certify its program and append the step's parameters and reference."""
    from ..problem_files.active_set import certified_solve

    qp.update(**vals)
    prog = qp.compile()
    cert = certified_solve(prog, _proposal(prog, start))
    params.append(vals)
    xs.append(cert.x)
    fs.append(cert.objective)
    return prog, cert


def mpc_sequence(steps: int = 1000) -> Sequence:
    """The certified closed loop of the ``mpc`` sequence (module docstring)."""
    p, _, N = _mpc_data(steps)
    qp = build_qp("mpc", steps)
    xk = np.zeros(2)
    params: list[dict[str, np.ndarray]] = []
    xs: list[np.ndarray] = []
    fs: list[float] = []
    start: np.ndarray | None = None
    for k in range(steps):
        vals = {"x0": xk.copy(), "r": p.r[k:k + N + 1].ravel().copy()}
        prog, cert = _certified_step(qp, vals, start, params, xs, fs)
        start = cert.x
        uk = cert.x[prog.variables["u"]][0]
        xk = p.A[k] @ xk + p.B[k] @ uk
    return Sequence("mpc", steps, params, xs, fs)


def ik_sequence(steps: int = 1000, dt: float = 0.02) -> Sequence:
    """The certified trajectory of the ``ik`` sequence (module docstring)."""
    arm, q = _arm()
    qp = build_qp("ik", steps)
    p0 = np.asarray(arm.fk(q)).ravel()[:2]
    centre, rho, omega = p0 - np.array([0.3, 0.0]), 0.3, 2 * np.pi / 4.0
    params: list[dict[str, np.ndarray]] = []
    xs: list[np.ndarray] = []
    fs: list[float] = []
    start: np.ndarray | None = None
    for k in range(steps):
        t = k * dt
        want = centre + rho * np.array([np.cos(omega * t), np.sin(omega * t)])
        vel = rho * omega * np.array([-np.sin(omega * t), np.cos(omega * t)])
        here = np.asarray(arm.fk(q)).ravel()[:2]
        vals = {"J": np.asarray(arm.jacobian(q))[:2].copy(), "ydot": vel + 5.0 * (want - here)}
        prog, cert = _certified_step(qp, vals, start, params, xs, fs)
        start = cert.x
        q = q + dt * cert.x[prog.variables["dq"]]
    return Sequence("ik", steps, params, xs, fs)


@dataclass(frozen=True)
class SequenceTask:
    """One sequence, one solver, warm or cold (``spec`` is the sequence for the executors)."""

    spec: Sequence
    solver: str
    start: str
    timeout: float
    seed: None = None


def run_sequence(task: SequenceTask) -> list[dict[str, Any]]:
    """The per-step records of one solver on one sequence (module docstring)."""
    from ..exceptions import QPControlError
    from .runner import fill_point

    seq = task.spec
    qp = build_qp(seq.kind, seq.steps)
    opts, _ = settings(task.solver, "high_accuracy")
    out = []
    for k, vals in enumerate(seq.params):
        rec: dict[str, Any] = {key: None for key in RECORD_KEYS}
        rec.update(problem=f"{seq.kind}/step{k:04d}", family=f"warm:{seq.kind}", solver=task.solver,
                   preset="high_accuracy", settings=task.start, expected="optimal", found=False, message="")
        qp.update(**vals)
        try:
            sol = qp.solve(task.solver, warm_start=task.start == "warm", allow_nonoptimal=True, **opts)
        except QPControlError as exc:
            rec.update(status="solver_error", runtime=0.0, primal_residual=float("inf"), dual_residual=float("inf"),
                       duality_gap=float("inf"), message=str(exc))
            out.append(rec)
            continue
        prog = sol.program
        ref = Member(rec["problem"], prog, "optimal", seq.x_ref[k], np.arange(prog.n), seq.f_ref[k], "certified")
        rec.update(status=sol.status.value, runtime=float(sol.setup_time + sol.solve_time))
        fill_point(rec, ref, sol)
        if rec["runtime"] > PRESETS["high_accuracy"].runtime:
            rec.update(found=False, runtime=PRESETS["high_accuracy"].runtime)
        out.append(rec)
    return out


def run_sequence_limited(task: SequenceTask) -> list[dict[str, Any]]:
    """:func:`run_sequence` bounded by ``task.timeout`` (the Dask cluster's target, which cannot kill a task)."""
    from .runner import bounded

    return bounded(run_sequence, task, sequence_failure)


def sequence_failure(task: SequenceTask, status: str, message: str) -> list[dict[str, Any]]:
    """The records of a sequence task that did not come back: every step not found, at the time limit."""
    out = []
    for k in range(task.spec.steps):
        rec: dict[str, Any] = {key: None for key in RECORD_KEYS}
        rec.update(problem=f"{task.spec.kind}/step{k:04d}", family=f"warm:{task.spec.kind}", solver=task.solver,
                   preset="high_accuracy", settings=task.start, expected="optimal", found=False, status=status,
                   runtime=PRESETS["high_accuracy"].runtime, primal_residual=float("inf"),
                   dual_residual=float("inf"), duality_gap=float("inf"), message=message)
        out.append(rec)
    return out

r"""Task-space costs for the LQ processes (seed eqs. 47-49, 66-68).

A kinematic task :math:`i` has a map :math:`\phi_i` (a ``casadi.Function``), targets
:math:`y^*_{i,t}` and precisions :math:`C_{i,t}^{-1}`.  Linearising at :math:`\hat q_t`
(Jacobians by CasADi's automatic differentiation):

.. math::
    R_t = \sum_i J_i^\top C_{i,t}^{-1} J_i, \qquad
    r_t = \sum_i J_i^\top C_{i,t}^{-1}\,(y^*_{i,t} - \phi_i(\hat q_t) + J_i \hat q_t)
    \qquad \text{(48)-(49)}

and for the (pseudo-)dynamic state :math:`(q, \dot q)` with scalar precisions
:math:`\varrho_{i,t}, \nu_{i,t}` and velocity targets :math:`\dot x^*_{i,t}`:

.. math::
    R_t = \sum_i \operatorname{diag}(\varrho_{i,t} J_i^\top J_i,\ \nu_{i,t} J_i^\top J_i),\qquad
    r_t = \sum_i \big(\varrho_{i,t} J_i^\top (x^*_{i,t} - \phi_i(\hat q_t) + J_i\hat q_t),\ \nu_{i,t} J_i^\top \dot x^*_{i,t}\big)
    \qquad \text{(67)-(68)}.

:func:`task_cost` is the exact (not linearised) cost that
:func:`qpcontrol.laws.lqg.iterated.solve_kinematic_tasks` decreases.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_array, as_matrix, as_symmetric
from ...exceptions import DimensionError, InputError

__all__ = ["KinematicTask", "DynamicTask", "kinematic_task_costs", "dynamic_task_costs", "task_cost",
           "task_cost_gradient"]

F64 = NDArray[np.float64]


def _phi_and_jacobian(phi: Any) -> ca.Function:
    if not isinstance(phi, ca.Function) or phi.n_in() != 1:
        raise InputError("a task map must be a casadi.Function of one input q")
    q = ca.SX.sym("q", phi.numel_in(0))
    y = phi(q)
    return ca.Function(f"{phi.name()}_lin", [q], [y, ca.jacobian(y, q)])


def _precisions(value: Any, T1: int, d: int, name: str) -> F64:
    arr = as_array(value, name)
    if arr.ndim == 0:
        arr = np.broadcast_to(arr, (T1,))
    if arr.ndim == 1 and arr.shape == (T1,):
        if np.any(arr < 0):
            raise InputError(f"`{name}` must be >= 0; got {float(arr.min()):.6g} at step {int(arr.argmin())}")
        return arr[:, None, None] * np.eye(d)
    if arr.ndim == 2 and arr.shape == (d, d):
        arr = np.broadcast_to(arr, (T1, d, d))
    if arr.shape != (T1, d, d):
        raise DimensionError(f"`{name}` must be a scalar, ({T1},), ({d}, {d}) or ({T1}, {d}, {d}); got {arr.shape}")
    return np.array([as_symmetric(P, f"{name}[{t}]", d, definite="psd") for t, P in enumerate(arr)])


@dataclass(frozen=True)
class KinematicTask:
    """Task ``i`` of (47): map ``phi`` (q -> y, d entries), ``target`` (T+1, d), ``precision`` C^-1 per step.

    ``precision`` may be a scalar, a (T+1,) vector of multiples of the identity (0 = inactive), a
    (d, d) matrix or (T+1, d, d).
    """

    phi: ca.Function
    target: Any
    precision: Any

    def resolved(self, T: int, label: str | None = None) -> tuple[ca.Function, F64, F64]:
        """``(phi with Jacobian, targets (T+1, d), precisions (T+1, d, d))``, validated for horizon ``T``.

        ``label`` names the task in messages (``"tasks[2]"`` gives "`tasks[2].target[0]` is NaN");
        the default is the map's name.
        """
        f = _phi_and_jacobian(self.phi)
        d = self.phi.numel_out(0)
        label = self.phi.name() if label is None else label
        tgt = as_array(self.target, f"{label}.target")
        if tgt.ndim == 1:
            tgt = np.broadcast_to(tgt, (T + 1, tgt.size))
        if tgt.shape != (T + 1, d):
            raise DimensionError(f"`{label}.target` must be ({d},) or ({T + 1}, {d}); got {tgt.shape}")
        return f, tgt, _precisions(self.precision, T + 1, d, f"{label}.precision")


@dataclass(frozen=True)
class DynamicTask:
    """Task of (66) for the dynamic state (q, qd).

    ``phi``, position targets ``target`` (T+1, d), velocity targets ``velocity_target``,
    scalar precisions ``rho`` and ``nu`` (scalars or (T+1,)).
    """

    phi: ca.Function
    target: Any
    velocity_target: Any
    rho: Any
    nu: Any


def _trajectory(q_hat: ArrayLike, name: str = "q_hat") -> F64:
    """``q_hat`` as a finite real (T+1, n) float copy."""
    if np.ndim(q_hat) != 2:
        raise DimensionError(f"`{name}` must be a trajectory (T+1, n); got shape {np.shape(q_hat)}")
    return as_matrix(q_hat, name)


def _tasks(tasks: Any, kind: type) -> list[Any]:
    """``tasks`` as a list of ``kind`` instances (a single task or another type is rejected by name)."""
    if isinstance(tasks, kind) or not isinstance(tasks, Sequence):
        raise InputError(f"`tasks` must be a sequence of {kind.__name__}; got {type(tasks).__name__}")
    for i, task in enumerate(tasks):
        if not isinstance(task, kind):
            raise InputError(f"`tasks[{i}]` must be a {kind.__name__}; got {type(task).__name__}")
    return list(tasks)


def _check_map_output(values: F64, task: str, t: int, q: F64) -> None:
    """A task map that is not finite at a finite ``q`` (a singular formula) is named, with its step."""
    if not np.all(np.isfinite(values)):
        raise InputError(f"task `{task}` is not finite at step {t} (q = {np.array2string(q, precision=4)})")


def _check_costs(R: F64, r: F64) -> None:
    """Costs that overflowed (``q_hat``, a target or a precision near 1e308) are refused, naming the step."""
    bad = ~(np.isfinite(R).all(axis=(1, 2)) & np.isfinite(r).all(axis=1))
    if bad.any():
        t = int(np.argmax(bad))
        raise InputError(f"the task costs overflow at step {t}: `q_hat[{t}]`, a target or a precision is too large")


@np.errstate(over="ignore", invalid="ignore")  # an overflow is refused by _check_costs, by step
def kinematic_task_costs(tasks: Sequence[KinematicTask], q_hat: ArrayLike) -> tuple[F64, F64]:
    """Eqs. (48)-(49): ``R`` (T+1, n, n) and ``r`` (T+1, n) linearised along ``q_hat`` (T+1, n).

    Raises
    ------
    InputError
        If an entry of ``tasks`` is not a :class:`KinematicTask`, data are not real numeric or not
        finite (``q_hat``, a target or a precision), a precision is negative or indefinite, or a task map
        is not finite along ``q_hat``.
    DimensionError
        If ``q_hat`` is not (T+1, n), or a task's map, target or precision does not fit it.
    """
    tasks = _tasks(tasks, KinematicTask)
    qh = _trajectory(q_hat)
    T1, n = qh.shape
    R, r = np.zeros((T1, n, n)), np.zeros((T1, n))
    for i, task in enumerate(tasks):
        f, tgt, P = task.resolved(T1 - 1, f"tasks[{i}]")
        if task.phi.numel_in(0) != n:
            raise DimensionError(f"task `{task.phi.name()}` takes {task.phi.numel_in(0)} joints; q_hat has {n}")
        for t in range(T1):
            y, J = (np.asarray(o, dtype=np.float64) for o in f(qh[t]))
            y = y.ravel()
            _check_map_output(np.concatenate((y, J.ravel())), task.phi.name(), t, qh[t])
            PJ = P[t] @ J
            R[t] += J.T @ PJ
            r[t] += PJ.T @ (tgt[t] - y + J @ qh[t])
    _check_costs(R, r)
    return 0.5 * R + 0.5 * np.swapaxes(R, 1, 2), r


def _per_step(value: Any, T1: int, shape: tuple[int, ...], name: str) -> F64:
    """A finite real constant of ``shape`` broadcast over ``T1`` steps, or one value per step."""
    arr = as_array(value, name)
    if arr.shape == shape:
        return np.broadcast_to(arr, (T1, *shape))
    if arr.shape != (T1, *shape):
        want = f"{shape} or {(T1, *shape)}" if shape else f"a scalar or ({T1},)"
        raise DimensionError(f"`{name}` must be {want}; got shape {arr.shape}")
    return arr


@np.errstate(over="ignore", invalid="ignore")
def dynamic_task_costs(tasks: Sequence[DynamicTask], q_hat: ArrayLike) -> tuple[F64, F64]:
    """Eqs. (67)-(68): ``R`` (T+1, 2n, 2n), ``r`` (T+1, 2n) for the state (q, qd), linearised along ``q_hat``."""
    tasks = _tasks(tasks, DynamicTask)
    qh = _trajectory(q_hat)
    T1, n = qh.shape
    R, r = np.zeros((T1, 2 * n, 2 * n)), np.zeros((T1, 2 * n))
    for i, task in enumerate(tasks):
        f = _phi_and_jacobian(task.phi)
        name, label = task.phi.name(), f"tasks[{i}]"
        if task.phi.numel_in(0) != n:
            raise DimensionError(f"task `{name}` takes {task.phi.numel_in(0)} joints; q_hat has {n}")
        d = task.phi.numel_out(0)
        tgt = _per_step(task.target, T1, (d,), f"{label}.target")
        vtg = _per_step(task.velocity_target, T1, (d,), f"{label}.velocity_target")
        rho = _per_step(task.rho, T1, (), f"{label}.rho")
        nu = _per_step(task.nu, T1, (), f"{label}.nu")
        if np.any(rho < 0) or np.any(nu < 0):
            raise InputError(f"task `{name}`: precisions rho and nu must be >= 0")
        for t in range(T1):
            y, J = (np.asarray(o, dtype=np.float64) for o in f(qh[t]))
            _check_map_output(np.concatenate((y.ravel(), J.ravel())), name, t, qh[t])
            JtJ = J.T @ J
            R[t, :n, :n] += rho[t] * JtJ
            R[t, n:, n:] += nu[t] * JtJ
            r[t, :n] += rho[t] * J.T @ (tgt[t] - y.ravel() + J @ qh[t])
            r[t, n:] += nu[t] * J.T @ vtg[t]
    _check_costs(R, r)
    return R, r


def _cost_inputs(tasks: Any, H: Any, q: Any) -> tuple[list[KinematicTask], F64, F64]:
    """Validated ``(tasks, H (n, n) symmetric PSD, q (T+1, n))`` of :func:`task_cost` and its gradient."""
    tasks = _tasks(tasks, KinematicTask)
    qv = _trajectory(q, "q")
    return tasks, as_symmetric(H, "H", qv.shape[1], definite="psd"), qv


def task_cost(tasks: Sequence[KinematicTask], H: F64, q: F64) -> float:
    r"""The exact cost :math:`\sum_{t\ge1}\sum_i \|y^*_{i,t} - \phi_i(q_t)\|^2_{C^{-1}_{i,t}} + \sum_t u_t^\top H u_t`, ``u_t = q_{t+1} - q_t``."""
    tasks, H, q = _cost_inputs(tasks, H, q)
    T = q.shape[0] - 1
    total = 0.0
    for i, task in enumerate(tasks):
        f, tgt, P = task.resolved(T, f"tasks[{i}]")
        for t in range(1, T + 1):
            e = tgt[t] - np.asarray(f(q[t])[0], dtype=np.float64).ravel()
            total += float(e @ P[t] @ e)
    u = np.diff(q, axis=0)
    return total + float(np.einsum("ti,ij,tj->", u, H, u))


def task_cost_gradient(tasks: Sequence[KinematicTask], H: F64, q: F64) -> tuple[F64, float]:
    r"""Gradient of :func:`task_cost` in :math:`q_1 \dots q_T` (:math:`q_0` is given, row 0 is zero), and its scale.

    .. math::
        \nabla_{q_t} = -2 \sum_i J_i(q_t)^\top C_{i,t}^{-1} (y^*_{i,t} - \phi_i(q_t)) + 2 H (u_{t-1} - u_t),
        \qquad u_T := 0.

    Returns
    -------
    (ndarray (T+1, n), float)
        The gradient and the largest entry of its parts (task and control terms), the
        magnitude of the forces that balance at a stationary point.
    """
    tasks, H, q = _cost_inputs(tasks, H, q)
    T = q.shape[0] - 1
    grad = np.zeros_like(q, dtype=np.float64)
    scale = 0.0
    for i, task in enumerate(tasks):
        f, tgt, P = task.resolved(T, f"tasks[{i}]")
        for t in range(1, T + 1):
            y, J = (np.asarray(o, dtype=np.float64) for o in f(q[t]))
            part = -2.0 * J.T @ (P[t] @ (tgt[t] - y.ravel()))
            grad[t] += part
            scale = max(scale, float(np.max(np.abs(part), initial=0.0)))
    Hu = 2.0 * np.diff(q, axis=0) @ H  # 2 H u_t (H symmetric), (T, n)
    grad[1:] += Hu
    grad[1:-1] -= Hu[1:]
    return grad, max(scale, float(np.max(np.abs(Hu), initial=0.0)))

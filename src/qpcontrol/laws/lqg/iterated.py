r"""The iterated linearisation of the kinematic task costs (seed eqs. 45-49): a Gauss-Newton iteration.

:func:`solve_kinematic_tasks` iterates linearise (48)-(49) → Riccati (kinematic
process, eq. 45) → roll out, with a backtracking line search on the exact cost
:func:`qpcontrol.laws.lqg.task_costs.task_cost`.  Its fixed point satisfies the
first-order conditions of the exact nonlinear problem, which the tests confirm
with CasADi's NLP solver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_matrix, as_scalar, as_symmetric, as_vector
from ...exceptions import InputError
from ._checks import as_count
from .processes import kinematic_process
from .riccati import riccati, rollout
from .task_costs import KinematicTask, kinematic_task_costs, task_cost, task_cost_gradient

__all__ = ["TaskSolution", "solve_kinematic_tasks", "MIN_STEP"]

F64 = NDArray[np.float64]


#: the line search gives up below this step fraction (a stall: the step is then not taken)
MIN_STEP = 2.0**-20


@dataclass(frozen=True)
class TaskSolution:
    r"""The result of :func:`solve_kinematic_tasks`.

    Attributes
    ----------
    q : ndarray (T+1, n)
        Trajectory (``q[0]`` the given start).
    u : ndarray (T, n)
        Controls ``q[t+1] - q[t]``.
    iterations : int
        Gauss-Newton steps taken.
    costs : list of float
        Exact cost (:func:`~qpcontrol.laws.lqg.task_costs.task_cost`) before the first and after every step;
        never increasing by more than its evaluation round-off, ``8 eps max(1, |c|)``.
    converged : bool
        The first-order condition holds at ``q``: ``gradient_norm <= gradient_tolerance``.
    gradient_norm : float
        :math:`\|\nabla c(q)\|_\infty` of the exact cost.
    gradient_tolerance : float
        ``tol * max(1, s)``, ``s`` the largest task or control force in the gradient.
    stalled : bool
        The last line search found no decrease down to :data:`MIN_STEP` (the step was not taken).
    """

    q: F64
    u: F64
    iterations: int
    costs: list[float]
    converged: bool
    gradient_norm: float = float("nan")
    gradient_tolerance: float = float("nan")
    stalled: bool = False


def solve_kinematic_tasks(tasks: Sequence[KinematicTask], q0: ArrayLike, H: ArrayLike, T: int, *,
                          max_iter: int = 100, tol: float = 1e-10, q_init: ArrayLike | None = None) -> TaskSolution:
    r"""Iterate linearise (48)-(49) → Riccati (kinematic process, eq. 45) → roll out, to a stationary point.

    Converged means the first-order condition of the exact cost :math:`c`
    (:func:`~qpcontrol.laws.lqg.task_costs.task_cost`) holds:
    :math:`\|\nabla c(q)\|_\infty \le \mathrm{tol}\cdot\max(1, s)`, with ``s`` the largest task or
    control force in the gradient (:func:`~qpcontrol.laws.lqg.task_costs.task_cost_gradient`), so that
    ``tol`` is relative to the terms that balance there.  Each Gauss-Newton step is accepted by
    backtracking on the exact cost (no increase beyond its round-off); a search that finds no such
    step down to :data:`MIN_STEP` stops the iteration unconverged (``stalled``), without taking it.

    Parameters
    ----------
    tasks : sequence of KinematicTask
    q0 : array_like (n,)
    H : array_like (n, n)
        Control cost, symmetric positive definite.
    T : int
        Horizon.
    max_iter : int
    tol : float
        Relative first-order tolerance (see above).
    q_init : array_like (T+1, n), optional
        Initial trajectory (``q_init[0]`` is replaced by ``q0``); ``q0`` repeated if omitted.

    Raises
    ------
    DimensionError, InputError
        On inconsistent task data, or sizes that are not integers >= 1.
    """
    q0 = as_vector(q0, "q0")
    n = q0.size
    Hm = as_symmetric(H, "H", n, definite="pd")
    T = as_count(T, "T")
    max_iter = as_count(max_iter, "max_iter", minimum=0)
    tol = as_scalar(tol, "tol")
    if not tol > 0:
        raise InputError(f"`tol` must be > 0; got {tol}")
    proc = kinematic_process(n, T)
    q = np.tile(q0, (T + 1, 1)) if q_init is None else as_matrix(q_init, "q_init", (T + 1, n))
    q[0] = q0
    c = task_cost(tasks, Hm, q)
    costs = [c]
    it, stalled = 0, False
    while True:
        g, scale = task_cost_gradient(tasks, Hm, q)
        gnorm, gtol = float(np.max(np.abs(g))), tol * max(1.0, scale)
        if gnorm <= gtol or stalled or it == max_iter:
            return TaskSolution(q, np.diff(q, axis=0), it, costs, gnorm <= gtol, gnorm, gtol, stalled)
        R, r = kinematic_task_costs(tasks, q)
        R[0], r[0] = 0.0, 0.0  # q_0 is given
        prob = proc.problem(R, r, np.broadcast_to(Hm, (T, n, n)))
        step = rollout(prob, q0, riccati(prob)).x - q
        slack = 8 * np.finfo(float).eps * max(1.0, abs(c))  # the exact cost's evaluation round-off
        alpha = 1.0
        while alpha >= MIN_STEP:
            cand = q + alpha * step
            c_new = task_cost(tasks, Hm, cand)
            if c_new <= c + slack:
                break
            alpha *= 0.5
        else:
            stalled = True
            continue
        it += 1
        q, c = cand, min(c, c_new)
        costs.append(c_new)

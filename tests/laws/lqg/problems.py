"""Random LQ problems shared by the LQG tests (data only: every test draws through the `rng` fixture)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from qpcontrol import KinematicTask, LQProblem
from qpcontrol.testing import random_spd


def random_problem(rng, n=4, m=2, T=8, Q=None, singular_R=True):
    """Time-varying A_t, B_t, drift, PD H_t; with ``singular_R`` only every third R_t is non-zero."""
    return LQProblem(
        A=[np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)],
        a=0.1 * rng.standard_normal((T, n)),
        B=rng.standard_normal((T, n, m)),
        R=[random_spd(rng, n) * (t % 3 == 0 or not singular_R) for t in range(T)] + [5 * np.eye(n)],
        r=rng.standard_normal((T + 1, n)),
        H=[random_spd(rng, m) for _ in range(T)],
        Q=Q,
    )


def reaching_tasks(arm, T):
    """Reach (0.3, 0.9) at the final step, pass near (0.8, 0.5) at t = 5; a weak posture task throughout."""
    target = np.zeros((T + 1, 2))
    prec = np.zeros(T + 1)
    target[T], prec[T] = [0.3, 0.9], 1e3
    target[5], prec[5] = [0.8, 0.5], 1e2
    q = ca.SX.sym("q", 3)
    posture = ca.Function("posture", [q], [q])
    return [KinematicTask(arm.fk, target, prec), KinematicTask(posture, np.zeros(3), 1e-2)]


def exact_gradient(tasks, H, q):
    """Gradient of the exact cost in q_1..q_T by CasADi's AD of the whole expression (row 0: q_0 is given)."""
    T1, n = q.shape
    Q = ca.SX.sym("Q", T1, n)
    cost = 0
    for task in tasks:
        _, tgt, P = task.resolved(T1 - 1)
        for t in range(1, T1):
            e = ca.DM(tgt[t]) - task.phi(Q[t, :].T)
            cost += ca.mtimes([e.T, ca.DM(P[t]), e])
    for t in range(T1 - 1):
        u = (Q[t + 1, :] - Q[t, :]).T
        cost += ca.mtimes([u.T, ca.DM(H), u])
    g = np.array(ca.Function("g", [Q], [ca.gradient(cost, Q)])(q))
    g[0] = 0.0
    return g

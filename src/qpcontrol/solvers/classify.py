r"""Decide, independently of the solver, whether a failed QP is infeasible or unbounded.

Two linear programs solved with HiGHS (``scipy.optimize.linprog``):

* feasibility: is there ``x`` with ``l <= C x <= u``, ``lb <= x <= ub``?
* unboundedness (for a feasible convex QP, by the Frank–Wolfe theorem): is
  there a direction ``d`` with ``P d = 0``, ``q^T d <= -1``, ``C_i d <= 0``
  where ``u_i`` is finite, ``C_i d >= 0`` where ``l_i`` is finite, and the
  same sign conditions on the bounded coordinates?
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from ..program import QuadraticProgram


def _rows(C: sp.csr_matrix, lo: np.ndarray, hi: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    fu, fl = np.isfinite(hi), np.isfinite(lo)
    G = sp.vstack([C[fu], -C[fl]], format="csr")
    return G, np.concatenate([hi[fu], -lo[fl]])


def is_feasible(prog: QuadraticProgram) -> bool | None:
    """True/False if HiGHS decides feasibility, None if it cannot."""
    C = prog.C.tocsr()
    G, h = _rows(C, prog.l, prog.u)
    bounds = np.column_stack([np.where(np.isfinite(prog.lb), prog.lb, -np.inf), np.where(np.isfinite(prog.ub), prog.ub, np.inf)])
    res = linprog(np.zeros(prog.n), A_ub=G if G.shape[0] else None, b_ub=h if G.shape[0] else None,
                  bounds=[tuple(b) for b in bounds], method="highs")
    if res.status == 0:
        return True
    if res.status == 2:
        return False
    return None


def has_descent_ray(prog: QuadraticProgram) -> bool | None:
    """True/False if HiGHS decides whether an unbounded direction exists, None if it cannot."""
    n = prog.n
    C = prog.C.tocsr()
    zero = np.zeros(prog.m)
    G, h = _rows(C, np.where(np.isfinite(prog.l), zero, -np.inf), np.where(np.isfinite(prog.u), zero, np.inf))
    G = sp.vstack([G, sp.csr_matrix(prog.q.reshape(1, -1))], format="csr")
    h = np.concatenate([h, [-1.0]])
    lo = np.where(np.isfinite(prog.lb), 0.0, -np.inf)
    hi = np.where(np.isfinite(prog.ub), 0.0, np.inf)
    # normalise the ray to |d|_inf <= 1e6 so the LP itself is bounded
    lo, hi = np.maximum(lo, -1e6), np.minimum(hi, 1e6)
    res = linprog(np.zeros(n), A_ub=G, b_ub=h, A_eq=prog.P, b_eq=np.zeros(n),
                  bounds=list(zip(lo, hi)), method="highs")
    if res.status == 0:
        return True
    if res.status == 2:
        return False
    return None

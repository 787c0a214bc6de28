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


#: a violation (or a ray's defect) below this fraction of the data's scale is round-off, not a proof
_PROOF_RTOL = 1e-7


def _data_scale(*parts: np.ndarray) -> float:
    return max([float(np.max(np.abs(p[np.isfinite(p)]), initial=0.0)) for p in parts] + [1.0])


def is_feasible(prog: QuadraticProgram) -> bool | None:
    """True/False if HiGHS decides feasibility, None if it cannot.

    "Infeasible" must be confirmed: a phase-1 LP (the least total violation of the rows and
    bounds) must find a violation well above round-off at the data's scale; HiGHS' absolute
    tolerances alone would "prove" nearly singular but feasible systems infeasible.
    """
    G, h = _rows(prog.C.tocsr(), prog.l, prog.u)
    # column equilibration (x = D x~): HiGHS drops coefficients below 1e-9, which would turn a nearly
    # singular but feasible system (rows (1, 0) and (1, 1e-12)) into an infeasible one
    colmax = np.asarray(abs(G).max(axis=0).todense()).ravel() if G.shape[0] else np.zeros(prog.n)
    D = np.where(colmax > 0, 1.0 / np.where(colmax > 0, colmax, 1.0), 1.0)
    G = (G @ sp.diags(D)).tocsr()
    lb, ub = prog.lb / D, prog.ub / D
    res = linprog(np.zeros(prog.n), A_ub=G if G.shape[0] else None, b_ub=h if G.shape[0] else None,
                  bounds=[(lo if np.isfinite(lo) else None, hi if np.isfinite(hi) else None) for lo, hi in zip(lb, ub)],
                  method="highs")
    if res.status == 0:
        return True
    if res.status != 2:
        return None
    return False if _least_violation(G, h, lb, ub) > _PROOF_RTOL * _data_scale(h, lb, ub) else None


def _least_violation(G: sp.csr_matrix, h: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    """The phase-1 LP: min sum(s) s.t. G x <= h + s, lb - t <= x <= ub + t, s, t >= 0; inf if it fails."""
    n, k = G.shape[1], G.shape[0]
    lo, hi = np.isfinite(lb), np.isfinite(ub)
    E = sp.identity(n, format="csr")
    rows = [sp.hstack([G, -sp.identity(k), sp.csr_matrix((k, 2 * n))])] if k else []
    rows.append(sp.hstack([E[hi], sp.csr_matrix((int(hi.sum()), k)), -E[hi], sp.csr_matrix((int(hi.sum()), n))]))
    rows.append(sp.hstack([-E[lo], sp.csr_matrix((int(lo.sum()), k + n)), -E[lo]]))
    A = sp.vstack(rows, format="csr")
    b = np.concatenate([h, ub[hi], -lb[lo]])
    c = np.concatenate([np.zeros(n), np.ones(k + 2 * n)])
    bounds = [(None, None)] * n + [(0, None)] * (k + 2 * n)
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs")
    return float(res.fun) if res.status == 0 else np.inf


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
    if res.status == 2:
        return False
    if res.status != 0:
        return None
    return True if _is_ray(prog, np.asarray(res.x, dtype=np.float64)) else None


def _is_ray(prog: QuadraticProgram, d: np.ndarray) -> bool:
    """Our own check of HiGHS' ray, relative to the data: ``P d ~ 0`` and ``q'd < 0`` well above round-off."""
    dn = float(np.max(np.abs(d), initial=0.0))
    if dn == 0.0:
        return False
    Pn = float(np.max(np.abs(prog.P.data), initial=0.0))
    qn = float(np.max(np.abs(prog.q), initial=0.0))
    descent = -float(prog.q @ d)
    # along t d the objective is t^2 d'Pd / 2 + t q'd: unbounded only if d'Pd is 0, i.e. round-off of P's own
    # scale (a small positive curvature, however small, has a finite minimiser at t = -q'd / d'Pd)
    curvature = float(d @ (prog.P @ d))
    return descent > _PROOF_RTOL * qn * dn and curvature <= _PROOF_RTOL * Pn * dn * dn

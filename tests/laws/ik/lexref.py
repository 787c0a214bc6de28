r"""A brute-force lexicographic solve for small hierarchies: the independent ground truth of the strict-priority tests.

Level :math:`k` minimises :math:`f_k(x) = \|A_k x - b_k\|^2 + \sum_i \max(0, G_{k,i} x - g_{k,i})^2`
over :math:`S_{k-1}` (hard box and the optimal sets of the levels above); the final level minimises
:math:`\|x - h\|^2_W`.  Every level is solved by enumeration: each split of the level's own rows into
violated ones (least-squares terms) and kept ones (inequalities), and each subset of the inequalities
(hard box, kept rows of the levels above, the level's kept rows) taken as equalities, gives an
equality-constrained least squares solved on the null space by SVD (``numpy.linalg.lstsq`` /
``svd``); the feasible candidate of least :math:`f_k` is the level's optimum (a convex problem's
optimum is such a candidate).  No DAQP, no qpcontrol solver, no active-set heuristic.
Exponential in the number of rows: for n <= 4 and a dozen rows at most.
"""

from __future__ import annotations

import itertools

import numpy as np

FEAS = 1e-9  # feasibility of a candidate, relative to max(1, |rhs|)


def _eqls(A, b, E, e):
    """A minimiser of ||A x - b|| s.t. E x = e, or None if E x = e is inconsistent."""
    n = A.shape[1]
    if E.shape[0]:
        xp = np.linalg.lstsq(E, e, rcond=None)[0]
        if np.linalg.norm(E @ xp - e) > FEAS * max(1.0, np.linalg.norm(e)):
            return None
        _, s, Vt = np.linalg.svd(E)
        rank = int(np.sum(s > 1e-12 * max(1.0, s[0])))
        Z = Vt[rank:].T
    else:
        xp, Z = np.zeros(n), np.eye(n)
    if Z.shape[1] == 0 or A.shape[0] == 0:
        return xp
    u = np.linalg.lstsq(A @ Z, b - A @ xp, rcond=None)[0]
    return xp + Z @ u


def _level(A, b, Gs, gs, E, e, Gi, gi):
    """Optimum of ||A x - b||^2 + sum max(0, Gs x - gs)^2 s.t. E x = e, Gi x <= gi: (x, value) or None."""
    best = None
    s = Gs.shape[0]
    for viol in itertools.product((False, True), repeat=s):
        viol = np.array(viol, dtype=bool)
        Av, bv = np.vstack([A, Gs[viol]]), np.concatenate([b, gs[viol]])
        Gk, gk = np.vstack([Gi, Gs[~viol]]), np.concatenate([gi, gs[~viol]])
        m = Gk.shape[0]
        for r in range(min(m, A.shape[1]) + 1):
            for act in itertools.combinations(range(m), r):
                act = list(act)
                x = _eqls(Av, bv, np.vstack([E, Gk[act]]), np.concatenate([e, gk[act]]))
                if x is None:
                    continue
                if np.any(Gk @ x - gk > FEAS * np.maximum(1.0, np.abs(gk))):
                    continue
                if np.linalg.norm(E @ x - e) > 1e3 * FEAS * max(1.0, np.linalg.norm(e)):
                    continue
                val = float(np.sum((A @ x - b) ** 2) + np.sum(np.maximum(Gs @ x - gs, 0.0) ** 2))
                if best is None or val < best[1] - 1e-13 * max(1.0, abs(val)):
                    best = (x, val)
    return best


def lexicographic(levels, n, lo=None, hi=None, W=None, h=None):
    """The lexicographic optimum of ``levels`` = [(A, b, G, g), ...] (whitened tasks) under the hard box.

    Returns ``(x, values)`` with the optimal value of each level (final level included).
    """
    lo = np.full(n, -np.inf) if lo is None else np.asarray(lo, float)
    hi = np.full(n, np.inf) if hi is None else np.asarray(hi, float)
    W = np.eye(n) if W is None else np.asarray(W, float)
    h = np.zeros(n) if h is None else np.asarray(h, float)
    I = np.eye(n)
    fin_hi, fin_lo = np.isfinite(hi), np.isfinite(lo)
    E, e = np.zeros((0, n)), np.zeros(0)
    Gi = np.vstack([I[fin_hi], -I[fin_lo]])
    gi = np.concatenate([hi[fin_hi], -lo[fin_lo]])
    values = []
    for A, b, G, g in levels:
        A = np.zeros((0, n)) if A is None else np.asarray(A, float)
        b = np.zeros(0) if b is None else np.asarray(b, float)
        G = np.zeros((0, n)) if G is None else np.asarray(G, float)
        g = np.zeros(0) if g is None else np.asarray(g, float)
        best = _level(A, b, G, g, E, e, Gi, gi)
        if best is None:
            raise ValueError("infeasible hard constraints")
        x, val = best
        values.append(val)
        w = np.maximum(G @ x - g, 0.0)
        E, e = np.vstack([E, A]), np.concatenate([e, A @ x])
        Gi, gi = np.vstack([Gi, G]), np.concatenate([gi, g + w])
    L = np.linalg.cholesky(W).T
    x, val = _level(L, L @ h, np.zeros((0, n)), np.zeros(0), E, e, Gi, gi)
    values.append(val)
    return x, values

"""Independent ground truths shared by the section-3 law tests: dense KKT solves and box-QP enumeration.

Both take the standard form ``min 1/2 x'Px + c'x  s.t.  A x = b,  lo <= x <= hi`` written out by
the test from the law's formula (never from the DSL's compiled program), and use only numpy.
"""

from __future__ import annotations

import itertools

import numpy as np

from qpcontrol.tolerances import EXACT


def kkt_solve(P, c, A=None, b=None):
    """Minimiser of 1/2 x'Px + c'x s.t. A x = b by one dense solve of the KKT system."""
    n = P.shape[0]
    if A is None:
        return np.linalg.solve(P, -c)
    m = A.shape[0]
    K = np.block([[P, A.T], [A, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-c, b]))[:n]


def box_qp_by_enumeration(P, c, lo, hi, A=None, b=None):
    """Minimiser of the strictly convex box QP by enumerating every active set (3^n; small n only).

    For each assignment of the joints to {free, at lo, at hi} the equality-constrained KKT
    system of the free joints is solved densely; a candidate is accepted if it lies in the box
    and the bound multipliers have the right signs (both to EXACT, scaled).  Returns the
    accepted point with the smallest objective and the number of active bounds.
    """
    n = P.shape[0]
    A = np.zeros((0, n)) if A is None else A
    b = np.zeros(0) if b is None else b
    m = A.shape[0]
    scale = 1.0 + np.max(np.abs(P)) + np.max(np.abs(c))
    tol = EXACT.atol * scale * 100
    best = None
    for state in itertools.product((0, -1, 1), repeat=n):
        s = np.array(state)
        if np.any((s == -1) & ~np.isfinite(lo)) or np.any((s == 1) & ~np.isfinite(hi)):
            continue
        fixed = s != 0
        x = np.where(s == -1, lo, np.where(s == 1, hi, 0.0))
        x = np.where(fixed, x, 0.0)
        R = np.flatnonzero(~fixed)
        rhs_c = -(c[R] + P[np.ix_(R, fixed)] @ x[fixed])
        rhs_b = b - A[:, fixed] @ x[fixed]
        K = np.block([[P[np.ix_(R, R)], A[:, R].T], [A[:, R], np.zeros((m, m))]])
        rhs = np.concatenate([rhs_c, rhs_b])
        if K.size and np.linalg.matrix_rank(K) < K.shape[0]:
            continue
        sol = np.linalg.solve(K, rhs) if K.size else np.zeros(0)
        x[R] = sol[: R.size]
        y = sol[R.size:]
        if np.any(x < lo - tol) or np.any(x > hi + tol):
            continue
        g = P @ x + c + A.T @ y  # = z_lo - z_hi on the fixed joints
        if np.any(g[s == -1] < -tol) or np.any(g[s == 1] > tol):
            continue
        f = 0.5 * x @ P @ x + c @ x
        if best is None or f < best[0] - tol:
            best = (f, x.copy(), int(fixed.sum()))
    assert best is not None, "no active set satisfies the KKT conditions"
    return best[1], best[2]


def bounded_solution(qp, variable, solver, lo, hi):
    """Solve ``qp`` on ``solver``; assert it is optimal and ``variable`` lies in ``[lo, hi]`` at the solver's tier.

    Returns the variable's value and the solver's tolerance tier, for the caller's comparison with its reference.
    """
    from qpcontrol import solver_tolerance

    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    x = sol[qp.variables[variable]]
    assert np.all(x <= hi + tol.atol) and np.all(x >= lo - tol.atol)
    return x, tol

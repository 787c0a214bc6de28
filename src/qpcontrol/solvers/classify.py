r"""Decide, independently of the solver, whether a failed QP is infeasible or unbounded.

Two linear programs solved with HiGHS (``scipy.optimize.milp`` without integers: an LP whose rows keep their
two sides, ``l <= C x <= u``, as HiGHS takes them):

* feasibility: is there ``x`` with ``l <= C x <= u``, ``lb <= x <= ub``?
* unboundedness (for a feasible convex QP, by the Frank–Wolfe theorem): is there a direction ``d`` with
  ``P d = 0``, ``q^T d <= -1``, ``C_i d = 0`` where both sides of row ``i`` are finite, ``C_i d <= 0`` where
  only ``u_i`` is, ``C_i d >= 0`` where only ``l_i`` is, and the same sign conditions on the bounded
  coordinates?

Each LP runs under HiGHS' own ``time_limit`` and answers ``None`` (undecided) when it is reached; the LPs of
one check (feasibility and its phase-1 confirmation) share one ``time_limit``.

The form matters more than the size (measured on the equality-only LQ QP of ``tests/laws/lqg``, T = 400,
11 224 variables plus rows): an equality row given as two opposite inequalities left HiGHS' simplex
undecided (status "not set") after 0.6 s, 3.5 s with the columns equilibrated, where the same row as one
ranged row is decided in 0.07 s; and a box ``|d| <= 1e6`` on the ray (once added "so that the LP is
bounded", which a zero objective already is) took the ray LP from 0.1 s to 7 to 9 s (39 s at T = 1000).
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
from scipy.optimize import Bounds, LinearConstraint, OptimizeResult, milp

from ..program import QuadraticProgram
from ..tolerances import CERTIFICATE_RTOL

__all__ = ["is_feasible", "has_descent_ray", "is_ray", "data_scale", "LP_TIME_LIMIT"]

#: the default time limit of one check, in seconds (HiGHS' own ``time_limit``): beyond it the check answers
#: ``None`` (undecided).  The failure classification of :mod:`qpcontrol.solvers` gives all its checks this
#: budget together.  Both checks on the LQ QP of tests/laws/lqg took 2.8-6.2 s together at 168 k variables
#: plus rows on a shared machine (docs/benchmarks.md, "Classification of failures").
LP_TIME_LIMIT = 5.0

#: scipy's milp status codes (HiGHS' model status mapped by scipy)
_OPTIMAL, _INFEASIBLE = 0, 2


def _lp(c: np.ndarray, A: sp.spmatrix, lo: np.ndarray, hi: np.ndarray, lb: np.ndarray, ub: np.ndarray,
        time_limit: float) -> OptimizeResult:
    """``min c'x`` s.t. ``lo <= A x <= hi``, ``lb <= x <= ub`` by HiGHS, stopped at ``time_limit`` seconds."""
    rows = LinearConstraint(A, lo, hi) if A.shape[0] else None
    return milp(c, constraints=rows, bounds=Bounds(lb, ub), options={"time_limit": float(time_limit)})


def data_scale(*parts: np.ndarray) -> float:
    """The largest finite magnitude in ``parts``, at least 1: the scale a proof's margin is measured against."""
    return max([float(np.max(np.abs(p[np.isfinite(p)]), initial=0.0)) for p in parts] + [1.0])


def _equilibrated(prog: QuadraticProgram) -> tuple[sp.csc_matrix, np.ndarray]:
    """``C D`` and ``D``: each column of ``C`` divided by its largest magnitude (``x = D x~``).

    HiGHS drops coefficients below 1e-9, which would turn a nearly singular but feasible system (rows
    ``(1, 0)`` and ``(1, 1e-12)``) into an infeasible one.
    """
    C = prog.C.tocsc()
    colmax = np.asarray(abs(C).max(axis=0).todense()).ravel() if C.shape[0] else np.zeros(prog.n)
    D = np.where(colmax > 0, 1.0 / np.where(colmax > 0, colmax, 1.0), 1.0)
    return (C @ sp.diags(D)).tocsc(), D


def is_feasible(prog: QuadraticProgram, *, time_limit: float = LP_TIME_LIMIT) -> bool | None:
    """True/False if HiGHS decides feasibility within ``time_limit`` seconds, None if it cannot.

    "Infeasible" must be confirmed: a phase-1 LP (the least total violation of the rows and bounds) must
    find a violation well above round-off at the data's scale (:data:`~qpcontrol.tolerances.CERTIFICATE_RTOL`);
    HiGHS' absolute tolerances alone would "prove" nearly singular but feasible systems infeasible.
    """
    start = time.perf_counter()
    G, D = _equilibrated(prog)
    lb, ub = prog.lb / D, prog.ub / D
    res = _lp(np.zeros(prog.n), G, prog.l, prog.u, lb, ub, time_limit)
    if res.status == _OPTIMAL:
        return True
    left = time_limit - (time.perf_counter() - start)
    if res.status != _INFEASIBLE or left <= 0.0:
        return None
    least = _least_violation(G, prog.l, prog.u, lb, ub, left)
    return False if least > CERTIFICATE_RTOL * data_scale(prog.l, prog.u, lb, ub) else None


def _least_violation(G: sp.csc_matrix, l: np.ndarray, u: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                     time_limit: float) -> float:
    r"""The phase-1 LP; ``inf`` if it fails.

    .. math::
        \min \ 1^\top (s^+ + s^- + t^+ + t^-) \ \text{s.t.}\ l \le G x + s^+ - s^- \le u,\
        lb \le x + t^+ - t^- \le ub,\ s^\pm, t^\pm \ge 0

    over the rows with a finite side and the bounded columns.
    """
    n = G.shape[1]
    keep = np.isfinite(l) | np.isfinite(u)
    cols = np.flatnonzero(np.isfinite(lb) | np.isfinite(ub))
    k, b = int(keep.sum()), cols.size
    E = sp.csc_matrix((np.ones(b), (np.arange(b), cols)), shape=(b, n))
    Ik, Ib = sp.identity(k, format="csc"), sp.identity(b, format="csc")
    A = sp.vstack([sp.hstack([G[keep], Ik, -Ik, sp.csc_matrix((k, 2 * b))]),
                   sp.hstack([E, sp.csc_matrix((b, 2 * k)), Ib, -Ib])], format="csc")
    c = np.concatenate([np.zeros(n), np.ones(2 * (k + b))])
    lo_x = np.concatenate([np.full(n, -np.inf), np.zeros(2 * (k + b))])
    res = _lp(c, A, np.concatenate([l[keep], lb[cols]]), np.concatenate([u[keep], ub[cols]]), lo_x,
              np.full(n + 2 * (k + b), np.inf), time_limit)
    return float(res.fun) if res.status == _OPTIMAL else np.inf


def has_descent_ray(prog: QuadraticProgram, *, time_limit: float = LP_TIME_LIMIT) -> bool | None:
    """True/False if HiGHS decides within ``time_limit`` seconds whether an unbounded direction exists.

    ``None`` if it cannot, or if the ray it finds fails our own check (:func:`is_ray`).
    """
    n = prog.n
    fl, fu = np.isfinite(prog.l), np.isfinite(prog.u)
    keep = fl | fu
    A = sp.vstack([prog.C.tocsr()[keep], prog.P, sp.csr_matrix(prog.q.reshape(1, -1))], format="csc")
    lo = np.concatenate([np.where(fl, 0.0, -np.inf)[keep], np.zeros(n), [-np.inf]])
    hi = np.concatenate([np.where(fu, 0.0, np.inf)[keep], np.zeros(n), [-1.0]])
    lb = np.where(np.isfinite(prog.lb), 0.0, -np.inf)
    ub = np.where(np.isfinite(prog.ub), 0.0, np.inf)
    res = _lp(np.zeros(n), A, lo, hi, lb, ub, time_limit)
    if res.status == _INFEASIBLE:
        return False
    if res.status != _OPTIMAL:
        return None
    return True if is_ray(prog, np.asarray(res.x, dtype=np.float64)) else None


def is_ray(prog: QuadraticProgram, d: np.ndarray) -> bool:
    r"""Our own check of a ray ``d``: exact for data within a relative ``τ`` of the program's, entry by entry.

    With ``τ`` = :data:`~qpcontrol.tolerances.CERTIFICATE_RTOL` and ``|·|`` taken entrywise: a descent
    :math:`-q^\top d > τ |q|^\top |d|`; no curvature, :math:`d^\top P d \le τ |d|^\top |P| |d|`; ``d`` in the
    recession cone of the rows, :math:`C_i d \le τ |C_i| |d|` where ``u_i`` is finite and
    :math:`C_i d \ge -τ |C_i| |d|` where ``l_i`` is; and of the bounds, :math:`d_j \le 0` (``\ge 0``) where
    ``ub_j`` (``lb_j``) is finite (entries of the wrong sign there are set to zero first, and the check is of
    that vector).  Each defect is below a relative ``τ`` of the very terms that make it, the componentwise
    backward error of Oettli and Prager: a relative perturbation of the data's own entries, at any scale.  For a
    PSD ``P``, :math:`d^\top P d = 0` means :math:`P d = 0`, and along ``x + t d`` from a feasible ``x`` the
    objective :math:`f(x) + t q^\top d` decreases without bound while the constraints stay satisfied.  A
    curvature above round-off, however small, has a finite minimiser at :math:`t = -q^\top d / d^\top P d`:
    ``min 1e-10 x^2 - x`` is bounded.
    """
    d = np.asarray(d, dtype=np.float64)
    if d.shape != (prog.n,) or not np.isfinite(d).all():
        return False
    d = np.where(np.isfinite(prog.ub) & (d > 0) | np.isfinite(prog.lb) & (d < 0), 0.0, d)
    ad = np.abs(d)
    descent = -float(prog.q @ d)
    if not descent > CERTIFICATE_RTOL * float(np.abs(prog.q) @ ad):
        return False
    if float(d @ (prog.P @ d)) > CERTIFICATE_RTOL * float(ad @ (abs(prog.P) @ ad)):
        return False
    Cd, slack = prog.C @ d, CERTIFICATE_RTOL * (abs(prog.C) @ ad)
    return not ((np.isfinite(prog.u) & (Cd > slack)).any() or (np.isfinite(prog.l) & (Cd < -slack)).any())

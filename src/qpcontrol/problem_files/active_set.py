r"""A certified active-set solve: the reference of a QP whose limits are active, trusting no solver.

For the standard form of :mod:`qpcontrol.program` write every side as one inequality atom
:math:`g_i^\top x \le b_i` (an upper row side :math:`C_i x \le u_i`, a lower one
:math:`-C_i x \le -l_i`, the bounds likewise) and every equality row and fixed variable as
:math:`e_j^\top x = d_j`.  For a working set :math:`W` of atoms held at equality the
equality-constrained QP is one dense KKT solve (a least-squares solve of the KKT matrix, so a
rank-deficient working set still yields a point):

.. math::
    \begin{pmatrix} P & A_W^\top \\ A_W & 0 \end{pmatrix}
    \begin{pmatrix} x \\ \lambda \end{pmatrix} = \begin{pmatrix} -q \\ c_W \end{pmatrix},
    \qquad A_W = \begin{pmatrix} E \\ G_W \end{pmatrix}.

The working set is changed in bulk first (drop every atom with a negative multiplier and add
every violated one, a primal-dual active-set step that settles box-constrained problems in a few
solves), and one atom at a time once a working set repeats (drop the most negative multiplier,
else add the most violated atom), until the point is **certified**: for a convex QP the KKT
conditions are sufficient, so :math:`x` is a minimiser once

* stationarity :math:`\|P x + q + A_W^\top \lambda\|_\infty`,
* primal feasibility :math:`\max_i (g_i^\top x - b_i)^+` and :math:`\|E x - d\|_\infty`,
* dual feasibility :math:`\max_{i \in W} (-\lambda_i)^+`

are all below :data:`qpcontrol.tolerances.EXACT` (relative to the data's scale); complementarity
holds by construction (an atom off the working set has multiplier 0).  The minimiser is unique
if :math:`P` is positive definite on the null space of :math:`A_W` (then ``x`` is compared entry
by entry, else the objective only).  A starting point only seeds the working set with the
atoms active there; where the working-set iteration does not settle from it, the active sets of
the answers of :data:`SEED_SOLVERS` are tried in turn (an active set proposed by a solver,
verified here): the certificate never depends on where its working set came from.

Where no working set settles (a degenerate QP: more atoms active at the minimiser than the
dimension allows, so the least-squares multipliers of a dependent working set can have the wrong
sign although valid ones exist, and the iteration cycles), a seed solver's point is certified
directly (:func:`certify_point`): its active atoms are read off, the multipliers are the bounded
least-squares solution :math:`\min \|P x + q + E^\top \nu + G_A^\top \mu\|` with
:math:`\mu \ge 0` (no linear independence needed), and the same three residuals must be below
:data:`~qpcontrol.tolerances.EXACT`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import SolveError
from ..tolerances import EXACT, HIGH, PSD_RTOL

__all__ = ["Certificate", "certified_solve", "certify_point", "CertificationFailed", "SEED_SOLVERS"]

#: solvers whose answers propose a working set when the iteration from the given start does not settle.
SEED_SOLVERS = ("daqp", "clarabel")


class CertificationFailed(SolveError):
    """No working set gave a certified KKT point within the iteration budget."""


@dataclass(frozen=True)
class Certificate:
    r"""A certified minimiser of a convex QP (module docstring).

    Attributes
    ----------
    x : ndarray (n,)
    objective : float
        :math:`\tfrac12 x^\top P x + q^\top x + r`.
    active : tuple of str
        The atoms of the final working set, e.g. ``"row 3 upper"``, ``"x[5] lower"``.
    unique : bool
        True if the minimiser is unique.
    residual : float
        The largest of the scaled stationarity, primal and dual-sign residuals (below ``EXACT``).
    iterations : int
    """

    x: np.ndarray
    objective: float
    active: tuple[str, ...]
    unique: bool
    residual: float
    iterations: int


def _atoms(prog: object) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """``(E, d, G, b, labels)``: equalities ``E x = d`` and inequality atoms ``G x <= b`` with their names."""
    C = prog.C.toarray()  # type: ignore[attr-defined]
    n = C.shape[1]
    l, u, lb, ub = prog.l, prog.u, prog.lb, prog.ub  # type: ignore[attr-defined]
    E, d, G, b, labels = [], [], [], [], []
    for rows, lo, hi, name in ((C, l, u, "row {} "), (np.eye(n), lb, ub, "x[{}] ")):
        for i in range(rows.shape[0]):
            if lo[i] == hi[i]:
                E.append(rows[i])
                d.append(lo[i])
                continue
            for side, sign, word in ((hi[i], 1.0, "upper"), (lo[i], -1.0, "lower")):
                if np.isfinite(side):
                    G.append(sign * rows[i])
                    b.append(sign * side)
                    labels.append(name.format(i) + word)
    return (np.array(E).reshape(-1, n), np.array(d, dtype=float), np.array(G).reshape(-1, n),
            np.array(b, dtype=float), labels)


def _eqp(P: np.ndarray, q: np.ndarray, A: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The equality-constrained QP by a least-squares solve of its KKT matrix: ``(x, lambda)``."""
    n, k = P.shape[0], A.shape[0]
    K = np.block([[P, A.T], [A, np.zeros((k, k))]])
    rhs = np.concatenate([-q, c])
    try:
        sol = np.linalg.solve(K, rhs)
    except np.linalg.LinAlgError:
        sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    return sol[:n], sol[n:]


def certified_solve(prog: object, start: np.ndarray | None = None, *, max_iter: int | None = None,
                    seeds: tuple[str, ...] = SEED_SOLVERS) -> Certificate:
    """The certified minimiser of the convex QP ``prog`` (module docstring).

    Parameters
    ----------
    prog : QuadraticProgram
    start : ndarray (n,), optional
        A point whose active atoms seed the working set (e.g. a solver's answer); not trusted.
    max_iter : int, optional
        Working-set changes allowed per start (default ``atoms + 20``: one pass over every atom).
    seeds : tuple of str
        Solvers whose answers seed further attempts (installed ones only; none: the start alone).

    Raises
    ------
    CertificationFailed
        If no certified point was found (a cycling working set, an infeasible or unbounded QP,
        or a degenerate one whose least-squares multipliers have the wrong sign).
    """
    try:
        return _iterate(prog, start, max_iter)
    except CertificationFailed as first:
        from ..solvers import available_solvers, solve

        installed = {s.name for s in available_solvers()}
        points = []
        for name in (s for s in seeds if s in installed):
            sol = solve(prog, name)  # type: ignore[arg-type]
            if sol.x is None or not np.all(np.isfinite(sol.x)):
                continue
            points.append(np.asarray(sol.x, dtype=float))
            try:
                return _iterate(prog, points[-1], max_iter)
            except CertificationFailed:
                continue
        for x in points:  # a degenerate QP: certify the point itself (module docstring)
            try:
                return certify_point(prog, x)
            except CertificationFailed:
                continue
        raise first


def _iterate(prog: object, start: np.ndarray | None, max_iter: int | None) -> Certificate:
    """The working-set iteration from ``start`` (module docstring)."""
    P = prog.P.toarray()  # type: ignore[attr-defined]
    q = np.asarray(prog.q, dtype=np.float64)  # type: ignore[attr-defined]
    E, d, G, b, labels = _atoms(prog)
    scale = _data_scale(P, q, d, b)
    tol = EXACT.rtol * scale
    W: list[int] = []
    if start is not None and G.shape[0]:
        slack = b - G @ np.asarray(start, dtype=float)
        W = [int(i) for i in np.flatnonzero(slack <= HIGH.rtol * np.maximum(1.0, np.abs(b)))]
    budget = G.shape[0] + 20 if max_iter is None else max_iter
    seen: set[tuple[int, ...]] = set()
    bulk = True
    for it in range(budget + 1):
        key = tuple(sorted(W))
        if key in seen:
            if not bulk:
                raise CertificationFailed(f"the working set cycles after {it} changes", status="solver_error")
            bulk, seen = False, set()
        seen.add(key)
        A = np.vstack([E, G[W]]) if W else E
        c = np.concatenate([d, b[W]]) if W else d
        x, lam = _eqp(P, q, A, c)
        if not np.all(np.isfinite(x)):
            break
        xs = max(1.0, float(np.max(np.abs(x), initial=0.0)))
        mu = lam[E.shape[0]:]
        stat = float(np.max(np.abs(P @ x + q + A.T @ lam), initial=0.0)) / (scale * xs)
        viol = (G @ x - b) if G.shape[0] else np.zeros(0)
        viol[W] = np.abs(viol[W])  # held atoms: equality residual
        eq = float(np.max(np.abs(E @ x - d), initial=0.0))
        lam_scale = max(1.0, float(np.max(np.abs(lam), initial=0.0)))
        drop = mu < -tol * lam_scale
        off = np.setdiff1d(np.arange(G.shape[0]), W)
        add = off[viol[off] > tol * xs] if off.size else off
        if bulk and (drop.any() or add.size):
            W = [w for w, bad in zip(W, drop) if not bad] + [int(i) for i in add]
            continue
        if drop.any():
            W.pop(int(np.argmin(mu)))
            continue
        if add.size:
            W.append(int(off[np.argmax(viol[off])]))
            continue
        primal = max(eq, float(np.max(viol, initial=0.0))) / (scale * xs)
        dual = float(max(0.0, -mu.min())) / (scale * lam_scale) if mu.size else 0.0
        residual = max(stat, primal, dual)
        if residual > EXACT.rtol:
            break  # the least-squares point does not solve its own KKT system (a dependent working set)
        strong = np.concatenate([np.ones(E.shape[0], dtype=bool), mu > tol * lam_scale])  # weakly active rows
        return Certificate(x, prog.objective(x), tuple(labels[i] for i in sorted(W)),  # type: ignore[attr-defined]
                           _unique(P, A[strong], scale), residual, it)  # do not fix a direction
    raise CertificationFailed(f"no certified KKT point within {budget} working-set changes (infeasible, unbounded "
                              "or degenerate QP)", status="solver_error")


def certify_point(prog: object, x: np.ndarray) -> Certificate:
    """``x`` certified as a minimiser of ``prog`` by bounded least-squares multipliers (module docstring).

    Raises
    ------
    CertificationFailed
        If a scaled stationarity or primal residual of ``x`` exceeds ``EXACT``.
    """
    from scipy.optimize import lsq_linear

    P = prog.P.toarray()  # type: ignore[attr-defined]
    q = np.asarray(prog.q, dtype=np.float64)  # type: ignore[attr-defined]
    E, d, G, b, labels = _atoms(prog)
    scale = _data_scale(P, q, d, b)
    x = np.asarray(x, dtype=float)
    xs = max(1.0, float(np.max(np.abs(x), initial=0.0)))
    slack = b - G @ x if G.shape[0] else np.zeros(0)
    act = np.flatnonzero(slack <= HIGH.rtol * np.maximum(1.0, np.abs(b)))
    A = np.vstack([E, G[act]])
    g = P @ x + q
    k = E.shape[0]
    lo = np.concatenate([np.full(k, -np.inf), np.zeros(act.size)])
    lam = lsq_linear(A.T, -g, bounds=(lo, np.full(A.shape[0], np.inf)), lsmr_tol="auto").x if A.shape[0] else lo
    stat = float(np.max(np.abs(g + A.T @ lam), initial=0.0)) / (scale * xs)
    # the rows' own scale, not the cost's: a point is not made feasible by a large P or q
    row_scale = max(1.0, float(np.max(np.abs(np.concatenate([d, b])), initial=0.0)),
                    float(np.max(np.abs(np.vstack([E, G])), initial=0.0)) * xs)
    primal = max(float(np.max(np.abs(E @ x - d), initial=0.0)), float(np.max(-slack, initial=0.0))) / row_scale
    comp = float(np.max(lam[k:] * np.abs(slack[act]), initial=0.0)) / (scale * xs)  # an active atom held loosely
    residual = max(stat, primal, comp)
    if residual > EXACT.rtol:
        raise CertificationFailed(f"the point is not a KKT point: scaled residual {residual:.3g}", status="solver_error")
    lam_scale = max(1.0, float(np.max(np.abs(lam), initial=0.0)))
    strong = np.concatenate([np.ones(k, dtype=bool), lam[k:] > EXACT.rtol * scale * lam_scale])
    return Certificate(x.copy(), prog.objective(x), tuple(labels[i] for i in act),  # type: ignore[attr-defined]
                       _unique(P, A[strong], scale), residual, 0)  # weakly active rows do not fix a direction


def _data_scale(P: np.ndarray, q: np.ndarray, d: np.ndarray, b: np.ndarray) -> float:
    """The scale of stationarity and complementarity: the largest entry of ``P``, ``q`` and the sides, at least 1."""
    return max(1.0, float(np.max(np.abs(P), initial=0.0)), float(np.max(np.abs(q), initial=0.0)),
               float(np.max(np.abs(np.concatenate([d, b])), initial=0.0)))


def _unique(P: np.ndarray, A: np.ndarray, scale: float) -> bool:
    """True if ``P`` is positive definite on the null space of ``A``."""
    n = P.shape[0]
    if n and np.linalg.eigvalsh(P)[0] > PSD_RTOL * scale:
        return True  # P positive definite: unique on any subspace
    if A.shape[0]:
        _, s, Vt = np.linalg.svd(A)
        rank = int(np.sum(s > PSD_RTOL * max(1.0, float(s[0]) if s.size else 1.0)))
        Z = Vt[rank:].T
    else:
        Z = np.eye(n)
    if Z.shape[1] == 0:
        return True
    lam = np.linalg.eigvalsh(Z.T @ P @ Z)
    return bool(lam[0] > PSD_RTOL * scale)

r"""The hierarchical (lexicographic) QP: prioritised IK, eqs. (93)–(94), through the DSL, with inequalities at any level.

Level :math:`k` of the hierarchy minimises its own error over the optimal set
:math:`S_{k-1}` of the levels above it,

.. math::
    \min_{\dot q \in S_{k-1},\, w} \ \|J_k \dot q - \dot y_k\|^2_{M_k} + \|w\|^2
    \quad\text{s.t.}\quad G_k \dot q - w \le g_k,\quad \mathrm{lo} \le \dot q \le \mathrm{hi},

where :math:`G_k\dot q \le g_k` is the level's own (soft) inequality task
(``G``/``g`` and/or a joint-limit box ``limits``), :math:`w` its slack and
``lo``/``hi`` the hard box of ``solve_hierarchical(limits=...)`` (every level).
A last level minimises :math:`\|\dot q - h\|_W` over :math:`S_m`, so the answer
is unique.  Since the objective is strictly convex in :math:`(J_k\dot q, w)`
and the feasible set is convex, the optimal task value :math:`v_k = J_k\dot q^*_k`
and slack :math:`w_k^*` are unique, and

.. math::
    S_k = S_{k-1} \cap \{\dot q : J_k \dot q = v_k,\ G_k \dot q \le g_k + w^*_k\} .

A row violated at the optimum (:math:`w^*_{k,i} > 0`, beyond the solver's
tolerance tier) holds with equality on all of :math:`S_k` (else its slack
could shrink), so it joins the null space like the task rows; the other rows
stay inequalities.

**Solved on the null space.** The equalities :math:`J_j\dot q = v_j` (:math:`j \le k`)
are never handed to a solver (stacked, they are rank-deficient or inconsistent
to round-off as soon as tasks conflict or :math:`\sum d_j > n`).  Instead
:math:`\dot q = \dot q^*_{k} + Z_k u`, with :math:`Z_k` an orthonormal basis of
:math:`\ker[J_1; \dots; J_k]` (SVD with the relative rank tolerance of
:func:`~qpcontrol.laws.ik.prioritized.prioritized_ik`), and level :math:`k+1`
is a QP in :math:`u` (and :math:`w`) with only the inequalities.  Where a level
QP has no inequality at all, :math:`u` is further restricted to the row space of
:math:`J_{k+1}Z_k` (the directions it sees), so its Hessian is positive definite
and its solution unique; with inequalities the Hessian is only positive
semidefinite and solvers need the ``semidefinite`` capability.  Without any
inequality the result is (93)–(94) with the :math:`W`-weighted pseudo-inverse;
the tests check that on every solver.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_matrix, as_scalar, as_symmetric, as_vector
from ...exceptions import (
    DimensionError, InfeasibleProblem, InputError, SolveError, SolverCapabilityError,
)
from ...qp import QP, between, sqnorm
from ...solvers import get_solver
from ...tolerances import EXACT
from .limits import JointLimits

__all__ = ["HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "solve_hierarchical", "build_prioritized_ik_qp"]

F64 = NDArray[np.float64]


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class HierarchyLevel:
    r"""One priority level: an equality task, a (soft) inequality task, or both.

    Attributes
    ----------
    J : array_like, shape (d, n), optional
        Task Jacobian; the level minimises :math:`\|J\dot q - \text{target}\|^2_{\text{weight}}`.
    target : array_like, shape (d,), optional
        Desired task velocity :math:`\dot y` (required with ``J``).
    weight : array_like, shape (d, d), optional
        Symmetric positive definite metric of the task error (default :math:`I_d`).
    G, g : array_like, shapes (k, n) and (k,), optional
        Inequality task :math:`G\dot q \le g`, met if possible, otherwise with the
        least squared violation given the levels above.
    limits : JointLimits, optional
        A joint-limit box as this level's inequality task (needs ``q`` in
        :func:`solve_hierarchical` if it has position limits).
    name : str
        Label used in results and error messages (default ``"level <k>"``).
    """

    J: Any = None
    target: Any = None
    weight: Any = None
    G: Any = None
    g: Any = None
    limits: JointLimits | None = None
    name: str = ""

    def __post_init__(self) -> None:
        label = self.name or "level"
        if (self.J is None) != (self.target is None):
            raise InputError(f"{label}: `J` and `target` must be given together")
        if (self.G is None) != (self.g is None):
            raise InputError(f"{label}: `G` and `g` must be given together")
        if self.J is None and self.G is None and self.limits is None:
            raise InputError(f"{label}: a level needs a task (`J`, `target`), an inequality (`G`, `g`) or `limits`")
        if self.limits is not None and not isinstance(self.limits, JointLimits):
            raise InputError(f"{label}: `limits` must be a JointLimits; got {type(self.limits).__name__}")
        if self.J is not None:
            J = as_matrix(self.J, f"{label}.J")
            if J.shape[0] == 0:
                raise InputError(f"`{label}.J` must have at least one row; got shape {J.shape}")
            y = as_vector(self.target, f"{label}.target", J.shape[0])
            M = np.eye(J.shape[0]) if self.weight is None else as_symmetric(self.weight, f"{label}.weight",
                                                                           J.shape[0], definite="pd")
            for k, v in (("J", J), ("target", y), ("weight", M)):
                v.setflags(write=False)
                object.__setattr__(self, k, v)
        elif self.weight is not None:
            raise InputError(f"{label}: `weight` needs a task `J`")
        if self.G is not None:
            G = as_matrix(self.G, f"{label}.G")
            g = as_vector(self.g, f"{label}.g", G.shape[0])
            for k, v in (("G", G), ("g", g)):
                v.setflags(write=False)
                object.__setattr__(self, k, v)

    @property
    def n(self) -> int | None:
        """Number of joints the level's matrices have (``None`` if it only has ``limits``)."""
        for M in (self.J, self.G):
            if M is not None:
                return int(M.shape[1])
        return None

    def inequalities(self, n: int, q: F64 | None) -> tuple[F64, F64]:
        r"""The level's soft inequality rows :math:`(G, g)`, the joint box's finite sides included."""
        Gs, gs = [], []
        if self.G is not None:
            Gs.append(self.G)
            gs.append(self.g)
        if self.limits is not None:
            lo, hi = self.limits.box(n, q)
            I = np.eye(n)
            up, dn = np.isfinite(hi), np.isfinite(lo)
            Gs += [I[up], -I[dn]]
            gs += [hi[up], -lo[dn]]
        if not Gs:
            return np.zeros((0, n)), np.zeros(0)
        return np.vstack(Gs), np.concatenate(gs)


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class LevelOutcome:
    r"""What one level achieved.

    Attributes
    ----------
    name : str
    status : str
        ``"optimal"`` (its QP was solved and certified), or ``"no_freedom"``
        (nothing left to choose: the level's error was evaluated, no QP solved).
    objective : float
        Optimal value :math:`\|J\dot q - \dot y\|^2_M + \|w\|^2` (final level: :math:`\|\dot q - h\|_W`).
    error : ndarray or None
        Optimal task error :math:`J\dot q^* - \dot y` (``None`` without a task).
    slack : ndarray or None
        Optimal slack :math:`w^* \ge 0` of the inequality rows (``None`` without any).
    freedom : int
        Dimension of the null space the level could still move in.
    solver : str
    iterations : int or None
    """

    name: str
    status: str
    objective: float
    error: F64 | None
    slack: F64 | None
    freedom: int
    solver: str = ""
    iterations: int | None = None


@dataclass(frozen=True, eq=False)  # array fields: identity equality, hashable
class HierarchicalSolution:
    r"""The result of :func:`solve_hierarchical`.

    Attributes
    ----------
    dq : ndarray, shape (n,)
        The lexicographic optimum.
    levels : tuple of LevelOutcome
        One per level, highest priority first.
    final : LevelOutcome
        The last level, :math:`\min \|\dot q - h\|_W` over the optimal set.
    ranks : tuple of int
        Number of null-space directions each level's task controlled (0 for a task with no freedom left).
    """

    dq: F64
    levels: tuple[LevelOutcome, ...]
    final: LevelOutcome
    ranks: tuple[int, ...] = field(default=())


def _solved(qp: QP, solver: str, options: dict[str, Any], label: str) -> Any:
    """Solve one level's QP; a failure is re-raised as the same error class with the level named."""
    sol = qp.solve(solver, **options)
    try:
        return sol.raise_for_status()
    except SolveError as exc:
        raise type(exc)(f"{label}: {exc}", status=exc.status, raw=exc.raw, solution=exc.solution) from exc


def _row_space(B: F64, scale: float, rcond: float) -> tuple[F64, F64]:
    """Right singular vectors of ``B`` split into (seen, null) by the relative rank tolerance."""
    if B.shape[1] == 0:
        return np.zeros((0, 0)), np.zeros((0, 0))
    _, s, Vt = np.linalg.svd(B, full_matrices=True)
    k = int(np.sum(s > rcond * scale)) if scale > 0 else 0
    return Vt[:k].T, Vt[k:].T


class _Context:
    """The data every level's QP shares: the hard box and the kept inequalities of the levels above."""

    def __init__(self, n: int, lo: F64, hi: F64):
        self.n = n
        self.lo, self.hi = lo, hi
        self.kept: list[tuple[F64, F64]] = []  # G q <= g + w*
        self.anchored = False  # True once ``base`` is a solved level's point (feasible up to its solver)

    def build(self, base: F64, Z: F64, *, J: F64 | None = None, y: F64 | None = None, M: F64 | None = None,
              G: F64 | None = None, g: F64 | None = None, final: tuple[F64, F64] | None = None) -> tuple[QP, Any, Any]:
        """A QP in ``u`` (``dq = base + Z u``) and the slack ``w`` of ``G dq - w <= g``."""
        qp = QP()
        u = qp.variable("u", Z.shape[1])
        dq = base + Z @ u
        w = qp.variable("w", G.shape[0]) if G is not None and G.shape[0] else None
        obj: Any = 0.0
        if J is not None:
            obj = sqnorm(J @ dq - y, M)
        if w is not None:
            obj = obj + sqnorm(w)
            qp.subject_to(G @ dq - w <= g, name="level_inequalities")
        if final is not None:
            obj = sqnorm(dq - final[0], final[1])
        qp.minimize(obj)
        # below the first solved level, u = 0 must stay feasible: a bound the previous solver met only to
        # its tolerance is relaxed by that violation (never more), else a strict solver calls it infeasible
        lo, hi = (np.minimum(self.lo, base), np.maximum(self.hi, base)) if self.anchored else (self.lo, self.hi)
        fin_lo, fin_hi = np.isfinite(lo), np.isfinite(hi)
        if fin_lo.any() or fin_hi.any():
            idx = np.flatnonzero(fin_lo | fin_hi)
            qp.subject_to(between(lo[idx], dq[idx], hi[idx]), name="limits")
        for j, (Gk, gk) in enumerate(self.kept):
            qp.subject_to(Gk @ dq <= np.maximum(gk, Gk @ base), name=f"kept_{j}")
        return qp, u, w

    @property
    def has_inequalities(self) -> bool:
        return bool(self.kept) or bool(np.isfinite(self.lo).any() or np.isfinite(self.hi).any())


def _level_data(levels: Sequence[HierarchyLevel], n: int, q: F64 | None) -> list[tuple[F64, F64]]:
    out = []
    for k, lev in enumerate(levels):
        label = lev.name or f"level {k + 1}"
        if lev.n is not None and lev.n != n:
            what = "J" if lev.J is not None else "G"
            raise DimensionError(f"`{label}.{what}` must have {n} columns (the joints); got {lev.n}")
        out.append(lev.inequalities(n, q))
    return out


def _validate(levels: Sequence[HierarchyLevel], limits: JointLimits | None, q: Any, W: Any, h: Any,
              n: int | None = None) -> tuple[list[HierarchyLevel], int, F64 | None, F64, F64, F64, F64]:
    levels = list(levels)
    if not levels:
        raise InputError("`levels` must contain at least one HierarchyLevel; got an empty sequence")
    for k, lev in enumerate(levels):
        if not isinstance(lev, HierarchyLevel):
            raise InputError(f"`levels[{k}]` must be a HierarchyLevel; got {type(lev).__name__}")
    if limits is not None and not isinstance(limits, JointLimits):
        raise InputError(f"`limits` must be a JointLimits; got {type(limits).__name__}")
    sizes = {lev.n for lev in levels if lev.n is not None}
    if n is None:
        if not sizes:
            raise InputError("the number of joints is unknown: give at least one level a `J` or `G`")
        n = next(lev.n for lev in levels if lev.n is not None)
    qv = None if q is None else as_vector(q, "q", n)
    Wm = np.eye(n) if W is None else as_symmetric(W, "W", n, definite="pd")
    hv = np.zeros(n) if h is None else as_vector(h, "h", n)
    lo, hi = (np.full(n, -np.inf), np.full(n, np.inf)) if limits is None else limits.box(n, qv)
    return levels, n, qv, Wm, hv, lo, hi


def solve_hierarchical(
    levels: Sequence[HierarchyLevel],
    solver: str = "osqp",
    *,
    limits: JointLimits | None = None,
    q: ArrayLike | None = None,
    W: ArrayLike | None = None,
    h: ArrayLike | None = None,
    rcond: float | None = None,
    **options: Any,
) -> HierarchicalSolution:
    r"""Solve the lexicographic sequence of QPs (module docstring) with one backend.

    Parameters
    ----------
    levels : sequence of HierarchyLevel
        Highest priority first.
    solver : str
        Any backend of :func:`qpcontrol.available_solvers`; with inequalities
        it needs the ``inequality`` and ``semidefinite`` capabilities.
    limits : JointLimits, optional
        Hard joint limits, imposed at every level.
    q : array_like, shape (n,), optional
        Configuration (needed by position limits).
    W : array_like, shape (n, n), optional
        SPD metric of the final level :math:`\|\dot q - h\|_W` (default :math:`I`).
    h : array_like, shape (n,), optional
        Null-space motion (default 0).
    rcond : float, optional
        Relative rank tolerance of the null-space bases (default ``EXACT.rtol``).
    **options
        Passed to the solver.

    Returns
    -------
    HierarchicalSolution

    Raises
    ------
    InputError, DimensionError, NonConvexError
        Empty or malformed levels, mismatched joint counts, a bad ``W``/``h``/``q``.
    SolverNotAvailable, SolverCapabilityError
        Unknown solver, or one that cannot take the levels' QPs.
    InfeasibleProblem
        The hard limits admit no velocity (message names the joints), or a level's QP is infeasible.
    SolverFailed
        A level's QP did not reach a certified optimum (message names the level).

    Notes
    -----
    Without inequalities this is eqs. (93)–(94) of the seed notes; see
    docs/errata.md E19–E21.
    """
    levels, n, qv, Wm, hv, lo, hi = _validate(levels, limits, q, W, h)
    r = EXACT.rtol if rcond is None else as_scalar(rcond, "rcond")
    if not 0.0 <= r < 1.0:
        raise InputError(f"`rcond` must lie in [0, 1); got {rcond!r}")
    ineq = _level_data(levels, n, qv)
    info = get_solver(solver)
    if (limits is not None or any(G.shape[0] for G, _ in ineq)) and not (
            info.can("inequality") and info.can("semidefinite")):
        raise SolverCapabilityError(
            f"solver {solver!r} cannot take these levels: with inequalities each level's QP has a positive "
            "semidefinite Hessian, which needs the 'inequality' and 'semidefinite' capabilities")
    empty = np.flatnonzero(lo > hi)
    if empty.size:
        raise InfeasibleProblem(f"`limits` admit no joint velocity for joints {empty.tolist()} (lo > hi)",
                                status="infeasible")
    ctx = _Context(n, lo, hi)
    base, Z = np.zeros(n), np.eye(n)
    outcomes, ranks = [], []
    for k, (lev, (Gk, gk)) in enumerate(zip(levels, ineq)):
        label = lev.name or f"level {k + 1}"
        has_g = Gk.shape[0] > 0
        J, y, M = lev.J, lev.target, lev.weight
        scale = float(np.linalg.norm(J, 2)) if J is not None else 0.0
        seen, null = _row_space(J @ Z, scale, r) if J is not None else (np.zeros((Z.shape[1], 0)), np.eye(Z.shape[1]))
        status, sol_it = "no_freedom", None
        w_opt = None
        if Z.shape[1] and (has_g or (ctx.has_inequalities and J is not None and seen.shape[1])):
            qp, u, w = ctx.build(base, Z, J=J, y=y, M=M, G=Gk if has_g else None, g=gk if has_g else None)
            sol = _solved(qp, solver, options, label)
            base = base + Z @ sol[u]
            ctx.anchored = True
            w_opt = np.maximum(sol[w], 0.0) if w is not None else None
            status, sol_it = sol.status.value, sol.iterations
        elif seen.shape[1]:
            Zs = Z @ seen
            qp, u, _ = ctx.build(base, Zs, J=J, y=y, M=M)
            sol = _solved(qp, solver, options, label)
            base = base + Zs @ sol[u]
            ctx.anchored = True
            status, sol_it = sol.status.value, sol.iterations
        if has_g and w_opt is None:
            w_opt = np.maximum(Gk @ base - gk, 0.0)
        err = J @ base - y if J is not None else None
        obj = (float(err @ M @ err) if err is not None else 0.0) + (float(w_opt @ w_opt) if w_opt is not None else 0.0)
        outcomes.append(LevelOutcome(label, status, obj, err, w_opt, int(Z.shape[1]), solver if status != "no_freedom"
                                     else "", sol_it))
        if J is not None:
            ranks.append(int(seen.shape[1]))
            Z = Z @ null
        else:
            ranks.append(0)
        if has_g and w_opt is not None:
            # a row violated at the optimum (w_i* > 0) holds with equality on the whole optimal set (w* is
            # unique): it joins the null space, as the task equalities do; the others stay inequalities
            viol = w_opt > info.tolerance.atol
            if viol.any() and Z.shape[1]:
                Gv = Gk[viol]
                Z = Z @ _row_space(Gv @ Z, float(np.linalg.norm(Gv, 2)), r)[1]
            if (~viol).any():
                ctx.kept.append((Gk[~viol], gk[~viol] + w_opt[~viol]))
    if Z.shape[1]:
        qp, u, _ = ctx.build(base, Z, final=(hv, Wm))
        sol = _solved(qp, solver, options, "final level (min ||dq - h||_W)")
        base = base + Z @ sol[u]
        fin = LevelOutcome("final", sol.status.value, float((base - hv) @ Wm @ (base - hv)), None, None,
                           int(Z.shape[1]), solver, sol.iterations)
    else:
        fin = LevelOutcome("final", "no_freedom", float((base - hv) @ Wm @ (base - hv)), None, None, 0)
    return HierarchicalSolution(dq=base, levels=tuple(outcomes), final=fin, ranks=tuple(ranks))


def build_prioritized_ik_qp(
    levels: Sequence[HierarchyLevel],
    *,
    limits: JointLimits | None = None,
    q: ArrayLike | None = None,
) -> QP:
    r"""The QP of the first (highest-priority) level of :func:`solve_hierarchical`, variable ``"u"`` = :math:`\dot q`.

    Prioritised IK has no single-QP form: level :math:`k` needs the optimal
    values of the levels above it, so its QP form is the sequence that
    :func:`solve_hierarchical` builds (with this same builder) and solves.
    The first level is self-contained:
    :math:`\min_{\dot q, w} \|J_1\dot q - \dot y_1\|^2_{M_1} + \|w\|^2` s.t.
    :math:`G_1\dot q - w \le g_1` and the hard ``limits``.

    Raises
    ------
    InputError, DimensionError
        As :func:`solve_hierarchical`.

    Notes
    -----
    Level 1 of eqs. (93)–(94) of the seed notes (with limits).
    """
    levels, n, qv, _, _, lo, hi = _validate(levels, limits, q, None, None)
    (G1, g1), = _level_data(levels[:1], n, qv)
    lev = levels[0]
    ctx = _Context(n, lo, hi)
    has_g = G1.shape[0] > 0
    qp, _, _ = ctx.build(np.zeros(n), np.eye(n), J=lev.J, y=lev.target, M=lev.weight,
                         G=G1 if has_g else None, g=g1 if has_g else None)
    return qp

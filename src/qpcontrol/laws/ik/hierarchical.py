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

**Active rows with a positive multiplier join the null space too.** By
complementary slackness, a hard row (joint box, kept row) whose multiplier
:math:`\lambda_i > 0` at level :math:`k` is active on the *whole* optimal set
:math:`S_k`, whatever optimal point and multipliers the solver returned; so
:math:`S_k` is unchanged (exactly) when it is imposed as an equality.  Left as
an inequality, it makes the next level's feasible set lower-dimensional than its
variables (on the Panda bench: six bounds active after level 1 pin three of the
four directions left to level 2, the only feasible points a segment), a
degenerate active set that DAQP reported as infeasible and PIQP ran to its
iteration limit on.  A row counts as such when
:math:`\lambda_i > \sqrt{\text{atol}}\,\max(1, \|\lambda\|_\infty)` (``atol`` the
solver's tier) and its slack is below :math:`\sqrt{\text{atol}}`: misreading a
zero multiplier as positive needs a dual error :math:`1/\sqrt{\text{atol}}`
(:math:`\ge 300`) times the certified one, while missing a small positive one
only keeps the row an inequality (correct, less robust).  Rows that no longer
vary on the null space are dropped from the lower levels.  Joints with
``lo == hi`` are fixed before level 1.

**Built once, re-solved.** Each level QP is parametric in its data and kept
by its sizes (:mod:`qpcontrol.laws.ik._hier_levels`), so a control loop calling
:func:`solve_hierarchical` every step updates and re-solves them.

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
from ...exceptions import DimensionError, InfeasibleProblem, InputError, SolverCapabilityError
from ...qp import QP
from ...solvers import get_solver
from ...tolerances import EXACT
from ._hier_levels import (
    LevelCache, LevelQP, default_cache, moving_rows, restrict, row_space, solve_level, strongly_active,
)
from .limits import JointLimits

__all__ = ["HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "LevelCache", "solve_hierarchical",
           "build_prioritized_ik_qp"]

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



def _box_rows(n: int, lo: F64, hi: F64, free: NDArray[np.bool_]) -> tuple[F64, F64, F64]:
    r"""The hard box on the free joints with a finite side as rows :math:`lo \le G\dot q \le hi`."""
    sel = free & (np.isfinite(lo) | np.isfinite(hi))
    return np.eye(n)[sel], lo[sel], hi[sel]


def _lexicographic(levels: list[HierarchyLevel], ineq: list[tuple[F64, F64]], n: int, lo: F64, hi: F64, Wm: F64,
                   hv: F64, solver: str, options: dict[str, Any], r: float, cache: LevelCache
                   ) -> HierarchicalSolution:
    """The level loop of :func:`solve_hierarchical` (module docstring), on validated data."""
    tier = get_solver(solver).tolerance
    sq = float(np.sqrt(tier.atol))
    free = ~(np.isfinite(lo) & (lo == hi))  # a joint with lo == hi is fixed exactly, not by two opposite rows
    base = np.where(free, 0.0, lo)
    Z = np.eye(n)[:, free]
    Gh, ghl, ghu = _box_rows(n, lo, hi, free)
    anchored = False
    none_r = np.zeros((0, 0))
    outcomes, ranks = [], []
    for k, (lev, (Gk, gk)) in enumerate(zip(levels, ineq)):
        label = lev.name or f"level {k + 1}"
        nz = Z.shape[1]
        J, y, M = lev.J, lev.target, lev.weight
        has_g = Gk.shape[0] > 0
        if J is not None:
            Lt = np.linalg.cholesky(M).T  # M = L L': ||e||_M^2 = ||L'e||^2
            Jt, yt = Lt @ J, Lt @ y
            seen, null = row_space(J @ Z, float(np.linalg.norm(J, 2)), r) if nz else (none_r, none_r)
        else:
            Jt, yt, seen, null = np.zeros((0, n)), np.zeros(0), np.zeros((nz, 0)), np.eye(nz)
        rows = moving_rows(Gh, ghl, ghu, base, Z, r, anchored)
        status, iters, w_opt = "no_freedom", None, None
        fixed: list[F64] = []
        if nz and (has_g or ((rows["G1"].shape[0] or rows["G2"].shape[0]) and seen.shape[1])):
            lq = cache.get(Jt @ Z, yt - Jt @ base, Gk @ Z, gk - Gk @ base, rows["G1"], rows["g1"], rows["G2"],
                           rows["l2"], rows["u2"])
            u, w, z1, z2, status, iters = solve_level(lq, solver, options, label)
            base = base + Z @ u
            anchored = True
            w_opt = None if w is None else np.maximum(w, 0.0)
            # complementary slackness: a row with a positive multiplier is active on the whole optimal set
            fixed.append(Gh[strongly_active(rows, u, z1, z2, sq)])
        elif nz and seen.shape[1]:
            Zs = Z @ seen  # no inequality moves: the directions the task sees, a positive definite QP
            e0, v0 = np.zeros((0, Zs.shape[1])), np.zeros(0)
            lq = cache.get(Jt @ Zs, yt - Jt @ base, e0, v0, e0, v0, e0, v0, v0)
            u, _, _, _, status, iters = solve_level(lq, solver, options, label)
            base = base + Zs @ u
            anchored = True
        if has_g and w_opt is None:
            w_opt = np.maximum(Gk @ base - gk, 0.0)
        err = J @ base - y if J is not None else None
        obj = (float(err @ M @ err) if err is not None else 0.0) + (float(w_opt @ w_opt) if w_opt is not None else 0.0)
        outcomes.append(LevelOutcome(label, status, obj, err, w_opt, int(nz), solver if status != "no_freedom" else "",
                                     iters))
        ranks.append(int(seen.shape[1]))
        if J is not None and nz:
            Z = Z @ null
        if has_g and w_opt is not None:
            # a row violated at the optimum (w_i* > 0) holds with equality on the whole optimal set (w* is
            # unique): it joins the null space, as the task equalities do; the others are kept as inequalities
            viol = w_opt > tier.atol
            fixed.append(Gk[viol])
            Gh = np.vstack([Gh, Gk[~viol]])
            ghl = np.concatenate([ghl, np.full(int((~viol).sum()), -np.inf)])
            ghu = np.concatenate([ghu, gk[~viol] + w_opt[~viol]])
        if fixed:
            Z = restrict(Z, np.vstack(fixed), r)
    nz = Z.shape[1]
    if nz:
        Lt = np.linalg.cholesky(Wm).T
        rows = moving_rows(Gh, ghl, ghu, base, Z, r, anchored)
        lq = cache.get(Lt @ Z, Lt @ (hv - base), np.zeros((0, nz)), np.zeros(0), rows["G1"], rows["g1"], rows["G2"],
                       rows["l2"], rows["u2"])
        u, _, _, _, status, iters = solve_level(lq, solver, options, "final level (min ||dq - h||_W)")
        base = base + Z @ u
        fin = LevelOutcome("final", status, float((base - hv) @ Wm @ (base - hv)), None, None, int(nz), solver, iters)
    else:
        fin = LevelOutcome("final", "no_freedom", float((base - hv) @ Wm @ (base - hv)), None, None, 0)
    return HierarchicalSolution(dq=base, levels=tuple(outcomes), final=fin, ranks=tuple(ranks))


def solve_hierarchical(
    levels: Sequence[HierarchyLevel],
    solver: str = "osqp",
    *,
    limits: JointLimits | None = None,
    q: ArrayLike | None = None,
    W: ArrayLike | None = None,
    h: ArrayLike | None = None,
    rcond: float | None = None,
    cache: LevelCache | None = None,
    **options: Any,
) -> HierarchicalSolution:
    r"""Solve the lexicographic sequence of QPs (module docstring) with one backend.

    The level QPs are built once per size and re-solved on later calls
    (:mod:`qpcontrol.laws.ik._hier_levels`): a control loop that calls this
    every step with the same task shapes updates and warm-starts them.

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
    cache : LevelCache, optional
        Where the built level QPs are kept (default: one per thread, shared by
        every call in that thread; pass ``LevelCache()`` for a private one).  A
        cache holds solver sessions: never share one between threads that solve
        at the same time.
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
    if cache is not None and not isinstance(cache, LevelCache):
        raise InputError(f"`cache` must be a LevelCache; got {type(cache).__name__}")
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
    return _lexicographic(levels, ineq, n, lo, hi, Wm, hv, solver, dict(options), r,
                          default_cache() if cache is None else cache)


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
    :math:`\min_{\dot q, w} \|L^\top(J_1\dot q - \dot y_1)\|^2 + \|w\|^2` (:math:`M_1 = LL^\top`) s.t.
    :math:`G_1\dot q - w \le g_1` (constraint ``"soft"``) and the finite sides of the hard
    ``limits`` as rows :math:`\pm\dot q_i \le \dots` (constraint ``"hard"``); a
    fresh QP, not one of :func:`solve_hierarchical`'s cached ones.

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
    if lev.J is not None:
        Lt = np.linalg.cholesky(lev.weight).T
        A, b = Lt @ lev.J, Lt @ lev.target
    else:
        A, b = np.zeros((0, n)), np.zeros(0)
    rows = moving_rows(*_box_rows(n, lo, hi, np.ones(n, dtype=bool)), np.zeros(n), np.eye(n), 0.0, False)
    return LevelQP(A, b, G1, g1, rows["G1"], rows["g1"], rows["G2"], rows["l2"], rows["u2"]).qp

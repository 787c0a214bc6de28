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

**On DAQP, one call.** With ``solver="daqp"`` the whole hierarchy is first
handed to DAQP's hierarchical mode in one call and its answer certified level
by level by our own residuals (:mod:`qpcontrol.laws.ik._hier_daqp`); the
cascade below answers where that certificate fails, and
``HierarchicalSolution.path`` says which route answered and why.
:func:`~qpcontrol.laws.ik.hierarchical_loop.hierarchical_loop` is the same as
an explicit loop object built once.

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

**Resolved or refused.** A level QP's residuals are within the solver's tier even where a task direction of
small singular value :math:`\sigma` is missed (its gradient is :math:`\sigma` times the task's residual): on
a top task with singular values (1, 1e-3, 1e-6) DAQP and OSQP answered 0.1–0.9 from (93)–(94).  A level
that is locally a least squares (no row held by a multiplier, no soft row violated) must pass the forward test
(:func:`_forward_test`); where it does not, :class:`~qpcontrol.exceptions.SolverFailed` names the level.  The
rank convention is E20's: a direction of :math:`J_kZ_{k-1}` counts where it exceeds
``rcond`` :math:`\|J_k\|_2` (``EXACT.rtol`` = 1e-10 by default); a direction that counts is either resolved
to the tier or the answer is refused, never given to a lower level.
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_scalar, as_symmetric, as_vector
from ...exceptions import (
    DimensionError, InfeasibleProblem, InputError, QPControlError, SolverCapabilityError, SolverFailed,
)
from ...qp import QP, sqnorm
from ...solvers import get_solver
from ...tolerances import EXACT
from ._hier_daqp import DaqpHierarchy, LevelData, daqp_solution, forward_error
from ._hier_nnls import _rrqr
from ._hier_types import HierarchicalSolution, HierarchyLevel, LevelOutcome, within_range
from ._hier_levels import (
    LevelCache, LevelQP, default_cache, moving_rows, restrict, row_space, solve_level, strongly_active,
)
from .limits import JointLimits

__all__ = ["HierarchyLevel", "LevelOutcome", "HierarchicalSolution", "LevelCache", "solve_hierarchical",
           "build_prioritized_ik_qp"]

F64 = NDArray[np.float64]
_LOG = logging.getLogger("qpcontrol")



def level_inequalities(levels: Sequence[HierarchyLevel], n: int, q: F64 | None) -> list[tuple[F64, F64]]:
    """Each level's soft inequality rows ``(G, g)`` (its own and its joint box's); joint counts checked."""
    out = []
    for k, lev in enumerate(levels):
        label = lev.name or f"level {k + 1}"
        if lev.n is not None and lev.n != n:
            what = "J" if lev.J is not None else "G"
            raise DimensionError(f"`{label}.{what}` must have {n} columns (the joints); got {lev.n}")
        out.append(lev.inequalities(n, q))
    return out


def validate_levels(levels: Sequence[HierarchyLevel], limits: JointLimits | None, q: Any, W: Any, h: Any,
                    n: int | None = None) -> tuple[list[HierarchyLevel], int, F64 | None, F64, F64, F64, F64]:
    """``(levels, n, q, W, h, lo, hi)`` checked and with their defaults; the hard box at ``q``."""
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
    qv = None if q is None else within_range(as_vector(q, "q", n), "q")
    Wm = np.eye(n) if W is None else within_range(as_symmetric(W, "W", n, definite="pd"), "W")
    hv = np.zeros(n) if h is None else within_range(as_vector(h, "h", n), "h")
    lo, hi = (np.full(n, -np.inf), np.full(n, np.inf)) if limits is None else limits.box(n, qv)
    return levels, n, qv, Wm, hv, lo, hi



def _box_rows(n: int, lo: F64, hi: F64, free: NDArray[np.bool_]) -> tuple[F64, F64, F64]:
    r"""The hard box on the free joints with a finite side as rows :math:`lo \le G\dot q \le hi`."""
    sel = free & (np.isfinite(lo) | np.isfinite(hi))
    return np.eye(n)[sel], lo[sel], hi[sel]


def _met_at(x: F64, G: F64, g: F64, Gh: F64, ghl: F64, ghu: F64, atol: float) -> bool:
    """True if ``x`` meets the rows ``G x <= g`` and the hard rows ``ghl <= Gh x <= ghu`` (to ``atol``, relative)."""
    if np.any(G @ x - g > atol * np.maximum(1.0, np.abs(g))):
        return False
    a = Gh @ x
    return not (np.any(a - ghu > atol * np.maximum(1.0, np.abs(ghu)))
                or np.any(ghl - a > atol * np.maximum(1.0, np.abs(ghl))))


def _forward_test(label: str, Jt: F64, yt: F64, Z: F64, x: F64, rcond: float, tol: float) -> None:
    r"""Raise :class:`SolverFailed` where ``x`` is further than ``tol`` from the level's least-squares optimum.

    A level QP is certified by its residuals, which cannot see a task direction of small singular value
    :math:`\sigma` (the gradient there is :math:`\sigma` times the task residual): on a top task with singular
    values (1, 1e-3, 1e-6) DAQP and OSQP stop 0.1-0.9 away from the optimum with every residual within the tier,
    a priority inversion reported as optimal (the tester's defect 2).  Where the level is locally a least
    squares on :math:`\dot q = x + Z\delta` (no row held by a multiplier, no soft row violated), the step
    :math:`\|(J_t Z)^+(J_t x - y_t)\|` (:func:`~qpcontrol.laws.ik._hier_daqp.forward_error`) must be within
    ``tol`` :math:`\max(1, \|x\|)`: else the task is more ill-conditioned than the solver's tolerance resolves,
    and no answer is the honest one.
    """
    B = Jt @ Z
    if not B.size:
        return
    res = Jt @ x - yt
    k, Q, R, piv = _rrqr(B.T, float(np.linalg.norm(Jt, 2)), rcond)
    fe = forward_error(res, B.T @ res, Q, R, piv, k, True)
    if fe > tol * max(1.0, float(np.linalg.norm(x))):
        raise SolverFailed(f"{label}: the solver's answer is {fe:.1e} (in dq) from the level's least-squares optimum, "
                           f"beyond the tolerance {tol:g}: the task is too ill-conditioned for this solver's "
                           "tolerance (an exact active-set solver such as quadprog may resolve it)",
                           status="inaccurate")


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
        if J is None and has_g and _met_at(base, Gk, gk, Gh, ghl, ghu, tier.atol):
            # an inequality level already met at the point of the levels above: its optimum (zero slack) is
            # that point, no QP.  Solved as one, every term of its QP vanishes at the answer (q = 0, w = 0,
            # u ~ 0 for a box containing 0), and the certificate's relative dual scale (~1e-11) turned round-off
            # into 'inaccurate' on clarabel, piqp and scs (issue 18)
            status, w_opt = "optimal", np.maximum(Gk @ base - gk, 0.0)
        elif nz and (has_g or ((rows["G1"].shape[0] or rows["G2"].shape[0]) and seen.shape[1])):
            lq = cache.get(Jt @ Z, yt - Jt @ base, Gk @ Z, gk - Gk @ base, rows["G1"], rows["g1"], rows["G2"],
                           rows["l2"], rows["u2"])
            u, w, z1, z2, status, iters = solve_level(lq, solver, options, label)
            base = base + Z @ u
            anchored = True
            w_opt = None if w is None else np.maximum(w, 0.0)
            # complementary slackness: a row with a positive multiplier is active on the whole optimal set
            fixed.append(Gh[strongly_active(rows, u, z1, z2, sq)])
            if J is not None and not fixed[-1].shape[0] and not (w_opt is not None and (w_opt > tier.atol).any()):
                _forward_test(label, Jt, yt, Z, base, r, tier.atol)  # locally a least squares: the forward test
        elif nz and seen.shape[1]:
            Zs = Z @ seen  # no inequality moves: the directions the task sees, a positive definite QP
            e0, v0 = np.zeros((0, Zs.shape[1])), np.zeros(0)
            lq = cache.get(Jt @ Zs, yt - Jt @ base, e0, v0, e0, v0, e0, v0, v0)
            u, _, _, _, status, iters = solve_level(lq, solver, options, label)
            base = base + Zs @ u
            anchored = True
            _forward_test(label, Jt, yt, Zs, base, r, tier.atol)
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
    cascade: bool = False,
    **options: Any,
) -> HierarchicalSolution:
    r"""Solve the lexicographic sequence of QPs (module docstring) with one backend.

    With ``solver="daqp"`` the whole hierarchy is first solved in one call of
    DAQP's hierarchical mode and its answer certified level by level
    (:mod:`qpcontrol.laws.ik._hier_daqp`); where it is not certified, the
    cascade answers and ``path`` says why.  Every other solver, and
    ``cascade=True``, answers by the cascade: one QP per level, built once per
    size and re-solved on later calls (:mod:`qpcontrol.laws.ik._hier_levels`).
    A control loop is better served by :func:`hierarchical_loop`, built once.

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
    cascade : bool
        Answer by the cascade of level QPs even on ``"daqp"`` (the reference route).
    **options
        Passed to the solver (with ``"daqp"``, to its hierarchical call too).  Unknown names raise
        :class:`~qpcontrol.exceptions.InputError` before anything is solved.

    Returns
    -------
    HierarchicalSolution
        ``path`` names the route that answered.

    Raises
    ------
    InputError, DimensionError, NonConvexError
        Empty or malformed levels, mismatched joint counts, a bad ``W``/``h``/``q``, an unknown option.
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
    levels, n, qv, Wm, hv, lo, hi = validate_levels(levels, limits, q, W, h)
    r = rank_rtol(rcond)
    if cache is not None and not isinstance(cache, LevelCache):
        raise InputError(f"`cache` must be a LevelCache; got {type(cache).__name__}")
    ineq = level_inequalities(levels, n, qv)
    info = check_capability(solver, limits, ineq)
    empty = np.flatnonzero(lo > hi)
    if empty.size:
        raise InfeasibleProblem(f"`limits` admit no joint velocity for joints {empty.tolist()} (lo > hi)",
                                status="infeasible")
    check_options(solver, options)
    reason = ""
    if solver == "daqp" and not cascade:
        data = level_records(levels, ineq)
        boxed = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
        plan = DaqpHierarchy(n, [(d.A.shape[0], d.G.shape[0]) for d in data], boxed, Wm, np.linalg.inv(Wm))
        sol, reason = daqp_solution(plan, data, lo, hi, hv, {**info.defaults, **options}, info.tolerance.atol, r)
        if sol is not None:
            return sol
        _LOG.debug("solve_hierarchical: DAQP's hierarchy not certified (%s); the cascade answers", reason)
    sol = _lexicographic(levels, ineq, n, lo, hi, Wm, hv, solver, dict(options), r,
                         default_cache() if cache is None else cache)
    return replace(sol, path=f"hierarchical:cascade(fallback: {reason})") if reason else sol


def check_capability(solver: str, limits: JointLimits | None, ineq: list[tuple[F64, F64]]) -> Any:
    """The solver's registry entry, if it can take these levels' QPs; else :class:`SolverCapabilityError`."""
    info = get_solver(solver)
    if (limits is not None or any(G.shape[0] for G, _ in ineq)) and not (
            info.can("inequality") and info.can("semidefinite")):
        raise SolverCapabilityError(
            f"solver {solver!r} cannot take these levels: with inequalities each level's QP has a positive "
            "semidefinite Hessian, which needs the 'inequality' and 'semidefinite' capabilities")
    return info


def rank_rtol(rcond: Any) -> float:
    """The relative rank tolerance ``rcond`` checked (default ``EXACT.rtol``)."""
    r = EXACT.rtol if rcond is None else as_scalar(rcond, "rcond")
    if not 0.0 <= r < 1.0:
        raise InputError(f"`rcond` must lie in [0, 1); got {rcond!r}")
    return r


def level_records(levels: Sequence[HierarchyLevel], ineq: list[tuple[F64, F64]]) -> list[LevelData]:
    r"""The validated levels as :class:`LevelData`: tasks whitened by their metric (:math:`A = L^\top J`)."""
    out = []
    for k, (lev, (G, g)) in enumerate(zip(levels, ineq)):
        n = G.shape[1]
        if lev.J is not None:
            Lt = np.linalg.cholesky(lev.weight).T
            A, b = Lt @ lev.J, Lt @ lev.target
        else:
            A, b = np.zeros((0, n)), np.zeros(0)
        out.append(LevelData(A, b, G, g, lev.name or f"level {k + 1}", lev.J, lev.target))
    return out


_CHECKED: dict[tuple[str, str], None] = {}


def check_options(solver: str, options: dict[str, Any]) -> None:
    """Raise :class:`InputError` for options ``solver`` does not take, by the general path's own check.

    A level QP without constraints, or a hierarchy with no freedom left, may
    never hand the options to the backend (qpsolvers' unconstrained path
    ignores them): a one-variable QP with one inequality row is solved with
    them once, and its :class:`InputError` re-raised naming the option.  A set
    that passed is remembered (by solver and ``repr``), so the check costs a
    solve only the first time.
    """
    if not options:
        return
    key = (solver, repr(sorted(options.items())))
    if key in _CHECKED:
        return
    probe = QP()
    x = probe.variable("x", 1)
    probe.minimize(sqnorm(x - 1.0))
    probe.subject_to(x <= 0.0)
    try:
        probe.solve(solver, **options)
    except InputError as exc:
        raise InputError(f"solve_hierarchical: invalid option(s) {sorted(options)} for solver {solver!r}: {exc}"
                         ) from exc
    except QPControlError:  # a valid option may still make the probe fail (iter_limit=0): not our question
        pass
    if len(_CHECKED) > 256:
        _CHECKED.clear()
    _CHECKED[key] = None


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
    levels, n, qv, _, _, lo, hi = validate_levels(levels, limits, q, None, None)
    (G1, g1), = level_inequalities(levels[:1], n, qv)
    lev = levels[0]
    if lev.J is not None:
        Lt = np.linalg.cholesky(lev.weight).T
        A, b = Lt @ lev.J, Lt @ lev.target
    else:
        A, b = np.zeros((0, n)), np.zeros(0)
    rows = moving_rows(*_box_rows(n, lo, hi, np.ones(n, dtype=bool)), np.zeros(n), np.eye(n), 0.0, False)
    return LevelQP(A, b, G1, g1, rows["G1"], rows["g1"], rows["G2"], rows["l2"], rows["u2"]).qp

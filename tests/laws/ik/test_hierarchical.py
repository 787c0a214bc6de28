"""The hierarchical QP: (93)-(94) on every solver, joint limits at any level, against brute-force level-by-level solves.

Ground truths: the brute-force lexicographic solve of test_prioritized (scipy null spaces, no solver) and,
with inequalities, cvxpy (Clarabel) level by level on scipy null-space bases.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import (
    DimensionError, InfeasibleProblem, InputError, NonConvexError, SolverCapabilityError, SolverFailed,
    SolverNotAvailable, available_solvers, get_solver,
)
from qpcontrol.laws.ik.hierarchical import HierarchyLevel, build_prioritized_ik_qp, solve_hierarchical
from qpcontrol.laws.ik.limits import JointLimits
from qpcontrol.laws.ik.prioritized import prioritized_ik
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from .test_prioritized import lexicographic, stack

ALL = [s.name for s in available_solvers()]

WITH_LIMITS = [s.name for s in available_solvers("inequality") if s.can("semidefinite")]
WITHOUT_CAPABILITY = [s.name for s in available_solvers() if not (s.can("inequality") and s.can("semidefinite"))]


def levels_of(Js, ys, names=None):
    return [HierarchyLevel(J, y, name=(names[i] if names else "")) for i, (J, y) in enumerate(zip(Js, ys))]


def close(a, b, tol, scale=10):
    np.testing.assert_allclose(a, b, rtol=tol.rtol, atol=tol.atol * scale)


@pytest.mark.parametrize("solver", ALL)
def test_equals_prioritized_ik_without_inequalities(rng, solver):
    Js, ys = stack(rng, "conflicting")
    n = Js[0].shape[1]
    W, h = random_spd(rng, n, cond=20.0), rng.standard_normal(n)
    res = solve_hierarchical(levels_of(Js, ys), solver, W=W, h=h)
    ref, residuals = lexicographic(Js, ys, W, h)
    tol = get_solver(solver).tolerance
    close(res.dq, ref, tol)
    close(res.dq, prioritized_ik(Js, ys, W, h).dq, tol)
    assert [lv.status for lv in res.levels] == ["optimal"] * 3 and res.final.status == "optimal"
    assert res.ranks == (3, 2, 1)
    for lv, r in zip(res.levels, residuals):
        close(lv.error, r, tol)
        assert lv.objective == pytest.approx(r @ r, rel=tol.rtol, abs=tol.atol * 10)
        assert lv.slack is None


def test_dependent_task_has_no_freedom_and_overdetermined_stack_ends_fixed(rng):
    Js, ys = stack(rng, "dependent")
    res = solve_hierarchical(levels_of(Js, ys), "clarabel")
    ref, residuals = lexicographic(Js, ys, np.eye(Js[0].shape[1]), np.zeros(Js[0].shape[1]))
    tol = get_solver("clarabel").tolerance
    close(res.dq, ref, tol)
    assert res.levels[1].status == "no_freedom" and res.ranks == (3, 0, 2)
    close(res.levels[1].error, residuals[1], tol)
    n = 4
    Jo = [rng.standard_normal((2, n)), rng.standard_normal((2, n)), rng.standard_normal((2, n))]
    yo = [rng.standard_normal(2) for _ in Jo]
    res = solve_hierarchical(levels_of(Jo, yo), "clarabel")
    assert res.levels[2].status == "no_freedom" and res.final.status == "no_freedom" and res.levels[2].freedom == 0
    close(res.dq, lexicographic(Jo, yo, np.eye(n), np.zeros(n))[0], tol)


# ------------------------------------------------------------------ inequalities: brute force with cvxpy
def cvxpy_check(Js, ys, lo, hi, W, h, dq, tol, soft=None):
    """Each level's optimal value by cvxpy/Clarabel over {lo <= x <= hi} ∩ {J_j x = J_j dq, j < k} (null-space
    basis from scipy), compared with the value at ``dq``; then the unique final argmin, compared with ``dq``.

    By induction this certifies dq: level 1 is solved over the whole box; if the value of J_j at dq is
    optimal for every j < k, {J_j x = J_j dq} ∩ box is exactly the optimal set of the levels above.
    ``soft``: {k: (G, g)} soft inequality rows of level k (slack objective, kept as G x <= g + w* below).
    The box is widened to contain ``dq`` (by its violation, which the callers bound by the solver's tier):
    where limits pin every remaining direction, a point outside the box by 1e-8 leaves cvxpy nothing feasible.
    """
    n = len(dq)
    lo, hi = np.minimum(lo, dq), np.maximum(hi, dq)
    kept = []
    values = []
    for k, (J, y) in enumerate(zip(Js, ys)):
        above = [A for A in Js[:k] if A is not None]
        Z = sla.null_space(np.vstack(above)) if above else np.eye(n)
        u = cp.Variable(Z.shape[1])
        x = dq + Z @ u
        cons = [x >= lo, x <= hi] + [G @ x <= g for G, g in kept]
        obj = cp.sum_squares(J @ x - y) if J is not None else 0
        if soft and k in soft:
            G, g = soft[k]
            w = cp.Variable(G.shape[0])
            cons.append(G @ x - w <= g)
            obj = obj + cp.sum_squares(w)
        prob = cp.Problem(cp.Minimize(obj), cons)
        prob.solve(solver=cp.CLARABEL)
        ours = (float(np.sum((J @ dq - y) ** 2)) if J is not None else 0.0)
        if soft and k in soft:
            G, g = soft[k]
            ours += float(np.sum(np.maximum(G @ dq - g, 0) ** 2))
            kept.append((G, g + np.maximum(G @ dq - g, 0)))
        assert ours == pytest.approx(prob.value, rel=tol.rtol * 10, abs=tol.atol * 10), (k, ours, prob.value)
        values.append(prob.value)
    Jn = [J for J in Js if J is not None]
    Z = sla.null_space(np.vstack(Jn))
    u = cp.Variable(Z.shape[1])
    x = dq + Z @ u
    cons = [x >= lo, x <= hi] + [G @ x <= g for G, g in kept]
    cp.Problem(cp.Minimize(cp.quad_form(x - h, W)), cons).solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(x.value, dq, rtol=tol.rtol * 10, atol=tol.atol * 100)
    return values


def limited_case(rng):
    n = 6
    Js = [rng.standard_normal((2, n)), rng.standard_normal((2, n)), rng.standard_normal((1, n))]
    ys = [3.0 * rng.standard_normal(2), 3.0 * rng.standard_normal(2), 3.0 * rng.standard_normal(1)]
    q = rng.uniform(-1, 1, n)
    q[:2] = [1.3, -1.35]  # near the position limits: the position box binds before the velocity box
    limits = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=np.full(n, -1.5), q_max=np.full(n, 1.5), dt=0.5)
    W, h = random_spd(rng, n), rng.standard_normal(n)
    return Js, ys, q, limits, W, h


@pytest.mark.parametrize("solver", WITH_LIMITS)
def test_limits_respected_where_the_closed_form_violates_them(rng, solver):
    Js, ys, q, limits, W, h = limited_case(rng)
    n = len(q)
    lo, hi = limits.box(n, q)
    np.testing.assert_allclose([hi[0], lo[1]], [0.4, -0.3])  # (1.5 - 1.3) / 0.5 and (-1.5 + 1.35) / 0.5
    closed = prioritized_ik(Js, ys, W, h).dq
    assert np.any(closed > hi + 0.1) or np.any(closed < lo - 0.1)  # the closed form breaks the limits
    res = solve_hierarchical(levels_of(Js, ys), solver, limits=limits, q=q, W=W, h=h)
    tol = get_solver(solver).tolerance
    assert np.all(res.dq <= hi + tol.atol * 10) and np.all(res.dq >= lo - tol.atol * 10)
    values = cvxpy_check(Js, ys, lo, hi, W, h, res.dq, tol)
    for lv, v in zip(res.levels, values):
        assert lv.objective == pytest.approx(v, rel=tol.rtol * 10, abs=tol.atol * 10)
    assert values[0] > EXACT.atol or values[1] > EXACT.atol  # the limits cost some task accuracy


@pytest.mark.parametrize("solver", WITH_LIMITS)
def test_inactive_limits_change_nothing(rng, solver):
    Js, ys = stack(rng, "conflicting")
    n = Js[0].shape[1]
    W, h = random_spd(rng, n), rng.standard_normal(n)
    ref, _ = lexicographic(Js, ys, W, h)
    limits = JointLimits(dq_min=ref - 1.0, dq_max=ref + 1.0)
    res = solve_hierarchical(levels_of(Js, ys), solver, limits=limits, W=W, h=h)
    close(res.dq, ref, get_solver(solver).tolerance, scale=100)


SOFT_SOLVERS = [s for s in ("clarabel", "piqp", "proxqp", "osqp", "casadi:qpoases") if s in ALL]


@pytest.mark.parametrize("solver", SOFT_SOLVERS)
def test_joint_limit_level_below_a_task_keeps_its_optimal_slack(rng, solver):
    """Priority: task 1 > a velocity box (soft) > task 2.  Task 1 forces some joints past the box; the
    box is then violated as little as possible, and task 2 may not increase that violation."""
    n = 5
    J1 = rng.standard_normal((2, n))
    y1 = np.array([6.0, -5.0])
    J2, y2 = rng.standard_normal((2, n)), 4.0 * rng.standard_normal(2)
    box = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n))
    levels = [HierarchyLevel(J1, y1, name="reach"), HierarchyLevel(limits=box, name="box"),
              HierarchyLevel(J2, y2, name="posture")]
    res = solve_hierarchical(levels, solver)
    tol = get_solver(solver).tolerance
    G, g = np.vstack([np.eye(n), -np.eye(n)]), np.ones(2 * n)
    lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
    values = cvxpy_check([J1, None, J2], [y1, None, y2], lo, hi, np.eye(n), np.zeros(n), res.dq, tol, soft={1: (G, g)})
    box_level = res.levels[1]
    assert box_level.error is None and box_level.slack.shape == (2 * n,)
    assert box_level.objective == pytest.approx(values[1], rel=tol.rtol * 10, abs=tol.atol * 10)
    assert values[1] > 0.1  # task 1 really needs a joint outside the box
    close(J1 @ res.dq, y1, tol)  # task 1 still exact


@pytest.mark.parametrize("solver", SOFT_SOLVERS[:2])
def test_feasible_limit_level_on_top_acts_as_hard_limits(rng, solver):
    Js, ys, q, limits, W, h = limited_case(rng)
    hard = solve_hierarchical(levels_of(Js, ys), solver, limits=limits, q=q, W=W, h=h)
    soft = solve_hierarchical([HierarchyLevel(limits=limits, name="limits")] + levels_of(Js, ys), solver, q=q, W=W, h=h)
    tol = get_solver(solver).tolerance
    assert soft.levels[0].objective <= tol.atol * 10  # feasible: zero slack
    close(soft.dq, hard.dq, tol, scale=100)


def test_build_prioritized_ik_qp_is_the_first_level(rng):
    Js, ys, q, limits, W, h = limited_case(rng)
    n = len(q)
    lo, hi = limits.box(n, q)
    qp = build_prioritized_ik_qp(levels_of(Js, ys), limits=limits, q=q)
    sol = qp.solve("clarabel")
    dq = sol[qp.variables["u"]]
    x = cp.Variable(n)
    prob = cp.Problem(cp.Minimize(cp.sum_squares(Js[0] @ x - ys[0])), [x >= lo, x <= hi])
    prob.solve(solver=cp.CLARABEL)
    tol = get_solver("clarabel").tolerance
    assert sol.objective == pytest.approx(prob.value, rel=tol.rtol * 10, abs=tol.atol * 10)
    close(Js[0] @ dq, Js[0] @ x.value, tol, scale=100)  # the task value at the optimum is unique
    qp0 = build_prioritized_ik_qp(levels_of(Js, ys))  # no limits: the pseudo-inverse image
    close(Js[0] @ qp0.solve("clarabel")[qp0.variables["u"]], ys[0], tol)


# ------------------------------------------------------------------ failures and bad input
def test_solver_failure_names_the_level(rng):
    Js, ys, q, limits, W, h = limited_case(rng)
    with pytest.raises(SolverFailed, match=r"^reach: solver 'osqp' ended with status 'max_iter'"):
        solve_hierarchical(levels_of(Js, ys, ["reach", "b", "c"]), "osqp", limits=limits, q=q, max_iter=1)


def test_empty_box_is_infeasible(rng):
    n = 3
    limits = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=-np.ones(n), q_max=np.ones(n), dt=0.1)
    q = np.array([0.0, 1.5, 0.0])  # 0.5 beyond q_max: one step of 0.1 s at 1 rad/s cannot come back
    with pytest.raises(InfeasibleProblem, match=r"joints \[1\]"):
        solve_hierarchical([HierarchyLevel(np.eye(n), np.zeros(n))], "clarabel", limits=limits, q=q)


@pytest.mark.parametrize("solver", WITHOUT_CAPABILITY)
def test_solvers_without_the_capability_are_refused(rng, solver):
    lev = [HierarchyLevel(rng.standard_normal((2, 3)), np.zeros(2))]
    with pytest.raises(SolverCapabilityError, match=r"'inequality' and 'semidefinite'"):
        solve_hierarchical(lev, solver, limits=JointLimits(dq_min=-np.ones(3), dq_max=np.ones(3)))


def test_unknown_solver():
    with pytest.raises(SolverNotAvailable, match=r"solver 'ideal' is unknown"):
        solve_hierarchical([HierarchyLevel(np.eye(2), np.zeros(2))], "ideal")


@pytest.mark.parametrize("kwargs,exc,msg", [
    (dict(J=np.eye(2)), InputError, r"`J` and `target` must be given together"),
    (dict(G=np.eye(2)), InputError, r"`G` and `g` must be given together"),
    (dict(), InputError, r"a level needs a task"),
    (dict(J=np.eye(2), target=np.zeros(3)), DimensionError, r"`level.target` must have shape \(2,\)"),
    (dict(J=np.eye(2), target=np.zeros(2), weight=-np.eye(2)), NonConvexError, r"`level.weight` must be symmetric positive definite"),
    (dict(G=np.eye(2), g=np.zeros(2), weight=np.eye(2)), InputError, r"`weight` needs a task"),
    (dict(J=np.zeros((0, 2)), target=np.zeros(0), name="t"), InputError, r"`t.J` must have at least one row"),
    (dict(limits=(0, 1)), InputError, r"`limits` must be a JointLimits"),
])
def test_bad_levels(kwargs, exc, msg):
    copies = {k: np.array(v, copy=True) for k, v in kwargs.items() if isinstance(v, np.ndarray)}
    with pytest.raises(exc, match=msg):
        HierarchyLevel(**kwargs)
    for k, v in copies.items():
        np.testing.assert_array_equal(kwargs[k], v)


def test_bad_hierarchies(rng):
    a = HierarchyLevel(rng.standard_normal((2, 4)), np.zeros(2), name="a")
    b = HierarchyLevel(rng.standard_normal((2, 5)), np.zeros(2), name="b")
    with pytest.raises(InputError, match=r"at least one HierarchyLevel"):
        solve_hierarchical([], "clarabel")
    with pytest.raises(InputError, match=r"`levels\[1\]` must be a HierarchyLevel"):
        solve_hierarchical([a, (np.eye(4), np.zeros(4))], "clarabel")
    with pytest.raises(DimensionError, match=r"`b.J` must have 4 columns \(the joints\); got 5"):
        solve_hierarchical([a, b], "clarabel")
    with pytest.raises(NonConvexError, match=r"`W` must be symmetric positive definite"):
        solve_hierarchical([a], "clarabel", W=np.zeros((4, 4)))
    with pytest.raises(InputError, match=r"need the configuration `q`"):
        solve_hierarchical([a], "clarabel", limits=JointLimits(q_min=-np.ones(4), q_max=np.ones(4)))
    with pytest.raises(InputError, match=r"`limits.dq_min\[2\]` = 1 exceeds `limits.dq_max\[2\]` = 0"):
        JointLimits(dq_min=np.array([0, 0, 1.0, 0]), dq_max=np.zeros(4))
    J = a.J.copy()
    res = solve_hierarchical([a], "clarabel")
    np.testing.assert_array_equal(a.J, J)
    assert res.dq.shape == (4,)


# ------------------------------------------------------------------ the Panda bench case (benchmarks/bench_ik.py)
def kkt_certificate(Js, ys, lo, hi, W, h, dq, tol):
    """Largest scaled KKT residual of ``dq`` over the levels: level k's optimality over
    {lo <= x <= hi} ∩ {J_j x = J_j dq, j < k} (the optimal set above, by induction), then the final level.

    Independent of the solvers: stationarity grad f_k(dq) + sum_j J_j' nu_j + sum_i mu_i s_i e_i = 0 with
    mu >= 0 on the bounds active at dq, solved as non-negative least squares (scipy), nu split into two signs.
    """
    import scipy.optimize as so

    n = len(dq)
    act_hi = hi - dq <= 100 * tol.atol * np.maximum(1.0, np.abs(hi))
    act_lo = dq - lo <= 100 * tol.atol * np.maximum(1.0, np.abs(lo))
    eye = np.eye(n)
    B = np.hstack([eye[:, act_hi], -eye[:, act_lo]])  # columns s_i e_i of the active bounds
    worst = 0.0
    grads = [2 * J.T @ (J @ dq - y) for J, y in zip(Js, ys)] + [2 * W @ (dq - h)]
    for k, g in enumerate(grads):
        E = np.vstack(Js[:k]).T if k else np.zeros((n, 0))
        A = np.hstack([E, -E, B])
        _, res = so.nnls(A, -g)
        worst = max(worst, res / max(1.0, float(np.abs(g).max())))
    return worst


def panda_bench_loop(solver, steps, drive="multitask"):
    """The bench's three levels (flange position 3x7, orientation 3x7, posture 7x7 with J = I), its gains,
    period, targets and limits (half the velocity limits, the position limits), along a closed loop: driven,
    as in the bench, by its limited multitask QP (89) on DAQP (``drive="multitask"``, the configurations at
    which the hierarchy failed), or by the hierarchical answer itself (``drive="hierarchical"``)."""
    import qpcontrol as qc
    from tests.panda_bench_case import DT as dt
    from tests.panda_bench_case import PandaBenchCase

    case = PandaBenchCase()
    q0, lim = case.q0, case.limits
    Cs = [1e-4 * np.eye(3), 1e-3 * np.eye(3), np.eye(7)]
    q = q0.copy()
    multi = None
    for _ in range(steps):
        J, ys = case.tasks(q)
        Js = [J[:3], J[3:], np.eye(7)]
        levels = [HierarchyLevel(Jk, yk, name=nm) for Jk, yk, nm in zip(Js, ys, ("position", "orientation", "posture"))]
        res = solve_hierarchical(levels, solver, limits=lim, q=q)
        yield q, Js, ys, lim.box(7, q), res
        if drive == "hierarchical":
            q = q + dt * res.dq
            continue
        if multi is None:
            multi = qc.build_multitask_ik_qp(Js, ys, Cs, 1e-3 * np.eye(7), limits=lim, q=q)
        else:
            multi.update(J0=Js[0], J1=Js[1], ydot0=ys[0], ydot1=ys[1], ydot2=ys[2], q=q)
        q = q + dt * multi.solve("daqp", raise_on_failure=True)[multi.variables["dq"]]


def check_panda_loop(solver, drive):
    tol = get_solver(solver).tolerance
    pinned = active = 0
    for k, (q, Js, ys, (lo, hi), res) in enumerate(panda_bench_loop(solver, 50, drive)):
        dq = res.dq
        assert np.all(dq <= hi + 10 * tol.atol) and np.all(dq >= lo - 10 * tol.atol), k
        assert kkt_certificate(Js, ys, lo, hi, np.eye(7), np.zeros(7), dq, tol) <= 10 * tol.rtol, k
        active += int(np.sum(np.isclose(dq, hi, rtol=0, atol=1e-6) | np.isclose(dq, lo, rtol=0, atol=1e-6)))
        pinned += int(res.levels[1].freedom < 4 or res.levels[2].freedom < 1)
        if k % 10 == 0:
            values = cvxpy_check(Js, ys, lo, hi, np.eye(7), np.zeros(7), dq, tol)
            for lv, v in zip(res.levels, values):
                assert lv.objective == pytest.approx(v, rel=tol.rtol * 10, abs=tol.atol * 10), k
    return active, pinned


#: (solver, reason): known solver issues on the loop driven by the hierarchy, measured here (explicit data, RELIABILITY.md rule 5)
PANDA_KNOWN_ISSUES = {
    "highs": "step 43, level 1: HiGHS 1.16's QP answer has a dual residual of 2e-5 (scaled 4e-4) on the 7-variable "
             "box-constrained PSD QP; our certificate rejects it (the code before this fix failed there too)",
}
#: on the loop driven by the hierarchy: daqp, piqp, and the solvers with a known issue there (kept measured)
DRIVEN_SOLVERS = [pytest.param(s, marks=pytest.mark.xfail(reason=PANDA_KNOWN_ISSUES[s], raises=SolverFailed, strict=True))
                  if s in PANDA_KNOWN_ISSUES else s for s in ("daqp", "piqp", "proxqp", "highs") if s in WITH_LIMITS]


@pytest.mark.parametrize("solver", WITH_LIMITS)
def test_panda_bench_case_with_limits_every_level_optimal(solver):
    """The bench's case that failed (DAQP 'infeasible' at level 2, PIQP max_iter at level 3): limits active with
    positive multipliers pin directions of the lower levels' null spaces.  50 steps of the bench's loop, each
    certified level by level (KKT by NNLS) and inside the limits; every 10th step also against cvxpy."""
    active, pinned = check_panda_loop(solver, "multitask")
    assert active > 50 and pinned > 0  # the limits bind, and they fix directions of the lower levels


@pytest.mark.parametrize("solver", DRIVEN_SOLVERS)
def test_panda_closed_loop_driven_by_the_hierarchy(solver):
    active, _ = check_panda_loop(solver, "hierarchical")
    assert active > 50


def test_kkt_certificate_rejects_a_perturbed_answer(rng):
    """The checker above is falsifiable: the exact answer passes, a 1e-4 perturbation of it fails."""
    tol = get_solver("daqp").tolerance
    _, Js, ys, (lo, hi), res = next(iter(panda_bench_loop("daqp", 1)))
    assert kkt_certificate(Js, ys, lo, hi, np.eye(7), np.zeros(7), res.dq, tol) <= 10 * tol.rtol
    bad = np.clip(res.dq + 1e-4 * rng.standard_normal(7), lo, hi)
    assert kkt_certificate(Js, ys, lo, hi, np.eye(7), np.zeros(7), bad, tol) > 10 * tol.rtol


def test_repeated_calls_reuse_the_level_qps_and_match_a_fresh_solve(rng):
    """A second call with new data of the same shapes builds nothing (same cache entries) and gives what a
    fresh cache gives (no warm-start leak), on data where the limits bind (against cvxpy)."""
    from qpcontrol.laws.ik.hierarchical import LevelCache

    cache = LevelCache()
    Js, ys, q, limits, W, h = limited_case(rng)
    solve_hierarchical(levels_of(Js, ys), "daqp", limits=limits, q=q, W=W, h=h, cache=cache)
    built = len(cache)
    Js2 = [J + 0.01 * rng.standard_normal(J.shape) for J in Js]
    ys2 = [y + 0.01 * rng.standard_normal(y.shape) for y in ys]
    again = solve_hierarchical(levels_of(Js2, ys2), "daqp", limits=limits, q=q, W=W, h=h, cache=cache)
    fresh = solve_hierarchical(levels_of(Js2, ys2), "daqp", limits=limits, q=q, W=W, h=h, cache=LevelCache())
    tol = get_solver("daqp").tolerance
    assert len(cache) == built
    close(again.dq, fresh.dq, tol)
    lo, hi = limits.box(len(q), q)
    cvxpy_check(Js2, ys2, lo, hi, W, h, again.dq, tol)
    with pytest.raises(InputError, match=r"`cache` must be a LevelCache; got dict"):
        solve_hierarchical(levels_of(Js, ys), "daqp", cache={})


def test_a_joint_with_equal_limits_is_fixed_exactly(rng):
    Js, ys, q, _, W, h = limited_case(rng)
    n = len(q)
    lo, hi = -np.ones(n), np.ones(n)
    lo[2] = hi[2] = 0.25
    res = solve_hierarchical(levels_of(Js, ys), "daqp", limits=JointLimits(dq_min=lo, dq_max=hi), W=W, h=h)
    assert res.dq[2] == 0.25
    cvxpy_check(Js, ys, lo, hi, W, h, res.dq, get_solver("daqp").tolerance)


# ---- issue 18: a soft inequality level answers on every solver; unknown options are refused ---------------------

SOFT_TOP_SOLVERS = [s for s in ("clarabel", "piqp", "scs", "daqp", "osqp", "casadi:qpoases") if s in WITH_LIMITS]


@pytest.mark.parametrize("outside", [False, True])
@pytest.mark.parametrize("solver", SOFT_TOP_SOLVERS)
def test_soft_limit_level_on_top_answers_on_every_solver(solver, outside):
    """The Panda bench's limits as a soft level above the three tasks (issue 18: clarabel, piqp and scs reported
    SolverFailed, scaled dual ~5e-4: the level is met at the start point, and every term of its QP vanishes at the
    answer).  Checked level by level against cvxpy; ``outside``: a joint past its position limit, so that the box
    excludes 0 and the level must move."""
    from ...panda_bench_case import PandaBenchCase

    case = PandaBenchCase()
    q = case.q0.copy()
    if outside:
        q[3] = case.robot.q_max[3] + 0.002
    J, ys = case.tasks(q)
    lim = HierarchyLevel(limits=case.limits, name="limits")
    levels = [lim, HierarchyLevel(J=J[:3], target=ys[0]), HierarchyLevel(J=J[3:], target=ys[1]),
              HierarchyLevel(J=np.eye(7), target=ys[2])]
    res = solve_hierarchical(levels, solver, q=q, cascade=True)
    tol = get_solver(solver).tolerance
    G, g = lim.inequalities(7, q)
    inf = np.full(7, np.inf)
    cvxpy_check([None, J[:3], J[3:], np.eye(7)], [None, *ys], -inf, inf, np.eye(7), np.zeros(7), res.dq, tol,
                soft={0: (G, g)})
    assert res.levels[0].objective <= 10 * tol.atol  # the box can be met: zero slack


@pytest.mark.parametrize("limited", [False, True])
@pytest.mark.parametrize("solver", ["clarabel", "daqp", "osqp"])
def test_unknown_option_is_refused_naming_it(rng, solver, limited):
    """issue 18: solve_hierarchical(levels, "clarabel", not_an_option=3) ignored the option (level QPs without
    constraints never hand it to the backend); refused before anything is solved, on every route."""
    Js, ys, q, limits, W, h = limited_case(rng)
    kw = dict(limits=limits, q=q) if limited else {}
    with pytest.raises(InputError, match="not_an_option"):
        solve_hierarchical(levels_of(Js, ys), solver, not_an_option=3, **kw)
    ok = solve_hierarchical(levels_of(Js, ys), solver, **kw)  # and a valid call after it answers
    assert ok.dq.shape == (6,)

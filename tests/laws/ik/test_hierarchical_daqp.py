"""The strict-priority step on DAQP's hierarchical mode: DAQP 0.11's facts, the certificate, the fast route, the loop.

Ground truth: the brute-force lexicographic solve of ``lexref.py`` (enumeration of active sets and of violated
rows, equality-constrained least squares by SVD; no DAQP, no qpcontrol solver), small exact cases by hand, the
ε → 0 limit of (89) (``eps_limit``, stable's module) and the cascade of level QPs on the Panda loop.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

import qpcontrol as qc
from qpcontrol.exceptions import DimensionError, InputError, UsageError
from qpcontrol.laws.ik._hier_daqp import LevelData, certify, daqp_hierarchy
from qpcontrol.laws.ik.eps_limit import eps_limit
from qpcontrol.laws.ik.hierarchical import HierarchyLevel, solve_hierarchical
from qpcontrol.laws.ik.hierarchical_loop import hierarchical_loop
from qpcontrol.laws.ik.limits import JointLimits
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import HIGH

from ...panda_bench_case import DT, PandaBenchCase
from .lexref import lexicographic

TOL = HIGH  # the tier of daqp and of the cascade on it


def close(a, b, tol=TOL, scale=10):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b))) <= scale * (tol.atol + tol.rtol * max(1.0, float(np.max(np.abs(b)))))


# ---- DAQP 0.11's hierarchical mode: what it needs and what it solves (facts the route relies on) --------------

def test_daqp_hierarchy_needs_a_positive_definite_hessian():
    """H=None is an LP for DAQP (its proximal method), which refuses a hierarchy: exit flag -8 (unsupported)."""
    import daqp

    A = np.array([[1.0, 1.0], [1.0, -1.0]])
    bu, bl = np.array([1.0, 3.0]), np.array([-1.0, -3.0])
    sense, bp = np.zeros(2, dtype=np.intc), np.array([0, 1, 2], dtype=np.intc)
    assert daqp.solve(None, np.zeros(2), A, bu, bl, sense, break_points=bp)[2] == -8
    x, _, flag, _ = daqp.solve(np.eye(2), np.zeros(2), A, bu, bl, sense, break_points=bp)
    assert flag in (1, 2) and np.allclose(x, 0.0)


def test_daqp_break_points_start_each_level_rows_before_are_hard():
    """bp = [m0, e1, ..., ep]: rows before m0 hard, level i = rows e_{i-1} .. e_i - 1 (x1 + x2 = 1 above x = (3, 3):
    the issue's quick try; the lexicographic answer is (1/2, 1/2), to O(rho_soft))."""
    import daqp

    A = np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    b = np.array([1.0, 3.0, 3.0])
    x, _, flag, _ = daqp.solve(np.eye(2), np.zeros(2), A, b, b.copy(), np.zeros(3, dtype=np.intc),
                               break_points=np.array([0, 1, 3], dtype=np.intc), rho_soft=1e-10)
    assert flag in (1, 2) and np.allclose(x, 0.5, atol=1e-8)
    # the same rows with x1 + x2 = 1 as a hard row (before bp[0]): the same point, exactly feasible
    x, _, flag, _ = daqp.solve(np.eye(2), np.zeros(2), A, b, b.copy(), np.zeros(3, dtype=np.intc),
                               break_points=np.array([1, 3], dtype=np.intc), rho_soft=1e-10)
    assert flag in (1, 2) and abs(x.sum() - 1.0) <= 1e-12


def test_daqp_hierarchy_weighs_rows_by_their_normalised_distance():
    """Two conflicting rows 2 x1 = 2 and x1 = 0 in one level: least squares gives x1 = 4/5 (exact, by hand:
    d/dx [(2x - 2)^2 + x^2] = 0), DAQP's row-normalised slacks give 1/2; rotated to equal norms, 4/5."""
    import daqp

    A = np.array([[2.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    b = np.array([2.0, 0.0, 1.0])
    x, _, _, _ = daqp.solve(np.eye(2), np.zeros(2), A, b, b.copy(), np.zeros(3, dtype=np.intc),
                            break_points=np.array([0, 2, 3], dtype=np.intc), rho_soft=1e-10)
    assert abs(x[0] - 0.5) <= 1e-8
    lev = LevelData(A[:2], b[:2], np.zeros((0, 2)), np.zeros(0), "L")
    xr, _, _ = daqp_hierarchy([lev], np.full(2, -np.inf), np.full(2, np.inf), np.eye(2), np.eye(2), np.zeros(2), {})
    assert abs(xr[0] - float(Fraction(4, 5))) <= 1e-8


# ---- the brute-force reference itself --------------------------------------------------------------------------

def test_bruteforce_reference_on_cases_solved_by_hand():
    # level 1: x1 + x2 = 1 (attained), level 2: x = (3, 3) (LS on the line): (1/2, 1/2)
    x, vals = lexicographic([(np.array([[1.0, 1.0]]), np.array([1.0]), None, None),
                             (np.eye(2), np.array([3.0, 3.0]), None, None)], 2)
    assert np.allclose(x, 0.5) and abs(vals[1] - 12.5) <= 1e-12
    # a box above: x <= 0.2 componentwise, level 1 x1 + x2 = 1 unattainable: best is (0.2, 0.2), value 0.36
    x, vals = lexicographic([(np.array([[1.0, 1.0]]), np.array([1.0]), None, None)], 2, lo=[-1, -1], hi=[0.2, 0.2])
    assert np.allclose(x, 0.2) and abs(vals[0] - 0.36) <= 1e-12
    # a soft row x1 <= -1 above x1 = 1: the row is met (x1 = -1), the task keeps the error 2
    x, vals = lexicographic([(None, None, np.array([[1.0, 0.0]]), np.array([-1.0])),
                             (np.array([[1.0, 0.0]]), np.array([1.0]), None, None)], 2)
    assert abs(x[0] + 1.0) <= 1e-12 and abs(vals[1] - 4.0) <= 1e-12


# ---- random hierarchies: the fast route (or its fallback) against the brute force ------------------------------

def random_cases(seed, count, inequalities=True):
    """Two- and three-level hierarchies on n = 3, 4: equality tasks (some with dependent or conflicting rows,
    some over-determined), soft inequality levels, mixed levels; a hard box on most of them."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n, m = int(rng.integers(3, 5)), int(rng.integers(2, 4))
        levels = []
        for _ in range(m):
            kind = int(rng.integers(0, 3)) if inequalities else 0  # 0 task, 1 inequalities, 2 both
            d = 0 if kind == 1 else int(rng.integers(1, n + 2))
            s = 0 if kind == 0 else int(rng.integers(1, 3))
            A = rng.standard_normal((d, n)) * rng.uniform(0.3, 3.0, size=(d, 1))
            b = rng.standard_normal(d)
            if d > 1 and rng.random() < 0.3:  # a dependent row with a conflicting target
                A[-1], b[-1] = 2.0 * A[0], 2.0 * b[0] + rng.random()
            levels.append((A, b, rng.standard_normal((s, n)), rng.standard_normal(s) - 0.5))
        boxed = rng.random() < 0.7
        lo, hi = (np.full(n, -0.3), np.full(n, 0.4)) if boxed else (None, None)
        yield n, levels, lo, hi, 0.1 * rng.standard_normal(n)


def as_levels(levels):
    return [HierarchyLevel(J=A if A.shape[0] else None, target=b if A.shape[0] else None,
                           G=G if G.shape[0] else None, g=g if G.shape[0] else None) for A, b, G, g in levels]


#: (seed, case) -> why the cascade of level QPs on daqp fails there (measured; the fast route answers both):
#: explicit data, checked strictly (RELIABILITY.md rule 5)
CASCADE_KNOWN_FAILURES = {
    (1, 34): "level 2's QP: the projected hard rows are ~1e-10 in norm with sides ~1e-16, so the certificate's "
             "primal scale is ~5e-11 and a 5e-11 residual reads as 1.0 (scaled): 'inaccurate'",
    (3, 7): "the final level's QP: the same degenerate primal scale (absolute residual 1.5e-16, scaled 0.4)",
}


@pytest.mark.parametrize("seed,inequalities", [(1, True), (2, False), (3, True)])
def test_random_hierarchies_equal_the_bruteforce_solve(seed, inequalities):
    fast = 0
    cases = list(random_cases(seed, 40, inequalities))
    for i, (n, levels, lo, hi, h) in enumerate(cases):
        x_ref, _ = lexicographic(levels, n, lo, hi, None, h)
        limits = None if lo is None else JointLimits(dq_min=lo, dq_max=hi)
        res = solve_hierarchical(as_levels(levels), "daqp", limits=limits, h=h)
        assert close(res.dq, x_ref), (res.path, np.max(np.abs(res.dq - x_ref)))
        assert res.path == "hierarchical:daqp" or res.path.startswith("hierarchical:cascade(fallback: ")
        fast += res.path == "hierarchical:daqp"
        if (seed, i) in CASCADE_KNOWN_FAILURES:
            assert res.path == "hierarchical:daqp"
            with pytest.raises(qc.SolverFailed):
                solve_hierarchical(as_levels(levels), "daqp", limits=limits, h=h, cascade=True)
            continue
        casc = solve_hierarchical(as_levels(levels), "daqp", limits=limits, h=h, cascade=True)
        assert casc.path == "hierarchical:cascade" and close(casc.dq, x_ref)
    # equality tasks only: DAQP answers every one (rotated rows); with inequalities at least half
    assert fast == len(cases) if not inequalities else fast >= len(cases) // 2


def test_violated_inequalities_of_unequal_norms_fall_back_and_say_why():
    """One soft level of two rows that cannot both hold, norms 1 and 3: DAQP weighs them by 1 and 1/9, the
    definition by 1 and 1 (least squares of the violations): the certificate refuses, the cascade answers."""
    G, g = np.array([[1.0, 0.0], [-3.0, 0.0]]), np.array([-1.0, -3.0])  # x1 <= -1 and x1 >= 1
    levels = [(np.zeros((0, 2)), np.zeros(0), G, g), (np.eye(2), np.array([0.5, 0.5]), np.zeros((0, 2)), np.zeros(0))]
    x_ref, _ = lexicographic(levels, 2)
    # by hand: min (x + 1)^2 + (3 - 3x)^2 -> x1 = 4/5 (the second row's violation is 3 - 3x)
    assert abs(x_ref[0] - float(Fraction(4, 5))) <= 1e-12
    res = solve_hierarchical(as_levels(levels), "daqp")
    assert res.path.startswith("hierarchical:cascade(fallback: level") and close(res.dq, x_ref)


@pytest.mark.parametrize("case", ["conflicting", "dependent", "overdetermined"])
def test_stacks_with_active_limits_take_the_fast_route(case, rng):
    """Equality tasks only, a hard box that binds: DAQP's answer is certified and equals the brute force."""
    n = 4
    J1 = rng.standard_normal((2, n))
    if case == "conflicting":  # level 2 asks level 1's rows for other values
        levels = [(J1, np.array([1.0, -1.0])), (J1[:1], np.array([-2.0])), (np.eye(n), np.zeros(n))]
    elif case == "dependent":  # a level whose rows are dependent, scaled differently, inconsistent targets
        J2 = np.vstack([rng.standard_normal((1, n)), np.zeros((1, n))])
        J2[1] = 3.0 * J2[0]
        levels = [(J1, np.array([0.8, 0.2])), (J2, np.array([1.0, -1.0])), (np.eye(n), np.ones(n))]
    else:  # more rows than joints at the second level
        levels = [(J1[:1], np.array([1.5])), (rng.standard_normal((6, n)), rng.standard_normal(6))]
    levels = [(A, b, np.zeros((0, n)), np.zeros(0)) for A, b in levels]
    lo, hi = np.full(n, -0.25), np.full(n, 0.3)
    x_ref, _ = lexicographic(levels, n, lo, hi)
    assert np.sum(np.isclose(x_ref, lo) | np.isclose(x_ref, hi)) >= 1  # the box binds
    res = solve_hierarchical(as_levels(levels), "daqp", limits=JointLimits(dq_min=lo, dq_max=hi))
    assert res.path == "hierarchical:daqp" and close(res.dq, x_ref)


@pytest.mark.parametrize("m", [2, 3])
def test_without_limits_equals_the_eps_limit_of_89(rng, m):
    """No limit active: the strict-priority answer is the ε → 0 limit of the weighted law (89) (eps_limit's
    prioritised limit, and its last point close to it); conflicting, rank-deficient stacks."""
    n = 5
    Js = [rng.standard_normal((3, n)) for _ in range(m)]
    Js[-1][2] = Js[-1][0] + Js[0][1]  # dependent on the level above
    ys = [rng.standard_normal(3) for _ in range(m)]
    W, h = random_spd(rng, n), rng.standard_normal(n)
    lim = eps_limit(Js, ys, W, h)
    res = solve_hierarchical([HierarchyLevel(J=J, target=y) for J, y in zip(Js, ys)], "daqp", W=W, h=h)
    assert res.path == "hierarchical:daqp"
    assert close(res.dq, lim.limit)
    assert np.linalg.norm(lim.solutions[-1] - res.dq) <= 1e-3 * max(1.0, np.linalg.norm(res.dq))


def test_the_certificate_is_falsifiable(rng):
    """The certified answer passes; moved by 1e-5 along a direction that keeps the hard box, it fails."""
    n, levels, lo, hi, h = next(random_cases(7, 1, inequalities=False))
    data = [LevelData(A, b, G, g, f"L{k}") for k, (A, b, G, g) in enumerate(levels)]
    lo = np.full(n, -np.inf) if lo is None else lo
    hi = np.full(n, np.inf) if hi is None else hi
    x, _, _ = daqp_hierarchy(data, lo, hi, np.eye(n), np.eye(n), h, {"primal_tol": 1e-10})
    assert certify(x, data, lo, hi, np.eye(n), h, TOL.atol, 1e-10).ok
    for _ in range(5):
        y = np.clip(x + 1e-5 * rng.standard_normal(n), lo, hi)
        assert not certify(y, data, lo, hi, np.eye(n), h, TOL.atol, 1e-10).ok


def test_other_solvers_say_cascade(rng):
    J = rng.standard_normal((2, 4))
    res = solve_hierarchical([HierarchyLevel(J=J, target=np.ones(2))], "piqp")
    assert res.path == "hierarchical:cascade"


# ---- the loop object ---------------------------------------------------------------------------------------------

def panda_levels(case, q):
    J, ys = case.tasks(q)
    return J, ys, [HierarchyLevel(J=J[:3], target=ys[0], name="position"),
                   HierarchyLevel(J=J[3:], target=ys[1], name="orientation"),
                   HierarchyLevel(J=np.eye(7), target=ys[2], name="posture")]


@pytest.mark.parametrize("limited", [False, True])
def test_panda_closed_loop_step_equals_the_cascade(limited):
    """300 steps of the bench's closed loop driven by loop.step: every step equals the cascade (on the same data),
    inside the limits; almost every step takes the fast route, and the loop counts the others."""
    case = PandaBenchCase()
    q = case.q0.copy()
    _, _, levels = panda_levels(case, q)
    lim = case.limits if limited else None
    loop = hierarchical_loop(levels, "daqp", limits=lim, q=q if limited else None)
    fast = active = 0
    for _ in range(300):
        J, ys, levels = panda_levels(case, q)
        values = dict(J0=J[:3], J1=J[3:], target0=ys[0], target1=ys[1], target2=ys[2])
        if limited:
            values["q"] = q
        res = loop.step(**values)
        ref = solve_hierarchical(levels, "daqp", limits=lim, q=q if limited else None, cascade=True)
        assert close(res.dq, ref.dq), np.max(np.abs(res.dq - ref.dq))
        for a, b in zip(res.levels, ref.levels):
            assert a.objective == pytest.approx(b.objective, rel=10 * TOL.rtol, abs=10 * TOL.atol)
        fast += res.path == "hierarchical:daqp"
        if limited:
            lo, hi = case.limits.box(7, q)
            assert np.all(res.dq <= hi) and np.all(res.dq >= lo)
            active += int(np.sum(np.isclose(res.dq, lo, rtol=0, atol=1e-9) | np.isclose(res.dq, hi, rtol=0, atol=1e-9)))
        q = q + DT * res.dq
    info = loop.info
    assert info["steps"] == 300 and sum(info["fallbacks"].values()) == 300 - fast
    assert fast >= 280
    if limited:
        assert active > 100  # the limits bind on many steps


def test_loop_rejects_bad_values_and_changes_nothing():
    case = PandaBenchCase()
    q = case.q0.copy()
    J, ys, levels = panda_levels(case, q)
    loop = hierarchical_loop(levels, "daqp", limits=case.limits, q=q)
    first = loop.step()
    with pytest.raises(InputError, match="unknown value 'J7'"):
        loop.step(J7=J[:3])
    with pytest.raises(DimensionError, match=r"`J0` must have shape \(3, 7\)"):
        loop.step(J0=J[:2])
    bad = ys[0].copy()
    bad[1] = np.nan
    with pytest.raises(InputError, match="`target0` must be finite"):
        loop.step(J1=2 * J[3:], target0=bad)  # the valid J1 beside it is not installed either
    with pytest.raises(DimensionError, match=r"`J0` must have shape \(3, 7\)"):
        loop.step(J1=2 * J[3:], J0=J[:2])  # J1 first, then the bad J0: J1 is not installed
    with pytest.raises(InputError, match="`q` must be finite"):
        loop.step(target1=2 * ys[1], q=np.full(7, np.inf))
    with pytest.raises(InputError, match="`h` must be finite"):
        loop.step(h=np.full(7, -np.inf))
    again = loop.step()
    assert np.array_equal(again.dq, first.dq)
    loop.close()
    with pytest.raises(UsageError, match="closed"):
        loop.step()
    assert loop.info["closed"] and loop.info["compiled"] is False


@pytest.mark.parametrize("rcond", [1e-3, None])
def test_a_task_near_the_rank_threshold_gets_the_general_routes_rank_and_answer(rcond):
    """Rows [eps, 0, 0], [1, 1, 0], eps = 1.2 rcond sqrt(2): the unpivoted pivots (eps, ~1) are above the threshold,
    the pivoted ones (sqrt 2, eps / sqrt 2) not; the loop took rank 2 and answered (0, 1, 0) where the general route
    and the cascade (a reference independent of both certificates) take rank 1 and (0.5, 0.5, 0) (the reviewer's)."""
    from qpcontrol.laws.ik.hierarchical import rank_rtol

    r = rank_rtol(rcond)
    eps = 1.2 * r * np.sqrt(2.0)
    lv = [HierarchyLevel(J=np.array([[eps, 0.0, 0.0], [1.0, 1.0, 0.0]]), target=np.array([0.0, 1.0]))]
    kw = {} if rcond is None else {"rcond": rcond}
    loop = hierarchical_loop(lv, "daqp", **kw)
    fast = loop.step()
    general = solve_hierarchical(lv, "daqp", **kw)
    cascade = solve_hierarchical(lv, "clarabel", cascade=True, **kw)
    assert fast.ranks == general.ranks == cascade.ranks == (1,)
    assert np.allclose(fast.dq, cascade.dq, atol=1e-5) and np.array_equal(fast.dq, general.dq)


@pytest.mark.parametrize("limits", [None, "velocity"], ids=["no_limits", "velocity_only"])
def test_a_non_finite_q_the_preparation_does_not_read_is_refused(limits):
    """Without position limits ``q`` enters no DAQP array: its NaN used to be stored and the step answered."""
    n = 3
    lim = None if limits is None else JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n))
    loop = hierarchical_loop([HierarchyLevel(J=np.eye(2, n), target=np.ones(2))], "daqp", q=np.zeros(n), limits=lim)
    first = loop.step()
    with pytest.raises(InputError, match="`q` must be finite"):
        loop.step(q=np.full(n, np.nan))
    again = loop.step()
    assert np.array_equal(again.dq, first.dq) and np.array_equal(loop._values["q"], np.zeros(n))


@pytest.mark.parametrize("value", ["abc", [1j, 0, 0], [[1, 2], [3]]], ids=["string", "complex", "ragged"])
def test_a_value_that_is_no_real_array_is_refused_by_name(value):
    loop = hierarchical_loop([HierarchyLevel(J=np.eye(3), target=np.ones(3))], "daqp")
    first = loop.step()
    with pytest.raises(InputError, match="`target0` must be"):
        loop.step(target0=value)
    assert np.array_equal(loop.step().dq, first.dq)


@pytest.mark.parametrize("limited", [False, True])
def test_the_loops_fast_solution_equals_the_general_routes(limited):
    """The loop's two-call step (_hier_fast) against the general route of the same DAQP hierarchy
    (``solve_hierarchical(..., "daqp")`` per call, its outcomes built by numpy) on a Panda closed loop: the same
    point, every outcome's fields (names, statuses, freedoms, solver, iterations, objectives, errors), ranks and
    path; the point read-only, as on that route."""
    case = PandaBenchCase()
    q = case.q0.copy()
    lim = case.limits if limited else None
    _, _, levels = panda_levels(case, q)
    loop = hierarchical_loop(levels, "daqp", limits=lim, q=q if limited else None)
    assert loop.info["fast_step"]  # the common structure takes the fast step
    for _ in range(60):
        J, ys, levels = panda_levels(case, q)
        vals = dict(J0=J[:3], J1=J[3:], target0=ys[0], target1=ys[1], target2=ys[2])
        if limited:
            vals["q"] = q
        got = loop.step(**vals)
        ref = solve_hierarchical(levels, "daqp", limits=lim, q=q if limited else None)
        assert got.path == ref.path == "hierarchical:daqp" and got.ranks == ref.ranks
        assert close(got.dq, ref.dq) and not got.dq.flags.writeable
        for a, b in zip((*got.levels, got.final), (*ref.levels, ref.final)):
            assert (a.name, a.status, a.freedom, a.solver, a.iterations) == (b.name, b.status, b.freedom, b.solver,
                                                                            b.iterations)
            assert abs(a.objective - b.objective) <= 1e-6 * max(1.0, abs(b.objective))
            assert (a.error is None) == (b.error is None) and (a.slack is None) == (b.slack is None)
            if a.error is not None:
                assert close(a.error, b.error)
        q = q + DT * got.dq


def test_a_fixed_joint_goes_to_the_general_route_and_equals_the_cascade():
    """A joint whose velocity box is a point (dq_min = dq_max: no interior) is not the fast step's structure: the
    step goes to the general route (DAQP with that joint as an equality, certified), counted in ``info``, and
    equals the cascade (ground truth); the steps before and after it take the fast step."""
    case = PandaBenchCase()
    q = case.q0.copy()
    J, ys, levels = panda_levels(case, q)
    lo, hi = np.full(7, -0.5), np.full(7, 0.5)
    lo[3] = hi[3] = 0.1
    lim = JointLimits(dq_min=lo, dq_max=hi)
    loop = hierarchical_loop(levels, "daqp", limits=lim)
    got = loop.step()
    ref = solve_hierarchical(levels, "daqp", limits=lim, cascade=True)
    assert got.path == "hierarchical:daqp" and close(got.dq, ref.dq) and got.dq[3] == 0.1
    assert loop.info["fast_step"] and loop.info["general_steps"] == 1
    free = hierarchical_loop(levels, "daqp", limits=JointLimits(dq_min=np.full(7, -0.5), dq_max=np.full(7, 0.5)))
    free.step()
    assert free.info["general_steps"] == 0


def test_loop_on_another_solver_is_the_cascade():
    case = PandaBenchCase()
    q = case.q0.copy()
    _, _, levels = panda_levels(case, q)
    with hierarchical_loop(levels, "piqp", limits=case.limits, q=q) as loop:
        res = loop.step()
        assert res.path == "hierarchical:cascade" and loop.info["engine"] == "cascade:piqp"
        ref = solve_hierarchical(levels, "daqp", limits=case.limits, q=q, cascade=True)
        assert close(res.dq, ref.dq)


@pytest.mark.parametrize("boxed", [False, True])
def test_sx_certificate_agrees_with_the_numpy_one(rng, boxed):
    """The loop's certificate as one CasADi call (null-space chain, joints at a limit, their multipliers from a
    fixed-size NNLS, each level's residual recomputed) certifies only what the numpy certificate certifies, with
    the same freedom and ranks, on DAQP's answers and on perturbed ones, with and without joints at their limits;
    it declines (the numpy certificate decides) where a task loses rank."""
    from qpcontrol.laws.ik._hier_cert_sx import SxCertificate
    from qpcontrol.laws.ik._hier_daqp import _sx_verdict

    n, sizes = 6, (2, 3, 4)
    W = random_spd(rng, n)
    sx = SxCertificate(n, sizes, W, TOL.atol, 1e-10)
    lo, hi = (np.full(n, -0.4), np.full(n, 0.5)) if boxed else (np.full(n, -np.inf), np.full(n, np.inf))
    certified, verdicts, active = 0, [], 0
    for trial in range(40):
        data = [LevelData(rng.standard_normal((d, n)), rng.standard_normal(d), np.zeros((0, n)), np.zeros(0), f"L{k}")
                for k, d in enumerate(sizes)]
        h = rng.standard_normal(n)
        x, _, _ = daqp_hierarchy(data, lo, hi, W, np.linalg.inv(W), h, {"primal_tol": 1e-10})
        if trial % 2:
            x = np.clip(x + 1e-5 * rng.standard_normal(n), lo, hi)
        ref = certify(x, data, lo, hi, W, h, TOL.atol, 1e-10)
        got = _sx_verdict(sx, x, data, lo, hi, h)
        active += int(np.sum((x >= hi - 1e-9) | (x <= lo + 1e-9)))
        if got is not None:
            certified += 1
            assert got.ok and ref.ok, trial  # never certifies what the exact certificate refuses
            assert got.ranks == ref.ranks and got.freedom == ref.freedom and got.final_freedom == ref.final_freedom
        verdicts.append(ref.ok)
    assert any(verdicts) and not all(verdicts) and certified == sum(verdicts)
    assert active > 20 if boxed else active == 0
    # a level whose rows repeat the level above: its first pivot is ~0, no verdict
    data[1] = LevelData(np.vstack([data[0].A[:1], data[0].A[:1], data[0].A[1:2]]), np.zeros(3), np.zeros((0, n)),
                        np.zeros(0), "dependent")
    assert not sx.run(np.zeros(n), [d.A for d in data], [d.b for d in data], h, lo, hi)


def test_the_fast_verdict_refuses_wrong_points(rng):
    """Ground truth: the exact numpy certificate and the brute-force lexicographic solve.  On hierarchies with
    joints at their limits, the fast verdict (one CasADi call) certifies DAQP's answer, and refuses (1) the answer
    perturbed along the free directions, (2) the same point where a joint at its upper limit (positive multiplier)
    is put at its lower limit instead, so that its multiplier would need the wrong sign, (3) a point moved off a
    limit the optimum is on."""
    from qpcontrol.laws.ik._hier_cert_sx import SxCertificate
    from qpcontrol.laws.ik._hier_daqp import _sx_verdict

    n, sizes = 4, (1, 2, 4)  # free directions 4 (Z = I), 3 (the NNLS), 1 (one row)
    W = np.eye(n)
    sx = SxCertificate(n, sizes, W, TOL.atol, 1e-10)
    seen = {"perturbed": 0, "sign": 0, "off": 0}
    for trial in range(40):
        data = [LevelData(rng.standard_normal((d, n)), 3.0 * rng.standard_normal(d), np.zeros((0, n)), np.zeros(0),
                          f"L{k}") for k, d in enumerate(sizes)]
        lo, hi = np.full(n, -0.3), np.full(n, 0.3)
        h = rng.standard_normal(n)
        x, _, _ = daqp_hierarchy(data, lo, hi, W, W, h, {"primal_tol": 1e-10})
        if not certify(x, data, lo, hi, W, h, TOL.atol, 1e-10).ok:
            continue
        assert _sx_verdict(sx, x, data, lo, hi, h) is not None
        want, _ = lexicographic([(d.A, d.b, None, None) for d in data], n, lo, hi, W, h)
        assert close(x, want), trial
        y = np.clip(x + 1e-4 * rng.standard_normal(n), lo, hi)
        assert _sx_verdict(sx, y, data, lo, hi, h) is None
        assert not certify(y, data, lo, hi, W, h, TOL.atol, 1e-10).ok
        seen["perturbed"] += 1
        up = np.flatnonzero(x >= hi - 1e-12)
        if up.size:  # the joint at its upper limit becomes a joint at its lower limit: same point, other side
            i = up[0]
            lo2, hi2 = lo.copy(), hi.copy()
            lo2[i], hi2[i] = x[i], x[i] + 1.0
            if not certify(x, data, lo2, hi2, W, h, TOL.atol, 1e-10).ok:
                assert _sx_verdict(sx, x, data, lo2, hi2, h) is None
                seen["sign"] += 1
            z = x.copy()
            z[i] -= 1e-3  # off the limit the optimum is on
            assert _sx_verdict(sx, z, data, lo, hi, h) is None
            assert not certify(z, data, lo, hi, W, h, TOL.atol, 1e-10).ok
            seen["off"] += 1
    assert min(seen.values()) >= 5, seen


# ---- a Panda step that DAQP answers wrongly at rho_soft 1e-8 (issue 19, hier) ------------------------------------

#: one closed-loop step of bench_hierarchical.py with limits (full-precision data of the step): position, orientation
#: and posture levels (whitened tasks), the hard box of the step, h = 0
PANDA_REFUSED = (
    [[-0.20414524559311675, 0.08756024554698155, -0.20770277524615738, 0.14860958597866591, -0.08412064178858832,
      0.03896869055596859, 0.0],
     [0.21123803964847646, 0.06577079094025268, 0.21608180815277828, 0.1495747956573456, 0.0814878750257805,
      0.03329655565913679, 0.0],
     [0.0, -0.29150438013137236, -0.0021673381665339927, 0.23004384866866887, -0.0043882677048500286,
      -0.12870812149041394, 0.0]],
    [-0.08694946111070578, -0.08290491186233595, -0.044572965509585005],
    [[0.0, -0.6005878018579155, -0.04766103737438921, 0.7031342368397545, 0.5775991766449686, 0.7177536205502266,
      -0.6706203433308897],
     [0.0, 0.7995588110073437, -0.03580054059424212, -0.7110113148745997, 0.5645057905623296, -0.6952897182797384,
      -0.6758170409250128],
     [1.0, 6.123233995736766e-17, 0.9982217923936328, 0.00807187116279797, -0.5896714369550665, 0.037442593947577506,
      0.30584257765412315]],
    [9.284308181667356, -14.063595608924171, 0.5865744312190935],
    [-1.288472127482752, -1.4515072707964698, -0.2716610736749266, -0.19125194942567791, 0.07276483603575105,
     2.501361297962442, -1.6981520295287957],
    [1.0875] * 4 + [1.305] * 3,
)


def test_a_panda_step_refused_at_rho_soft_1e8_is_answered_by_the_retry():
    """DAQP at rho_soft 1e-8 ends 1.4e-7 inside joint 6's upper bound, where the optimum is on it (rotated rows; as
    given, joint 5 at its lower bound, which the optimum leaves by 0.47): the certificate refuses both at the
    orientation level; the retry at RHO_RETRY is on the bound, certified, and equals the brute force (before the
    retry such steps, 38 of 10 000 on the bench, went to the cascade)."""
    from qpcontrol.laws.ik._hier_daqp import RHO_RETRY, RHO_SOFT

    J0, y0, J1, y1, y2, box = (np.array(v, dtype=float) for v in PANDA_REFUSED)
    n, hi = 7, box
    lo = -hi
    levels = [(J0, y0, np.zeros((0, n)), np.zeros(0)), (J1, y1, np.zeros((0, n)), np.zeros(0)),
              (np.eye(n), y2, np.zeros((0, n)), np.zeros(0))]
    x_ref, _ = lexicographic(levels, n, lo, hi)
    data = [LevelData(A, b, G, g, name) for (A, b, G, g), name in zip(levels, ("position", "orientation", "posture"))]
    settings = {"primal_tol": 1e-10, "dual_tol": 1e-12, "eta_prox": 1e-12}  # daqp's defaults in the hierarchy
    x8, _, _ = daqp_hierarchy(data, lo, hi, np.eye(n), np.eye(n), np.zeros(n), {**settings, "rho_soft": RHO_SOFT})
    cert = certify(x8, data, lo, hi, np.eye(n), np.zeros(n), TOL.atol, 1e-10)
    assert not cert.ok and "orientation" in cert.reason
    assert hi[5] - x8[5] > TOL.atol * hi[5] and abs(x_ref[5] - hi[5]) <= 1e-12
    x6, _, _ = daqp_hierarchy(data, lo, hi, np.eye(n), np.eye(n), np.zeros(n), {**settings, "rho_soft": RHO_RETRY})
    assert certify(x6, data, lo, hi, np.eye(n), np.zeros(n), TOL.atol, 1e-10).ok and close(x6, x_ref)
    tasks = [HierarchyLevel(J=J0, target=y0), HierarchyLevel(J=J1, target=y1), HierarchyLevel(J=np.eye(n), target=y2)]
    res = solve_hierarchical(tasks, "daqp", limits=JointLimits(dq_min=lo, dq_max=hi))
    assert res.path == "hierarchical:daqp" and close(res.dq, x_ref)
    # a caller's own rho_soft is kept: no retry at another value, the rotation toggled, then the cascade
    own = solve_hierarchical(tasks, "daqp", limits=JointLimits(dq_min=lo, dq_max=hi), rho_soft=RHO_SOFT)
    assert close(own.dq, x_ref)


@pytest.mark.parametrize("f, n", [(1, 7), (2, 7), (4, 7), (6, 7), (7, 7), (5, 10)])
def test_the_sx_nnls_candidate_against_scipy_nnls(rng, f, n):
    """The fast verdict's NNLS candidate (one CasADi function: Z = I in closed form, one free direction by one
    sweep, the supports enumerated up to 128 of them, else coordinate descent and its support's least squares)
    against scipy's Lawson-Hanson NNLS on min ||g + C mu||, C = Z' diag(s): always mu >= 0 and zero on the free
    joints; where the supports are enumerated (or closed form) the residual equals scipy's; else never below it."""
    import casadi as ca
    from scipy.optimize import nnls

    from qpcontrol.laws.ik._hier_nnls_sx import SUPPORTS, nnls_candidate

    g_s, s_s = ca.SX.sym("g", f), ca.SX.sym("s", n)
    identity = f == n
    Zs = ca.SX.sym("Z", n, f) if not identity else ca.SX.eye(n)
    C = Zs.T @ ca.diag(s_s)
    fn = ca.Function("cand", [g_s, s_s, Zs] if not identity else [g_s, s_s], [nnls_candidate(g_s, C, identity)])
    from math import comb

    exact = identity or f == 1 or sum(comb(n, k) for k in range(1, f + 1)) <= SUPPORTS
    for _ in range(60):
        Z = np.eye(n) if identity else np.linalg.qr(rng.standard_normal((n, f)))[0]
        s = rng.choice([-1.0, 0.0, 1.0], n)
        Cn = Z.T * s
        g = rng.standard_normal(f)
        if rng.random() < 0.5:  # a gradient in the cone of the active normals: a zero residual
            g = -Cn @ (np.abs(rng.standard_normal(n)) * (rng.random(n) < 0.5))
        mu = np.asarray(fn(g, s) if identity else fn(g, s, Z)).ravel()
        res, res_ref = np.linalg.norm(g + Cn @ mu), nnls(Cn, -g)[1]
        assert mu.min() >= 0.0 and np.all(mu[s == 0] == 0.0)
        assert res >= res_ref - 1e-12 * max(1.0, np.linalg.norm(g))
        if exact:
            assert res <= res_ref + 1e-9 * max(1.0, np.linalg.norm(g)), (res, res_ref)


def test_rank_without_q_equals_the_svd_rank(rng):
    """The freedom report's rank (pivoted QR, no Q formed) against numpy's SVD rank on products of known rank."""
    from qpcontrol.laws.ik._hier_nnls import _rank

    for _ in range(200):
        f, q = (int(v) for v in rng.integers(1, 8, size=2))
        r = int(rng.integers(0, min(f, q) + 1))
        B = rng.standard_normal((f, r)) @ rng.standard_normal((r, q))
        assert _rank(B, max(1.0, float(np.linalg.norm(B))), 1e-10) == np.linalg.matrix_rank(B) == r

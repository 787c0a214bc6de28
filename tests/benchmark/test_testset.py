"""The full control-QP test set: its size and family coverage from the cheap plan, and, on a deterministic sample
of built members, provenance and references checked against an independent KKT test (written here, on the
program's two-sided rows, sharing no code with the certified active set) or, for infeasible and unbounded members,
against linear programs of scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear

from qpcontrol.benchmark.families_ik import EPS_SWEEP, ROBOTS
from qpcontrol.benchmark.families_lq import LIMIT_SETS
from qpcontrol.benchmark.testset import plan
from qpcontrol.problem_files.active_set import certified_solve
from qpcontrol.tolerances import HIGH

IK_LAWS = ("motion_rate", "regularized_ik", "multitask_ik")


@pytest.fixture(scope="module")
def full():
    return plan("full")


def _rows(prog):
    """Every row and bound as ``lo <= a'x <= hi``."""
    C = prog.C.toarray()
    return np.vstack([C, np.eye(prog.n)]), np.concatenate([prog.l, prog.lb]), np.concatenate([prog.u, prog.ub])


def kkt_residual(prog, x):
    """The scaled KKT residual of ``x``: primal violation (scaled by the rows and sides only: a large cost does not
    make a point feasible), stationarity with sign-constrained multipliers of the active sides (bounded least
    squares) and complementarity (scaled by the data and by max(1, |x|))."""
    P, q = prog.P.toarray(), np.asarray(prog.q, float)
    A, lo, hi = _rows(prog)
    ax = A @ x
    finite = np.concatenate([lo[np.isfinite(lo)], hi[np.isfinite(hi)]])
    scale = max(1.0, np.abs(P).max(initial=0.0), np.abs(q).max(initial=0.0), np.abs(finite).max(initial=0.0))
    xs = max(1.0, np.abs(x).max(initial=0.0))
    with np.errstate(invalid="ignore"):
        primal = max(0.0, np.nanmax(lo - ax, initial=0.0), np.nanmax(ax - hi, initial=0.0))
    near = HIGH.rtol * scale * xs
    upper = np.isfinite(hi) & (hi - ax <= near)  # multiplier >= 0 (pushes a'x down)
    lower = np.isfinite(lo) & (ax - lo <= near)  # multiplier <= 0
    act = np.flatnonzero(upper | lower)
    g = P @ x + q
    if act.size:
        lb = np.where(lower[act], -np.inf, 0.0)
        ub = np.where(upper[act], np.inf, 0.0)
        if np.isinf(lb).all() and np.isinf(ub).all():  # equality rows only: free multipliers
            y = np.linalg.lstsq(A[act].T, -g, rcond=None)[0]
        else:
            y = lsq_linear(A[act].T, -g, bounds=(lb, ub), method="bvls").x
        stat = np.abs(g + A[act].T @ y).max()
        slack = np.where(y > 0, hi[act] - ax[act], np.where(y < 0, ax[act] - lo[act], 0.0))
        comp = float(np.max(np.abs(y) * np.nan_to_num(slack), initial=0.0))
    else:
        stat, comp = np.abs(g).max(initial=0.0), 0.0
    row_scale = max(1.0, np.abs(finite).max(initial=0.0), np.abs(A).max(initial=0.0) * xs)  # not the cost's
    return max(primal / row_scale, max(stat, comp) / (scale * xs))


def _lp_rows(prog):
    A, lo, hi = _rows(prog)
    eq = lo == hi
    up, dn = np.isfinite(hi) & ~eq, np.isfinite(lo) & ~eq
    return A, lo, hi, eq, up, dn


def lp_infeasible(prog):
    A, lo, hi, eq, up, dn = _lp_rows(prog)
    res = linprog(np.zeros(prog.n), A_ub=np.vstack([A[up], -A[dn]]), b_ub=np.concatenate([hi[up], -lo[dn]]),
                  A_eq=A[eq] if eq.any() else None, b_eq=lo[eq] if eq.any() else None, bounds=(None, None),
                  method="highs")
    return res.status == 2


def lp_descent_ray(prog):
    """min q'd over the recession cone with P d = 0 and |d| <= 1: negative iff a feasible QP is unbounded."""
    A, lo, hi, eq, up, dn = _lp_rows(prog)
    P = prog.P.toarray()
    res = linprog(np.asarray(prog.q, float), A_ub=np.vstack([A[up], -A[dn]]), b_ub=np.zeros(up.sum() + dn.sum()),
                  A_eq=np.vstack([P, A[eq]]), b_eq=np.zeros(prog.n + eq.sum()), bounds=(-1, 1), method="highs")
    return res.status == 0 and res.fun < -HIGH.rtol


def test_the_full_set_has_at_least_200_uniquely_named_members(full):
    names = [p.name for p in full]
    assert len(names) >= 200 and len(set(names)) == len(names)
    assert all(p.name.split("/")[0] == p.family for p in full)


def test_every_family_of_the_issue_is_covered(full):
    by = {}
    for p in full:
        by.setdefault(p.family, []).append(p.parameters)
    lq = [x for x in by["lq"] if "n" in x]
    assert len({x["T"] for x in lq}) >= 3 and len({(x["n"], x["m"]) for x in lq}) >= 3
    assert {x["layout"] for x in by["lq"]} == {"stagewise", "blocked"}
    assert any(x.get("model") == "mass_chain" for x in by["lq"])
    assert {x["limits"] for x in by["constrained_lq"]} == set(LIMIT_SETS)  # input, state, polytope, terminal, soft
    assert len(by["mpc_window"]) >= 10 and len({x["plant"] for x in by["mpc_window"]}) == 2
    for law in IK_LAWS:
        cells = {(x["robot"], x["configuration"], x["limits"]) for x in by[law]}
        assert cells == {(r, c, lim) for r in ROBOTS for c in ("random", "singular") for lim in (False, True)}
    levels = {}
    for x in by["hier_level"]:
        levels.setdefault((x["robot"], x["limits"]), set()).add(x["level"])
    assert set(levels) == {(r, lim) for r in ROBOTS for lim in (False, True)}
    assert all(v == set(range(len(v))) and len(v) >= 3 for v in levels.values())
    assert {(x["robot"], x["torque_limit"]) for x in by["osc"]} >= {("panda", "loose"), ("panda", "tight")}
    for robot in ("planar3", "panda"):
        assert {x["eps"] for x in by["eps_sweep"] if x["robot"] == robot} == set(EPS_SWEEP)
    assert by["quadratic_loss"] and by["ridge"] and by["infeasible"] and by["unbounded"]


def _sample(full):
    """The first member of every family and every 9th member after it (deterministic); of the MPC windows the
    first of each plant only (a later window needs the certified closed loop up to its step)."""
    seen, out = set(), []
    for i, p in enumerate(full):
        first = p.family not in seen or (p.family == "mpc_window" and p.parameters["step"] == 0)
        if first or (i % 9 == 0 and p.family != "mpc_window"):
            seen.add(p.family)
            out.append(p)
    return out


def test_sampled_members_carry_provenance_and_a_reference_that_meets_kkt(full):
    sample = _sample(full)
    assert len(sample) >= 30
    statuses = set()
    for p in sample:
        m = p.make()
        assert m.name == p.name and m.provenance["family"] == p.family
        assert {"family", "parameters", "seed", "equations"} <= set(m.provenance)
        assert m.reference
        statuses.add(m.expected)
        prog = m.program
        if m.expected == "infeasible":
            assert lp_infeasible(prog), m.name
            continue
        if m.expected == "unbounded":
            assert not lp_infeasible(prog) and lp_descent_ray(prog), m.name
            continue
        assert m.f_ref is not None, m.name
        if m.mask is not None and len(m.mask) == prog.n:
            x = np.zeros(prog.n)
            x[m.mask] = m.x_ref
        else:  # the minimiser is not unique: a certified point, judged here by the KKT test and by f*
            assert m.mask is None, m.name
            x = certified_solve(prog).x
        assert kkt_residual(prog, x) <= HIGH.rtol, m.name
        assert prog.objective(x) == pytest.approx(m.f_ref, rel=HIGH.rtol, abs=HIGH.atol), m.name
    assert statuses == {"optimal", "infeasible", "unbounded"}


def test_the_kkt_test_refuses_a_point_off_the_optimum(full):
    """The independent KKT test itself: a reference nudged by more than the tolerance fails it."""
    m = next(p for p in full if p.family == "constrained_lq").make()
    x = np.zeros(m.program.n)
    x[m.mask] = m.x_ref
    assert kkt_residual(m.program, x) <= HIGH.rtol
    x[0] += 1e-4
    assert kkt_residual(m.program, x) > HIGH.rtol

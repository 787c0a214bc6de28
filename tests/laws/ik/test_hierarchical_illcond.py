"""Strict priorities on an ill-conditioned top task: DAQP's hierarchy must not trade level 1 for level 2.

The tester's defect 2 (session 8): on a task Jacobian with singular values (1, 1e-3, 1e-6) and a reachable target,
DAQP's hierarchical mode gives up the direction of the small singular value (its soft-constraint regularisation,
``rho_soft`` = 1e-8, is above sigma^2 = 1e-12) for level 2, and the level-by-level certificate passed it: the
projected gradient there is sigma times the task residual.  Ground truth here is independent of the code under
test: the closed form of eqs. (93)-(94) (null-space projection with numpy's SVD pseudo-inverse, errata E19-E20:
the rank cut at ``rcond * ||J||_2``) and the cascade of level QPs on quadprog.  The answer must be the
strict-priority one, or a typed failure; never an ``optimal`` that breaks the order.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol.exceptions import SolverFailed
from qpcontrol.laws.ik.hierarchical import HierarchyLevel, solve_hierarchical
from qpcontrol.laws.ik.hierarchical_loop import hierarchical_loop
from qpcontrol.tolerances import EXACT, HIGH


def closed_form(J0, t0, J1, t1, rcond=EXACT.rtol):
    """Eqs. (93)-(94) with W = I, h = 0: dq = J0+ t0 + N (J1 N)+ (t1 - J1 J0+ t0), N = I - J0+ J0 (E19-E20)."""
    P0 = np.linalg.pinv(J0, rcond=rcond)
    N = np.eye(J0.shape[1]) - P0 @ J0
    d0 = P0 @ t0
    return d0 + N @ np.linalg.pinv(J1 @ N, rcond=rcond * np.linalg.norm(J1, 2) / np.linalg.norm(J1 @ N, 2)) @ (
        t1 - J1 @ d0)


def task(rng, svals, n=7):
    U, _, Vt = np.linalg.svd(rng.standard_normal((len(svals), n)), full_matrices=False)
    return U @ np.diag(svals) @ Vt


def strict_or_refused(get, ref, J0, t0):
    """``get()`` answers the strict-priority ``ref`` (forward error within the problem's conditioning), or fails."""
    try:
        sol = get()
    except SolverFailed:
        return "refused"
    assert all(o.status in ("optimal", "no_freedom") for o in sol.levels)
    # the forward error the strict-priority answer itself is defined to: cond(J0) * eps-like, far below 0.65
    scale = 1.0 + float(np.abs(ref).max())
    assert float(np.abs(sol.dq - ref).max()) <= 1e3 * HIGH.atol * scale, (sol.path, sol.dq - ref)
    assert float(np.abs(J0 @ sol.dq - t0).max()) <= 1e-3 * HIGH.atol * (1.0 + float(np.abs(t0).max()))
    return sol.path


def test_the_testers_case_is_the_strict_priority_answer():
    """d_hill.py: singular values (1, 1e-3, 1e-6), t0 = J0 v; quadprog's cascade is the second reference."""
    rng = np.random.default_rng(0)
    n = 7
    J0 = task(rng, [1.0, 1e-3, 1e-6])
    t0 = J0 @ rng.standard_normal(n)
    J1, t1 = rng.standard_normal((2, n)), rng.standard_normal(2)
    ref = closed_form(J0, t0, J1, t1)
    lv = [HierarchyLevel(J=J0, target=t0), HierarchyLevel(J=J1, target=t1)]
    cas = solve_hierarchical(lv, "quadprog")
    assert np.allclose(cas.dq, ref, atol=1e-7)  # the two references agree
    strict_or_refused(lambda: hierarchical_loop(lv, "daqp").step(), ref, J0, t0)
    strict_or_refused(lambda: solve_hierarchical(lv, "daqp"), ref, J0, t0)


@pytest.mark.parametrize("cond", [1e3, 1e6, 1e9])
def test_a_sweep_over_the_top_tasks_condition(cond):
    """t_hill.py's sweep (fewer steps): every loop answer strict-priority or refused, at every condition."""
    rng = np.random.default_rng(1)
    n = 7
    lv = [HierarchyLevel(J=rng.standard_normal((3, n)), target=np.ones(3)),
          HierarchyLevel(J=rng.standard_normal((2, n)), target=np.ones(2))]
    loop = hierarchical_loop(lv, "daqp")
    for _ in range(15):
        J0 = task(rng, [1.0, cond ** -0.5, 1.0 / cond])
        J1, t0, t1 = rng.standard_normal((2, n)), J0 @ rng.standard_normal(n), rng.standard_normal(2)
        ref = closed_form(J0, t0, J1, t1)
        strict_or_refused(lambda: loop.step(J0=J0, target0=t0, J1=J1, target1=t1), ref, J0, t0)


@pytest.mark.parametrize("rcond", [None, 1e-4])
@pytest.mark.parametrize("side", [0.5, 2.0], ids=["below", "above"])
def test_near_the_rank_threshold_from_both_sides(rcond, side):
    """The rank convention (E20): a direction of J0 counts where its singular value exceeds ``rcond * ||J0||_2``.
    sigma_3 = side * rcond * ||J0||_2: below, level 1 has rank 2 and leaves that direction to level 2 (numpy's
    truncated pinv); above, rank 3 and level 1 keeps it.  Every route answers that (ranks included) or fails."""
    r = EXACT.rtol if rcond is None else rcond
    rng = np.random.default_rng(7)
    n = 7
    J0 = task(rng, [1.0, 0.3, side * r])
    t0 = J0 @ rng.standard_normal(n)
    J1, t1 = rng.standard_normal((2, n)), rng.standard_normal(2)
    ref = closed_form(J0, t0, J1, t1, rcond=r)
    rank = 3 if side > 1 else 2
    lv = [HierarchyLevel(J=J0, target=t0), HierarchyLevel(J=J1, target=t1)]
    kw = {} if rcond is None else {"rcond": rcond}
    routes = {"loop": lambda: hierarchical_loop(lv, "daqp", **kw).step(),
              "daqp": lambda: solve_hierarchical(lv, "daqp", **kw),
              "quadprog cascade": lambda: solve_hierarchical(lv, "quadprog", **kw)}
    answered = []
    for name, get in routes.items():
        try:
            sol = get()
        except SolverFailed:
            continue
        answered.append(name)
        assert sol.ranks[0] == rank, (name, sol.ranks)
        scale = 1.0 + float(np.abs(ref).max())
        assert float(np.abs(sol.dq - ref).max()) <= 1e3 * HIGH.atol * scale, (name, sol.path, sol.dq - ref)
    # where the direction is resolvable (rcond 1e-4) the quadprog cascade answers, on either side
    assert rcond is None or "quadprog cascade" in answered


@pytest.mark.parametrize("cond", [1e3, 1e6])
def test_with_joint_limits_against_the_bruteforce_solve(cond):
    """The loop's fast verdict with joints at their limits (its multipliers' function): ground truth the brute-force
    lexicographic solve (``lexref``, SVD least squares on enumerated active sets).  At cond 1e6 DAQP's answers
    were all wrong and certified; now each is the brute-force answer or refused."""
    from qpcontrol import JointLimits

    from .lexref import lexicographic

    rng = np.random.default_rng(3)
    n = 4
    lo, hi = -0.5 * np.ones(n), 0.5 * np.ones(n)
    lim = JointLimits(dq_min=lo, dq_max=hi)
    lv = [HierarchyLevel(J=rng.standard_normal((2, n)), target=np.ones(2)),
          HierarchyLevel(J=rng.standard_normal((1, n)), target=np.ones(1))]
    loop = hierarchical_loop(lv, "daqp", limits=lim)
    answered = active = 0
    e = np.zeros((0, n)), np.zeros(0)
    for _ in range(12):
        J0 = task(rng, [1.0, 1.0 / cond], n)
        J1, t0, t1 = rng.standard_normal((1, n)), J0 @ (0.6 * rng.uniform(-1, 1, n)), rng.standard_normal(1)
        ref = lexicographic([(J0, t0, *e), (J1, t1, *e)], n, lo, hi)[0]
        try:
            sol = loop.step(J0=J0, target0=t0, J1=J1, target1=t1)
        except SolverFailed:
            continue
        answered += 1
        active += int(np.any(np.abs(np.abs(ref) - 0.5) <= 1e-9))
        assert float(np.abs(sol.dq - ref).max()) <= 1e3 * HIGH.atol, (sol.path, sol.dq - ref)
    if cond < 1e4:  # well conditioned: every step answered, some with a joint at its limit
        assert answered == 12 and active > 0


def test_neither_certificate_accepts_daqps_point_on_the_testers_case():
    """DAQP's point on d_hill.py's hierarchy (0.65 from the closed form): the numpy certificate refuses it at
    level 1 by the forward test, the SX verdict declines it; both accept the closed form's point."""
    from qpcontrol.laws.ik._hier_cert_sx import SxCertificate
    from qpcontrol.laws.ik._hier_daqp import LevelData, _sx_verdict, certify, daqp_hierarchy

    rng = np.random.default_rng(0)
    n = 7
    J0 = task(rng, [1.0, 1e-3, 1e-6])
    t0 = J0 @ rng.standard_normal(n)
    J1, t1 = rng.standard_normal((2, n)), rng.standard_normal(2)
    z = np.zeros((0, n)), np.zeros(0)
    data = [LevelData(J0, t0, *z, "L0"), LevelData(J1, t1, *z, "L1")]
    lo, hi, h, W = np.full(n, -np.inf), np.full(n, np.inf), np.zeros(n), np.eye(n)
    x = daqp_hierarchy(data, lo, hi, W, W, h, {"primal_tol": 1e-10})[0]
    ref = closed_form(J0, t0, J1, t1)
    assert float(np.abs(x - ref).max()) > 0.1  # the defect's point
    cert = certify(x, data, lo, hi, W, h, HIGH.atol, EXACT.rtol)
    assert not cert.ok and "level 'L0'" in cert.reason and "not at its optimum" in cert.reason
    sx = SxCertificate(n, (3, 2), W, HIGH.atol, EXACT.rtol)
    assert _sx_verdict(sx, x, data, lo, hi, h) is None
    assert certify(ref, data, lo, hi, W, h, HIGH.atol, EXACT.rtol).ok
    assert _sx_verdict(sx, ref, data, lo, hi, h) is not None

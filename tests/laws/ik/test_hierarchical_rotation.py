"""The tasks' equal-norm rotation as one CasADi SX function (``_hier_rot_sx``), for the loop.

Ground truth, by definition: ``(QB, Qb)`` comes from an orthogonal ``Q`` exactly when the column Gram matrix of
``[B b]`` is kept (``[QB Qb]' [QB Qb] = [B b]' [B b]``), and the rows of ``QB`` must have equal ``W^{-1}``-norms;
the least squares ``||Bx - b||`` at random points is kept too.  Then the loop built on it against the cascade.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol.laws.ik._hier_daqp import DaqpHierarchy
from qpcontrol.testing import random_spd

ROUND = 1e-12  # relative round-off of a few plane rotations on O(1) data


@pytest.mark.parametrize("weighted", [False, True])
def test_rotated_rows_have_equal_norms_and_the_same_least_squares(rng, weighted):
    n, sizes = 6, (1, 2, 3, 5)
    W = random_spd(rng, n) if weighted else np.eye(n)
    Winv = np.linalg.inv(W)
    plan = DaqpHierarchy(n, [(d, 0) for d in sizes], False, W, Winv)
    rot = plan.attach_rotation()
    assert rot.python == [3]  # five rows: left to equal_norm_rows
    for trial in range(50):
        Bs = [rng.standard_normal((d, n)) * rng.uniform(0.1, 5.0, size=(d, 1)) for d in sizes]
        if trial % 5 == 0:
            Bs[2][1] = 3.0 * Bs[2][0]  # dependent rows
        if trial % 7 == 0:
            Bs[1] = np.vstack([Bs[1][0], Bs[1][0]])  # equal rows, equal norms already
        bs = [rng.standard_normal(d) for d in sizes]
        rot.run(Bs, bs)
        for k, ((r0, r1, _), B, b) in enumerate(zip(plan.slices, Bs, bs)):
            QB, Qb, lo = plan.A[r0:r1], plan.bupper[r0:r1], plan.blower[r0:r1]
            assert np.array_equal(Qb, lo)
            if k == 3:
                assert np.array_equal(QB, B) and np.array_equal(Qb, b)  # copied only
                assert rot.unequal[0] > 0.0  # and flagged for equal_norm_rows (random row norms differ)
                continue
            M, QM = np.column_stack([B, b]), np.column_stack([QB, Qb])
            scale = float(np.max(np.abs(M.T @ M)))
            assert np.max(np.abs(QM.T @ QM - M.T @ M)) <= ROUND * scale
            norms = np.einsum("ij,jk,ik->i", QB, Winv, QB)
            assert np.max(norms) - np.min(norms) <= ROUND * max(1.0, float(np.max(norms)))
            x = rng.standard_normal(n)
            assert abs(np.linalg.norm(QB @ x - Qb) - np.linalg.norm(B @ x - b)) <= ROUND * max(
                1.0, float(np.linalg.norm(B @ x - b)))


def test_daqp_on_the_sx_rotation_answers_as_on_the_python_one(rng):
    """The same hierarchy through DAQP with either rotation: both certified, the same point (to HIGH)."""
    from qpcontrol.laws.ik._hier_daqp import LevelData, certify
    from qpcontrol.tolerances import HIGH

    n, certified = 5, 0
    for _ in range(20):
        data = [LevelData(rng.standard_normal((d, n)) * rng.uniform(0.2, 3.0, size=(d, 1)), rng.standard_normal(d),
                          np.zeros((0, n)), np.zeros(0), f"L{k}") for k, d in enumerate((2, 3, 3))]
        lo, hi = np.full(n, -0.3), np.full(n, 0.4)
        h = 0.1 * rng.standard_normal(n)
        py = DaqpHierarchy(n, [(2, 0), (3, 0), (3, 0)], True, np.eye(n), np.eye(n))
        sx = DaqpHierarchy(n, [(2, 0), (3, 0), (3, 0)], True, np.eye(n), np.eye(n))
        sx.attach_rotation()
        st = {"primal_tol": 1e-10, "dual_tol": 1e-12, "eta_prox": 1e-12}
        x1, f1, _ = py.solve(data, lo, hi, h, st)
        x2, f2, _ = sx.solve(data, lo, hi, h, st)
        c1 = certify(x1, data, lo, hi, np.eye(n), h, HIGH.atol, 1e-10)
        c2 = certify(x2, data, lo, hi, np.eye(n), h, HIGH.atol, 1e-10)
        assert c1.ok == c2.ok
        if c1.ok:
            certified += 1
            assert np.max(np.abs(x1 - x2)) <= 10 * HIGH.atol
    assert certified >= 15


def test_equal_rows_of_a_long_task_are_not_flagged_and_solve_rotates_the_others(rng):
    """Five orthonormal rows (a posture-like task): not flagged; five unequal rows: DaqpHierarchy.solve hands
    them to equal_norm_rows (equal norms in DAQP's A afterwards)."""
    n = 6
    plan = DaqpHierarchy(n, [(5, 0)], False, np.eye(n), np.eye(n))
    rot = plan.attach_rotation()
    E = np.eye(n)[:5]
    rot.run([E], [np.ones(5)])
    assert rot.unequal[0] <= 0.0
    from qpcontrol.laws.ik._hier_daqp import LevelData

    B = rng.standard_normal((5, n)) * np.arange(1.0, 6.0)[:, None]
    plan.solve([LevelData(B, rng.standard_normal(5), np.zeros((0, n)), np.zeros(0), "L")], np.full(n, -np.inf),
               np.full(n, np.inf), np.zeros(n), {})
    norms = np.sum(plan.A * plan.A, axis=1)
    assert rot.unequal[0] > 0.0 and np.max(norms) - np.min(norms) <= ROUND * np.max(norms)


def test_loop_with_a_soft_joint_box_level_equals_the_cascade():
    """A level of its own for the joint box (soft rows that move with q, the levels' data rebuilt every step) above
    the three Panda tasks: the loop (SX rotation of the task levels) equals the cascade on 40 closed-loop steps."""
    from qpcontrol.laws.ik.hierarchical import HierarchyLevel, solve_hierarchical
    from qpcontrol.laws.ik.hierarchical_loop import hierarchical_loop
    from qpcontrol.tolerances import HIGH

    from ...panda_bench_case import DT, PandaBenchCase

    case = PandaBenchCase()
    q = case.q0.copy()

    def levels_at(q):
        J, ys = case.tasks(q)
        return J, ys, [HierarchyLevel(limits=case.limits, name="limits"), HierarchyLevel(J=J[:3], target=ys[0]),
                       HierarchyLevel(J=J[3:], target=ys[1]), HierarchyLevel(J=np.eye(7), target=ys[2])]

    _, _, levels = levels_at(q)
    loop = hierarchical_loop(levels, "daqp", q=q)
    assert loop._static is None and loop._plan.rot is not None
    for _ in range(40):
        J, ys, levels = levels_at(q)
        res = loop.step(J1=J[:3], J2=J[3:], target1=ys[0], target2=ys[1], target3=ys[2], q=q)
        ref = solve_hierarchical(levels, "daqp", q=q, cascade=True)
        assert np.max(np.abs(res.dq - ref.dq)) <= 10 * (HIGH.atol + HIGH.rtol * max(1.0, float(np.max(np.abs(ref.dq)))))
        q = q + DT * res.dq
    assert loop.info["steps"] == 40

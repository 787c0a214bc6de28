"""Multiple regularised tasks (seed eqs. 88-92): the sum form (89), the stacked form (90) and a brute-force
solve agree; the QP on every solver; limits; the discrete step (92) with J_i and phi_i."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import (
    DimensionError, InputError, JointLimits, NonConvexError, PlanarArm, build_multitask_ik_qp, multitask_ik,
    multitask_ik_step, solver_tolerance, stack_tasks,
)
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH

from ...conftest import EQ_SOLVERS, QP_SOLVERS
from . import bounded_solution, box_qp_by_enumeration, kkt_solve

inv = np.linalg.inv


def _tasks(rng, dims=(2, 1, 3), n=4):
    Js = [rng.standard_normal((d, n)) for d in dims]
    ydots = [rng.standard_normal(d) for d in dims]
    Cs = [random_spd(rng, d) for d in dims]
    return Js, ydots, Cs, random_spd(rng, n), rng.standard_normal(n)


def pc(Js, ydots, Cs, W, h):
    """P, c of (88) (with J_i) as 1/2 x'Px + c'x, summed task by task."""
    P = 2 * (W + sum(J.T @ inv(C) @ J for J, C in zip(Js, Cs)))
    c = -2 * (W @ h + sum(J.T @ inv(C) @ y for J, y, C in zip(Js, ydots, Cs)))
    return P, c


@pytest.mark.parametrize("dims,n", [((2, 1, 3), 4), ((1, 1), 5)], ids=["sum-d>=n", "sum-d<n"])
def test_stacked_eq90_equals_sum_eq89_and_brute_force(rng, dims, n):
    Js, ydots, Cs, W, h = _tasks(rng, dims, n)
    ref = kkt_solve(*pc(Js, ydots, Cs, W, h))
    st = stack_tasks(Js, ydots, Cs)
    np.testing.assert_array_equal(st.J, np.vstack(Js))
    np.testing.assert_array_equal(st.y, np.concatenate(ydots))
    np.testing.assert_allclose(st.C, sla.block_diag(*Cs), rtol=EXACT.rtol, atol=EXACT.atol)  # symmetrised
    for i, sl in enumerate(st.slices):
        np.testing.assert_array_equal(st.J[sl], Js[i])
    # the identities of (90)
    np.testing.assert_allclose(st.J.T @ inv(st.C) @ st.J, sum(J.T @ inv(C) @ J for J, C in zip(Js, Cs)),
                               rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(st.J.T @ inv(st.C) @ st.y, sum(J.T @ inv(C) @ y for J, y, C in zip(Js, ydots, Cs)),
                               rtol=EXACT.rtol, atol=EXACT.atol)
    for form in ("auto", "sum", "stacked"):
        np.testing.assert_allclose(multitask_ik(Js, ydots, Cs, W, h, form=form), ref, rtol=EXACT.rtol, atol=EXACT.atol)


def test_printed_eq89_with_one_J_does_not_typecheck(rng):
    """(88)/(89) print J inside the sums; with tasks of different sizes neither J_1 nor the stack fits every C_i."""
    Js, ydots, Cs, W, h = _tasks(rng)
    J = np.vstack(Js)
    with pytest.raises(ValueError):
        sum(J.T @ inv(C) @ J for C in Cs)
    with pytest.raises(ValueError):
        sum(Js[0].T @ inv(C) @ Js[0] for C in Cs)


@pytest.mark.parametrize("solver", EQ_SOLVERS)
def test_multitask_qp_on_every_solver(rng, solver):
    Js, ydots, Cs, W, h = _tasks(rng)
    qp = build_multitask_ik_qp(Js, ydots, Cs, W, h)
    sol = qp.solve(solver)
    assert sol.is_optimal, sol.message
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol[qp.variables["dq"]], kkt_solve(*pc(Js, ydots, Cs, W, h)), rtol=tol.rtol, atol=tol.atol)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_limits_respected_and_optimal(rng, solver):
    Js, ydots, Cs, W, h = _tasks(rng)
    dq = multitask_ik(Js, ydots, Cs, W, h)
    i = int(np.argmax(np.abs(dq)))
    lim = JointLimits(dq_min=-np.abs(dq) * 0.6, dq_max=np.abs(dq) * 0.6)
    lo, hi = lim.box(4)
    assert np.any(dq > hi) or np.any(dq < lo)
    P, c = pc(Js, ydots, Cs, W, h)
    ref, active = box_qp_by_enumeration(P, c, lo, hi)
    assert active >= 1 and (ref[i] == pytest.approx(hi[i]) or ref[i] == pytest.approx(lo[i]))
    qp = build_multitask_ik_qp(Js, ydots, Cs, W, h, limits=lim)
    x, tol = bounded_solution(qp, "dq", solver, lo, hi)
    np.testing.assert_allclose(x, ref, rtol=tol.rtol, atol=tol.atol)


def test_qp_is_updated_in_place(rng):
    Js, ydots, Cs, W, h = _tasks(rng)
    qp = build_multitask_ik_qp(Js, ydots, Cs, W, h)
    tol = solver_tolerance("osqp")
    for _ in range(3):
        new = _tasks(rng)
        Js, ydots = new[0], new[1]
        qp.update(**{f"J{i}": J for i, J in enumerate(Js)}, **{f"ydot{i}": y for i, y in enumerate(ydots)})
        sol = qp.solve("osqp")
        np.testing.assert_allclose(sol.x, kkt_solve(*pc(Js, ydots, Cs, W, h)), rtol=tol.rtol, atol=tol.atol)


# --------------------------------------------------------------------------- (91)-(92)
def test_eq92_with_J_i_and_phi_i_solves_the_linearised_eq91():
    arm = PlanarArm([0.5, 0.4, 0.3])
    z = ca.SX.sym("z", 3)
    elbow = ca.Function("elbow", [z], [ca.vertcat(0.5 * ca.cos(z[0]), 0.5 * ca.sin(z[0]))])
    elbow_J = ca.Function("elbow_J", [z], [ca.jacobian(elbow(z), z)])
    q_prev = np.array([0.3, 0.6, 0.4])
    ys = [np.array([0.55, 0.75]), np.array([0.3, 0.35])]
    Cs, W, h = [np.diag([0.01, 0.02]), np.array([[0.5]]) * np.eye(2)], np.diag([1.0, 2.0, 3.0]), np.array([0.1, -0.2, 0.05])

    def value(f, q):
        return np.asarray(f(q), dtype=float).ravel()

    def fd(f, q, step=1e-6):
        return np.column_stack([(value(f, q + step * e) - value(f, q - step * e)) / (2 * step) for e in np.eye(3)])

    phis = [arm.fk, elbow]
    Jv = [fd(f, q_prev) for f in phis]
    ev = [y - value(f, q_prev) for f, y in zip(phis, ys)]
    # (91) with phi_i linearised at q_prev, in delta = q_t - q_prev: ||delta||_W + sum ||e_i - J_i delta||_{C_i^-1} - 2h'W delta
    delta = kkt_solve(*pc(Jv, ev, Cs, W, h))
    got = multitask_ik_step(phis, [arm.jacobian, elbow_J], q_prev, ys, Cs, W, h)
    np.testing.assert_allclose(got, q_prev + delta, rtol=HIGH.rtol, atol=HIGH.atol)


# --------------------------------------------------------------------------- bad input
def test_bad_input(rng):
    Js, ydots, Cs, W, h = _tasks(rng)
    before = [a.copy() for a in Js + ydots + Cs + [W, h]]
    with pytest.raises(DimensionError, match=r"`Js`, `ydots` and `Cs` must have one entry per task; got 3, 2 and 3"):
        multitask_ik(Js, ydots[:2], Cs, W, h)
    with pytest.raises(DimensionError, match=r"`Js\[1\]` must have shape \(\*, 4\).*`Js\[0\]` has 4 columns"):
        multitask_ik([Js[0], Js[1][:, :3], Js[2]], ydots, Cs, W, h)
    with pytest.raises(DimensionError, match=r"`ydots\[2\]` must have shape \(3,\).*`Js\[2\]` has shape \(3, 4\)"):
        build_multitask_ik_qp(Js, [ydots[0], ydots[1], ydots[2][:2]], Cs, W, h)
    with pytest.raises(DimensionError, match=r"`Cs\[0\]` must have shape \(2, 2\)"):
        stack_tasks(Js, ydots, [Cs[2], Cs[1], Cs[2]])
    with pytest.raises(NonConvexError, match=r"`Cs\[1\]` must be symmetric positive definite"):
        multitask_ik(Js, ydots, [Cs[0], -Cs[1], Cs[2]], W, h)
    with pytest.raises(InputError, match=r"`ydots\[1\]\[0\]` is NaN"):
        multitask_ik(Js, [ydots[0], [np.nan], ydots[2]], Cs, W, h)
    with pytest.raises(InputError, match="at least one task"):
        multitask_ik([], [], [], W, h)
    with pytest.raises(DimensionError, match=r"`W` must have shape \(4, 4\)"):
        multitask_ik(Js, ydots, Cs, np.eye(3), h)
    with pytest.raises(InputError, match="`form` must be"):
        multitask_ik(Js, ydots, Cs, W, h, form="dual")
    with pytest.raises(InputError, match="must be a sequence"):
        multitask_ik(Js[0], ydots, Cs, W, h)
    for a, b in zip(Js + ydots + Cs + [W, h], before):
        np.testing.assert_array_equal(a, b)

"""Review of the compiled re-solve (qp/resolve.py, solvers/daqp_loop.py): cases the first tests missed.

Each test states the behaviour the general path has (a twin solved with ``warm_start=False``, which
bypasses the plan, or a numpy value computed here) and checks the plan-backed problem against it.
These tests were written by the session-4 review and fail on the commit they review (df2e0b9).
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import qpcontrol.qp.resolve as resolve
from qpcontrol import QP, Status, between, build_regularized_ik_qp, solver_tolerance, sqnorm

SOLVERS = ["daqp", "casadi:daqp"]


def _box_qp(n=3):
    """min ||x - c||^2 s.t. -hi <= x <= hi, with c and hi parameters (the optimum is clip(c, -hi, hi))."""
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter("c", n, np.zeros(n))
    hi = qp.parameter("hi", n, np.ones(n))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-hi, x, hi), name="box")
    return qp, x


def _warm(qp, rng, solver, steps=resolve.PLAN_AFTER + 2):
    n = qp.variables["x"].size
    for _ in range(steps):
        qp.update(c=rng.standard_normal(n), hi=np.ones(n))
        qp.solve(solver)
    assert qp._resolve.plan is not None
    return qp._resolve.plan


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_parameter_declared_after_the_plan_keeps_its_value_of_the_solve(rng, solver):
    """sol.value(expr) uses the values of the solve: also for a parameter declared after the plan was built."""
    qp, x = _box_qp()
    _warm(qp, rng, solver)
    k = qp.parameter("k", (), 2.0)  # declared now; the problem's structure is unchanged
    c = np.array([0.1, 0.2, 0.3])
    qp.update(c=c)
    sol = qp.solve(solver)
    qp.update(k=5.0)
    want = 2.0 * np.clip(c, -1.0, 1.0)  # k was 2 at the solve; the optimum is the clipped c
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol.value(k * x), want, rtol=tol.rtol, atol=tol.atol)


def test_a_large_finite_update_leaks_no_runtime_warning(rng):
    """Large finite values are accepted by the general update silently; the plan's update must not warn."""
    J0 = rng.standard_normal((3, 7))
    qp = build_regularized_ik_qp(J0, np.ones(3), np.eye(7), 1e-3 * np.eye(3))
    for k in range(resolve.PLAN_AFTER + 2):
        qp.update(J=J0 + 0.01 * k, ydot=rng.standard_normal(3))
        qp.solve("daqp")
    assert qp._resolve.plan is not None
    big = np.full(3, 1e200)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        qp.update(ydot=big)  # RuntimeWarning: overflow encountered in dot (resolve.py, ResolvePlan.stage)
    np.testing.assert_array_equal(qp.parameters["ydot"].value, big)


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_step_the_plan_declines_does_not_rebuild_the_plan(rng, solver, monkeypatch):
    """A row that is an equality every other step: the plan declines those steps (another sense); it must
    not be built again at every general solve that follows (each build costs milliseconds)."""
    built = []
    init = resolve.ResolvePlan.__init__

    def counting(self, *args, **kwargs):
        built.append(1)
        init(self, *args, **kwargs)

    monkeypatch.setattr(resolve.ResolvePlan, "__init__", counting)

    def build():
        qp = QP()
        x = qp.variable("x", 4)
        A, lo, hi = qp.parameter("A", (2, 4), np.ones((2, 4))), qp.parameter("lo", 2, -np.ones(2)), qp.parameter(
            "hi", 2, np.ones(2))
        c = qp.parameter("c", 4, np.zeros(4))
        qp.minimize(sqnorm(x - c))
        qp.subject_to(between(lo, A @ x, hi), name="rows")
        return qp

    qp, twin = build(), build()
    steps = 30
    for k in range(steps):
        lo = -rng.random(2)
        v = {"A": rng.standard_normal((2, 4)), "lo": lo, "hi": lo.copy() if k % 2 else lo + 1.0,
             "c": rng.standard_normal(4)}
        qp.update(**v)
        twin.update(**v)
        sol, ref = qp.solve(solver), twin.solve(solver, warm_start=False)
        assert sol.status == ref.status == Status.OPTIMAL
        tol = solver_tolerance(solver)
        np.testing.assert_allclose(sol.x, ref.x, rtol=tol.rtol, atol=tol.atol * (1 + np.abs(ref.x).max()))
    built.clear()
    for k in range(10):
        lo = -rng.random(2)
        qp.update(A=rng.standard_normal((2, 4)), lo=lo, hi=lo.copy() if k % 2 else lo + 1.0, c=rng.standard_normal(4))
        assert qp.solve(solver).is_optimal
    assert len(built) <= 1, f"the plan was built {len(built)} times in 10 steps"


def test_casadi_daqp_with_an_iteration_limit_reports_what_the_general_path_reports(rng):
    """With a DAQP iteration limit the general path reports a failure at some steps; the plan must not
    report those steps optimal (its status would depend on the loop's history)."""
    qp, _ = _box_qp(8)
    twin, _ = _box_qp(8)
    opts = {"daqp": {"iter_limit": 3}}
    differ = []
    for k in range(60):
        c = (0.5 if k % 5 else 3.0) * rng.standard_normal(8)  # every 5th step: many active bounds
        qp.update(c=c, hi=np.ones(8))
        twin.update(c=c, hi=np.ones(8))
        sol, ref = qp.solve("casadi:daqp", **opts), twin.solve("casadi:daqp", warm_start=False, **opts)
        if sol.status != ref.status:
            differ.append((k, sol.status.value, ref.status.value))
    assert not differ, f"plan vs general status at {len(differ)} steps, e.g. {differ[:3]}"


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_snapshot_of_a_step_updated_through_the_general_path_is_read_only(rng, solver):
    """An answer's parameter values are read-only, also when the step's values came as lists."""
    qp, x = _box_qp()
    _warm(qp, rng, solver)
    qp.update(c=[0.1, 0.2, 0.3])  # not a float64 array: the general update
    sol = qp.solve(solver)
    tol = solver_tolerance(solver)
    np.testing.assert_allclose(sol.x, [0.1, 0.2, 0.3], rtol=tol.rtol, atol=tol.atol)  # clip(c, -1, 1) = c
    assert not any(v.flags.writeable for v in sol.evaluator.values)

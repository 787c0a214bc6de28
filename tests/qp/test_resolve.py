"""The compiled re-solve of a control loop (qp/resolve.py, solvers/daqp_loop.py) against the general path.

Ground truth: a twin of each problem, updated with the same values and solved through the
general path (``warm_start=False`` bypasses the plan), which the rest of the suite checks against
closed forms and every solver; and, without limits, the closed form ``multitask_ik`` (89).  Every
loop runs past ``JIT_AFTER`` steps and on after the background build, so the compiled functions
are checked too where a C compiler is at hand, and the interpreted ones in the ``interpreted`` variant.
"""

from __future__ import annotations

import copy
import pickle
import threading

import numpy as np
import pytest

from qpcontrol import (
    QP, DimensionError, InputError, JointLimits, Status, between, build_motion_rate_qp, build_multitask_ik_qp,
    get_solver, multitask_ik, sqnorm,
)
from qpcontrol._casadi_jit import jit_available
from qpcontrol.qp.resolve import PLAN_AFTER
from qpcontrol.solvers.daqp_loop import BUILDS, JIT_AFTER
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

SOLVERS = ["daqp", "casadi:daqp"]
STEPS = JIT_AFTER + PLAN_AFTER + 20


@pytest.fixture(autouse=True, params=["compiled", "interpreted"])
def machine_code(request, monkeypatch):
    """Every test twice: the loop's functions compiled to machine code after JIT_AFTER runs, and never."""
    if request.param == "interpreted":
        import qpcontrol.solvers.daqp_loop as loop

        monkeypatch.setattr(loop, "compiled", lambda f: None)
    elif not jit_available():
        pytest.skip("no working C compiler here: the interpreted variant covers the loop")
    return request.param


def _tier(solver):
    return get_solver(solver).tolerance


def _close(a, b, tol, what):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    np.testing.assert_allclose(a, b, rtol=tol.rtol, atol=tol.atol * (1 + np.max(np.abs(b), initial=0)), err_msg=what)


def _same_answer(sol, ref, tol):
    assert sol.status == ref.status == Status.OPTIMAL
    _close(sol.x, ref.x, tol, "x")
    _close(sol.y, ref.y, tol, "y")
    _close(sol.z, ref.z, tol, "z")
    assert sol.objective == pytest.approx(ref.objective, rel=tol.rtol, abs=tol.atol)
    assert sol.residuals.keys() == ref.residuals.keys()
    for name in ("P", "q", "C", "l", "u", "lb", "ub"):  # the deferred program is this step's
        a, b = getattr(sol.program, name), getattr(ref.program, name)
        a, b = (a.toarray(), b.toarray()) if hasattr(b, "toarray") else (a, b)
        np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=name)
        fin = np.isfinite(b)
        _close(np.asarray(a)[fin], np.asarray(b)[fin], EXACT, name)


class Arm:
    """Random 7-joint tasks that drift from step to step, with limits some steps reach."""

    n = 7

    def __init__(self, rng, limits=True):
        self.rng = rng
        self.J = [rng.standard_normal((3, 7)), rng.standard_normal((3, 7)), np.eye(7)]
        self.Cs = [1e-3 * np.eye(3), 1e-2 * np.eye(3), np.eye(7)]
        self.W = random_spd(rng, 7) * 1e-2
        self.lim = JointLimits(dq_min=-0.6 * np.ones(7), dq_max=0.6 * np.ones(7), q_min=-2 * np.ones(7),
                               q_max=2 * np.ones(7), dt=0.1) if limits else None
        self.q = 0.5 * rng.standard_normal(7)
        self.limits = limits

    def values(self, k):
        r = self.rng
        J0 = self.J[0] + 0.05 * np.sin(0.1 * k) * np.ones((3, 7))
        J1 = self.J[1] + 0.05 * np.cos(0.1 * k) * np.eye(3, 7)
        y = [r.standard_normal(3) * 2, r.standard_normal(3) * 2, r.standard_normal(7)]
        out = {"J0": np.asfortranarray(J0)[:3], "J1": J1, "ydot0": y[0], "ydot1": y[1], "ydot2": y[2]}
        if self.limits:
            self.q = np.clip(self.q + 0.1 * r.standard_normal(7), -2.0, 2.0)
            out["q"] = self.q.copy()
        return out

    def build(self):
        v = self.values(0)
        return build_multitask_ik_qp([v["J0"], v["J1"], np.eye(7)], [v["ydot0"], v["ydot1"], v["ydot2"]], self.Cs,
                                     self.W, limits=self.lim, q=self.q if self.limits else None)


class MotionRate:
    """Motion-rate control (78): equality rows J dq = ydot with J a parameter, and a velocity box."""

    def __init__(self, rng):
        self.rng = rng
        self.J = rng.standard_normal((3, 7))
        self.W = random_spd(rng, 7)

    def values(self, k):
        return {"J": self.J + 0.1 * np.sin(0.2 * k) * np.ones((3, 7)), "ydot": 0.2 * self.rng.standard_normal(3)}

    def build(self):
        v = self.values(0)
        return build_motion_rate_qp(v["J"], v["ydot"], self.W, limits=JointLimits(dq_min=-np.ones(7),
                                                                                   dq_max=np.ones(7)))


class TwoSided:
    """Parametric two-sided rows lo <= A x <= hi (the row sides and the matrix change), no bounds."""

    def __init__(self, rng):
        self.rng = rng
        self.P = random_spd(rng, 4)

    def values(self, k):
        r = self.rng
        lo = -1.0 - r.random(3)
        return {"A": r.standard_normal((3, 4)), "lo": lo, "hi": lo + 2 * r.random(3), "c": 3 * r.standard_normal(4)}

    def build(self):
        v = self.values(0)
        qp = QP()
        x = qp.variable("x", 4)
        A, lo, hi, c = (qp.parameter(k, v[k].shape, v[k]) for k in ("A", "lo", "hi", "c"))
        qp.minimize(sqnorm(x - c, self.P))
        qp.subject_to(between(lo, A @ x, hi), name="rows")
        return qp


def _loop(case, solver, steps=STEPS, check=None):
    """``steps`` steps, then (the functions compiled in the background meanwhile) ten more on them."""
    qp, twin = case.build(), case.build()
    var = next(iter(qp.variables.values()))
    for k in range(steps + 10):
        if k == steps:
            assert BUILDS.wait(timeout=120)
        v = case.values(k)
        qp.update(**v)
        twin.update(**v)
        sol = qp.solve(solver)
        ref = twin.solve(solver, warm_start=False)
        _same_answer(sol, ref, EXACT if solver == "daqp" else _tier(solver))
        assert np.array_equal(sol[var], sol.value(var)) and np.array_equal(sol[var], sol.x[: var.size])
        if check is not None:
            check(k, v, sol)
    return qp


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("case", [Arm, MotionRate, TwoSided])
def test_a_loop_on_the_plan_gives_the_general_paths_answers(rng, solver, case, machine_code):
    qp = _loop(case(rng), solver)
    plan = qp._resolve.plan
    assert plan is not None and plan._loop.runs >= STEPS + 10 - PLAN_AFTER - 1  # every step after the first few
    assert plan.compiled == (machine_code == "compiled")
    sol = qp.solve(solver)
    assert sol.solver == solver
    assert (sol.iterations is None) == (solver == "casadi:daqp")  # CasADi reports no status inside a function


@pytest.mark.parametrize("solver", SOLVERS)
def test_without_limits_the_loop_equals_the_closed_form(rng, solver):
    arm = Arm(rng, limits=False)

    def check(k, v, sol):
        want = multitask_ik([v["J0"], v["J1"], np.eye(7)], [v["ydot0"], v["ydot1"], v["ydot2"]], arm.Cs, arm.W)
        _close(sol.x, want, EXACT if solver == "daqp" else _tier(solver), "dq against (89)")

    _loop(arm, solver, check=check)


def _warm(qp, case, solver, steps=PLAN_AFTER + 3):
    for k in range(steps):
        qp.update(**case.values(k))
        qp.solve(solver)
    assert qp._resolve.plan is not None
    return qp._resolve.plan


@pytest.mark.parametrize("solver", SOLVERS)
def test_failures_come_from_the_general_path_and_the_plan_resumes(rng, solver):
    case = TwoSided(rng)
    qp = case.build()
    plan = _warm(qp, case, solver)
    runs = plan._loop.runs
    v = case.values(99)
    v["lo"] = v["hi"] + 1.0  # contradictory sides: infeasible, said without a solve
    qp.update(**v)
    sol = qp.solve(solver)
    assert sol.status == Status.INFEASIBLE and sol.x is None and np.isnan(sol.objective)
    v = case.values(100)
    v["A"] = np.vstack([np.ones(4), -np.ones(4), np.zeros(4)])  # s <= -1 and -s <= -1: no point, sides consistent
    v["lo"], v["hi"] = np.array([-10.0, -10.0, -1.0]), np.array([-1.0, -1.0, 1.0])
    qp.update(**v)
    sol = qp.solve(solver)
    assert sol.status == Status.INFEASIBLE and sol.x is None
    with pytest.raises(Exception, match="infeasible"):
        qp.solve(solver, raise_on_failure=True)
    assert plan._loop.runs == runs  # neither was answered by the plan
    qp.update(**case.values(101))
    assert qp.solve(solver).is_optimal and plan._loop.runs == runs + 1 and qp._resolve.plan is plan


def test_a_bad_value_is_refused_by_name_and_changes_nothing(rng):
    arm = Arm(rng)
    qp = arm.build()
    _warm(qp, arm, "daqp")
    before = {k: (p.value.copy(), p.version) for k, p in qp.parameters.items()}
    good = arm.values(50)
    bad = dict(good, J1=good["J1"].copy())
    bad["J1"][1, 2] = np.nan
    with pytest.raises(InputError, match="J1"):
        qp.update(**bad)
    with pytest.raises(DimensionError, match="ydot0"):
        qp.update(**dict(good, ydot0=np.zeros(4)))
    with pytest.raises(InputError, match="unknown parameter"):
        qp.update(**dict(good, nope=np.zeros(3)))
    for k, p in qp.parameters.items():
        np.testing.assert_array_equal(p.value, before[k][0])
        assert p.version == before[k][1]
    qp.update(**dict(good, ydot2=good["ydot2"].tolist()))  # any array-like: the general update takes it
    twin = arm.build()
    twin.update(**good)
    _same_answer(qp.solve("daqp"), twin.solve("daqp", warm_start=False), EXACT)


def test_values_installed_by_the_loop_are_read_only_copies(rng):
    arm = Arm(rng)
    qp = arm.build()
    _warm(qp, arm, "daqp")
    v = arm.values(7)
    mine = v["J0"].copy()
    qp.update(**v)
    v["J0"][:] = 0.0  # the caller's array is not the parameter's value
    got = qp.parameters["J0"].value
    np.testing.assert_array_equal(got, mine)
    assert not got.flags.writeable
    with pytest.raises(ValueError):
        got[0, 0] = 1.0


@pytest.mark.parametrize("solver", SOLVERS)
def test_an_answer_is_a_snapshot_of_its_solve(rng, solver):
    arm = Arm(rng)
    qp = arm.build()
    _warm(qp, arm, solver)
    qp.update(**arm.values(30))
    sol = qp.solve(solver)
    assert "program" not in sol.__dict__  # built only when read
    program_then = qp.compile(replay=False)
    dq, J0 = qp.variables["dq"], qp.parameters["J0"]
    expr = J0 @ dq
    want = J0.value @ sol.x
    for k in range(31, 34):
        qp.update(**arm.values(k))
        qp.solve(solver)
    _close(sol.value(expr), want, EXACT, "J0 dq at the solve's J0")
    for name in ("P", "q", "lb", "ub"):
        a, b = getattr(sol.program, name), getattr(program_then, name)
        _close(a.toarray() if hasattr(a, "toarray") else a, b.toarray() if hasattr(b, "toarray") else b, EXACT, name)
    for a in (sol.x, sol.y, sol.z):
        assert not a.flags.writeable
    back = pickle.loads(pickle.dumps(sol))
    np.testing.assert_array_equal(back.x, sol.x)
    assert back.residuals == sol.residuals and back.program.n == sol.program.n
    assert back[dq].shape == (7,)


def test_the_plan_is_not_used_where_the_call_asks_for_something_else(rng):
    arm = Arm(rng)
    qp = arm.build()
    plan = _warm(qp, arm, "daqp")
    twin = arm.build()
    v = arm.values(40)
    qp.update(**v)
    twin.update(**v)
    ref = twin.solve("daqp", warm_start=False)
    runs = plan._loop.runs
    for kwargs in ({"warm_start": False}, {"initial": np.zeros(7)}, {"primal_tol": 1e-9}):
        _same_answer(qp.solve("daqp", **kwargs), ref, EXACT)
    assert plan._loop.runs == runs
    out = []
    thread = threading.Thread(target=lambda: out.append(qp.solve("daqp")))
    thread.start()
    thread.join()
    _same_answer(out[0], ref, EXACT)
    assert plan._loop.runs == runs  # another thread takes the general path: the plan's buffers are one thread's
    _same_answer(qp.solve("daqp"), ref, EXACT)
    assert plan._loop.runs == runs + 1


def test_a_value_set_directly_on_a_parameter_is_seen(rng):
    arm = Arm(rng)
    qp, twin = arm.build(), arm.build()
    _warm(qp, arm, "daqp")
    v = arm.values(60)
    qp.update(**v)
    qp.parameters["ydot2"].value = 3 * np.ones(7)  # after a loop update, outside qp.update
    twin.update(**dict(v, ydot2=3 * np.ones(7)))
    _same_answer(qp.solve("daqp"), twin.solve("daqp", warm_start=False), EXACT)
    qp.update(**v)
    qp.update(ydot0=np.ones(3))  # two updates between solves
    twin.update(**dict(v, ydot0=np.ones(3)))
    _same_answer(qp.solve("daqp"), twin.solve("daqp", warm_start=False), EXACT)


def test_a_change_of_structure_retires_the_plan(rng):
    arm = Arm(rng)
    qp, twin = arm.build(), arm.build()
    plan = _warm(qp, arm, "daqp")
    for p in (qp, twin):
        dq = p.variables["dq"]
        p.subject_to(dq[0] + dq[1] <= 0.05, name="extra")
    for k in range(PLAN_AFTER + 3):
        v = arm.values(70 + k)
        qp.update(**v)
        twin.update(**v)
        sol, ref = qp.solve("daqp"), twin.solve("daqp", warm_start=False)
        _same_answer(sol, ref, EXACT)
        assert sol.dual("extra").shape == ()
    assert qp._resolve.plan is not None and qp._resolve.plan is not plan


def test_a_problem_with_a_plan_deep_copies(rng):
    arm = Arm(rng)
    qp = arm.build()
    _warm(qp, arm, "daqp")
    for other in (copy.deepcopy(qp),):
        assert other._resolve.plan is None
        v = arm.values(80)
        other.update(**v)
        qp.update(**v)
        _same_answer(other.solve("daqp"), qp.solve("daqp"), EXACT)
        other.update(**arm.values(81))  # the copy's parameters are its own
        assert not np.array_equal(other.parameters["J0"].value, qp.parameters["J0"].value)

"""The certified active-set solve and the constrained-LQ / MPC problem kinds, against independent ground truths:
planted KKT points, one-dimensional clamps in exact rationals, the Riccati policy where no limit binds."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol.exceptions import ProblemFileError
from qpcontrol.problem_files import build_case, load_problem, load_text
from qpcontrol.problem_files.active_set import CertificationFailed, certified_solve
from qpcontrol.problem_files.kinds_qp import planted_qp
from qpcontrol.program import QuadraticProgram
from qpcontrol.tolerances import EXACT, HIGH

ROOT = Path(__file__).resolve().parents[2]


def _qp(P, q, C=None, l=None, u=None, lb=None, ub=None):
    n = len(q)
    C = np.zeros((0, n)) if C is None else np.asarray(C, float)
    return QuadraticProgram(P=sp.csc_matrix(np.asarray(P, float)), q=np.asarray(q, float), C=sp.csc_matrix(C),
                            l=np.asarray([] if l is None else l, float), u=np.asarray([] if u is None else u, float),
                            lb=np.full(n, -np.inf) if lb is None else np.asarray(lb, float),
                            ub=np.full(n, np.inf) if ub is None else np.asarray(ub, float),
                            variables={"x": np.arange(n)}, constraints={})


def test_a_clamped_quadratic_in_exact_rationals():
    # min (x0 - 3)^2 + (x1 + 1/2)^2 s.t. x0 <= 1, x0 + x1 >= 1: the optimum by hand is x = (1, 0)
    # (x1 = -1/2 would give x0 + x1 = 1/2 < 1; on x0 + x1 = 1 with x0 <= 1: x0 = 1, x1 = 0, multipliers of the right sign)
    cert = certified_solve(_qp(2 * np.eye(2), [-6.0, 1.0], C=[[1.0, 1.0]], l=[1.0], u=[np.inf], ub=[1.0, np.inf]),
                           seeds=())
    assert cert.x == pytest.approx([1.0, 0.0], abs=EXACT.atol)
    f = (Fraction(1) - 3) ** 2 + (Fraction(0) + Fraction(1, 2)) ** 2 - 9 - Fraction(1, 4)  # without the constants
    assert cert.objective == pytest.approx(float(f), abs=EXACT.atol) and cert.unique
    assert set(cert.active) == {"row 0 lower", "x[0] upper"}


@pytest.mark.parametrize("seed", range(8))
def test_planted_optima_are_recovered_without_any_solver(seed):
    d = planted_qp({"n": 8, "equalities": 2, "inequalities": 6, "bounds": True, "cond": 100.0},
                   np.random.default_rng(seed))
    prog = _qp(d["P"], d["q"], d["C"], d["l"], d["u"], d["lb"], d["ub"])
    cert = certified_solve(prog, seeds=())  # no solver proposes a working set here
    assert cert.x == pytest.approx(d["planted_x"], abs=EXACT.atol * 100)  # cond(P) = 100
    assert cert.residual <= EXACT.rtol and cert.unique


def test_a_flat_direction_is_not_unique_and_infeasible_fails():
    cert = certified_solve(_qp(np.diag([2.0, 0.0]), [-2.0, 0.0], lb=[-1.0, -1.0], ub=[1.0, 1.0]), seeds=())
    assert cert.x[0] == pytest.approx(1.0) and not cert.unique
    with pytest.raises(CertificationFailed):
        certified_solve(_qp(np.eye(1), [0.0], C=[[1.0], [1.0]], l=[1.0, -np.inf], u=[np.inf, 0.0]), seeds=())


SCALAR = """kind = "constrained_lq"
[data]
T = 1
A = [[1.0]]
B = [[0.5]]
R = [[1.0]]
H = 0.25
x0 = [2.0]
[data.limits]
u_min = [{lo}]
"""


@pytest.mark.parametrize("lo", [-10.0, -1.0])
def test_one_step_lq_is_the_clamped_riccati_input(lo):
    """T = 1, x1 = x0 + u/2: J = x0^2 + x1^2 + u^2/4 is a parabola in u; its minimiser clamped to u >= lo."""
    x0, b, H = Fraction(2), Fraction(1, 2), Fraction(1, 4)
    u_free = -(b * x0) / (H + b * b)  # d/du [(x0 + b u)^2 + H u^2] = 0
    u = max(u_free, Fraction(lo))
    case = build_case(load_text(SCALAR.format(lo=lo), "scalar.toml"))
    assert case.reference["u"].ravel() == pytest.approx([float(u)], abs=EXACT.atol)
    J = x0 ** 2 + (x0 + b * u) ** 2 + H * u ** 2
    assert case.objective == pytest.approx(float(J), abs=EXACT.atol)
    assert case.closed_form.startswith("Riccati rollout") == (u == u_free)


def test_mpc_without_binding_limits_applies_the_riccati_policy():
    from qpcontrol import riccati, rollout
    from qpcontrol.problem_files.kinds_lq import lq_problem
    from qpcontrol.problem_files.load import resolve_data
    from qpcontrol.problem_files.kinds import get_kind

    text = (ROOT / "problems" / "constrained" / "mpc_double_integrator.toml").read_text()
    text = text.replace("u_min = [-1.5]", "u_min = [-100.0]").replace("u_max = [1.5]", "u_max = [100.0]")
    text = text.replace("x_min = [-10.0, -0.8]", "x_min = [-10.0, -10.0]").replace("x_max = [10.0, 0.8]",
                                                                                   "x_max = [10.0, 10.0]")
    text = text.replace("steps = 30\nhorizon = 15", "steps = 1\nhorizon = 44")
    spec = load_text(text, "mpc.toml")
    case = build_case(spec)
    p = lq_problem(resolve_data(get_kind("mpc", "x"), "mpc.toml", spec.raw_data, None), noise=False)
    traj = rollout(p, [0.0, 0.0], riccati(p))
    assert case.reference["u"][0] == pytest.approx(traj.u[0], abs=EXACT.atol)  # eq. (24) at t = 0
    values = case.extras["runner"]("daqp")
    assert values["u"] == pytest.approx(case.reference["u"], abs=HIGH.atol)


def test_mpc_reference_loop_matches_a_solver_loop_where_limits_bind():
    case = build_case(load_problem(ROOT / "problems" / "constrained" / "mpc_double_integrator.toml"))
    u = case.reference["u"]
    assert np.isclose(np.abs(u).max(), 1.5)  # the input limit binds somewhere
    assert np.abs(case.reference["x"][:, 1]).max() == pytest.approx(0.8, abs=1e-9)  # and the speed limit
    values = case.extras["runner"]("clarabel")
    assert values["u"] == pytest.approx(u, abs=10 * HIGH.atol)


def test_mpc_horizon_beyond_the_data_is_refused_naming_the_key():
    text = (ROOT / "problems" / "constrained" / "mpc_double_integrator.toml").read_text().replace("T = 44", "T = 40")
    with pytest.raises(ProblemFileError, match=r"bad\.toml: data\.steps: steps \+ horizon - 1 = 44 exceeds"):
        build_case(load_text(text, "bad.toml"))


def test_a_degenerate_vertex_is_certified_by_its_point():
    # min (x0 - 1)^2 + (x1 - 1)^2 s.t. x0 <= 0, x1 <= 0, x0 + x1 <= 0: three atoms active at the minimiser (0, 0)
    # in two dimensions (no linear independence). By hand: the projection of (1, 1) onto the negative quadrant is 0,
    # with multipliers (2, 2, 0) or any (2 - t, 2 - t, t), 0 <= t <= 2; a feasible point off it is refused.
    from qpcontrol.problem_files.active_set import certify_point

    prog = _qp(2 * np.eye(2), [-2.0, -2.0], C=[[1.0, 1.0]], l=[-np.inf], u=[0.0], ub=[0.0, 0.0])
    cert = certify_point(prog, np.zeros(2))
    assert cert.residual <= EXACT.rtol and cert.unique
    assert set(cert.active) == {"row 0 upper", "x[0] upper", "x[1] upper"}
    assert cert.objective == pytest.approx(0.0, abs=EXACT.atol)  # 1/2 x'Px + q'x at 0
    with pytest.raises(CertificationFailed):
        certify_point(prog, np.array([-0.1, 0.0]))  # feasible, not stationary
    with pytest.raises(CertificationFailed):
        certify_point(prog, np.array([0.1, -0.2]))  # infeasible (x0 > 0)


def test_the_level_qps_whose_working_set_cycles_are_certified():
    """A strict-priority level with limits (dependent rows at the minimiser): certified, and its KKT conditions hold
    by the independent test of test_testset."""
    from qpcontrol.benchmark.testset import plan

    from .test_testset import kkt_residual

    p = next(p for p in plan("full", ("hier_level",)) if p.name == "hier_level/planar3_limits_level1")
    m = p.make()
    with pytest.raises(CertificationFailed):  # the working-set iteration alone cycles here
        certified_solve(m.program, seeds=())
    x = m.x_ref if m.x_ref is not None else certified_solve(m.program).x
    assert kkt_residual(m.program, x) <= HIGH.rtol


def test_a_large_cost_does_not_make_an_infeasible_point_feasible():
    # min 1e8 (x0^2 + x1^2) s.t. x0 >= 1: x = (0.999, 0) breaks the bound by 1e-3, whatever the cost's scale
    from qpcontrol.problem_files.active_set import certify_point

    prog = _qp(2e8 * np.eye(2), [0.0, 0.0], lb=[1.0, -np.inf])
    with pytest.raises(CertificationFailed):
        certify_point(prog, np.array([0.999, 0.0]))
    assert certify_point(prog, np.array([1.0, 0.0])).unique


def test_a_weakly_active_bound_does_not_make_the_minimiser_unique():
    # min (x0 - 1)^2 s.t. x0 <= 0, x1 >= -1: at (0, 0) every (0, t), -1 <= t, is optimal too (x1 is free in the cost);
    # the bound x1 >= -1 is not active; and at (0, -1) it is active with multiplier 0: not unique either
    from qpcontrol.problem_files.active_set import certify_point

    prog = _qp(np.diag([2.0, 0.0]), [-2.0, 0.0], lb=[-np.inf, -1.0], ub=[0.0, np.inf])
    assert not certify_point(prog, np.array([0.0, 0.0])).unique
    assert not certify_point(prog, np.array([0.0, -1.0])).unique

"""Solver settings: unknown names and bad values are input errors; iteration limits are reported as such."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, InputError, Status, available_solvers, between, sqnorm

_INSTALLED = {s.name for s in available_solvers()}


def _qp(rng=None):
    rng = rng or np.random.default_rng(7)
    n = 30
    M = rng.standard_normal((n, n))
    qp = QP()
    x = qp.variable("x", n)
    qp.minimize(sqnorm(M.T @ x + rng.standard_normal(n)) + sqnorm(x))
    qp.subject_to(rng.standard_normal((40, n)) @ x <= 0.1 * rng.random(40))
    return qp, x


UNKNOWN = [("osqp", {"eps_absolute": 1e-8}), ("piqp", {"eps_absolute": 1e-8}), ("highs", {"primal_tol": 1e-8}),
           ("clarabel", {"tol_gap": 1e-8}), ("daqp", {"tol": 1e-8}), ("proxqp", {"eps": 1e-8}),
           ("scs", {"eps": 1e-8}), ("quadprog", {"tol": 1e-8}), ("casadi:qpoases", {"print_level": 0}),
           ("casadi:osqp", {"polish_refine": 3}), ("casadi:ipopt", {"ipopt.tolerance": 1e-8})]


@pytest.mark.parametrize("solver,option", [pytest.param(s, o, id=s) for s, o in UNKNOWN if s in _INSTALLED])
def test_unknown_option_is_an_input_error_naming_it(solver, option):
    qp, x = _qp()
    name = next(iter(option)).split(".")[-1]
    with pytest.raises(InputError, match=name):
        qp.solve(solver, **option)
    assert qp.solve(solver).is_optimal  # nothing was left half-configured


@pytest.mark.parametrize("solver,option,word", [("osqp", {"eps_abs": -1.0}, "'eps_abs' is a tolerance or a count and must be >= 0"),
                                                ("osqp", {"max_iter": 0}, "max_iter must be positive"),
                                                ("osqp", {"eps_abs": "tight"}, "incompatible")])
def test_bad_option_value_is_an_input_error_with_the_reason(solver, option, word):
    qp, _ = _qp()
    with pytest.raises(InputError, match=word):
        qp.solve(solver, **option)


LIMITS = [("osqp", {"max_iter": 1}), ("clarabel", {"max_iter": 1}), ("proxqp", {"max_iter": 1}),
          ("piqp", {"max_iter": 1}), ("scs", {"max_iters": 2}), ("daqp", {"iter_limit": 1}),
          ("casadi:qpoases", {"nWSR": 1}), ("casadi:osqp", {"osqp": {"max_iter": 1}}),
          ("casadi:proxqp", {"proxqp": {"max_iter": 1}}), ("casadi:ipopt", {"ipopt.max_iter": 1})]


@pytest.mark.parametrize("solver,option", [pytest.param(s, o, id=s) for s, o in LIMITS if s in _INSTALLED])
def test_iteration_limit_is_reported_as_max_iter(solver, option):
    qp, x = _qp()
    sol = qp.solve(solver, warm_start=False, **option)
    assert sol.status == Status.MAX_ITER, (sol.status, sol.raw_status, sol.message)
    assert sol.x is None and np.isnan(sol.objective)
    assert qp.solve(solver, warm_start=False).is_optimal


def test_every_solver_refuses_an_unknown_option_with_and_without_constraints():
    """A misspelt option was dropped silently where a backend ignores unknown settings (kkt; clarabel and scs
    on a program without constraints, through qpsolvers' unconstrained path)."""
    for info in available_solvers():
        for constrained in (False, True):
            if constrained and not info.can("inequality"):
                continue
            qp = QP()
            x = qp.variable("x", 2)
            qp.minimize(sqnorm(x - 1.0))
            if constrained:
                qp.subject_to(between(-5.0, x, 5.0))
            with pytest.raises(InputError, match="bogus_option_xyz"):
                qp.solve(info.name, bogus_option_xyz=3)


@pytest.mark.parametrize("option, word", [
    ({"eps_abs": float("nan")}, "'eps_abs' must be a number; got NaN"),
    ({"eps_rel": float("nan")}, "'eps_rel' must be a number; got NaN"),
    ({"alpha": float("nan")}, "'alpha' must be a number; got NaN"),
    ({"rho": float("nan")}, "'rho' must be a number; got NaN"),  # was reported optimal
    ({"rho": float("inf")}, "'rho' must be finite; got inf"),
    ({"time_limit": -1.0}, "'time_limit' is a tolerance or a count and must be >= 0"),
])
def test_nan_inf_and_negative_osqp_settings_are_refused_as_for_the_other_solvers(option, word):
    """eps_abs, eps_rel or alpha NaN ran to max_iter; rho = nan reported optimal (clarabel, piqp, proxqp, daqp
    and scs all refuse NaN)."""
    qp, x = _qp()
    with pytest.raises(InputError, match=word):
        qp.solve("osqp", **option)
    assert qp.solve("osqp").is_optimal  # nothing was left half-configured


@pytest.mark.skipif("highs" not in _INSTALLED, reason="highs is not installed")
def test_an_unknown_highs_option_prints_nothing_on_fd_1(capfd):
    """HiGHS' C++ reported `getOptionIndex: Option "foo" is unknown` on fd 1 before our InputError."""
    qp, _ = _qp()
    with pytest.raises(InputError, match="unknown HiGHS option.*'foo'"):
        qp.solve("highs", foo=1)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


#: every backend with a time limit of its own (piqp, proxqp and the other casadi plugins here have none)
TIME_LIMITS = [("osqp", {"time_limit": 1e-9}), ("clarabel", {"time_limit": 1e-9}), ("highs", {"time_limit": 1e-9}),
               ("scs", {"time_limit_secs": 1e-9}), ("casadi:highs", {"highs": {"time_limit": 1e-9}}),
               ("casadi:ipopt", {"ipopt.max_cpu_time": 1e-9}), ("casadi:ipopt", {"ipopt.max_wall_time": 1e-9})]


@pytest.mark.parametrize("solver,option", [pytest.param(s, o, id=f"{s}-{next(iter(o))}") for s, o in TIME_LIMITS
                                           if s in _INSTALLED])
def test_a_time_limit_is_reported_as_its_own_status(solver, option):
    """RELIABILITY section 3b keeps MAX_ITER / TIME_LIMIT / NUMERICAL apart; the backends said max_iter (osqp,
    casadi:ipopt, casadi:highs), solver_error (clarabel 'MaxTime', highs 'not found') or inaccurate (scs)."""
    from qpcontrol import SolverFailed

    qp, x = _qp()
    sol = qp.solve(solver, warm_start=False, **option)
    assert sol.status == Status.TIME_LIMIT and sol.status == "time_limit", (sol.status, sol.raw_status, sol.message)
    assert sol.x is None and np.isnan(sol.objective)
    with pytest.raises(SolverFailed, match="time_limit") as info:
        sol[x]
    assert info.value.status == "time_limit"
    assert qp.solve(solver, warm_start=False).is_optimal

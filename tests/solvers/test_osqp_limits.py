"""OSQP at its limits: a stop at ``time_limit`` or ``max_iter`` returns within its budget, and a re-solve whose
matrix update OSQP refuses is the fresh solve's verdict, not a saddle point.

Ground truth: the work done, counted by spies on OSQP's calls and on the LP classification (never wall time);
the budget arithmetic from OSQP's own ``run_time``; the minimiser ``-P^{-1} q`` by numpy (an interior optimum);
infeasibility by construction (``x_1 + x_2 >= 1`` and ``<= 0``).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from qpcontrol import QP, NonConvexError, Status, build_lq_qp, solvers, sqnorm
from qpcontrol.program import QuadraticProgram
from qpcontrol.solvers import CLASSIFY_MAX_SIZE, osqp_
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import MID

from ..laws.lqg.problems import random_problem


@pytest.fixture
def osqp_calls(monkeypatch):
    """Each ``OSQP.solve``'s result and each ``OSQP.update_settings``' keywords after the first solve, in order
    (``setup`` calls ``update_settings`` itself)."""
    seen: dict[str, list] = {"solve": [], "update_settings": []}
    solve, update_settings = osqp.OSQP.solve, osqp.OSQP.update_settings

    def spy_solve(self, raise_error=None):
        res = solve(self, raise_error=raise_error)
        seen["solve"].append(res)
        return res

    def spy_settings(self, **kw):
        if seen["solve"]:
            seen["update_settings"].append(kw)
        return update_settings(self, **kw)

    monkeypatch.setattr(osqp.OSQP, "solve", spy_solve)
    monkeypatch.setattr(osqp.OSQP, "update_settings", spy_settings)
    return seen


def _large_lq(rng):
    """The equality-only LQ QP at T = 200: 3212 variables, 2412 rows, beyond CLASSIFY_MAX_SIZE (the staged route)."""
    prog = build_lq_qp(random_problem(rng, n=12, m=4, T=200), rng.standard_normal(12)).compile()
    assert prog.n + prog.m > CLASSIFY_MAX_SIZE and not prog.has_inequalities
    return prog


def test_a_time_limit_on_a_large_qp_runs_no_lp_check_and_no_second_stage(rng, lp_calls, osqp_calls):
    prog = _large_lq(rng)
    sol = solvers.solve(prog, "osqp", settings={"time_limit": 1e-9})
    assert sol.status == Status.TIME_LIMIT and sol.x is None, (sol.status, sol.message)
    assert lp_calls == []  # the budget is spent: no LP classification
    assert len(osqp_calls["solve"]) == 1 and osqp_calls["update_settings"] == []  # the staged second ADMM did not run
    assert sol.iterations == osqp_calls["solve"][0].info.iter
    assert "not classified" in sol.message and "time limit" in sol.message


def test_an_iteration_limit_on_a_large_qp_is_not_classified_and_says_so(rng, lp_calls, osqp_calls):
    prog = _large_lq(rng)
    sol = solvers.solve(prog, "osqp", settings={"max_iter": 3})
    assert sol.status == Status.MAX_ITER and sol.x is None, (sol.status, sol.message)
    assert lp_calls == []
    assert len(osqp_calls["solve"]) == 1 and sol.iterations <= 3  # the second stage got none: 3 in all, not 6
    assert "not classified" in sol.message and str(CLASSIFY_MAX_SIZE) in sol.message
    assert str(prog.n + prog.m) in sol.message


def test_an_iteration_limit_on_a_small_infeasible_qp_is_still_classified(lp_calls):
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(x[0] + x[1] >= 1.0, name="above")
    qp.subject_to(x[0] + x[1] <= 0.0, name="below")  # infeasible by construction, and no row contradicts itself
    prog = qp.compile()
    assert prog.n + prog.m <= CLASSIFY_MAX_SIZE
    sol = solvers.solve(prog, "osqp", settings={"max_iter": 1})
    assert sol.status == Status.INFEASIBLE, (sol.status, sol.message)
    assert lp_calls[:1] == ["is_feasible"]


def test_the_second_stage_runs_on_what_the_first_left(rng, monkeypatch, osqp_calls):
    P, q = random_spd(rng, 6), rng.standard_normal(6)
    C, b = rng.standard_normal((3, 6)), rng.standard_normal(3)
    qp = QP()
    x = qp.variable("x", 6)
    qp.minimize(0.5 * sqnorm(x, P) + q @ x)
    qp.subject_to(C @ x == b, name="rows")
    monkeypatch.setattr(osqp_, "accepted", lambda res, rtol=None: False)  # the polish is refused: stage two runs
    sol = qp.solve("osqp", max_iter=5000, time_limit=10.0)
    first, second = osqp_calls["solve"]
    stage, restore = osqp_calls["update_settings"]
    assert stage["max_iter"] == 5000 - first.info.iter and sol.iterations <= 5000
    assert 0 < stage["time_limit"] <= 10.0 - first.info.run_time
    assert restore["max_iter"] == 5000 and restore["time_limit"] == 10.0  # the session's settings are back
    assert sol.session["solver"].settings.max_iter == 5000


def test_a_spent_budget_leaves_the_second_stage_one_iteration_and_the_smallest_time():
    res = SimpleNamespace(info=SimpleNamespace(run_time=0.25, iter=40))
    assert osqp_._left(res, {"max_iter": 40, "time_limit": 0.2}, since=0.0) == {"max_iter": 1,
                                                                                 "time_limit": osqp_._SPENT}
    left = osqp_._left(res, {"max_iter": 100, "time_limit": 1.0}, since=0.25)  # binary fractions: exact
    assert left == {"max_iter": 60, "time_limit": 0.5}


def _program(P, convexity="check"):
    """``min x'Px/2 + x_1`` s.t. ``-1 <= x_1 + x_2 <= 1`` (the reviewer's r11 program)."""
    return QuadraticProgram(P=sp.csc_matrix(np.array(P, dtype=float)), q=np.array([1.0, 0.0]), r=0.0,
                            C=sp.csc_matrix(np.ones((1, 2))), l=np.array([-1.0]), u=np.array([1.0]),
                            lb=np.full(2, -np.inf), ub=np.full(2, np.inf), variables={"x": np.arange(2)},
                            constraints={}, convexity=convexity)


def test_a_refused_matrix_update_is_the_fresh_solves_non_convex_error(capfd):
    convex = [[2.0, 0.5], [0.5, 1.0]]
    first = solvers.solve(_program(convex), "osqp")
    assert first.is_optimal
    indefinite = _program([[2.0, 0.5], [0.5, -1.0]], "trust")  # the same pattern, a saddle at the stationary point
    for _ in range(2):  # the refused session is never reused: the second try is refused as well, not "optimal"
        with pytest.raises(NonConvexError, match="not positive semidefinite"):
            solvers.solve(indefinite, "osqp", session=first.session)
    with pytest.raises(NonConvexError, match="not positive semidefinite"):
        solvers.solve(indefinite, "osqp")  # the fresh solve's verdict, the same
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # OSQP's "ERROR in osqp_update_data_mat" line was captured
    # the optimum is interior (|x_1 + x_2| < 1): -P^{-1} q
    expected = -np.linalg.solve(np.array(convex), np.array([1.0, 0.0]))
    again = solvers.solve(_program(convex), "osqp", session=first.session)
    fresh = solvers.solve(_program(convex), "osqp")
    for sol in (again, fresh):
        assert sol.is_optimal, sol.message
        np.testing.assert_allclose(sol.x, expected, rtol=MID.rtol, atol=MID.atol)
    assert again.session["solver"] is not first.session["solver"]  # set up afresh

"""A backend's certificate of infeasibility or unboundedness is checked by us, and only a proof is reported.

Ground truth: programs built by hand whose certificate is written down here (a Farkas vector ``y`` with
``C'y + z = 0`` and its support value worked out on paper, a ray ``d`` with ``P d = 0``, ``q'd < 0``); feasible
points evaluated by numpy where a near-certificate must be refused; the work done counted by spies on the LP
checks (never wall time).
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import Status, solvers
from qpcontrol.program import QuadraticProgram
from qpcontrol.solvers import CLASSIFY_LP_MAX_SIZE, classify
from qpcontrol.solvers.base import RawResult
from qpcontrol.solvers.certificates import farkas, infeasibility_certificate, ray_certificate
from qpcontrol.solvers.classify import is_ray

INF = np.inf


def _program(P, q, C, l, u, lb=None, ub=None) -> QuadraticProgram:
    q = np.asarray(q, dtype=float)
    n = q.size
    return QuadraticProgram(P=sp.csc_matrix(P), q=q, r=0.0, C=sp.csc_matrix(C), l=np.asarray(l, dtype=float),
                            u=np.asarray(u, dtype=float), lb=np.full(n, -INF) if lb is None else np.asarray(lb, float),
                            ub=np.full(n, INF) if ub is None else np.asarray(ub, float),
                            variables={"x": np.arange(n)}, constraints={})


def _two_sided(n=2) -> QuadraticProgram:
    """``x_1 + x_2 >= 1`` and ``x_1 + x_2 <= 0``: ``y = (-1, 1)`` gives ``C'y = 0``, support ``-1*1 + 1*0 = -1``."""
    C = np.zeros((2, n))
    C[:, :2] = 1.0
    return _program(sp.identity(n), np.zeros(n), C, [1.0, -INF], [INF, 0.0])


def test_a_farkas_vector_written_by_hand_proves_infeasibility_exactly():
    cert = farkas(_two_sided(), np.array([-1.0, 1.0]))
    assert cert is not None and cert.sigma == -1.0 and cert.r1 == 0.0 and cert.radius == INF
    # the opposite sign asks for the sides that are infinite (y_1 > 0 needs u_1, y_2 < 0 needs l_2): no proof
    assert farkas(_two_sided(), np.array([1.0, -1.0])) is None


def test_a_farkas_vector_whose_bound_part_is_carried_by_finite_bounds():
    # 0 <= x <= 1 and x_1 + x_2 >= 3: y = -1, z = -C'y = (1, 1) on the upper bounds, support -3 + 1 + 1 = -1
    prog = _program(sp.identity(2), np.zeros(2), np.ones((1, 2)), [3.0], [INF], lb=[0.0, 0.0], ub=[1.0, 1.0])
    cert = farkas(prog, np.array([-1.0]))
    assert cert is not None and cert.sigma == -1.0 and cert.r1 == 0.0
    # the same rows with the upper bounds gone: x = (3, 0) is feasible, and no y proves otherwise
    free = _program(sp.identity(2), np.zeros(2), np.ones((1, 2)), [3.0], [INF], lb=[0.0, 0.0])
    assert free.C @ np.array([3.0, 0.0]) >= free.l
    assert farkas(free, np.array([-1.0])) is None


def test_a_near_certificate_of_a_nearly_singular_but_feasible_system_is_refused():
    # rows (1, 0, 0) and (1, 1e-12, 0) with both sides (0, 1): feasible at x = (0, 1e12, 0)
    C = np.array([[1.0, 0.0, 0.0], [1.0, 1e-12, 0.0]])
    prog = _program(sp.identity(3), np.zeros(3), C, [0.0, 1.0], [0.0, 1.0])
    x = np.array([0.0, 1e12, 0.0])
    np.testing.assert_allclose(C @ x, [0.0, 1.0], rtol=0, atol=1e-3)
    for y in ([1.0, -1.0], [-1.0, 1.0]):  # C'y = (0, -+1e-12, 0): the residual is its only term, not round-off
        assert farkas(prog, np.array(y)) is None


def test_a_backends_inexact_farkas_vector_is_refined_and_a_feasible_programs_is_not():
    # OSQP's certificate of _two_sided is (-1, 0.99999932): C'y = 7e-7, beyond tau of its terms; least squares
    # on its support makes C'y vanish, and the support value stays -1 + O(1e-6)
    cert = farkas(_two_sided(), np.array([-1.0, 1.0 - 6.8e-7]))
    assert cert is not None and "refined" in cert.source and cert.sigma == pytest.approx(-1.0, rel=1e-5)
    # x_1 + x_2 >= 1, x_1 + (1 + 1e-6) x_2 <= 0 is feasible at (2e6 + 1, -2e6): the same y proves nothing
    near = _program(sp.identity(2), np.zeros(2), [[1.0, 1.0], [1.0, 1.0 + 1e-6]], [1.0, -INF], [INF, 0.0])
    np.testing.assert_allclose(near.C @ np.array([2e6 + 1.0, -2e6]), [1.0, -1.0], rtol=0, atol=1e-8)
    assert farkas(near, np.array([-1.0, 1.0])) is None


def test_a_ray_written_by_hand_passes_and_its_mutations_fail():
    # min (x_1 - x_2)^2 - x_1 - x_2 s.t. x_1 - x_2 <= 5: d = (1, 1) has P d = 0, q'd = -2, C d = 0
    P = np.array([[2.0, -2.0], [-2.0, 2.0]])
    prog = _program(P, [-1.0, -1.0], [[1.0, -1.0]], [-INF], [5.0])
    assert is_ray(prog, np.array([1.0, 1.0]))
    assert not is_ray(prog, np.array([-1.0, -1.0]))  # ascent
    assert not is_ray(prog, np.array([1.0, 0.0]))  # curvature d'Pd = 2
    assert not is_ray(prog, np.array([1.0, 1.0 - 1e-6]))  # d'Pd = 2e-12 against |d|'|P||d| = 8: above round-off
    capped = _program(P, [-1.0, -1.0], [[1.0, -1.0], [1.0, 0.0]], [-INF, -INF], [5.0, 7.0])  # and x_1 <= 7
    assert not is_ray(capped, np.array([1.0, 1.0]))
    boxed = _program(P, [-1.0, -1.0], [[1.0, -1.0]], [-INF], [5.0], ub=[INF, 3.0])  # x_2 <= 3: d_2 is cut to 0
    assert not is_ray(boxed, np.array([1.0, 1.0]))


def test_a_tiny_curvature_is_not_a_ray_at_any_scale():
    prog = _program(sp.csc_matrix([[2e-10]]), [-1.0], np.zeros((0, 1)), [], [])  # bounded: minimiser 5e9
    assert not is_ray(prog, np.array([1.0]))
    assert is_ray(_program(sp.csc_matrix((1, 1)), [-1.0], np.zeros((0, 1)), [], []), np.array([1.0]))


def _raw(status, x=None, y=None, certificate=None):
    extras = {} if certificate is None else {"certificate": np.asarray(certificate, dtype=float)}
    return RawResult(status=status, x=x, y=y, z=None, raw_status=status, extras=extras)


def test_the_candidates_are_osqps_certificate_and_the_multipliers_in_either_sign():
    prog = _two_sided()
    # OSQP's prim_inf_cert covers [C; E]: the first m entries are the rows'
    assert infeasibility_certificate(prog, _raw("infeasible", certificate=[-2.0, 2.0, 0.0, 0.0])).source == \
        "the solver's certificate"
    assert infeasibility_certificate(prog, _raw("failed", y=np.array([3.0, -3.0]))).source == "the solver's y"
    assert infeasibility_certificate(prog, _raw("infeasible", y=np.array([1.0, 1.0]))) is None
    P = np.array([[2.0, -2.0], [-2.0, 2.0]])
    unb = _program(P, [-1.0, -1.0], [[1.0, -1.0]], [-INF], [5.0])
    assert ray_certificate(unb, _raw("unbounded", certificate=[-1.0, -1.0])) == "the solver's certificate"
    assert ray_certificate(unb, _raw("optimal", x=np.array([4e7, 4e7]))) == "the solver's x"
    assert ray_certificate(unb, _raw("unbounded", x=np.array([1.0, 0.0]))) is None


def _huge_two_sided() -> QuadraticProgram:
    """``_two_sided`` with enough free variables beside it to exceed ``CLASSIFY_LP_MAX_SIZE``."""
    return _two_sided(CLASSIFY_LP_MAX_SIZE + 1)


def test_osqps_certificate_classifies_a_large_infeasible_program_without_any_lp(lp_calls):
    prog = _huge_two_sided()
    sol = solvers.solve(prog, "osqp")
    assert sol.status == Status.INFEASIBLE and sol.x is None, (sol.status, sol.message)
    assert lp_calls == []
    assert "Farkas certificate" in sol.message and "checked by us" in sol.message


def test_an_unverified_infeasible_claim_beyond_the_lp_size_is_a_solver_error_and_says_why(lp_calls, monkeypatch):
    prog = _huge_two_sided()
    from qpcontrol.solvers import osqp_

    real = osqp_.solve

    def wrong_certificate(*args, **kw):
        raw = real(*args, **kw)
        raw.extras["certificate"] = np.ones(prog.m)  # no Farkas vector: C'y = (2, 2, 0, ...)
        raw.y = None
        return raw

    monkeypatch.setattr(osqp_, "solve", wrong_certificate)
    sol = solvers.solve(prog, "osqp")
    assert sol.status == Status.SOLVER_ERROR, (sol.status, sol.message)
    assert lp_calls == []
    assert "not verified, so not reported as infeasible" in sol.message
    assert str(CLASSIFY_LP_MAX_SIZE) in sol.message and str(prog.n + prog.m) in sol.message


def _ray_program(side: float, n: int = 2) -> QuadraticProgram:
    """``min (x_1 - x_2)^2 - x_1 - x_2`` (plus ``x_j^2`` for ``j > 2``) s.t. ``x_1 - x_2 <= side``: ray ``(1, 1, 0...)``."""
    P = sp.block_diag([np.array([[2.0, -2.0], [-2.0, 2.0]]), sp.identity(n - 2)], format="csc")
    C = sp.csc_matrix((np.array([1.0, -1.0]), (np.zeros(2, dtype=int), np.arange(2))), shape=(1, n))
    return _program(P, np.r_[-1.0, -1.0, np.zeros(n - 2)], C, [-INF], [side])


def test_a_verified_ray_beside_a_feasible_point_needs_no_lp_at_any_size(lp_calls):
    prog = _ray_program(5.0, CLASSIFY_LP_MAX_SIZE + 1)
    sol = solvers.solve(prog, "osqp")
    assert sol.status == Status.UNBOUNDED and sol.x is None, (sol.status, sol.message)
    assert lp_calls == []
    assert "is a ray of descent and" in sol.message and "is a feasible point (both checked by us)" in sol.message
    # the origin is the fallback point: OSQP's ray (1, 1) without its x
    status, message = solvers._classify_failure(_ray_program(5.0), _raw("unbounded", certificate=[1.0, 1.0]),
                                                Status.SOLVER_ERROR)
    assert status == Status.UNBOUNDED and "the origin clipped into the bounds" in message and lp_calls == []


def test_a_verified_ray_beside_an_infeasible_origin_needs_the_feasibility_lp(lp_calls):
    raw = _raw("unbounded", certificate=[1.0, 1.0])  # no point: the origin violates x_1 - x_2 <= -5
    status, message = solvers._classify_failure(_ray_program(-5.0), raw, Status.SOLVER_ERROR)
    assert status == Status.UNBOUNDED, message
    assert lp_calls == ["is_feasible"]  # the ray LP is not needed: the backend's ray passed our check
    large = _ray_program(-5.0, CLASSIFY_LP_MAX_SIZE + 1)
    raw = _raw("unbounded", certificate=np.r_[1.0, 1.0, np.zeros(large.n - 2)])
    status, message = solvers._classify_failure(large, raw, Status.SOLVER_ERROR)
    assert status == Status.SOLVER_ERROR, message
    assert lp_calls == ["is_feasible"]  # none for the large one
    assert "not verified, so not reported as unbounded" in message and "is a ray of descent" in message
    assert str(large.n + large.m) in message


def test_the_lp_checks_do_not_run_beyond_their_size(lp_calls, monkeypatch):
    monkeypatch.setattr(solvers, "CLASSIFY_LP_MAX_SIZE", 3)
    prog = _two_sided()  # n + m = 4
    raw = _raw("solver_error", y=np.array([1.0, 1.0]))
    status, message = solvers._classify_failure(prog, raw, Status.SOLVER_ERROR)
    assert status == Status.SOLVER_ERROR and lp_calls == []
    assert "not classified" in message and "only up to 3 variables plus rows" in message
    monkeypatch.setattr(solvers, "CLASSIFY_LP_MAX_SIZE", 4)
    status, message = solvers._classify_failure(prog, raw, Status.SOLVER_ERROR)
    assert status == Status.INFEASIBLE and lp_calls == ["is_feasible"], message


def test_each_lp_runs_under_highs_own_time_limit(monkeypatch):
    seen = []
    real = classify.milp

    def spy(*args, options=None, **kw):
        seen.append(options)
        return real(*args, options=options, **kw)

    monkeypatch.setattr(classify, "milp", spy)
    P = np.array([[2.0, -2.0], [-2.0, 2.0]])
    assert classify.has_descent_ray(_program(P, [-1.0, -1.0], [[1.0, -1.0]], [-INF], [5.0])) is True
    assert classify.is_feasible(_two_sided()) is False  # the LP and its phase-1 confirmation
    ray, first, phase1 = [o["time_limit"] for o in seen]
    assert ray == first == classify.LP_TIME_LIMIT
    assert 0.0 < phase1 < classify.LP_TIME_LIMIT  # what the first left


@pytest.mark.parametrize("spent", [1.5, classify.LP_TIME_LIMIT])
def test_the_lp_checks_share_one_time_budget(monkeypatch, spent):
    # a feasible, bounded program whose backend claimed it infeasible: both LPs are needed to refute the claim
    prog = _program(sp.identity(2), np.ones(2), np.ones((1, 2)), [0.0], [1.0])
    clock, calls = [0.0], []
    monkeypatch.setattr(solvers.time, "perf_counter", lambda: clock[0])  # the budget's clock, advanced by hand

    def feasible(p, time_limit):
        calls.append(("is_feasible", time_limit))
        clock[0] += spent
        return True

    def descent(p, time_limit):
        calls.append(("has_descent_ray", time_limit))
        return False

    monkeypatch.setattr(classify, "is_feasible", feasible)
    monkeypatch.setattr(classify, "has_descent_ray", descent)
    status, message = solvers._classify_failure(prog, _raw("infeasible"), Status.SOLVER_ERROR)
    assert status == Status.SOLVER_ERROR
    if spent < classify.LP_TIME_LIMIT:
        assert calls == [("is_feasible", classify.LP_TIME_LIMIT), ("has_descent_ray", classify.LP_TIME_LIMIT - spent)]
        assert "the LP checks found the problem feasible and bounded" in message
    else:
        assert calls == [("is_feasible", classify.LP_TIME_LIMIT)]
        assert "not verified, so not reported as infeasible" in message and "ran out" in message


def test_the_lp_budget_is_what_the_solves_own_time_limit_left():
    raw = RawResult(status="solver_error", x=None, y=None, z=None, raw_status="", setup_time=0.25, solve_time=0.5)
    assert solvers._lp_budget({}, raw) == (classify.LP_TIME_LIMIT, "")
    assert solvers._lp_budget({"time_limit": 100.0}, raw) == (classify.LP_TIME_LIMIT, "")
    seconds, why = solvers._lp_budget({"time_limit": 1.0}, raw)  # binary fractions: exact
    assert seconds == 0.25 and "time limit of 1 s" in why
    assert solvers._lp_budget({"time_limit_secs": 0.5}, raw)[0] == 0.0  # SCS's name; spent


def test_a_solve_whose_time_limit_is_spent_runs_no_lp(lp_calls, monkeypatch):
    from qpcontrol.solvers import osqp_

    def failed(prog, settings, session):  # a backend that failed after its whole budget, without a certificate
        return RawResult(status="solver_error", x=None, y=None, z=None, raw_status="made up", setup_time=0.5,
                         solve_time=0.5)

    monkeypatch.setattr(osqp_, "solve", failed)
    sol = solvers.solve(_two_sided(), "osqp", settings={"time_limit": 1.0})
    assert sol.status == Status.SOLVER_ERROR and lp_calls == []
    assert "no time is left for the LP checks (what the solve's time limit of 1 s left)" in sol.message
    sol = solvers.solve(_two_sided(), "osqp", settings={"time_limit": 2.0})  # 1 s left: the LP decides
    assert sol.status == Status.INFEASIBLE and lp_calls == ["is_feasible"], sol.message

"""The OSQP re-solve after ``qp.update`` (issue 19): only the changed vectors handed over, OSQP's own start
point kept when it is the certified answer, a cold start after a refused one, and the verdict as strict.

Ground truth: the equality-constrained minimiser by one dense KKT solve (numpy), independent of OSQP.
"""

from __future__ import annotations

import numpy as np
import osqp
import pytest

from qpcontrol import QP, Status, build_lq_qp, sqnorm
from qpcontrol import solvers
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import HIGH, MID

from ..laws.lqg.problems import random_problem


def _kkt(prog):
    """The minimiser of the equality-only program ``prog`` (rows ``l = u``, no bounds) by a dense KKT solve."""
    P, C = prog.P.toarray(), prog.C.toarray()
    n, m = P.shape[0], C.shape[0]
    K = np.block([[P, C.T], [C, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-prog.q, prog.l]))[:n]


@pytest.fixture
def calls(monkeypatch):
    """The keyword names of each ``OSQP.update`` and the arguments of each ``OSQP.warm_start``, in order."""
    seen: dict[str, list] = {"update": [], "warm_start": []}
    update, warm = osqp.OSQP.update, osqp.OSQP.warm_start

    def spy_update(self, **kw):
        seen["update"].append(sorted(kw))
        return update(self, **kw)

    def spy_warm(self, x=None, y=None):
        seen["warm_start"].append((None if x is None else np.array(x), None if y is None else np.array(y)))
        return warm(self, x=x, y=y)

    monkeypatch.setattr(osqp.OSQP, "update", spy_update)
    monkeypatch.setattr(osqp.OSQP, "warm_start", spy_warm)
    return seen


def _lq(rng):
    p = random_problem(rng, n=3, m=2, T=6)
    return build_lq_qp(p, np.zeros(3))


def test_a_new_x0_hands_over_the_sides_only_and_starts_from_osqps_own_point(rng, calls):
    qp = _lq(rng)
    first = qp.solve("osqp")
    assert first.is_optimal
    for _ in range(3):
        qp.update(x0=rng.standard_normal(3))
        sol = qp.solve("osqp")
        assert sol.is_optimal and sol.session["form"] is first.session["form"]
        np.testing.assert_allclose(sol.x, _kkt(sol.program), rtol=HIGH.rtol, atol=HIGH.atol)
    assert calls["update"] == [["l", "u"]] * 3  # q and the matrices are unchanged
    assert calls["warm_start"] == []  # OSQP's iterates are the previous certified answer
    qp.solve("osqp")  # nothing changed: nothing handed over
    assert calls["update"] == [["l", "u"]] * 3


def test_a_new_linear_term_hands_over_q_only(rng, calls):
    n, m = 5, 2
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter("c", n, rng.standard_normal(n))
    C = rng.standard_normal((m, n))
    qp.minimize(0.5 * sqnorm(x, random_spd(rng, n)) + c @ x)
    qp.subject_to(C @ x == np.ones(m), name="rows")
    qp.solve("osqp")
    qp.update(c=rng.standard_normal(n))
    sol = qp.solve("osqp")
    assert calls["update"] == [["q"]]
    np.testing.assert_allclose(sol.x, _kkt(sol.program), rtol=HIGH.rtol, atol=HIGH.atol)


def test_an_older_session_is_handed_over_as_the_start(rng, calls):
    """Re-solving from the session of an earlier answer (not OSQP's last): its point is given to OSQP."""
    qp = _lq(rng)
    first = qp.solve("osqp")
    qp.update(x0=rng.standard_normal(3))
    qp.solve("osqp")
    again = solvers.solve(first.program, "osqp", session=first.session)
    assert again.is_optimal
    (x, y), = calls["warm_start"]
    np.testing.assert_array_equal(x, first.session["x"])
    np.testing.assert_array_equal(y, first.session["y"])
    np.testing.assert_allclose(again.x, _kkt(first.program), rtol=HIGH.rtol, atol=HIGH.atol)


def test_a_refused_answer_is_never_a_start_and_a_bad_answer_is_refused_on_the_re_solve(rng, calls, monkeypatch):
    """A re-solve whose OSQP answer is off by 1e-4 is refused by our certificate (not optimal, no point); the next
    re-solve starts cold (x = y = 0), and is certified again."""
    qp = _lq(rng)
    assert qp.solve("osqp").is_optimal
    real = osqp.OSQP.solve

    def off(self, *a, **k):
        res = real(self, *a, **k)
        res.x = res.x + 1e-4  # a wrong point, with OSQP's status "solved"
        return res

    monkeypatch.setattr(osqp.OSQP, "solve", off)
    qp.update(x0=rng.standard_normal(3))
    bad = qp.solve("osqp")
    assert bad.status is not Status.OPTIMAL and bad.x is None
    assert bad.residuals["primal_scaled"] > 1e-9 or bad.residuals["dual_scaled"] > 1e-9
    monkeypatch.setattr(osqp.OSQP, "solve", real)
    assert calls["warm_start"] == []
    qp.update(x0=rng.standard_normal(3))
    sol = qp.solve("osqp")
    (x, y), = calls["warm_start"]  # the cold start
    assert not x.any() and not y.any()
    assert sol.is_optimal
    np.testing.assert_allclose(sol.x, _kkt(sol.program), rtol=HIGH.rtol, atol=HIGH.atol)


def test_a_new_bound_hands_over_the_sides_of_the_bounded_columns(rng, calls):
    """Bounded columns are rows of OSQP's A: a new upper bound is a new ``u`` there (``l`` is unchanged), and the
    answer that of another solver (Clarabel, an interior-point method) on the same problem."""
    n = 4
    qp = QP()
    x = qp.variable("x", n)
    top = qp.parameter("top", n, np.full(n, 0.3))
    qp.minimize(sqnorm(x - np.array([1.0, -2.0, 0.5, 2.0])))
    qp.subject_to(x <= top, name="cap")
    qp.subject_to(np.ones((1, n)) @ x == 0.2, name="sum")
    assert qp.solve("osqp").is_optimal
    qp.update(top=np.array([0.1, 0.2, 0.3, 0.4]))
    sol = qp.solve("osqp")
    assert calls["update"] == [["u"]]
    assert sol.is_optimal
    np.testing.assert_allclose(sol[x], qp.solve("clarabel")[x], rtol=MID.rtol, atol=MID.atol)

"""The Riccati recursion (seed eqs. 17-27): against the literal transcription, Q-independence, Monte-Carlo."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol.laws.lqg._compiled import compiler
from qpcontrol.laws.lqg.riccati import riccati, riccati_reference, rollout
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from .problems import random_problem


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_production_recursion_matches_transcription(rng, backend):
    _needs_compiler(backend)
    p = random_problem(rng, Q=0.05 * np.eye(4))
    a, b = riccati(p, backend=backend), riccati_reference(p)
    for name in ("V", "v", "c", "K", "k"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=EXACT.rtol, atol=EXACT.atol)


def test_policy_is_independent_of_noise_but_value_is_not(rng):
    p0 = random_problem(rng)
    Q = [random_spd(rng, p0.n) * 0.1 for _ in range(p0.T)]
    a, b = riccati(p0), riccati(p0.with_noise(Q))
    np.testing.assert_allclose(a.K, b.K, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(a.k, b.k, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(a.V, b.V, rtol=EXACT.rtol, atol=EXACT.atol)
    # the constant gains exactly sum_t tr(V_{t+1} Q_t)
    extra = sum(np.trace(a.V[t + 1] @ Q[t]) for t in range(p0.T))
    assert b.c[0] - a.c[0] == pytest.approx(extra, rel=EXACT.rtol)


def test_expected_cost_by_monte_carlo(rng):
    p = random_problem(rng, T=6, Q=0.2 * np.eye(4))
    x0 = rng.standard_normal(4)
    res = riccati(p)
    costs = np.array([rollout(p, x0, res, rng=rng).cost for _ in range(4000)])
    mean, sem = costs.mean(), costs.std(ddof=1) / np.sqrt(costs.size)
    assert abs(mean - res.value(0, x0)) <= 4 * sem, (mean, res.value(0, x0), sem)
    # and the noise-free value is outside that interval: the test can fail
    assert abs(mean - riccati(p.with_noise(np.zeros((6, 4, 4)))).value(0, x0)) > 4 * sem


def _first_overflow(growth: int) -> int:
    """The first j for which V_{T-j} = sum_{i<=j} growth^i I (A = sqrt(growth) I, B = 0, R = I) exceeds the float range."""
    total, term, j = 0, 1, 0
    while True:
        total += term
        if total > int(np.finfo(float).max):
            return j
        term *= growth
        j += 1


def _needs_compiler(backend):
    if backend == "compiled" and compiler() is None:
        pytest.skip("no C compiler")


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_overflow_raises_solver_failed_naming_the_stage(backend):
    from qpcontrol import LQProblem, SolverFailed

    _needs_compiler(backend)
    T = 200
    data = dict(A=1e3 * np.eye(2), a=np.zeros(2), B=np.zeros((2, 1)), R=np.eye(2), r=np.zeros(2), H=np.eye(1))
    before = {k: v.copy() for k, v in data.items()}
    p = LQProblem(**data, T=T)
    t_fail = T - _first_overflow(10**6)  # exact integer arithmetic: V_{T-j} = sum_i 1e6^i I
    with pytest.raises(SolverFailed, match=rf"riccati \({backend} backend\): the recursion overflowed at stage "
                                           rf"t = {t_fail} of T = {T}"):
        riccati(p, backend=backend)
    for k, v in before.items():
        np.testing.assert_array_equal(data[k], v)
    assert np.all(p.A == 1e3 * np.eye(2))


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_unstable_closed_loop_rollout_raises_naming_the_step(backend):
    from qpcontrol import LQProblem, SolverFailed

    _needs_compiler(backend)
    # nothing is penalised, so the policy is u = 0 and x_t = 2^t x_0 overflows after 1024 steps
    T = 1100
    p = LQProblem(2 * np.eye(2), np.zeros(2), np.zeros((2, 1)), np.zeros((2, 2)), np.zeros(2), np.eye(1), T=T)
    pol = riccati(p, backend="numpy")
    x0 = np.ones(2)
    with pytest.raises(SolverFailed, match=rf"rollout \({backend} backend\): the state overflowed at step t = 1024 "
                                           rf"of T = {T}"):
        rollout(p, x0, pol, backend=backend)
    np.testing.assert_array_equal(x0, 1.0)


def test_rollout_bad_input(rng):
    from qpcontrol import DimensionError, InputError

    p = random_problem(rng)
    x0 = rng.standard_normal(p.n)
    before = x0.copy()
    with pytest.raises(InputError, match=r"`rng` must be a numpy.random.Generator.*got int"):
        rollout(p, x0, rng=42)
    with pytest.raises(DimensionError, match=r"`x0` must have shape \(4,\)"):
        rollout(p, np.zeros(3))
    with pytest.raises(DimensionError, match=r"`policy` must have K of shape \(8, 2, 4\)"):
        rollout(p, x0, riccati(random_problem(rng, T=5)))
    with pytest.raises(InputError, match="`policy` must be a RiccatiResult"):
        rollout(p, x0, policy="lqr")
    with pytest.raises(InputError, match="rollout\\(\\) takes an LQProblem"):
        rollout("p", x0)
    with pytest.raises(InputError, match=r"`backend` must be 'auto', 'compiled' or 'numpy'"):
        riccati(p, backend="fortran")
    np.testing.assert_array_equal(x0, before)


def test_value_and_policy_take_only_existing_stages(rng):
    from qpcontrol import InputError
    from qpcontrol.tolerances import EXACT

    from .problems import random_problem

    p = random_problem(rng)
    res = riccati(p)
    x = rng.standard_normal(p.n)
    with pytest.raises(InputError, match=r"`t` of value must be an integer stage 0\.\.8; got -1"):
        res.value(-1, x)  # no wrap-around to the terminal stage
    with pytest.raises(InputError, match=r"`t` of policy must be an integer stage 0\.\.7; got 8"):
        res.policy(8, x)
    with pytest.raises(InputError, match="integer stage"):
        res.value(1.5, x)
    assert res.value(8, x) == pytest.approx(float(x @ p.R[8] @ x - 2 * p.r[8] @ x), rel=EXACT.rtol, abs=EXACT.atol)  # V_T = R_T, v_T = r_T

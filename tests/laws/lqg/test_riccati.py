"""LQG (seed eqs. 17-27): Riccati against the whole-horizon QP on every solver, Q-independence, Monte-Carlo, DARE."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from qpcontrol import DimensionError, NonConvexError, Status, get_solver
from qpcontrol.laws.dare import dare
from qpcontrol.laws.lqg import LQProblem, riccati, riccati_reference, rollout
from qpcontrol.laws.lqg_qp import build_lq_qp
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from ..conftest import QP_SOLVERS


#: solvers that need P positive definite; the LQ QP with some R_t = 0 has a singular P
#: (it is strictly convex only on the dynamics' feasible set).  Known limitation, kept as data.
NEEDS_PD_P = {"quadprog", "casadi:daqp"}


def random_problem(rng, n=4, m=2, T=8, Q=None, singular_R=True):
    return LQProblem(
        A=[np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)],
        a=0.1 * rng.standard_normal((T, n)),
        B=rng.standard_normal((T, n, m)),
        R=[random_spd(rng, n) * (t % 3 == 0 or not singular_R) for t in range(T)] + [5 * np.eye(n)],
        r=rng.standard_normal((T + 1, n)),
        H=[random_spd(rng, m) for _ in range(T)],
        Q=Q,
    )


def _qp_cases():
    for s in QP_SOLVERS:
        for layout in ("stagewise", "blocked"):
            for singular in (False, True):
                marks = []
                if singular and s in NEEDS_PD_P:
                    marks = [pytest.mark.xfail(reason=f"{s} needs a positive definite P", strict=True)]
                yield pytest.param(s, layout, singular, id=f"{s}-{layout}-{'singularR' if singular else 'pdR'}",
                                   marks=marks)


@pytest.mark.parametrize("backend", ["numpy", "compiled"])
def test_production_recursion_matches_transcription(rng, backend):
    p = random_problem(rng, Q=0.05 * np.eye(4))
    a, b = riccati(p, backend=backend), riccati_reference(p)
    for name in ("V", "v", "c", "K", "k"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=EXACT.rtol, atol=EXACT.atol)


@pytest.mark.parametrize("solver,layout,singular", list(_qp_cases()))
def test_riccati_equals_whole_horizon_qp(rng, solver, layout, singular):
    p = random_problem(rng, singular_R=singular)
    x0 = rng.standard_normal(p.n)
    res = riccati(p)
    traj = rollout(p, x0, res)
    qp = build_lq_qp(p, x0, layout=layout)
    sol = qp.solve(solver)
    tol = get_solver(solver).tolerance
    assert sol.status == Status.OPTIMAL, sol.message
    np.testing.assert_allclose(sol[qp.variables["u"]], traj.u, rtol=tol.rtol, atol=tol.atol * 10)
    np.testing.assert_allclose(sol[qp.variables["x"]], traj.x, rtol=tol.rtol, atol=tol.atol * 10)
    # J_0(x0) (Q = 0) is the optimal cost, the realised rollout cost and the QP objective
    assert sol.objective == pytest.approx(res.value(0, x0), rel=tol.rtol, abs=tol.atol * 10)
    assert traj.cost == pytest.approx(res.value(0, x0), rel=1e-10, abs=1e-10)


def test_x0_parameter_resolves_in_place(rng):
    p = random_problem(rng)
    qp = build_lq_qp(p, np.zeros(p.n))
    res = riccati(p)
    for _ in range(3):
        x0 = rng.standard_normal(p.n)
        qp.update(x0=x0)
        sol = qp.solve("osqp")
        np.testing.assert_allclose(sol[qp.variables["u"]], rollout(p, x0, res).u, atol=1e-6)


def test_policy_is_independent_of_noise_but_value_is_not(rng):
    p0 = random_problem(rng)
    Q = [random_spd(rng, p0.n) * 0.1 for _ in range(p0.T)]
    a, b = riccati(p0), riccati(p0.with_noise(Q))
    np.testing.assert_allclose(a.K, b.K, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(a.k, b.k, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(a.V, b.V, rtol=EXACT.rtol, atol=EXACT.atol)
    # the constant gains exactly sum_t tr(V_{t+1} Q_t)
    extra = sum(np.trace(a.V[t + 1] @ Q[t]) for t in range(p0.T))
    assert b.c[0] - a.c[0] == pytest.approx(extra, rel=1e-12)


def test_expected_cost_by_monte_carlo(rng):
    p = random_problem(rng, T=6, Q=0.2 * np.eye(4))
    x0 = rng.standard_normal(4)
    res = riccati(p)
    costs = np.array([rollout(p, x0, res, rng=rng).cost for _ in range(4000)])
    mean, sem = costs.mean(), costs.std(ddof=1) / np.sqrt(costs.size)
    assert abs(mean - res.value(0, x0)) <= 4 * sem, (mean, res.value(0, x0), sem)
    # and the noise-free value is outside that interval: the test can fail
    assert abs(mean - riccati(p.with_noise(np.zeros((6, 4, 4)))).value(0, x0)) > 4 * sem


def test_recursion_converges_to_scipy_dare(rng):
    n, m = 4, 2
    A = np.eye(n) + 0.3 * rng.standard_normal((n, n))
    B = rng.standard_normal((n, m))
    R, H = random_spd(rng, n), random_spd(rng, m)
    ref = solve_discrete_are(A, B, R, H)
    p = LQProblem(A, np.zeros(n), B, R, np.zeros(n), H, T=400)
    np.testing.assert_allclose(riccati(p).V[0], ref, rtol=1e-9, atol=1e-9)
    d = dare(A, B, R, H)
    np.testing.assert_allclose(d.V, ref, rtol=1e-10, atol=1e-10)
    assert d.residual < 1e-9 * max(1, np.abs(ref).max())


def test_dare_unstabilisable_raises():
    from qpcontrol import SolverFailed

    A = np.diag([2.0, 0.5])
    B = np.array([[0.0], [1.0]])  # the unstable mode is not controllable
    with pytest.raises(SolverFailed, match="stabilis"):
        dare(A, B, np.eye(2), np.eye(1))


def test_compiled_kernel_leaves_the_fpu_mode_alone(rng):
    """Loading the kernel must not switch the process to flush-to-zero (as -ffast-math libraries do)."""
    riccati(random_problem(rng), backend="compiled")
    tiny = np.array([1e-310])
    assert (tiny * 1.0)[0] != 0.0 and np.nextafter(0.0, 1.0) > 0.0


def test_compiled_rollout_matches_numpy(rng):
    from qpcontrol.laws.riccati_compiled import riccati_rollout_compiled

    p = random_problem(rng, n=6, m=3, T=30)
    x0 = rng.standard_normal(6)
    res, traj = riccati_rollout_compiled(p, x0)
    ref = rollout(p, x0, riccati(p, backend="numpy"))
    np.testing.assert_allclose(traj.x, ref.x, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(traj.u, ref.u, rtol=1e-10, atol=1e-10)
    assert traj.cost == pytest.approx(ref.cost, rel=1e-10)


def test_bad_input():
    n, m = 3, 2
    with pytest.raises(NonConvexError, match=r"H\[0\].*positive definite"):
        LQProblem(np.eye(n), np.zeros(n), np.ones((n, m)), np.eye(n), np.zeros(n), -np.eye(m), T=4)
    with pytest.raises(DimensionError, match=r"`B`"):
        LQProblem(np.eye(n), np.zeros(n), np.ones((n + 1, m)), np.eye(n), np.zeros(n), np.eye(m), T=4)
    with pytest.raises(DimensionError, match="horizon"):
        LQProblem([np.eye(n)] * 4, np.zeros(n), np.ones((n, m)), [np.eye(n)] * 4, np.zeros(n), np.eye(m))
    with pytest.raises(NonConvexError, match=r"R\[1\]"):
        LQProblem(np.eye(n), np.zeros(n), np.ones((n, m)), [np.eye(n), -np.eye(n), np.eye(n)], np.zeros(n), np.eye(m))
    with pytest.raises(NonConvexError, match=r"Q\[0\]"):
        LQProblem(np.eye(n), np.zeros(n), np.ones((n, m)), np.eye(n), np.zeros(n), np.eye(m), Q=-np.eye(n), T=2)

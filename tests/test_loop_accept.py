"""A loop answer passes the general path's acceptance: the forward error of x within the solver's tier.

Ground truth: the exact minimiser of each small QP, found by enumerating every active set in exact
rational arithmetic (``fractions``) on the float data, and kept where its KKT conditions hold exactly
(primal feasible, multipliers of the right sign); the problems are strictly convex, so it is unique.
The loop's status is compared with ``qp.solve``'s on the same values (the general path's verdict).
"""

from __future__ import annotations

import itertools
from fractions import Fraction

import numpy as np
import pytest

from qpcontrol import QP, Status, between, sqnorm
from qpcontrol.solvers import solver_tolerance
from qpcontrol.tolerances import EXACT

ENGINES = ("daqp", "casadi:daqp")


def _solve_exact(A: list[list[Fraction]], b: list[Fraction]) -> list[Fraction] | None:
    """Gaussian elimination in rationals; ``None`` if ``A`` is singular."""
    k = len(b)
    M = [row[:] + [b[i]] for i, row in enumerate(A)]
    for c in range(k):
        piv = next((r for r in range(c, k) if M[r][c] != 0), None)
        if piv is None:
            return None
        M[c], M[piv] = M[piv], M[c]
        for r in range(k):
            if r != c and M[r][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [a - f * p for a, p in zip(M[r], M[c])]
    return [M[i][k] / M[i][i] for i in range(k)]


def exact_minimiser(P: np.ndarray, q: np.ndarray, S: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The minimiser of 1/2 x'Px + q'x s.t. lo <= S x <= hi, by every active set in exact arithmetic."""
    n, k = P.shape[0], S.shape[0]
    Pf = [[Fraction(float(v)) for v in row] for row in P]
    qf = [Fraction(float(v)) for v in q]
    Sf = [[Fraction(float(v)) for v in row] for row in S]
    lof, hif = [Fraction(float(v)) for v in lo], [Fraction(float(v)) for v in hi]
    for sides in itertools.product((0, -1, 1), repeat=k):
        act = [i for i in range(k) if sides[i]]
        # [P S_a'; S_a 0] [x; mu] = [-q; b]
        K = [Pf[i] + [Sf[a][i] for a in act] for i in range(n)]
        K += [Sf[a] + [Fraction(0)] * len(act) for a in act]
        rhs = [-v for v in qf] + [hif[a] if sides[a] > 0 else lof[a] for a in act]
        sol = _solve_exact(K, rhs)
        if sol is None:
            continue
        x, mu = sol[:n], sol[n:]
        sx = [sum(Sf[i][j] * x[j] for j in range(n)) for i in range(k)]
        if any(sx[i] < lof[i] or sx[i] > hif[i] for i in range(k)):
            continue
        if any(m * sides[a] < 0 for m, a in zip(mu, act)):  # an upper side pushes with mu >= 0
            continue
        return np.array([float(v) for v in x])
    raise AssertionError("no active set satisfies the KKT conditions")


def _ill_problem(eps: float):
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    a = qp.parameter("a", (1, 3), np.ones((1, 3)))
    b = qp.parameter("b", 1, np.ones(1))
    qp.minimize(eps * sqnorm(x[0:1]) + sqnorm(x[1:]) + c @ x)
    qp.subject_to(between(-b, a @ x, b), name="row")
    qp.subject_to(between(-10.0, x, 10.0), name="box")
    return qp


def _data(eps: float, v: dict[str, np.ndarray]):
    P = np.diag([2 * eps, 2.0, 2.0])
    S = np.vstack((v["a"], np.eye(3)))
    lo = np.concatenate((-v["b"], np.full(3, -10.0)))
    hi = np.concatenate((v["b"], np.full(3, 10.0)))
    return P, v["c"], S, lo, hi


def _tier_ok(x: np.ndarray, xs: np.ndarray, solver: str) -> bool:
    tier = solver_tolerance(solver)
    return float(np.abs(x - xs).max()) <= tier.atol + tier.rtol * float(np.abs(xs).max())


@pytest.mark.parametrize("solver", ENGINES)
def test_tester_case_is_not_optimal_far_from_the_minimiser(solver):
    """d_ill_loop.py: the minimiser is x = (-10, 0, 0) (its bound); the loop said optimal at x0 = -6.67."""
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    qp.minimize(1e-8 * sqnorm(x[0:1]) + sqnorm(x[1:]) + c @ x)
    qp.subject_to(between(-10.0, x, 10.0))
    v = np.array([2e-7, 0.0, 0.0])
    xs = exact_minimiser(np.diag([2e-8, 2.0, 2.0]), v, np.eye(3), np.full(3, -10.0), np.full(3, 10.0))
    assert np.array_equal(xs, [-10.0, 0.0, 0.0])
    with qp.loop(solver) as loop:
        s = loop.step(c=v)
    qp.update(c=v)
    g = qp.solve(solver)
    assert s.status == g.status
    if s.status == Status.OPTIMAL:
        assert _tier_ok(s.x, xs, solver)


@pytest.mark.parametrize("solver", ENGINES)
@pytest.mark.parametrize("eps", [1e-8, 1e-6, 1.0])
def test_sweep_status_is_the_general_paths_and_optimal_means_within_tier(solver, eps):
    """t_ill2.py's sweep: on every step the loop's status is qp.solve's, and an optimal x is within the tier."""
    rng = np.random.default_rng(5)
    qp = _ill_problem(eps)
    seen = set()
    with qp.loop(solver) as loop:
        for k in range(40):
            v = {"c": rng.standard_normal(3) * 1e-6 * (k % 3), "a": rng.standard_normal((1, 3)),
                 "b": np.abs(rng.standard_normal(1))}
            s = loop.step(**v)
            qp.update(**v)
            g = qp.solve(solver)
            assert s.status == g.status, (k, s.path, g.message)
            seen.add(s.path.split("(")[0])
            if s.status == Status.OPTIMAL:
                xs = exact_minimiser(*_data(eps, v))
                assert _tier_ok(s.x, xs, solver), (k, s.path, s.x, xs)
                fe = s.forward_error  # the loop's answers carry the certificate's estimate, as the general path's do
                assert np.isfinite(fe) and fe <= 2 * float(np.abs(s.x - xs).max()) + EXACT.atol, (k, fe)
    if eps == 1.0:
        assert any(p.startswith("loop:") for p in seen)  # well-conditioned steps are the loop's own


@pytest.mark.parametrize("solver", ENGINES)
def test_well_conditioned_box_steps_stay_on_the_loop(solver):
    """The cheap test clears the common case: a strictly convex box QP is answered by the loop itself."""
    rng = np.random.default_rng(1)
    qp = QP()
    x = qp.variable("x", 5)
    c = qp.parameter("c", 5, np.zeros(5))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1.0, x, 1.0))
    with qp.loop(solver) as loop:
        for _ in range(30):
            v = 2 * rng.standard_normal(5)
            s = loop.step(c=v)
            assert s.path.startswith("loop:"), s.path
            assert np.abs(s.x - np.clip(v, -1, 1)).max() <= solver_tolerance(solver).atol
            assert 0.0 <= s.forward_error <= solver_tolerance(solver).atol
        assert loop.info["fallbacks"] == {}


@pytest.mark.parametrize("solver", ENGINES)
@pytest.mark.parametrize("rows", ["none", "inequality", "equality"])
def test_the_proved_estimate_is_the_general_paths(solver, rows):
    """Where the cheap test proves the estimate (a loop answer), it equals the numpy forward_error of the
    general path on the same point (to EXACT), and both bound the exact error of x to that tolerance; the
    cheap test proves the common case, with active rows (an inequality, an equality) too."""
    import qpcontrol.loop.control as control

    rng = np.random.default_rng(3)
    n = 4
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter("c", n, np.zeros(n))
    G = qp.parameter("G", (n, n), np.eye(n))
    a = qp.parameter("a", (1, n), np.ones((1, n)))
    qp.minimize(sqnorm(G @ x) + c @ x)
    qp.subject_to(between(-1.0, x, 1.0))
    if rows == "inequality":
        qp.subject_to(between(-0.5, a @ x, 0.5))
    elif rows == "equality":
        qp.subject_to(a @ x == 0.25)
    answered, numpy_calls = 0, []
    real = control.forward_error
    with qp.loop(solver) as loop:
        control.forward_error = lambda *args: numpy_calls.append(1) or real(*args)
        try:
            for _ in range(30):
                Gv, v, av = rng.standard_normal((n, n)) + 2 * np.eye(n), 3 * rng.standard_normal(n), rng.standard_normal((1, n))
                s = loop.step(G=Gv, c=v, a=av)
                if not s.path.startswith("loop:"):
                    continue
                answered += 1
                numpy_fe = real(s.program, s.x, s.y, s.z)
                S = np.vstack((av, np.eye(n))) if rows != "none" else np.eye(n)
                lo = {"none": [], "inequality": [-0.5], "equality": [0.25]}[rows] + [-1.0] * n
                hi = {"none": [], "inequality": [0.5], "equality": [0.25]}[rows] + [1.0] * n
                xs = exact_minimiser(2 * Gv.T @ Gv, v, S, np.array(lo), np.array(hi))
                assert abs(s.forward_error - numpy_fe) <= EXACT.atol
                assert float(np.abs(s.x - xs).max()) <= max(s.forward_error, numpy_fe) + EXACT.atol
        finally:
            control.forward_error = real
    assert answered >= 25
    assert len(numpy_calls) <= 3  # the cheap test proves the common case itself

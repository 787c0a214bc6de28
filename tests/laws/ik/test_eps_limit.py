"""The eps -> 0 limit of (88)-(89) with C_i = eps^p_i I: schedules, convergence orders, accuracy, bad input.

Ground truths: the brute-force lexicographic solve of test_prioritized (scipy null spaces + pinv), exact
rational arithmetic (fractions.Fraction) for the regularised problem itself, and a brute-force solve of
the "damped last task" problem that the notes' schedule really converges to.

Run as a script (``PYTHONPATH=src python -m tests.laws.ik.test_eps_limit``) to print the error of each
method against exact arithmetic along eps.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import DimensionError, InputError, NonConvexError
from qpcontrol.laws.ik.eps_limit import eps_limit, eps_regularized_ik, eps_schedule
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH

from .test_prioritized import integer, lexicographic

#: margin on a fitted convergence order (slope of log error against log eps over two decades)
ORDER_MARGIN = 0.1


def make_stack(rng, kind, m):
    """``full_rank``: stacked Jacobian of full row rank (sum d_i < n); ``conflicting``: every task i >= 2
    has a row that is an exact integer combination of rows of higher tasks, with an inconsistent target;
    ``overdetermined``: sum d_i > n, the null space runs out at the last task."""
    if kind == "full_rank":
        n = 2 * m + 2
        Js = [rng.standard_normal((2, n)) for _ in range(m)]
    elif kind == "conflicting":
        n = m + 4
        Js = [integer(rng, 2, n)]
        for _ in range(1, m):
            J = integer(rng, 2, n)
            J[0] = Js[-1][1] - Js[0][0]
            Js.append(J)
    elif kind == "overdetermined":
        n = 2 * m - 1
        Js = [rng.standard_normal((2, n)) for _ in range(m)]
    ys = [integer(rng, J.shape[0]) for J in Js]
    W = random_spd(rng, n, cond=10.0)
    h = integer(rng, n)
    return Js, ys, W, h


def slope(eps, dist):
    return float(np.polyfit(np.log(eps), np.log(dist), 1)[0])


EPS = np.geomspace(1e-2, 1e-4, 5)
CASES = [(k, m) for k in ("full_rank", "conflicting", "overdetermined") for m in (2, 3, 4, 5)]


@pytest.mark.parametrize("kind,m", CASES, ids=[f"{k}-m{m}" for k, m in CASES])
def test_corrected_schedule_converges_to_prioritized_at_order_one(rng, kind, m):
    Js, ys, W, h = make_stack(rng, kind, m)
    eps = EPS
    res = eps_limit(Js, ys, W, h, eps=eps, schedule="corrected")
    ref, _ = lexicographic(Js, ys, W, h)
    np.testing.assert_allclose(res.limit, ref, rtol=EXACT.rtol, atol=EXACT.atol * 10)
    dist = np.linalg.norm(res.solutions - ref, axis=1)
    assert abs(slope(eps, dist) - 1.0) <= ORDER_MARGIN, dist
    assert res.order == pytest.approx(slope(eps, dist), abs=10 * HIGH.atol)
    np.testing.assert_array_equal(res.exponents, m - np.arange(1, m + 1) + 1.0)


@pytest.mark.parametrize("kind", ["conflicting", "overdetermined"])
def test_convergence_continues_down_to_tiny_eps(rng, kind):
    """The structured solve keeps the order-1 convergence down to eps = 1e-12 for m = 4 (the stacked one
    is lost below ~1e-4 on exact conflicts, the normal equations earlier still: E24)."""
    Js, ys, W, h = make_stack(rng, kind, 4)
    eps = np.geomspace(1e-4, 1e-12, 5)
    res = eps_limit(Js, ys, W, h, eps=eps)
    ref, _ = lexicographic(Js, ys, W, h)
    dist = np.linalg.norm(res.solutions - ref, axis=1)
    assert abs(slope(eps, dist) - 1.0) <= ORDER_MARGIN, dist
    if kind == "conflicting":
        stacked = eps_limit(Js, ys, W, h, eps=eps, method="stacked")
        assert stacked.distances[-1] > 1e3 * dist[-1]


def damped_last_task(Js, ys, W, h):
    """Brute force of what the notes' schedule tends to: the first m-1 tasks lexicographically, then
    min ||J_m x - y_m||^2 + ||x - h||_W over their optimal set (a dense solve in a scipy null-space basis)."""
    m, n = len(Js), W.shape[0]
    x, Z = np.zeros(n), np.eye(n)
    for i in range(m - 1):
        if Z.shape[1]:
            J = Js[i]
            x = x + Z @ (sla.pinv(J @ Z, atol=EXACT.rtol * np.linalg.norm(J, 2), rtol=0.0) @ (ys[i] - J @ x))
        Z = sla.null_space(np.vstack(Js[: i + 1]))
    if Z.shape[1]:
        A = Z.T @ (Js[-1].T @ Js[-1] + W) @ Z
        b = Z.T @ (Js[-1].T @ (ys[-1] - Js[-1] @ x) + W @ (h - x))
        x = x + Z @ np.linalg.solve(A, b)
    return x


@pytest.mark.parametrize("kind,m", [(k, m) for k in ("full_rank", "conflicting") for m in (1, 2, 3, 4, 5)])
def test_notes_schedule_does_not_reach_prioritized_ik(rng, kind, m):
    """C_i = eps^(m-i): the last task is weighted like W, so the limit is a damped last task (E22)."""
    Js, ys, W, h = make_stack(rng, kind, m)
    eps = EPS
    res = eps_limit(Js, ys, W, h, eps=eps, schedule="notes")
    ref, _ = lexicographic(Js, ys, W, h)
    dist = np.linalg.norm(res.solutions - ref, axis=1)
    assert abs(slope(eps, dist)) <= ORDER_MARGIN and dist.min() > 0.05 * np.linalg.norm(ref), dist
    # ... what it does converge to, at the order of its smallest gap (1; none for m = 1: C_1 = I, no limit)
    damped = damped_last_task(Js, ys, W, h)
    to_damped = np.linalg.norm(res.solutions - damped, axis=1)
    if m == 1:
        np.testing.assert_allclose(to_damped, 0.0, atol=EXACT.atol * 10)
    else:
        assert abs(slope(eps, to_damped) - 1.0) <= ORDER_MARGIN, to_damped


@pytest.mark.parametrize("m", [3, 4, 5])
def test_notes_schedule_works_when_the_first_tasks_fix_dq(rng, m):
    """Special case: if tasks 1..m-1 leave no null space, the damped last task has nothing to move."""
    n = 2 * (m - 1)
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0]  # well-conditioned: tasks 1..m-1 are rows of Q
    Js = [Q[2 * i: 2 * i + 2] for i in range(m - 1)] + [rng.standard_normal((2, n))]
    ys = [integer(rng, 2) for _ in range(m)]
    W, h = random_spd(rng, n), integer(rng, n)
    res = eps_limit(Js, ys, W, h, eps=EPS, schedule="notes")
    ref, _ = lexicographic(Js, ys, W, h)
    dist = np.linalg.norm(res.solutions - ref, axis=1)
    assert abs(slope(EPS, dist) - 1.0) <= ORDER_MARGIN, dist


@pytest.mark.parametrize("kind,m,pW,order", [
    ("full_rank", 3, 1.0, 1.0), ("full_rank", 3, 2.0, 2.0), ("full_rank", 3, 3.0, 3.0), ("full_rank", 2, 2.0, 2.0),
    ("conflicting", 3, 2.0, 1.0), ("conflicting", 3, 3.0, 1.0), ("overdetermined", 3, 2.0, 1.0),
])
def test_scaling_W_by_eps_power_repairs_the_notes_schedule(rng, kind, m, pW, order):
    """Notes' C_i with W_eps = eps^pW W: the order is the smallest competing gap: pW without conflict
    (only the last gap counts), min(1, pW) with conflicting or over-determined stacks (E23)."""
    Js, ys, W, h = make_stack(rng, kind, m)
    eps = EPS if kind == "overdetermined" else np.geomspace(1e-1, 1e-3, 5)
    res = eps_limit(Js, ys, W, h, eps=eps, schedule=list(m - np.arange(1.0, m + 1)) + [pW])
    ref, _ = lexicographic(Js, ys, W, h)
    dist = np.linalg.norm(res.solutions - ref, axis=1)
    assert abs(slope(eps, dist) - order) <= ORDER_MARGIN * order, dist
    assert res.metric_exponent == pW


# ---------------------------------------------------------------- accuracy against exact arithmetic
def exact_regularized(Js, ys, W, h, p, pW, eps):
    """(89) in exact rational arithmetic: the normal equations sum eps^-p_i J_i'J_i + eps^pW W, by
    Gaussian elimination over fractions.Fraction (floats and eps = 2^-k are exact rationals)."""
    n = W.shape[0]
    e = Fraction(eps)
    H = [[Fraction(0)] * n for _ in range(n)]
    g = [Fraction(0)] * n
    for J, y, pi in zip(Js, ys, p):
        w = e ** -int(pi)
        Jf = [[Fraction(v) for v in row] for row in J]
        yf = [Fraction(v) for v in y]
        for a in range(n):
            for b in range(n):
                H[a][b] += w * sum(Jf[k][a] * Jf[k][b] for k in range(len(Jf)))
            g[a] += w * sum(Jf[k][a] * yf[k] for k in range(len(Jf)))
    wW = e ** int(pW)
    Wf = [[Fraction(v) for v in row] for row in W]
    hf = [Fraction(v) for v in h]
    for a in range(n):
        for b in range(n):
            H[a][b] += wW * Wf[a][b]
        g[a] += wW * sum(Wf[a][k] * hf[k] for k in range(n))
    M = [row + [gi] for row, gi in zip(H, g)]
    for c in range(n):
        piv = next(r for r in range(c, n) if M[r][c] != 0)
        M[c], M[piv] = M[piv], M[c]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c] / M[c][c]
                M[r] = [x - f * y for x, y in zip(M[r], M[c])]
    return np.array([float(M[i][n] / M[i][i]) for i in range(n)])


def normal_equations(Js, ys, W, h, p, pW, eps):
    """(89) as printed: one dense solve of the normal equations."""
    H = sum(eps ** -pi * J.T @ J for J, pi in zip(Js, p)) + eps ** pW * W
    g = sum(eps ** -pi * J.T @ y for J, y, pi in zip(Js, ys, p)) + eps ** pW * W @ h
    return np.linalg.solve(H, g)


EXACT_EPS = [2.0 ** -k for k in (4, 10, 20, 30, 40, 60, 100)]
EXACT_IDS = [f"eps=2^-{k}" for k in (4, 10, 20, 30, 40, 60, 100)]


@pytest.mark.parametrize("kind", ["overdetermined", "conflicting"])
@pytest.mark.parametrize("eps", EXACT_EPS, ids=EXACT_IDS)
def test_structured_solve_is_exact_where_the_normal_equations_fail(rng, eps, kind):
    Js, ys, W, h = make_stack(rng, kind, 4)
    p, pW = eps_schedule("corrected", 4)
    exact = exact_regularized(Js, ys, W, h, p, pW, eps)
    got = eps_regularized_ik(Js, ys, eps, W, h)
    np.testing.assert_allclose(got, exact, rtol=EXACT.rtol, atol=EXACT.atol)
    if kind == "overdetermined":  # no exact dependency: the stacked form is exact as well
        stacked = eps_regularized_ik(Js, ys, eps, W, h, method="stacked")
        np.testing.assert_allclose(stacked, exact, rtol=EXACT.rtol, atol=EXACT.atol)
    if eps <= 2.0 ** -20:  # cond ~ eps^-4 >= 1e24: the printed form has lost every digit
        with np.errstate(all="ignore"):
            try:
                bad = normal_equations(Js, ys, W, h, p, pW, eps)
            except np.linalg.LinAlgError:
                return
        assert not np.allclose(bad, exact, rtol=10 * HIGH.rtol, atol=10 * HIGH.atol)


def test_exact_conflict_defeats_unstructured_methods_but_not_the_structured_one(rng):
    """Perturbing the data at round-off level moves the exact solution by ~ u eps^-p_k when a task is
    exactly dependent: the stacked QR (row-wise backward stable, but not structure-preserving) is then
    lost; the structured solve keeps the zeros exact and stays at round-off (E24)."""
    Js, ys, W, h = make_stack(rng, "conflicting", 4)
    p, pW = eps_schedule("corrected", 4)
    u = np.finfo(float).eps
    pert = [J * (1 + u * rng.standard_normal(J.shape)) for J in Js]
    rel = lambda a, b: np.linalg.norm(a - b) / np.linalg.norm(b)  # noqa: E731
    for eps, sensitive in ((2.0 ** -6, False), (2.0 ** -26, True)):
        exact = exact_regularized(Js, ys, W, h, p, pW, eps)
        change = rel(exact_regularized(pert, ys, W, h, p, pW, eps), exact)
        stacked = rel(eps_regularized_ik(Js, ys, eps, W, h, method="stacked"), exact)
        structured = rel(eps_regularized_ik(Js, ys, eps, W, h), exact)
        assert structured <= EXACT.rtol, (eps, structured)
        if sensitive:
            assert change > 1e-3 and stacked > 1e-3, (change, stacked)
        else:
            assert change < 1e-9 and stacked < 1e-9, (change, stacked)


# ---------------------------------------------------------------- bad input
def _data(rng):
    Js = [rng.standard_normal((2, 4)), rng.standard_normal((1, 4))]
    ys = [rng.standard_normal(2), rng.standard_normal(1)]
    return Js, ys


@pytest.mark.parametrize("eps,msg", [
    ([0.1, 0.0], r"`eps` must lie in \(0, 1\); got eps\[1\] = 0\.0"),
    ([1.0], r"`eps` must lie in \(0, 1\)"),
    ([-1e-3], r"`eps` must lie in \(0, 1\)"),
    ([1e-2, 1e-1], r"strictly decreasing.*eps\[0\] = 0\.01 <= eps\[1\] = 0\.1"),
    ([1e-2, 1e-2], r"strictly decreasing"),
    ([], r"at least one value"),
    ([np.nan], r"`eps\[0\]` is NaN"),
])
def test_bad_eps(rng, eps, msg):
    Js, ys = _data(rng)
    before = [a.copy() for a in Js + ys]
    e = np.array(eps, dtype=float)
    e0 = e.copy()
    with pytest.raises(InputError, match=msg):
        eps_limit(Js, ys, eps=e)
    np.testing.assert_array_equal(e, e0)
    for a, b in zip(Js + ys, before):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("eps,msg", [
    ([1e-320], r"`eps` must be a normal float.*subnormal eps\[0\] = 1e-320"),
    ([1e-2, 5e-324], r"subnormal eps\[1\]"),
    ("small", r"`eps` must be real numeric data"),
    ([1e-2, "x"], r"`eps` must be real numeric data"),
    ([[1e-2], [1e-3]], r"`eps` must be a scalar or a vector"),
])
def test_subnormal_or_non_numeric_eps_is_refused(rng, eps, msg):
    """Issue 18: a subnormal eps has already lost its precision (eps_limit answered 5.8e-5 off), a string was a
    bare ValueError; both are InputErrors naming `eps`, in eps_limit and eps_regularized_ik alike."""
    Js, ys = _data(rng)
    with pytest.raises(InputError, match=msg):
        eps_limit(Js, ys, eps=eps)
    if np.ndim(eps) == 0 or len(eps) == 1:
        with pytest.raises(InputError, match=msg.replace(r"\[1\]", r"\[0\]")):
            eps_regularized_ik(Js, ys, eps if np.ndim(eps) == 0 else eps[0])


def test_a_row_weight_that_would_be_subnormal_is_refused(rng):
    """eps = 1e-160 is normal, but with p = (4, 2), p_W = 0 the metric's row weight eps^(4/2) = 1e-320 is subnormal."""
    Js, ys = _data(rng)
    with pytest.raises(InputError, match=r"a row weight underflows"):
        eps_regularized_ik(Js, ys, 1e-160, schedule=(4, 2))


def test_bad_schedule_tasks_and_W(rng):
    Js, ys = _data(rng)
    with pytest.raises(InputError, match=r"`schedule` must be one of \('notes', 'corrected'\)"):
        eps_limit(Js, ys, schedule="fast")
    with pytest.raises(DimensionError, match=r"`schedule` must have 2 task exponents \(or 3 with the metric's\); got 4"):
        eps_limit(Js, ys, schedule=[3, 2, 1, 0])
    with pytest.raises(InputError, match=r"at least one task"):
        eps_limit([], [])
    with pytest.raises(DimensionError, match=r"`Js\[1\]` must have shape \(\*, 4\)"):
        eps_limit([Js[0], np.ones((1, 5))], ys)
    with pytest.raises(NonConvexError, match=r"`W` must be symmetric positive definite"):
        eps_limit(Js, ys, W=np.diag([1.0, 1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match=r"`eps` = 1e-200 is too small for the schedule"):
        eps_regularized_ik(Js, ys, 1e-200, schedule=[200.0, 0.0])
    with pytest.raises(DimensionError, match=r"`eps` must be a scalar"):
        eps_regularized_ik(Js, ys, [0.1, 0.01])
    with pytest.raises(InputError, match=r"`method` must be one of \('structured', 'stacked'\); got 'normal'"):
        eps_limit(Js, ys, method="normal")
    with pytest.raises(InputError, match=r"`rcond` must lie in \[0, 1\)"):
        eps_limit(Js, ys, rcond=-1.0)


def main() -> None:  # pragma: no cover - a measurement, not a test
    """Print the error of four solution methods of (89) against exact arithmetic along eps."""
    rng = np.random.default_rng(20261212)
    for kind, m in (("overdetermined", 4), ("full_rank", 4), ("conflicting", 4)):
        Js, ys, W, h = make_stack(rng, kind, m)
        p, pW = eps_schedule("corrected", m)
        print(f"{kind}, m = {m}, exponents {p.tolist()}: relative error against exact rational arithmetic")
        print(f"{'eps':>9} {'normal eq.':>11} {'lstsq (SVD)':>12} {'stacked QR':>11} {'structured':>11} "
              f"{'limit dist':>11}")
        ref, _ = lexicographic(Js, ys, W, h)
        for k in (4, 8, 14, 20, 26, 34, 40, 50, 66, 100):
            eps = 2.0 ** -k
            ex = exact_regularized(Js, ys, W, h, p, pW, eps)
            rel = lambda x: np.linalg.norm(x - ex) / np.linalg.norm(ex)  # noqa: E731
            with np.errstate(all="ignore"):
                try:
                    ne = rel(normal_equations(Js, ys, W, h, p, pW, eps))
                except np.linalg.LinAlgError:
                    ne = np.nan
            L = np.linalg.cholesky(W)
            A = np.vstack([eps ** (-pi / 2) * J for J, pi in zip(Js, p)] + [L.T])
            b = np.concatenate([eps ** (-pi / 2) * y for y, pi in zip(ys, p)] + [L.T @ h])
            ls = rel(np.linalg.lstsq(A, b, rcond=None)[0])
            qr = rel(eps_regularized_ik(Js, ys, eps, W, h, method="stacked"))
            st = rel(eps_regularized_ik(Js, ys, eps, W, h))
            print(f"{eps:9.1e} {ne:11.1e} {ls:12.1e} {qr:11.1e} {st:11.1e} {np.linalg.norm(ex - ref):11.1e}")


if __name__ == "__main__":  # pragma: no cover
    main()

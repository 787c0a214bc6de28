"""The conditions behind errata entries that used to overstate (issue 21): each test shows the corrected statement and
fails on the overstated one -- E22's "iff", E24's single threshold, E15's constant, the (50)-(51) row, E19's simplest
form, and the substitution texts of (79) (E35) and (96) (E36)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import eps_limit, eps_regularized_ik, eps_schedule, motion_rate, operational_space
from qpcontrol.teaching import kkt_solve, spd
from qpcontrol.tolerances import EXACT, MID

from .laws.ik.test_eps_limit import exact_regularized

EPS = 2.0 ** -np.arange(6, 21, 2)


def _hierarchy_full_rank(Js, ys, W, h):
    """Without conflicts (stacked J of full row rank) the hierarchy meets every task and is W-closest to h: one KKT solve."""
    return kkt_solve(2 * W, -2 * W @ h, np.vstack(Js), np.concatenate(ys))


def _integer(rng, *shape):
    return rng.integers(-3, 4, size=shape).astype(float)


def _conflicting(rng, m=4):
    n = m + 4
    Js = [_integer(rng, 2, n)]
    for _ in range(1, m):
        J = _integer(rng, 2, n)
        J[0] = Js[-1][1] - Js[0][0]
        Js.append(J)
    Bi = _integer(rng, n, n)
    return Js, [_integer(rng, 2) for _ in Js], Bi @ Bi.T + 4 * np.eye(n), _integer(rng, n)


def _lexicographic(Js, ys, W, h):
    n = W.shape[0]
    x, Z = np.zeros(n), np.eye(n)
    for i, (J, y) in enumerate(zip(Js, ys)):
        x = x + Z @ (sla.pinv(J @ Z, atol=EXACT.rtol * np.linalg.norm(J, 2), rtol=0.0) @ (y - J @ x))
        Z = sla.null_space(np.vstack(Js[: i + 1]))
    return x + Z @ np.linalg.solve(Z.T @ W @ Z, Z.T @ W @ (h - x))


@pytest.mark.parametrize("exponents", [(1.0, 1.0, 1.0, 0.0), (1.0, 2.0, 3.0, 0.0), (2.0, 1.0, 0.0, 1.0)])
def test_E22_strict_order_is_not_needed_without_conflicts(exponents):
    """Equal and reversed task exponents converge to (93)-(94) at order 1 when the tasks do not conflict."""
    rng = np.random.default_rng(22)
    n = 9
    Js, ys = [rng.standard_normal((2, n)) for _ in range(3)], [rng.standard_normal(2) for _ in range(3)]
    W, h = spd(n, rng), rng.standard_normal(n)
    target = _hierarchy_full_rank(Js, ys, W, h)
    r = eps_limit(Js, ys, W, h, eps=EPS, schedule=list(exponents))
    dist = np.linalg.norm(r.solutions - target, axis=1)
    assert dist[-1] < 1e-5 and abs(r.order - 1.0) < 0.1, (dist, r.order)  # an "iff" would forbid this


def test_E22_strict_order_is_needed_with_conflicts():
    rng = np.random.default_rng(23)
    Js, ys, W, h = _conflicting(rng, 3)
    target = _lexicographic(Js, ys, W, h)
    equal = eps_limit(Js, ys, W, h, eps=EPS, schedule=[1.0, 1.0, 1.0, 0.0])
    strict = eps_limit(Js, ys, W, h, eps=EPS, schedule="corrected")
    assert np.linalg.norm(equal.solutions[-1] - target) > 0.1
    assert np.linalg.norm(strict.solutions[-1] - target) < 1e-4


def test_E24_stacked_threshold_is_data_dependent():
    """On exactly conflicting integer stacks (m = 4, n = 8, entries -3..3) the stacked form's error at eps = 2^-14
    spans orders of magnitude across data (measured 9.9e-10 ... 4.6e-4 over seeds 0-19); the structured form stays at
    round-off on every one. No single 'lost below eps ~ 1e-4' holds."""
    p, pW = eps_schedule("corrected", 4)
    e = 2.0**-14
    stacked = []
    for seed in (0, 6, 18, 19):
        Js, ys, W, h = _conflicting(np.random.default_rng(seed))
        ex = exact_regularized(Js, ys, W, h, p, pW, e)  # exact rational arithmetic
        rel = lambda x: np.linalg.norm(x - ex) / np.linalg.norm(ex)  # noqa: E731
        stacked.append(rel(eps_regularized_ik(Js, ys, e, W, h, method="stacked")))
        assert rel(eps_regularized_ik(Js, ys, e, W, h)) < 1e3 * np.finfo(float).eps
    assert max(stacked) / min(stacked) > 1e3, stacked  # one threshold cannot describe all of them


def test_E15_second_order_constant_depends_on_the_data():
    """err/(c kappa) - 1 = K c + O(c^2): K was -36 on one test's data; on other data it is another number."""
    Ks = []
    for seed in (0, 1, 2):
        rng = np.random.default_rng(seed)
        J, y, W, C0, h = rng.standard_normal((2, 5)), rng.standard_normal(2), spd(5, rng), spd(2, rng), rng.standard_normal(5)
        G = J @ np.linalg.solve(W, J.T)
        q75 = h + np.linalg.solve(W, J.T) @ np.linalg.solve(G, y - J @ h)
        kappa = np.linalg.norm(np.linalg.solve(W, J.T) @ np.linalg.solve(G, C0 @ np.linalg.solve(G, y - J @ h)))

        def q_c(c):  # (69) as whitened least squares
            Lw, Lc = np.linalg.cholesky(W), np.linalg.cholesky(c * C0)
            A = np.vstack([sla.solve_triangular(Lc, J, lower=True), Lw.T])
            b = np.concatenate([sla.solve_triangular(Lc, y, lower=True), Lw.T @ h])
            return np.linalg.lstsq(A, b, rcond=None)[0]
        c = 1e-4
        Ks.append((np.linalg.norm(q_c(c) - q75) / (c * kappa) - 1.0) / c)
    assert max(Ks) - min(Ks) > 0.5 * max(abs(k) for k in Ks), Ks


def test_eq50_51_is_eq92_only_under_the_identifications():
    """Forward x task message (50)-(51) = the step (92) with W = S^-1, s = q_{t-1} (the linearisation point) and h = 0."""
    rng = np.random.default_rng(50)
    n = 4
    J1, J2 = rng.standard_normal((2, n)), rng.standard_normal((3, n))
    C1, C2, W = spd(2, rng), spd(3, rng), spd(n, rng)
    q_prev, e1, e2, h = rng.standard_normal(n), rng.standard_normal(2), rng.standard_normal(3), rng.standard_normal(n)
    R = J1.T @ np.linalg.solve(C1, J1) + J2.T @ np.linalg.solve(C2, J2)
    r = J1.T @ np.linalg.solve(C1, e1 + J1 @ q_prev) + J2.T @ np.linalg.solve(C2, e2 + J2 @ q_prev)
    b = np.linalg.solve(R + W, r + W @ q_prev)  # (51) with S^-1 = W, s = q_{t-1}

    def eq92(h_):
        return q_prev + np.linalg.solve(R + W, J1.T @ np.linalg.solve(C1, e1) + J2.T @ np.linalg.solve(C2, e2) + W @ h_)
    np.testing.assert_allclose(b, eq92(np.zeros(n)), rtol=EXACT.rtol, atol=EXACT.atol)
    assert not np.allclose(b, eq92(h), rtol=MID.rtol, atol=MID.atol), "with h != 0 the product is not (92)"
    b_other = np.linalg.solve(R + W, r + W @ (q_prev + 0.1))  # a forward mean other than the linearisation point
    assert not np.allclose(b_other, eq92(np.zeros(n)), rtol=MID.rtol, atol=MID.atol)


def test_E19_simplest_form_is_eq11_with_plus():
    """W^-1 J'(J W^-1 J')^+ = W^-1/2 (J W^-1/2)^+ for a rank-deficient J, where (11) with ^-1 does not exist."""
    rng = np.random.default_rng(19)
    J = rng.standard_normal((3, 5))
    J[2] = J[0] - J[1]
    W = spd(5, rng)
    Wi = np.linalg.inv(W)
    w, U = np.linalg.eigh(W)
    Wmh = U @ np.diag(w**-0.5) @ U.T
    plus = Wi @ J.T @ np.linalg.pinv(J @ Wi @ J.T, rcond=EXACT.rtol)
    np.testing.assert_allclose(plus, Wmh @ np.linalg.pinv(J @ Wmh, rcond=EXACT.rtol), rtol=1e3 * EXACT.rtol,
                               atol=1e3 * EXACT.atol)
    assert np.linalg.matrix_rank(J @ Wi @ J.T) < 3  # so (11) as printed cannot be formed


def test_E35_eq79_needs_h_equal_minus_W_inverse_grad_H():
    rng = np.random.default_rng(35)
    J, ydot, W, gradH = rng.standard_normal((2, 4)), rng.standard_normal(2), spd(4, rng), rng.standard_normal(4)
    truth = kkt_solve(2 * W, 2 * gradH, J, ydot)  # (78) by its KKT system
    np.testing.assert_allclose(motion_rate(J, ydot, W, gradH), truth, rtol=EXACT.rtol, atol=EXACT.atol)
    JW = np.linalg.solve(W, J.T) @ np.linalg.inv(J @ np.linalg.solve(W, J.T))

    def eq75(h):
        return JW @ ydot + (np.eye(4) - JW @ J) @ h
    np.testing.assert_allclose(eq75(-np.linalg.solve(W, gradH)), truth, rtol=EXACT.rtol, atol=EXACT.atol)
    assert not np.allclose(eq75(np.zeros(4)), truth, rtol=MID.rtol, atol=MID.atol), "q -> dq, y -> ydot alone is not (79)"


def test_E36_eq96_needs_W_replaced_by_H():
    rng = np.random.default_rng(36)
    n, d = 5, 2
    J, Jd, qd, yddot = rng.standard_normal((d, n)), rng.standard_normal((d, n)), rng.standard_normal(n), rng.standard_normal(d)
    M, F, H, W, h = 2 * spd(n, rng), rng.standard_normal(n), spd(n, rng), spd(n, rng), rng.standard_normal(n)
    T = J @ np.linalg.inv(M)
    y = yddot - Jd @ qd - T @ F

    def eq75(metric):
        P = np.linalg.solve(metric, T.T) @ np.linalg.inv(T @ np.linalg.solve(metric, T.T))
        return P @ y + (np.eye(n) - P @ T) @ h
    truth = kkt_solve(2 * H, -2 * H @ h, T, y)  # (95) by its KKT system
    np.testing.assert_allclose(operational_space(J, Jd, qd, yddot, M, F, H, h), truth, rtol=1e3 * EXACT.rtol,
                               atol=1e3 * EXACT.atol)
    np.testing.assert_allclose(eq75(H), truth, rtol=1e3 * EXACT.rtol, atol=1e3 * EXACT.atol)
    assert not np.allclose(eq75(W), truth, rtol=MID.rtol, atol=MID.atol), "(75) with its own W is not (96)"

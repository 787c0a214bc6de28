r"""The checkers of the notebooks' exercises (:func:`check`, :data:`EXERCISES`).

Each checker builds its own test data from a fixed seed and computes the truth with code written here, independent of
the library's laws: a whitened least-squares solve (``numpy.linalg.lstsq``), a dense KKT solve, a dense Gaussian
conditioning, a direct simulation, a grid search.  The notebook ``N`` holds the exercises ``"N.1"``, ``"N.2"``, ...
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..exceptions import UnknownNameError
from ..tolerances import HIGH
from .checks import kkt_solve, spd
from .exercises import Exercise, Feedback, compare_choice, compare_function, compare_number

__all__ = ["EXERCISES", "check"]

#: relative tolerance of a *predicted* number (a prediction need not carry every digit)
PREDICT_RTOL = 0.02


def _rng(number: str) -> np.random.Generator:
    return np.random.default_rng([int(p) for p in number.split(".")])


def _whitened_lstsq(J, y, W, C, h):
    """The argmin of ||q||_W + ||y - Jq||_{C^-1} - 2h'Wq, as the stacked least-squares problem (eq. 69 completed)."""
    Lw, Lc = np.linalg.cholesky(W), np.linalg.cholesky(C)
    A = np.vstack([sla.solve_triangular(Lc, J, lower=True), Lw.T])
    b = np.concatenate([sla.solve_triangular(Lc, y, lower=True), Lw.T @ h])
    return np.linalg.lstsq(A, b, rcond=None)[0]


# ---- notebook 1: Gaussians -----------------------------------------------------------------------------------------

def _ex_1_1(fn):
    """The log of the integral of N(x|a,A) N(x|b,B) in 1-D and 2-D, by trapezoidal quadrature on a fine grid."""
    rng = _rng("1.1")

    def quad(a, A, b, B):
        a, A, b, B = map(np.atleast_1d, (a, A, b, B))
        A, B = np.atleast_2d(A), np.atleast_2d(B)
        g = np.arange(-9.0, 9.0 + 1e-9, 0.03 if a.size == 2 else 0.002)
        X = np.stack(np.meshgrid(*([g] * a.size), indexing="ij"), axis=-1).reshape(-1, a.size)

        def pdf(m, S):
            D = X - m
            return np.exp(-0.5 * np.einsum("ki,ij,kj->k", D, np.linalg.inv(S), D)) / np.sqrt(np.linalg.det(2 * np.pi * S))

        return np.log(np.sum(pdf(a, A) * pdf(b, B)) * (g[1] - g[0]) ** a.size)

    cases = [(np.array([0.3]), np.array([[0.5]]), np.array([-0.4]), np.array([[0.8]]))]
    cases.append((rng.normal(size=2) * 0.5, spd(2, rng) * 0.4, rng.normal(size=2) * 0.5, spd(2, rng) * 0.3))
    return compare_function(fn, cases, quad, "log of the normalisation factor", tol=HIGH)


def _ex_1_2(answer):
    F = np.array([[2.0, 0.5], [-0.3, 0.25]])
    return compare_number(answer, 1.0 / abs(np.linalg.det(F)), PREDICT_RTOL, "1/|det F| at k = 0.25")


def _ex_1_3(fn):
    rng = _rng("1.3")
    cases = [(rng.normal(size=(d, n)), spd(d, rng)) for d, n in ((6, 3), (4, 4), (5, 2))]

    def truth(J, C):  # column by column: the weighted least-squares solution of J x = e_k
        Lc = np.linalg.cholesky(C)
        return np.linalg.lstsq(sla.solve_triangular(Lc, J, lower=True), sla.solve_triangular(Lc, np.eye(J.shape[0]),
                                                                                              lower=True), rcond=None)[0]
    return compare_function(fn, cases, truth, "the left inverse J_C^# (12, corrected)")


# ---- notebook 2: LQG and Riccati -----------------------------------------------------------------------------------

def _ex_2_1(fn):
    rng = _rng("2.1")
    cases = []
    for n, m in ((4, 2), (3, 3), (5, 1)):
        cases.append((spd(n, rng), rng.normal(size=(n, n)), rng.normal(size=(n, m)), spd(m, rng)))

    def truth(V, A, B, H):  # u*(x) = argmin u'Hu + (Ax + Bu)'V(Ax + Bu) for x = e_k, as whitened least squares
        Lh, Lv = np.linalg.cholesky(H), np.linalg.cholesky(V)
        M = np.vstack([Lh.T, Lv.T @ B])
        rhs = np.vstack([np.zeros((B.shape[1], A.shape[1])), -Lv.T @ A])
        return -np.linalg.lstsq(M, rhs, rcond=None)[0]  # u* = -K x
    return compare_function(fn, cases, truth, "the feedback gain K of (24)")


def _lq_value(A, B, R, H, Q, T, x0):
    """J_0(x0) of the time-invariant LQG problem by the plain backward recursion on the augmented state (x, 1)."""
    V, c = R.copy(), 0.0
    for _ in range(T):
        S = H + B.T @ V @ B
        c += np.trace(V @ Q)
        V = R + A.T @ V @ A - A.T @ V @ B @ np.linalg.solve(S, B.T @ V @ A)
    return x0 @ V @ x0 + c


def _ex_2_2(answer):
    rng = _rng("2.2")
    A, B, R, H, Q = np.eye(3) + 0.1 * rng.normal(size=(3, 3)), rng.normal(size=(3, 1)), spd(3, rng), spd(1, rng), \
        0.1 * spd(3, rng)
    x0 = rng.normal(size=3)
    base = _lq_value(A, B, R, H, 0 * Q, 20, x0)
    ratio = (_lq_value(A, B, R, H, 2 * Q, 20, x0) - base) / (_lq_value(A, B, R, H, Q, 20, x0) - base)
    return compare_number(answer, ratio, PREDICT_RTOL, "growth factor of the noise price when Q doubles")


def _ex_2_3(answer):
    rng = _rng("2.3")
    A, B, R, H = np.eye(3) + 0.1 * rng.normal(size=(3, 3)), rng.normal(size=(3, 1)), spd(3, rng), spd(1, rng)
    Q1 = 0.01 * spd(3, rng)

    def gap(Q):  # open-loop minus closed-loop expected cost: sum tr(R Sigma_t) - sum tr(V_{t+1} Q)
        S, extra, V, price = np.zeros((3, 3)), 0.0, R.copy(), 0.0
        for _ in range(15):
            S = A @ S @ A.T + Q
            extra += np.trace(R @ S)
            price += np.trace(V @ Q)
            V = R + A.T @ V @ A - A.T @ V @ B @ np.linalg.solve(H + B.T @ V @ B, B.T @ V @ A)
        return extra - price
    return compare_number(answer, gap(4 * Q1) / gap(Q1), PREDICT_RTOL, "growth factor of the open-loop penalty")


# ---- notebook 3: message passing -----------------------------------------------------------------------------------

def _ex_3_1(fn):
    rng = _rng("3.1")
    cases = [(0.1 * spd(n, rng), rng.normal(size=(n, m)), spd(m, rng)) for n, m in ((2, 1), (4, 2), (3, 3))]

    def truth(Q, B, H):  # covariance of x' = B u + xi, u ~ N(0, H^-1), xi ~ N(0, Q): the joint map [B I] of (u, xi)
        G = np.hstack([B, np.eye(Q.shape[0])])
        return G @ sla.block_diag(np.linalg.inv(H), Q) @ G.T
    return compare_function(fn, cases, truth, "Sigma of (31)-(32)")


def _ex_3_2(answer):
    # a dense Gaussian: latent u ~ N(0, H^-1) in R^3, x = G u, task likelihood exp(-1/2 (x'Rx - 2r'x)); with (28)
    # as printed every precision doubles. Ratio of the posterior covariances (printed / corrected):
    rng = _rng("3.2")
    G, H, R = rng.normal(size=(2, 3)), spd(3, rng), spd(2, rng)

    def post_cov(s):
        return G @ np.linalg.inv(s * H + G.T @ (s * R) @ G) @ G.T
    ratio = np.trace(post_cov(2.0)) / np.trace(post_cov(1.0))
    return compare_number(answer, ratio, PREDICT_RTOL, "ratio of posterior covariances, exp(-c) / exp(-c/2)")


def _ex_3_3(fn):
    rng = _rng("3.3")
    cases = []
    for n in (2, 3):
        cases.append((rng.normal(size=n), spd(n, rng), spd(n, rng), rng.normal(size=n), rng.normal(size=(n, n)),
                      rng.normal(size=n), spd(n, rng)))

    def truth(s, S, R, r, A, a, Sigma):  # condition x_{t-1} ~ N(s, S) on the task N[x|r, R], then push through
        prior_prec = np.linalg.inv(S)
        cov = np.linalg.inv(prior_prec + R)
        mean = cov @ (prior_prec @ s + r)
        return np.concatenate([A @ mean + a, (A @ cov @ A.T + Sigma).ravel()])
    return compare_function(lambda *args: np.concatenate([np.ravel(v) for v in fn(*args)]), cases, truth,
                            "one forward step (33), (s_t, S_t)")


# ---- notebook 4: processes and tasks ------------------------------------------------------------------------------

def _ex_4_1(fn):
    def truth(tau):  # simulate (52)-(53) without noise from x = 0 with u = 1: the new state is B u
        qd = 0.0 + tau * 1.0
        q = 0.0 + tau * qd
        return np.array([[q], [qd]])
    return compare_function(fn, [(0.1,), (0.05,), (1.0,)], truth, "B of the pseudo-dynamic process")


def _ex_4_2(fn):
    rng = _rng("4.2")
    cases = [(np.linalg.inv(spd(2, rng)), 0.3 * spd(2, rng), tau) for tau in (0.1, 0.5)]

    def truth(Winv, Q, tau):  # the state noise is (eta_q + tau eta_v, eta_v) = M (eta_q, eta_v)
        d = Q.shape[0]
        M = np.block([[np.eye(d), tau * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
        return M @ sla.block_diag(Winv, Q) @ M.T
    return compare_function(fn, cases, truth, "the noise covariance of (54)/(61), corrected")


def _ex_4_3(fn):
    rng = _rng("4.3")
    cases = [(rng.normal(size=(2, 3)), spd(2, rng), rng.normal(size=2), rng.normal(size=2), rng.normal(size=3))]
    cases.append((rng.normal(size=(3, 4)), spd(3, rng), rng.normal(size=3), rng.normal(size=3), rng.normal(size=4)))

    def truth(J, Cinv, y_star, phi_hat, q_hat):
        # c(q) = ||y* - phi_hat - J (q - q_hat)||^2_{C^-1}: its Hessian/2 and minus half its gradient at q = 0
        n = J.shape[1]

        def c(q):
            e = y_star - phi_hat - J @ (q - q_hat)
            return e @ Cinv @ e
        Hs = np.array([[c(np.eye(n)[i] + np.eye(n)[j]) - c(np.eye(n)[i]) - c(np.eye(n)[j]) + c(np.zeros(n))
                        for j in range(n)] for i in range(n)]) / 2
        g = np.array([c(np.eye(n)[i]) - c(-np.eye(n)[i]) for i in range(n)]) / 2  # exact for a quadratic
        return np.concatenate([Hs.ravel(), -g / 2])
    return compare_function(lambda *a: np.concatenate([np.ravel(v) for v in fn(*a)]), cases, truth,
                            "(R_t, r_t) of (48)-(49) for one task")


# ---- notebook 5: the quadratic loss --------------------------------------------------------------------------------

def _ex_5_1(fn):
    rng = _rng("5.1")
    cases = [(rng.normal(size=(d, n)), rng.normal(size=d), spd(n, rng), spd(d, rng), rng.normal(size=n))
             for d, n in ((2, 5), (4, 3))]
    return compare_function(fn, cases, _whitened_lstsq, "q* of (74)")


def _ex_5_2(answer):
    rng = _rng("5.2")
    J, y, W, C0, h = rng.normal(size=(2, 4)), rng.normal(size=2), spd(4, rng), spd(2, rng), rng.normal(size=4)
    G = J @ np.linalg.solve(W, J.T)
    q75 = h + np.linalg.solve(W, J.T) @ np.linalg.solve(G, y - J @ h)
    err = [np.linalg.norm(_whitened_lstsq(J, y, W, c * C0, h) - q75) for c in (1e-5, 1e-6)]
    return compare_number(answer, err[1] / err[0], PREDICT_RTOL, "error ratio when c shrinks tenfold")


def _ex_5_3(answer):
    rng = _rng("5.3")
    J, y, W0, C = rng.normal(size=(5, 3)), rng.normal(size=5), spd(3, rng), spd(5, rng)
    h1, h2 = rng.normal(size=3), 10 * rng.normal(size=3)
    moved = [np.linalg.norm(_whitened_lstsq(J, y, w * W0, C, h1) - _whitened_lstsq(J, y, w * W0, C, h2))
             for w in (1e-4, 1e-8)]
    limit = 0.0 if moved[1] < 1e-3 * moved[0] else moved[1]  # first order in w: the limit's movement is 0
    try:
        value = float(answer)
    except (TypeError, ValueError):
        return False, f"expected a number, got {answer!r}"
    ok = abs(value - limit) <= 1e-6
    return ok, (f"how far the W -> 0 limit moves when h changes: you said {value:.3g}; "
                f"computed: {moved[0]:.1e} at w = 1e-4, {moved[1]:.1e} at w = 1e-8")


# ---- notebook 6: IK control laws -----------------------------------------------------------------------------------

def _ex_6_1(fn):
    rng = _rng("6.1")
    cases = [(rng.normal(size=(2, 3)), rng.normal(size=2), spd(3, rng), rng.normal(size=3)) for _ in range(2)]
    cases.append((rng.normal(size=(3, 7)), rng.normal(size=3), spd(7, rng), rng.normal(size=7)))

    def truth(J, ydot, W, gradH):  # KKT of min dq'W dq + 2 gradH'dq s.t. J dq = ydot
        return kkt_solve(2 * W, 2 * gradH, J, ydot)
    return compare_function(fn, cases, truth, "motion rate control (79)")


def _two_link_speed(e):
    l1, l2 = 0.5, 0.4
    J = np.array([[-l1 * np.sin(0.0) - l2 * np.sin(e), -l2 * np.sin(e)], [l1 + l2 * np.cos(e), l2 * np.cos(e)]])
    return np.linalg.norm(np.linalg.solve(J, np.array([1.0, 0.0])))


def _ex_6_2(answer):
    ratio = _two_link_speed(1e-4) / _two_link_speed(1e-3)
    return compare_number(answer, ratio, PREDICT_RTOL, "growth of the hard law's joint speed when eps shrinks tenfold")


def _ex_6_3(answer):
    c = 1e-4
    s = np.geomspace(1e-6, 1e2, 200_001)  # |dq| along one singular direction: s / (s^2 + c), maximised on a grid
    return compare_number(answer, float(np.max(s / (s**2 + c))), PREDICT_RTOL, "largest |dq| of the soft law")


# ---- notebook 7: prioritized IK and the eps-limit ------------------------------------------------------------------

def _ex_7_1(fn):
    rng = _rng("7.1")
    cases = []
    for d, n in ((2, 4), (3, 5)):
        J = rng.integers(-2, 3, size=(d, n)).astype(float)
        J[-1] = J[0] + J[1] if d == 3 else J[-1]  # rank deficient for d = 3
        cases.append((J, spd(n, rng)))

    def truth(J, W):  # the W-weighted Moore-Penrose inverse, minimum-W-norm least-squares, via an orthonormal basis
        L = np.linalg.cholesky(W)  # ||x||_W = ||L'x||: x = L^-T z, z = (J L^-T)^+ b with scipy's SVD-based pinv
        Li = np.linalg.inv(L).T
        return Li @ sla.pinv(J @ Li)
    return compare_function(fn, cases, truth, "the W-weighted pseudo-inverse")


def _eps_distance(p, pW, eps_pair, seed):
    """The distance of the eps-regularised solution to the hierarchy, conflicting 3-task stack, by float least squares."""
    rng = np.random.default_rng(seed)
    n = 7
    J1, J2, J3 = (rng.integers(-3, 4, size=(2, n)).astype(float) for _ in range(3))
    J2[0], J3[0] = J1[0] - J1[1], J2[1] + J1[0]
    Js, ys = [J1, J2, J3], [rng.normal(size=2) for _ in range(3)]
    W, h = spd(n, rng), rng.normal(size=n)
    x, Z = np.zeros(n), np.eye(n)  # brute-force hierarchy: level by level on scipy null-space bases
    for i, (J, y) in enumerate(zip(Js, ys)):
        x = x + Z @ (sla.pinv(J @ Z, atol=1e-10 * np.linalg.norm(J, 2), rtol=0.0) @ (y - J @ x))
        Z = sla.null_space(np.vstack(Js[: i + 1]))
    target = x + Z @ np.linalg.solve(Z.T @ W @ Z, Z.T @ W @ (h - x))
    out = []
    for e in eps_pair:
        Lw = np.linalg.cholesky(e ** pW * W)
        A = np.vstack([J * e ** (-pi / 2) for J, pi in zip(Js, p)] + [Lw.T])
        b = np.concatenate([y * e ** (-pi / 2) for y, pi in zip(ys, p)] + [Lw.T @ h])
        out.append(np.linalg.norm(np.linalg.lstsq(A, b, rcond=None)[0] - target))
    return out


def _ex_7_2(answer):
    def order(pW):
        d = _eps_distance((2.0, 1.0, 0.0), pW, (2.0**-8, 2.0**-10), 72)
        return np.log(d[1] / d[0]) / np.log(2.0**-2)
    orders = {pW: order(pW) for pW in range(3)}
    smallest = min(pW for pW, o in orders.items() if abs(o - 1.0) < 0.05)
    ok, msg = compare_number(answer, smallest, 0.0, "the smallest integer p_W")
    return ok, msg + "; fitted orders for p_W = 0, 1, 2: " + ", ".join(f"{o:.2f}" for o in orders.values())


def _ex_7_3(answer):
    rng = np.random.default_rng(73)  # three non-conflicting tasks: the stacked J has full row rank 6 < n = 8
    n = 8
    Js, ys = [rng.normal(size=(2, n)) for _ in range(3)], [rng.normal(size=2) for _ in range(3)]
    W, h = spd(n, rng), rng.normal(size=n)
    J, y = np.vstack(Js), np.concatenate(ys)
    target = kkt_solve(2 * W, -2 * W @ h, J, y)  # all tasks exact, then closest to h: the hierarchy
    dist = []
    for e in (1e-3, 1e-5):
        Lw = np.linalg.cholesky(W)
        A, b = np.vstack([J / np.sqrt(e), Lw.T]), np.concatenate([y / np.sqrt(e), Lw.T @ h])
        dist.append(np.linalg.norm(np.linalg.lstsq(A, b, rcond=None)[0] - target))
    converges = bool(dist[1] < 0.1 * dist[0])  # order 1: the ratio is about 1e-2
    return compare_choice(answer, converges, "equal exponents (1, 1, 1) converge without conflicts")


# ---- notebook 8: operational space control ------------------------------------------------------------------------

def _ex_8_1(fn):
    rng = _rng("8.1")
    cases = []
    for d, n in ((3, 7), (2, 4)):
        M = spd(n, rng) * 2
        cases.append((rng.normal(size=(d, n)), rng.normal(size=(d, n)), rng.normal(size=n), rng.normal(size=d), M,
                      rng.normal(size=n), rng.normal(size=n)))

    def truth(J, Jdot, qd, yddot, M, F, h):  # (95) with H = M^-1 by its KKT system
        T = J @ np.linalg.inv(M)
        Hm = np.linalg.inv(M)
        return kkt_solve(2 * Hm, -2 * Hm @ h, T, yddot - Jdot @ qd - T @ F)
    return compare_function(fn, cases, truth, "the OSC torque (96) with H = M^-1")


def _ex_8_2(answer):
    rng = _rng("8.2")
    n, d = 7, 3
    J, Jdot, qd, yddot, M, F, h = (rng.normal(size=(d, n)), rng.normal(size=(d, n)), rng.normal(size=n),
                                   rng.normal(size=d), 2 * spd(n, rng), rng.normal(size=n), rng.normal(size=n))
    T = J @ np.linalg.inv(M)
    acc = []
    for H in (np.linalg.inv(M), np.eye(n), np.diag(rng.uniform(0.1, 2.0, n))):
        u = kkt_solve(2 * H, -2 * H @ h, T, yddot - Jdot @ qd - T @ F)
        acc.append(J @ np.linalg.solve(M, u + F) + Jdot @ qd)
    same = bool(np.allclose(acc[0], acc[1]) and np.allclose(acc[0], acc[2]))
    return compare_choice(answer, not same, "the task acceleration depends on H")


def _ex_8_3(answer):
    t = np.linspace(0.0, 1.0, 100_001)
    kp = 100.0  # critically damped: e'' = -2 sqrt(kp) e' - kp e, e(0) = 0, e'(0) = 1 -> e(t) = t exp(-sqrt(kp) t)
    e = t * np.exp(-np.sqrt(kp) * t)
    return compare_number(answer, float(t[np.argmax(e)]), PREDICT_RTOL, "time of the largest task error [s]")


#: every exercise, by number; what the answer is, and its checker
EXERCISES: dict[str, Exercise] = {ex.number: ex for ex in (
    Exercise("1.1", "a function log_factor(a, A, b, B) -> float: log of the integral of N(x|a,A) N(x|b,B)", _ex_1_1),
    Exercise("1.2", "a number: the factor 1/|det F| of (6) for k = 0.25", _ex_1_2),
    Exercise("1.3", "a function left_inverse(J, C) -> (n, d) array: J_C^# of (12), corrected", _ex_1_3),
    Exercise("2.1", "a function gain(V, A, B, H) -> (m, n) array: K of (24)", _ex_2_1),
    Exercise("2.2", "a number: by what factor the noise price sum tr(V Q) grows when Q doubles", _ex_2_2),
    Exercise("2.3", "a number: by what factor the open-loop penalty grows when the noise's standard deviation doubles",
             _ex_2_3),
    Exercise("3.1", "a function transition_cov(Q, B, H) -> (n, n) array: Sigma of (32)", _ex_3_1),
    Exercise("3.2", "a number: posterior covariance with (28) as printed divided by the one with exp(-c/2), Q = 0",
             _ex_3_2),
    Exercise("3.3", "a function forward_step(s, S, R, r, A, a, Sigma) -> (s_next, S_next): one step of (33)", _ex_3_3),
    Exercise("4.1", "a function B_pseudo(tau) -> (2, 1) array: B of the pseudo-dynamic process, n = 1", _ex_4_1),
    Exercise("4.2", "a function noise_cov(Winv, Q, tau) -> (2d, 2d) array: the state noise of (52)-(53)", _ex_4_2),
    Exercise("4.3", "a function task_terms(J, Cinv, y_star, phi_hat, q_hat) -> (R, r): (48)-(49) for one task", _ex_4_3),
    Exercise("5.1", "a function q_star(J, y, W, C, h) -> (n,) array: (74)", _ex_5_1),
    Exercise("5.2", "a number: error(c/10) / error(c) of the soft solution against (75) for small c", _ex_5_2),
    Exercise("5.3", "a number: how far the W -> 0 limit moves when h changes, for J of full column rank", _ex_5_3),
    Exercise("6.1", "a function my_motion_rate(J, ydot, W, gradH) -> (n,) array: (79)", _ex_6_1),
    Exercise("6.2", "a number: the factor by which the hard law's |dq| grows when the elbow angle shrinks tenfold",
             _ex_6_2),
    Exercise("6.3", "a number: the largest |dq| the regularised law gives for W = I, C = 1e-4 I, |ydot| = 1", _ex_6_3),
    Exercise("7.1", "a function weighted_pinv(J, W) -> (n, d) array: the W-weighted Moore-Penrose inverse of E19",
             _ex_7_1),
    Exercise("7.2", "a number: the smallest integer exponent p_W of W_eps = eps^p_W W for which the notes' task "
             "exponents converge to (93)-(94) at order 1", _ex_7_2),
    Exercise("7.3", "True or False: without conflicting tasks, equal exponents C_i = eps I converge to (93)-(94)",
             _ex_7_3),
    Exercise("8.1", "a function osc_torque(J, Jdot, qd, yddot, M, F, h) -> (n,) array: (96) with H = M^-1", _ex_8_1),
    Exercise("8.2", "True or False: the task acceleration that (96) produces depends on the choice of H", _ex_8_2),
    Exercise("8.3", "a number: the time [s] at which the task error of 8.2 (K_p = 100, critically damped) peaks",
             _ex_8_3),
)}


def check(number: str, answer) -> Feedback:
    """Check an answer to exercise ``number``.

    Parameters
    ----------
    number : str
        E.g. ``"6.2"``; see :data:`EXERCISES`.
    answer : object
        ``None`` if not answered yet (the feedback then repeats what is asked).

    Returns
    -------
    Feedback
        Displays itself in a notebook; ``.correct`` is ``True``, ``False`` or ``None``.

    Raises
    ------
    UnknownNameError
        If there is no such exercise.
    """
    if number not in EXERCISES:
        raise UnknownNameError(f"no exercise {number!r}; there are {sorted(EXERCISES)}")
    ex = EXERCISES[number]
    if answer is None:
        return Feedback(number, None, f"Asked: {ex.asks}")
    correct, message = ex.checker(answer)
    return Feedback(number, bool(correct), message)

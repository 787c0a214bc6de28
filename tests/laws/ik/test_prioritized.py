"""Prioritised IK (93)-(94): against a brute-force lexicographic least-squares solve, projector identities, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla

from qpcontrol import DimensionError, InputError, NonConvexError
from qpcontrol.laws.ik.prioritized import prioritized_ik, weighted_pinv
from qpcontrol.linalg import weighted_pinv_right
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT


def lexicographic(Js, ys, W, h):
    """Brute force, independent of the code: successive null-space bases (scipy) and lstsq per level.

    Level i: the minimum-norm least-squares u of J_i Z u = y_i - J_i x (``scipy.linalg.pinv`` with the
    absolute cut 1e-10 ||J_i||: for a dependent task J_i Z is pure round-off, and a cut relative to its
    own largest singular value would invert noise), then the null space of
    the stacked Jacobians so far from ``scipy.linalg.null_space``; last, min ||x + Z u - h||_W by a dense solve.
    Returns the solution and the per-level residuals J_i x - y_i.
    """
    n = W.shape[0]
    x, Z = np.zeros(n), np.eye(n)
    for i, (J, y) in enumerate(zip(Js, ys)):
        if Z.shape[1]:
            u = sla.pinv(J @ Z, atol=EXACT.rtol * np.linalg.norm(J, 2), rtol=0.0) @ (y - J @ x)
            x = x + Z @ u
        Z = sla.null_space(np.vstack(Js[: i + 1]))
    if Z.shape[1]:
        x = x + Z @ np.linalg.solve(Z.T @ W @ Z, Z.T @ W @ (h - x))
    return x, [J @ x - y for J, y in zip(Js, ys)]


def integer(rng, *shape):
    """Small integers, so that dependent rows built from them are exactly dependent in floating point."""
    return rng.integers(-3, 4, size=shape).astype(float)


def stack(rng, kind, n=7):
    """Task stacks: full rank, exactly conflicting, over-determined, and with a fully dependent task."""
    if kind == "full_rank":
        Js = [rng.standard_normal((d, n)) for d in (2, 3, 1)]
    elif kind == "conflicting":  # task 2 and 3 each have a row that higher tasks already fix
        J1 = integer(rng, 3, n)
        J2 = integer(rng, 3, n)
        J2[0] = J1[0] - 2 * J1[2]
        J3 = integer(rng, 2, n)
        J3[1] = J1[1] + J2[2]
        Js = [J1, J2, J3]
    elif kind == "overdetermined":  # sum d_i = 9 > n = 7: the last task loses rank
        Js = [rng.standard_normal((3, n)) for _ in range(3)]
    elif kind == "dependent":  # task 2 lies entirely in the row space of task 1
        J1 = integer(rng, 3, n)
        Js = [J1, integer(rng, 2, 3) @ J1, integer(rng, 2, n)]
    ys = [rng.standard_normal(J.shape[0]) for J in Js]
    return Js, ys


KINDS = ["full_rank", "conflicting", "overdetermined", "dependent"]
EXPECTED_RANKS = {"full_rank": (2, 3, 1), "conflicting": (3, 2, 1), "overdetermined": (3, 3, 1), "dependent": (3, 0, 2)}


@pytest.mark.parametrize("weighted", [False, True], ids=["W=I", "W=SPD"])
@pytest.mark.parametrize("kind", KINDS)
def test_matches_brute_force_lexicographic(rng, kind, weighted):
    Js, ys = stack(rng, kind)
    n = Js[0].shape[1]
    W = random_spd(rng, n, cond=20.0) if weighted else np.eye(n)
    h = rng.standard_normal(n)
    sol = prioritized_ik(Js, ys, W if weighted else None, h)
    ref, residuals = lexicographic(Js, ys, W, h)
    np.testing.assert_allclose(sol.dq, ref, rtol=EXACT.rtol, atol=EXACT.atol * 10)
    assert sol.ranks == EXPECTED_RANKS[kind]
    # the level iterates achieve the brute-force optimal errors of their own level
    for i, (J, y) in enumerate(zip(Js, ys)):
        np.testing.assert_allclose(J @ sol.dq_levels[i] - y, residuals[i], atol=EXACT.atol * 10)


def test_first_task_exact_and_later_tasks_least_squares(rng):
    """(94)'s text: task 1 (full row rank) is met exactly; task 2 as well as possible given task 1."""
    Js, ys = stack(rng, "conflicting")
    sol = prioritized_ik(Js, ys)
    np.testing.assert_allclose(Js[0] @ sol.dq, ys[0], atol=EXACT.atol)
    # "as best as possible": no point that keeps task 1 exact does better on task 2 (sampled directions)
    Z = sla.null_space(Js[0])
    best = np.linalg.norm(Js[1] @ sol.dq - ys[1])
    for _ in range(200):
        other = sol.dq + Z @ rng.standard_normal(Z.shape[1])
        assert np.linalg.norm(Js[1] @ other - ys[1]) >= best - EXACT.atol
    assert best > 0.1  # the tasks really conflict


@pytest.mark.parametrize("kind", KINDS)
def test_projectors_are_W_orthogonal_and_annihilate_higher_tasks(rng, kind):
    Js, ys = stack(rng, kind)
    n = Js[0].shape[1]
    W = random_spd(rng, n, cond=20.0)
    sol = prioritized_ik(Js, ys, W)
    np.testing.assert_array_equal(sol.N[0], np.eye(n))
    for i in range(1, len(Js) + 1):
        N = sol.N[i]
        np.testing.assert_allclose(N @ N, N, atol=EXACT.atol)
        np.testing.assert_allclose(W @ N, N.T @ W, atol=EXACT.atol * 10)  # W-orthogonal (W N symmetric)
        for j in range(i):
            np.testing.assert_allclose(Js[j] @ N, 0, atol=EXACT.atol * 10)
        stacked_rank = np.linalg.matrix_rank(np.vstack(Js[:i]))
        assert np.linalg.matrix_rank(N) == n - stacked_rank
        # h enters only through the last projector (94)
    h = rng.standard_normal(n)
    np.testing.assert_allclose(prioritized_ik(Js, ys, W, h).dq - sol.dq, sol.N[-1] @ h, atol=EXACT.atol * 10)


def _sqrt_inv(W):
    lam, V = np.linalg.eigh(W)
    return (V / np.sqrt(lam)) @ V.T


@pytest.mark.parametrize("kind", KINDS)
def test_literal_recursion_93_with_the_W_weighted_moore_penrose_inverse(rng, kind):
    """Transcription of (93)-(94) with J^#W = W^-1/2 pinv(J W^-1/2) (symmetric square root, scipy pinv).

    The cut is absolute, 1e-10 ||J_i W^-1/2||: a cut relative to the largest singular value of J̄_i itself
    (numpy's pinv) inverts round-off when task i depends on the tasks above it (errata E21).
    """
    Js, ys = stack(rng, kind)
    n = Js[0].shape[1]
    W = random_spd(rng, n, cond=20.0)
    h = rng.standard_normal(n)
    S = _sqrt_inv(W)
    N, dq = np.eye(n), np.zeros(n)
    Ns = [N]
    for J, y in zip(Js, ys):
        Jbar = J @ N
        P = S @ sla.pinv(Jbar @ S, atol=EXACT.rtol * np.linalg.norm(J @ S, 2), rtol=0.0)
        dq = dq + P @ (y - J @ dq)
        N = N - P @ Jbar
        Ns.append(N)
    sol = prioritized_ik(Js, ys, W, h)
    np.testing.assert_allclose(sol.dq, dq + N @ h, rtol=EXACT.rtol, atol=EXACT.atol * 10)
    np.testing.assert_allclose(sol.N, np.array(Ns), atol=EXACT.atol * 10)


def test_euclidean_pseudo_inverse_is_not_W_minimal(rng):
    """With W != I, (93)-(94) with numpy's pinv meets the tasks but not min ||dq - h||_W (errata E19)."""
    Js, ys = stack(rng, "full_rank")
    n = Js[0].shape[1]
    W = random_spd(rng, n, cond=50.0)
    h = rng.standard_normal(n)
    N, dq = np.eye(n), np.zeros(n)
    for J, y in zip(Js, ys):
        P = np.linalg.pinv(J @ N)
        dq, N = dq + P @ (y - J @ dq), N - P @ (J @ N)
    euclid = dq + N @ h
    ref, _ = lexicographic(Js, ys, W, h)
    for J, y in zip(Js, ys):  # same task values ...
        np.testing.assert_allclose(J @ euclid, J @ ref, atol=EXACT.atol * 10)
    cost = lambda x: (x - h) @ W @ (x - h)  # noqa: E731
    assert cost(euclid) > cost(ref) * (1 + 1e-3)  # ... but a worse W-norm
    np.testing.assert_allclose(prioritized_ik(Js, ys, W, h).dq, ref, atol=EXACT.atol * 10)


def test_eq11_does_not_exist_for_conflicting_tasks(rng):
    """(11) needs J̄ of full row rank; under conflict J̄_2 is rank deficient (errata E20)."""
    Js, ys = stack(rng, "conflicting")
    Jbar2 = Js[1] @ sla.null_space(Js[0]) @ sla.null_space(Js[0]).T
    assert np.linalg.matrix_rank(Jbar2) < Jbar2.shape[0]
    with pytest.raises(InputError, match="full row rank"):
        weighted_pinv_right(Jbar2, np.eye(Jbar2.shape[1]))


def test_weighted_pinv_penrose_conditions_and_eq11(rng):
    W = random_spd(rng, 6, cond=30.0)
    J = integer(rng, 4, 6)
    J[3] = J[0] + J[1]  # rank 3
    X = weighted_pinv(J, W)
    np.testing.assert_allclose(J @ X @ J, J, atol=EXACT.atol * 10)
    np.testing.assert_allclose(X @ J @ X, X, atol=EXACT.atol * 10)
    np.testing.assert_allclose(J @ X, (J @ X).T, atol=EXACT.atol * 10)
    np.testing.assert_allclose(W @ X @ J, (W @ X @ J).T, atol=EXACT.atol * 10)
    # min-W-norm least squares, by brute force: any lstsq point projected W-orthogonally off the null space
    y = rng.standard_normal(4)
    x0 = np.linalg.lstsq(J, y, rcond=None)[0]
    Z = sla.null_space(J)
    x_ref = x0 - Z @ np.linalg.solve(Z.T @ W @ Z, Z.T @ W @ x0)
    np.testing.assert_allclose(X @ y, x_ref, atol=EXACT.atol * 10)
    Jf = rng.standard_normal((3, 6))  # full row rank: eq. (11)
    np.testing.assert_allclose(weighted_pinv(Jf, W), weighted_pinv_right(Jf, W), atol=EXACT.atol)


def test_rank_tolerance_drops_a_nearly_dependent_direction(rng):
    J1 = rng.standard_normal((2, 5))
    J2 = np.vstack([J1[0] + 1e-13 * rng.standard_normal(5), rng.standard_normal(5)])
    y = [rng.standard_normal(2), rng.standard_normal(2)]
    dropped = prioritized_ik([J1, J2], y)
    assert dropped.ranks == (2, 1)
    assert np.linalg.norm(dropped.dq) < 100
    kept = prioritized_ik([J1, J2], y, rcond=0.0)  # keeps sigma ~ 1e-13: a huge, meaningless velocity
    assert kept.ranks == (2, 2) and np.linalg.norm(kept.dq) > 1e6


BAD = [
    (lambda J, y: ([], []), InputError, r"at least one task"),
    (lambda J, y: (J, y[:1]), DimensionError, r"one target per task \(2\); got 1"),
    (lambda J, y: ([J[0], J[1][:, :3]], y), DimensionError, r"`Js\[1\]` must have shape \(\*, 4\); got shape \(2, 3\)"),
    (lambda J, y: (J, [y[0], y[1][:1]]), DimensionError, r"`ydots\[1\]` must have shape \(2,\)"),
    (lambda J, y: ([J[0], np.zeros((0, 4))], [y[0], np.zeros(0)]), InputError, r"`Js\[1\]` must have at least one row"),
    (lambda J, y: ([J[0], np.full((2, 4), np.nan)], y), InputError, r"`Js\[1\]\[0, 0\]` is NaN"),
]


@pytest.mark.parametrize("make,exc,msg", BAD, ids=["empty", "count", "columns", "target", "no-rows", "nan"])
def test_bad_tasks(rng, make, exc, msg):
    J = [rng.standard_normal((2, 4)), rng.standard_normal((2, 4))]
    y = [rng.standard_normal(2), rng.standard_normal(2)]
    Js, ys = make(J, y)
    copies = [a.copy() for a in Js], [a.copy() for a in ys]
    with pytest.raises(exc, match=msg):
        prioritized_ik(Js, ys)
    for a, b in zip(Js + ys, copies[0] + copies[1]):
        np.testing.assert_array_equal(a, b)


def test_bad_W_h_rcond(rng):
    J = [rng.standard_normal((2, 4))]
    y = [rng.standard_normal(2)]
    W = -np.eye(4)
    with pytest.raises(NonConvexError, match=r"`W` must be symmetric positive definite"):
        prioritized_ik(J, y, W)
    np.testing.assert_array_equal(W, -np.eye(4))
    with pytest.raises(DimensionError, match=r"`W` must have shape \(4, 4\)"):
        prioritized_ik(J, y, np.eye(3))
    with pytest.raises(DimensionError, match=r"`h` must have shape \(4,\)"):
        prioritized_ik(J, y, None, np.zeros(3))
    with pytest.raises(InputError, match=r"`rcond` must lie in \[0, 1\)"):
        prioritized_ik(J, y, rcond=1.5)


def test_relative_pinv_cut_inverts_round_off_for_a_dependent_task(rng):
    """The literal (93) with numpy's pinv (cut relative to J̄_i's own largest singular value) blows up
    when task i lies in the row space of the tasks above; the rank cut must be relative to J_i (E21)."""
    Js, ys = stack(rng, "dependent")
    n = Js[0].shape[1]
    N, dq = np.eye(n), np.zeros(n)
    for J, y in zip(Js, ys):
        P = np.linalg.pinv(J @ N, rcond=EXACT.rtol)
        dq, N = dq + P @ (y - J @ dq), N - P @ (J @ N)
    ref, _ = lexicographic(Js, ys, np.eye(n), np.zeros(n))
    assert np.linalg.norm(dq - ref) > 1e3
    np.testing.assert_allclose(prioritized_ik(Js, ys).dq, ref, atol=EXACT.atol * 10)


def test_rank_deficient_first_task_is_only_least_squares(rng):
    """'The first task rate is guaranteed to be fulfilled exactly' needs J_1 of full row rank (E21)."""
    J1 = integer(rng, 3, 6)
    J1[2] = J1[0] + J1[1]
    y1 = np.array([1.0, 1.0, 0.0])  # inconsistent with the dependent row
    J2, y2 = rng.standard_normal((2, 6)), rng.standard_normal(2)
    sol = prioritized_ik([J1, J2], [y1, y2])
    ref, residuals = lexicographic([J1, J2], [y1, y2], np.eye(6), np.zeros(6))
    np.testing.assert_allclose(J1 @ sol.dq - y1, residuals[0], atol=EXACT.atol * 10)
    assert np.linalg.norm(residuals[0]) > 1.0 and sol.ranks == (2, 2)

"""Every exercise of the notebooks: its reference solution passes its checker, and a plausible wrong answer -- often
the notes' formula as printed -- is rejected. Each notebook poses exactly the exercises the registry holds."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from scipy import stats

from qpcontrol.exceptions import UnknownNameError
from qpcontrol.teaching.checkers import EXERCISES, check

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
inv = np.linalg.inv


def _msqrt_inv(W):
    w, U = np.linalg.eigh(W)
    return U @ np.diag(w**-0.5) @ U.T


# reference solutions, written from the notes' (corrected) formulas
REFERENCE = {
    "1.1": lambda a, A, b, B: stats.multivariate_normal(np.atleast_1d(b), np.atleast_2d(A) + np.atleast_2d(B)).logpdf(
        np.atleast_1d(a)),
    "1.2": 1 / 0.65,
    "1.3": lambda J, C: np.linalg.solve(J.T @ inv(C) @ J, J.T @ inv(C)),
    "2.1": lambda V, A, B, H: np.linalg.solve(H + B.T @ V @ B, B.T @ V @ A),
    "2.2": 2.0,
    "2.3": 4.0,
    "3.1": lambda Q, B, H: Q + B @ inv(H) @ B.T,
    "3.2": 0.5,
    "3.3": lambda s, S, R, r, A, a, Sigma: (a + A @ inv(inv(S) + R) @ (inv(S) @ s + r), Sigma + A @ inv(inv(S) + R) @ A.T),
    "4.1": lambda tau: np.array([[tau**2], [tau]]),
    "4.2": lambda Winv, Q, tau: np.block([[Winv + tau**2 * Q, tau * Q], [tau * Q, Q]]),
    "4.3": lambda J, Cinv, y_star, phi_hat, q_hat: (J.T @ Cinv @ J, J.T @ Cinv @ (y_star - phi_hat + J @ q_hat)),
    "5.1": lambda J, y, W, C, h: inv(W) @ J.T @ np.linalg.solve(J @ inv(W) @ J.T + C, y - J @ h) + h,
    "5.2": 0.1,
    "5.3": 0.0,
    "6.1": lambda J, ydot, W, g: (inv(W) @ J.T @ inv(J @ inv(W) @ J.T)) @ ydot
    - (np.eye(J.shape[1]) - inv(W) @ J.T @ inv(J @ inv(W) @ J.T) @ J) @ inv(W) @ g,
    "6.2": 10.0,
    "6.3": 50.0,
    "7.1": lambda J, W: _msqrt_inv(W) @ np.linalg.pinv(J @ _msqrt_inv(W), rcond=1e-10),
    "7.2": 1,
    "7.3": True,
    "8.1": lambda J, Jd, qd, yddot, M, F, h: (lambda T: J.T @ inv(T @ J.T) @ (yddot - Jd @ qd - T @ F)
                                              + (np.eye(M.shape[0]) - J.T @ inv(T @ J.T) @ T) @ h)(J @ inv(M)),
    "8.2": False,
    "8.3": 0.1,
}

# plausible wrong answers: the notes' uncorrected formula where there is one, else a classic slip
WRONG = {
    "1.1": lambda a, A, b, B: stats.multivariate_normal(np.atleast_1d(b), np.atleast_2d(A)).logpdf(np.atleast_1d(a)),
    "1.2": 1 / np.linalg.norm(np.array([[2.0, 0.5], [-0.3, 0.25]]), 2),  # |F| read as a norm (E1)
    "1.3": lambda J, C: inv(J @ inv(C) @ J.T) @ J.T @ inv(C),  # (12) as printed (E2): does not even type-check
    "2.1": lambda V, A, B, H: np.linalg.solve(H, B.T @ V @ A),  # B'VB forgotten
    "2.2": 4.0,  # as if the price were quadratic in Q
    "2.3": 2.0,  # as if it were linear in the standard deviation... of the variance
    "3.1": lambda Q, B, H: Q + B @ H @ B.T,  # H where H^-1 belongs
    "3.2": 1.0,  # "nothing changes" is true of the mean only
    "3.3": lambda s, S, R, r, A, a, Sigma: (a + A @ s, Sigma + A @ S @ A.T),  # the task not absorbed
    "4.1": lambda tau: np.array([[tau**2], [1.0]]),  # (55) as printed (E10)
    "4.2": lambda Winv, Q, tau: sla.block_diag(Winv, Q),  # (54)/(61) as printed (E11)
    "4.3": lambda J, Cinv, y_star, phi_hat, q_hat: (J.T @ Cinv @ J, J.T @ Cinv @ (y_star - phi_hat)),  # J q_hat dropped
    "5.1": lambda J, y, W, C, h: inv(W) @ J.T @ np.linalg.solve(J @ inv(W) @ J.T + C, y),  # h forgotten
    "5.2": 0.01,
    "5.3": 1.0,
    "6.1": lambda J, ydot, W, g: np.linalg.pinv(J) @ ydot - (np.eye(J.shape[1]) - np.linalg.pinv(J) @ J) @ g,  # W = I
    "6.2": 100.0,
    "6.3": 1e4,  # 1/c instead of 1/(2 sqrt c)
    "7.1": lambda J, W: np.linalg.pinv(J),  # the Euclidean pseudo-inverse (E19)
    "7.2": 0,  # the notes' schedule (E22)
    "7.3": False,  # E22's "iff" as first written
    "8.1": lambda J, Jd, qd, yddot, M, F, h: (lambda T: T.T @ inv(T @ T.T) @ (yddot - Jd @ qd - T @ F)
                                              + (np.eye(M.shape[0]) - T.T @ inv(T @ T.T) @ T) @ h)(J @ inv(M)),  # H = I
    "8.2": True,
    "8.3": 0.2,
}


def test_every_exercise_has_a_reference_and_a_wrong_answer():
    assert set(REFERENCE) == set(EXERCISES) == set(WRONG)


@pytest.mark.parametrize("number", sorted(EXERCISES))
def test_reference_passes(number):
    fb = check(number, REFERENCE[number])
    assert fb.correct is True, str(fb)


@pytest.mark.parametrize("number", sorted(EXERCISES))
def test_wrong_answer_fails(number):
    fb = check(number, WRONG[number])
    assert fb.correct is False, str(fb)


def test_unanswered_and_unknown():
    fb = check("6.2", None)
    assert fb.correct is None and "Asked:" in fb.message and "not answered yet" in str(fb)
    assert "<p" in fb._repr_html_()
    with pytest.raises(UnknownNameError, match="9.9"):
        check("9.9", 1.0)


@pytest.mark.parametrize("answer", ["ten", [1, 2], np.nan, lambda *a: 1 / 0])
def test_malformed_answers_are_wrong_not_errors(answer):
    for number in ("6.2", "6.1", "7.3"):
        assert check(number, answer).correct is False


def test_notebooks_pose_exactly_the_registry():
    posed = set()
    for path in NOTEBOOKS.glob("0[1-8]_*.py"):
        found = re.findall(r'check\("(\d+\.\d+)"', path.read_text(encoding="utf-8"))
        N = path.name[1]
        assert 3 <= len(found) <= 4 and all(f.startswith(f"{N}.") for f in found), (path.name, found)
        posed.update(found)
    assert posed == set(EXERCISES)

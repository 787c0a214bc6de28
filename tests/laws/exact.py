r"""Exact rational references for the closed forms of seed section 3 (eqs. 69-96).

Every float of the data is a dyadic rational; :class:`fractions.Fraction` Gaussian elimination on
the exact normal equations (or KKT system) of that rationalised data gives the true minimiser of
the problem *as stored*, independent of its conditioning.  The normal equations are exact here:
they square the condition number only in floating point.  The answer is rounded to float64 once,
at the end (a relative error of at most eps/2 per entry).

Also the yardstick of the graded tests: the least-squares condition number of the whitened stack
(Wedin's bound, Higham, *Accuracy and Stability*, 2nd ed., Thm. 20.1), against which a
backward-stable method's error is ``<= c * cond * eps`` with ``c = tolerances.STABLE_FACTOR``.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import scipy.linalg as sla

Matrix = list[list[Fraction]]


def rational(a) -> Matrix:
    """The exact rational value of a float matrix (or vector, as a column)."""
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    return [[Fraction(float(v)) for v in row] for row in a]


def matmul(A: Matrix, B: Matrix) -> Matrix:
    Bt = list(zip(*B))
    return [[sum((x * y for x, y in zip(row, col)), Fraction(0)) for col in Bt] for row in A]


def add(A: Matrix, B: Matrix) -> Matrix:
    return [[x + y for x, y in zip(r, s)] for r, s in zip(A, B)]


def sub(A: Matrix, B: Matrix) -> Matrix:
    return [[x - y for x, y in zip(r, s)] for r, s in zip(A, B)]


def transpose(A: Matrix) -> Matrix:
    return [list(c) for c in zip(*A)]


def solve(A: Matrix, B: Matrix) -> Matrix:
    """``A^{-1} B`` exactly (Gauss-Jordan with a nonzero pivot); ``A`` must be nonsingular."""
    n = len(A)
    M = [list(A[i]) + list(B[i]) for i in range(n)]
    for k in range(n):
        p = next(i for i in range(k, n) if M[i][k] != 0)
        M[k], M[p] = M[p], M[k]
        piv = M[k][k]
        M[k] = [v / piv for v in M[k]]
        for i in range(n):
            f = M[i][k]
            if i != k and f != 0:
                M[i] = [a - f * b for a, b in zip(M[i], M[k])]
    return [row[n:] for row in M]


def to_float(A: Matrix) -> np.ndarray:
    out = np.array([[float(v) for v in row] for row in A])
    return out[:, 0] if out.shape[1] == 1 else out


def soft(J, y, W, C, h=None) -> np.ndarray:
    r"""The minimiser of (69): :math:`(J^\top C^{-1} J + W) q = J^\top C^{-1} y + W h`, exactly."""
    n = np.shape(J)[1]
    Jr, Wr = rational(J), rational(W)
    Z = solve(rational(C), [a + b for a, b in zip(Jr, rational(y))])  # C^-1 [J | y]
    G = matmul(transpose(Jr), Z)  # [J'C^-1 J | J'C^-1 y]
    A = [row[:n] for row in add([row[:n] for row in G], Wr)]
    b = [[row[n]] for row in G]
    if h is not None:
        b = add(b, matmul(Wr, rational(h)))
    return to_float(solve(A, b))


def hard(J, y, W, h=None) -> np.ndarray:
    r"""The solution of (77), :math:`\min \|q\|_W - 2h^\top W q` s.t. :math:`Jq = y`, from its exact KKT system."""
    d, n = np.shape(J)
    Jr, Wr = rational(J), rational(W)
    rhs = matmul(Wr, rational(h)) if h is not None else [[Fraction(0)] for _ in range(n)]
    K = [Wr[i] + [Jr[k][i] for k in range(d)] for i in range(n)] + [Jr[k] + [Fraction(0)] * d for k in range(d)]
    return to_float(solve(K, rhs + rational(y)))[:n]


def lexicographic2(J1, y1, J2, y2) -> np.ndarray:
    r"""Two strict levels: :math:`J_1 q = y_1`, then :math:`\min \|J_2 q - y_2\|^2` (unique: ``[J1; J2]`` of rank n)."""
    d1, n = np.shape(J1)
    J1r, J2r = rational(J1), rational(J2)
    H = matmul(transpose(J2r), J2r)
    g = matmul(transpose(J2r), rational(y2))
    K = [H[i] + [J1r[k][i] for k in range(d1)] for i in range(n)] + [J1r[k] + [Fraction(0)] * d1 for k in range(d1)]
    return to_float(solve(K, g + rational(y1)))[:n]


def stack_condition(J, y, W, C, x, h=None) -> float:
    r"""The least-squares condition number of the whitened stack :math:`A = (L_C^{-1} J; L_W^\top)` at ``x``.

    :math:`\kappa(A)\,(1 + \kappa(A)\,\|r\| / (\|A\|\|x\|))` plus the conditions of the whitening
    factors themselves (:math:`\kappa(L_C)`, :math:`\kappa(L_W)`: a backward error in ``C`` or ``W``
    reaches the answer through them), with :math:`r` the residual of the stack at the true ``x``.
    """
    Lc, Lw = np.linalg.cholesky(C), np.linalg.cholesky(W)
    A = np.vstack([sla.solve_triangular(Lc, J, lower=True), Lw.T])
    s = np.linalg.svd(A, compute_uv=False)
    kappa = s[0] / s[-1]
    b = np.r_[sla.solve_triangular(Lc, y, lower=True), Lw.T @ h if h is not None else np.zeros(len(x))]
    r = np.linalg.norm(A @ x - b)
    return kappa * (1 + kappa * r / (s[0] * max(np.linalg.norm(x), np.finfo(float).tiny))) + np.linalg.cond(Lc) + np.linalg.cond(Lw)


def graded_matrix(rng: np.random.Generator, d: int, n: int, cond: float) -> np.ndarray:
    """A random ``(d, n)`` matrix ``U diag(s) V^T`` with singular values graded from 1 down to ``1/cond``."""
    k = min(d, n)
    U, _ = np.linalg.qr(rng.standard_normal((d, d)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    S = np.zeros((d, n))
    S[range(k), range(k)] = np.logspace(0, -np.log10(cond), k)
    return U @ S @ V.T


def relative_error(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.linalg.norm(x - ref) / max(np.linalg.norm(ref), np.finfo(float).tiny))


def condition(A) -> float:
    """The 2-norm condition number of ``A`` (largest over smallest singular value)."""
    s = np.linalg.svd(np.atleast_2d(A), compute_uv=False)
    return float(s[0] / s[-1])


def hard_condition(J, W) -> float:
    r"""The condition of the minimum-norm problem (77): :math:`\kappa(J L_W^{-\top}) + \kappa(L_W)`.

    A consistent underdetermined system has no residual term (Higham, Thm. 21.1)."""
    Lw = np.linalg.cholesky(W)
    return condition(sla.solve_triangular(Lw, np.asarray(J, dtype=float).T, lower=True)) + condition(Lw)

r"""Infinite-horizon LQR: the discrete algebraic Riccati equation by the structured doubling algorithm.

The fixed point of the time-invariant recursion of :mod:`qpcontrol.laws.lqg` (``a = 0``),

.. math:: V = R + A^\top V A - A^\top V B (H + B^\top V B)^{-1} B^\top V A,

is computed by the doubling iteration (Chu, Fan, Lin 2005) with
:math:`G_0 = B H^{-1} B^\top`, :math:`P_0 = R`, :math:`A_0 = A`:

.. math::
    W_k = I + G_k P_k,\quad A_{k+1} = A_k W_k^{-1} A_k,\quad
    G_{k+1} = G_k + A_k W_k^{-1} G_k A_k^\top,\quad
    P_{k+1} = P_k + A_k^\top P_k W_k^{-1} A_k,

which converges quadratically: :math:`P_k` equals the Riccati recursion
iterated :math:`2^k` times from :math:`V = R`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_matrix, as_symmetric
from ..exceptions import DimensionError, SolverFailed

__all__ = ["dare", "DareResult"]


@dataclass(frozen=True)
class DareResult:
    """``V`` (n, n), the stationary gain ``K`` (m, n) of ``u = -K x``, iterations and residual."""

    V: NDArray[np.float64]
    K: NDArray[np.float64]
    iterations: int
    residual: float


def dare(A: ArrayLike, B: ArrayLike, R: ArrayLike, H: ArrayLike, *, tol: float = 1e-13,
         max_iter: int = 60) -> DareResult:
    """Stabilising solution of the DARE by structured doubling (module docstring).

    Parameters
    ----------
    A : (n, n); B : (n, m); R : (n, n) symmetric PSD; H : (m, m) symmetric positive definite
    tol : float
        Stop when ``||P_{k+1} - P_k||_inf <= tol * max(1, ||P_{k+1}||_inf)``.
    max_iter : int

    Raises
    ------
    DimensionError
        On shape mismatch.
    SolverFailed
        If the iteration does not converge (e.g. (A, B) not stabilisable): no stabilising solution.
    """
    Am = as_matrix(A, "A")
    n = Am.shape[0]
    if Am.shape != (n, n):
        raise DimensionError(f"`A` must be square; got shape {Am.shape}")
    Bm = as_matrix(B, "B", (n, None))
    m = Bm.shape[1]
    Rm = as_symmetric(R, "R", n, definite="psd")
    Hm = as_symmetric(H, "H", m, definite="pd")
    Ak, Gk, Pk = Am.copy(), Bm @ np.linalg.solve(Hm, Bm.T), Rm.copy()
    eye = np.eye(n)
    with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected and reported below
        return _doubling(Am, Bm, Rm, Hm, Ak, Gk, Pk, eye, tol, max_iter)


def _doubling(Am, Bm, Rm, Hm, Ak, Gk, Pk, eye, tol, max_iter) -> DareResult:  # noqa: ANN001
    from scipy.linalg import lapack

    n = eye.shape[0]
    dot = np.dot
    for k in range(1, max_iter + 1):
        _, _, WiAG, info = lapack.dgesv(eye + dot(Gk, Pk), np.hstack([Ak, Gk]))  # W^-1 [A_k G_k]
        if info != 0:
            break
        WiA, WiG = WiAG[:, :n], WiAG[:, n:]
        dP = dot(Ak.T, dot(Pk, WiA))
        Pk = Pk + dP
        Gk = Gk + dot(dot(Ak, WiG), Ak.T)
        Ak = dot(Ak, WiA)
        if not np.all(np.isfinite(Pk)):
            break
        if np.max(np.abs(dP)) <= tol * max(1.0, np.max(np.abs(Pk))):
            Pk = 0.5 * (Pk + Pk.T)
            S = Hm + Bm.T @ Pk @ Bm
            K = np.linalg.solve(S, Bm.T @ Pk @ Am)
            res = Rm + Am.T @ Pk @ Am - Am.T @ Pk @ Bm @ K - Pk
            return DareResult(Pk, K, k, float(np.max(np.abs(res))))
    raise SolverFailed(f"DARE: the doubling iteration did not converge in {max_iter} steps; "
                       "(A, B) may not be stabilisable: no stabilising solution", status="max_iter")

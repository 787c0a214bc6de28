r"""Infinite-horizon LQR: the discrete algebraic Riccati equation by the structured doubling algorithm.

The fixed point of the time-invariant recursion (seed eqs. 24-27, corrected as in
:mod:`qpcontrol.laws.lqg.riccati`, with ``a = 0``),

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

from ..._validation import as_matrix, as_scalar, as_symmetric
from ...exceptions import DimensionError, InputError, SolverFailed
from ...tolerances import RANK_RTOL, STABILITY_MARGIN
from ._checks import as_count

__all__ = ["dare", "DareResult"]


@dataclass(frozen=True)
class DareResult:
    r"""The stabilising DARE solution.

    Attributes
    ----------
    V : ndarray (n, n)
    K : ndarray (m, n)
        Stationary gain of ``u = -K x``.
    iterations : int
    residual : float
        :math:`\|R + A^\top V A - A^\top V B K - V\|_\infty`.
    spectral_radius : float
        Of the closed loop :math:`A - BK`; below 1 (checked).
    """

    V: NDArray[np.float64]
    K: NDArray[np.float64]
    iterations: int
    residual: float
    spectral_radius: float


def dare(A: ArrayLike, B: ArrayLike, R: ArrayLike, H: ArrayLike, *, tol: float = 1e-13,
         max_iter: int = 60) -> DareResult:
    r"""Stabilising solution of the DARE by structured doubling (module docstring).

    The answer is checked: the closed loop :math:`A - BK` must have spectral radius below
    ``1 - STABILITY_MARGIN`` (:mod:`qpcontrol.tolerances`).  When it does not, or the iteration
    does not converge, the PBH tests on the eigenvalues of ``A`` on or outside the unit circle
    say why: :math:`\operatorname{rank}[A - \lambda I,\ B] < n` (not stabilisable) or
    :math:`\operatorname{rank}[A - \lambda I;\ R^{1/2}] < n` (not detectable: an unstable mode
    the cost does not see, so the minimal solution leaves it uncontrolled).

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
    InputError
        On bad ``tol`` or ``max_iter``.
    SolverFailed
        If there is no stabilising solution: the message names the failing condition
        ((A, B) not stabilisable, (A, R^{1/2}) not detectable) and the eigenvalue, or the
        closed-loop spectral radius when both PBH tests pass.
    """
    Am = as_matrix(A, "A")
    n = Am.shape[0]
    if Am.shape != (n, n) or n < 1:
        raise DimensionError(f"`A` must be a square (n, n) matrix; got shape {Am.shape}")
    Bm = as_matrix(B, "B", (n, None))
    m = Bm.shape[1]
    Rm = as_symmetric(R, "R", n, definite="psd")
    Hm = as_symmetric(H, "H", m, definite="pd")
    tol = as_scalar(tol, "tol")
    if not tol > 0:
        raise InputError(f"`tol` must be > 0; got {tol}")
    max_iter = as_count(max_iter, "max_iter")
    Ak, Gk, Pk = Am.copy(), Bm @ np.linalg.solve(Hm, Bm.T), Rm.copy()
    eye = np.eye(n)
    with np.errstate(over="ignore", invalid="ignore"):  # divergence is detected and reported below
        res = _doubling(Am, Bm, Rm, Hm, Ak, Gk, Pk, eye, tol, max_iter)
    if res is None:
        raise SolverFailed(f"DARE: the doubling iteration did not converge in {max_iter} steps: "
                           + _diagnosis(Am, Bm, Rm), status="max_iter")
    if not res.spectral_radius < 1.0 - STABILITY_MARGIN:
        raise SolverFailed(f"DARE: the solution is not stabilising (closed-loop spectral radius "
                           f"{res.spectral_radius:.6g} >= 1): " + _diagnosis(Am, Bm, Rm), status="solver_error")
    return res


def _diagnosis(A: NDArray[np.float64], B: NDArray[np.float64], R: NDArray[np.float64]) -> str:
    """Which PBH test fails on the eigenvalues of ``A`` on or outside the unit circle."""
    n = A.shape[0]
    w, U = np.linalg.eigh(R)
    Rh = (U * np.sqrt(np.maximum(w, 0.0))) @ U.T  # R^{1/2}
    scale_c = max(1.0, float(np.linalg.norm(np.hstack([A, B]), 2)))
    scale_o = max(1.0, float(np.linalg.norm(np.vstack([A, Rh]), 2)))
    worst_c: tuple[float, complex] | None = None
    worst_o: tuple[float, complex] | None = None
    for lam in np.linalg.eigvals(A):
        if abs(lam) < 1.0 - STABILITY_MARGIN:
            continue
        Al = A - lam * np.eye(n)
        sc = float(np.linalg.svd(np.hstack([Al, B.astype(complex)]), compute_uv=False)[-1]) / scale_c
        so = float(np.linalg.svd(np.vstack([Al, Rh.astype(complex)]), compute_uv=False)[-1]) / scale_o
        if worst_c is None or sc < worst_c[0]:
            worst_c = (sc, lam)
        if worst_o is None or so < worst_o[0]:
            worst_o = (so, lam)
    if worst_c is None or worst_o is None:
        return "A has no eigenvalue on or outside the unit circle, yet no stabilising solution was found"
    if worst_c[0] <= RANK_RTOL:
        return (f"(A, B) is not stabilisable: the eigenvalue {_fmt(worst_c[1])} of A (|lambda| >= 1) is "
                f"uncontrollable (PBH: rank [A - lambda I, B] < {n}, relative sigma_min {worst_c[0]:.2g}); "
                "no stabilising solution exists")
    if worst_o[0] <= RANK_RTOL:
        return (f"(A, R^1/2) is not detectable: the eigenvalue {_fmt(worst_o[1])} of A (|lambda| >= 1) is "
                f"unobservable by the cost R (PBH: rank [A - lambda I; R^1/2] < {n}, relative sigma_min "
                f"{worst_o[0]:.2g}); the minimal solution leaves that mode uncontrolled")
    return (f"both PBH tests pass (smallest relative sigma_min: stabilisability {worst_c[0]:.2g} at eigenvalue "
            f"{_fmt(worst_c[1])}, detectability {worst_o[0]:.2g} at {_fmt(worst_o[1])}): the problem is too "
            "ill-conditioned for the doubling iteration")


def _fmt(lam: complex) -> str:
    return f"{lam.real:.6g}" if abs(lam.imag) <= 1e-12 * max(1.0, abs(lam)) else f"{lam:.6g}"


def _doubling(Am, Bm, Rm, Hm, Ak, Gk, Pk, eye, tol, max_iter) -> DareResult | None:  # noqa: ANN001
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
            rho = float(np.max(np.abs(np.linalg.eigvals(Am - Bm @ K))))
            return DareResult(Pk, K, k, float(np.max(np.abs(res))), rho)
    return None

"""The notebooks' checks: round-off comparisons, Monte-Carlo tests and small ground-truth solvers.

Every notebook states a claim of the notes and checks it against something independent; the comparisons it uses
live here, once, with their tolerances taken from :mod:`qpcontrol.tolerances` (nothing is invented inline).

* :func:`close` -- a deterministic claim, equal up to the given tier (``EXACT`` by default);
* :func:`mc_check`, :func:`mc_moments` -- a Monte-Carlo claim, the estimate within ``z`` standard errors;
* :func:`kkt_solve` -- the minimiser of an equality-constrained QP by one dense KKT solve, the ground truth of the
  IK and operational-space notebooks;
* :func:`spd` -- a random, well-conditioned symmetric positive definite matrix for test data;
* :func:`fast_mode` -- whether the test suite asked for a short run (``QPCONTROL_FAST=1``).
"""

from __future__ import annotations

import os

import numpy as np

from ..tolerances import EXACT, Tolerance

__all__ = ["Z", "close", "fast_mode", "kkt_solve", "mc_check", "mc_moments", "spd"]

#: Monte-Carlo checks pass when the estimate is within ``Z`` standard errors of the claim (a false alarm has
#: probability about 6e-5 per check; the notebooks seed their generators, so every run is identical).
Z = 4.0


def fast_mode() -> bool:
    """``True`` when ``QPCONTROL_FAST=1``: the test suite's short run (fewer samples, same checks).

    Returns
    -------
    bool
        Whether the environment variable ``QPCONTROL_FAST`` is ``"1"``.
    """
    return os.environ.get("QPCONTROL_FAST") == "1"


def close(actual, desired, tol: Tolerance = EXACT, scale: float = 1.0, err_msg: str = "") -> None:
    """Assert ``|actual - desired| <= scale (atol + rtol |desired|)`` elementwise.

    Parameters
    ----------
    actual, desired : array_like
        The computed value and the independent one.
    tol : Tolerance
        The tier (:mod:`qpcontrol.tolerances`); ``EXACT`` (round-off of dense linear algebra) by default.
    scale : float
        A factor on both tolerances, for quantities whose round-off grows with a stated condition number.
    err_msg : str
        Text added to the failure message.

    Raises
    ------
    AssertionError
        If any entry differs by more than the tolerance.
    """
    np.testing.assert_allclose(actual, desired, rtol=tol.rtol * scale, atol=tol.atol * scale, err_msg=err_msg)


def mc_check(values, expected, what: str, weights=None, z: float = Z):
    r"""Assert that the (weighted) sample mean of ``values`` equals ``expected`` within ``z`` standard errors.

    Without weights the estimate is the sample mean, with standard error ``std / sqrt(k)``.  With weights
    :math:`w_i` it is the self-normalised importance-sampling mean :math:`\bar v = \sum w_i v_i / \sum w_i`, whose
    delta-method standard error is :math:`\sqrt{\sum w_i^2 (v_i - \bar v)^2} / \sum w_i`.

    Parameters
    ----------
    values : array_like, shape (k, ...)
        One sample per row.
    expected : array_like
        The claimed mean (broadcast against one row).
    what : str
        Named in the failure message.
    weights : array_like, shape (k,), optional
        Importance weights.
    z : float
        How many standard errors are allowed (:data:`Z` by default).

    Returns
    -------
    mean, se : numpy.ndarray
        The estimate and its standard error.

    Raises
    ------
    AssertionError
        If an entry of the estimate is more than ``z`` standard errors from the claim.
    """
    values = np.asarray(values, dtype=float)
    if weights is None:
        mean = values.mean(axis=0)
        se = values.std(axis=0, ddof=1) / np.sqrt(values.shape[0])
    else:
        w = np.asarray(weights, dtype=float).reshape((-1,) + (1,) * (values.ndim - 1))
        mean = (w * values).sum(axis=0) / w.sum()
        se = np.sqrt((w**2 * (values - mean) ** 2).sum(axis=0)) / w.sum()
    err = np.abs(mean - expected)
    assert np.all(err <= z * se), f"{what}: estimate {mean} vs claim {expected}, error {err} > {z} x s.e. {se}"
    return mean, se


def mc_moments(X, mean, cov, what: str, weights=None, z: float = Z) -> None:
    r"""Check the mean and every covariance entry of samples ``X`` against a claimed Gaussian.

    Parameters
    ----------
    X : array_like, shape (k, n)
        Samples, one per row.
    mean : array_like, shape (n,)
        The claimed mean.
    cov : array_like, shape (n, n)
        The claimed covariance: checked as the mean of :math:`(x - \mu)(x - \mu)^\top` with :func:`mc_check`.
    what : str
        Named in failure messages.
    weights : array_like, shape (k,), optional
        Importance weights (see :func:`mc_check`).
    z : float
        How many standard errors are allowed.
    """
    X = np.asarray(X, dtype=float)
    mc_check(X, mean, f"{what}: mean", weights, z)
    D = X - mean
    mc_check(np.einsum("ki,kj->kij", D, D), cov, f"{what}: covariance", weights, z)


def kkt_solve(P, c, A, b) -> np.ndarray:
    r"""Ground truth: the minimiser of :math:`\tfrac12 x^\top P x + c^\top x` such that :math:`Ax = b`.

    One dense solve of the KKT system :math:`\begin{pmatrix}P & A^\top\\ A & 0\end{pmatrix}
    \begin{pmatrix}x\\ \mu\end{pmatrix} = \begin{pmatrix}-c\\ b\end{pmatrix}`, independent of every closed form
    of the notes.

    Parameters
    ----------
    P : array_like, shape (n, n)
        Symmetric, positive definite on the null space of ``A``.
    c : array_like, shape (n,)
        The linear term.
    A : array_like, shape (m, n)
        Full row rank.
    b : array_like, shape (m,)
        The right-hand side.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The primal part of the solution.
    """
    P, A = np.asarray(P, dtype=float), np.atleast_2d(np.asarray(A, dtype=float))
    n, m = P.shape[0], A.shape[0]
    K = np.block([[P, A.T], [A, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-np.asarray(c, dtype=float), np.asarray(b, dtype=float)]))[:n]


def spd(n: int, rng: np.random.Generator) -> np.ndarray:
    r"""A random, well-conditioned symmetric positive definite matrix, :math:`MM^\top/n + I`.

    Parameters
    ----------
    n : int
        The size.
    rng : numpy.random.Generator
        The source of the standard normal matrix :math:`M`.

    Returns
    -------
    numpy.ndarray, shape (n, n)
        Eigenvalues at least 1.
    """
    M = rng.standard_normal((n, n))
    return M @ M.T / n + np.eye(n)

r"""Gaussian algebra of section 1 of the seed notes (eqs. 1-9), in moment and canonical form.

* moment form (eq. 1): :math:`\mathcal N(x|a, A)`, mean ``a``, covariance ``A``;
* canonical form (eq. 2): :math:`\mathcal N[x|h, \Lambda] = \mathcal N(x|\Lambda^{-1}h, \Lambda^{-1})`.

Products return the resulting Gaussian *and* the log of the scalar factor
(eqs. 3-5); linear transforms return the log of :math:`1/|\det F|` (eqs. 6-8).
Determinants and solves go through Cholesky factors; results are symmetrised.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Union

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ._validation import as_array, as_matrix, as_symmetric, as_vector
from .exceptions import DimensionError, InputError

__all__ = ["Gaussian", "CanonicalGaussian", "product", "linear_transform", "joint", "marginal", "condition"]

_LOG2PI = np.log(2.0 * np.pi)


def _chol(S: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    try:
        return np.asarray(np.linalg.cholesky(S), dtype=np.float64)
    except np.linalg.LinAlgError:
        raise InputError(f"`{name}` is not positive definite") from None


def _freeze(obj: object, vec: str, mat: str) -> None:
    """Validate, copy and make read-only the vector and SPD matrix fields of a frozen Gaussian."""
    v = as_vector(getattr(obj, vec), vec)
    if v.size == 0:
        raise DimensionError(f"`{vec}` must have at least one entry (a Gaussian of dimension 0 is no density); "
                             "got shape (0,)")
    M = as_symmetric(getattr(obj, mat), mat, v.size, definite="pd")
    for name, arr in ((vec, v), (mat, M)):
        arr.setflags(write=False)
        object.__setattr__(obj, name, arr)


def _gaussian(g: object, name: str) -> None:
    if not isinstance(g, (Gaussian, CanonicalGaussian)):
        raise InputError(f"`{name}` must be a Gaussian or CanonicalGaussian; got {type(g).__name__}")


def _sampling(rng: object, size: object) -> int:
    """Check the arguments of ``sample``; return ``size`` as an int."""
    if not isinstance(rng, np.random.Generator):
        raise InputError(f"`rng` must be a numpy.random.Generator (e.g. numpy.random.default_rng(42)); "
                         f"got {type(rng).__name__}")
    if isinstance(size, (bool, np.bool_)) or not isinstance(size, numbers.Integral) or int(size) < 1:
        raise InputError(f"`size` must be an integer >= 1; got {size!r}")
    return int(size)


def _points(x: ArrayLike, dim: int) -> tuple[NDArray[np.float64], bool]:
    """``x`` as finite points, shape (k, n), and whether one point (shape (n,)) was given."""
    X = as_array(x, "x")  # real, finite (a NaN point has no density), rectangular
    if X.ndim not in (1, 2) or X.shape[-1:] != (dim,):
        raise DimensionError(f"`x` must have shape ({dim},) or (k, {dim}); got shape {X.shape}")
    return np.atleast_2d(X), X.ndim == 1


def _logdet(L: NDArray[np.float64]) -> float:
    return 2.0 * float(np.sum(np.log(np.diag(L))))


def _inv_spd(S: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    L = _chol(S, name)
    Li = sla.solve_triangular(L, np.eye(S.shape[0]), lower=True)
    out = Li.T @ Li
    return 0.5 * (out + out.T)


@dataclass(frozen=True)
class Gaussian:
    r"""Moment form :math:`\mathcal N(x|a, A)` (eq. 1); ``cov`` must be symmetric positive definite.

    Attributes
    ----------
    mean : ndarray, shape (n,)
    cov : ndarray, shape (n, n)
    """

    mean: NDArray[np.float64]
    cov: NDArray[np.float64]

    def __post_init__(self) -> None:
        _freeze(self, "mean", "cov")

    @property
    def dim(self) -> int:
        """Dimension ``n``."""
        return self.mean.size

    def to_canonical(self) -> CanonicalGaussian:
        r"""The same density as :math:`\mathcal N[x | A^{-1}a, A^{-1}]`."""
        Lam = _inv_spd(self.cov, "cov")
        return CanonicalGaussian(Lam @ self.mean, Lam)

    def to_moment(self) -> Gaussian:
        """Itself."""
        return self

    def logpdf(self, x: ArrayLike) -> NDArray[np.float64] | float:
        r""":math:`\log \mathcal N(x|a,A) = -\tfrac12[(x-a)^\top A^{-1}(x-a) + \log|2\pi A|]`; ``x`` of shape (n,) or (k, n)."""
        X, single = _points(x, self.dim)
        L = _chol(self.cov, "cov")
        Z = sla.solve_triangular(L, (X - self.mean).T, lower=True)
        out = -0.5 * (np.sum(Z * Z, axis=0) + self.dim * _LOG2PI + _logdet(L))
        return float(out[0]) if single else out

    def pdf(self, x: ArrayLike) -> NDArray[np.float64] | float:
        """Density value(s) at ``x``."""
        return np.exp(self.logpdf(x))

    def sample(self, rng: np.random.Generator, size: int = 1) -> NDArray[np.float64]:
        """``size`` samples, shape (size, n), drawn with ``rng``.

        Raises
        ------
        InputError
            If ``rng`` is not a :class:`numpy.random.Generator` or ``size`` not an integer >= 1.
        """
        size = _sampling(rng, size)
        L = _chol(self.cov, "cov")
        return self.mean + rng.standard_normal((size, self.dim)) @ L.T


@dataclass(frozen=True)
class CanonicalGaussian:
    r"""Canonical form :math:`\mathcal N[x|h, \Lambda]` (eq. 2), a normalised density with mean :math:`\Lambda^{-1}h`.

    Attributes
    ----------
    h : ndarray, shape (n,)
    Lambda : ndarray, shape (n, n)
        Symmetric positive definite precision.
    """

    h: NDArray[np.float64]
    Lambda: NDArray[np.float64]

    def __post_init__(self) -> None:
        _freeze(self, "h", "Lambda")

    @property
    def dim(self) -> int:
        """Dimension ``n``."""
        return self.h.size

    def to_moment(self) -> Gaussian:
        r""":math:`\mathcal N(x|\Lambda^{-1}h, \Lambda^{-1})`."""
        L = _chol(self.Lambda, "Lambda")
        mean = sla.cho_solve((L, True), self.h)
        return Gaussian(mean, _inv_spd(self.Lambda, "Lambda"))

    def to_canonical(self) -> CanonicalGaussian:
        """Itself."""
        return self

    def logpdf(self, x: ArrayLike) -> NDArray[np.float64] | float:
        r"""Eq. (2): :math:`-\tfrac12 x^\top\Lambda x + x^\top h - \tfrac12 h^\top\Lambda^{-1}h - \tfrac12\log|2\pi\Lambda^{-1}|`."""
        X, single = _points(x, self.dim)
        L = _chol(self.Lambda, "Lambda")
        mu = sla.cho_solve((L, True), self.h)
        quad = np.einsum("ki,ij,kj->k", X, self.Lambda, X)
        out = -0.5 * quad + X @ self.h - 0.5 * self.h @ mu - 0.5 * (self.dim * _LOG2PI - _logdet(L))
        return float(out[0]) if single else out

    def pdf(self, x: ArrayLike) -> NDArray[np.float64] | float:
        """Density value(s) at ``x``."""
        return np.exp(self.logpdf(x))

    def sample(self, rng: np.random.Generator, size: int = 1) -> NDArray[np.float64]:
        """``size`` samples, shape (size, n).

        Raises
        ------
        InputError
            If ``rng`` is not a :class:`numpy.random.Generator` or ``size`` not an integer >= 1.
        """
        size = _sampling(rng, size)
        return self.to_moment().sample(rng, size)


AnyGaussian = Union[Gaussian, CanonicalGaussian]


def product(g1: AnyGaussian, g2: AnyGaussian) -> tuple[CanonicalGaussian, float]:
    r"""Product of two Gaussian densities in ``x`` (eqs. 3-5, any mix of forms).

    .. math::
        \mathcal N[x|h_1,\Lambda_1]\,\mathcal N[x|h_2,\Lambda_2]
        = \mathcal N[x|h_1+h_2, \Lambda_1+\Lambda_2]\;
          \mathcal N(\Lambda_1^{-1}h_1 \,|\, \Lambda_2^{-1}h_2, \Lambda_1^{-1}+\Lambda_2^{-1})

    Returns
    -------
    (CanonicalGaussian, float)
        The normalised product and the log of the scalar factor.

    Raises
    ------
    DimensionError
        If the two factors have different dimensions.
    InputError
        If a factor is not a Gaussian.
    """
    _gaussian(g1, "g1")
    _gaussian(g2, "g2")
    if g1.dim != g2.dim:
        raise DimensionError(f"cannot multiply Gaussians of dimensions {g1.dim} and {g2.dim}")
    c1, c2 = g1.to_canonical(), g2.to_canonical()
    m1, m2 = g1.to_moment(), g2.to_moment()
    factor = Gaussian(m2.mean, m1.cov + m2.cov).logpdf(m1.mean)
    return CanonicalGaussian(c1.h + c2.h, c1.Lambda + c2.Lambda), float(factor)


def linear_transform(g: AnyGaussian, F: ArrayLike, f: ArrayLike | None = None) -> tuple[AnyGaussian, float]:
    r"""The density :math:`x \mapsto \mathcal N(Fx + f | a, A)` as a Gaussian in ``x`` (eqs. 6-8).

    .. math:: \mathcal N(Fx + f|a, A) = \tfrac{1}{|\det F|}\,\mathcal N(x | F^{-1}(a-f), F^{-1}AF^{-\top})

    ``|F|`` in the notes must be read as :math:`|\det F|` (errata E1);
    ``F`` must be square and invertible.  A canonical input gives a
    canonical output (eq. 8): :math:`\mathcal N[x|F^\top(h - \Lambda f), F^\top\Lambda F]`.

    Returns
    -------
    (Gaussian or CanonicalGaussian, float)
        The Gaussian in ``x`` and :math:`\log(1/|\det F|)`.

    Raises
    ------
    DimensionError, InputError
        If ``g`` is not a Gaussian, ``F`` is not square of the right size, singular, or so ill-conditioned
        that the moments in ``x`` overflow.
    """
    _gaussian(g, "g")
    Fm = as_matrix(F, "F", (g.dim, g.dim))
    fv = np.zeros(g.dim) if f is None else as_vector(f, "f", g.dim)
    sign, logabs = np.linalg.slogdet(Fm)
    if sign == 0 or not np.isfinite(logabs):
        raise InputError("`F` must be invertible for eqs. (6)-(8); use joint() for a rank-deficient map")
    if isinstance(g, CanonicalGaussian):
        return CanonicalGaussian(Fm.T @ (g.h - g.Lambda @ fv), Fm.T @ g.Lambda @ Fm), -logabs
    lu = sla.lu_factor(Fm)
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused below, naming F
        mean = sla.lu_solve(lu, g.mean - fv, check_finite=False)
        Fi_A = sla.lu_solve(lu, g.cov, check_finite=False)
        cov = sla.lu_solve(lu, Fi_A.T, check_finite=False).T
    if not (np.isfinite(mean).all() and np.isfinite(cov).all()):
        raise InputError(f"`F` is too ill-conditioned for eqs. (6)-(8): F^-1 (a - f) or F^-1 A F^-T overflows "
                         f"float64 (cond(F) = {np.linalg.cond(Fm):.3g}, |det F| = exp({logabs:.4g})); rescale x "
                         "or use joint()")
    return Gaussian(mean, 0.5 * (cov + cov.T)), -logabs


def joint(gx: Gaussian, F: ArrayLike, b: ArrayLike, B: ArrayLike) -> Gaussian:
    r"""Eq. (9): :math:`\mathcal N(x|a,A)\,\mathcal N(y|b+Fx, B)` as one Gaussian over :math:`(x, y)`.

    .. math::
        \mathcal N\!\left(\begin{pmatrix}x\\y\end{pmatrix}\middle|
        \begin{pmatrix}a\\b+Fa\end{pmatrix},
        \begin{pmatrix}A & AF^\top\\ FA & B+FAF^\top\end{pmatrix}\right)

    Raises
    ------
    DimensionError
        If ``F``, ``b``, ``B`` do not fit each other or ``gx``.
    InputError
        If ``gx`` is not a Gaussian.
    """
    _gaussian(gx, "gx")
    gx = gx.to_moment()
    Fm = as_matrix(F, "F", (None, gx.dim))
    bv = as_vector(b, "b", Fm.shape[0])
    Bm = as_symmetric(B, "B", Fm.shape[0], definite="pd")
    A = gx.cov
    AFt = A @ Fm.T
    cov = np.block([[A, AFt], [AFt.T, Bm + Fm @ AFt]])
    return Gaussian(np.concatenate([gx.mean, bv + Fm @ gx.mean]), 0.5 * (cov + cov.T))


def _index(idx: ArrayLike, n: int, name: str) -> NDArray[np.int64]:
    """Coordinates from distinct integer indices (in the order given) or a boolean mask of length ``n``."""
    try:
        raw = np.asarray(idx)
    except (TypeError, ValueError):
        raise InputError(f"`{name}` must be integer indices or a boolean mask; got {idx!r}") from None
    if raw.ndim > 1:
        raise InputError(f"`{name}` must be one-dimensional; got shape {raw.shape}")
    raw = raw.ravel()
    if raw.dtype == np.bool_:
        if raw.size != n:
            raise DimensionError(f"`{name}` as a boolean mask must have {n} entries; got {raw.size}")
        i = np.flatnonzero(raw)
        if i.size == 0:
            raise InputError(f"`{name}` selects no coordinate")
        return i
    if raw.size and not np.issubdtype(raw.dtype, np.integer):
        raise InputError(f"`{name}` must be integer indices or a boolean mask; got {raw.tolist()} "
                         f"(dtype {raw.dtype})")
    i = raw.astype(np.int64)
    if i.size == 0 or np.any(i < 0) or np.any(i >= n) or np.unique(i).size != i.size:
        raise InputError(f"`{name}` must be distinct indices in [0, {n}); got {raw.tolist()}")
    return i


def marginal(g: AnyGaussian, idx: ArrayLike) -> Gaussian:
    """Marginal over the coordinates ``idx``: the sub-vector of the mean and sub-block of the covariance.

    ``idx``: distinct integer indices (the marginal's coordinates in that order) or a boolean
    mask of length ``n`` (coordinates in their original order).

    Raises
    ------
    InputError
        If ``g`` is not a Gaussian, or ``idx`` holds non-integers, repeats or out-of-range indices.
    DimensionError
        If a boolean mask does not have ``n`` entries.
    """
    _gaussian(g, "g")
    m = g.to_moment()
    i = _index(idx, m.dim, "idx")
    return Gaussian(m.mean[i], m.cov[np.ix_(i, i)])


def condition(g: AnyGaussian, idx: ArrayLike, value: ArrayLike) -> Gaussian:
    r"""Conditional of the other coordinates given ``x[idx] = value``.

    .. math:: \mu_{1|2} = \mu_1 + \Sigma_{12}\Sigma_{22}^{-1}(v - \mu_2),\quad
              \Sigma_{1|2} = \Sigma_{11} - \Sigma_{12}\Sigma_{22}^{-1}\Sigma_{21}

    ``idx`` as in :func:`marginal`.

    Raises
    ------
    InputError
        If ``g`` is not a Gaussian, or ``idx`` covers every coordinate or is invalid.
    """
    _gaussian(g, "g")
    m = g.to_moment()
    i2 = _index(idx, m.dim, "idx")
    i1 = np.setdiff1d(np.arange(m.dim), i2)
    if i1.size == 0:
        raise InputError("`idx` covers every coordinate: nothing is left to condition")
    v = as_vector(value, "value", i2.size)
    S = m.cov
    L = _chol(S[np.ix_(i2, i2)], "cov[idx, idx]")
    K = sla.cho_solve((L, True), S[np.ix_(i2, i1)]).T  # Sigma_12 Sigma_22^-1
    cov = S[np.ix_(i1, i1)] - K @ S[np.ix_(i2, i1)]
    return Gaussian(m.mean[i1] + K @ (v - m.mean[i2]), 0.5 * (cov + cov.T))

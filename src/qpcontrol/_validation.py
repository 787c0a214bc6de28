"""Coerce and validate user input at the boundary, with one message template.

Every public entry point passes its arrays through these helpers before doing
any work, so a rejected call changes nothing: inputs are copied, never
modified in place.  Messages name the argument, what was expected and what
was received, e.g. "`Q` must be a symmetric (12, 12) matrix; got shape (12, 11)".
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from .exceptions import DimensionError, InputError, NonConvexError
from .tolerances import PSD_RTOL, SYMMETRY_RTOL

FloatArray = NDArray[np.float64]

#: numpy dtype kinds accepted as numeric input (cast to float64 on a copy): bool, signed, unsigned, float
_REAL_KINDS = frozenset("biuf")


def _as_float(value: Any, name: str) -> FloatArray:
    if sp.issparse(value):
        value = value.toarray()
    try:
        arr = np.array(value, copy=True)
    except (TypeError, ValueError):  # ragged nesting ([[1, 2], [3]]) and objects numpy cannot read
        raise DimensionError(f"`{name}` must be a numeric array with rows of equal length; got "
                             f"{_describe(value)}") from None
    # only booleans, integers and reals: numpy would parse a string "1.0" (dtype <U3) as a number,
    # and a complex value would lose its imaginary part
    if arr.dtype.kind not in _REAL_KINDS:
        raise InputError(f"`{name}` must be real numeric data; got dtype {arr.dtype}")
    return arr.astype(np.float64, copy=False)


def _describe(value: Any) -> str:
    """A short description of a nested sequence that is not an array: the lengths of its rows."""
    if isinstance(value, (list, tuple)):
        lengths = [len(v) if isinstance(v, (list, tuple)) else "scalar" for v in value]
        return f"rows of lengths {lengths[:6]}{' ...' if len(lengths) > 6 else ''}"
    return type(value).__name__


def check_finite(arr: FloatArray, name: str) -> None:
    """Raise :class:`InputError` naming the first NaN or infinite entry of ``arr``."""
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        kind = "NaN" if np.isnan(arr[idx]) else "infinite"
        where = f"{name}[{', '.join(map(str, idx))}]" if idx else name
        raise InputError(f"`{where}` is {kind}; expected finite data")


def as_array(value: Any, name: str, *, finite: bool = True) -> FloatArray:
    """Return a float copy of ``value`` of any shape, real numeric (and finite unless ``finite=False``)."""
    arr = _as_float(value, name)
    if finite:
        check_finite(arr, name)
    return arr


def as_scalar(value: Any, name: str) -> float:
    """Return ``value`` as a finite float."""
    arr = _as_float(value, name)
    if arr.size != 1:
        raise DimensionError(f"`{name}` must be a scalar; got shape {arr.shape}")
    check_finite(arr, name)
    return float(arr.reshape(()))


def as_vector(value: Any, name: str, size: int | None = None, *, finite: bool = True) -> FloatArray:
    """Return a float copy of ``value`` as a 1-D array (``(k, 1)`` and ``(1, k)`` are flattened)."""
    arr = _as_float(value, name)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if arr.ndim == 0 and size is not None and size == 1:
        arr = arr.reshape(1)
    if arr.ndim != 1:
        expected = f"a vector of shape ({size},)" if size is not None else "a vector"
        raise DimensionError(f"`{name}` must be {expected}; got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise DimensionError(f"`{name}` must have shape ({size},); got shape {arr.shape}")
    if finite:
        check_finite(arr, name)
    return arr


def as_matrix(value: Any, name: str, shape: tuple[int | None, int | None] | None = None) -> FloatArray:
    """Return a float copy of ``value`` as a finite 2-D array of the given shape (``None`` = any)."""
    arr = _as_float(value, name)
    if arr.ndim != 2:
        raise DimensionError(f"`{name}` must be a 2-D matrix; got shape {arr.shape}")
    if shape is not None:
        for axis, want in enumerate(shape):
            if want is not None and arr.shape[axis] != want:
                exp = tuple("*" if s is None else s for s in shape)
                raise DimensionError(f"`{name}` must have shape ({exp[0]}, {exp[1]}); got shape {arr.shape}")
    check_finite(arr, name)
    return arr


def symmetrize(arr: FloatArray, name: str) -> FloatArray:
    """Check that ``arr`` is symmetric up to round-off (scale-aware) and return ``(arr + arr.T)/2``."""
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise DimensionError(f"`{name}` must be a square matrix; got shape {arr.shape}")
    scale = max(1.0, float(np.max(np.abs(arr))) if arr.size else 0.0)
    asym = float(np.max(np.abs(arr - arr.T))) if arr.size else 0.0
    if asym > SYMMETRY_RTOL * scale:
        i, j = np.unravel_index(int(np.argmax(np.abs(arr - arr.T))), arr.shape)
        raise InputError(
            f"`{name}` must be symmetric; got {name}[{i}, {j}] = {arr[i, j]:.6g} "
            f"but {name}[{j}, {i}] = {arr[j, i]:.6g}"
        )
    if scale > np.finfo(np.float64).max / 4:  # near 1e308, arr + arr.T would overflow
        return 0.5 * arr + 0.5 * arr.T
    return 0.5 * (arr + arr.T)


def min_eigenvalue(arr: FloatArray) -> float:
    """Smallest eigenvalue of a symmetric matrix."""
    if arr.size == 0:
        return 0.0
    return float(np.linalg.eigvalsh(arr)[0])


def as_symmetric(
    value: Any, name: str, size: int | None = None, *, definite: str = "psd"
) -> FloatArray:
    """Return a validated symmetric float copy of ``value``.

    Parameters
    ----------
    definite : {"psd", "pd", "none"}
        Require positive semidefiniteness (with relative round-off allowance
        :data:`~qpcontrol.tolerances.PSD_RTOL`), strict positive definiteness
        (a Cholesky factorisation must exist), or nothing.
    """
    arr = as_matrix(value, name, (size, size))
    arr = symmetrize(arr, name)
    if definite == "none":
        return arr
    if definite == "pd":
        try:
            np.linalg.cholesky(arr)
        except np.linalg.LinAlgError:
            lam = min_eigenvalue(arr)
            raise NonConvexError(
                f"`{name}` must be symmetric positive definite; its smallest eigenvalue is {lam:.3g}"
            ) from None
        return arr
    lam = min_eigenvalue(arr)
    scale = max(1.0, float(np.max(np.abs(np.linalg.eigvalsh(arr))))) if arr.size else 1.0
    if lam < -PSD_RTOL * scale:
        raise NonConvexError(
            f"`{name}` must be symmetric positive semidefinite; its smallest eigenvalue is {lam:.3g}"
        )
    return arr


def as_sequence(value: ArrayLike, name: str, length: int, item_ndim: int) -> list[FloatArray]:
    """Broadcast a constant array, or validate a sequence of ``length`` arrays of ``item_ndim`` dims."""
    if isinstance(value, (list, tuple)):
        items = list(value)
    else:
        arr = _as_float(value, name)
        if arr.ndim == item_ndim:
            return [arr] * length
        if arr.ndim == item_ndim + 1:
            items = list(arr)
        else:
            raise DimensionError(
                f"`{name}` must be one {item_ndim}-D array or a sequence of them; got shape {arr.shape}"
            )
    if len(items) != length:
        raise DimensionError(f"`{name}` must have {length} entries over its time range; got {len(items)}")
    return [_as_float(v, f"{name}[{t}]") for t, v in enumerate(items)]


def _psd_margin(scale: float) -> float:
    """The round-off allowance below zero for a weight of magnitude ``scale`` (relative, see tolerances)."""
    return PSD_RTOL * scale if scale > 0 else 0.0


def _require_psd_dense(W: np.ndarray, name: str) -> None:
    """A shifted Cholesky factorisation (a third of an eigenvalue computation); eigenvalues only for the message."""
    if W.size == 0:
        return
    scale = float(np.max(np.abs(W)))
    if not np.isfinite(scale):  # an overflow upstream (weights near 1e308): no definiteness to speak of
        raise InputError(f"{name} has non-finite entries; expected finite data")
    try:
        np.linalg.cholesky(W + (2.0 * _psd_margin(scale) + np.finfo(float).tiny) * np.eye(W.shape[0]))
    except np.linalg.LinAlgError:
        lam = float(np.linalg.eigvalsh(W)[0])
        if lam < -_psd_margin(scale):
            raise NonConvexError(f"{name} must be positive semidefinite; smallest eigenvalue {lam:.3g} "
                                 "(pass convexity='trust' if it is round-off in your data)") from None


def _require_psd_sparse(W: sp.csr_matrix, name: str) -> None:
    """Symmetric-mode sparse LU of ``W + delta I`` without pivoting: its pivots are the ``D`` of ``LDL'``.

    About the cost of one sparse factorisation (O(nnz) for banded weights); an
    eigenvalue computation is run only to word the error message.
    """
    import scipy.sparse.linalg as spla

    k = W.shape[0]
    scale = float(abs(W).max()) if W.nnz else 0.0
    if not np.isfinite(scale):
        raise InputError(f"{name} has non-finite entries; expected finite data")
    shifted = (W + (2.0 * _psd_margin(scale) + np.finfo(float).tiny) * sp.identity(k, format="csr")).tocsc()
    try:
        lu = spla.splu(shifted, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        pivots_ok = bool(np.all(lu.perm_r == lu.perm_c)) and bool(np.all(lu.U.diagonal() > 0))
    except RuntimeError:  # exactly singular after the shift: not positive definite
        pivots_ok = False
    if pivots_ok:
        return
    if k <= 2000:
        lam = float(np.linalg.eigvalsh(W.toarray())[0])
    else:
        lam = float(spla.eigsh(W, k=1, which="SA", return_eigenvectors=False)[0])
    if lam < -_psd_margin(scale):
        raise NonConvexError(f"{name} must be positive semidefinite; smallest eigenvalue {lam:.3g} "
                             "(pass convexity='trust' if it is round-off in your data)")


def require_psd(W: Any, name: str) -> None:
    """Raise :class:`NonConvexError` naming ``name`` unless the symmetric ``W`` (dense or sparse) is PSD.

    A shifted factorisation (Cholesky, or a symmetric-mode sparse LU whose pivots are the ``D`` of
    ``LDL'``) with the relative round-off allowance :data:`~qpcontrol.tolerances.PSD_RTOL`; an eigenvalue
    is computed only to word the error message.
    """
    if sp.issparse(W):
        _require_psd_sparse(sp.csr_matrix(W), name)
    else:
        _require_psd_dense(np.asarray(W, dtype=np.float64), name)

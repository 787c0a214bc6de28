r"""Quadratic objective terms: squared weighted norms, quadratic forms, linear terms.

A :class:`QuadExpr` is a sum of convex terms

.. math::
    f(x) = \sum_i s_i\, e_i(x)^\top W_i\, e_i(x) + \ell(x) + c,

with each :math:`W_i` symmetric positive semidefinite, :math:`s_i \ge 0`,
:math:`\ell` linear and :math:`c` a constant.  Convexity is checked per term,
when the term is created and whenever it is scaled, so a non-convex objective
is rejected before any solver sees it.  The value reported for a solution is
exactly this expression, constants included.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._arith import vdot
from .._validation import check_finite, require_psd, symmetrize
from ..exceptions import DimensionError, InputError, NonConvexError
from ..tolerances import PSD_RTOL, SYMMETRY_RTOL
from .expressions import Expr, as_expr, current, current_value, operand
from .nonlinear import NonlinearExpr
from .numpy_functions import objective_array_function
from .parameters import Parameter
from .sparse_ops import index_dtype

__all__ = ["QuadExpr", "Term", "sqnorm", "quad", "check_weight", "CONVEXITY"]

#: how a weight's convexity is established: ``"check"`` (a factorisation, the default) or ``"trust"``
#: (the caller vouches for it; our residual and duality-gap checks still guard the answer).
CONVEXITY = ("check", "trust")


@dataclass
class Term:
    """One quadratic term ``scale * e' W e`` of an objective."""

    expr: Any  # Expr or NonlinearExpr
    weight: Any  # float, 1-D array, 2-D array, sparse matrix or Parameter
    scale: float
    name: str
    convexity: str = "check"

    @property
    def is_parametric(self) -> bool:
        """True if the weight or the expression depends on a parameter."""
        return isinstance(self.weight, Parameter) or getattr(self.expr, "is_parametric", False)


def _real(W: Any, name: str) -> Any:
    """Reject complex, object and string weights instead of casting them."""
    data = W.data if sp.issparse(W) else np.asarray(W)
    if data.dtype == object or data.dtype.kind in "USV" or np.iscomplexobj(data):
        raise InputError(f"weight of {name} must be real numeric data; got dtype {data.dtype}")
    return W


def check_weight(W: Any, size: int, name: str, shape: tuple[int, ...] | None = None,
                 convexity: str = "check") -> Any:
    """Validate a weight of ``sqnorm``/``quad`` for an expression of ``size`` entries.

    Returns a float (scalar weight), a 1-D array (diagonal), or a symmetric
    PSD dense or sparse matrix.  Convexity is established by sign checks
    (scalar, diagonal, elementwise weights) or a shifted factorisation (dense
    and sparse matrices), never an eigenvalue computation, unless
    ``convexity="trust"``.

    Raises
    ------
    NonConvexError
        When the weight is not PSD (beyond the relative round-off allowance
        :data:`~qpcontrol.tolerances.PSD_RTOL`).
    DimensionError
        When its shape does not fit the expression.
    InputError
        For non-finite, complex or non-symmetric weights, or an unknown ``convexity``.
    """
    if convexity not in CONVEXITY:
        raise InputError(f"convexity must be one of {CONVEXITY}; got {convexity!r}")
    check = convexity == "check"
    if isinstance(W, Parameter):
        W = W.value
    _real(W, name)
    if sp.issparse(W):
        W = sp.csr_matrix(W, dtype=np.float64)
        if W.shape != (size, size):
            raise DimensionError(f"weight of {name} must be ({size}, {size}); got {W.shape}")
        check_finite(W.data, f"weight of {name}")
        asym = abs(W - W.T).max() if W.nnz else 0.0
        scale = max(1.0, abs(W).max() if W.nnz else 0.0)
        if asym > SYMMETRY_RTOL * scale:
            raise InputError(f"weight of {name} must be symmetric; max |W - W^T| = {asym:.3g}")
        W = ((W + W.T) * 0.5).tocsr()
        if check:
            require_psd(W, f"weight of {name}")
        return W
    arr = np.asarray(W, dtype=np.float64)
    check_finite(arr, f"weight of {name}")
    if arr.ndim == 0:
        if arr < 0 and check:
            raise NonConvexError(f"weight of {name} must be >= 0 for a convex objective; got {float(arr):.6g}")
        return float(arr)
    if arr.ndim == 1 or (shape is not None and arr.shape == tuple(shape) and arr.ndim != 2):
        arr = arr.ravel()
        if arr.size != size:
            raise DimensionError(f"diagonal weight of {name} must have {size} entries; got shape {np.shape(W)}")
        if check and np.any(arr < 0):
            i = int(np.argmin(arr))
            raise NonConvexError(f"weight of {name} must be >= 0 entrywise; entry {i} is {arr[i]:.6g}")
        return arr.copy()
    if arr.ndim == 2 and arr.shape == (size, size):
        sym = symmetrize(arr, f"weight of {name}")
        if check:
            require_psd(sym, f"weight of {name}")
        return sym
    if shape is not None and arr.shape == tuple(shape):
        flat = arr.ravel()
        if check and np.any(flat < 0):
            raise NonConvexError(f"elementwise weight of {name} must be >= 0")
        return flat.copy()
    if shape is not None and len(shape) == 2 and arr.shape == (shape[0], shape[1], shape[1]):
        return _stagewise_weight(arr, name, check)
    raise DimensionError(
        f"weight of {name} must be a scalar, a vector of {size} entries, a ({size}, {size}) matrix, or one "
        f"matrix per row of the expression; got shape {arr.shape}"
    )


def _stagewise_weight(W: np.ndarray, name: str, check: bool = True) -> sp.csr_matrix:
    """Per-row weights ``W[t]`` for a (T, k) expression: each symmetric PSD; returns the block diagonal."""
    T, k, _ = W.shape
    if not np.array_equal(W, W.transpose(0, 2, 1)):  # (exactly symmetric blocks are their own symmetric part)
        scale = np.maximum(1.0, np.abs(W).max(axis=(1, 2)))
        asym = np.abs(W - W.transpose(0, 2, 1)).max(axis=(1, 2))
        bad = np.flatnonzero(asym > SYMMETRY_RTOL * scale)
        if bad.size:
            raise InputError(f"weight of {name}: block {int(bad[0])} is not symmetric (max asymmetry {asym[bad[0]]:.3g})")
        W = 0.5 * (W + W.transpose(0, 2, 1))
    if check:
        margin = 2.0 * PSD_RTOL * np.maximum(W.max(axis=(1, 2)), -W.min(axis=(1, 2))) + np.finfo(float).tiny
        try:  # one batched shifted Cholesky over all blocks
            d = np.diagonal(W, axis1=1, axis2=2)
            if np.count_nonzero(W) == np.count_nonzero(d):
                # diagonal blocks: the factorisation's pivots are the shifted diagonals themselves
                if not np.all(d + margin[:, None] > 0):
                    raise np.linalg.LinAlgError
            else:
                np.linalg.cholesky(W + margin[:, None, None] * np.eye(k))
        except np.linalg.LinAlgError:
            lam = np.linalg.eigvalsh(W)[:, 0]
            bad = np.flatnonzero(lam < -0.5 * margin)
            if bad.size:
                raise NonConvexError(
                    f"weight of {name}: block {int(bad[0])} is not PSD (smallest eigenvalue {lam[bad[0]]:.3g})"
                ) from None
    it = index_dtype(T * k * k)
    indices = np.broadcast_to(np.arange(T, dtype=it)[:, None, None] * k + np.arange(k, dtype=it), (T, k, k)).ravel()
    return sp.csr_matrix((np.array(W, dtype=np.float64).ravel(), indices, np.arange(0, T * k * k + 1, k, dtype=it)),
                         shape=(T * k, T * k))


@np.errstate(over="ignore", invalid="ignore")  # an overflow (weights near 1e308) is refused by name downstream
def _weighted(W: Any, M: Any) -> Any:
    """``W @ M`` for any weight form."""
    if isinstance(W, float):
        return M * W
    if isinstance(W, np.ndarray) and W.ndim == 1:
        if sp.issparse(M):
            return sp.diags(W) @ M
        return W * M if np.ndim(M) == 1 else W[:, None] * M
    return W @ M


class QuadExpr:
    """A convex quadratic objective: a sum of weighted squared norms, linear terms and a constant."""

    __array_ufunc__ = None
    __array_priority__ = 1000
    __array_function__ = objective_array_function

    def __init__(self, terms: list[Term] | None = None, linear: list[Expr] | None = None, constant: float = 0.0):
        self.terms = terms or []
        self.linear = linear or []
        self.constant = float(constant)

    @property
    def is_nonlinear(self) -> bool:
        """True if a term involves a casadi function (the problem is then an NLP)."""
        return any(isinstance(t.expr, NonlinearExpr) for t in self.terms)

    @property
    def is_parametric(self) -> bool:
        """True if a term depends on a :class:`Parameter`."""
        return any(t.is_parametric for t in self.terms) or any(e.is_parametric for e in self.linear)

    def _combine(self, other: Any, sign: float) -> QuadExpr:
        if isinstance(other, QuadExpr):
            if sign < 0 and other.terms:
                raise NonConvexError(
                    f"subtracting the quadratic term {other.terms[0].name!r} makes the objective non-convex; "
                    "combine the weights into one term instead"
                )
            lin = other.linear if sign > 0 else [-e for e in other.linear]
            return QuadExpr(self.terms + other.terms, self.linear + lin, self.constant + sign * other.constant)
        if isinstance(other, NonlinearExpr):
            raise InputError("a nonlinear expression can enter the objective only inside sqnorm(...)")
        if isinstance(other, (Expr, Parameter)):
            e = as_expr(other)
            if e.size != 1:
                raise DimensionError(f"only a scalar affine expression can be added to an objective; got shape {e.shape}")
            e = e.reshape(())
            return QuadExpr(self.terms, self.linear + [e if sign > 0 else -e], self.constant)
        arr = np.asarray(operand(other))
        if arr.size != 1:
            raise DimensionError(f"only a scalar constant can be added to an objective; got shape {arr.shape}")
        return QuadExpr(self.terms, self.linear, self.constant + sign * float(arr.reshape(())))

    def __add__(self, other: Any) -> QuadExpr:
        return self._combine(other, 1.0)

    __radd__ = __add__

    def __sub__(self, other: Any) -> QuadExpr:
        return self._combine(other, -1.0)

    def __rsub__(self, other: Any) -> QuadExpr:
        return (-self)._combine(other, 1.0)

    def __neg__(self) -> QuadExpr:
        return self * -1.0

    def __pos__(self) -> QuadExpr:
        return self

    def __mul__(self, s: Any) -> QuadExpr:
        if isinstance(s, (Expr, QuadExpr, NonlinearExpr, Parameter)):
            raise InputError("an objective can only be scaled by a constant number")
        arr = np.asarray(s)
        if arr.dtype.kind not in "biuf" or arr.size != 1:  # not a string "2" (numpy would parse it)
            raise InputError(f"an objective can only be scaled by a number (a real scalar); got {s!r}")
        s = float(arr.reshape(()))
        if not np.isfinite(s):
            raise InputError("an objective cannot be scaled by NaN or Inf")
        if s < 0 and self.terms:
            raise NonConvexError(
                f"scaling the quadratic term {self.terms[0].name!r} by {s:g} < 0 makes the objective non-convex"
            )
        terms = [Term(t.expr, t.weight, t.scale * s, t.name, t.convexity) for t in self.terms]
        return QuadExpr(terms, [e * s for e in self.linear], self.constant * s)

    __rmul__ = __mul__

    def __truediv__(self, s: Any) -> QuadExpr:
        arr = np.asarray(s) if not isinstance(s, (Expr, QuadExpr, NonlinearExpr, Parameter)) else np.asarray(None)
        if arr.dtype.kind not in "biuf" or arr.size != 1:  # not a string "2" (numpy would parse it)
            raise InputError(f"an objective can only be divided by a number (a real scalar); got {type(s).__name__}")
        d = float(arr.reshape(()))
        if d == 0.0:
            raise InputError("division of an objective by zero")
        return self * (1.0 / d)

    def _no_constraint(self, other: Any) -> Any:
        raise InputError("quadratic constraints are not supported: only affine (or casadi-nonlinear) expressions "
                         "can be compared; a quadratic term belongs in qp.minimize(...)")

    __le__ = __ge__ = __eq__ = _no_constraint  # type: ignore[assignment]
    __hash__ = object.__hash__

    def __repr__(self) -> str:
        return f"QuadExpr({len(self.terms)} quadratic terms, {len(self.linear)} linear terms, constant {self.constant:g})"

    def value(self, evaluate: Any) -> float:
        """Value at a point, given ``evaluate(expr) -> ndarray`` for affine/nonlinear parts."""
        total = self.constant
        for t in self.terms:
            e = np.asarray(evaluate(t.expr), dtype=np.float64).ravel()
            W = check_weight(t.weight, e.size, t.name, t.expr.shape, t.convexity) if isinstance(t.weight, Parameter) \
                else t.weight
            total += t.scale * vdot(e, np.asarray(_weighted(W, e)).ravel())
        for lin in self.linear:
            total += float(np.asarray(evaluate(lin)).reshape(()))
        return total


_COUNTER = [0]


def _term_name(kind: str, name: str | None) -> str:
    if name:
        return name
    _COUNTER[0] += 1
    return f"{kind} term #{_COUNTER[0]}"


def sqnorm(expr: Any, W: Any = 1.0, *, name: str | None = None, convexity: str = "check") -> QuadExpr:
    r"""Squared weighted norm :math:`\|e\|_W = e^\top W e` (the seed's norm notation, eq. 69).

    Parameters
    ----------
    expr : Expr or NonlinearExpr
        The expression ``e`` (any shape; flattened row-major).
    W : float, array_like, sparse matrix or Parameter, optional
        Weight: a scalar, a vector (diagonal), an array of ``expr``'s shape
        (elementwise), a symmetric PSD ``(k, k)`` matrix, or for a ``(T, n)``
        expression one ``(n, n)`` matrix per row, shape ``(T, n, n)``
        (stage-wise weights, kept block-diagonal).  Default 1.
    name : str, optional
        Name used in error messages.
    convexity : {"check", "trust"}
        ``"check"`` (default) establishes that ``W`` is PSD by a factorisation
        (relative round-off allowance :data:`~qpcontrol.tolerances.PSD_RTOL`);
        ``"trust"`` skips it for data known to be PSD up to round-off larger
        than that, while the solvers' answers are still certified by our
        residual and duality-gap checks.

    Raises
    ------
    NonConvexError
        If ``W`` is not positive semidefinite.
    DimensionError
        If the shape of ``W`` does not fit ``expr``.
    """
    return _make("sqnorm", expr, W, name, convexity)


def quad(expr: Any, P: Any, *, name: str | None = None, convexity: str = "check") -> QuadExpr:
    r"""Quadratic form :math:`e^\top P e` with symmetric PSD ``P`` (same rules as :func:`sqnorm`)."""
    return _make("quad", expr, P, name, convexity)


def _make(kind: str, expr: Any, W: Any, name: str | None, convexity: str) -> QuadExpr:
    if not isinstance(expr, NonlinearExpr):
        expr = as_expr(expr)
    label = _term_name(kind, name)
    if isinstance(W, Parameter):
        check_weight(W, int(np.prod(expr.shape, dtype=np.int64)), label, expr.shape, convexity)
        w = W
    else:
        w = check_weight(W, int(np.prod(expr.shape, dtype=np.int64)), label, expr.shape, convexity)
    return QuadExpr([Term(expr, w, 1.0, label, convexity)])


def term_contribution(t: Term) -> tuple[np.ndarray, sp.coo_matrix, np.ndarray, float]:
    r"""Contribution of one affine term to the standard form :math:`\tfrac12 x^\top P x + q^\top x + r`.

    With ``e = M x_cols + d`` and weight ``W`` scaled by ``s``:
    :math:`P \mathrel{+}= 2 s M^\top W M`, :math:`q \mathrel{+}= 2 s M^\top W d`,
    :math:`r \mathrel{+}= s\, d^\top W d`.

    Returns
    -------
    cols : virtual column ids of the local block
    P_local : COO matrix over ``cols``
    q_local : ndarray over ``cols``
    r : float
    """
    e = current(t.expr)
    W = check_weight(t.weight, e.size, t.name, e.shape, t.convexity) if isinstance(t.weight, Parameter) else t.weight
    Wd = np.asarray(_weighted(W, e.const)).ravel()
    if not sp.issparse(W) and np.ndim(W) <= 1 and e.identity:
        # a (slice of a) variable with a diagonal weight: P_local is the diagonal itself
        k = e.size
        with np.errstate(over="ignore"):  # a weight near 1e308: P's finiteness check names it downstream
            diag = np.broadcast_to(np.asarray(W, dtype=np.float64), (k,)) * (2.0 * t.scale)
        P_local = sp.coo_matrix((diag, (np.arange(k), np.arange(k))), shape=(k, k))
        return e.cols, P_local, Wd * (2.0 * t.scale), t.scale * vdot(e.const, Wd)
    if e.identity and (sp.issparse(W) or np.ndim(W) == 2):
        # a whole (slice of a) variable with a matrix weight (stage-wise blocks, or dense): M'WM is W itself,
        # exactly symmetric (check_weight symmetrised it), so G + G' is 2W with W's nonzero pattern
        G = _nonzeros(sp.csr_matrix(W, dtype=np.float64))  # the sparse product M'WM drops exact zeros too
        P_local = (G * (2.0 * t.scale)).tocoo()
        return e.cols, P_local, Wd * (2.0 * t.scale), t.scale * vdot(e.const, Wd)
    WM = sp.csr_matrix(_weighted(W, e.M))
    Mt = e.M.T.tocsr()
    G = Mt @ WM
    # sparse products drop entries that are exactly zero, and G_ij, G_ji are different sums: one can be
    # 0 and the other round-off, which leaves P with an unsymmetric pattern (casadi's conic refuses it).
    # The mean with the transpose has a symmetric pattern and is exactly symmetric.
    P_local = ((G + G.T) * t.scale).tocoo()
    q_local = np.asarray(Mt @ Wd).ravel() * (2.0 * t.scale)
    r = t.scale * vdot(e.const, Wd)
    return e.cols, P_local, q_local, r


def _nonzeros(W: sp.csr_matrix) -> sp.csr_matrix:
    """``W`` without its stored zeros (``W`` itself if it has none); only the kept entries are copied."""
    keep = W.data != 0
    if keep.all():
        return W
    counts = np.concatenate([[0], np.cumsum(keep)])
    out = sp.csr_matrix((W.data[keep], W.indices[keep], counts[W.indptr].astype(W.indptr.dtype)), shape=W.shape)
    out.has_sorted_indices = W.has_sorted_indices
    return out


def linear_contribution(e: Expr) -> tuple[np.ndarray, np.ndarray, float]:
    """Contribution ``(cols, q_local, r)`` of a scalar linear term."""
    e = current_value(e)
    return e.cols, np.asarray(e.M.toarray()).ravel(), float(e.const.reshape(-1)[0])

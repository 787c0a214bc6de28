r"""The parametric quadratic terms of a replayed problem, and the rows of its affine map.

A quadratic term :math:`s\,e^\top W e` with :math:`e = M x + d` contributes
:math:`P \mathrel{+}= 2sM^\top W M`, :math:`q \mathrel{+}= 2sM^\top W d`,
:math:`r \mathrel{+}= s\,d^\top W d` (eq. 88; :func:`~qpcontrol.qp.quadratic.term_contribution`).
:class:`DenseGroup` holds all small parametric terms as one block of dense products over the union
of their columns (evaluated by :func:`qpcontrol.qp.numbers.numbers`, on numpy or CasADi symbols),
:class:`SparseTerm` one large term by sparse products.  :class:`Outputs` collects the rows of the
affine map :math:`y = A z + c` (:mod:`qpcontrol.qp.affine_map`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from .affine_map import Aff, widen
from .layout import ColumnMap
from .parameters import Parameter
from .quadratic import Term, check_weight
from .sparse_ops import union_sorted
from .trace import TNode

__all__ = ["DenseGroup", "SparseTerm", "Outputs", "weight_matrix"]


def weight_matrix(W: Any, size: int) -> sp.csr_matrix:
    """A validated weight (float, diagonal, dense, sparse) as a (size, size) CSR matrix keeping its form's entries.

    A scalar or a vector is diagonal, a dense matrix full, a sparse one its stored pattern (stored
    zeros kept: a parameter's weight may take any value of its form, dense by design).
    """
    if isinstance(W, float) or (isinstance(W, np.ndarray) and W.ndim == 1):
        d = np.broadcast_to(np.asarray(W, dtype=np.float64), (size,))
        return sp.csr_matrix((d.copy(), np.arange(size), np.arange(size + 1)), shape=(size, size))
    if sp.issparse(W):
        return sp.csr_matrix(W, copy=True)
    Wd = np.asarray(W, dtype=np.float64)
    return sp.csr_matrix((Wd.ravel().copy(), np.tile(np.arange(size), size), np.arange(0, size * size + 1, size)),
                         shape=(size, size))


def _mwm(rows: np.ndarray, local: np.ndarray, size: int, K: int, W: Any, parametric: bool) -> sp.csr_matrix:
    r"""The structural pattern of :math:`M^\top W M` (positive products cancel nowhere); M's entries at ``(rows, local)``.

    A parameter's weight may take any value of its form (every entry of :func:`weight_matrix`); a
    constant one keeps only its non-zero entries (what the general compile's products keep).
    """
    Ws = weight_matrix(W, size)
    Ws.data = np.ones(Ws.data.size) if parametric else (Ws.data != 0).astype(np.float64)
    Ms = sp.csr_matrix((np.ones(local.size), (rows, local)), shape=(size, K))
    return Ms.T @ (Ws @ Ms)


class _Piece:
    """What the two kinds of piece share: where their entries land in ``P`` and ``q``, and their weights.

    ``weights`` lists ``(term, first row, end row, version, expression shape)`` per parametric weight,
    re-validated after an update before any is installed; :meth:`_install` puts a validated weight of
    rows ``a:b`` in place.
    """

    weights: list[tuple[Term, int, int, int, tuple[int, ...]]]

    def refresh(self) -> list[tuple[int, Any]]:
        """Validated new values of the parametric weights that changed (nothing is modified yet)."""
        return [(i, check_weight(t.weight, b - a, t.name, shape, t.convexity))
                for i, (t, a, b, ver, shape) in enumerate(self.weights) if t.weight.version != ver]

    def apply(self, new: list[tuple[int, Any]]) -> None:
        """Install weights returned by :meth:`refresh`."""
        for i, W in new:
            t, a, b, _, shape = self.weights[i]
            self._install(a, b, (2.0 * t.scale) * weight_matrix(W, b - a))
            self.weights[i] = (t, a, b, t.weight.version, shape)

    def _install(self, a: int, b: int, W2: sp.csr_matrix) -> None:
        raise NotImplementedError

    def _place(self, G: sp.spmatrix, cols: np.ndarray, cmap: ColumnMap) -> tuple[np.ndarray, np.ndarray]:
        """The entries ``(i, j)`` of the symmetric pattern of ``G + G'``, row-major; sets where they land in ``P``."""
        S = sp.csr_matrix(G + G.T)
        S.sort_indices()
        i, j = np.repeat(np.arange(S.shape[0]), np.diff(S.indptr)), S.indices.astype(np.int64)
        pos = cmap(cols)
        self.P_rows, self.P_cols, self.q_pos = pos[i], pos[j], pos
        return i, j


def _parametric_weights(terms: list[tuple[Term, TNode, Any]], offsets: np.ndarray
                        ) -> list[tuple[Term, int, int, int, tuple[int, ...]]]:
    return [(t, int(offsets[i]), int(offsets[i + 1]), t.weight.version, node.shape)
            for i, (t, node, _) in enumerate(terms) if isinstance(t.weight, Parameter)]


class DenseGroup(_Piece):
    r"""The small parametric terms as one block: :math:`\sum_t 2s_t M_t^\top W_t M_t` over their union of columns.

    The products are dense over the union of columns, but only the entries of the terms' structural
    pattern (that of :math:`M_t^\top W_t M_t` for every value of the parameters) go into ``P``, so a
    stage-wise weight keeps its block-diagonal pattern, the general compile's.
    """

    def __init__(self, terms: list[tuple[Term, TNode, Any]], cmap: ColumnMap, out: Outputs):
        self.cols = union_sorted(*[node.cols for _, node, _ in terms])
        K = self.K = int(self.cols.size)
        self.offsets = np.concatenate([[0], np.cumsum([node.size for _, node, _ in terms])]).astype(np.int64)
        R = self.R = int(self.offsets[-1])
        flat = []
        self.W2 = np.zeros((R, R))
        pattern = sp.csr_matrix((K, K))
        for i, (t, node, W) in enumerate(terms):
            a, b = int(self.offsets[i]), int(self.offsets[i + 1])
            local = np.searchsorted(self.cols, node.cols)[node.indices]
            flat.append((a + node.rows) * K + local)
            pattern = pattern + _mwm(node.rows, local, node.size, K, W, isinstance(t.weight, Parameter))
            self._install(a, b, (2.0 * t.scale) * weight_matrix(W, node.size))
        self.weights = _parametric_weights(terms, self.offsets)
        allflat = np.concatenate(flat)
        place = sp.csr_matrix((np.ones(allflat.size), (allflat, np.arange(allflat.size))), shape=(R * K, allflat.size))
        self.M = out.add(Aff.concat([node.data for _, node, _ in terms]).lin(place))
        self.d = out.add(Aff.concat([node.const for _, node, _ in terms]))
        self.p_rows, self.p_cols = self._place(pattern, self.cols, cmap)

    def _install(self, a: int, b: int, W2: sp.csr_matrix) -> None:
        self.W2[a:b, a:b] = W2.toarray()


class SparseTerm(_Piece):
    """One large parametric term: sparse products, their entries scattered into the term's structural pattern."""

    def __init__(self, t: Term, node: TNode, W: Any, cmap: ColumnMap, out: Outputs):
        self.size, k = node.size, int(node.cols.size)
        self.m_pattern = (node.indices, node.indptr, (node.size, k))
        self.M, self.d = out.add(node.data), out.add(node.const)
        self.weights = _parametric_weights([(t, node, W)], np.array([0, node.size]))
        self._install(0, node.size, (2.0 * t.scale) * weight_matrix(W, node.size))
        self.W2.eliminate_zeros()  # a constant weight's stored zeros are outside its structural pattern
        i, j = self._place(_mwm(node.rows, node.indices, node.size, k, W, isinstance(t.weight, Parameter)),
                           node.cols, cmap)
        self.keys, self.k = i * k + j, k  # sorted: the order of the entries in P

    def _install(self, a: int, b: int, W2: sp.csr_matrix) -> None:
        self.W2 = W2

    def evaluate(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(P entries in pattern order, q block, r)`` at the affine outputs ``y``; ``P`` made exactly symmetric.

        The products' entries lie in the structural pattern (``M``'s stored entries, the weight's within
        the structural pattern of :func:`_mwm`), whatever the values, non-finite ones included.
        """
        M = sp.csr_matrix((y[self.M], *self.m_pattern[:2]), shape=self.m_pattern[2])
        d = y[self.d]
        G = sp.csr_matrix(M.T @ (self.W2 @ M))
        G = (0.5 * (G + G.T)).tocoo()  # G_ij + G_ji in both places: exactly symmetric
        p = np.zeros(self.keys.size)
        p[np.searchsorted(self.keys, G.row.astype(np.int64) * self.k + G.col)] = G.data
        Wd = self.W2 @ d
        return p, np.asarray(M.T @ Wd).ravel(), 0.5 * float(d @ Wd)


class Outputs:
    """The rows of the affine map y = A z + c, registered piece by piece; ``add`` returns the piece's slice."""

    def __init__(self) -> None:
        self.parts: list[Aff] = []
        self.size = 0

    def add(self, a: Aff) -> slice:
        """Register ``a``; its values will be ``y[slice]``."""
        sl = slice(self.size, self.size + a.size)
        self.parts.append(a)
        self.size += a.size
        return sl

    def finish(self, width: int, dense_max: int) -> tuple[Any, np.ndarray]:
        """``(A, c)`` of all pieces; ``A`` dense if it has at most ``dense_max`` entries, else CSR."""
        y = Aff.concat(self.parts)
        A = widen(y.A, width) if y.A is not None else sp.csr_matrix((y.size, width))
        return (A.toarray() if A.shape[0] * max(width, 1) <= dense_max else A), y.c

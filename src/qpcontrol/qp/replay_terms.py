r"""The parametric quadratic terms of a replayed problem, and the rows of its affine map.

A quadratic term :math:`s\,e^\top W e` with :math:`e = M x + d` contributes
:math:`P \mathrel{+}= 2sM^\top W M`, :math:`q \mathrel{+}= 2sM^\top W d`,
:math:`r \mathrel{+}= s\,d^\top W d` (:func:`~qpcontrol.qp.quadratic.term_contribution`).
:class:`DenseGroup` holds all small parametric terms as one block of dense products over the union
of their columns (evaluated by :func:`qpcontrol.qp.numbers.numbers`, on numpy or CasADi symbols);
:class:`SparseTerm` one large term through products with fixed patterns (index maps and ``bincount``).  :class:`Outputs` collects the rows of the affine map
:math:`y = A z + c` (:mod:`qpcontrol.qp.affine_map`) that :mod:`qpcontrol.qp.replay` evaluates.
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
from .trace import TNode, Unsupported, ranges

__all__ = ["DenseGroup", "SparseTerm", "Outputs", "weight_pattern"]


def weight_pattern(W: Any, size: int, parametric: bool) -> sp.csr_matrix:
    """The structural pattern of a validated weight, as a boolean (size, size) CSR matrix.

    A parameter's weight may take any value of its form (dense by design): a scalar or a vector is
    diagonal, a matrix full, a stage-wise weight its (block-diagonal) stored pattern.  A constant
    weight keeps only its non-zero entries (what the general compile's products keep).
    """
    if isinstance(W, float) or (isinstance(W, np.ndarray) and W.ndim == 1):
        d = np.broadcast_to(np.asarray(W, dtype=np.float64), (size,))
        keep = np.ones(size, bool) if parametric else d != 0
        return sp.csr_matrix(sp.diags(keep.astype(np.float64), format="csr") != 0)
    if sp.issparse(W):
        M = sp.csr_matrix(W, copy=True)
        M.data = np.ones(M.data.size) if parametric else (M.data != 0).astype(np.float64)
    else:
        Wd = np.asarray(W, dtype=np.float64)
        M = sp.csr_matrix(np.ones_like(Wd) if parametric else (Wd != 0).astype(np.float64))
    M.eliminate_zeros()
    return sp.csr_matrix(M != 0)


def _weight_dense(W: Any, size: int) -> np.ndarray:
    """A validated weight (float, diagonal, dense, sparse) as a dense (size, size) matrix."""
    if isinstance(W, float):
        return W * np.eye(size)
    if sp.issparse(W):
        return W.toarray()
    W = np.asarray(W, dtype=np.float64)
    return np.diag(W) if W.ndim == 1 else W


class DenseGroup:
    r"""The small parametric terms as one block: :math:`\sum_t 2s_t M_t^\top W_t M_t` over their union of columns.

    The products are dense over the union of columns, but only the entries of the terms' structural
    pattern (that of :math:`M_t^\top W_t M_t` for every value of the parameters) go into ``P``, so a
    stage-wise weight keeps its block-diagonal pattern, the general compile's.
    """

    def __init__(self, terms: list[tuple[Term, TNode, Any]], cmap: ColumnMap, out: Outputs):
        self.cols = union_sorted(*[node.cols for _, node, _ in terms])
        K = self.K = int(self.cols.size)
        sizes = [node.size for _, node, _ in terms]
        self.offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        R = self.R = int(self.offsets[-1])
        flat, datas = [], []
        self.W2 = np.zeros((R, R))
        pattern = sp.csr_matrix((K, K), dtype=bool)
        # parametric weights: (term, first row, end row, version, expression shape)
        self.weights: list[tuple[Term, int, int, int, tuple[int, ...]]] = []
        for i, (t, node, W) in enumerate(terms):
            a, b = int(self.offsets[i]), int(self.offsets[i + 1])
            local = np.searchsorted(self.cols, node.cols)[node.indices]
            flat.append((a + node.rows) * K + local)
            datas.append(node.data)
            Ms = sp.csr_matrix((np.ones(local.size), (node.rows, local)), shape=(node.size, K))
            Ws = weight_pattern(W, node.size, isinstance(t.weight, Parameter)).astype(np.float64)
            pattern = pattern + (Ms.T @ (Ws @ Ms) != 0)
            self.W2[a:b, a:b] = (2.0 * t.scale) * _weight_dense(W, node.size)
            if isinstance(t.weight, Parameter):
                self.weights.append((t, a, b, t.weight.version, node.shape))
        allflat = np.concatenate(flat)
        place = sp.csr_matrix((np.ones(allflat.size), (allflat, np.arange(allflat.size))), shape=(R * K, allflat.size))
        self.M = out.add(Aff.concat(datas).lin(place))
        self.d = out.add(Aff.concat([node.const for _, node, _ in terms]))
        pos = cmap(self.cols)
        S = sp.coo_matrix(pattern + pattern.T)
        order = np.lexsort((S.col, S.row))
        self.p_rows, self.p_cols = S.row[order].astype(np.int64), S.col[order].astype(np.int64)
        self.P_rows, self.P_cols = pos[self.p_rows], pos[self.p_cols]
        self.q_pos = pos

    def refresh_weights(self) -> list[tuple[int, int, int, np.ndarray]]:
        """Validated new values of the parametric weights that changed (nothing is modified yet)."""
        new = []
        for i, (t, a, b, ver, shape) in enumerate(self.weights):
            if t.weight.version != ver:
                W = check_weight(t.weight, b - a, t.name, shape, t.convexity)
                new.append((i, a, b, (2.0 * t.scale) * _weight_dense(W, b - a)))
        return new

    def apply_weights(self, new: list[tuple[int, int, int, np.ndarray]]) -> None:
        """Install weights returned by :meth:`refresh_weights`."""
        for i, a, b, W2 in new:
            t, shape = self.weights[i][0], self.weights[i][4]
            self.W2[a:b, a:b] = W2
            self.weights[i] = (t, a, b, t.weight.version, shape)


class SparseTerm:
    """One large parametric term: ``P``, ``q``, ``r`` contributions through products with fixed patterns."""

    def __init__(self, t: Term, node: TNode, W: Any, cmap: ColumnMap, out: Outputs):
        self.term = t
        self.size, k = node.size, int(node.cols.size)
        self.shape = node.shape
        self.m_rows = node.rows
        self.m_ind = node.indices
        self.version = t.weight.version if isinstance(t.weight, Parameter) else None
        self.M = out.add(node.data)
        self.d = out.add(node.const)
        self._set_weight(W, first=True)
        # WM = W M: a pattern over the rows of e
        if self.kind == "diag":
            wm_indptr, wm_ind = node.indptr, node.indices
        else:
            Wrows = np.repeat(np.arange(self.size), np.diff(self.W_indptr))
            cnt = np.diff(node.indptr)[self.W_ind]
            self.w_pi = np.repeat(np.arange(self.W_ind.size), cnt)
            self.w_pj = ranges(node.indptr[self.W_ind], cnt)
            key = Wrows[self.w_pi] * max(k, 1) + node.indices[self.w_pj]
            ukey, pk = np.unique(key, return_inverse=True)
            self.w_pk, self.wm_size = pk.ravel(), int(ukey.size)
            wm_indptr = np.concatenate([[0], np.cumsum(np.bincount(ukey // max(k, 1), minlength=self.size))])
            wm_ind = ukey % max(k, 1)
        # P_local = M' (W M): pairs of entries of M and WM in the same row
        cnt = np.diff(wm_indptr)[self.m_rows]
        self.p_pa = np.repeat(np.arange(node.nnz), cnt)
        self.p_pb = ranges(wm_indptr[self.m_rows], cnt)
        key = node.indices[self.p_pa] * max(k, 1) + wm_ind[self.p_pb]
        ukey, pk = np.unique(key, return_inverse=True)
        self.p_pk, self.p_size = pk.ravel(), int(ukey.size)
        i, j = ukey // max(k, 1), ukey % max(k, 1)
        self.transpose = np.searchsorted(ukey, j * max(k, 1) + i)
        if np.any(self.transpose >= ukey.size) or np.any(ukey[np.minimum(self.transpose, ukey.size - 1)] != j * max(k, 1) + i):
            raise Unsupported("the pattern of M'WM is not symmetric")
        pos = cmap(node.cols)
        self.P_rows, self.P_cols = pos[i], pos[j]
        self.q_pos, self.k = pos, k

    def _set_weight(self, W: Any, first: bool = False) -> None:
        s2 = 2.0 * self.term.scale
        if isinstance(W, float) or (isinstance(W, np.ndarray) and W.ndim == 1):
            kind, w = "diag", s2 * np.broadcast_to(np.asarray(W, dtype=np.float64), (self.size,))
            self.w_entry = w[self.m_rows]
            self.w = w
        else:
            if sp.issparse(W):
                Wc = sp.csr_matrix(W)
                indptr, ind, data = Wc.indptr, Wc.indices, Wc.data
            else:
                Wd = np.asarray(W, dtype=np.float64)
                indptr = np.arange(0, self.size * self.size + 1, self.size)
                ind, data = np.tile(np.arange(self.size), self.size), Wd.ravel()
            kind = "general"
            if first:
                self.W_indptr, self.W_ind = indptr.astype(np.int64), ind.astype(np.int64)
                self.W_rows = np.repeat(np.arange(self.size), np.diff(self.W_indptr))
            elif data.size != self.W_ind.size or not np.array_equal(ind, self.W_ind):
                raise Unsupported("a parametric sparse weight changed its pattern")
            self.W_data = s2 * data
        if first:
            self.kind = kind

    def refresh_weight(self) -> Any:
        """The validated new value of a parametric weight that changed, or ``None`` (nothing is modified)."""
        t = self.term
        if self.version is None or t.weight.version == self.version:
            return None
        return check_weight(t.weight, self.size, t.name, self.shape, t.convexity)

    def apply_weight(self, W: Any) -> None:
        """Install a weight returned by :meth:`refresh_weight`."""
        self._set_weight(W)
        self.version = self.term.weight.version

    def evaluate(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(P entries in pattern order, q block, r)`` at the affine outputs ``y``; ``P`` made exactly symmetric."""
        m, d = y[self.M], y[self.d]
        if self.kind == "diag":
            wm = m * self.w_entry
            Wd = self.w * d
        else:
            wm = np.bincount(self.w_pk, weights=self.W_data[self.w_pi] * m[self.w_pj], minlength=self.wm_size)
            Wd = np.bincount(self.W_rows, weights=self.W_data * d[self.W_ind], minlength=self.size)
        p = np.bincount(self.p_pk, weights=m[self.p_pa] * wm[self.p_pb], minlength=self.p_size)
        p = 0.5 * (p + p[self.transpose])
        qloc = np.bincount(self.m_ind, weights=m * Wd[self.m_rows], minlength=self.k)
        return p, qloc, 0.5 * float(d @ Wd)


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
        c = np.concatenate([p.c for p in self.parts]) if self.parts else np.empty(0)
        blocks = [widen(p.A, width) if p.A is not None else sp.csr_matrix((p.size, width)) for p in self.parts]
        A = sp.csr_matrix(sp.vstack(blocks, format="csr")) if blocks else sp.csr_matrix((0, width))
        if A.shape[0] * max(width, 1) <= dense_max:
            return A.toarray(), c
        return A, c

r"""The numbers of a parametric program at the affine map's values: one definition, two evaluators.

:func:`numbers` computes, from the values :math:`y = A z + c` of a :class:`~qpcontrol.qp.replay.Replay`'s
affine map, ``P.data``, ``q``, ``r``, ``C.data``, the row sides and the bounds (a column's ``lb`` the
largest lower side reaching it, its ``ub`` the smallest upper side), with the parametric task terms'
contributions of :mod:`qpcontrol.qp.replay_terms` (eq. 88).  It is written over an object of array
operations: :class:`NumpyOps` for the general path's replay (the reference, checked against
``assemble``) and :class:`CasadiOps` for a control loop's lowering (:mod:`qpcontrol.qp.lowering`).  A
large term (:class:`~qpcontrol.qp.replay_terms.SparseTerm`) has the numpy evaluation only: a problem
with one does not lower to a loop.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .replay_terms import SparseTerm

__all__ = ["numbers", "term_numbers", "NumpyOps", "CasadiOps"]


class NumpyOps:
    """The operations of :func:`numbers` on numpy arrays (:meth:`add_at` adds in place, into a fresh array)."""

    const = staticmethod(lambda v: np.array(v, dtype=np.float64))  # a fresh copy
    shared = staticmethod(lambda v: v)  # a read-only constant of the replay, itself (its programs share it)
    mm = staticmethod(lambda a, b: a @ b)
    rows = staticmethod(lambda v, R, K: v.reshape(R, K))  # row-major
    pick = staticmethod(lambda G, i, j: G[i, j])
    total = staticmethod(lambda v: float(v.sum()))
    dot = staticmethod(lambda a, b: float(a @ b))

    @staticmethod
    def add_at(out: np.ndarray, idx: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``out`` (a fresh array of :meth:`const`) with ``v`` added at the distinct positions ``idx``."""
        out[idx] += v
        return out

    @staticmethod
    def put(base: np.ndarray, idx: np.ndarray, v: np.ndarray) -> np.ndarray:
        """A copy of ``base`` with the values ``v`` at ``idx``."""
        out = base.copy()
        out[idx] = v
        return out

    @staticmethod
    def max_at(n: int, pos: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``out[j]``: the largest ``v[k]`` with ``pos[k] = j``, ``-inf`` if none."""
        out = np.full(n, -np.inf)
        np.maximum.at(out, pos, v)
        return out


def _ca() -> Any:
    import casadi  # on first use: the general path never needs it

    return casadi


def _idx(i: np.ndarray) -> list[int]:
    return np.asarray(i, np.int64).tolist()


class CasadiOps:
    """The operations of :func:`numbers` on CasADi ``SX`` symbols (constants become ``SX``)."""

    const = staticmethod(lambda v: _ca().SX(_ca().DM(np.asarray(v, dtype=np.float64))))
    shared = const
    mm = staticmethod(lambda a, b: _ca().mtimes(_ca().DM(a) if isinstance(a, np.ndarray) else a, b))
    rows = staticmethod(lambda v, R, K: _ca().reshape(v, K, R).T)  # casadi reshapes column-major
    pick = staticmethod(lambda G, i, j: _ca().reshape(G.T, G.numel(), 1)[_idx(np.asarray(i) * G.size2() + j)])
    total = staticmethod(lambda v: _ca().sum1(v))
    dot = staticmethod(lambda a, b: _ca().dot(a, b))

    @staticmethod
    def add_at(out: Any, idx: np.ndarray, v: Any) -> Any:
        """``out`` with ``v`` added at ``idx`` (``out`` is modified: a fresh expression of :meth:`const`)."""
        out[_idx(idx)] = out[_idx(idx)] + v
        return out

    @staticmethod
    def put(base: Any, idx: np.ndarray, v: Any) -> Any:
        """``base`` as ``SX`` with the values ``v`` at ``idx``."""
        out = CasadiOps.const(base)
        out[_idx(idx)] = v
        return out

    @staticmethod
    def max_at(n: int, pos: np.ndarray, v: Any) -> Any:
        """As :meth:`NumpyOps.max_at`, by ``fmax`` in the order of ``pos``."""
        ca, best = _ca(), [None] * n
        for k, j in enumerate(np.asarray(pos).tolist()):
            best[j] = v[k] if best[j] is None else ca.fmax(best[j], v[k])
        return ca.vertcat(*[ca.SX(-np.inf) if b is None else b for b in best])


def numbers(ops: Any, rp: Any, y: Any) -> dict[str, Any]:
    """The numbers of the replay ``rp`` at the affine map's values ``y``, in the vocabulary of ``ops``.

    Returns ``P`` (its data in the pattern's order), ``q``, ``r``, ``C`` (data), ``l``, ``u``, ``lb``,
    ``ub`` and the bounds' ``sides`` (the lower sides of every bound entry, then the upper ones
    negated), each only where ``rp`` recomputes it (``q`` and ``r`` always); the others are the
    general compile's (``rp.base``).  No check: the callers test finiteness in their own way.
    """
    out: dict[str, Any] = {}
    q = ops.const(rp.q0) if rp.q_lin is not None or rp.has_P else ops.shared(rp.q0)  # no parameter reaches q
    r: Any = rp.r0
    if rp.q_lin is not None:  # set together with r_lin
        q = q + y[rp.q_lin]
        r = r + ops.total(y[rp.r_lin])
    if rp.has_P:
        data = ops.const(rp.P_base)
        for piece, where in zip(rp.pieces, rp.P_maps):
            p, qloc, rloc = term_numbers(ops, piece, y)
            data = ops.add_at(data, where, p)
            q = ops.add_at(q, piece.q_pos, qloc)
            r = r + rloc
        out["P"] = data
    out["q"], out["r"] = q, r
    if rp.C_data is not None:
        out["C"] = y[rp.C_data]
    if rp.lu is not None:
        out["l"], out["u"] = ops.put(rp.base.l, rp.lu_rows, y[rp.lu[0]]), ops.put(rp.base.u, rp.lu_rows, y[rp.lu[1]])
    if rp.bounds is not None:
        sides = out["sides"] = y[rp.bounds[2]]
        e, n = int(rp.b_pos.size), rp.cmap.n
        out["lb"], out["ub"] = ops.max_at(n, rp.b_pos, sides[:e]), -ops.max_at(n, rp.b_pos, sides[e:])
    return out


def term_numbers(ops: Any, piece: Any, y: Any) -> tuple[Any, Any, Any]:
    r"""``(P entries in the piece's pattern order, q block, r)`` of a replayed piece of parametric task terms.

    The dense group (:class:`~qpcontrol.qp.replay_terms.DenseGroup`) on ``ops``: only its structural
    pattern of :math:`\sum_t 2s_t M_t^\top W_t M_t` enters ``P``, made exactly symmetric.  A
    :class:`~qpcontrol.qp.replay_terms.SparseTerm` evaluates itself, on numpy only.
    """
    if isinstance(piece, SparseTerm):
        return piece.evaluate(y)
    Md = ops.rows(y[piece.M], piece.R, piece.K)
    d = y[piece.d]
    WM = ops.mm(piece.W2, Md)
    G = ops.mm(Md.T, WM)
    G = 0.5 * (G + G.T)
    return ops.pick(G, piece.p_rows, piece.p_cols), ops.mm(WM.T, d), 0.5 * ops.dot(d, ops.mm(piece.W2, d))

r"""The numbers of a parametric program at the affine map's values: one definition, two evaluators.

:class:`~qpcontrol.qp.replay.Replay` fixes the pattern of a parametric problem and how each number
follows from the affine map's values :math:`y = A z + c` (:mod:`qpcontrol.qp.affine_map`).  The
numbers themselves — ``P.data``, ``q``, ``r``, ``C.data``, the row sides ``l``, ``u``, and the
bounds ``lb``, ``ub`` (a column's ``lb`` the largest lower side reaching it, its ``ub`` the smallest
upper side, :func:`~qpcontrol.qp.assemble.bound_sides`) — are written once here, by
:func:`numbers`, over an object of array operations:

* :class:`NumpyOps`: numpy arrays, the general path's replay (the reference, checked against
  ``assemble``);
* :class:`CasadiOps`: CasADi ``SX`` symbols, the control loop's lowering
  (:mod:`qpcontrol.qp.lowering`), which compiles them.

The small parametric task terms :math:`s\,e^\top W e`, :math:`e = M x + d`, add
:math:`P \mathrel{+}= 2sM^\top W M`, :math:`q \mathrel{+}= 2sM^\top W d`,
:math:`r \mathrel{+}= s\,d^\top W d` (eq. 88; :class:`~qpcontrol.qp.replay_terms.DenseGroup`) as
dense products over the union of their columns, of which only the structural pattern enters ``P``.
A large term (:class:`~qpcontrol.qp.replay_terms.SparseTerm`, products with fixed patterns) has
only the numpy evaluation: a problem with one does not lower to a loop.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .replay_terms import SparseTerm

__all__ = ["numbers", "term_numbers", "NumpyOps", "CasadiOps"]


class NumpyOps:
    """The operations of :func:`numbers` on numpy arrays (the arrays it returns are new or shared, never mutated)."""

    const = staticmethod(lambda v: np.array(v, dtype=np.float64))  # a fresh copy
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


class CasadiOps:
    """The operations of :func:`numbers` on CasADi ``SX`` symbols (constants become ``SX``)."""

    @staticmethod
    def const(v: Any) -> Any:
        import casadi as ca

        return ca.SX(ca.DM(np.asarray(v, dtype=np.float64)))

    @staticmethod
    def mm(a: Any, b: Any) -> Any:
        import casadi as ca

        return ca.mtimes(ca.DM(a) if isinstance(a, np.ndarray) else a, b)

    @staticmethod
    def rows(v: Any, R: int, K: int) -> Any:
        import casadi as ca

        return ca.reshape(v, K, R).T  # casadi reshapes column-major

    @staticmethod
    def pick(G: Any, i: np.ndarray, j: np.ndarray) -> Any:
        import casadi as ca

        K = int(G.size2())
        return ca.reshape(G.T, K * K, 1)[(np.asarray(i, np.int64) * K + np.asarray(j, np.int64)).tolist()]

    total = staticmethod(lambda v: __import__("casadi").sum1(v))
    dot = staticmethod(lambda a, b: __import__("casadi").dot(a, b))

    @staticmethod
    def add_at(out: Any, idx: np.ndarray, v: Any) -> Any:
        idx = np.asarray(idx, np.int64).tolist()
        out[idx] = out[idx] + v
        return out

    @staticmethod
    def put(base: Any, idx: np.ndarray, v: Any) -> Any:
        out = CasadiOps.const(base)
        out[np.asarray(idx, np.int64).tolist()] = v
        return out

    @staticmethod
    def max_at(n: int, pos: np.ndarray, v: Any) -> Any:
        import casadi as ca

        best = []
        for j in range(n):
            entries = np.flatnonzero(pos == j)
            b: Any = ca.SX(-np.inf) if entries.size == 0 else v[int(entries[0])]
            for k in entries[1:]:
                b = ca.fmax(b, v[int(k)])
            best.append(b)
        return ca.vertcat(*best)


def numbers(ops: Any, rp: Any, y: Any) -> dict[str, Any]:
    """The numbers of the replay ``rp`` at the affine map's values ``y``, in the vocabulary of ``ops``.

    Returns ``P`` (its data in the pattern's order), ``q``, ``r``, ``C`` (data), ``l``, ``u``, ``lb``,
    ``ub`` and the bounds' ``sides`` (the lower sides of every bound entry, then the upper ones
    negated), each only where ``rp`` recomputes it (``q`` and ``r`` always); the others are the
    general compile's (``rp.base``).  No check: the callers test finiteness in their own way.
    """
    out: dict[str, Any] = {}
    q = ops.const(rp.q0)
    r: Any = rp.r0
    if rp.q_lin is not None:  # set together with r_lin
        q = q + y[rp.q_lin]
        r = r + ops.total(y[rp.r_lin])
    if rp.has_P:
        data = ops.const(rp.P_base)
        pieces = ([rp.group] if rp.group is not None else []) + rp.sparse
        for piece, where in zip(pieces, rp.P_maps):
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

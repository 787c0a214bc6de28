r"""The numbers of a small replayed problem as one compiled CasADi function of the parameters.

:class:`~qpcontrol.qp.replay.Replay` computes a program's numbers after
``qp.update(...)`` with a dozen numpy calls: the affine map :math:`y = A z + c`
of the tape vector, the dense products :math:`2sM^\top W M`, :math:`2sM^\top W d`,
:math:`s\,d^\top W d` of the small parametric quadratic terms, and the scatter of
these into ``P.data`` and ``q``.  For a small problem (an IK step: seven
joints, three tasks) each numpy call costs more than its arithmetic, so this
module writes the same arithmetic once on CasADi ``SX`` symbols and calls it
through ``Function.buffer()``: one call, a few microseconds.

It covers problems whose parametric terms all sit in the replay's dense group
with constant weights and whose tape has no non-affine steps; any other
problem keeps the numpy path (:meth:`ReplayKernel.build` returns ``None``).
The numpy path stays the definition: the replay builds the kernel after a
few updates (a control loop) and uses it only if it reproduces the numpy
numbers at that point; the tests compare both paths with the general compile
over random updates.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._casadi_buffer import buffered

__all__ = ["ReplayKernel"]

#: largest problem compiled: variables, numbers out, and scalar products of the dense group (rows x
#: columns^2); the kernel evaluates every product as one instruction, so numpy's vectorised products win
#: beyond (measured, median replay, kernel against numpy: n = 7, 13 task rows: 12 against 41 us; n = 16,
#: 16 rows: 22 against 34 us; n = 20, 20 rows: 41 against 38 us; n = 30: 105 against 49 us)
MAX_VARIABLES = 64
MAX_NUMBERS = 4096
MAX_PRODUCTS = 4096


def _rows(sl: slice | None) -> tuple[int, int]:
    return (0, 0) if sl is None else (sl.start, sl.stop)


def _scatter(positions: np.ndarray, size: int) -> Any:
    """The 0/1 matrix ``S`` with ``(S v)[positions[k]] += v[k]``, as a CasADi ``DM``."""
    import casadi as ca

    k = positions.size
    return ca.DM(sp.csc_matrix((np.ones(k), (positions.astype(np.int64), np.arange(k))), shape=(size, k)))


class ReplayKernel:
    """``numbers(z)``: ``P.data``, ``q``, ``r``, ``C.data``, the row sides and the bound sides, in one vector.

    :attr:`parts` gives each piece's slice of the vector (``None`` for a piece the replay does not
    recompute); :meth:`__call__` returns a fresh vector for the tape vector ``z``.
    """

    @classmethod
    def build(cls, replay: Any) -> ReplayKernel | None:
        """The kernel of ``replay``, or ``None`` where it does not apply (module docstring)."""
        group = replay.group
        if replay.cmap.n > MAX_VARIABLES or replay.tape.steps or replay.sparse:
            return None
        if group is not None and (group.weights or group.R * group.K * group.K > MAX_PRODUCTS):
            return None  # a parametric weight is validated and installed by the numpy path
        if _size(replay) > MAX_NUMBERS:
            return None
        return cls(replay)

    def __init__(self, replay: Any):
        import casadi as ca

        tape, n = replay.tape, replay.cmap.n
        z = ca.SX.sym("z", tape.width)
        A = replay.A if sp.issparse(replay.A) else sp.csr_matrix(replay.A)
        y = ca.mtimes(ca.DM(sp.csc_matrix(A)), z) + ca.DM(np.asarray(replay.c, dtype=np.float64))

        def part(sl: slice) -> Any:
            return y[sl.start:sl.stop]

        q = ca.DM(np.asarray(replay.q0, dtype=np.float64))
        r = ca.SX(float(replay.r0))
        if replay.q_lin is not None:
            q = q + part(replay.q_lin)
            r = r + ca.sum1(part(replay.r_lin))
        pieces: list[Any] = []
        if replay.has_P:
            data = ca.DM(np.asarray(replay.P_base, dtype=np.float64))
            g = replay.group
            if g is not None:
                R, K = g.R, g.K
                Md = ca.reshape(part(g.M), K, R).T  # y[M] holds the (R, K) block row-major
                d = part(g.d)
                W2 = ca.DM(g.W2)
                WM = ca.mtimes(W2, Md)
                G = ca.mtimes(Md.T, WM)
                G = 0.5 * (G + G.T)
                # the group's entries of P: G at its structural pattern (p_rows, p_cols), as the numpy path
                flat = (np.asarray(g.p_rows, dtype=np.int64) * K + np.asarray(g.p_cols, dtype=np.int64)).tolist()
                entries = ca.reshape(G.T, K * K, 1)[flat]
                data = data + ca.mtimes(_scatter(replay.P_maps[0], data.numel()), entries)
                q = q + ca.mtimes(_scatter(np.asarray(g.q_pos), n), ca.mtimes(WM.T, d))
                r = r + 0.5 * ca.dot(d, ca.mtimes(W2, d))
            pieces.append(("P", data))
        pieces += [("q", q), ("r", r)]
        if replay.C_data is not None:
            pieces.append(("C", part(replay.C_data)))
        if replay.lu is not None:
            pieces += [("l", part(replay.lu[0])), ("u", part(replay.lu[1]))]
        if replay.bounds is not None:
            pieces += _bounds(replay, part(replay.bounds[2]))
        self.parts: dict[str, slice | None] = dict.fromkeys(("P", "q", "r", "C", "l", "u", "lb", "ub", "own"))
        start = 0
        for name, expr in pieces:
            self.parts[name] = slice(start, start + expr.numel())
            start += expr.numel()
        # the last number is 0 if P, q, r, C are finite, no side is NaN, no lower side is +inf and no upper side
        # -inf (an overflow can give any of these; the numpy path then names it), else NaN: one scalar to test
        finite = ca.vertcat(*[e for name, e in pieces if name in ("P", "q", "r", "C")])
        check = ca.sum1(ca.if_else(ca.fabs(finite) < np.inf, 0, np.nan))
        lower = [e for name, e in pieces if name == "l"]
        upper = [-e for name, e in pieces if name == "u"]
        raw = [part(replay.bounds[2])] if replay.bounds is not None else []  # lower sides, then upper ones negated
        below_inf = ca.vertcat(*(lower + upper + raw))
        if below_inf.numel():
            check = check + ca.sum1(ca.if_else(below_inf < np.inf, 0, np.nan))
        numbers = ca.vertcat(*[e for _, e in pieces])
        self.size = start + 1
        #: the same numbers as ``SX`` expressions of the tape vector ``z``: the pieces by name, ``"numbers"``
        #: (what :meth:`__call__` returns) and ``"check"`` (its last entry), for functions built on this one
        self.symbolic: dict[str, Any] = {"z": z, **dict(pieces), "numbers": ca.vertcat(numbers, check), "check": check}
        #: the numbers as a function of the tape vector (what :meth:`__call__` evaluates at :attr:`z`)
        self.function = ca.Function("replay_numbers", [z], [self.symbolic["numbers"]])
        #: the tape vector the kernel reads: write the parameters' values here, then call
        self.z = np.zeros(tape.width)
        #: the version of each tape parameter (``tape.params`` order) whose value ``z`` holds (-1: none yet)
        self.versions = [-1] * len(tape.params)
        self._out = np.zeros(self.size)
        self._fb, self._run = buffered(self.function, [self.z], [self._out])

    def __call__(self) -> np.ndarray | None:
        """The numbers at the tape vector :attr:`z` (a new array: programs never share a mutable buffer).

        ``None`` if a number of ``P``, ``q``, ``r``, ``C`` is not finite, a side is NaN, a lower side
        is ``+inf`` or an upper side ``-inf``.
        """
        self._run()
        out = self._out
        return None if math.isnan(out[-1]) else out.copy()


def _size(replay: Any) -> int:
    """How many numbers the kernel of ``replay`` returns, its check flag included (before building it)."""
    size = replay.q0.size + 2 + (replay.P_base.size if replay.has_P else 0)
    if replay.C_data is not None:
        size += replay.C_data.stop - replay.C_data.start
    if replay.lu is not None:
        size += 2 * (replay.lu[0].stop - replay.lu[0].start)
    if replay.bounds is not None:
        size += 2 * replay.cmap.n + 2 * replay.b_pos.size
    return int(size)


def _bounds(replay: Any, sides: Any) -> list[tuple[str, Any]]:
    r"""``lb``, ``ub`` and the ownership of each bound side, as the replay's ``_bounds`` defines them.

    ``sides`` holds the lower sides of all bound constraints' entries, then their upper sides negated;
    a column's ``lb`` is the largest lower side reaching it (``-inf`` if none), ``-ub`` the largest
    negated upper side; an entry owns its side if it attains it and no constraint listed before it does.
    The ownership comes back as 0/1 numbers, lower sides then upper sides.
    """
    import casadi as ca

    n, pos, which = replay.cmap.n, replay.b_pos, replay.b_which
    e = int(pos.size)
    best: list[list[Any]] = []
    own: list[Any] = [None] * (2 * e)
    for side in (0, 1):
        col_best = []
        for j in range(n):
            entries = np.flatnonzero(pos == j)
            if entries.size == 0:
                col_best.append(ca.SX(-np.inf))
                continue
            b = sides[side * e + int(entries[0])]
            for k in entries[1:]:
                b = ca.fmax(b, sides[side * e + int(k)])
            # the first constraint (smallest index) attaining the side, then who owns it
            order = entries[np.argsort(which[entries], kind="stable")]
            first: Any = ca.SX(float(len(replay.b_names)))
            for k in order[::-1]:
                first = ca.if_else(sides[side * e + int(k)] == b, float(which[k]), first)
            for k in entries:
                own[side * e + int(k)] = ca.logic_and(sides[side * e + int(k)] == b, first == float(which[k]))
            col_best.append(b)
        best.append(col_best)
    return [("lb", ca.vertcat(*best[0])), ("ub", -ca.vertcat(*best[1])), ("own", ca.vertcat(*own))]

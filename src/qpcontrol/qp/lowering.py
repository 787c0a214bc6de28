r"""The DSL's lowering of a parametric problem to a :class:`~qpcontrol.parametric.ParametricProgram`.

:class:`~qpcontrol.qp.replay.Replay` holds, for a parametric problem, the fixed
pattern and how each number follows from the tape vector :math:`z` of the
parameters' values: the affine map :math:`y = A z + c`, the small quadratic group
:math:`2sM^\top W M`, :math:`2sM^\top W d`, :math:`s\,d^\top W d` of the parametric
task terms, the scatter into ``P.data`` and ``q``, the row sides and the bound
sides.  Its numpy evaluation (:meth:`Replay.program_at`) is the reference; this
module writes the same arithmetic once on CasADi ``SX`` symbols of :math:`z`, dense
as DAQP takes the program, for :class:`~qpcontrol.loop.ControlLoop`, and checks
that the two agree at the current values before the record is returned.

A problem lowers if it is a QP whose parametric terms all sit in the replay's
dense group with constant weights and whose tape has no non-affine steps, up to
:data:`MAX_VARIABLES` variables; :func:`lower` says why not otherwise.
"""

from __future__ import annotations

import copy
import functools
import logging
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import UsageError
from ..parametric import DenseSymbols, ParametricProgram
from .evaluate import SolveSnapshot
from .replay import Replay
from .replay_checks import close

__all__ = ["lower", "MAX_VARIABLES"]

_LOG = logging.getLogger("qpcontrol")

#: largest problem lowered for a loop: variables, numbers, and scalar products of the dense group (rows x
#: columns^2); the CasADi functions evaluate every product as one instruction, so the general path's vectorised
#: numpy wins beyond (measured, median numbers, CasADi against numpy: n = 7, 13 task rows: 12 against 41 us;
#: n = 20, 20 rows: 41 against 38 us; n = 30: 105 against 49 us)
MAX_VARIABLES = 64
MAX_NUMBERS = 4096
MAX_PRODUCTS = 4096


def _scatter(positions: np.ndarray, size: int) -> Any:
    """The 0/1 matrix ``S`` with ``(S v)[positions[k]] += v[k]``, as a CasADi ``DM``."""
    import casadi as ca

    k = positions.size
    return ca.DM(sp.csc_matrix((np.ones(k), (positions.astype(np.int64), np.arange(k))), shape=(size, k)))


def _dense(nz: Any, indices: np.ndarray, indptr: np.ndarray, shape: tuple[int, int]) -> Any:
    """The dense ``SX`` matrix with the CSC pattern ``(indices, indptr)`` and nonzeros ``nz``."""
    import casadi as ca

    sparsity = ca.Sparsity(shape[0], shape[1], np.asarray(indptr).tolist(), np.asarray(indices).tolist())
    return ca.densify(ca.SX(sparsity, nz))


def why_not(replay: Replay | None, prog: Any) -> str | None:
    """Why the problem cannot loop, or ``None`` if it can."""
    if prog.is_nonlinear:
        return "it is a nonlinear program (casadi functions): its numbers are not a fixed-pattern function of parameters"
    if replay is None:
        return ("no parameter reaches its numbers, or an expression the replay cannot trace does "
                "(its numbers then come from the general compile after every update)")
    if replay.cmap.n > MAX_VARIABLES:
        return f"it has {replay.cmap.n} variables; a loop serves small dense problems (at most {MAX_VARIABLES})"
    if replay.tape.steps:
        return "its numbers depend on the parameters through a non-affine step (a product of parameters, say)"
    if replay.sparse:
        return "a parametric task term is too large for the dense group of a loop"
    group = replay.group
    if group is not None and group.weights:
        return "a weight of the objective is a parameter (validated as PSD at each update by the general path)"
    if group is not None and group.R * group.K * group.K > MAX_PRODUCTS:
        return f"its parametric task terms need more than {MAX_PRODUCTS} scalar products"
    if replay.size() > MAX_NUMBERS:
        return f"it has more than {MAX_NUMBERS} numbers"
    return None


def lower(replay: Replay, parameters: list[Any], positions: dict[int, tuple[Any, np.ndarray]]) -> ParametricProgram:
    """The :class:`ParametricProgram` of ``replay`` at the parameters' current values (module docstring).

    Raises
    ------
    UsageError
        If the CasADi numbers do not reproduce the numpy reference at the current values.
    """
    import casadi as ca

    # the loop's own replay: its caches of the last program and bound maps are not the live problem's (the two
    # may be used from two threads); the pattern, the maps and the parameters' order are shared, never mutated
    replay = copy.copy(replay)
    tape, cmap, base = replay.tape, replay.cmap, replay.base
    n = cmap.n
    on_tape = [p for p, _ in tape.params]
    others = [p for p in parameters if all(p is not q for q in on_tape)]
    names, shapes, slices = [], [], []
    start = 0
    for p in on_tape + others:
        names.append(p.name)
        shapes.append(tuple(p.shape))
        slices.append((start, start + p.size))
        start += p.size
    width = tape.width
    z0 = np.concatenate([np.ravel(p.value) for p in on_tape + others]) if start else np.zeros(0)
    z0.flags.writeable = False
    z = ca.SX.sym("z", width)
    sym = _symbols(replay, z)
    prog0 = replay.program_at(z0[:width])
    _check(sym, z, z0[:width], prog0)
    ordered = on_tape + others

    def evaluator(zv: np.ndarray) -> SolveSnapshot:
        return SolveSnapshot(cmap, ordered, positions, functools.partial(_values_of, zv, slices, shapes))

    _LOG.debug("lowered a parametric problem: n=%d m=%d, %d parameters, z of %d entries", n, base.m, len(names), start)
    return ParametricProgram(
        names=tuple(names), shapes=tuple(shapes), slices=tuple(slices), width=width, z0=z0, n=n, m=base.m,
        equalities=np.asarray(prog0.l == prog0.u), program=lambda zv: replay.program_at(zv[:width]), symbols=sym,
        z_sym=z, evaluator=evaluator)


def _values_of(z: np.ndarray, slices: list[tuple[int, int]], shapes: list[tuple[int, ...]]) -> list[np.ndarray]:
    """The parameters' values held in ``z`` (read-only views), in the order of ``slices``."""
    return [z[a:b].reshape(s) for (a, b), s in zip(slices, shapes)]


def _symbols(replay: Replay, z: Any) -> DenseSymbols:
    """The replay's numbers as ``SX`` expressions of ``z``, dense as DAQP takes them."""
    import casadi as ca

    base, n = replay.base, replay.cmap.n
    A = replay.A if sp.issparse(replay.A) else sp.csr_matrix(replay.A)
    y = ca.mtimes(ca.DM(sp.csc_matrix(A)), z) + ca.DM(np.asarray(replay.c, dtype=np.float64))

    def part(sl: slice) -> Any:
        return y[sl.start:sl.stop]

    q = ca.DM(np.asarray(replay.q0, dtype=np.float64))
    r = ca.SX(float(replay.r0))
    if replay.q_lin is not None and replay.r_lin is not None:  # set together
        q = q + part(replay.q_lin)
        r = r + ca.sum1(part(replay.r_lin))
    finite: list[Any] = [q, r]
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
            finite = [q, r]
        indices, indptr = replay.P_pattern
        H = _dense(data, indices, indptr, (n, n))
        finite.append(data)
    else:
        H = ca.SX(ca.DM(base.P.toarray()))
    if replay.C_data is not None:
        indices, indptr, shape = replay.C_pattern
        cd = part(replay.C_data)
        At = _dense(cd, indices, indptr, shape).T
        finite.append(cd)
    else:
        At = ca.SX(ca.DM(base.C.toarray().T.copy()))
    l, u = ca.SX(ca.DM(base.l)), ca.SX(ca.DM(base.u))
    below_inf: list[Any] = []
    if replay.lu is not None:
        rows = replay.lu_rows.tolist()
        lo, hi = part(replay.lu[0]), part(replay.lu[1])
        l[rows], u[rows] = lo, hi
        below_inf += [lo, -hi]
    lb, ub = ca.SX(ca.DM(base.lb)), ca.SX(ca.DM(base.ub))
    if replay.bounds is not None:
        sides = part(replay.bounds[2])  # lower sides of every bound entry, then the upper ones negated
        lb, ub = _bound_sides(replay, sides)
        below_inf.append(sides)
    # 0 if P, q, r, C are finite, no side is NaN, no lower side is +inf and no upper side -inf (an overflow can
    # give any of these; the general path then names it), else NaN: one scalar to test
    check = ca.sum1(ca.if_else(ca.fabs(ca.vertcat(*finite)) < np.inf, 0, np.nan))
    if below_inf:
        check = check + ca.sum1(ca.if_else(ca.vertcat(*below_inf) < np.inf, 0, np.nan))
    return DenseSymbols(H=H, At=At, q=q, l=l, u=u, lb=lb, ub=ub, r=r, check=check)


def _bound_sides(replay: Replay, sides: Any) -> tuple[Any, Any]:
    r"""``lb`` and ``ub`` from the bound entries' sides, as :meth:`Replay.program_at` computes them.

    A column's ``lb`` is the largest lower side reaching it (``-inf`` if none), ``-ub`` the largest negated
    upper side.  Which constraint owns a side matters only to the program record's maps, which the numpy reference builds.
    """
    import casadi as ca

    n, pos = replay.cmap.n, replay.b_pos
    e = int(pos.size)
    best: list[list[Any]] = [[], []]
    for side in (0, 1):
        for j in range(n):
            entries = np.flatnonzero(pos == j)
            b: Any = ca.SX(-np.inf) if entries.size == 0 else sides[side * e + int(entries[0])]
            for k in entries[1:]:
                b = ca.fmax(b, sides[side * e + int(k)])
            best[side].append(b)
    return ca.vertcat(*best[0]), -ca.vertcat(*best[1])


def _check(sym: DenseSymbols, z: Any, z0: np.ndarray, prog: Any) -> None:
    """The CasADi numbers at ``z0`` equal the numpy reference's program ``prog`` (to round-off), or UsageError."""
    import casadi as ca

    f = ca.Function("lowered", [z], [sym.H, sym.At, sym.q, sym.l, sym.u, sym.lb, sym.ub, sym.r, sym.check])
    H, At, q, l, u, lb, ub, r, check = (np.asarray(ca.DM(v)) for v in f(z0))
    want = {"P": prog.P.toarray(), "C": prog.C.toarray(), "q": prog.q, "l": prog.l, "u": prog.u,
            "lb": prog.lb, "ub": prog.ub, "r": np.array(prog.r)}
    got = {"P": H, "C": At.T, "q": q.ravel(), "l": l.ravel(), "u": u.ravel(), "lb": lb.ravel(), "ub": ub.ravel(),
           "r": r.ravel()[0]}
    for key, ref in want.items():
        mine = np.asarray(got[key], dtype=np.float64).reshape(np.shape(ref))
        if not close(mine, ref):
            raise UsageError(f"the loop's `{key}` differs from the general path's at the current values "
                             "(please report this problem): use qp.solve")
    if not float(check.ravel()[0]) == 0.0:
        raise UsageError("the problem's numbers are not finite at the current parameter values")

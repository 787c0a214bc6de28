r"""The parametric QP of a problem: after ``qp.update(...)``, recompute the numbers a parameter reaches.

A problem's parametric pieces are read once on CasADi symbols of the parameters
(:mod:`qpcontrol.qp.symbolic`): the parametric task terms' part of ``P``, ``q``, ``r`` (eq. 88,
:math:`P \mathrel{+}= 2sM^\top W M`, :math:`q \mathrel{+}= 2sM^\top W d`, :math:`r \mathrel{+}= s\,d^\top W d`,
as :func:`~qpcontrol.qp.quadratic.term_contribution`), the parametric rows of ``C`` over their
structural pattern (fixed for every value of the parameters), the row sides a parameter reaches and
the bound constraints' sides (a side belongs to the first constraint attaining it,
:func:`~qpcontrol.qp.assemble.bound_owners`).  The fixed parts are the general compile's numbers,
merged in by pattern.  That one definition has two uses.  After an update (the general path) its numbers
are one sparse affine map ``y = A z + c`` (the CasADi jacobian: most numbers are affine in the
parameters) plus a CasADi function of the entries that are not (products of parameters, eq. 88's
terms); :mod:`qpcontrol.qp.lowering` calls the whole function on symbols, dense, for a control loop.

A program shares its unchanged arrays with the previous one (programs are never mutated).  The
general compile (:func:`qpcontrol.qp.assemble.assemble`, the kernels on scipy.sparse) stays the ground
truth: the replay is checked against it at its first compile (:meth:`Replay.build`) and by the tests
over random updates, and a problem it cannot read (an NLP, an expression built outside the kernels)
keeps the general path.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp

from .._casadi_buffer import buffered
from ..program import NonlinearProgram, QuadraticProgram, check_numbers
from ..tolerances import EXACT
from .assemble import assemble, bound_sides, objective_part
from .constraints import Constraint
from .expressions import Expr, current
from .layout import ColumnMap, is_selection
from .parameters import Parameter, values_at
from .quadratic import QuadExpr, Term, check_weight
from .symbolic import Sym, Symbolic, Unsupported, block_diagonal, is_parametric, recolumn, sx_of, take

__all__ = ["Replay", "close", "first_difference", "PARTS"]

_LOG = logging.getLogger("qpcontrol")

#: parameter values beyond this magnitude are read by the general compile.  CasADi's symbols simplify ``x - x`` and
#: ``0 * x`` to 0, the exact value, where the general compile's floating point may overflow in ``x`` and report
#: ``inf - inf`` as NaN: beyond HUGE, where that can start with a product of two parameters, the general compile's
#: report is the answer; below it, only a product of three or more large factors can overflow, and there the replay
#: has the number exact arithmetic gives (tests/qp/test_replay.py)
HUGE = 1e150

#: a replay whose structural pattern holds more than GROWTH x the general compile's entries (+ GROWTH_FLOOR) is not
#: used: a solver would factor that many more entries at every solve for zeros a parameter may some day fill
GROWTH, GROWTH_FLOOR = 2, 64

#: the replay's numbers, in the order of its function's outputs: ``P`` and ``C`` as their nonzeros in the
#: pattern's (CSC) order, the bound constraints' lower and upper sides entry by entry
PARTS = ("P", "q", "r", "C", "l", "u", "lo", "hi")


def _matrix(prev: sp.csc_matrix | None, data: np.ndarray, fixed: tuple[Any, ...]) -> sp.csc_matrix:
    """A CSC matrix with the fixed pattern ``(indices, indptr, shape)`` and the numbers ``data``.

    ``prev`` itself if its numbers are ``data`` byte for byte (solvers then recognise the same matrix),
    else a shallow copy of it (its canonical pattern is never mutated) with the new numbers.
    """
    if prev is None:
        M = sp.csc_matrix((data, fixed[0], fixed[1]), shape=fixed[2])
        M.has_sorted_indices = True
        return M
    if prev.data.tobytes() == data.tobytes():
        return prev
    out = object.__new__(type(prev))
    out.__dict__.update(prev.__dict__)
    out.data = data
    return out


def close(a: Any, b: Any) -> bool:
    """``a`` equals ``b`` (arrays or sparse matrices, ``b`` sparse and ``a`` dense allowed) to round-off.

    The same shape, the same non-finite entries, and the finite ones within ``EXACT.atol`` times
    ``1 +`` the largest of them.
    """
    if sp.issparse(b) and sp.issparse(a):
        if a.shape != b.shape:
            return False
        d = (a - b).tocsr()
        diff = float(abs(d).max()) if d.nnz else 0.0
        return diff <= EXACT.atol * (1.0 + (float(abs(b).max()) if b.nnz else 0.0))
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b.toarray() if sp.issparse(b) else b, dtype=np.float64)
    if a.shape != b.shape:
        return False
    fin = np.isfinite(b)
    if not np.array_equal(fin, np.isfinite(a)) or not np.array_equal(a[~fin], b[~fin]):
        return False
    scale = 1.0 + float(np.max(np.abs(b[fin]), initial=0.0))
    return bool(np.all(np.abs(a[fin] - b[fin]) <= EXACT.atol * scale))


def first_difference(got: dict[str, Any], want: QuadraticProgram) -> str | None:
    """The first of the numbers ``q, l, u, lb, ub, P, C, r`` where ``got`` is not :func:`close` to ``want``'s."""
    return next((k for k in ("q", "l", "u", "lb", "ub", "P", "C", "r")
                 if got[k] is not getattr(want, k) and not close(got[k], getattr(want, k))), None)


def _pattern_grew(base: QuadraticProgram, replayed: QuadraticProgram, structured: bool) -> bool:
    """True if the replay's ``P`` or ``C`` has more stored entries than the general compile allows.

    A stage-structured program must keep its pattern exactly; others may gain the entries a parameter can
    reach beyond its current zeros, up to twice the general compile's count.
    """
    if structured:
        return not all(getattr(replayed, k).shape == getattr(base, k).shape
                       and np.array_equal(getattr(replayed, k).indptr, getattr(base, k).indptr)
                       and np.array_equal(getattr(replayed, k).indices, getattr(base, k).indices) for k in ("P", "C"))
    return replayed.P.nnz > GROWTH * base.P.nnz + GROWTH_FLOOR or replayed.C.nnz > GROWTH * base.C.nnz + GROWTH_FLOOR


def _weight(s: Symbolic, t: Term, e: Sym) -> Any:
    """The weight of ``t`` as ``SX`` (a scalar, or ``size x size``): a parameter's full form, a constant's nonzeros."""
    import casadi as ca

    W = t.weight
    if isinstance(W, Parameter):
        form = check_weight(W, e.size, t.name, e.shape, t.convexity)  # at the current value: its form
        v = s.parameter(W)
        if isinstance(form, float):
            return v
        if np.ndim(form) == 1:
            return ca.diag(v)
        full = block_diagonal(v, *W.shape) if sp.issparse(form) else ca.reshape(v, e.size, e.size).T
        return 0.5 * (full + full.T)  # as check_weight symmetrises the value
    if isinstance(W, float):
        return ca.SX(W)
    Ws = sp.diags(np.asarray(W, dtype=np.float64)).tocsr() if not sp.issparse(W) and np.ndim(W) == 1 \
        else sp.csr_matrix(W, dtype=np.float64)
    Ws.eliminate_zeros()  # the general compile's products keep only a constant weight's nonzeros
    return sx_of(Ws)


def _keys(sparsity: Any) -> np.ndarray:
    """The entries of a CasADi sparsity as ``column * rows + row``, in its (CSC) order."""
    colind, row = (np.asarray(a, dtype=np.int64) for a in (sparsity.colind(), sparsity.row()))
    return np.repeat(np.arange(sparsity.size2(), dtype=np.int64), np.diff(colind)) * max(sparsity.size1(), 1) + row


def _merge(fixed: sp.spmatrix, sparsity: Any) -> tuple[tuple[np.ndarray, np.ndarray, tuple[int, int]], np.ndarray,
                                                       np.ndarray]:
    """A numeric matrix plus an ``SX`` one of the same shape, over the union of their patterns.

    Returns the union's CSC pattern ``(indices, indptr, shape)`` (read-only arrays: every replayed program
    shares them), the fixed matrix's numbers on it, and where the ``SX`` matrix's nonzeros land.
    """
    fixed = sp.csc_matrix(fixed)
    fixed.sort_indices()
    m, n = fixed.shape
    K = max(m, 1)
    k_fixed = np.repeat(np.arange(n, dtype=np.int64), np.diff(fixed.indptr)) * K + fixed.indices
    k_sym = _keys(sparsity)
    keys = np.union1d(k_fixed, k_sym)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(keys // K, minlength=n))]).astype(np.int32)
    indices = (keys % K).astype(np.int32)
    for a in (indptr, indices):
        a.setflags(write=False)
    data = np.zeros(keys.size)
    np.add.at(data, np.searchsorted(keys, k_fixed), fixed.data)
    return (indices, indptr, (m, n)), data, np.searchsorted(keys, k_sym)


class Replay:
    """The parametric QP of one problem (module docstring): build once, then :meth:`program` after updates.

    Use :meth:`build`, which returns ``None`` for problems the replay does not cover.

    Attributes
    ----------
    params : list of (Parameter, int)
        The parameters reaching the numbers, and the first entry of each in the vector ``z``.
    width : int
        Entries of ``z``.
    numbers : casadi.Function
        ``z -> PARTS``: every number of :data:`PARTS` this replay recomputes (the others are the general
        compile's), the definition both evaluations use.
    merges : dict
        ``P`` and ``C`` where recomputed: the union pattern (CSC ``(indices, indptr, shape)``), the numbers of
        the fixed part, and where the function's nonzeros land (:func:`_merge`).
    weighted : list of Term
        The terms whose weight is a parameter (validated before each new program).
    A, c : scipy.sparse.csr_matrix, ndarray
        ``y = A z + c``: the numbers a replayed program holds anew, but for the curved ones (:meth:`_affine_map`).
    """

    @classmethod
    def build(cls, variables: Sequence[Any], objective: QuadExpr, constraints: Sequence[Constraint],
              order: np.ndarray | None, structure: dict[str, Any] | None, cache: dict[int, Any],
              compiled: tuple[QuadraticProgram | NonlinearProgram, ColumnMap] | None = None
              ) -> tuple[Replay | None, QuadraticProgram | NonlinearProgram, ColumnMap]:
        """``(replay or None, program, column map)``: the first compile, and its replay where one applies.

        ``None`` for a problem without parameters, an NLP, or an expression the replay cannot
        read; the program is then the general path's.  Errors of the general compile propagate.
        ``compiled`` is the general compile ``(program, column map)`` at the current values when it
        was already made (the replay then shares its arrays).
        """
        base, cmap = compiled if compiled is not None else assemble(variables, objective, constraints, order,
                                                                    structure, cache)
        if not isinstance(base, QuadraticProgram):
            return None, base, cmap
        if not (objective.is_parametric or any(is_parametric(c.expr) or is_parametric(c.lo) or is_parametric(c.hi)
                                               for c in constraints)):
            return None, base, cmap
        try:
            replay = cls(base, cmap, objective, constraints, cache, (variables, objective, constraints, order, structure))
        except Unsupported as exc:  # what the replay cannot read, the general compile does after each update
            _LOG.debug("no numeric replay (the general compile after each update): %s", exc)
            return None, base, cmap
        assert replay.prog is not None
        if _pattern_grew(base, replay.prog, structure is not None):
            # the structural pattern is wider than the general compile's (a parametric weight whose first value
            # has zeros its form can fill, e.g. a diagonal value of a full stage-wise weight): a stage-structured
            # program (HPIPM) must keep the general compile's pattern exactly, so the general path serves it
            return None, base, cmap
        return replay, replay.prog, cmap

    def __init__(self, base: QuadraticProgram, cmap: ColumnMap, objective: QuadExpr, constraints: Sequence[Constraint],
                 cache: dict[int, Any],
                 problem: tuple[Sequence[Any], QuadExpr, Sequence[Constraint], np.ndarray | None, dict[str, Any] | None]):
        import casadi as ca

        self.cmap, self.base, self._problem = cmap, base, problem
        n, s = cmap.n, Symbolic()
        place = lambda e: recolumn(e.M, cmap(e.cols), n)  # noqa: E731  (the columns of x, as assemble places them)
        # ------------------------------------------------------------ objective: P = P0 + the parametric terms' part
        fixed = QuadExpr([t for t in objective.terms if not t.is_parametric],
                         [e for e in objective.linear if not e.is_parametric], objective.constant)
        P0, q0, r0, _ = objective_part(fixed, cmap, cache)
        G, q, r = ca.SX(n, n), ca.SX(0, 1), ca.SX(0, 1)  # without a parameter, P, q, r are the general compile's
        if objective.is_parametric:
            q, r = sx_of(sp.csc_matrix(q0.reshape(-1, 1))), ca.SX(r0)  # q0's zeros: structural
        self.weighted = [t for t in objective.terms if isinstance(t.weight, Parameter)]
        # the entries of P, q, r that are products of parameters (eq. 88 with a parametric M or W): not affine
        bent = {"P": ca.Sparsity(n, n), "q": ca.Sparsity(n, 1), "r": ca.Sparsity(1, 1)}
        for t in objective.terms:
            if t.is_parametric:
                e = s.expr(t.expr)
                M, W2 = place(e), (2.0 * t.scale) * _weight(s, t, e)
                WM = W2 * M if W2.is_scalar() else ca.mtimes(W2, M)
                GM, qM = ca.mtimes(M.T, WM), ca.mtimes(WM.T, e.d)
                G, q = G + GM, q + qM
                r = r + 0.5 * ca.dot(e.d, W2 * e.d if W2.is_scalar() else ca.mtimes(W2, e.d))
                bent["r"] = ca.Sparsity.dense(1, 1)
                if not (M.is_constant() and W2.is_constant()):
                    bent["P"], bent["q"] = bent["P"] + GM.sparsity() + GM.sparsity().T, bent["q"] + qM.sparsity()
        for lin in objective.linear:
            if lin.is_parametric:
                e = s.expr(lin)
                q, r = q + place(e).T, r + e.d
        P = ca.triu(G) + ca.triu(G, False).T  # exactly symmetric, from G's upper triangle (each product once)
        # ---------------------------------------------------------- constraints: C = the fixed rows + the parametric
        C, C0, lu, self.lu_rows, self.b_entries = self._constraints(s, constraints, place)
        #: the column of each bound entry, in the order of the sides ``lo`` and ``hi``
        self.positions = np.concatenate([pos for _, pos, _ in self.b_entries] + [np.empty(0, np.int64)]).astype(np.int64)
        parts = dict(zip(PARTS, (P, q, r, C) + lu))
        self.params, self.width = s.params, s.width
        self._affine_map(s.z, parts, bent, {"P": P0, "C": C0})
        self._lock = threading.Lock()
        self._buffer: tuple[Any, ...] | None = None
        self._last: dict[str, sp.csc_matrix] = {}
        self.versions: tuple[int, ...] | None = None
        self.prog: QuadraticProgram | None = None
        self._check_against(base)

    def _affine_map(self, z: Any, parts: dict[str, Any], bent: dict[str, Any], fixed_parts: dict[str, Any]) -> None:
        """What is recomputed, and how: ``y = A z + c`` plus the curved numbers, as they land in the program.

        A number affine in ``z`` (most are) is a row of one sparse product, ``A`` its constant jacobian. The curved
        ones are evaluated by their own function: eq. 88's entries with a parametric ``M`` or ``W`` (patterns in
        ``bent``, never differentiated: the costly part of a symbolic jacobian) and those whose jacobian depends on
        ``z`` (a product of parameters in an expression).  A part no parameter reaches is the general compile's.
        """
        import casadi as ca

        vectors = [ca.vec(v.nz[:]) if k in "PC" else ca.densify(v) for k, v in parts.items()]
        ends = np.cumsum([0] + [v.numel() for v in vectors])
        curved = np.concatenate([
            np.isin(_keys(parts[k].sparsity() if k in "PC" else ca.Sparsity.dense(v.numel(), 1)), _keys(bent[k]))
            if k in bent else np.zeros(v.numel(), bool) for k, v in zip(PARTS, vectors)])
        Y = ca.vertcat(*vectors)
        flat = np.flatnonzero(~curved)
        J = ca.jacobian(Y if flat.size == Y.numel() else take(Y, flat), z)
        nz_rows = flat[np.asarray(J.sparsity().get_triplet()[0], dtype=np.int64)]
        if not J.is_constant():
            curved[nz_rows[np.asarray(ca.which_depends(ca.vec(J.nz[:]), z, 1, True), bool)]] = True
        reached = curved | np.bincount(nz_rows, minlength=Y.numel()).astype(bool)
        varying = {k: bool(reached[a:b].any()) for k, a, b in zip(PARTS, ends[:-1], ends[1:])}
        for pair in (("l", "u"), ("lo", "hi")):  # each pair of sides is recomputed together or not at all
            both = varying[pair[0]] or varying[pair[1]]
            varying.update(dict.fromkeys(pair, both))
        self.recomputed = tuple(k for k in PARTS if varying[k])
        # P and C where recomputed: the union of the fixed part's pattern and the parametric part's (structural)
        self.merges = {k: _merge(fixed_parts[k], parts[k].sparsity()) for k in "PC" if k in self.recomputed}
        #: the parametric part of every recomputed number (constants included): the definition both evaluations use
        self.numbers = ca.Function("replay_numbers", [z], [vectors[PARTS.index(k)] for k in self.recomputed])
        entries, places = [np.empty(0, np.int64)], [np.empty(0, np.int64)]
        fixed: list[np.ndarray] = []
        for k in self.recomputed:
            i = PARTS.index(k)
            at, fix = self._landing(k, ends[i + 1] - ends[i])
            entries.append(np.arange(ends[i], ends[i + 1]))
            places.append(at + sum(f.size for f in fixed))
            fixed.append(fix)
        rows, place = np.concatenate(entries), np.concatenate(places).astype(np.int64)  # Y's entry, where it lands (once)
        out = np.full(Y.numel(), -1)
        out[rows] = place
        at0 = np.concatenate([np.asarray(v, dtype=np.float64).ravel() for v in self.numbers.call([np.zeros(self.width)])]
                             + [np.zeros(0)])
        self.c = np.concatenate(fixed + [np.zeros(0)])
        self.c[place] += np.where(curved[rows], 0.0, at0)
        J0 = sp.coo_matrix(ca.Function("J", [z], [J])(np.zeros(self.width)).sparse())
        keep = (out[flat[J0.row]] >= 0) & ~curved[flat[J0.row]]
        self.A = sp.csr_matrix((J0.data[keep], (out[flat[J0.row[keep]]], J0.col[keep])), shape=(self.c.size, self.width))
        self.curved_at = place[curved[rows]]
        #: the numbers a parameter can change: the others are the general compile's, already checked
        self.moving = np.union1d(np.flatnonzero(np.diff(self.A.indptr)), self.curved_at)
        self.curved = ca.Function("replay_curved", [z], [take(Y, rows[curved[rows]])]) if self.curved_at.size else None
        ends = np.cumsum([0] + [f.size for f in fixed])
        self.slices = [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])]

    def _landing(self, k: str, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Where the ``size`` numbers of part ``k`` land in the program's array, and that array's fixed numbers."""
        if k in self.merges:
            return self.merges[k][2], self.merges[k][1]
        if k in ("l", "u"):  # the rows a parameter reaches; the others are the general compile's
            fix = getattr(self.base, k).copy()
            fix[self.lu_rows] = 0.0
            return self.lu_rows, fix
        return np.arange(size), np.zeros(size)

    def _constraints(self, s: Symbolic, constraints: Sequence[Constraint], place: Any) -> tuple[Any, ...]:
        """The rows and bounds as ``assemble._rows`` makes them, the parametric ones on symbols.

        Returns ``(C's parametric rows, C's fixed rows (CSC), (l, u, lower and upper bound sides), the rows of
        l and u given, the bound entries)``; ``l`` and ``u`` hold the rows a parameter reaches, the bound sides
        every bound entry where a parameter reaches one.
        """
        import casadi as ca

        n = self.cmap.n
        sym, fixed, lows, ups, rows, entries, los, his = [], [], [], [], [], [], [], []
        any_side = any(is_parametric(c.lo) or is_parametric(c.hi) for c in constraints
                       if not is_parametric(c.expr) and c.kind == "ineq" and is_selection(c.expr))
        m0 = 0
        for c in constraints:
            e = c.expr
            parametric, size = is_parametric(e), int(np.prod(e.shape, dtype=np.int64))
            sided = is_parametric(c.lo) or is_parametric(c.hi)
            if not parametric and c.kind == "ineq" and is_selection(e):
                entries.append((str(c.name), self.cmap(e.cols[e.M.indices]), e.shape))
                if any_side:
                    d = sx_of(e.const)
                    los.append(self._side(s, c.lo, e.shape, -np.inf) - d)
                    his.append(self._side(s, c.hi, e.shape, np.inf) - d)
                continue
            if parametric and c.kind == "ineq" and is_selection(current(e)):
                raise Unsupported("a parametric expression that is a selection (the general path makes it bounds)")
            if parametric:
                x = s.expr(e)
                sym.append(place(x))
                fixed.append(sp.csr_matrix((size, n)))
            else:
                sym.append(ca.SX(size, n))
                fixed.append(sp.csr_matrix((e.M.data, self.cmap(e.cols)[e.M.indices], e.M.indptr), shape=(size, n)))
            if parametric or sided:
                d = x.d if parametric else sx_of(e.const)
                rows.append(np.arange(m0, m0 + size))
                lows.append(self._side(s, c.lo, e.shape, -np.inf) - d)
                ups.append(self._side(s, c.hi, e.shape, np.inf) - d)
            m0 += size
        C = ca.vertcat(*sym) if sym else ca.SX(0, n)
        C0 = sp.csc_matrix(sp.vstack(fixed, format="csr")) if fixed else sp.csc_matrix((0, n))
        cat = tuple(ca.vertcat(*v) if v else ca.SX(0, 1) for v in (lows, ups, los, his))
        return C, C0, cat, np.concatenate(rows).astype(np.int64) if rows else np.empty(0, np.int64), entries

    @staticmethod
    def _side(s: Symbolic, b: Any, shape: tuple[int, ...], default: float) -> Any:
        """A side of a constraint as values broadcast to ``shape`` (as ``Constraint.bounds``), an ``SX`` column."""
        if b is None:
            return sx_of(np.full(shape, default).ravel())
        if is_parametric(b):
            bshape, v = s.values(b)
            return take(v, np.broadcast_to(np.arange(int(np.prod(bshape, dtype=np.int64))).reshape(bshape), shape))
        v = b.const.reshape(b.shape) if isinstance(b, Expr) else np.asarray(b, dtype=np.float64)
        return sx_of(np.broadcast_to(v, shape).ravel())

    # ------------------------------------------------------------ evaluation
    def __getstate__(self) -> dict[str, Any]:  # pickle, copy and deepcopy: a copy has its own lock and buffer
        return {**self.__dict__, "_lock": None, "_buffer": None, "_last": {}}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._lock = threading.Lock()

    def _y(self, z: np.ndarray) -> tuple[list[np.ndarray], bool]:
        """The recomputed numbers at ``z`` as they land in the program (views of one fresh array).

        Also whether every number a parameter reaches is finite (the others are the general compile's).
        """
        y = self.A @ z + self.c
        if self.curved is not None:
            with self._lock:
                if self._buffer is None:
                    zin, buf = np.zeros(self.width), np.zeros(self.curved_at.size)
                    self._buffer = (zin, buf) + buffered(self.curved, [zin], [buf])
                zin, buf, _, run = self._buffer
                zin[:] = z
                run()
                y[self.curved_at] += buf
        return [y[sl] for sl in self.slices], bool(np.isfinite(y[self.moving]).all())

    def program(self) -> QuadraticProgram:
        """The program at the parameters' current values (the previous one if none changed).

        Raises
        ------
        NonConvexError
            If a parametric weight is no longer positive semidefinite.
        InputError
            If the numbers are not finite (an overflow in a product of parameters).
        """
        versions = tuple(p.version for p, _ in self.params)
        if self.prog is not None and versions == self.versions:
            return self.prog
        for t in self.weighted:  # validated first: a rejected weight changes nothing
            size = int(np.prod(t.expr.shape, dtype=np.int64))
            check_weight(t.weight, size, t.name, t.expr.shape, t.convexity)
        prog = self.program_at(np.concatenate([p.value.ravel() for p, _ in self.params] + [np.zeros(0)]))
        self.prog, self.versions = prog, versions
        return prog

    def program_at(self, z: np.ndarray) -> QuadraticProgram:
        """The program at ``z`` (its parametric weights unchecked: :meth:`program` checks them).

        The reference of a control loop's numbers (:mod:`qpcontrol.qp.lowering`); the replay's cache of
        the current program is left as it is.  Values beyond :data:`HUGE` take the general compile.

        Raises
        ------
        InputError
            If the numbers are not finite (an overflow in a product of parameters), naming the field.
        """
        z = np.asarray(z, dtype=np.float64)
        if z.size and not float(np.max(np.abs(z))) <= HUGE:
            with values_at({id(p): z[a:a + p.size].reshape(p.shape) for p, a in self.params}):
                prog = assemble(*self._problem, cache={})[0]  # names a non-finite number (QuadraticProgram's checks)
            assert isinstance(prog, QuadraticProgram)
            return prog
        parts, finite = self._y(z)
        return self._assembled(dict(zip(self.recomputed, parts)), finite)

    def _assembled(self, nums: dict[str, np.ndarray], finite: bool) -> QuadraticProgram:
        """The program record with the recomputed numbers ``nums``, checked, its arrays read-only.

        Raises
        ------
        InputError
            If a number is not finite or a side admits no point (an overflow in a product of parameters),
            naming it as the general compile does (:func:`~qpcontrol.program.check_numbers`).
        """
        fields: dict[str, Any] = {k: nums[k] for k in ("q", "l", "u") if k in nums}
        if "r" in nums:
            fields["r"] = float(nums["r"][0])
        for k, (pattern, _, _) in self.merges.items():
            # the current program's matrix if it has this pattern (one a solver session knows, shared_matrices),
            # else the last one made here (never the general compile's of a value beyond HUGE)
            prev = getattr(self.prog, k) if self.prog is not None else None
            if prev is not self._last.get(k) and not (prev is not None and prev.shape == pattern[2] and np.array_equal(
                    prev.indptr, pattern[1]) and np.array_equal(prev.indices, pattern[0])):
                prev = self._last.get(k)
            fields[k] = self._last[k] = _matrix(prev, nums[k], pattern)
        if "lo" in nums:  # with "hi": a column's lb is its largest lower side, the first attaining it owns it
            ends = np.cumsum([0] + [p.size for _, p, _ in self.b_entries])
            with np.errstate(invalid="ignore"):
                fields["lb"], fields["ub"], maps = bound_sides(self.cmap.n, [
                    (name, pos, nums["lo"][a:b], nums["hi"][a:b], shape)
                    for (name, pos, shape), a, b in zip(self.b_entries, ends[:-1], ends[1:])])
            fields["constraints"] = {**self.base.constraints, **maps}
        if not finite:  # a number a parameter reaches is not finite: the check names it as the general compile does
            check_numbers(fields)
        for k in ("q", "l", "u", "lb", "ub", "P", "C"):
            if k in fields:
                (fields[k].data if k in ("P", "C") else fields[k]).flags.writeable = False
        prog = object.__new__(QuadraticProgram)  # the frozen record with the new fields (all checked)
        prog.__dict__.update(self.base.__dict__)
        prog.__dict__.update(fields)
        return prog

    def symbols(self, z: Any) -> dict[str, Any]:
        """The recomputed :data:`PARTS` as ``SX`` of the symbols ``z``, whole as a program holds them.

        ``P`` and ``C`` dense: the loop's numbers (:mod:`qpcontrol.qp.lowering`); ``"recomputed"``: the function's outputs.
        """
        import casadi as ca

        nums = dict(zip(self.recomputed, self.numbers.call([z])))
        out: dict[str, Any] = {"recomputed": nums}
        for k, v in nums.items():
            at, fix = self._landing(k, v.numel())
            out[k] = sx_of(fix)
            out[k][at.tolist(), 0] = take(out[k], at) + v
            if k in self.merges:
                indices, indptr, shape = self.merges[k][0]
                out[k] = ca.densify(ca.SX(ca.Sparsity(shape[0], shape[1], indptr.tolist(), indices.tolist()), out[k]))
        return out

    def _check_against(self, base: QuadraticProgram) -> None:
        """The replay at the current values equals the general compile (to round-off), or it is not used."""
        prog = self.program()
        if (name := first_difference(prog.__dict__, base)) is not None:
            raise Unsupported(f"the replayed `{name}` differs from the general compile")
        for name, cm in base.constraints.items():
            mine = prog.constraints[name]
            same = cm.kind == mine.kind and np.array_equal(cm.index, mine.index)
            if same and cm.kind == "bounds":
                same = all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in
                           ((cm.owns_lower, mine.owns_lower), (cm.owns_upper, mine.owns_upper)))
            if not same:
                raise Unsupported(f"the replayed map of constraint {name!r} differs from the general compile")

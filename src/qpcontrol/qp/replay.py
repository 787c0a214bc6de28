r"""The fast re-assembly of a parametric problem: after ``qp.update(...)``, recompute the numbers only.

The sparsity pattern of ``P``, ``C`` and the bounds does not depend on the parameters' values (a
parameter is dense by design, and the patterns of :mod:`qpcontrol.qp.trace` are structural), so
:class:`Replay` fixes it at the first compile.  Every coefficient, constant and side a parameter
reaches is a row of one affine map :math:`y = A z + c` of the tape vector
(:mod:`qpcontrol.qp.affine_map`); the parametric quadratic terms are the pieces of
:mod:`qpcontrol.qp.replay_terms`; the numbers follow from :math:`y` by the one definition
:func:`qpcontrol.qp.numbers.numbers` (numpy here, CasADi symbols for :mod:`qpcontrol.qp.lowering`).

A program shares its unchanged arrays with the previous one (programs are never mutated).  The
general compile (:func:`qpcontrol.qp.assemble.assemble`) stays the ground truth: the replay is
checked against it at its first compile (:meth:`Replay.build`) and by the tests over random updates,
and a problem it cannot trace (an NLP, an expression built outside the kernels) keeps the general path.
"""

from __future__ import annotations

import logging
from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import NonlinearProgram, QuadraticProgram
from ..tolerances import EXACT
from .affine_map import Aff, Tape
from .assemble import assemble, bound_owners, objective_part
from .constraints import Constraint
from .expressions import Expr, current
from .layout import ColumnMap, is_selection
from .numbers import NumpyOps, numbers
from .parameters import Parameter
from .quadratic import QuadExpr, Term, check_weight
from .replay_terms import DenseGroup, Outputs, SparseTerm
from .sparse_ops import union_sorted
from .trace import TNode, Tracer, Unsupported, pattern

__all__ = ["Replay", "close", "first_difference"]

_LOG = logging.getLogger("qpcontrol")

#: a parametric term goes into the dense group if its block (rows x columns) has at most this many entries
SMALL_BLOCK = 4096
#: ... and the dense group only while the union of its columns is at most this wide
SMALL_COLUMNS = 256
#: the affine map y = A z + c is kept dense up to this many entries
DENSE_MAP = 1 << 16


def _is_parametric(o: Any) -> bool:
    return isinstance(o, Parameter) or (isinstance(o, Expr) and o.is_parametric)


def _csc_pattern(rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The canonical CSC pattern ``(indptr, indices)`` holding the entries ``(rows, cols)``, and where each lands."""
    m, n = shape
    indptr, indices, inv = pattern(cols.astype(np.int64) * max(m, 1) + rows, max(m, 1), n)
    indptr, indices = indptr.astype(np.int32), indices.astype(np.int32)
    indptr.setflags(write=False)  # shared by every replayed program (QuadraticProgram's arrays are read-only)
    indices.setflags(write=False)
    return indptr, indices, inv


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
    return next((k for k in ("q", "l", "u", "lb", "ub", "P", "C", "r") if not close(got[k], getattr(want, k))), None)


def _pattern_grew(base: QuadraticProgram, traced: QuadraticProgram, structured: bool) -> bool:
    """True if the replay's ``P`` or ``C`` has more stored entries than the general compile allows.

    A stage-structured program must keep its pattern exactly; others may gain the entries a parameter can
    reach beyond its current zeros, up to twice the general compile's count.
    """
    if structured:
        return not all(getattr(traced, k).shape == getattr(base, k).shape
                       and np.array_equal(getattr(traced, k).indptr, getattr(base, k).indptr)
                       and np.array_equal(getattr(traced, k).indices, getattr(base, k).indices) for k in ("P", "C"))
    return traced.P.nnz > 2 * base.P.nnz + 64 or traced.C.nnz > 2 * base.C.nnz + 64


class Replay:
    """The parametric QP of one problem (module docstring): build once, then :meth:`program` after updates.

    Use :meth:`build`, which returns ``None`` for problems the replay does not cover.
    """

    @classmethod
    def build(cls, variables: Sequence[Any], objective: QuadExpr, constraints: Sequence[Constraint],
              order: np.ndarray | None, structure: dict[str, Any] | None, cache: dict[int, Any],
              compiled: tuple[QuadraticProgram | NonlinearProgram, ColumnMap] | None = None
              ) -> tuple[Replay | None, QuadraticProgram | NonlinearProgram, ColumnMap]:
        """``(replay or None, program, column map)``: the first compile, and its replay where one applies.

        ``None`` for a problem without parameters, an NLP, or an expression the replay cannot
        trace; the program is then the general path's.  Errors of the general compile propagate.
        ``compiled`` is the general compile ``(program, column map)`` at the current values when it
        was already made (the replay then shares its arrays).
        """
        base, cmap = compiled if compiled is not None else assemble(variables, objective, constraints, order,
                                                                    structure, cache)
        if not isinstance(base, QuadraticProgram):
            return None, base, cmap
        if not (objective.is_parametric or any(_is_parametric(c.expr) or _is_parametric(c.lo) or _is_parametric(c.hi)
                                               for c in constraints)):
            return None, base, cmap
        try:
            replay = cls(base, cmap, objective, constraints, cache)
        except Unsupported as exc:  # what the replay cannot trace, the general compile does after each update
            _LOG.debug("no numeric replay (the general compile after each update): %s", exc)
            return None, base, cmap
        assert replay.prog is not None
        if _pattern_grew(base, replay.prog, structure is not None):
            # the traced pattern is wider than the general compile's (a parametric weight whose first value
            # has zeros its form can fill, e.g. a diagonal value of a full stage-wise weight): a stage-structured
            # program (HPIPM) must keep the general compile's pattern exactly, so the general path serves it
            return None, base, cmap
        return replay, replay.prog, cmap

    def __init__(self, base: QuadraticProgram, cmap: ColumnMap, objective: QuadExpr, constraints: Sequence[Constraint],
                 cache: dict[int, Any]):
        self.cmap, self.base = cmap, base
        n = cmap.n
        self.tape = tape = Tape()
        tr = Tracer(tape)
        out = Outputs()
        # ------------------------------------------------------------ objective
        fixed = QuadExpr([t for t in objective.terms if not t.is_parametric],
                         [e for e in objective.linear if not e.is_parametric], objective.constant)
        P0, self.q0, self.r0, _ = objective_part(fixed, cmap, cache)
        self.q0.setflags(write=False)  # the q of every program where no parameter reaches it (numbers.py)
        small: list[tuple[Term, TNode, Any]] = []
        large: list[tuple[Term, TNode, Any]] = []
        for t in objective.terms:
            if not t.is_parametric:
                continue
            node = tr.expr(t.expr)
            W = t.weight
            if isinstance(W, Parameter):
                tr.tape.parameter(W)  # its version is part of the replay's key
                W = check_weight(W, node.size, t.name, node.shape, t.convexity)
            (small if node.size * node.cols.size <= SMALL_BLOCK else large).append((t, node, W))
        if small and union_sorted(*[nd.cols for _, nd, _ in small]).size > SMALL_COLUMNS:
            large, small = large + small, []
        self.group = DenseGroup(small, cmap, out) if small else None
        self.sparse = [SparseTerm(t, node, W, cmap, out) for t, node, W in large]
        self.pieces: list[DenseGroup | SparseTerm] = ([self.group] if self.group else []) + self.sparse
        lin = [tr.expr(e) for e in objective.linear if e.is_parametric]
        self.q_lin = self.r_lin = None
        if lin:
            pos = np.concatenate([cmap(node.cols)[node.indices] for node in lin])
            into_q = sp.csr_matrix((np.ones(pos.size), (pos, np.arange(pos.size))), shape=(n, pos.size))
            self.q_lin = out.add(Aff.concat([node.data for node in lin]).lin(into_q))
            self.r_lin = out.add(Aff.concat([node.const for node in lin]))
        self.has_P = bool(self.pieces)
        if self.has_P:
            P0 = P0.tocoo()
            pieces_r = [P0.row] + [piece.P_rows for piece in self.pieces]
            pieces_c = [P0.col] + [piece.P_cols for piece in self.pieces]
            indptr, indices, inv = _csc_pattern(np.concatenate(pieces_r), np.concatenate(pieces_c), (n, n))
            k0 = P0.nnz
            self.P_base = np.bincount(inv[:k0], weights=P0.data, minlength=indices.size).astype(np.float64)
            self.P_maps = np.split(inv[k0:], np.cumsum([piece.P_rows.size for piece in self.pieces])[:-1])
            self.P_pattern = (indices, indptr, (n, n))
        # ---------------------------------------------------------- constraints
        self._constraints(constraints, tr, out, cmap)
        self.A, self.c = out.finish(tape.width, DENSE_MAP)
        self.z = tape.vector()
        self.versions: tuple[int, ...] | None = None
        self.prog: QuadraticProgram | None = None
        self._check_against(base)

    def _constraints(self, constraints: Sequence[Constraint], tr: Tracer, out: Outputs, cmap: ColumnMap) -> None:
        rows: list[tuple[int, Any]] = []  # (first row, traced node or the non-parametric expression)
        lu_parts: list[tuple[np.ndarray, Aff, Aff]] = []
        bounds: list[tuple[str, np.ndarray, Aff, Aff, tuple[int, ...]]] = []
        m0, any_data, any_bound = 0, False, False
        for c in constraints:
            e = c.expr
            param_expr = _is_parametric(e)
            size = int(np.prod(e.shape, dtype=np.int64))
            lo, hi = self._bound(tr, c.lo, e.shape, -np.inf), self._bound(tr, c.hi, e.shape, np.inf)
            if not param_expr and c.kind == "ineq" and is_selection(e):
                any_bound |= not (lo.is_const and hi.is_const)
                neg = Aff.const(-e.const)
                bounds.append((str(c.name), cmap(e.cols[e.M.indices]), lo.add(neg), hi.add(neg), e.shape))
                continue
            if param_expr:
                if c.kind == "ineq" and is_selection(current(e)):
                    raise Unsupported("a parametric expression that is a selection (the general path makes it bounds)")
                node = tr.expr(e)
                rows.append((m0, node))
                any_data |= node.data.A is not None
                const = node.const
            else:
                rows.append((m0, e))
                const = Aff.const(e.const)
            if not (lo.is_const and hi.is_const and const.is_const):
                neg = const.scale(-1.0)
                lu_parts.append((np.arange(m0, m0 + size), lo.add(neg), hi.add(neg)))
            m0 += size
        m, n = m0, cmap.n
        self.C_data = None
        if any_data:
            nodes = [(off, nd if isinstance(nd, TNode) else tr.expr(nd)) for off, nd in rows]
            r = np.concatenate([off + nd.rows for off, nd in nodes])
            col = np.concatenate([cmap(nd.cols)[nd.indices] for _, nd in nodes]).astype(np.int64)
            indptr, indices, inv = _csc_pattern(r, col, (m, n))
            if indices.size != r.size:
                raise Unsupported("constraint rows with repeated entries")
            order = np.empty(inv.size, np.int64)
            order[inv] = np.arange(inv.size)
            self.C_data = out.add(Aff.concat([nd.data for _, nd in nodes]).take(order))
            self.C_pattern = (indices, indptr, (m, n))
        self.lu = None
        if lu_parts:
            self.lu_rows = np.concatenate([p[0] for p in lu_parts])
            self.lu = (out.add(Aff.concat([p[1] for p in lu_parts])), out.add(Aff.concat([p[2] for p in lu_parts])))
        self.bounds = None
        if any_bound:
            self.b_pos = np.concatenate([b[1] for b in bounds]).astype(np.int64)
            ends = np.cumsum([0] + [b[1].size for b in bounds]).tolist()
            self.b_entries = [(b[0], slice(a, e), b[4]) for a, e, b in zip(ends[:-1], ends[1:], bounds)]
            # lower sides, then upper sides negated: one slice of y
            both = out.add(Aff.concat([b[2] for b in bounds] + [b[3].scale(-1.0) for b in bounds]))
            e = int(self.b_pos.size)
            self.bounds = (slice(both.start, both.start + e), slice(both.start + e, both.stop), both)

    @staticmethod
    def _bound(tr: Tracer, b: Any, shape: tuple[int, ...], default: float) -> Aff:
        """A side of a constraint as values broadcast to ``shape`` (as ``Constraint.bounds``)."""
        size = int(np.prod(shape, dtype=np.int64))
        if b is None:
            return Aff.const(np.full(size, default))
        if _is_parametric(b):
            bshape, aff = tr.array(b)
            return aff.take(np.broadcast_to(np.arange(int(np.prod(bshape, dtype=np.int64))).reshape(bshape),
                                            shape).ravel())
        v = b.const.reshape(b.shape) if isinstance(b, Expr) else np.asarray(b, dtype=np.float64)
        return Aff.const(np.broadcast_to(v, shape).ravel().astype(np.float64))

    # ---------------------------------------------------------------- replay
    def _y(self, z: np.ndarray | None = None) -> np.ndarray:
        """The affine map's values at the tape vector ``z`` (by default: the parameters' current values)."""
        if z is None:
            z = self.tape.vector(self.z)
            self.tape.run(z)
        return self.A @ z + self.c

    def program(self) -> QuadraticProgram:
        """The program at the parameters' current values (the previous one if none changed).

        Raises
        ------
        NonConvexError
            If a parametric weight is no longer positive semidefinite.
        InputError
            If the numbers are not finite (an overflow in a product of parameters).
        """
        versions = tuple(p.version for p, _ in self.tape.params)
        if self.prog is not None and versions == self.versions:
            return self.prog
        new = [piece.refresh() for piece in self.pieces]  # validated first: a rejected weight changes nothing
        for piece, weights in zip(self.pieces, new):
            piece.apply(weights)
        prog = self._assembled(self._numbers())
        self.prog, self.versions = prog, versions
        return prog

    def program_at(self, z: np.ndarray) -> QuadraticProgram:
        """The program at the tape vector ``z``, for a replay without non-affine steps or parametric weights.

        The numpy reference of a control loop's numbers (:mod:`qpcontrol.qp.lowering`); the replay's
        cache of the current program is left as it is.

        Raises
        ------
        InputError
            If the numbers are not finite (an overflow in a product of parameters), naming the field.
        """
        return self._assembled(self._numbers(np.asarray(z, dtype=np.float64)))

    def size(self) -> int:
        """How many numbers the replay recomputes (``P.data``, ``q``, ``r``, ``C.data``, the sides)."""
        size = self.q0.size + 1 + (self.P_base.size if self.has_P else 0)
        if self.C_data is not None:
            size += self.C_data.stop - self.C_data.start
        if self.lu is not None:
            size += 2 * (self.lu[0].stop - self.lu[0].start)
        if self.bounds is not None:
            size += 2 * self.cmap.n + 2 * self.b_pos.size
        return int(size)

    def _assembled(self, nums: dict[str, Any]) -> QuadraticProgram:
        """The program record with the numbers ``nums`` (checked by :meth:`_numbers`), its arrays read-only."""
        fields: dict[str, Any] = {}
        for k in ("P", "C"):
            if k in nums:
                prev = getattr(self.prog, k) if self.prog is not None else None
                fields[k] = _matrix(prev, nums[k], getattr(self, f"{k}_pattern"))
        fields["q"], fields["r"] = nums["q"], float(nums["r"])
        if self.lu is not None:
            fields["l"], fields["u"] = nums["l"], nums["u"]
        if self.bounds is not None:
            fields.update(self._bounds(nums))
        for k in ("q", "l", "u", "lb", "ub", "P", "C"):
            if k in fields:
                (fields[k].data if k in ("P", "C") else fields[k]).flags.writeable = False
        prog = object.__new__(QuadraticProgram)  # the frozen record with the new fields (all checked)
        prog.__dict__.update(self.base.__dict__)
        prog.__dict__.update(fields)
        return prog

    def _numbers(self, z: np.ndarray | None = None) -> dict[str, Any]:
        """The replayed numbers at the tape vector ``z`` (default: the current values): :func:`~.numbers.numbers` on numpy.

        Raises
        ------
        InputError
            If a number is not finite or a side admits no point (an overflow in a product of parameters),
            naming its field as the general compile does.
        """
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is reported as non-finite data
            y = self._y(z)
            nums = numbers(NumpyOps, self, y)
        if np.isnan(y).any():  # a NaN can come only from an overflow (inf - inf); name the first field it reaches
            fields = ("P", "q", "r", "C", "l", "u", "lb", "ub")
            field = next((k for k in fields if k in nums and np.isnan(nums[k]).any()), "P")
            raise InputError(f"`{field}` has NaN entries")
        if "P" in nums and not np.isfinite(nums["P"]).all():
            raise InputError("`P` has non-finite entries")
        if not (np.isfinite(nums["q"]).all() and np.isfinite(nums["r"])):
            raise InputError("`q` and `r` must be finite")
        if "C" in nums and not np.isfinite(nums["C"]).all():
            raise InputError("`C` has non-finite entries")
        for name, bad in (("l", np.inf), ("lb", np.inf), ("u", -np.inf), ("ub", -np.inf)):
            if name in nums and (hit := np.flatnonzero(nums[name] == bad)).size:
                raise InputError(f"`{name}[{int(hit[0])}]` is {'+' if bad > 0 else '-'}inf: no point satisfies it")
        return nums

    def _bounds(self, nums: dict[str, Any]) -> dict[str, Any]:
        """``lb``, ``ub`` and the bound constraints' maps (:func:`~qpcontrol.qp.assemble.bound_owners`)."""
        e, pos, sides = self.b_pos.size, self.b_pos, nums["sides"]
        lo_x, hi_x = sides[:e], -sides[e:]
        entries = [(name, pos[sl], lo_x[sl], hi_x[sl], shape)
                   for name, sl, shape in self.b_entries]
        maps = dict(self.base.constraints)
        maps.update(bound_owners(self.cmap.n, entries, nums["lb"], nums["ub"]))
        return {"lb": nums["lb"], "ub": nums["ub"], "constraints": maps}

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

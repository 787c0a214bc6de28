r"""From the modelling objects to a standard form: :class:`~qpcontrol.program.QuadraticProgram` or NLP.

Each objective term contributes a block :math:`(P_i, q_i, r_i)` on its own
columns and each constraint its rows (or, for unit selections of variables,
bounds); the blocks are summed and stacked here once.  A problem with CasADi
functions becomes a :class:`~qpcontrol.program.NonlinearProgram` whose ``f``
and ``g`` are CasADi Functions of the flat decision vector.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp

from .._norms import freeze
from ..program import ConstraintMap, NonlinearProgram, QuadraticProgram
from .constraints import Constraint
from .expressions import Expr, current
from .layout import ColumnMap, is_selection
from .nonlinear import NonlinearExpr
from .quadratic import QuadExpr, Term, check_weight, linear_contribution, term_contribution
from .sparse_ops import index_dtype, make_csr
from .variables import Variable

__all__ = ["assemble", "objective_part", "shared_matrices"]


def _cat(xs: list[np.ndarray], dt: Any = np.float64) -> np.ndarray:
    return np.concatenate(xs).astype(dt) if xs else np.empty(0, dt)


@dataclass
class _Rows:
    """The affine constraint rows, the bounds, and where each named constraint landed."""

    C: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    maps: dict[str, ConstraintMap]
    nonlinear: list[tuple[Constraint, np.ndarray, np.ndarray]]


def objective_part(objective: QuadExpr, cmap: ColumnMap, cache: dict[int, Any]
                   ) -> tuple[sp.csc_matrix, np.ndarray, float, list[Term]]:
    """``(P, q, r, nonlinear terms)`` of an objective at the current parameter values.

    Contributions of non-parametric terms are cached in ``cache`` (by term identity).
    """
    n = cmap.n
    Pr, Pc, Pv, qi, qv = [], [], [], [], []
    r = objective.constant
    nl_terms: list[Term] = []
    for t in objective.terms:
        if isinstance(t.expr, NonlinearExpr):
            nl_terms.append(t)
            continue
        contrib = cache.get(id(t)) if not t.is_parametric else None
        if contrib is None:
            cols, Pl, ql, rl = term_contribution(t)
            pos = cmap(cols)
            contrib = (pos[Pl.row], pos[Pl.col], Pl.data, pos, ql, rl)
            if not t.is_parametric:
                cache[id(t)] = contrib
        Pr.append(contrib[0])
        Pc.append(contrib[1])
        Pv.append(contrib[2])
        qi.append(contrib[3])
        qv.append(contrib[4])
        r += contrib[5]
    for e in objective.linear:
        cols, ql, rl = linear_contribution(e)
        qi.append(cmap(cols))
        qv.append(ql)
        r += rl
    # each term adds 2 s M'WM with W symmetric: P is symmetric up to round-off by construction
    it = index_dtype(max(n, sum(v.size for v in Pv)))
    P = sp.csc_matrix((_cat(Pv), (_cat(Pr, it), _cat(Pc, it))), shape=(n, n))
    P.sum_duplicates()
    q = np.bincount(_cat(qi, np.int64), weights=_cat(qv), minlength=n).astype(np.float64)
    return P, q, float(r), nl_terms


def _rows(constraints: Sequence[Constraint], cmap: ColumnMap) -> _Rows:
    n = cmap.n
    C_blocks, lows, ups = [], [], []
    maps: dict[str, ConstraintMap] = {}
    bound_entries: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]] = []
    nl_cons: list[tuple[Constraint, np.ndarray, np.ndarray]] = []
    m = 0
    for c in constraints:
        cname = str(c.name)  # subject_to() names every constraint
        lo, hi = c.bounds()
        if isinstance(c.expr, NonlinearExpr):
            nl_cons.append((c, lo, hi))
            continue
        e = current(c.expr)
        if c.kind == "ineq" and is_selection(e):
            pos = cmap(e.cols[e.M.indices])
            bound_entries.append((cname, pos, lo - e.const, hi - e.const, e.shape))
            continue
        pos = cmap(e.cols).astype(index_dtype(max(n, e.M.nnz)), copy=False)
        C_blocks.append(make_csr(e.M.data, pos[e.M.indices], e.M.indptr, (e.size, n), None))
        lows.append(lo - e.const)
        ups.append(hi - e.const)
        maps[cname] = ConstraintMap("rows", np.arange(m, m + e.size), e.shape)
        m += e.size
    # rows have distinct columns already: stacking and one CSR->CSC pass, no sort of triplets
    C = sp.vstack(C_blocks, format="csr").tocsc() if C_blocks else sp.csc_matrix((0, n))
    C.sort_indices()
    lb, ub, bound_maps = bound_sides(n, bound_entries)
    maps.update(bound_maps)
    return _Rows(C, _cat(lows), _cat(ups), lb, ub, maps, nl_cons)


def bound_sides(n: int, entries: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]]
                ) -> tuple[np.ndarray, np.ndarray, dict[str, ConstraintMap]]:
    """``lb``, ``ub`` and the maps of the bound constraints ``(name, columns, lower, upper, shape)``, in order.

    A column's ``lb`` is the largest lower side reaching it (``-inf`` if none), its ``ub`` the smallest
    upper side; the side belongs to the first constraint attaining it (its multiplier is attributed to
    that one only, :func:`bound_owners`: the one definition of the general compile and of the replay,
    whose sides come from its CasADi function, :mod:`qpcontrol.qp.replay`).
    """
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    for _, pos, lo_x, hi_x, _ in entries:
        np.maximum.at(lb, pos, lo_x)
        np.minimum.at(ub, pos, hi_x)
    return lb, ub, bound_owners(n, entries, lb, ub)


def bound_owners(n: int, entries: Sequence[tuple[str, np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]],
                 lb: np.ndarray, ub: np.ndarray) -> dict[str, ConstraintMap]:
    """The maps of the bound constraints of :func:`bound_sides` given its ``lb``, ``ub``: first attaining owns."""
    maps: dict[str, ConstraintMap] = {}
    owned_l, owned_u = np.zeros(n, bool), np.zeros(n, bool)
    for cname, pos, lo_x, hi_x, shape in entries:
        own_l = (lo_x == lb[pos]) & ~owned_l[pos]
        own_u = (hi_x == ub[pos]) & ~owned_u[pos]
        owned_l[pos[own_l]] = True
        owned_u[pos[own_u]] = True
        maps[cname] = ConstraintMap("bounds", pos, shape, own_l.astype(float), own_u.astype(float))
    return maps


def shared_matrices(prog: QuadraticProgram, base: QuadraticProgram) -> QuadraticProgram:
    """``prog`` holding ``base``'s own ``P`` and ``C`` where they are the same matrices (pattern and bytes).

    A replay made on a program already handed out (a solver session keyed on its matrices) goes on
    from that program's matrices: the replay's later programs then keep them wherever their numbers stay
    the same (:mod:`qpcontrol.qp.replay` renews a matrix only when its bytes change).
    """
    same = {}
    for name in ("P", "C"):
        a, b = getattr(prog, name), getattr(base, name)
        if a is not b and a.shape == b.shape and np.array_equal(a.indptr, b.indptr) and \
                np.array_equal(a.indices, b.indices) and a.data.tobytes() == b.data.tobytes():
            same[name] = b
    if not same:
        return prog
    out = object.__new__(QuadraticProgram)
    out.__dict__.update(prog.__dict__)
    out.__dict__.update(same)
    return out


_PARTS = ("data", "indices", "indptr")


@np.errstate(over="ignore", invalid="ignore")  # an overflow of the parameters' numbers is refused by name
def assemble(
    variables: Sequence[Variable],
    objective: QuadExpr,
    constraints: Sequence[Constraint],
    order: np.ndarray | None,
    structure: dict[str, Any] | None,
    cache: dict[int, Any],
) -> tuple[QuadraticProgram | NonlinearProgram, ColumnMap]:
    """The standard form of a problem, and the map from virtual columns to positions in ``x``.

    Contradictory bounds (``lb > ub`` after two constraints on one entry) are kept: the
    solver layer reports such a program ``infeasible``, naming the entries.

    Raises
    ------
    InputError
        If a number of the program is not finite (an overflow in a product of large data), naming it.
    """
    # an overflow (or inf - inf) in a product of large data is no warning: the program's checks name the field
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        cmap = ColumnMap(variables, order)
        positions = {v.name: cmap(v.cols).reshape(v.shape) for v in variables}
        P, q, r, nl_terms = objective_part(objective, cmap, cache)
        rows = _rows(constraints, cmap)
        if not nl_terms and not rows.nonlinear:
            for a in (q, rows.l, rows.u, rows.lb, rows.ub, *(getattr(M, k) for M in (P, rows.C) for k in _PARTS)):
                freeze(a)  # the DSL's own fresh arrays and their buffers: the record shares them instead of copying
            prog = QuadraticProgram(P=P, q=q, r=r, C=rows.C, l=rows.l, u=rows.u, lb=rows.lb, ub=rows.ub,
                                    variables=positions, constraints=rows.maps, structure=structure,
                                    convexity="trust")  # each term's weight was verified (or trusted) when made
            return prog, cmap
        return _nonlinear(P, q, r, nl_terms, rows, cmap, positions, structure), cmap


def _nonlinear(P: sp.csc_matrix, q: np.ndarray, r: float, nl_terms: list[Term], rows: _Rows, cmap: ColumnMap,
               positions: dict[str, np.ndarray], structure: dict[str, Any] | None) -> NonlinearProgram:
    """The NLP: ``f`` = the quadratic part plus the CasADi terms; ``g`` = the affine rows, then the nonlinear ones."""
    import casadi as ca

    n = cmap.n
    xs = ca.MX.sym("x", n)

    def affine(e: Expr) -> Any:
        e = current(e)
        if e.cols.size == 0:
            return ca.DM(e.const.reshape(-1, 1))
        pos = cmap(e.cols)
        M = sp.csr_matrix((e.M.data, pos[e.M.indices], e.M.indptr), shape=(e.size, n))
        return ca.mtimes(_dm(M), xs) + ca.DM(e.const.reshape(-1, 1))

    f = 0.5 * ca.dot(xs, ca.mtimes(_dm(P), xs)) + ca.dot(ca.DM(q), xs) + r
    for t in nl_terms:
        v = t.expr.casadi([affine(leaf) for leaf in t.expr.leaves])
        W = check_weight(t.weight, v.numel(), t.name, None, t.convexity)
        if isinstance(W, float):
            f = f + t.scale * W * ca.dot(v, v)
        else:
            Wd = ca.DM(W.toarray()) if sp.issparse(W) else ca.DM(np.diag(W) if W.ndim == 1 else W)
            f = f + t.scale * ca.dot(v, ca.mtimes(Wd, v))
    g_parts = [ca.mtimes(_dm(rows.C), xs)] if rows.C.shape[0] else []
    lbg, ubg = [rows.l], [rows.u]
    maps = dict(rows.maps)
    k = rows.C.shape[0]
    for c, lo, hi in rows.nonlinear:
        g_parts.append(c.expr.casadi([affine(leaf) for leaf in c.expr.leaves]))
        lbg.append(lo)
        ubg.append(hi)
        maps[str(c.name)] = ConstraintMap("nonlinear", np.arange(k, k + lo.size), c.expr.shape)
        k += lo.size
    g = ca.vertcat(*g_parts) if g_parts else ca.MX(0, 1)
    return NonlinearProgram(
        f=ca.Function("f", [xs], [f]), g=ca.Function("g", [xs], [g]), lbg=_cat(lbg), ubg=_cat(ubg),
        lb=rows.lb, ub=rows.ub, m_affine=rows.C.shape[0], x0=None, variables=positions, constraints=maps,
        structure=structure,
    )


def _dm(M: sp.spmatrix) -> Any:
    from ..solvers.casadi_conic import dm

    return dm(M)

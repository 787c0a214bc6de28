r"""PIQP kept in the session: set up once per sparsity pattern, then ``update`` with new numbers and solve.

qpsolvers builds a new PIQP solver and its forms (``G`` from stacked, negated rows) on every call; a
control loop re-solving one problem pays that each time (about a third of an MPC step of the chain
benchmark, docs/benchmarks.md).  Here the program goes to PIQP in its own form, two-sided rows
:math:`h_l \le G x \le h_u`, equality rows :math:`A x = b` and bounds, and a re-solve of a program
with the same pattern and the same row split only hands PIQP the new numbers (``SparseSolver.update``,
which keeps the symbolic factorisation).  PIQP's multipliers map to the program convention
(:math:`P x + q + C^\top y + z = 0`, positive at an active upper side) as
:math:`y = z_u - z_l` on inequality rows, :math:`y` on equality rows and :math:`z = z_{bu} - z_{bl}`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult, check_setting_values
from .dense import dense_form

__all__ = ["solve"]


def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("piqp")
    except md.PackageNotFoundError:
        return ""


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a is b or (a.shape == b.shape and np.array_equal(a, b))


class _Session:
    """One PIQP solver for one pattern of ``P``, ``C`` and one split of the rows into equalities and inequalities."""

    def __init__(self, prog: QuadraticProgram, settings: dict[str, Any]):
        import piqp

        self.eq = prog.l == prog.u
        self.A_sel, self.G_sel = np.flatnonzero(self.eq), np.flatnonzero(~self.eq)
        C = sp.csc_matrix(prog.C, copy=True)
        C.sum_duplicates()  # canonical: sorted rows within each column, as every later C of this pattern
        self._maps = [self._map(C, sel) for sel in (self.A_sel, self.G_sel)]
        self.solver = piqp.SparseSolver()
        for k, v in settings.items():
            setattr(self.solver.settings, k, v)
        self.keys = (prog.P.indptr, prog.P.indices, prog.C.indptr, prog.C.indices)
        self.settings = dict(settings)
        self.has_box = bool(np.isfinite(prog.lb).any() or np.isfinite(prog.ub).any())
        A, G = self._rows(C)
        self.solver.setup(prog.P.copy(), prog.q.copy(), A, self._b(prog), G, *self._h(prog), *self._box(prog))

    def matches(self, prog: QuadraticProgram, settings: dict[str, Any]) -> bool:
        keys = (prog.P.indptr, prog.P.indices, prog.C.indptr, prog.C.indices)
        return (settings == self.settings and prog.C.has_canonical_format and self.eq.shape == (prog.m,) and np.array_equal(prog.l == prog.u, self.eq)
                and self.has_box == bool(np.isfinite(prog.lb).any() or np.isfinite(prog.ub).any())
                and all(_same(a, b) for a, b in zip(keys, self.keys)))

    @staticmethod
    def _map(C: sp.csc_matrix, sel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int]] | None:
        """Which stored entries of ``C`` the rows ``sel`` keep, and their CSC pattern (column order is kept)."""
        if not sel.size:
            return None
        new_row = np.full(C.shape[0], -1, dtype=np.int64)
        new_row[sel] = np.arange(sel.size)
        keep = np.flatnonzero(new_row[C.indices] >= 0)
        cols = np.repeat(np.arange(C.shape[1]), np.diff(C.indptr))[keep]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=C.shape[1]))]).astype(np.int32)
        return keep, new_row[C.indices[keep]].astype(np.int32), indptr, (int(sel.size), C.shape[1])

    def _rows(self, C: sp.csc_matrix) -> tuple[Any, Any]:
        """``A`` (equality rows) and ``G`` (the others) of ``C``, whose pattern is the session's."""
        out: list[Any] = []
        for m in self._maps:
            if m is None:
                out.append(None)
                continue
            keep, indices, indptr, shape = m
            M = sp.csc_matrix((C.data[keep], indices, indptr), shape=shape)
            M.has_sorted_indices = True
            out.append(M)
        return out[0], out[1]

    def _b(self, prog: QuadraticProgram) -> np.ndarray | None:
        return prog.l[self.A_sel].copy() if self.A_sel.size else None

    def _h(self, prog: QuadraticProgram) -> tuple[np.ndarray | None, np.ndarray | None]:
        if not self.G_sel.size:
            return None, None
        return prog.l[self.G_sel].copy(), prog.u[self.G_sel].copy()

    def _box(self, prog: QuadraticProgram) -> tuple[np.ndarray | None, np.ndarray | None]:
        return (prog.lb.copy(), prog.ub.copy()) if self.has_box else (None, None)

    def update(self, prog: QuadraticProgram, previous: QuadraticProgram) -> None:
        """Hand PIQP the numbers of ``prog`` that differ from ``previous`` (same pattern and split)."""
        kw: dict[str, Any] = {}
        if not (prog.P is previous.P or np.array_equal(prog.P.data, previous.P.data)):
            kw["P"] = prog.P.copy()
        if not _same(prog.q, previous.q):
            kw["c"] = prog.q.copy()
        if not (prog.C is previous.C or np.array_equal(prog.C.data, previous.C.data)):
            A, G = self._rows(prog.C)
            if A is not None:
                kw["A"] = A
            if G is not None:
                kw["G"] = G
        if self.A_sel.size and not _same(prog.l[self.A_sel], previous.l[self.A_sel]):
            kw["b"] = self._b(prog)
        if self.G_sel.size and not (_same(prog.l, previous.l) and _same(prog.u, previous.u)):
            kw["h_l"], kw["h_u"] = self._h(prog)
        if self.has_box and not (_same(prog.lb, previous.lb) and _same(prog.ub, previous.ub)):
            kw["x_l"], kw["x_u"] = self._box(prog)
        if kw:
            self.solver.update(**kw)


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with PIQP's sparse solver, updating the session's solver in place when the pattern allows it."""
    import piqp

    check_setting_values("piqp", settings)
    kept = session if isinstance(session, dict) else {}
    t0 = time.perf_counter()
    dense = dense_form(prog, kept.get("form"))  # the certificate's dense matrices of a small program
    s = kept.get("piqp")
    previous = kept.get("program")
    try:
        if isinstance(s, _Session) and isinstance(previous, QuadraticProgram) and s.matches(prog, settings):
            s.update(prog, previous)
        else:
            s = _Session(prog, settings)
    except (TypeError, AttributeError) as exc:  # a setting of the wrong type or name
        raise InputError(f"invalid settings {sorted(settings)} for piqp: {exc}") from exc
    except ValueError as exc:  # PIQP refused the data (its own checks)
        t1 = time.perf_counter()
        return RawResult("failed", None, None, None, raw_status=f"ValueError: {exc}", setup_time=t1 - t0,
                         message=str(exc), version=_version(), session={"form": dense})
    t1 = time.perf_counter()
    status = s.solver.solve()
    t2 = time.perf_counter()
    res = s.solver.result
    x = np.array(res.x, dtype=np.float64)
    ok = bool(np.all(np.isfinite(x)))
    y = z = None
    if ok:
        y = np.zeros(prog.m)
        if s.A_sel.size:
            y[s.A_sel] = res.y
        if s.G_sel.size:
            y[s.G_sel] = np.asarray(res.z_u) - np.asarray(res.z_l)
        z = np.asarray(res.z_bu) - np.asarray(res.z_bl) if s.has_box else np.zeros(prog.n)
        z = np.array(z, dtype=np.float64)
    mapped = {piqp.PIQP_SOLVED: "optimal", piqp.PIQP_MAX_ITER_REACHED: "max_iter",
              piqp.PIQP_PRIMAL_INFEASIBLE: "infeasible", piqp.PIQP_DUAL_INFEASIBLE: "unbounded"}
    return RawResult(mapped.get(status, "failed"), x if ok else None, y, z, raw_status=str(status),
                     iterations=int(res.info.iter), setup_time=t1 - t0, solve_time=t2 - t1, version=_version(),
                     session={"piqp": s, "program": prog, "form": dense, "x": x if ok else None}, dense=dense)

r"""ProxQP (proxsuite's sparse solver) called directly, with two-sided rows in its own form.

Through qpsolvers a two-sided row :math:`l \le c^\top x \le u` reaches ProxQP as two opposite
one-sided rows (qpsolvers' :math:`Gx \le h`); on a level of the hierarchical IK (step 36 of the
Panda loop of ``tests/laws/ik/test_hierarchical.py``) proxsuite 0.8 then reported "primal
infeasible" for a QP whose zero point is strictly feasible, while the same QP given as
:math:`l \le Cx \le u` is solved in 12 iterations.  Here the program goes to ProxQP as
:math:`Ax = b` (the rows with :math:`l = u`) and :math:`l \le Cx \le u` (the other rows, then one
identity row per variable with a finite bound).  ProxQP's multipliers follow the program
convention (:math:`Px + q + A^\top y + C^\top z = 0`, positive at an active upper side), so they
map back unchanged: ``y`` of the equality rows, ``z`` of the inequality rows, and the bound rows'
``z`` as the bounds' multipliers.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult, check_setting_values
from .dense import dense_form

__all__ = ["solve", "settings_names"]


@functools.lru_cache(maxsize=1)
def settings_names() -> frozenset[str]:
    """ProxQP's settings (the attributes of ``proxsuite.proxqp.Settings``)."""
    import proxsuite

    return frozenset(a for a in dir(proxsuite.proxqp.Settings()) if not a.startswith("_"))


@functools.lru_cache(maxsize=1)
def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("proxsuite")
    except md.PackageNotFoundError:
        return ""


def _forms(prog: QuadraticProgram) -> tuple[Any, ...]:
    """``(A, b, C, l, u, eq, ineq, boxed)``: the program's rows split for ProxQP, bounds as identity rows."""
    eq = np.flatnonzero(prog.l == prog.u)
    ineq = np.flatnonzero(prog.l != prog.u)
    boxed = np.flatnonzero(np.isfinite(prog.lb) | np.isfinite(prog.ub))
    C = sp.csr_matrix(prog.C)
    A = sp.csc_matrix(C[eq]) if eq.size else None
    b = prog.l[eq].copy() if eq.size else None
    eye = sp.identity(prog.n, format="csr")[boxed]
    G = sp.csc_matrix(sp.vstack([C[ineq], eye], format="csr"))
    lo = np.concatenate([prog.l[ineq], prog.lb[boxed]])
    hi = np.concatenate([prog.u[ineq], prog.ub[boxed]])
    return A, b, G, lo, hi, eq, ineq, boxed


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with ProxQP's sparse solver (a new solver per call; cold)."""
    import proxsuite

    unknown = sorted(set(settings) - settings_names())
    if unknown:
        raise InputError(f"unknown proxqp setting(s) {unknown}; valid settings: {sorted(settings_names())}")
    check_setting_values("proxqp", settings)
    kept = session if isinstance(session, dict) else {}
    t0 = time.perf_counter()
    dense = dense_form(prog, kept.get("form"))  # the certificate's dense matrices of a small program
    A, b, G, lo, hi, eq, ineq, boxed = _forms(prog)
    qp = proxsuite.proxqp.sparse.QP(prog.n, eq.size, G.shape[0])
    try:
        for k, v in settings.items():
            setattr(qp.settings, k, v)
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"invalid proxqp settings {settings}: {exc}") from exc
    qp.settings.verbose = bool(settings.get("verbose", False))
    qp.init(sp.csc_matrix(prog.P, copy=True), prog.q.copy(), A, b, G if G.shape[0] else None,  # writable copies
            lo if G.shape[0] else None, hi if G.shape[0] else None)
    t1 = time.perf_counter()
    qp.solve()
    t2 = time.perf_counter()
    res = qp.results
    out = proxsuite.proxqp.QPSolverOutput
    mapped = {out.PROXQP_SOLVED: "optimal", out.PROXQP_MAX_ITER_REACHED: "max_iter",
              out.PROXQP_PRIMAL_INFEASIBLE: "infeasible", out.PROXQP_DUAL_INFEASIBLE: "unbounded",
              out.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "inaccurate"}
    status = mapped.get(res.info.status, "failed")
    x = np.array(res.x, dtype=np.float64)
    ok = x.shape == (prog.n,) and bool(np.isfinite(x).all())
    y = z = None
    if ok:
        zz = np.asarray(res.z, dtype=np.float64)
        y = np.zeros(prog.m)
        y[eq] = np.asarray(res.y, dtype=np.float64)
        y[ineq] = zz[:ineq.size]
        z = np.zeros(prog.n)
        z[boxed] = zz[ineq.size:]
    return RawResult(status, x if ok else None, y, z, raw_status=str(res.info.status), iterations=int(res.info.iter),
                     setup_time=t1 - t0, solve_time=t2 - t1, version=_version(), session={"form": dense}, dense=dense)

"""OSQP called directly: ``l <= A x <= u``, upper-triangular P, in-place updates and warm starts."""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult
from .silence import captured_output

_STATUS = {
    "solved": "optimal",
    "solved inaccurate": "inaccurate",
    "primal infeasible": "infeasible",
    "primal infeasible inaccurate": "infeasible",
    "dual infeasible": "unbounded",
    "dual infeasible inaccurate": "unbounded",
    "maximum iterations reached": "max_iter",
    "run time limit reached": "max_iter",
    "problem non convex": "solver_error",
}


@functools.lru_cache(maxsize=1)
def _settings_names() -> frozenset[str]:
    """The settings OSQP knows (the attributes of its settings record)."""
    from osqp import ext_builtin

    return frozenset(a for a in dir(ext_builtin.OSQPSettings()) if not a.startswith("_"))


def osqp_form(prog: QuadraticProgram) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
    """``(P_upper, q, A, l, u)`` for ``l <= A x <= u``: the rows of ``C``, then one row per bounded column.

    ``P_upper`` is the upper triangle of the symmetric ``P`` (OSQP reads only that triangle).
    """
    cols = prog.bounded_columns()
    E = sp.csc_matrix((np.ones(cols.size), (np.arange(cols.size), cols)), shape=(cols.size, prog.n))
    A = sp.vstack([prog.C, E], format="csc")
    A.sort_indices()
    Pu = sp.triu(prog.P, format="csc")
    Pu.sort_indices()
    return Pu, prog.q, A, np.concatenate([prog.l, prog.lb[cols]]), np.concatenate([prog.u, prog.ub[cols]])


def _pattern(M: sp.csc_matrix) -> tuple[bytes, bytes, tuple[int, int]]:
    return M.indptr.tobytes(), M.indices.tobytes(), M.shape


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with OSQP; reuse ``session`` (same sparsity) with ``update`` and a warm start."""
    import osqp

    t0 = time.perf_counter()
    Pu, q, A, l, u = osqp_form(prog)
    key = (_pattern(Pu), _pattern(A), tuple(sorted(settings.items())))
    if session is not None and session["key"] == key:
        m = session["solver"]
        # only the vectors changed (a new x0, target or bound): OSQP keeps its KKT factorisation
        same_P = np.array_equal(session["Px"], Pu.data)
        same_A = np.array_equal(session["Ax"], A.data)
        m.update(q=q, l=l, u=u, **({} if same_P else {"Px": Pu.data}), **({} if same_A else {"Ax": A.data}))
        if session.get("x") is not None:
            m.warm_start(x=session["x"], y=session["y"])
    else:
        unknown = sorted(set(settings) - _settings_names())
        if unknown:
            raise InputError(f"unknown OSQP setting(s) {unknown}; valid settings: {sorted(_settings_names())}")
        m = osqp.OSQP()
        with captured_output() as said:
            try:
                m.setup(Pu, q, A, l, u, **settings)
                err = None
            except Exception as exc:  # OSQPException carries only a code; the reason is what it printed
                err = exc
        if err is not None:
            why = " ".join(said[0].split()) if said and said[0].strip() else str(err)
            raise InputError(f"invalid OSQP settings {settings}: {why}") from err
    t1 = time.perf_counter()
    with captured_output():  # OSQP prints from C on some solves ("Polishing not needed ...")
        res = m.solve(raise_error=False)  # failures become statuses, never exceptions
    t2 = time.perf_counter()
    status_text = str(res.info.status)
    status = _STATUS.get(status_text, "solver_error")
    x = None if res.x is None or np.any(np.isnan(res.x)) else np.array(res.x, dtype=np.float64)
    y = None if res.y is None or np.any(np.isnan(res.y)) else np.array(res.y, dtype=np.float64)
    yr = zb = None
    if y is not None:
        yr = y[: prog.m]
        zb = np.zeros(prog.n)
        zb[prog.bounded_columns()] = y[prog.m :]
    extras = {}
    if status == "infeasible":
        extras["certificate"] = np.array(res.prim_inf_cert)
    elif status == "unbounded":
        extras["certificate"] = np.array(res.dual_inf_cert)
    return RawResult(
        status=status, x=x, y=yr, z=zb, raw_status=status_text, iterations=int(res.info.iter),
        setup_time=t1 - t0, solve_time=t2 - t1,
        session={"key": key, "solver": m, "x": x, "y": y, "Px": Pu.data.copy(), "Ax": A.data.copy()},
        extras=extras, version=osqp.__version__,
    )

"""OSQP called directly: ``l <= A x <= u``, upper-triangular P, in-place updates and warm starts."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..qp.program import CompiledQP
from .base import RawResult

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


def _pattern(M: sp.csc_matrix) -> tuple[bytes, bytes, tuple[int, int]]:
    return M.indptr.tobytes(), M.indices.tobytes(), M.shape


def solve(prog: CompiledQP, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with OSQP; reuse ``session`` (same sparsity) with ``update`` and a warm start."""
    import osqp

    t0 = time.perf_counter()
    P, q, A, l, u = prog.osqp_form()
    Pu = sp.triu(P, format="csc")  # OSQP reads the upper triangle only; P is symmetric here by construction
    Pu.sort_indices()
    A = A.tocsc()
    A.sort_indices()
    key = (_pattern(Pu), _pattern(A), tuple(sorted(settings.items())))
    if session is not None and session["key"] == key:
        m = session["solver"]
        m.update(q=q, l=l, u=u, Px=Pu.data, Ax=A.data)
        if session.get("x") is not None:
            m.warm_start(x=session["x"], y=session["y"])
    else:
        m = osqp.OSQP()
        try:
            m.setup(Pu, q, A, l, u, **settings)
        except (ValueError, TypeError) as exc:
            raise InputError(f"invalid OSQP settings {sorted(settings)}: {exc}") from exc
    t1 = time.perf_counter()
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
        session={"key": key, "solver": m, "x": x, "y": y}, extras=extras, version=osqp.__version__,
    )

"""Every solver installed for qpsolvers, through ``qpsolvers.solve_problem``."""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..qp.program import CompiledQP
from .base import RawResult

#: backends that take dense matrices only (we densify ourselves, so no conversion warning leaks).
DENSE_ONLY = {"quadprog", "daqp", "qpoases", "cvxopt"}


def _version(name: str) -> str:
    import importlib.metadata as md

    dist = {"proxqp": "proxsuite", "highs": "highspy"}.get(name, name)
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return ""


def solve(name: str, prog: CompiledQP, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with qpsolvers' backend ``name``; warm-start from the previous primal point."""
    import qpsolvers

    form = prog.qpsolvers_form()
    if name in DENSE_ONLY:
        form = {k: (v.toarray() if sp.issparse(v) else v) for k, v in form.items()}
    t0 = time.perf_counter()
    problem = qpsolvers.Problem(**form)
    initvals = session.get("x") if isinstance(session, dict) else None
    if initvals is not None and initvals.shape != (prog.n,):
        initvals = None
    t1 = time.perf_counter()
    message = ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver=name, initvals=initvals, **settings)
    except TypeError as exc:
        raise InputError(f"invalid settings for {name}: {exc}") from exc
    except Exception as exc:  # the backend refused or crashed: report it as such
        t2 = time.perf_counter()
        return RawResult("failed", None, None, None, raw_status=f"{type(exc).__name__}: {exc}",
                         setup_time=t1 - t0, solve_time=t2 - t1, message=str(exc), version=_version(name))
    t2 = time.perf_counter()
    x = sol.x if sol.x is not None and np.all(np.isfinite(sol.x)) else None
    y = z = None
    if x is not None:
        split = prog.row_split()
        y = np.zeros(prog.m)
        ok = True
        if split["eq"].size:
            ok &= sol.y is not None
            if sol.y is not None:
                y[split["eq"]] = sol.y
        nu = split["upper"].size
        if nu + split["lower"].size:
            ok &= sol.z is not None
            if sol.z is not None:
                y[split["upper"]] += sol.z[:nu]
                y[split["lower"]] -= sol.z[nu:]
        z = np.zeros(prog.n)
        if "lb" in form:
            ok &= sol.z_box is not None
            if sol.z_box is not None:
                z = np.asarray(sol.z_box, dtype=np.float64).copy()
        if not ok:
            y = z = None
            message = f"{name} returned no multipliers"
    status = "optimal" if sol.found else "failed"
    raw = _raw_status(sol)
    return RawResult(status, None if x is None else np.asarray(x, dtype=np.float64), y, z, raw_status=raw,
                     iterations=_iterations(sol), setup_time=t1 - t0, solve_time=t2 - t1,
                     session={"x": x}, message=message, version=_version(name))


def _raw_status(sol: Any) -> Any:
    ex = sol.extras or {}
    info = ex.get("info") if isinstance(ex, dict) else None
    for attr in ("status", "status_val"):
        if info is not None and hasattr(info, attr):
            return str(getattr(info, attr))
    if isinstance(ex, dict) and "status" in ex:
        return str(ex["status"])
    return "found" if sol.found else "not found"


def _iterations(sol: Any) -> int | None:
    ex = sol.extras or {}
    info = ex.get("info") if isinstance(ex, dict) else None
    for src in (info, ex):
        for attr in ("iter", "iterations", "iter_count", "iters"):
            v = getattr(src, attr, None) if not isinstance(src, dict) else src.get(attr)
            if isinstance(v, (int, np.integer)):
                return int(v)
    return None

r"""Clarabel called directly, on the cone form of :mod:`qpcontrol.solvers.cone_form`.

Through qpsolvers, a program without constraints never reaches Clarabel: qpsolvers' unconstrained
path refuses positive definite IK problems as unbounded and ignores the settings (FIELD-NOTES).  Here
every program goes to Clarabel itself, ``P`` as its upper triangle (Clarabel's convention), and every
setting name is checked against ``clarabel.DefaultSettings``.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult
from .cone_form import cone_form
from .dense import dense_form

__all__ = ["solve", "settings_names"]

#: Clarabel's statuses in our vocabulary (the "almost" ones are not optimal: our certificate decides nothing)
_STATUS = {"Solved": "optimal", "PrimalInfeasible": "infeasible", "DualInfeasible": "unbounded",
           "MaxIterations": "max_iter", "MaxTime": "time_limit", "AlmostSolved": "inaccurate",
           "AlmostPrimalInfeasible": "inaccurate", "AlmostDualInfeasible": "inaccurate"}


@functools.lru_cache(maxsize=1)
def settings_names() -> frozenset[str]:
    """Clarabel's settings (the attributes of ``clarabel.DefaultSettings``)."""
    import clarabel

    return frozenset(a for a in dir(clarabel.DefaultSettings()) if not a.startswith("_") and a != "default")


@functools.lru_cache(maxsize=1)
def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("clarabel")
    except md.PackageNotFoundError:
        return ""


def _settings(settings: dict[str, Any]) -> Any:
    import clarabel

    unknown = sorted(set(settings) - settings_names())
    if unknown:
        raise InputError(f"unknown clarabel setting(s) {unknown}; valid settings: {sorted(settings_names())}")
    out = clarabel.DefaultSettings()
    out.verbose = False
    for k, v in settings.items():
        # Clarabel checks types only: a negative or NaN tolerance (every float setting is >= 0) passes unseen
        if isinstance(v, float) and not v >= 0.0:
            raise InputError(f"clarabel setting {k!r} must be a non-negative number; got {v!r}")
        try:
            setattr(out, k, v)
        except (TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"invalid clarabel setting {k}={v!r}: {exc}") from exc
    return out


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with Clarabel (a new solver per call: Clarabel has no warm start)."""
    import clarabel

    opts = _settings(settings)
    kept = session if isinstance(session, dict) else {}
    t0 = time.perf_counter()
    dense = dense_form(prog, kept.get("form"))  # the certificate's dense matrices of a small program
    form = cone_form(prog)
    cones = ([clarabel.ZeroConeT(form.m_zero)] if form.m_zero else []) + (
        [clarabel.NonnegativeConeT(form.m_nonneg)] if form.m_nonneg else [])
    P = sp.csc_matrix(sp.triu(prog.P, format="csc"))
    solver = clarabel.DefaultSolver(P, prog.q.copy(), form.A, form.b, cones, opts)
    t1 = time.perf_counter()
    res = solver.solve()
    t2 = time.perf_counter()
    raw = str(res.status)
    x = np.array(res.x, dtype=np.float64)
    ok = x.shape == (prog.n,) and bool(np.isfinite(x).all())
    y = z = None
    if ok:
        y, z = form.multipliers(prog, np.array(res.z, dtype=np.float64))
    return RawResult(_STATUS.get(raw, "failed"), x if ok else None, y, z, raw_status=raw,
                     iterations=int(res.iterations), setup_time=t1 - t0, solve_time=t2 - t1, version=_version(),
                     session={"form": dense}, dense=dense)

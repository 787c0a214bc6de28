"""DAQP called directly: dense dual active-set, the fastest backend for small dense QPs (one IK step).

Through qpsolvers DAQP's exit flag is dropped, so an iteration limit could
not be told from a failure; called directly, the flag maps onto our statuses.
Bounds are DAQP's "simple bounds" (the first ``n`` constraints, no matrix
row); rows with ``l = u`` are marked as equalities.
"""

from __future__ import annotations

import functools
import inspect
import time
from typing import Any

import numpy as np

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult
from .dense import dense_form

#: DAQP's exit flags and our statuses (the control loop reads the same table)
EXIT = {1: "optimal", 2: "optimal", -1: "infeasible", -3: "unbounded", -4: "max_iter", -7: "max_iter"}


@functools.lru_cache(maxsize=1)
def _settings_names() -> frozenset[str]:
    import daqp

    params = inspect.signature(daqp.solve).parameters
    return frozenset(params) - {"H", "f", "A", "bupper", "blower", "sense", "primal_start", "dual_start"}


def daqp_form(prog: QuadraticProgram) -> tuple[np.ndarray, ...]:
    """``(H, f, A, bupper, blower, sense)``: the ``n`` bounds first, then the rows of ``C``."""
    H = prog.P.toarray()
    A = prog.C.toarray()
    bupper = np.concatenate([prog.ub, prog.u])  # infinite sides as they are: DAQP reads |b| >= 1e30 as none
    blower = np.concatenate([prog.lb, prog.l])
    sense = np.zeros(prog.n + prog.m, dtype=np.int32)
    sense[prog.n + np.flatnonzero(prog.l == prog.u)] = 5  # equality rows
    return H, np.array(prog.q), A, bupper, blower, sense


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with DAQP (cold: see the comment at the call).

    The dense ``H`` and ``A`` are kept in the session and refilled in place while the
    sparsity pattern is unchanged (:mod:`qpcontrol.solvers.dense`).
    """
    daqp = _daqp()
    if settings and not settings.keys() <= _settings_names():
        unknown = sorted(settings.keys() - _settings_names())
        raise InputError(f"unknown DAQP setting(s) {unknown}; valid settings: {sorted(_settings_names())}")
    t0 = time.perf_counter()
    n, m = prog.q.size, prog.l.size
    sess = session if isinstance(session, dict) else {}
    form = dense_form(prog, sess.get("form"))
    if form is None:
        H, f, A, bupper, blower, sense = daqp_form(prog)
    else:
        H, A = form.H, form.A
        # DAQP takes writable buffers (the program is read-only): the form's own, refilled
        f, bupper, blower = form.buffers
        np.copyto(f, prog.q)
        np.concatenate((prog.ub, prog.u), out=bupper)
        np.concatenate((prog.lb, prog.l), out=blower)  # infinite sides as they are: DAQP reads |b| >= 1e30 as none
        sense = np.zeros(n + m, dtype=np.int32)
        if m:
            sense[n:][prog.l == prog.u] = 5  # equality rows
    # no primal warm start: DAQP's own start is faster on the small problems it serves (measured on the
    # Panda IK loop, 100 steps with active bounds: 3.8 us cold against 5.2 us from the previous point)
    t1 = time.perf_counter()
    try:
        x, _, exitflag, info = daqp.solve(H, f, A, bupper, blower, sense, **settings)
    except (TypeError, ValueError) as exc:
        raise InputError(f"invalid DAQP settings {settings}: {exc}") from exc
    t2 = time.perf_counter()
    status = EXIT.get(int(exitflag), "failed")
    ok = status == "optimal" and x is not None and bool(np.isfinite(x).all())
    lam = info.get("lam")  # a new array per call
    lam = np.full(n + m, np.nan) if lam is None else np.asarray(lam, dtype=np.float64)
    xo = np.array(x, dtype=np.float64) if ok else None
    return RawResult(
        status, xo, lam[n:] if ok else None, lam[:n] if ok else None,
        raw_status=int(exitflag), iterations=int(info.get("iterations", 0)), setup_time=t1 - t0,
        solve_time=t2 - t1, session={"form": form}, version=_version(),
        dense=form,
    )


@functools.lru_cache(maxsize=1)
def _daqp() -> Any:
    import daqp

    return daqp


@functools.lru_cache(maxsize=None)
def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("daqp")
    except md.PackageNotFoundError:
        return ""

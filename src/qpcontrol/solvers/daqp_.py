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
from .base import RawResult, check_setting_values
from .dense import DenseForm, dense_form

#: DAQP's exit flags and our statuses (the control loop reads the same table)
EXIT = {1: "optimal", 2: "optimal", -1: "infeasible", -3: "unbounded", -4: "max_iter", -7: "max_iter"}


@functools.lru_cache(maxsize=1)
def _setting_defaults() -> dict[str, Any]:
    """DAQP's settings (the keyword arguments of ``daqp.solve`` beyond the problem's data) and their defaults."""
    params = inspect.signature(_daqp().solve).parameters
    skip = {"H", "f", "A", "bupper", "blower", "sense", "primal_start", "dual_start"}
    return {k: p.default for k, p in params.items() if k not in skip}


def check_setting_types(settings: dict[str, Any]) -> None:
    """Each DAQP setting of the type of its default: a flag a bool, a count an integer, a tolerance a real number.

    DAQP's Cython signature converts silently: ``iter_limit=1.5`` ran with 1, ``iter_limit=True`` with 1.

    Raises
    ------
    InputError
        Naming the setting, the type expected and the value received.
    """
    for name, value in settings.items():
        default = _setting_defaults().get(name)
        is_bool = isinstance(value, (bool, np.bool_))
        if isinstance(default, bool):
            ok, want = is_bool, "a bool"
        elif isinstance(default, int):
            ok, want = isinstance(value, (int, np.integer)) and not is_bool, "an integer"
        elif isinstance(default, float):
            ok, want = isinstance(value, (int, float, np.integer, np.floating)) and not is_bool, "a real number"
        else:
            continue
        if not ok:
            raise InputError(f"DAQP setting {name!r} must be {want}; got {type(value).__name__} {value!r}")


def daqp_form(prog: QuadraticProgram, form: DenseForm | None = None) -> tuple[np.ndarray, ...]:
    """``(H, f, A, bupper, blower, sense)``: the ``n`` bounds first, then the rows of ``C``.

    ``H`` and ``A`` are the dense form's (:mod:`qpcontrol.solvers.dense`, refilled for ``prog``; a new one
    if none is given); the vectors are new writable arrays (DAQP takes writable buffers, the program is
    read-only).  Infinite sides stay as they are: DAQP reads ``|b| >= 1e30`` as none.
    """
    form = DenseForm(prog) if form is None else form
    n, m = prog.q.size, prog.l.size
    sense = np.zeros(n + m, dtype=np.int32)
    sense[n + np.flatnonzero(prog.l == prog.u)] = 5  # equality rows
    return (form.H, np.array(prog.q), form.A, np.concatenate((prog.ub, prog.u)), np.concatenate((prog.lb, prog.l)),
            sense)


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with DAQP (cold: see the comment at the call).

    The dense ``H`` and ``A`` of a small program are kept in the session and refilled in place while the
    sparsity pattern is unchanged (:mod:`qpcontrol.solvers.dense`).
    """
    daqp = _daqp()
    known = _setting_defaults().keys()
    if settings and not settings.keys() <= known:
        raise InputError(f"unknown DAQP setting(s) {sorted(settings.keys() - known)}; valid settings: {sorted(known)}")
    check_setting_types(settings)
    check_setting_values("daqp", settings, signed=frozenset({"eps_prox", "eta_prox"}))  # < 0: automatic
    t0 = time.perf_counter()
    n, m = prog.q.size, prog.l.size
    sess = session if isinstance(session, dict) else {}
    form = dense_form(prog, sess.get("form"))
    H, f, A, bupper, blower, sense = daqp_form(prog, form)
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

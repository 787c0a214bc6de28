r"""SCS called directly, on the cone form of :mod:`qpcontrol.solvers.cone_form`.

As for Clarabel (:mod:`qpcontrol.solvers.clarabel_`): through qpsolvers a program without
constraints goes to qpsolvers' unconstrained path, which refuses positive definite IK problems and
drops the settings.  SCS needs at least one cone row, so a program without rows or bounds gets the
row :math:`0^\top x \le 1` (slack 1, multiplier 0 at every point): it changes nothing.  Unknown
settings are refused by SCS itself (a ``TypeError``), reported as :class:`~qpcontrol.exceptions.InputError`.
Warm start: the previous ``x, y, s`` of the session, when the cone form has the same shape.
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

__all__ = ["solve"]

#: SCS's ``status_val`` in our vocabulary (2 "solved inaccurate" and the inaccurate certificates are not optimal)
_STATUS = {1: "optimal", 2: "inaccurate", -1: "unbounded", -2: "infeasible", -6: "inaccurate", -7: "inaccurate"}


@functools.lru_cache(maxsize=1)
def _version() -> str:
    import importlib.metadata as md

    try:
        return md.version("scs")
    except md.PackageNotFoundError:
        return ""


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with SCS, warm-started from the session's previous iterate where the shapes agree."""
    import scs

    kept = session if isinstance(session, dict) else {}
    t0 = time.perf_counter()
    dense = dense_form(prog, kept.get("form"))  # the certificate's dense matrices of a small program
    form = cone_form(prog)
    A, b, m_nonneg = form.A, form.b, form.m_nonneg
    if A.shape[0] == 0:  # SCS needs a row: 0'x <= 1
        A, b, m_nonneg = sp.csc_matrix((1, prog.n)), np.ones(1), 1
    data = {"P": sp.csc_matrix(sp.triu(prog.P, format="csc")), "A": A, "b": b, "c": prog.q.copy()}
    cone = {"z": form.m_zero, "l": m_nonneg}
    opts = {"verbose": False, **settings}
    try:
        solver = scs.SCS(data, cone, **opts)
    except (TypeError, ValueError) as exc:  # SCS names the keyword it does not know, or the value it refuses
        raise InputError(f"invalid scs setting: {exc}") from exc
    t1 = time.perf_counter()
    start = kept.get("scs_start")
    if isinstance(start, tuple) and start[0].shape == (prog.n,) and start[1].shape == b.shape:
        res = solver.solve(warm_start=True, x=start[0], y=start[1], s=start[2])
    else:
        res = solver.solve()
    t2 = time.perf_counter()
    info = res["info"]
    status_val = int(info["status_val"])
    iters = int(info["iter"])
    status = _STATUS.get(status_val, "failed")
    if status_val == 2 and iters >= int(opts.get("max_iters", 100000)):
        status = "max_iter"
    elif status_val == 2 and "time_limit" in str(info["status"]):  # "solved (inaccurate - reached time_limit_secs)"
        status = "time_limit"
    x = np.array(res["x"], dtype=np.float64)
    ok = x.shape == (prog.n,) and bool(np.isfinite(x).all())
    y = z = None
    new_session: dict[str, Any] = {"form": dense}
    if ok:
        yc = np.array(res["y"], dtype=np.float64)
        y, z = form.multipliers(prog, yc[: form.A.shape[0]])
        new_session["scs_start"] = (x.copy(), yc.copy(), np.array(res["s"], dtype=np.float64))
    return RawResult(status, x if ok else None, y, z, raw_status=str(info["status"]), iterations=iters,
                     setup_time=t1 - t0, solve_time=t2 - t1, version=_version(), session=new_session, dense=dense)

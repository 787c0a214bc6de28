r"""CasADi's ``nlpsol`` plugins (IPOPT, sqpmethod) for a :class:`~qpcontrol.program.NonlinearProgram`.

The first-order optimality of the returned point is measured by us with
CasADi's automatic differentiation: the stationarity
:math:`\nabla f(x) + \nabla g(x)^\top \lambda_g + \lambda_x` of the
Lagrangian and the constraint values.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..exceptions import InputError
from ..program import NonlinearProgram, QuadraticProgram
from .base import RawResult
from .casadi_conic import call, casadi_version, dm, failure, map_status


def nlp_form(prog: QuadraticProgram | NonlinearProgram) -> NonlinearProgram:
    """A QP as an NLP (``f = 1/2 x'Px + q'x + r``, ``g = C x``); an NLP unchanged."""
    if isinstance(prog, NonlinearProgram):
        return prog
    import casadi as ca

    xs = ca.MX.sym("x", prog.n)
    f = 0.5 * ca.dot(xs, ca.mtimes(dm(prog.P), xs)) + ca.dot(ca.DM(prog.q), xs) + prog.r
    g = ca.mtimes(dm(prog.C), xs) if prog.m else ca.MX(0, 1)
    return NonlinearProgram(f=ca.Function("f", [xs], [f]), g=ca.Function("g", [xs], [g]), lbg=prog.l, ubg=prog.u,
                            lb=prog.lb, ub=prog.ub, m_affine=prog.m, variables=prog.variables,
                            constraints=prog.constraints, structure=prog.structure)


def _start(prog: NonlinearProgram, session: Any) -> np.ndarray:
    x0 = session.get("x") if isinstance(session, dict) else None
    if x0 is None or np.shape(x0) != (prog.n,):
        x0 = prog.x0
    if x0 is None or np.shape(x0) != (prog.n,):
        x0 = np.clip(np.zeros(prog.n), prog.lb, prog.ub)
    return np.where(np.isfinite(x0), x0, 0.0)


def solve(plugin: str, program: QuadraticProgram | NonlinearProgram, settings: dict[str, Any],
          session: Any) -> RawResult:
    """Solve with ``casadi.nlpsol(plugin)``; starts from the session's point, ``prog.x0`` or 0 clipped to the bounds."""
    import casadi as ca

    t0 = time.perf_counter()
    prog = nlp_form(program)
    xs = ca.MX.sym("x", prog.n)
    f, g = prog.f(xs), prog.g(xs)
    try:
        solver = ca.nlpsol("nlp", plugin, {"x": xs, "f": f, "g": g}, dict(settings))
    except RuntimeError as exc:
        raise InputError(f"casadi:{plugin} refused the settings or the problem: {exc}") from exc
    t1 = time.perf_counter()
    args = dict(x0=_start(prog, session), lbx=prog.lb, ubx=prog.ub, lbg=prog.lbg, ubg=prog.ubg)
    if isinstance(session, dict) and session.get("lam_g") is not None and session["lam_g"].shape == (g.numel(),):
        # a warm start carries the multipliers too: sqpmethod started at a primal optimum with zero
        # multipliers takes no step and gives up ("Search_Direction_Becomes_Too_Small")
        args.update(lam_g0=session["lam_g"], lam_x0=session["lam_x"])
    res, t2 = call(solver, args)
    if isinstance(res, str):
        return failure(res, t0, t1, t2)
    stats = solver.stats()
    x = np.asarray(res["x"], dtype=np.float64).ravel()
    lam_g = np.asarray(res["lam_g"], dtype=np.float64).ravel()
    z = np.asarray(res["lam_x"], dtype=np.float64).ravel()
    lam = ca.MX.sym("lam", g.numel())
    kkt = ca.Function("kkt", [xs, lam], [ca.gradient(f, xs), ca.gradient(ca.dot(lam, g), xs), g, f])
    grad_f, grad_g, gval, fval = (np.asarray(v, dtype=np.float64).ravel() for v in kkt(x, lam_g))
    stationarity = grad_f + grad_g + z
    extras = {
        "lam_g": lam_g,
        "nlp_stationarity": stationarity,
        "nlp_gradient_scale": float(max(np.max(np.abs(grad_f), initial=0.0), np.max(np.abs(grad_g), initial=0.0),
                                        np.max(np.abs(z), initial=0.0))),
        "nlp_g": gval,
        "nlp_objective": float(fval[0]),
    }
    ok = bool(np.all(np.isfinite(x)))
    return RawResult(
        map_status(stats), x if ok else None, lam_g[: prog.m_affine] if ok else None, z if ok else None,
        raw_status=stats.get("return_status"), iterations=stats.get("iter_count"),
        setup_time=t1 - t0, solve_time=t2 - t1, session={"x": x if ok else None, "lam_g": lam_g if ok else None, "lam_x": z if ok else None},
        extras=extras,
        version=casadi_version(),
    )

"""The solver layer: one registry (data), one ``run_solver`` over every backend.

``available_solvers()`` lists what is installed and what each backend can
do; ``QP.solve(name, **options)`` runs one.  Tight default settings live in
the registry below and nowhere else; the caller's options override them.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
from typing import Any

import numpy as np

from ..exceptions import SolverCapabilityError, SolverNotAvailable
from ..qp.solution import Solution, Status, accepted, residuals
from ..tolerances import HIGH, MID, SOLVER_EPS
from .base import CAPABILITIES, RawResult, SolverInfo

__all__ = ["available_solvers", "get_solver", "run_solver", "SolverInfo", "CAPABILITIES", "solver_tolerance"]

_EPS = SOLVER_EPS
_QP = frozenset({"equality", "inequality", "warm_start", "infeasibility_detection", "semidefinite"})

# name -> (family, module to import, capabilities, tolerance tier, default settings)
_REGISTRY: dict[str, tuple[str, str, frozenset[str], Any, dict[str, Any]]] = {
    "osqp": ("osqp", "osqp", _QP, MID,
             {"verbose": False, "eps_abs": _EPS, "eps_rel": _EPS, "polishing": True, "max_iter": 200000}),
    "clarabel": ("qpsolvers", "clarabel", _QP, HIGH,
                 {"tol_gap_abs": _EPS, "tol_gap_rel": _EPS, "tol_feas": _EPS, "verbose": False}),
    "daqp": ("qpsolvers", "daqp", _QP, HIGH, {}),
    "highs": ("qpsolvers", "highspy", _QP, MID,
              {"primal_feasibility_tolerance": _EPS, "dual_feasibility_tolerance": _EPS, "output_flag": False, "log_to_console": False}),
    "piqp": ("qpsolvers", "piqp", _QP, HIGH,
             {"eps_abs": _EPS, "eps_rel": 1e-12, "eps_duality_gap_abs": _EPS, "eps_duality_gap_rel": 1e-12}),
    "proxqp": ("qpsolvers", "proxsuite", _QP, HIGH,
               {"eps_abs": _EPS, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": _EPS,
                "eps_duality_gap_rel": 0.0}),
    "quadprog": ("qpsolvers", "quadprog", _QP - {"infeasibility_detection", "semidefinite"}, HIGH, {}),
    # SCS asked for 1e-9 stalls at its iteration limit on some LQ layouts (seen here, with an
    # answer already good to 2e-9); 1e-8 converges in 50 iterations there.
    "scs": ("qpsolvers", "scs", _QP, MID, {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iters": 200000}),
    "casadi:qpoases": ("casadi-conic", "casadi", _QP, HIGH, {"printLevel": "none"}),
    "casadi:osqp": ("casadi-conic", "casadi", _QP - {"warm_start"}, MID,
                    {"osqp": {"eps_abs": _EPS, "eps_rel": _EPS, "polish": True, "max_iter": 200000, "verbose": False}}),
    # casadi's HPIPM interface boxes every variable at +-1e8 (its `inf` option), so the
    # complementarity residual res_m cannot fall below about 1e-7 and with tight tolerances
    # HPIPM always runs to iter_max, although the iterate is exact after a few steps; that
    # max_iter is certified by our own residuals (_CERTIFY_MAX_ITER).  res_m_max = 1e-6 makes
    # it stop with status 0 in 3-4 iterations, but then an active inequality is only
    # resolved to ~1e-6 (seen on the degenerate suite problem), so it is not the default.
    "casadi:hpipm": ("casadi-conic", "casadi", _QP | {"structure"}, HIGH,
                     {"hpipm": {"mode": "robust", "iter_max": 30, "res_g_max": _EPS, "res_b_max": _EPS,
                                "res_d_max": _EPS, "res_m_max": _EPS}}),
    "casadi:proxqp": ("casadi-conic", "casadi", _QP, HIGH,
                      {"proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100000}}),
    "casadi:daqp": ("casadi-conic", "casadi", _QP - {"semidefinite"}, HIGH, {}),
    "casadi:highs": ("casadi-conic", "casadi", _QP, MID,
                     {"highs": {"primal_feasibility_tolerance": _EPS, "dual_feasibility_tolerance": _EPS,
                                "log_to_console": False, "output_flag": False}}),
    "casadi:qrqp": ("casadi-conic", "casadi", _QP, HIGH,
                    {"print_iter": False, "print_header": False, "print_info": False}),
    "casadi:ipopt": ("casadi-nlp", "casadi", _QP | {"nlp"}, HIGH,
                     {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-12,
                      "ipopt.constr_viol_tol": 1e-12}),
    "casadi:sqpmethod": ("casadi-nlp", "casadi", _QP | {"nlp"}, HIGH,
                         {"qpsol": "qrqp", "print_time": False, "print_header": False, "print_iteration": False,
                          "print_status": False, "tol_pr": 1e-10, "tol_du": 1e-10, "max_iter": 200,
                          "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                            "error_on_fail": False}}),
    "kkt": ("kkt", "scipy", frozenset({"equality", "semidefinite"}), HIGH, {}),
}


#: backends whose "iteration limit" is accepted when our scaled KKT residuals are all below
#: SOLVER_EPS (the solver's own stopping test is known not to be satisfiable; see above).
_CERTIFY_MAX_ITER = frozenset({"casadi:hpipm"})


def _installed(name: str, family: str, module: str) -> bool:
    if importlib.util.find_spec(module) is None:
        return False
    if family == "qpsolvers":
        import qpsolvers

        return name in qpsolvers.available_solvers
    if family == "casadi-conic":
        import casadi as ca

        return bool(ca.has_conic(name.split(":", 1)[1]))
    if family == "casadi-nlp":
        import casadi as ca

        return bool(ca.has_nlpsol(name.split(":", 1)[1]))
    return True


@functools.lru_cache(maxsize=None)
def _available() -> tuple[SolverInfo, ...]:
    out = []
    for name, (family, module, caps, tol, defaults) in _REGISTRY.items():
        if _installed(name, family, module):
            out.append(SolverInfo(name, family, caps, tol, defaults, module))
    return tuple(out)


def available_solvers(capability: str | None = None) -> list[SolverInfo]:
    """Installed backends (optionally only those with ``capability``, one of :data:`CAPABILITIES`)."""
    if capability is not None and capability not in CAPABILITIES:
        raise ValueError(f"unknown capability {capability!r}; expected one of {CAPABILITIES}")
    return [s for s in _available() if capability is None or s.can(capability)]


def get_solver(name: str) -> SolverInfo:
    """The installed backend called ``name``.

    Raises
    ------
    SolverNotAvailable
        If ``name`` is unknown or not installed; the message lists the installed ones.
    """
    for s in _available():
        if s.name == name:
            return s
    names = [s.name for s in _available()]
    why = "is not installed" if name in _REGISTRY else "is unknown"
    raise SolverNotAvailable(
        f"solver {name!r} {why}; installed solvers: {names} (install the project with `pip install -e .`)"
    )


def solver_tolerance(name: str) -> Any:
    """The tolerance tier at which ``name``'s answers are compared (see :mod:`qpcontrol.tolerances`)."""
    return get_solver(name).tolerance


def _dispatch(info: SolverInfo, prog: Any, settings: dict[str, Any], session: Any) -> RawResult:
    if info.family == "osqp":
        from . import osqp_

        return osqp_.solve(prog, settings, session)
    if info.family == "qpsolvers":
        from . import qpsolvers_

        return qpsolvers_.solve(info.name, prog, settings, session)
    if info.family == "kkt":
        from . import kkt

        return kkt.solve(prog, settings, session)
    from . import casadi_

    plugin = info.name.split(":", 1)[1]
    if info.family == "casadi-nlp":
        return casadi_.solve_nlp(plugin, prog, settings, session)
    return casadi_.solve_conic(plugin, prog, settings, session)


def _merge(defaults: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    out = dict(defaults)
    for k, v in options.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = {**out[k], **v}
        else:
            out[k] = v
    return out


def _classify_failure(prog: Any, raw: RawResult, fallback: Status) -> tuple[Status, str]:
    """Infeasible or unbounded if an LP proves it (whatever the solver said); ``fallback`` otherwise."""
    from .classify import has_descent_ray, is_feasible

    said = f"solver said {raw.status!r} (raw {raw.raw_status!r})"
    if prog.is_nonlinear:
        return fallback, raw.message or said
    feasible = is_feasible(prog)
    if feasible is False:
        return Status.INFEASIBLE, f"no point satisfies the constraints (LP feasibility check); {said}"
    if feasible and has_descent_ray(prog):
        return Status.UNBOUNDED, f"the objective decreases without bound along a feasible ray (LP check); {said}"
    if raw.status in ("infeasible", "unbounded"):
        return Status.SOLVER_ERROR, f"{said}, but the LP checks found the problem feasible and bounded"
    return fallback, (raw.message + "; " if raw.message else "") + said


def _nlp_residuals(prog: Any, raw: RawResult) -> dict[str, float]:
    g = raw.extras["nlp_g"]
    lo, hi = raw.extras["nlp_bounds"]
    x = np.asarray(raw.x, dtype=np.float64)
    viol = max(float(np.max(np.maximum(g - hi, 0), initial=0)), float(np.max(np.maximum(lo - g, 0), initial=0)),
               float(np.max(np.maximum(x - prog.ub, 0), initial=0)), float(np.max(np.maximum(prog.lb - x, 0), initial=0)))
    stat = float(np.max(np.abs(raw.extras["nlp_stationarity"]), initial=0))
    scale_p = 1 + max(float(np.max(np.abs(g), initial=0)), float(np.max(np.abs(x), initial=0)))
    return {"primal": viol, "primal_scaled": viol / scale_p, "dual": stat, "dual_scaled": stat / (1 + stat),
            "gap": 0.0, "gap_scaled": 0.0, "dual_sign": 0.0}


def run_solver(qp: Any, name: str, *, warm_start: bool, raise_on_failure: bool, allow_nonoptimal: bool,
               options: dict[str, Any], initial: np.ndarray | None = None) -> Solution:
    """Compile ``qp``, run backend ``name``, check the answer ourselves, and return a :class:`Solution`."""
    info = get_solver(name)
    prog = qp.compile()
    if prog.is_nonlinear and not info.can("nlp"):
        nlp = [s.name for s in available_solvers("nlp")]
        raise SolverCapabilityError(
            f"solver {name!r} solves QPs only, but this problem has casadi functions (an NLP); use one of {nlp} "
            "or qp.linearize(at=...)"
        )
    if prog.has_inequalities and not info.can("inequality"):
        raise SolverCapabilityError(f"solver {name!r} handles equality constraints only; this problem has inequalities or bounds")
    settings = _merge(info.defaults, options)
    session = qp._sessions.get(name) if warm_start else None
    if initial is not None and info.family == "casadi-nlp":
        session = {"x": initial}
    raw = _dispatch(info, prog, settings, session)
    qp._sessions[name] = raw.session
    message = raw.message
    if raw.x is not None:
        res = _nlp_residuals(prog, raw) if prog.is_nonlinear else residuals(prog, raw.x, raw.y, raw.z)
        objective = raw.extras.get("nlp_objective", prog.objective(raw.x)) if prog.is_nonlinear else prog.objective(raw.x)
    else:
        res = {k: np.nan for k in ("primal", "primal_scaled", "dual", "dual_scaled", "gap", "gap_scaled", "dual_sign")}
        objective = np.nan
    if raw.status == "max_iter" and name in _CERTIFY_MAX_ITER and raw.x is not None and accepted(res, SOLVER_EPS):
        raw.status = "optimal"
        message = "iteration limit reached, but our KKT residuals certify the point optimal"
    if raw.status == "optimal" and raw.x is not None and accepted(res):
        status = Status.OPTIMAL
    elif raw.status in ("optimal", "inaccurate"):
        raw.message = (message + "; " if message else "") + (
            f"solver reported {raw.status} but our residual check failed: "
            f"primal {res['primal']:.2e}, dual {res['dual']:.2e}, gap {res['gap']:.2e} (scaled "
            f"{res['primal_scaled']:.1e}/{res['dual_scaled']:.1e}/{res['gap_scaled']:.1e})"
        )
        status, message = _classify_failure(prog, raw, Status.INACCURATE)
    elif raw.status == "max_iter":
        status, message = _classify_failure(prog, raw, Status.MAX_ITER)
    else:
        status, message = _classify_failure(prog, raw, Status.SOLVER_ERROR)
    sol = Solution(
        status=status, x=raw.x, y=raw.y, z=raw.z, objective=float(objective), residuals=res, solver=name,
        solver_version=raw.version, raw_status=raw.raw_status, iterations=raw.iterations,
        setup_time=raw.setup_time, solve_time=raw.solve_time, program=prog, message=message,
        allow_nonoptimal=allow_nonoptimal, extras=raw.extras,
    )
    if raise_on_failure:
        sol.raise_for_status()
    return sol

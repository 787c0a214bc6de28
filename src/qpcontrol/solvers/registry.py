"""The registry of backends, as data: name, family, capabilities, tolerance tier, tight defaults.

``available_solvers()`` lists what is installed and what each backend can
do.  Tight default settings live here and nowhere else; the caller's
options override them.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
from typing import Any

from ..exceptions import InputError, SolverNotAvailable
from ..tolerances import HIGH, MID, SOLVER_EPS
from .base import CAPABILITIES, SolverInfo

__all__ = ["available_solvers", "get_solver", "solver_tolerance", "merge_settings", "registered_solvers",
           "CERTIFY_MAX_ITER"]

_EPS = SOLVER_EPS
_QP = frozenset({"equality", "inequality", "warm_start", "infeasibility_detection", "semidefinite"})

# name -> (family, module to import, capabilities, tolerance tier, default settings)
_REGISTRY: dict[str, tuple[str, str, frozenset[str], Any, dict[str, Any]]] = {
    # polishing "auto": on for programs with inequalities, off for equality-only ones (solvers/osqp_.py)
    "osqp": ("osqp", "osqp", _QP, MID,
             {"verbose": False, "eps_abs": _EPS, "eps_rel": _EPS, "polishing": "auto", "max_iter": 200000}),
    # Clarabel's gap test is relative to the objective: on the Panda IK QP of bench_ik.py (task weights
    # 1e4, objective ~2.5e4) tol_gap_rel = 1e-9 stops at a gap of ~1e-5, and the active bounds are then met
    # to mu / z ~ 1e-6 (x off the exact solution by 1.9e-6, outside the high tier); 1e-11 leaves 2e-8 there,
    # with no measurable extra time (tests/solvers/test_registry.py)
    # (issue 18) the forward-error certificate measured x 5e-7 from the exact optimum on the MPC windows of
    # tests/laws/lqg/test_mpc.py (and 2.4e-7 on problems/ik/regularized_panda_limits.toml) at 1e-9 / 1e-11:
    # outside the high tier; 1e-12 / 1e-13 leaves 5e-9
    "clarabel": ("qpsolvers", "clarabel", _QP, HIGH,
                 {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-13, "tol_feas": 1e-12, "verbose": False}),
    # DAQP solves a semidefinite P by proximal outer iterations (eps_prox < 0, its default: automatic); their
    # own stopping test (eta_prox, automatic by default) stopped after one iteration with a task error of 3e-6
    # on a rank-3 box-constrained least squares of the hierarchical IK (dual residual 3e-6 scaled, accepted
    # by the 1e-5 certificate): eta_prox = 1e-12 reaches the exact answer in 4 iterations (tests/solvers/
    # test_daqp.py).  No warm start: DAQP's own start is faster on the small problems it serves (daqp_.py).
    "daqp": ("daqp", "daqp", _QP - {"warm_start"}, HIGH, {"primal_tol": 1e-10, "dual_tol": 1e-12, "eta_prox": 1e-12}),
    "highs": ("qpsolvers", "highspy", _QP, MID,
              {"primal_feasibility_tolerance": _EPS, "dual_feasibility_tolerance": _EPS, "output_flag": False, "log_to_console": False}),
    # (issue 18) at eps_abs = 1e-9 an MPC window of the linearised arm (tests/laws/lqg/test_mpc.py) was 2.3e-6
    # from the exact optimum, outside the high tier (the forward-error certificate); 1e-12 / 1e-13 meets it
    "piqp": ("qpsolvers", "piqp", _QP, HIGH,
             {"eps_abs": 1e-12, "eps_rel": 1e-13, "eps_duality_gap_abs": 1e-12, "eps_duality_gap_rel": 1e-13}),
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
    # casadi's HPIPM interface boxes every variable at +-`inf`; at its default 1e8 the complementarity
    # residual res_m cannot fall below about 1e-7 and HPIPM always runs to iter_max.  The adapter
    # (solvers/casadi_conic.py) hands HPIPM the program in units of its own primal and gradient
    # magnitudes, with `inf` and `res_m_max` set there for those units unless given here or by the
    # caller; an iteration limit is still certified by our own residuals (CERTIFY_MAX_ITER).
    "casadi:hpipm": ("casadi-conic", "casadi", _QP | {"structure"}, HIGH,
                     {"hpipm": {"mode": "robust", "iter_max": 30, "res_g_max": _EPS, "res_b_max": _EPS,
                                "res_d_max": _EPS}}),
    # Through casadi ProxQP has no duality-gap test, so inequality answers need eps_abs = 1e-12 (1e-9 left
    # an active bound 1e-5 off on the hierarchical IK levels, 1e-10 missed QPTEST's objective by 1.3e-6, 1e-11
    # the suite's double_sided point by 5e-7).  But an absolute 1e-12 is at the round-off floor of a problem
    # whose gradient terms are ~1e4: bench_ik.py's unconstrained IK QP ran to max_iter on 60-100 of 100 steps
    # (~0.2 s each) at a point our residuals certify.  eps_rel = 1e-13 adds 1e-13 x those terms: 1e-9 there,
    # nothing on unit-scale data; every step converges (tests/solvers/test_registry.py).
    "casadi:proxqp": ("casadi-conic", "casadi", _QP, HIGH,
                      {"proxqp": {"eps_abs": 1e-12, "eps_rel": 1e-13, "max_iter": 100000}}),
    # DAQP's proximal outer iterations (eps_prox > 0) make it solve QPs whose P is only semidefinite;
    # measured here: eps_prox 1e-6 leaves 3e-7 on a strictly convex trajectory QP, 1e-8 leaves 3e-9, and
    # 1e-10 stalls on an LP-like problem (objective off by 7e-6): 1e-8 is the setting that serves both.
    # Through casadi its primal tolerance is not tightened (equality rows left at 4e-7 on an LQ QP
    # with singular R, seen here), hence the mid tier.
    "casadi:daqp": ("casadi-conic", "casadi", _QP, MID, {"daqp": {"eps_prox": 1e-8}}),
    "casadi:highs": ("casadi-conic", "casadi", _QP, MID,
                     {"highs": {"primal_feasibility_tolerance": _EPS, "dual_feasibility_tolerance": _EPS,
                                "log_to_console": False, "output_flag": False}}),
    # qrqp (and sqpmethod, which runs it) fails on a semidefinite Hessian with inequality rows
    # ("Failed to calculate search direction"; the hierarchical IK levels, seen here): not 'semidefinite'
    "casadi:qrqp": ("casadi-conic", "casadi", _QP - {"semidefinite"}, HIGH,
                    {"print_iter": False, "print_header": False, "print_info": False}),
    "casadi:ipopt": ("casadi-nlp", "casadi", _QP | {"nlp"}, HIGH,
                     {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": 1e-12,
                      "ipopt.constr_viol_tol": 1e-12}),
    "casadi:sqpmethod": ("casadi-nlp", "casadi", (_QP | {"nlp"}) - {"semidefinite"}, HIGH,
                         {"qpsol": "qrqp", "print_time": False, "print_header": False, "print_iteration": False,
                          "print_status": False, "tol_pr": 1e-10, "tol_du": 1e-10, "max_iter": 200,
                          "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                            "error_on_fail": False}}),
    "kkt": ("kkt", "scipy", frozenset({"equality", "semidefinite"}), HIGH, {}),
}


#: backends whose "iteration limit" is accepted when our scaled KKT residuals are all below
#: SOLVER_EPS (the solver's own stopping test is known not to be satisfiable; see above).
CERTIFY_MAX_ITER = frozenset({"casadi:hpipm"})

#: backends that factor P by Cholesky before anything else (quadprog's Goldfarb-Idnani dual method): a P
#: that is only semidefinite is refused before the call, as a capability, not reported as a failed solve.
REQUIRES_DEFINITE_P = frozenset({"quadprog"})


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


def registered_solvers() -> list[str]:
    """Every backend name the registry knows, installed here or not."""
    return list(_REGISTRY)


def available_solvers(capability: str | None = None) -> list[SolverInfo]:
    """Installed backends (optionally only those with ``capability``, one of :data:`CAPABILITIES`)."""
    if capability is not None and capability not in CAPABILITIES:
        raise InputError(f"unknown capability {capability!r}; expected one of {CAPABILITIES}")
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


def merge_settings(defaults: dict[str, Any], options: dict[str, Any]) -> dict[str, Any]:
    """The defaults overridden by the caller's options (nested dictionaries merged one level deep)."""
    out = dict(defaults)
    for k, v in options.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = {**out[k], **v}
        else:
            out[k] = v
    return out

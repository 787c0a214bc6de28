"""CasADi's ``conic`` plugins for QPs (qpOASES, OSQP, HPIPM, proxqp, DAQP, HiGHS, qrqp).

CasADi's multipliers follow the same convention as ours (gradient of the
Lagrangian ``H x + g + A' lam_a + lam_x = 0``, positive at an active upper
side), which the test-suite checks against the KKT conditions.  A built
solver is kept in the session for the life of the problem while the sparsity
pattern and options are unchanged, so a control loop pays CasADi's setup once.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult
from .silence import captured_output

#: plugins that print from C whatever their options say (qpOASES' banner, HiGHS' banner).
_NOISY = {"qpoases", "highs", "osqp"}

_SUCCESS_WORDS = ("success", "solve_succeeded", "solved", "optimal", "converged")


def dm(M: sp.spmatrix) -> Any:
    """A scipy.sparse matrix as a casadi DM with the same sparsity."""
    import casadi as ca

    M = sp.csc_matrix(M)
    M.sort_indices()
    sparsity = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())
    return ca.DM(sparsity, M.data.tolist())


def call(solver: Any, args: dict[str, Any], quiet: bool = False) -> tuple[Any, float]:
    """Run a casadi solver; a runtime error comes back as its message (the caller reports it as a failure)."""
    try:
        if quiet:
            with captured_output():
                res = solver(**args)
        else:
            res = solver(**args)
    except RuntimeError as exc:
        res = str(exc)
    return res, time.perf_counter()


def casadi_version() -> str:
    """The installed CasADi version."""
    import casadi as ca

    return str(getattr(ca, "__version__", ""))


def failure(message: str, t0: float, t1: float, t2: float) -> RawResult:
    """The raw result of a backend that raised: no point, its message as the status."""
    return RawResult("failed", None, None, None, raw_status=message, setup_time=t1 - t0, solve_time=t2 - t1,
                     message=message, version=casadi_version())


def map_status(stats: dict[str, Any], plugin: str = "") -> str:
    """A casadi solver's statistics mapped onto our status vocabulary."""
    raw = str(stats.get("return_status", "")).lower()
    unified = str(stats.get("unified_return_status", ""))
    if unified == "SOLVER_RET_INFEASIBLE":
        return "infeasible"
    if unified == "SOLVER_RET_LIMITED" or (plugin == "hpipm" and raw == "1"):
        return "max_iter"
    if "infeas" in raw and "dual" not in raw:
        return "infeasible"
    if "unbounded" in raw or "dual infeas" in raw or "dual_infeas" in raw:
        return "unbounded"
    if "max" in raw and "iter" in raw:
        return "max_iter"
    if stats.get("success"):
        return "optimal"
    if any(w in raw for w in _SUCCESS_WORDS) and "not" not in raw and "inaccurate" not in raw:
        return "optimal"
    return "failed"


def _structure_options(plugin: str, prog: QuadraticProgram) -> dict[str, Any]:
    if plugin != "hpipm":
        return {}
    # Without a stage structure, one stage (N = 0) holds everything: casadi's HPIPM interface
    # guesses a structure otherwise, and crashes the process on a problem without rows.
    s = prog.structure or {"N": 0, "nx": [prog.n], "nu": [0], "ng": [prog.m]}
    return {"N": s["N"], "nx": list(s["nx"]), "nu": list(s["nu"]), "ng": list(s["ng"])}


def _matrices(prog: QuadraticProgram, session: Any) -> tuple[Any, Any]:
    """``H`` and ``A`` as casadi DMs, reused from the session when the numbers are unchanged."""
    if isinstance(session, dict) and "P_data" in session:
        if session.get("P_src") is prog.P and session.get("C_src") is prog.C:
            return session["H"], session["A"]  # the same matrices (the DSL's replay shares unchanged ones)
        if np.array_equal(session["P_data"], prog.P.data) and np.array_equal(session["C_data"], prog.C.data) \
                and session["P_shape"] == prog.P.shape and session["C_shape"] == prog.C.shape:
            return session["H"], session["A"]
    return dm(prog.P), dm(prog.C)


def solve(plugin: str, prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve a QP with ``casadi.conic(plugin)``; the solver object is reused while the sparsity is unchanged."""
    import casadi as ca

    t0 = time.perf_counter()
    H, A = _matrices(prog, session)
    H_prog, A_prog = H, A
    lba, uba = prog.l, prog.u
    if plugin == "qpoases" and prog.m == 0:
        # qpOASES through casadi ignores the variable bounds of a problem without rows (seen
        # here: it returned the unconstrained minimiser): give it one free dummy row.
        A, lba, uba = ca.DM(1, prog.n), np.array([-np.inf]), np.array([np.inf])
    opts = {"error_on_fail": False, **_structure_options(plugin, prog), **settings}
    key = (H.sparsity().hash(), A.sparsity().hash(), repr(sorted(opts.items(), key=lambda kv: kv[0])))
    if session is not None and session.get("key") == key:
        solver = session["solver"]
    else:
        try:
            if plugin in _NOISY:
                with captured_output():
                    solver = ca.conic("qp", plugin, {"h": H.sparsity(), "a": A.sparsity()}, opts)
            else:
                solver = ca.conic("qp", plugin, {"h": H.sparsity(), "a": A.sparsity()}, opts)
        except RuntimeError as exc:
            raise InputError(f"casadi:{plugin} refused the settings or the problem: {exc}") from exc
    args = dict(h=H, g=prog.q, a=A, lba=lba, uba=uba, lbx=prog.lb, ubx=prog.ub)
    if session is not None and session.get("x") is not None and session.get("key") == key:
        args.update(x0=session["x"], lam_a0=session["y"], lam_x0=session["z"])
    t1 = time.perf_counter()
    res, t2 = call(solver, args, quiet=plugin in _NOISY)
    if isinstance(res, str):
        return failure(res, t0, t1, t2)
    stats = solver.stats()
    x = np.asarray(res["x"], dtype=np.float64).ravel()
    y_full = np.asarray(res["lam_a"], dtype=np.float64).ravel()
    y = y_full[: prog.m]
    z = np.asarray(res["lam_x"], dtype=np.float64).ravel()
    ok = np.all(np.isfinite(x))
    return RawResult(
        map_status(stats, plugin), x if ok else None, y if ok else None, z if ok else None,
        raw_status=stats.get("return_status", stats.get("success")), iterations=stats.get("iter_count"),
        setup_time=t1 - t0, solve_time=t2 - t1,
        session={"key": key, "solver": solver, "x": x if ok else None, "y": y_full, "z": z, "H": H_prog, "A": A_prog,
                 "P_data": prog.P.data.copy(), "C_data": prog.C.data.copy(), "P_shape": prog.P.shape,
                 "C_shape": prog.C.shape, "P_src": prog.P, "C_src": prog.C},
        version=casadi_version(),
    )

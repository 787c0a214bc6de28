"""CasADi backends: ``conic`` plugins for QPs and ``nlpsol`` for problems with casadi functions.

CasADi's multipliers follow the same convention as ours (gradient of the
Lagrangian ``H x + g + A' lam_a + lam_x = 0``, positive at an active upper
side), which the test-suite checks against the KKT conditions.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..qp.program import CompiledQP
from .base import RawResult

_SUCCESS_WORDS = ("success", "solve_succeeded", "solved", "optimal", "converged")


def _dm(M: sp.spmatrix) -> Any:
    import casadi as ca

    M = sp.csc_matrix(M)
    M.sort_indices()
    sparsity = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())
    return ca.DM(sparsity, M.data.tolist())


def _casadi_version() -> str:
    import casadi as ca

    return str(getattr(ca, "__version__", ""))


def _call(solver: Any, args: dict[str, Any]) -> tuple[Any, float]:
    """Run a casadi solver; a runtime error comes back as its message (the caller reports it as a failure)."""
    try:
        res = solver(**args)
    except RuntimeError as exc:
        res = str(exc)
    return res, time.perf_counter()


def _failure(message: str, t0: float, t1: float, t2: float) -> RawResult:
    return RawResult("failed", None, None, None, raw_status=message, setup_time=t1 - t0, solve_time=t2 - t1,
                     message=message, version=_casadi_version())


def _map_status(stats: dict[str, Any], plugin: str = "") -> str:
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


def _structure_options(plugin: str, prog: CompiledQP) -> dict[str, Any]:
    if plugin != "hpipm":
        return {}
    # Without a stage structure, one stage (N = 0) holds everything: casadi's HPIPM interface
    # guesses a structure otherwise, and crashes the process on a problem without rows.
    s = prog.structure or {"N": 0, "nx": [prog.n], "nu": [0], "ng": [prog.m]}
    return {"N": s["N"], "nx": list(s["nx"]), "nu": list(s["nu"]), "ng": list(s["ng"])}


def solve_conic(plugin: str, prog: CompiledQP, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve a QP with ``casadi.conic(plugin)``; the solver object is reused while the sparsity is unchanged."""
    import casadi as ca

    t0 = time.perf_counter()
    H, A = _dm(prog.P), _dm(prog.C)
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
            solver = ca.conic("qp", plugin, {"h": H.sparsity(), "a": A.sparsity()}, opts)
        except RuntimeError as exc:
            raise InputError(f"casadi:{plugin} refused the settings or the problem: {exc}") from exc
    args = dict(h=H, g=prog.q, a=A, lba=lba, uba=uba, lbx=prog.lb, ubx=prog.ub)
    if session is not None and session.get("x") is not None and session.get("key") == key:
        args.update(x0=session["x"], lam_a0=session["y"], lam_x0=session["z"])
    t1 = time.perf_counter()
    res, t2 = _call(solver, args)
    if isinstance(res, str):
        return _failure(res, t0, t1, t2)
    stats = solver.stats()
    x = np.asarray(res["x"], dtype=np.float64).ravel()
    y_full = np.asarray(res["lam_a"], dtype=np.float64).ravel()
    y = y_full[: prog.m]
    z = np.asarray(res["lam_x"], dtype=np.float64).ravel()
    ok = np.all(np.isfinite(x))
    return RawResult(
        _map_status(stats, plugin), x if ok else None, y if ok else None, z if ok else None,
        raw_status=stats.get("return_status", stats.get("success")), iterations=stats.get("iter_count"),
        setup_time=t1 - t0, solve_time=t2 - t1,
        session={"key": key, "solver": solver, "x": x if ok else None, "y": y_full, "z": z},
        version=_casadi_version(),
    )


def solve_nlp(plugin: str, prog: CompiledQP, settings: dict[str, Any], session: Any) -> RawResult:
    r"""Solve with ``casadi.nlpsol(plugin)``: the QP part plus the casadi-function terms and constraints.

    Objective :math:`\tfrac12 x^\top P x + q^\top x + r + \sum_i s_i \phi_i^\top W_i \phi_i`;
    constraints ``l <= C x <= u``, then the nonlinear ones in order.
    """
    import casadi as ca

    from ..qp.expressions import current
    from ..qp.quadratic import check_weight

    t0 = time.perf_counter()
    n = prog.n
    xs = ca.MX.sym("x", n)
    nl = prog.nonlinear or {"terms": [], "constraints": [], "colmap": prog.meta["colmap"]}
    cmap = nl["colmap"]

    def affine(e: Any) -> Any:
        e = current(e)
        if e.cols.size == 0:
            return ca.DM(e.const.reshape(-1, 1))
        pos = cmap(e.cols)
        M = sp.csr_matrix((e.M.data, pos[e.M.indices], e.M.indptr), shape=(e.size, n))
        return ca.mtimes(_dm(M), xs) + ca.DM(e.const.reshape(-1, 1))

    def nonlinear(e: Any) -> Any:
        return e.casadi([affine(leaf) for leaf in e.leaves])

    f = 0.5 * ca.dot(xs, ca.mtimes(_dm(prog.P), xs)) + ca.dot(ca.DM(prog.q), xs) + prog.r
    for t in nl["terms"]:
        v = nonlinear(t.expr)
        W = check_weight(t.weight, v.numel(), t.name) if not isinstance(t.weight, (float, np.ndarray)) and not sp.issparse(t.weight) else t.weight
        Wd = ca.DM(W.toarray()) if sp.issparse(W) else (ca.DM(np.diag(W)) if isinstance(W, np.ndarray) and W.ndim == 1 else ca.DM(W))
        f = f + t.scale * ca.dot(v, ca.mtimes(Wd, v)) if not isinstance(W, float) else f + t.scale * W * ca.dot(v, v)
    g_parts = [ca.mtimes(_dm(prog.C), xs)] if prog.m else []
    lbg, ubg = [prog.l], [prog.u]
    for c, lo, hi in nl["constraints"]:
        g_parts.append(nonlinear(c.expr))
        lbg.append(lo)
        ubg.append(hi)
    g = ca.vertcat(*g_parts) if g_parts else ca.MX(0, 1)
    opts = dict(settings)
    key = ("nlp", plugin, repr(sorted(opts.items(), key=lambda kv: kv[0])), id(prog))
    try:
        solver = ca.nlpsol("nlp", plugin, {"x": xs, "f": f, "g": g}, opts)
    except RuntimeError as exc:
        raise InputError(f"casadi:{plugin} refused the settings or the problem: {exc}") from exc
    x0 = session.get("x") if isinstance(session, dict) and session.get("x") is not None else None
    if x0 is None or x0.shape != (n,):
        lo, hi = prog.lb, prog.ub
        x0 = np.clip(np.zeros(n), lo, hi)
        x0 = np.where(np.isfinite(x0), x0, 0.0)
    t1 = time.perf_counter()
    res, t2 = _call(solver, dict(x0=x0, lbx=prog.lb, ubx=prog.ub, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg)))
    if isinstance(res, str):
        return _failure(res, t0, t1, t2)
    stats = solver.stats()
    x = np.asarray(res["x"], dtype=np.float64).ravel()
    lam_g = np.asarray(res["lam_g"], dtype=np.float64).ravel()
    z = np.asarray(res["lam_x"], dtype=np.float64).ravel()
    # first-order optimality of the full NLP, evaluated by casadi's AD at the returned point
    lam = ca.MX.sym("lam", g.numel())
    lag = ca.gradient(f + ca.dot(lam, g), xs)
    kkt = ca.Function("kkt", [xs, lam], [lag, g, f])
    grad, gval, fval = kkt(x, lam_g)
    extras = {
        "lam_nonlinear": lam_g[prog.m :],
        "nlp_stationarity": np.asarray(grad, dtype=np.float64).ravel() + z,
        "nlp_g": np.asarray(gval, dtype=np.float64).ravel(),
        "nlp_objective": float(fval),
        "nlp_bounds": (np.concatenate(lbg), np.concatenate(ubg)),
    }
    return RawResult(
        _map_status(stats), x if np.all(np.isfinite(x)) else None, lam_g[: prog.m], z,
        raw_status=stats.get("return_status"), iterations=stats.get("iter_count"),
        setup_time=t1 - t0, solve_time=t2 - t1, session={"key": key, "x": x}, extras=extras,
        version=_casadi_version(),
    )

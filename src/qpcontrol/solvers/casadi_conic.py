"""CasADi's ``conic`` plugins for QPs (qpOASES, OSQP, HPIPM, proxqp, DAQP, HiGHS, qrqp).

CasADi's multipliers follow the same convention as ours (gradient of the
Lagrangian ``H x + g + A' lam_a + lam_x = 0``, positive at an active upper
side), which the test-suite checks against the KKT conditions.  A built
solver is kept in the session for the life of the problem while the sparsity
pattern and options are unchanged, so a control loop pays CasADi's setup once;
its inputs and outputs are bound once to the session's arrays
(``Function.buffer()``), so a re-solve copies numbers into them and converts
nothing to ``DM``.

HPIPM (:func:`hpipm_scaling`): CasADi's interface boxes every variable and row
at ``±inf`` and HPIPM's stopping tests are absolute, so the program is handed
to it in units of its own magnitudes (a primal scale ``s_p`` from its
equality sides, its smallest inequality side and its cost, and a gradient
scale ``s_d``), where the stand-in box ``inf`` and the tolerances mean the
same on every problem.
"""

from __future__ import annotations

import time
from contextlib import nullcontext
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from ..tolerances import SOLVER_EPS
from .base import RawResult
from .silence import captured_output

#: plugins that print whatever their options say: qpOASES' licence banner, on each new memory (``casadi.conic``
#: and ``Function.buffer()``), never in a solve (solvers/silence.py)
_NOISY = {"qpoases"}


def _polishes(plugin: str, settings: dict[str, Any]) -> bool:
    """True for CasADi's OSQP with polishing on (its option ``polish``, or OSQP 1.0's name ``polishing``)."""
    inner = settings.get("osqp")
    return plugin == "osqp" and isinstance(inner, dict) and any(bool(inner.get(k)) for k in ("polish", "polishing"))

_SUCCESS_WORDS = ("success", "solve_succeeded", "solved", "optimal", "converged")

#: HPIPM's stand-in bound for a missing side, in units of the program's primal scale (hpipm_scaling): three
#: orders of magnitude beyond it.  At the interface's default (1e8, absolute) HPIPM cannot meet
#: a tight complementarity test (the stand-in slacks' round-off) and always runs to its iteration limit.
HPIPM_STAND_IN = 1e3
#: a stand-in side closer than this fraction of ``inf`` to the answer counts as binding: solve again with
#: the stand-in 1 / HPIPM_BINDING**4 = 1e4 times further out (once; the session keeps it there), else
#: report the point as not certified
HPIPM_BINDING = 0.1
#: HPIPM's complementarity test on the scaled program: a product of a slack and a multiplier, so tight
#: enough that slacks reach SOLVER_EPS for multipliers down to 1e-3 of the gradient scale (the flat
#: objectives of MPC with small input weights, where a loose complementarity leaves inputs 1e-5 off)
HPIPM_RES_M = SOLVER_EPS * 1e-3


def dm(M: sp.spmatrix) -> Any:
    """A scipy.sparse matrix as a casadi DM with the same sparsity."""
    import casadi as ca

    M = sp.csc_matrix(M)
    M.sort_indices()
    sparsity = ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())
    return ca.DM(sparsity, M.data.tolist())


def call(solver: Any, args: dict[str, Any]) -> tuple[Any, float]:
    """Run a casadi solver; a runtime error comes back as its message (the caller reports it as a failure).

    CasADi writes its warnings at a call (``nlpsol``'s "NLP is overconstrained", for example) through
    Python's ``sys.stderr``: they are captured for the calling thread and go to the ``qpcontrol`` log.
    """
    with captured_output():
        try:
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
    if "time" in raw and ("limit" in raw or "exceeded" in raw):  # "time limit reached", "maximum_cputime_exceeded"
        return "time_limit"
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


def _magnitudes(a: np.ndarray) -> np.ndarray:
    """The non-zero finite magnitudes of ``a``."""
    f = np.abs(a[np.isfinite(a)])
    return f[f > 0]


def hpipm_scaling(prog: QuadraticProgram) -> tuple[float, float]:
    r"""The primal and gradient scales ``(s_p, s_d)`` in which a program is handed to HPIPM.

    The primal scale is the smallest of three magnitudes of the data that fixes the answer, and at
    least 1: the largest side of an equality (a row with :math:`l = u`, a variable with
    :math:`lb = ub`: start states, drifts, targets), the smallest non-zero side of an inequality (a
    large box is usually a stand-in for "no limit"), and the cost's own scale
    :math:`\|q\|_\infty / \max|P_{ij}|`, each where present.  The smallest, because HPIPM's
    tolerances are absolute: data that are large throughout are scaled down, but an answer mixing
    magnitudes keeps the digits of its smallest part.  The gradient scale is
    :math:`s_d = \max(1, \|q\|_\infty, s_p \max|P_{ij}|)`.  HPIPM solves
    :math:`\min \tfrac12 \tilde x^\top (P s_p / s_d) \tilde x + (q / s_d)^\top \tilde x` subject to the
    sides divided by :math:`s_p`; then :math:`x = s_p \tilde x` and the multipliers are :math:`s_d`
    times HPIPM's (the KKT conditions multiplied through by :math:`s_d`).  Its absolute tolerances
    and the stand-in box :data:`HPIPM_STAND_IN` then mean the same on data of any magnitude.
    """
    rows_eq, cols_eq = prog.l == prog.u, prog.lb == prog.ub
    eq = np.concatenate([_magnitudes(prog.l[rows_eq]), _magnitudes(prog.lb[cols_eq])])
    ineq = np.concatenate([_magnitudes(prog.l[~rows_eq]), _magnitudes(prog.u[~rows_eq]),
                           _magnitudes(prog.lb[~cols_eq]), _magnitudes(prog.ub[~cols_eq])])
    p_max = float(np.abs(prog.P.data).max()) if prog.P.nnz else 0.0
    q_max = float(np.abs(prog.q).max()) if prog.q.size else 0.0
    present = [m for m in (float(eq.max()) if eq.size else 0.0, float(ineq.min()) if ineq.size else 0.0,
                           q_max / p_max if p_max > 0 else 0.0) if m > 0]
    s_p = max(1.0, min(present)) if present else 1.0
    return s_p, max(1.0, q_max, s_p * p_max)


def _hpipm_settings(settings: dict[str, Any]) -> tuple[dict[str, Any], bool]:
    """HPIPM's settings for the scaled program, and whether the stand-in bound is ours.

    ``inf`` (CasADi's stand-in for a missing side) is in units of the primal scale ``s_p`` of
    :func:`hpipm_scaling`: :data:`HPIPM_STAND_IN` unless the caller gives one.  The complementarity
    test is :data:`HPIPM_RES_M` unless the settings give one.
    """
    out = dict(settings)
    own_inf = "inf" not in out
    out["inf"] = float(out.get("inf", HPIPM_STAND_IN))
    inner = dict(out.get("hpipm", {}))
    inner.setdefault("res_m_max", HPIPM_RES_M)
    out["hpipm"] = inner
    return out, own_inf


def _canonical(M: sp.spmatrix) -> sp.csc_matrix:
    """``M`` as CSC with sorted, unique indices (CasADi's column-major nonzero order): ``M`` itself if it is."""
    if isinstance(M, sp.csc_matrix) and M.has_canonical_format:
        return M
    out = sp.csc_matrix(M, dtype=np.float64, copy=True)
    out.sum_duplicates()
    out.sort_indices()
    return out


def _pattern(M: sp.csc_matrix) -> tuple[tuple[int, int], np.ndarray, np.ndarray]:
    return M.shape, M.indptr, M.indices


def _same_pattern(M: sp.csc_matrix, ref: tuple[tuple[int, int], np.ndarray, np.ndarray]) -> bool:
    shape, indptr, indices = ref
    if M.shape != shape:
        return False
    if M.indptr is indptr and M.indices is indices:  # the DSL's replay shares its fixed pattern
        return True
    return np.array_equal(M.indptr, indptr) and np.array_equal(M.indices, indices)


def _sparsity(M: sp.csc_matrix) -> Any:
    import casadi as ca

    return ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist())


class _Bound:
    """A built ``casadi.conic`` with its inputs and outputs bound to arrays (``Function.buffer()``)."""

    def __init__(self, solver: Any, n: int, m: int, nnz_h: int, nnz_a: int):
        self.solver = solver
        self.fb, self.run = solver.buffer()
        sizes = {"h": nnz_h, "g": n, "a": nnz_a, "lba": m, "uba": m, "lbx": n, "ubx": n, "x0": n,
                 "lam_x0": n, "lam_a0": m}
        self.args: dict[str, np.ndarray] = {}
        for i, name in enumerate(solver.name_in()):
            size = int(solver.sparsity_in(i).nnz())
            if sizes.get(name, 0) != size:
                raise InputError(f"casadi's conic input {name!r} has {size} entries; expected {sizes.get(name, 0)}")
            self.args[name] = np.zeros(size)
        self.outs = {name: np.zeros(int(solver.sparsity_out(i).nnz())) for i, name in enumerate(solver.name_out())}
        self._views = ([(i, memoryview(a)) for i, a in enumerate(self.args.values())],  # type: ignore[arg-type]
                       [(i, memoryview(a)) for i, a in enumerate(self.outs.values())])  # type: ignore[arg-type]

    def __call__(self, values: dict[str, np.ndarray]) -> tuple[str | None, float]:
        for name, v in values.items():
            np.copyto(self.args[name], v)
        # bound before every run: the conic plugins clear the output pointers of a buffer after one run
        # (seen with HPIPM: a second run left the outputs unwritten)
        args, outs = self._views
        for i, view in args:
            self.fb.set_arg(i, view)
        for i, view in outs:
            self.fb.set_res(i, view)
        try:
            self.run()
        except RuntimeError as exc:
            return str(exc), time.perf_counter()
        return None, time.perf_counter()

    def stats(self) -> dict[str, Any]:
        return dict(self.fb.stats())


def solve(plugin: str, prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve a QP with ``casadi.conic(plugin)``; the solver object is reused while the sparsity is unchanged."""
    import casadi as ca

    t0 = time.perf_counter()
    P, C = _canonical(prog.P), _canonical(prog.C)
    lba, uba = prog.l, prog.u
    if plugin == "qpoases" and prog.m == 0:
        # qpOASES through casadi ignores the variable bounds of a problem without rows (seen
        # here: it returned the unconstrained minimiser): give it one free dummy row.
        C, lba, uba = sp.csc_matrix((1, prog.n)), np.array([-np.inf]), np.array([np.inf])
    elif _polishes(plugin, settings):
        # The OSQP inside CasADi (1.0.0) prints "Polishing not needed - no active set detected at optimal
        # point" with printf, onto fd 1 whatever `verbose` says, when a polished solve finds no active
        # constraint (polish.c); it counts every row with l = u as active.  One empty row with l = u = 0
        # keeps it silent without changing the problem (its multiplier, 0, is dropped below with y).
        C = sp.csc_matrix((C.data, C.indices, C.indptr), shape=(C.shape[0] + 1, C.shape[1]))
        lba, uba = np.append(lba, 0.0), np.append(uba, 0.0)
    s_p = s_d = 1.0
    own_inf = False
    given = settings
    kept = session if isinstance(session, dict) else {}
    if plugin == "hpipm":
        s_p, s_d = hpipm_scaling(prog)
        if "inf" not in settings and kept.get("moved_inf") is not None:
            # an earlier solve of this session found the stand-in binding and moved it out: keep it there
            # (solving at the default first, then again, would build two solvers on every re-solve)
            settings = {**settings, "inf": kept["moved_inf"]}
        settings, own_inf = _hpipm_settings(settings)
        own_inf = own_inf or (kept.get("moved_inf") is not None and "inf" not in given)
    opts = {"error_on_fail": False, **_structure_options(plugin, prog), **settings}
    key = repr(sorted(opts.items(), key=lambda kv: kv[0]))
    bound: _Bound | None = kept.get("bound")
    reuse = (isinstance(bound, _Bound) and kept.get("key") == key and _same_pattern(P, kept["P_pattern"])
             and _same_pattern(C, kept["C_pattern"]))
    if not reuse:
        try:
            with captured_output() if plugin in _NOISY else nullcontext():
                solver = ca.conic("qp", plugin, {"h": _sparsity(P), "a": _sparsity(C)}, opts)
                bound = _Bound(solver, prog.n, C.shape[0], P.nnz, C.nnz)
        except RuntimeError as exc:
            raise InputError(f"casadi:{plugin} refused the settings or the problem: {exc}") from exc
    assert bound is not None
    m_rows = C.shape[0]
    values = {"h": P.data * (s_p / s_d) if s_p != s_d else P.data, "g": prog.q / s_d if s_d != 1.0 else prog.q,
              "a": C.data, "lba": lba / s_p if s_p != 1.0 else lba, "uba": uba / s_p if s_p != 1.0 else uba,
              "lbx": prog.lb / s_p if s_p != 1.0 else prog.lb, "ubx": prog.ub / s_p if s_p != 1.0 else prog.ub}
    warm = reuse and kept.get("x") is not None and kept["x"].shape == (prog.n,)
    if warm:
        y_prev = kept.get("y")
        values.update(x0=kept["x"] / s_p, lam_x0=kept["z"] / s_d,
                      lam_a0=(y_prev if y_prev is not None and y_prev.shape == (m_rows,) else np.zeros(m_rows)) / s_d)
    else:
        values.update(x0=np.zeros(prog.n), lam_x0=np.zeros(prog.n), lam_a0=np.zeros(m_rows))
    t1 = time.perf_counter()
    with captured_output():
        error, t2 = bound(values)  # CasADi's own warnings, through sys.stderr
    if error is not None:
        return failure(error, t0, t1, t2)
    stats = bound.stats()
    x = bound.outs["x"] * s_p
    y_full = bound.outs["lam_a"] * s_d
    z = bound.outs["lam_x"] * s_d
    ok = bool(np.all(np.isfinite(x)))
    status = map_status(stats, plugin)
    message = ""
    if plugin == "hpipm" and ok and status in ("optimal", "max_iter"):
        inf = float(settings["inf"])
        if _stand_in_binds(prog, x, inf * s_p):
            if own_inf:
                # the stand-in box reached the answer: solve again with it further out (a new solver, once;
                # the session then keeps the moved stand-in for the re-solves of this problem)
                moved = inf / HPIPM_BINDING ** 4
                again = solve(plugin, prog, {**given, "inf": moved}, None)
                if isinstance(again.session, dict):
                    again.session["moved_inf"] = moved
                return again
            status, message = "failed", (f"HPIPM's stand-in bound for missing sides, inf = {inf:.3g} times the "
                                         f"program's bound scale {s_p:.3g}, binds the answer: pass a larger `inf`")
    y = y_full[: prog.m]
    return RawResult(
        status, x if ok else None, y if ok else None, z if ok else None,
        raw_status=stats.get("return_status", stats.get("success")), iterations=stats.get("iter_count"),
        setup_time=t1 - t0, solve_time=t2 - t1, message=message,
        session={"key": key, "bound": bound, "P_pattern": _pattern(P), "C_pattern": _pattern(C),
                 "x": x.copy() if ok else None, "y": y_full.copy(), "z": z.copy(),
                 "moved_inf": kept.get("moved_inf") if "inf" not in given else None},
        version=casadi_version(),
    )


def _stand_in_binds(prog: QuadraticProgram, x: np.ndarray, inf: float) -> bool:
    """True if a variable or row without a finite side comes within :data:`HPIPM_BINDING` of the stand-in."""
    near = HPIPM_BINDING * inf
    free = ~(np.isfinite(prog.lb) & np.isfinite(prog.ub))
    if free.any() and float(np.max(np.abs(x[free]))) >= near:
        return True
    rows = ~(np.isfinite(prog.l) & np.isfinite(prog.u))
    if rows.any() and float(np.max(np.abs((prog.C @ x)[rows]))) >= near:
        return True
    return False

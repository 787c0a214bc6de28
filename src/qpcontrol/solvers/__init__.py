r"""The solver layer: ``solve(program, solver)`` over every backend, checked by our own certificates.

It knows the standard forms of :mod:`qpcontrol.program` and nothing of the
modelling DSL, so a program built anywhere (the DSL, a problem file, another
process) is solved the same way.  Each backend's answer is re-checked with
our own residuals, duality gap and multiplier signs
(:mod:`qpcontrol.solution`); a failure is classified by two LPs
(:mod:`qpcontrol.solvers.classify`) so that infeasible and unbounded problems
are reported as such whatever the backend said.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError, SolverCapabilityError
from ..program import NonlinearProgram, QuadraticProgram
from ..solution import RESIDUAL_KEYS, Solution, Status, accepted, forward_error, residuals, within_tier
from ..tolerances import CERTIFICATE_RTOL, SOLVER_EPS
from .base import CAPABILITIES, RawResult, SolverInfo
from .registry import CERTIFY_MAX_ITER, REQUIRES_DEFINITE_P, available_solvers, get_solver, merge_settings, solver_tolerance

__all__ = ["solve", "available_solvers", "get_solver", "solver_tolerance", "SolverInfo", "CAPABILITIES"]


def _dispatch(info: SolverInfo, prog: Any, settings: dict[str, Any], session: Any) -> RawResult:
    if info.family == "osqp":
        from . import osqp_

        return osqp_.solve(prog, settings, session)
    if info.family == "qpsolvers":
        from . import qpsolvers_

        return qpsolvers_.solve(info.name, prog, settings, session)
    if info.family == "daqp":
        from . import daqp_

        return daqp_.solve(prog, settings, session)
    if info.family == "kkt":
        from . import kkt

        return kkt.solve(prog, settings, session)
    plugin = info.name.split(":", 1)[1]
    if info.family == "casadi-nlp":
        from . import casadi_nlp

        return casadi_nlp.solve(plugin, prog, settings, session)
    from . import casadi_conic

    return casadi_conic.solve(plugin, prog, settings, session)


#: the largest program (variables plus constraint rows, ``n + m``) whose iteration-limit stop is classified by
#: the LP checks: a limit status is to return close to its budget.  A time limit is never classified (its budget
#: is spent).  (The LPs took seconds to minutes before their form was fixed: the LQ QP of tests/laws/lqg at
#: T = 400, n + m = 11224, 26 s; see docs/benchmarks.md, "Classification of failures".)
CLASSIFY_MAX_SIZE = 2000

#: the largest program whose failure the LP checks classify at all, however it failed: beyond it only a
#: solver's own certificate, checked by us (:mod:`qpcontrol.solvers.certificates`), classifies it.  Each LP
#: also stops at HiGHS' own time limit (:data:`qpcontrol.solvers.classify.LP_TIME_LIMIT`, shared).  Both LPs
#: on the LQ QP of tests/laws/lqg (a shared 2-core machine, load 3-4): 1.6-4.8 s at n + m = 84 k, 2.8-6.2 s at
#: 168 k, 7.5 s at 336 k, and at 672 k the ray LP stopped at the time limit (docs/benchmarks.md); the
#: memory grows with them (1.9 GB resident at 672 k, the QP and its OSQP solve included).
CLASSIFY_LP_MAX_SIZE = 200_000


#: the settings by which a backend is given a time limit in seconds (OSQP, Clarabel, HiGHS; SCS)
_TIME_LIMIT_SETTINGS = ("time_limit", "time_limit_secs")


def _lp_budget(settings: dict[str, Any], raw: RawResult) -> tuple[float, str]:
    """Seconds the LP checks may take: ``LP_TIME_LIMIT``, or less if the solve had a time limit (what it left).

    Returns the seconds and, if the solve's own limit decided them, the words saying so.
    """
    from .classify import LP_TIME_LIMIT

    limits = [float(v) for k, v in settings.items() if k in _TIME_LIMIT_SETTINGS
              and isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v > 0]
    if not limits:
        return LP_TIME_LIMIT, ""
    left = min(limits) - raw.setup_time - raw.solve_time
    if left >= LP_TIME_LIMIT:
        return LP_TIME_LIMIT, ""
    return max(left, 0.0), f" (what the solve's time limit of {min(limits):g} s left)"


def _not_classified(fallback: Status, raw: RawResult, why: str, said: str, ray: str | None) -> tuple[Status, str]:
    """``fallback``, or ``SOLVER_ERROR`` for a backend's infeasible/unbounded claim we could not verify."""
    if ray is not None:
        why = (f"{ray} is a ray of descent (checked by us), but a ray proves unboundedness only beside a feasible "
               f"point, and {why}")
    if raw.status in ("infeasible", "unbounded"):
        return Status.SOLVER_ERROR, f"{said}: not verified, so not reported as {raw.status}: {why}"
    return fallback, f"not classified as infeasible or unbounded: {why}; {said}"


def _classify_failure(prog: Any, raw: RawResult, fallback: Status,
                      budget: tuple[float, str] | None = None) -> tuple[Status, str]:
    """Infeasible or unbounded if a certificate proves it (whatever the solver said); ``fallback`` otherwise.

    The proof is first the backend's own certificate, checked by us at any size (a Farkas vector ``y``; a ray
    ``x`` beside a feasible point, the backend's or the origin: :mod:`qpcontrol.solvers.certificates`), then
    two HiGHS LPs (:mod:`qpcontrol.solvers.classify`) sharing :data:`~qpcontrol.solvers.classify.LP_TIME_LIMIT`
    seconds (HiGHS' own time limit), for programs up to :data:`CLASSIFY_LP_MAX_SIZE`.  A stop at a limit
    returns within its budget: ``TIME_LIMIT`` runs no LP, ``MAX_ITER`` only up to :data:`CLASSIFY_MAX_SIZE`.
    A backend's infeasible or unbounded claim that nothing verifies is ``SOLVER_ERROR``; the message says
    what was not classified and why.  ``budget``: the LPs' seconds and why (:func:`_lp_budget`; by default
    ``LP_TIME_LIMIT``).
    """
    from . import certificates, classify

    said = f"solver said {raw.status!r} (raw {raw.raw_status!r})"
    if raw.message:
        said = f"{raw.message}; {said}"
    if prog.is_nonlinear:
        return fallback, said
    cert = certificates.infeasibility_certificate(prog, raw)
    if cert is not None:
        radius = "" if cert.r1 == 0.0 else f"; no feasible point within |x|_inf < {cert.radius:.3g}"
        return Status.INFEASIBLE, (f"no point satisfies the constraints: {cert.source} is a Farkas certificate "
                                   f"(support value {cert.sigma:.3g} < 0; checked by us, exact for data within a "
                                   f"relative {CERTIFICATE_RTOL:g} of C's entries{radius}); {said}")
    ray = certificates.ray_certificate(prog, raw)
    point = None if ray is None else certificates.feasible_point(prog, raw)
    if point is not None:
        return Status.UNBOUNDED, (f"the objective decreases without bound along a feasible ray: {ray} is a ray of "
                                  f"descent and {point} is a feasible point (both checked by us); {said}")
    size = prog.n + prog.m
    if fallback == Status.TIME_LIMIT:
        return _not_classified(fallback, raw, "no LP check runs after a time limit", said, ray)
    if fallback == Status.MAX_ITER and size > CLASSIFY_MAX_SIZE:
        return _not_classified(fallback, raw, f"the LP checks run after an iteration limit only up to "
                               f"{CLASSIFY_MAX_SIZE} variables plus rows, and this program has {size}", said, ray)
    if size > CLASSIFY_LP_MAX_SIZE:
        return _not_classified(fallback, raw, f"the LP checks run only up to {CLASSIFY_LP_MAX_SIZE} variables "
                               f"plus rows, and this program has {size}", said, ray)
    seconds, why = budget if budget is not None else (classify.LP_TIME_LIMIT, "")
    if seconds <= 0.0:
        return _not_classified(fallback, raw, f"no time is left for the LP checks{why}", said, ray)
    undecided = (f"did not decide (HiGHS stopped at its tolerances, or the {seconds:.3g} s the LP checks share{why} "
                 "ran out)")
    start = time.perf_counter()
    feasible = classify.is_feasible(prog, time_limit=seconds)
    if feasible is False:
        return Status.INFEASIBLE, f"no point satisfies the constraints (LP feasibility check); {said}"
    if feasible is None:
        return _not_classified(fallback, raw, f"the LP feasibility check {undecided}", said, ray)
    if ray is not None:
        return Status.UNBOUNDED, (f"the objective decreases without bound along a feasible ray: {ray} is a ray of "
                                  f"descent (checked by us) and the LP feasibility check found a feasible point; {said}")
    left = seconds - (time.perf_counter() - start)
    descent = classify.has_descent_ray(prog, time_limit=left) if left > 0.0 else None
    if descent:
        return Status.UNBOUNDED, f"the objective decreases without bound along a feasible ray (LP check); {said}"
    if descent is None:
        return _not_classified(fallback, raw, f"the program is feasible (LP check), but the LP ray check {undecided}",
                               said, None)
    if raw.status in ("infeasible", "unbounded"):
        return Status.SOLVER_ERROR, f"{said}, but the LP checks found the problem feasible and bounded"
    return fallback, said


def _nlp_residuals(prog: NonlinearProgram, raw: RawResult) -> dict[str, float]:
    """Primal violation and Lagrangian stationarity of an NLP; gap and dual sign are not computed (NaN)."""
    g = raw.extras["nlp_g"]
    x = np.asarray(raw.x, dtype=np.float64)
    viol = max(float(np.max(np.maximum(g - prog.ubg, 0), initial=0)), float(np.max(np.maximum(prog.lbg - g, 0), initial=0)),
               float(np.max(np.maximum(x - prog.ub, 0), initial=0)), float(np.max(np.maximum(prog.lb - x, 0), initial=0)))
    stat = float(np.max(np.abs(raw.extras["nlp_stationarity"]), initial=0))
    scale_p = 1 + max(float(np.max(np.abs(g), initial=0)), float(np.max(np.abs(x), initial=0)))
    return {"primal": viol, "primal_scaled": viol / scale_p, "dual": stat,
            "dual_scaled": stat / (1 + raw.extras.get("nlp_gradient_scale", stat)),
            "gap": np.nan, "gap_scaled": np.nan, "complementarity": np.nan, "complementarity_scaled": np.nan,
            "dual_sign": np.nan, "nlp": True}


def _contradiction(prog: Any, info: SolverInfo) -> Solution | None:
    """A program whose own bounds contradict each other is infeasible: say which entries, call no solver."""
    lo, hi = prog.row_bounds()
    if not ((prog.lb > prog.ub).any() or (lo > hi).any()):  # the common case, without building messages
        return None
    bad = prog.contradictions()
    if not bad:
        return None
    return Solution(
        status=Status.INFEASIBLE, x=None, y=None, z=None, objective=np.nan,
        residuals={k: np.nan for k in RESIDUAL_KEYS}, solver=info.name, solver_version="", raw_status=None,
        iterations=0, setup_time=0.0, solve_time=0.0, program=prog,
        message="contradictory bounds: " + "; ".join(bad),
    )


def solve(
    program: QuadraticProgram | NonlinearProgram,
    solver: str,
    *,
    settings: dict[str, Any] | None = None,
    session: Any = None,
    initial: np.ndarray | None = None,
    allow_nonoptimal: bool = False,
    raise_on_failure: bool = False,
) -> Solution:
    """Solve ``program`` with backend ``solver`` and certify the answer ourselves.

    Parameters
    ----------
    program : QuadraticProgram or NonlinearProgram
        The standard form (see :mod:`qpcontrol.program`).
    solver : str
        A backend of :func:`available_solvers` (``"osqp"``, ``"clarabel"``, ``"casadi:hpipm"``, ...).
    settings : dict, optional
        The backend's own settings; they override the registry's tight defaults. Unknown names and
        invalid values raise :class:`~qpcontrol.exceptions.InputError`.
    session : Any, optional
        ``Solution.session`` of a previous solve with the same backend: reused for in-place updates
        and warm starts where the sparsity pattern is unchanged.
    initial : ndarray, optional
        Starting point for the NLP backends.
    allow_nonoptimal : bool
        Let ``Solution.value`` return the point of a non-optimal solve.
    raise_on_failure : bool
        Raise the matching :class:`~qpcontrol.exceptions.SolveError` instead of returning a non-optimal solution.

    Returns
    -------
    Solution
        ``x``, ``y``, ``z`` and ``objective`` only if optimal; the status and message otherwise.

    Raises
    ------
    SolverNotAvailable
        Unknown or uninstalled backend (before anything is done).
    SolverCapabilityError
        The backend cannot handle this problem class.
    InputError
        Unknown or invalid settings, a `program` that is not a program record, `settings` that is not a dict.
    """
    if not isinstance(program, (QuadraticProgram, NonlinearProgram)):
        raise InputError(f"`program` must be a QuadraticProgram or NonlinearProgram (QP.compile() makes one); got "
                         f"{type(program).__name__}")
    if settings is not None and not isinstance(settings, dict):
        raise InputError(f"`settings` must be a dict of the backend's settings; got {type(settings).__name__}")
    info = get_solver(solver)
    if program.is_nonlinear and not info.can("nlp"):
        nlp = [s.name for s in available_solvers("nlp")]
        raise SolverCapabilityError(
            f"solver {solver!r} solves QPs only, but this problem has casadi functions (an NLP); use one of {nlp} "
            "or qp.linearize(at=...)"
        )
    if not info.can("inequality") and program.has_inequalities:
        raise SolverCapabilityError(f"solver {solver!r} handles equality constraints only; this problem has inequalities or bounds")
    merged = merge_settings(info.defaults, settings or {})
    early = _contradiction(program, info)
    if early is not None:
        if raise_on_failure:
            early.raise_for_status()
        return early
    if initial is not None and info.family == "casadi-nlp":
        session = {**(session or {}), "x": np.asarray(initial, dtype=np.float64)}
    raw = _dispatch(info, program, merged, session)
    if info.name in REQUIRES_DEFINITE_P and raw.status == "failed" and "positive definite" in raw.message:
        _refuse_semidefinite(program, solver, raw.message)
    return _certify(program, info, raw, allow_nonoptimal, raise_on_failure, _lp_budget(merged, raw))


#: largest problem whose P is decomposed densely (eigenvalues) to explain a refusal or an inaccurate answer
EXPLAIN_MAX_N = 2000


def _eigenvalues(P: Any) -> np.ndarray | None:
    """P's eigenvalues, ascending, where a dense decomposition is cheap (``n <= EXPLAIN_MAX_N``), else ``None``."""
    n = P.shape[0]
    return np.linalg.eigvalsh(P.toarray()) if 0 < n <= EXPLAIN_MAX_N else None


def _refuse_semidefinite(program: Any, solver: str, why: str) -> None:
    """A Cholesky backend (quadprog) that failed to factor P: a capability refusal, not a solver failure.

    Tried first, not refused up front: quadprog's factorisation succeeds on many P that are singular only to
    round-off (Maros-Meszaros' HS51, HS52, GENHS28, TAME), and those answers are certified as any other.
    """
    lam = _eigenvalues(program.P)
    spectrum = "" if lam is None else f" (smallest eigenvalue {lam[0]:.3g}, largest {lam[-1]:.3g})"
    others = [s.name for s in available_solvers("semidefinite")]
    raise SolverCapabilityError(
        f"solver {solver!r} needs a positive definite P (it factors P by Cholesky) and could not factor this "
        f"one{spectrum}: {why}; use one of {others}")


def _far_from_refined(prog: QuadraticProgram, fe: float, res: dict[str, float], info: SolverInfo) -> str:
    """What was measured when a point passes the residuals but not the forward error, and what explains it.

    Conditioning explains it only if ``cond(P) * dual_scaled`` (the error the accepted residuals allow) reaches
    the tier; otherwise the solver stopped short of the optimum (an interior-point method at a degenerate bound).
    """
    tier = info.tolerance
    said = (f"solver reported optimal and our residuals pass, but x is {fe:.2e} from the exact minimiser at its "
            f"active set (one KKT refinement step), beyond the {tier.name} tier ({tier.atol:.0e} + {tier.rtol:.0e} "
            "|x|)")
    ev = _eigenvalues(prog.P)
    if ev is None:
        return said + f" (cond(P) not computed beyond {EXPLAIN_MAX_N} variables)"
    lam = np.abs(ev)
    cond = float(lam.max() / lam.min()) if lam.size and lam.min() > 0 else np.inf
    if not np.isfinite(cond):
        return said + ": P is singular (semidefinite), so cond(P) bounds nothing; the reduced Hessian at that active set does"
    if cond * res["dual_scaled"] >= tier.rtol:
        return said + f": an ill-conditioned problem (cond(P) = {cond:.2g}, so residuals of {res['dual_scaled']:.1e} " \
            "allow that error)"
    return said + (f"; cond(P) = {cond:.2g} does not explain it: the solver stopped short of the optimum (an "
                   "interior-point method at a constraint active with a zero multiplier, a degenerate optimum, "
                   "approaches it slowly)")


def _zero_scale_dual(prog: Any, res: dict[str, float], raw: RawResult, tier: Any) -> bool:
    r"""True if only the scaled dual residual fails, and every term of the gradient vanishes at the tier's scale.

    At an optimum such as :math:`x^* = 0` with :math:`q = 0` every term of :math:`Px + q + C^\top y + z` is
    round-off, so the scaled residual is round-off against round-off (~1) however accurate the point.  Each
    variable ``j`` is then held to what an error of the solver's tier in ``x`` makes of its own column of ``P``:
    :math:`|(Px)_j|`, :math:`|q_j|`, :math:`|(C^\top y)_j|` and :math:`|z_j|` are each at most
    :math:`\max_i |P_{ij}| \,(atol + rtol \|x\|_\infty)`, so the multipliers too are zero to the tier (a
    variable without curvature gets no slack at all).  The caller still requires a measured forward error
    within the tier.
    """
    if raw.y is None or raw.z is None or not accepted({**res, "dual_scaled": 0.0}):
        return False
    x, y, z = (np.asarray(v, dtype=np.float64) for v in (raw.x, raw.y, raw.z))
    if not (np.isfinite(y).all() and np.isfinite(z).all()):
        return False
    col = np.asarray(abs(sp.csc_matrix(prog.P)).max(axis=0).todense()).ravel()
    bound = col * (tier.atol + tier.rtol * float(np.max(np.abs(x), initial=0.0)))
    terms = (np.abs(prog.P @ x), np.abs(prog.q), np.abs(prog.C.T @ y), np.abs(z))
    return bool(all((t <= bound).all() for t in terms))


def _frozen(a: np.ndarray | None) -> np.ndarray | None:
    """A read-only copy: the answer cannot be edited, nor can it alias the solver's warm-start buffer."""
    if a is None:
        return None
    out = a.copy() if type(a) is np.ndarray and a.dtype == np.float64 else np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def _certify(prog: Any, info: SolverInfo, raw: RawResult, allow_nonoptimal: bool, raise_on_failure: bool,
             budget: tuple[float, str] | None = None) -> Solution:
    """Our verdict on a backend's raw result: status, residuals, and the answer only if optimal.

    ``budget``: the seconds the LP checks of a failure may take, and why (:func:`_lp_budget`).
    """
    message = raw.message
    objective = np.nan
    if raw.x is not None and raw.dense is not None and not prog.is_nonlinear:
        res, objective = raw.dense.residuals(prog, raw.x, raw.y, raw.z)
    elif raw.x is not None and raw.residuals is not None:
        res = dict(raw.residuals)
    elif raw.x is not None:
        res = _nlp_residuals(prog, raw) if prog.is_nonlinear else residuals(prog, raw.x, raw.y, raw.z)
    else:
        res = {k: np.nan for k in RESIDUAL_KEYS}
    if raw.status == "max_iter" and info.name in CERTIFY_MAX_ITER and raw.x is not None and accepted(res, SOLVER_EPS):
        raw.status = "optimal"
        message = "iteration limit reached, but our KKT residuals certify the point optimal"
    fe = np.nan
    passed = accepted(res)
    if raw.status == "optimal" and raw.x is not None and not prog.is_nonlinear:
        if passed:
            fe = forward_error(prog, raw.x, raw.y, raw.z)  # the error in x (solution.py)
        elif _zero_scale_dual(prog, res, raw, info.tolerance):
            fe = forward_error(prog, raw.x, raw.y, raw.z)
            passed = not np.isnan(fe)  # certified only by a measured forward error within the tier (below)
    if raw.status == "optimal" and raw.x is not None and passed and within_tier(fe, raw.x, info.tolerance):
        status = Status.OPTIMAL
    elif raw.status == "optimal" and raw.x is not None and passed:
        raw.message = (message + "; " if message else "") + _far_from_refined(prog, fe, res, info)
        status, message = Status.INACCURATE, raw.message
    elif raw.status in ("optimal", "inaccurate"):
        raw.message = (message + "; " if message else "") + (
            f"solver reported {raw.status} but our residual check failed: "
            f"primal {res['primal']:.2e}, dual {res['dual']:.2e}, gap {res['gap']:.2e} (scaled "
            f"{res['primal_scaled']:.1e}/{res['dual_scaled']:.1e}/{res['gap_scaled']:.1e})"
        )
        status, message = _classify_failure(prog, raw, Status.INACCURATE, budget)
    elif raw.status == "max_iter":
        status, message = _classify_failure(prog, raw, Status.MAX_ITER, budget)
    elif raw.status == "time_limit":
        status, message = _classify_failure(prog, raw, Status.TIME_LIMIT, budget)
    else:
        status, message = _classify_failure(prog, raw, Status.SOLVER_ERROR, budget)
    optimal = status == Status.OPTIMAL
    extras = dict(raw.extras)
    if not np.isnan(fe):
        extras["forward_error"] = fe
    session = raw.session
    if not optimal:
        extras["raw_point"] = (raw.x, raw.y, raw.z)
        if isinstance(session, dict):  # never warm-start the next solve from a failed point
            session = {**session, "x": None, "y": None, "z": None, "lam_g": None, "lam_x": None}
    if not optimal:
        objective = np.nan
    elif prog.is_nonlinear:
        objective = float(raw.extras.get("nlp_objective", np.nan))
    elif raw.dense is None:
        objective = raw.objective if raw.residuals is not None and raw.objective is not None else prog.objective(raw.x)
    sol = Solution(
        status=status, x=_frozen(raw.x) if optimal else None, y=_frozen(raw.y) if optimal else None,
        z=_frozen(raw.z) if optimal else None,
        objective=objective, residuals=res, solver=info.name, solver_version=raw.version, raw_status=raw.raw_status,
        iterations=raw.iterations, setup_time=raw.setup_time, solve_time=raw.solve_time, program=prog,
        message=message, allow_nonoptimal=allow_nonoptimal, extras=extras, session=session,
    )
    if raise_on_failure:
        sol.raise_for_status()
    return sol

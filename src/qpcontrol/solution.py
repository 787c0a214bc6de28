r"""Solutions with optimality certificates computed by us, never taken from the solver.

For the standard form of :mod:`qpcontrol.program` and a returned point
``(x, y, z)``:

* primal residual :math:`r_p = \max(\|(Cx-u)_+\|_\infty, \|(l-Cx)_+\|_\infty,
  \|(x-ub)_+\|_\infty, \|(lb-x)_+\|_\infty)`;
* dual residual :math:`r_d = \|Px + q + C^\top y + z\|_\infty`;
* duality gap :math:`r_g = |x^\top P x + q^\top x + u^\top y_+ - l^\top y_- + ub^\top z_+ - lb^\top z_-|`
  (finite sides only);
* complementarity: the largest product of a multiplier and the slack of the side it pushes against;
* dual sign violation: the largest multiplier pushing against an infinite side.

A solver's "optimal" is accepted only if each residual, divided by its scale,
is at most :data:`~qpcontrol.tolerances.ACCEPT_RTOL`; otherwise the status
becomes ``inaccurate``.  The scale is the largest magnitude among the terms
the residual sums (``|Cx|``, ``|x|`` and the finite sides for the primal
residual; ``|Px|``, ``|q|``, ``|C'y|``, ``|z|``, and ``|P| |x|``, ``|C| |y|``
where the products cancel, for the dual and for the sign check), with no
``1 +``: a problem whose data are all tiny (a weight of 1e-6)
is judged as strictly as the same problem at unit scale.  Where the objective's terms
(``|Px|``, ``|q|``, ``|P| |x|``) are all exactly zero (a feasibility problem) the dual scale is at
least 1: the multipliers should vanish, and their round-off is not divided by itself.  Only the gap keeps
``1 +`` its terms: at an optimum whose objective is about 0 an interior-point
method's complementarity is an absolute ~1e-11, and a relative gap would
reject it.  Complementarity is scaled by the dual scale times the primal scale,
which is scale-free: with the dual residual it rejects a wrong point on
small-scale data (an active bound left a little inside, say).

**Forward error** (:func:`forward_error`, ``Solution.forward_error``).  Small residuals do not make
``x`` accurate on an ill-conditioned problem: the error in ``x`` is about the dual residual divided
by the smallest eigenvalue of :math:`P` on the null space of the active constraints.  The
certificate estimates it by one refinement step of the KKT system at the solver's active set
:math:`\mathcal A` (equality rows, and each side whose multiplier, relative to the dual scale,
exceeds its slack, relative to the primal scale): with the active rows :math:`A x = b`, an
orthonormal basis :math:`(Y\ Z)` from the SVD of :math:`A` (:math:`Z` spans its null space) and
the reduced Hessian :math:`H = Z^\top P Z`,

.. math::
    \delta_Y = A^+ (b - Ax), \qquad \delta_Z = -H^{-1} Z^\top (P(x + \delta_Y) + q), \qquad
    \delta x = \delta_Y + Z\delta_Z,

the step to the exact minimiser of the QP with :math:`\mathcal A` as equalities — which is the
optimum itself when :math:`\mathcal A` is its active set.  That is checked: the refined point must
keep the other sides and its multipliers must push the right way (to :data:`~qpcontrol.tolerances.ACCEPT_RTOL`),
else the set is corrected as a primal active-set method would, a few times (an interior-point or ADMM
answer far from a bound it should touch).  So :math:`\|\delta x\|_\infty` estimates
:math:`\|x - x^*\|_\infty` (in the tests it equals the true error to three digits), and :math:`\|\delta_Z\| \le \|Z^\top r_d\| / \lambda_{\min}(H)`.
It is computed where :math:`H` is positive definite (:math:`\lambda_{\min}(H) > `
:data:`~qpcontrol.tolerances.PSD_RTOL` :math:`\|P\|`) and the program has at most
:data:`FORWARD_ERROR_MAX_N` variables (else NaN: no bound, not used).  A solver's ``optimal`` is
then accepted only if also :math:`\|\delta x\|_\infty \le` ``atol + rtol * ||x||_inf`` of the
solver's tolerance tier (:func:`~qpcontrol.solvers.solver_tolerance`), the test its answers are
compared by; otherwise the status is ``inaccurate``.

For a :class:`~qpcontrol.program.NonlinearProgram` only the
primal residual and the stationarity of the Lagrangian are measured; the gap
and the dual-sign check are reported as NaN ("not computed").

A :class:`Solution` is a snapshot of its solve: a point, its certificates
and, when it came from the modelling DSL, an evaluator bound to the
parameter values of that solve.  When the solve did not end at a verified
optimum, nothing that looks like an answer comes with it: ``x``, ``y``,
``z`` are ``None`` and ``objective`` is NaN (unless the caller asked for the
point with ``allow_nonoptimal=True``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Callable

import numpy as np

from ._arith import vdot
from ._norms import largest
from .exceptions import InfeasibleProblem, InputError, SolveError, SolverFailed, UnboundedProblem
from .program import NonlinearProgram, QuadraticProgram
from .tolerances import ACCEPT_RTOL, PSD_RTOL, Tolerance

_FLOOR = float(np.finfo(np.float64).tiny)
_EPS = float(np.finfo(np.float64).eps)

__all__ = ["Status", "Solution", "residuals", "certificate", "accepted", "RESIDUAL_KEYS", "forward_error",
           "within_tier", "FORWARD_ERROR_MAX_N"]

#: programs with more variables get no forward-error estimate (NaN): it costs dense O(n^3) linear algebra.
FORWARD_ERROR_MAX_N = 400

#: the keys of ``Solution.residuals``.
RESIDUAL_KEYS = ("primal", "primal_scaled", "dual", "dual_scaled", "gap", "gap_scaled", "complementarity",
                 "complementarity_scaled", "dual_sign")
#: the attributes a :meth:`Solution.deferred` computes when one of them is first read
DEFERRED = frozenset({"program", "residuals", "y", "z", "extras"})
#: the residuals that decide acceptance (:func:`accepted`): each at most the tolerance
ACCEPTED_KEYS = ("primal_scaled", "dual_scaled", "gap_scaled", "complementarity_scaled", "dual_sign")


class Status(str, Enum):
    """Outcome of a solve (compares equal to its string value).

    ``MAX_ITER`` and ``TIME_LIMIT`` are the two limits the caller set (an iteration count, a time budget),
    kept apart from a numerical failure (``SOLVER_ERROR``) and from an answer our certificate rejected
    (``INACCURATE``).
    """

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    TIME_LIMIT = "time_limit"
    SOLVER_ERROR = "solver_error"

    def __str__(self) -> str:
        return self.value


def _amax(v: np.ndarray) -> float:
    """The largest magnitude of an array's entries (0 for an empty one)."""
    return float(np.abs(v).max()) if v.size else 0.0


#: below this length a mask's test costs more than the copy it would save (:class:`NumpyOps`)
_LONG = 1024


class NumpyOps:
    """The array operations of :func:`residual_terms` on numpy arrays (one of two implementations, see below)."""

    finite = staticmethod(np.isfinite)
    cat = staticmethod(lambda a, b: np.concatenate((a, b)))
    # v where mask, else 0 (and the reverse); a long block whose sides are all finite (equality rows) keeps v itself
    keep = staticmethod(lambda mask, v: v if mask.size > _LONG and mask.all() else np.where(mask, v, 0.0))
    drop = staticmethod(lambda mask, v: np.zeros_like(v) if mask.size > _LONG and mask.all() else np.where(mask, 0.0, v))
    maximum = staticmethod(np.maximum)
    amax = staticmethod(_amax)
    vmax = staticmethod(lambda v: float(v.max()))
    norm = staticmethod(largest)  # remembered for read-only matrices (qpcontrol._norms)
    total = staticmethod(lambda v: float(v.sum()))
    dot = staticmethod(vdot)  # not BLAS's threaded ddot (qpcontrol._arith)
    fabs = staticmethod(abs)

    # no side is finite (no side is NaN, a +inf lower or a -inf upper one: the program record refuses them)
    free = staticmethod(lambda lo, hi: bool(lo.size) and float(lo.max()) == -np.inf and float(hi.min()) == np.inf)

    @staticmethod
    def max(*values: Any) -> Any:
        return max(values)


def _block(ops: Any, act: Any, lo: Any, hi: Any, mult: Any) -> list[Any]:
    """``[violation, primal scale]`` (+ ``[sides' sum, sides' scale, sign, complementarity]``) of a block of the stack."""
    fl, fu = ops.finite(lo), ops.finite(hi)
    lo_f, hi_f = ops.keep(fl, lo), ops.keep(fu, hi)
    parts = [ops.max(ops.vmax(act - hi), ops.vmax(lo - act)), ops.max(ops.amax(act), ops.amax(lo_f), ops.amax(hi_f))]
    if mult is None:
        return parts
    plus, minus = ops.maximum(mult, 0.0), ops.maximum(-mult, 0.0)
    # u'y+ - l'y- (ub'z+ - lb'z-) over the finite sides; a multiplier pushing on an infinite side is a violation
    up_terms, down_terms = hi_f * plus, -lo_f * minus
    # each multiplier times the slack of the side it pushes against
    slack_up = ops.keep(fu, ops.maximum(hi_f - act, 0.0))
    slack_down = ops.keep(fl, ops.maximum(act - lo_f, 0.0))
    return parts + [ops.total(up_terms) + ops.total(down_terms), ops.max(ops.amax(up_terms), ops.amax(down_terms)),
                    ops.max(ops.vmax(ops.drop(fu, plus)), ops.vmax(ops.drop(fl, minus))),
                    ops.vmax(ops.maximum(plus * slack_up, minus * slack_down))]


def _free_block(ops: Any, act: Any, mult: Any) -> list[Any] | None:
    """:func:`_block` of columns with no finite bound, from ``x`` and ``z`` alone (``None`` if ``x`` is not finite)."""
    # act - hi = lo - act = -inf; no finite side: no side's value, product or slack; every z pushes on an infinite side
    scale = ops.amax(act)
    if not np.isfinite(scale):
        return None
    return [-np.inf, scale] + ([] if mult is None else [0.0, 0.0, ops.amax(mult), 0.0])


def residual_terms(ops: Any, P: Any, q: Any, C: Any, l: Any, u: Any, lb: Any, ub: Any, x: Any, y: Any, z: Any
                   ) -> tuple[list[Any], list[Any] | None]:
    """The certificate's definition, once, for numpy arrays (:class:`NumpyOps`) or CasADi symbols.

    Returns ``(primal, dual)``: ``[primal, primal_scaled]`` and, when ``y`` and ``z`` are given, the
    other seven entries of :data:`RESIDUAL_KEYS` in order (else ``None``).  A control loop's compiled
    verdict (:mod:`qpcontrol.loop.certificate`) evaluates this same function on CasADi symbols, so the
    two cannot drift apart; the tests compare them on random programs.  The stack is one block
    (:func:`_block`), or, where ``ops.free(lb, ub)`` says no column is bounded (numpy's), the rows and then
    the columns from ``x`` and ``z`` alone (:func:`_free_block`).
    """
    return _terms(ops, P, q, C, l, u, lb, ub, x, y, z)[:2]


def _terms(ops: Any, P: Any, q: Any, C: Any, l: Any, u: Any, lb: Any, ub: Any, x: Any, y: Any, z: Any
           ) -> tuple[list[Any], list[Any] | None, tuple[Any, Any] | None]:
    """:func:`residual_terms` and, with the multipliers, the products ``(x'Px, q'x)`` it took (else ``None``)."""
    dual_given = y is not None and z is not None
    Cx = C @ x
    parts = None
    free = getattr(ops, "free", None)
    if free is not None and free(lb, ub):
        columns = _free_block(ops, x, z if dual_given else None)
        if columns is not None:
            parts = ([_block(ops, Cx, l, u, y if dual_given else None)] if l.shape[0] else []) + [columns]
    if parts is None:
        parts = [_block(ops, ops.cat(Cx, x), ops.cat(l, lb), ops.cat(u, ub), ops.cat(y, z) if dual_given else None)]
    rp = ops.max(*[p[0] for p in parts], 0.0)
    p_scale = ops.max(*[p[1] for p in parts], _FLOOR)
    primal = [rp, rp / p_scale]
    if not dual_given:
        return primal, None, None
    Px = P @ x
    Cty = C.T @ y
    rd = ops.amax(Px + q + Cty + z)
    sides_sum = parts[0][2] if len(parts) == 1 else parts[0][2] + parts[1][2]
    sides_scale = ops.max(*[p[3] for p in parts])
    sign = ops.max(*[p[4] for p in parts])
    xPx, qx = ops.dot(x, Px), ops.dot(q, x)
    gap = ops.fabs(xPx + qx + sides_sum)
    compl = ops.max(*[p[5] for p in parts])
    # the products' terms, or the magnitudes of their factors where the products cancel to ~0
    obj_scale = ops.max(ops.amax(Px), ops.amax(q), ops.norm(P) * ops.amax(x))
    # an objective identically zero at x (a feasibility problem, a zero weight) has no scale: the multipliers
    # should be 0, and their round-off (1e-14, or 1e-308) is measured at unit scale, not against itself
    d_scale = ops.max(obj_scale, ops.amax(Cty), ops.amax(z), ops.norm(C) * ops.amax(y),
                      (obj_scale == 0.0) * 1.0, _FLOOR)
    # 1 + the gap's terms: at an optimum whose objective is ~0 the gap is round-off or an interior-point
    # method's complementarity (absolute ~1e-11) against terms of that size, and no relative scale is
    # meaningful; on small-scale data the dual residual is what rejects a wrong point.  Complementarity:
    # each multiplier times its slack, against the gradient's scale times the point's scale (scale-free)
    dual = [rd, rd / d_scale, gap, gap / (1.0 + ops.max(ops.fabs(xPx), ops.fabs(qx), sides_scale)),
            compl, compl / ops.max(d_scale * p_scale, _FLOOR), sign / d_scale]
    return primal, dual, (xPx, qx)


def residuals(prog: QuadraticProgram, x: np.ndarray, y: np.ndarray | None, z: np.ndarray | None,
              P: Any = None, C: Any = None) -> dict[str, float]:
    """Primal/dual residuals, duality gap, complementarity and their scaled forms (see the module docstring).

    ``P`` and ``C`` may be given as dense copies of ``prog.P`` and ``prog.C`` (a small program's products
    cost less dense); the definition is the same.  Rows and bounds are treated as one stack:
    activities ``(Cx, x)``, sides ``(l, lb)`` and ``(u, ub)``, multipliers ``(y, z)``.
    """
    return _measured(prog, x, y, z, P, C)[0]


def _measured(prog: QuadraticProgram, x: np.ndarray, y: np.ndarray | None, z: np.ndarray | None, P: Any, C: Any
              ) -> tuple[dict[str, float], tuple[float, float] | None]:
    P = prog.P if P is None else P
    C = prog.C if C is None else C
    finite = y is not None and z is not None and bool(np.all(np.isfinite(y)) and np.all(np.isfinite(z)))
    primal, dual, products = _terms(NumpyOps, P, prog.q, C, prog.l, prog.u, prog.lb, prog.ub, x,
                                    y if finite else None, z if finite else None)
    return dict(zip(RESIDUAL_KEYS, primal + (dual if dual is not None else [np.inf] * 7))), products


def certificate(prog: QuadraticProgram, x: np.ndarray, y: np.ndarray | None, z: np.ndarray | None,
                P: Any = None, C: Any = None) -> tuple[dict[str, float], float]:
    r""":func:`residuals` and the objective :math:`\tfrac12 x^\top Px + q^\top x + r` from the same products."""
    res, products = _measured(prog, x, y, z, P, C)
    return res, prog.objective(x) if products is None else 0.5 * products[0] + products[1] + prog.r


def accepted(res: dict[str, float], rtol: float = ACCEPT_RTOL) -> bool:
    """True if every measured scaled residual (and the dual sign violation, scaled) is at most ``rtol``.

    Entries reported as NaN are those not computed for the program kind (the
    gap and the dual sign of an NLP); every other entry must be measured.
    """
    def ok(key: str) -> bool:
        v = res[key]
        return bool(v <= rtol) or bool(np.isnan(v) and key in ("gap_scaled", "complementarity_scaled", "dual_sign")
                                       and res.get("nlp", False))

    return all(ok(key) for key in ACCEPTED_KEYS)


def _dense(a: Any) -> np.ndarray:
    return a.toarray() if hasattr(a, "toarray") else np.asarray(a, dtype=np.float64)


def _initial_set(prog: QuadraticProgram, x: np.ndarray, y: np.ndarray, z: np.ndarray, act: np.ndarray,
                 lo: np.ndarray, hi: np.ndarray, P: np.ndarray, C: np.ndarray) -> tuple[dict[int, int], float]:
    """The solver's active set (module docstring) as ``{row of the stack (C; I): side}`` (+1 upper, -1 lower)."""
    mult = np.concatenate((y, z))
    p_scale = max(_amax(act), _amax(lo[np.isfinite(lo)]), _amax(hi[np.isfinite(hi)]), _FLOOR)
    obj_scale = max(_amax(P @ x), _amax(prog.q), _amax(P) * _amax(x))
    d_scale = max(obj_scale, _amax(C.T @ y), _amax(z), (obj_scale == 0.0) * 1.0, _FLOOR)  # as residual_terms
    fu, fl = np.isfinite(hi), np.isfinite(lo)  # x is finite: an infinite side's slack is inf, never active
    up = fu & (np.maximum(mult, 0.0) * p_scale > np.abs(hi - act) * d_scale)
    down = fl & (np.maximum(-mult, 0.0) * p_scale > np.abs(act - lo) * d_scale)
    up |= fl & (lo == hi)
    down &= ~up
    return {int(i): (1 if up[i] else -1) for i in np.flatnonzero(up | down)}, p_scale


def _step(x: np.ndarray, P: np.ndarray, q: np.ndarray, S: np.ndarray, lo: np.ndarray, hi: np.ndarray,
          active: dict[int, int]) -> tuple[np.ndarray, np.ndarray, list[int]] | None:
    """The step to the minimiser with ``active`` as equalities, its multipliers; ``None`` if that is not unique."""
    rows = sorted(active)
    n = x.size
    if rows:
        A = S[rows]
        b = np.array([hi[i] if active[i] > 0 else lo[i] for i in rows])
        U, sv, Vt = np.linalg.svd(A)
        r = int(np.sum(sv > max(A.shape) * _EPS * sv[0])) if sv[0] > 0 else 0
        dY = Vt[:r].T @ ((U[:, :r].T @ (b - A @ x)) / sv[:r])  # A^+ (b - A x)
        Z = Vt[r:].T
    else:
        r, dY, Z = 0, np.zeros(n), np.eye(n)
    dx = dY
    if Z.shape[1]:
        H = Z.T @ P @ Z
        lam, V = np.linalg.eigh(0.5 * (H + H.T))
        if not lam[0] > PSD_RTOL * max(_amax(P), _FLOOR):
            return None  # P is not positive definite on the null space: the residuals bound nothing
        dx = dY - Z @ (V @ ((V.T @ (Z.T @ (P @ (x + dY) + q))) / lam))
    mult = np.zeros(len(rows))
    if r:
        mult = -(U[:, :r] @ ((Vt[:r] @ (P @ (x + dx) + q)) / sv[:r]))  # A' mult = -grad, least squares
    return dx, mult, rows


def forward_error(prog: Any, x: np.ndarray | None, y: np.ndarray | None, z: np.ndarray | None,
                  P: Any = None, C: Any = None) -> float:
    r"""An estimate of :math:`\|x - x^*\|_\infty`: the refinement step of the KKT system at the active set.

    See the module docstring.  The step is taken at the solver's active set and accepted only where the
    refined point is a verified optimum (the other sides kept, the multipliers pushing the right way, both
    to :data:`~qpcontrol.tolerances.ACCEPT_RTOL`); otherwise the set is corrected as a primal active-set
    method would (the most violated side added, or the side of the most wrong-signed multiplier dropped),
    at most ``n + 2`` times.  NaN where it does not apply: an NLP, no point or multipliers, more than
    :data:`FORWARD_ERROR_MAX_N` variables, non-finite data, a reduced Hessian that is not positive definite
    (then the error in ``x`` is not bounded by the residuals at all), or no verified set.
    """
    if (not isinstance(prog, QuadraticProgram) or x is None or y is None or z is None or prog.n > FORWARD_ERROR_MAX_N
            or not (np.isfinite(x).all() and np.isfinite(y).all() and np.isfinite(z).all())):
        return float("nan")
    Pd, Cd = _dense(prog.P if P is None else P), _dense(prog.C if C is None else C)
    x = np.asarray(x, dtype=np.float64)
    S = np.vstack((Cd, np.eye(prog.n)))
    lo, hi = np.concatenate((prog.l, prog.lb)), np.concatenate((prog.u, prog.ub))
    act = S @ x
    active, p_scale = _initial_set(prog, x, np.asarray(y, dtype=np.float64), np.asarray(z, dtype=np.float64),
                                   act, lo, hi, Pd, Cd)
    fixed = np.isfinite(lo) & (lo == hi)
    for _ in range(prog.n + 3):
        step = _step(x, Pd, prog.q, S, lo, hi, active)
        if step is None:
            return float("nan")
        dx, mult, rows = step
        if not np.isfinite(dx).all():
            return float("nan")
        ar = S @ (x + dx)
        viol = np.maximum(ar - hi, lo - ar)
        viol[rows] = -np.inf
        worst = int(np.argmax(viol)) if viol.size else -1
        if worst >= 0 and viol[worst] > ACCEPT_RTOL * p_scale:
            active[worst] = 1 if ar[worst] > hi[worst] else -1
            continue
        grad_scale = max(_amax(Pd @ (x + dx) + prog.q), _FLOOR)
        wrong = [(active[i] * m, i) for i, m in zip(rows, mult) if not fixed[i]]
        bad = min(wrong) if wrong else (0.0, -1)
        if bad[0] < -ACCEPT_RTOL * grad_scale:
            del active[bad[1]]
            continue
        return _amax(dx)
    return float("nan")


def within_tier(fe: float, x: np.ndarray, tier: Tolerance) -> bool:
    """True unless the forward error ``fe`` is measured and exceeds ``tier.atol + tier.rtol * ||x||_inf``."""
    return bool(np.isnan(fe) or fe <= tier.atol + tier.rtol * _amax(np.asarray(x)))


@dataclass(eq=False)
class Solution:
    """The outcome of a solve (:func:`qpcontrol.solvers.solve` or :meth:`qpcontrol.QP.solve`).

    Solutions compare by identity (``eq=False``): a field-wise ``==`` over arrays has no single truth value,
    and two solves that agree are still two answers; ``sol in answers`` and sets of solutions work.

    Attributes
    ----------
    status : Status
        ``optimal`` only if the solver said so *and* our residuals agree.
    x : ndarray or None
        The flat primal point; ``None`` unless optimal.  The point a failed solve returned is kept for
        diagnosis only, and read with ``value(expr, allow_nonoptimal=True)``.
    y, z : ndarray or None
        Multipliers of the rows and of the bounds (program convention); ``None`` like ``x``.
    objective : float
        Value of the user's objective at ``x``, constants included; NaN unless ``x`` is given.
    residuals : dict
        ``primal``, ``dual``, ``gap``, ``dual_sign`` and the ``*_scaled`` forms, measured by us at the
        returned point (diagnostics, also for a failed solve; NaN where not computed or no point came back).
    solver, solver_version : str
    raw_status : Any
        The solver's own status, unchanged.
    iterations : int or None
    setup_time, solve_time : float
        Seconds spent converting/setting up and in the solver's solve call.
    message : str
        Why the status is what it is, when not optimal.
    program : QuadraticProgram or NonlinearProgram
        What was solved.
    path : str
        Which path answered (``"general"``, ``"loop:daqp:compiled"``, ``"general:fallback(max_iter)"``, ...).
    """

    status: Status
    x: np.ndarray | None
    y: np.ndarray | None
    z: np.ndarray | None
    objective: float
    residuals: dict[str, float]
    solver: str
    solver_version: str
    raw_status: Any
    iterations: int | None
    setup_time: float
    solve_time: float
    program: QuadraticProgram | NonlinearProgram = field(repr=False)
    message: str = ""
    allow_nonoptimal: bool = False
    extras: dict[str, Any] = field(default_factory=dict, repr=False)
    #: the solver's state for a warm-started re-solve (not part of the answer).
    session: Any = field(default=None, repr=False, compare=False)
    #: ``(x, expr) -> value``, set by the modelling DSL, bound to this solve's parameter values.
    evaluator: Callable[[np.ndarray, Any], Any] | None = field(default=None, repr=False, compare=False)
    # which path answered (documented with the other attributes above): "general" (solvers.solve, QP.solve),
    # "loop:<solver>:compiled" / "loop:<solver>:interpreted" (ControlLoop), or "general:fallback(<reason>)"
    path: str = field(default="general", compare=False)

    @classmethod
    def deferred(cls, fields: dict[str, Any], later: tuple[Any, ...]) -> Solution:
        """A solution whose attributes :data:`DEFERRED` are computed when one of them is first read.

        ``fields`` (a new dict, which becomes the solution's) are the other attributes; ``later = (f, *args)``
        gives the deferred ones as the dict ``f(*args)``.  A control loop (:mod:`qpcontrol.loop`) answers a
        step this way, without building the program record a loop does not read.
        """
        sol = object.__new__(cls)
        fields["_deferred"] = later
        sol.__dict__ = fields  # the caller's dict, made for this solution
        return sol

    def __getattr__(self, name: str) -> Any:
        # reached only for an attribute that is not set: one computed late (Solution.deferred)
        later = self.__dict__.get("_deferred") if name in DEFERRED else None
        if later is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")
        self.__dict__.update(later[0](*later[1:]))
        del self.__dict__["_deferred"]
        return self.__dict__[name]

    def __getstate__(self) -> dict[str, Any]:
        """Pickle the answer, not the solver: everything but ``session`` (set to ``None``).

        The solver session is process-local state (OSQP's solver object holds a module; a CasADi
        HPIPM function serialises but cannot be read back) and only serves a warm-started re-solve.
        The evaluator (the DSL's ``sol[x]``) and each ``extras`` entry are kept if they pickle, and
        dropped otherwise (``sol[x]`` then raises :class:`~qpcontrol.exceptions.InputError`; the
        names of dropped extras are listed in ``extras["unpicklable"]``).
        """
        import pickle

        def picklable(obj: Any) -> bool:
            try:
                pickle.dumps(obj)
            except Exception:  # any failure of a third-party object's pickling means "leave it out"
                return False
            return True

        self.program  # noqa: B018 - deferred attributes are computed before the state is taken
        state = self.__dict__.copy()
        state["session"] = None
        if self.evaluator is not None and not picklable(self.evaluator):
            state["evaluator"] = None
        extras = {k: v for k, v in self.extras.items() if picklable(v)}
        if len(extras) < len(self.extras):
            extras["unpicklable"] = sorted(set(self.extras) - set(extras))
        state["extras"] = extras
        return state

    @property
    def forward_error(self) -> float:
        r"""The certificate's estimate of :math:`\|x - x^*\|_\infty` (absolute, in the units of ``x``).

        One refinement step of the KKT system at the solver's active set (module docstring), measured for a
        QP whose solver reported optimal and passed the residual check; NaN where it was not computed (an
        NLP, a failed solve, a reduced Hessian that is not positive definite, a program over
        :data:`FORWARD_ERROR_MAX_N` variables); a control loop's answers carry it too (:mod:`qpcontrol.loop`).
        """
        return float(self.extras.get("forward_error", float("nan")))

    @property
    def is_optimal(self) -> bool:
        """True if the status is ``optimal``."""
        return self.status == Status.OPTIMAL

    @property
    def wall_time(self) -> float:
        """Setup plus solve time in seconds."""
        return self.setup_time + self.solve_time

    def raise_for_status(self) -> Solution:
        """Return ``self`` if optimal; raise the matching :class:`SolveError` subclass otherwise.

        Raises
        ------
        InfeasibleProblem, UnboundedProblem, SolverFailed
        """
        if self.is_optimal:
            return self
        cls = {Status.INFEASIBLE: InfeasibleProblem, Status.UNBOUNDED: UnboundedProblem}.get(self.status, SolverFailed)
        raise cls(
            f"solver {self.solver!r} ended with status {self.status.value!r} (raw: {self.raw_status!r}); {self.message}",
            status=self.status.value,
            raw=self.raw_status,
            solution=self,
        )

    def _point(self, allow_nonoptimal: bool) -> np.ndarray:
        if self.is_optimal and self.x is not None:
            return self.x
        if not (allow_nonoptimal or self.allow_nonoptimal):
            self.raise_for_status()
        x = self.extras.get("raw_point", (None,))[0]
        if x is None:
            raise SolveError(f"solver {self.solver!r} returned no point (status {self.status.value!r}); {self.message}",
                             status=self.status.value, raw=self.raw_status, solution=self)
        return np.asarray(x)

    def _multipliers(self) -> tuple[np.ndarray | None, np.ndarray | None]:
        if self.is_optimal:
            return self.y, self.z
        raw = self.extras.get("raw_point", (None, None, None))
        return raw[1], raw[2]

    def value(self, expr: Any, *, allow_nonoptimal: bool = False) -> Any:
        """Value of a variable, an affine/nonlinear expression or an objective at the solution.

        Expressions are evaluated with the parameter values of this solve, whatever the
        problem's parameters hold now.

        Raises
        ------
        SolveError
            If the solution is not optimal and ``allow_nonoptimal`` is false.
        InputError
            If the solution did not come from the modelling DSL (read ``x`` and
            ``program.variables`` instead).
        """
        x = self._point(allow_nonoptimal)
        if self.evaluator is None:
            if isinstance(expr, str) and expr in self.program.variables:
                return x[self.program.variables[expr]]
            raise InputError("this solution has no modelling-DSL evaluator; index it by variable name or read `x`")
        return self.evaluator(x, expr)

    def __getitem__(self, expr: Any) -> Any:
        positions = getattr(self.evaluator, "positions", None)
        x = self.x
        if positions is not None and x is not None and self.status is Status.OPTIMAL:
            hit = positions.get(id(expr))  # a variable of an optimum: its entries of x
            if hit is not None and hit[0] is expr:
                return x[hit[1]]
        return self.value(expr)

    def dual(self, constraint: Any, *, allow_nonoptimal: bool = False) -> np.ndarray:
        r"""Multiplier of a named constraint (or a constraint handle), in the expression's shape.

        For ``lo <= e(x) <= hi`` the multiplier :math:`\lambda` satisfies
        :math:`\nabla f + \sum \lambda_i \nabla e_i = 0`: positive where the
        upper side is active, negative where the lower side is active.

        Raises
        ------
        InputError
            If no constraint has that name.
        SolveError
            If the solution is not optimal and ``allow_nonoptimal`` is false.
        """
        self._point(allow_nonoptimal)
        y, z = self._multipliers()
        name = constraint if isinstance(constraint, str) else getattr(constraint, "name", None)
        cmap = self.program.constraints.get(name) if name is not None else None
        if cmap is None:
            raise InputError(f"no constraint named {name!r}; named constraints: {sorted(self.program.constraints)}")
        if cmap.kind == "rows":
            vals = y[cmap.index] if y is not None else np.full(cmap.index.size, np.nan)
        elif cmap.kind == "nonlinear":
            lam = self.extras.get("lam_g")
            vals = lam[cmap.index] if lam is not None else np.full(cmap.index.size, np.nan)
        else:
            zz = z[cmap.index] if z is not None else np.full(cmap.index.size, np.nan)
            vals = np.where(zz > 0, zz * cmap.owns_upper, zz * cmap.owns_lower)
        return np.asarray(vals, dtype=np.float64).reshape(cmap.shape)

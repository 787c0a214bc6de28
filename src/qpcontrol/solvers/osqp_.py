"""OSQP called directly: ``l <= A x <= u``, upper-triangular P, in-place updates and warm starts."""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError, NonConvexError
from ..program import QuadraticProgram
from ..solution import accepted, certificate
from .base import RawResult, check_setting_values
from .silence import captured_output

_STATUS = {
    "solved": "optimal",
    "solved inaccurate": "inaccurate",
    "primal infeasible": "infeasible",
    "primal infeasible inaccurate": "infeasible",
    "dual infeasible": "unbounded",
    "dual infeasible inaccurate": "unbounded",
    "maximum iterations reached": "max_iter",
    "run time limit reached": "time_limit",
    "problem non convex": "solver_error",
}


@functools.lru_cache(maxsize=1)
def _settings_names() -> frozenset[str]:
    """The settings OSQP knows (the attributes of its settings record)."""
    from osqp import ext_builtin

    return frozenset(a for a in dir(ext_builtin.OSQPSettings()) if not a.startswith("_"))


def _canonical_csc(M: Any) -> bool:
    return sp.issparse(M) and M.format == "csc" and bool(M.has_canonical_format)


def _upper(P: Any) -> tuple[sp.csc_matrix, np.ndarray | None]:
    """The upper triangle of ``P`` as sorted CSC, and which stored entries of ``P`` it keeps (canonical ``P``).

    A canonical CSC ``P`` keeps a prefix of each column; a ``P`` that is already upper triangular is itself
    the answer (a diagonal one, say), so nothing of size ``nnz`` is copied.
    """
    if not _canonical_csc(P):
        Pu = sp.triu(P, format="csc")
        Pu.sort_indices()
        return Pu, None
    pcol = np.repeat(np.arange(P.shape[1], dtype=P.indices.dtype), np.diff(P.indptr))
    keep = P.indices <= pcol
    if keep.all():
        return P, np.arange(P.nnz)
    upper = np.flatnonzero(keep)
    indptr = np.concatenate([[0], np.cumsum(keep)])[P.indptr].astype(P.indptr.dtype)
    Pu = sp.csc_matrix((P.data[upper], P.indices[upper], indptr), shape=P.shape)
    Pu.has_sorted_indices = True
    return Pu, upper


def _stacked(prog: QuadraticProgram, cols: np.ndarray) -> sp.csc_matrix:
    """``A = [C; E]`` with one row of ``E`` per bounded column: ``C`` itself when it is canonical and there are none."""
    if cols.size == 0 and _canonical_csc(prog.C):
        return prog.C
    E = sp.csc_matrix((np.ones(cols.size), (np.arange(cols.size), cols)), shape=(cols.size, prog.n))
    A = sp.vstack([prog.C, E], format="csc")
    A.sort_indices()
    return A


def osqp_form(prog: QuadraticProgram) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
    """``(P_upper, q, A, l, u)`` for ``l <= A x <= u``: the rows of ``C``, then one row per bounded column.

    ``P_upper`` is the upper triangle of the symmetric ``P`` (OSQP reads only that triangle).  The
    matrices may be the program's own (read-only) ones: OSQP copies what it is given.
    """
    cols = prog.bounded_columns()
    return (_upper(prog.P)[0], prog.q, _stacked(prog, cols), np.concatenate([prog.l, prog.lb[cols]]),
            np.concatenate([prog.u, prog.ub[cols]]))


def _ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """``concatenate([arange(s, s + c) for s, c in zip(starts, counts)])``."""
    ends = np.cumsum(counts)
    return np.repeat(np.asarray(starts) - (ends - counts), counts) + np.arange(int(ends[-1]) if ends.size else 0)


class _Form:
    """OSQP's ``P_upper`` and ``A`` for one sparsity pattern, and where a program's numbers go in them."""

    def __init__(self, prog: QuadraticProgram):
        P, C = prog.P, prog.C
        self.cols = prog.bounded_columns()
        self.Pu, self.upper = _upper(P)
        self.A = _stacked(prog, self.cols)
        self.keys = (P.indptr, P.indices, C.indptr, C.indices)
        self.shapes = (P.shape, C.shape)
        self.P_src, self.C_src = P, C
        self._maps: tuple[np.ndarray, np.ndarray] | None | bool = False  # made at the first matrix update
        #: ``(q, l, u)`` as OSQP holds them (the arrays handed over last), ``None`` when not known
        self.held: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        #: the token of the last solve on this form's solver: OSQP's iterates are that solve's final point
        self.token: object = None
        #: OSQP refused an update: its solver holds numbers of no program, and no session holding it is reused
        self.broken = False

    @property
    def maps(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(entries of P kept in P_upper, slots of C's entries in A.data)``; ``None`` for non-canonical input."""
        if self._maps is False:
            self._maps = None
            C = self.C_src
            if self.upper is not None and _canonical_csc(C):
                # the rows of C come first in each column of A = [C; E]
                put = _ranges(self.A.indptr[:-1], np.diff(C.indptr))
                if put.size == C.nnz:
                    self._maps = (self.upper, put)
        return self._maps  # type: ignore[return-value]

    def matches(self, prog: QuadraticProgram) -> bool:
        """True if ``prog`` has this sparsity pattern and the same bounded columns (never once ``broken``)."""
        P, C = prog.P, prog.C
        if self.broken or (P.shape, C.shape) != self.shapes:
            return False
        keys = (P.indptr, P.indices, C.indptr, C.indices)
        same = all(a is b for a, b in zip(keys, self.keys)) or all(
            a.shape == b.shape and np.array_equal(a, b) for a, b in zip(keys, self.keys))
        return same and np.array_equal(prog.bounded_columns(), self.cols)

    def numbers(self, prog: QuadraticProgram) -> tuple[np.ndarray | None, np.ndarray | None]:
        """New ``P_upper.data`` and ``A.data`` (``None`` where unchanged since the last call)."""
        Px = Ax = None
        if prog.P is not self.P_src:
            new = prog.P.data[self.maps[0]] if self.maps else sp.triu(prog.P, format="csc").data
            if not np.array_equal(new, self.Pu.data):
                Px = new
            self.P_src = prog.P
        if prog.C is not self.C_src:
            if self.maps:
                new = self.A.data.copy()
                new[self.maps[1]] = prog.C.data
            else:
                new = osqp_form(prog)[2].data
            if not np.array_equal(new, self.A.data):
                Ax = new
            self.C_src = prog.C
        if Px is not None:
            self.Pu = _with_data(self.Pu, Px)
        if Ax is not None:
            self.A = _with_data(self.A, Ax)
        return Px, Ax

    def sides(self, prog: QuadraticProgram) -> tuple[np.ndarray, np.ndarray]:
        """OSQP's ``l`` and ``u``: the rows' sides, then the bounded columns' (the program's own arrays if none)."""
        cols = self.cols
        if cols.size == 0:
            return prog.l, prog.u
        return np.concatenate([prog.l, prog.lb[cols]]), np.concatenate([prog.u, prog.ub[cols]])

    def changed(self, q: np.ndarray, l: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """The vectors among ``q, l, u`` that differ from those OSQP holds (all three when that is not known)."""
        held = self.held
        if held is None:
            return {"q": q, "l": l, "u": u}
        return {k: v for k, v, h in (("q", q, held[0]), ("l", l, held[1]), ("u", u, held[2]))
                if v is not h and not np.array_equal(v, h)}


def _with_data(M: sp.csc_matrix, data: np.ndarray) -> sp.csc_matrix:
    out = sp.csc_matrix((data, M.indices, M.indptr), shape=M.shape)
    out.has_sorted_indices = True
    return out


#: the ADMM tolerance before the exact polish of an equality-only QP (see :func:`resolved`)
STAGE_EPS = 1e-3


def resolved(settings: dict[str, Any], prog: QuadraticProgram) -> tuple[dict[str, Any], float | None]:
    """The settings OSQP starts with, and the tolerance of a staged solve (``None`` if not staged).

    ``polishing="auto"`` (our default) decides by the program.  Polishing solves the KKT system
    of the active set that ADMM identified.  With inequalities it refines the ADMM answer, so
    ADMM runs to the requested tolerance and then polishes.  An equality-only QP has every row
    active, so its polish is the exact KKT solve: ADMM runs only to ``STAGE_EPS`` (25 iterations
    on the T = 1000 LQ QP instead of 75), and the polished point is kept only if our own
    certificate accepts it at the requested tolerance; otherwise ADMM goes on, warm, to the
    requested tolerance without polish (:func:`solve`).
    """
    if settings.get("polishing") != "auto":
        return settings, None
    if prog.has_inequalities:
        return {**settings, "polishing": True}, None
    tight = float(max(settings.get("eps_abs", STAGE_EPS), settings.get("eps_rel", 0.0)))
    if tight >= STAGE_EPS:
        return {**settings, "polishing": True}, None
    return {**settings, "polishing": True, "eps_abs": STAGE_EPS, "eps_rel": STAGE_EPS}, tight


#: OSQP's statuses of a stop at a limit: a staged solve that stopped there has spent its budget (no second stage)
_LIMITS = frozenset({"maximum iterations reached", "run time limit reached"})
#: the time limit of a second stage whose budget the first spent (OSQP takes no 0): it stops at its first check
_SPENT = 1e-9


def _finish(m: Any, prog: QuadraticProgram, res: Any, point: _Point, cols: np.ndarray, tight: float,
            settings: dict[str, Any], ended: float) -> tuple[Any, _Point, int, tuple[dict[str, float], float] | None]:
    """A staged solve: keep the polished point if certified at ``tight``, else run ADMM on to ``tight``.

    ``point`` is :func:`_point` of ``res``, ``ended`` the ``perf_counter`` when the first stage returned;
    returns the final result, its point, the iterations and the certificate and objective
    (:func:`~qpcontrol.solution.certificate`) when computed at that point.  The two stages share one budget:
    a first stage stopped by ``max_iter`` or ``time_limit`` is the answer, and the second runs on what the
    first left (:func:`_left`).
    """
    iters = int(res.info.iter)
    if str(res.info.status) in _LIMITS:
        return res, point, iters, None
    if str(res.info.status) == "solved" and int(res.info.status_polish) == 1:
        x, y, zb, _ = point
        if x is not None and y is not None:
            cert = certificate(prog, x, y, zb)
            if accepted(cert[0], tight):
                return res, point, iters, cert
    limits = {"max_iter": int(m.settings.max_iter), "time_limit": float(m.settings.time_limit)}
    m.update_settings(polishing=False, **{k: settings[k] for k in ("eps_abs", "eps_rel") if k in settings},
                      **_left(res, limits, time.perf_counter() - ended))
    try:
        res = m.solve(raise_error=False)  # no polish: silent
    finally:  # back to the settings of the session's key
        m.update_settings(eps_abs=STAGE_EPS, eps_rel=STAGE_EPS, polishing=True, **limits)
    return res, _point(prog, res, cols), iters + int(res.info.iter), None


def _left(res: Any, limits: dict[str, Any], since: float) -> dict[str, Any]:
    """What the first stage ``res`` left of ``limits`` (``max_iter``, ``time_limit``) for the second.

    OSQP's ``run_time`` of the first stage counts its setup (or update), ADMM and polish; the ``since`` seconds
    since it returned (our certificate check) are spent too.  A spent budget leaves one iteration and
    :data:`_SPENT` seconds: OSQP then stops at its first check and reports the limit itself.
    """
    spent = float(res.info.run_time) + since
    return {"max_iter": max(limits["max_iter"] - int(res.info.iter), 1),
            "time_limit": max(limits["time_limit"] - spent, _SPENT)}


def _solve(m: Any, polishing: bool) -> Any:
    """``m.solve()``; with polishing on, OSQP may print "Polishing not needed ..." whatever ``verbose`` says."""
    if not polishing:
        return m.solve(raise_error=False)
    with captured_output():
        return m.solve(raise_error=False)


#: ``(x, y of the rows, z of the bounds, y of OSQP's rows)`` of a result
_Point = tuple[Any, Any, Any, Any]


def _clean(v: Any) -> np.ndarray | None:
    """An OSQP result vector as float64 (OSQP hands over a fresh array each solve), ``None`` if absent or NaN."""
    if v is None:
        return None
    v = np.asarray(v, dtype=np.float64)
    return None if np.isnan(v).any() else v


def _point(prog: QuadraticProgram, res: Any, cols: np.ndarray) -> _Point:
    """``(x, y of the rows, z of the bounds, y of all OSQP's rows)`` of an OSQP result (``None`` for NaN parts)."""
    x, y = _clean(res.x), _clean(res.y)
    if y is None:
        return x, None, None, None
    zb = np.zeros(prog.n)
    zb[cols] = y[prog.m :]
    return x, y[: prog.m], zb, y


def _start(m: Any, form: _Form, session: dict[str, Any]) -> None:
    """Start OSQP from the session's point: OSQP's own iterates when they are that point, else handed over.

    OSQP keeps its final iterates (the polished point when the polish succeeded, its own solution
    otherwise) and starts the next solve from them.  When the session is the last solve on this
    solver (its token) and its answer was certified, they are its point: nothing is handed over.
    A refused answer (``x`` None) is never a start: OSQP then starts cold, from zero.
    """
    x = session.get("x")
    if x is not None and session.get("token") is form.token:
        return
    if x is not None:
        m.warm_start(x=x, y=session["y"])
    else:
        m.warm_start(x=np.zeros(form.A.shape[1]), y=np.zeros(form.A.shape[0]))  # OSQP's cold start


def _updated(session: dict[str, Any], form: _Form, prog: QuadraticProgram) -> Any:
    """The session's solver holding ``prog``'s numbers, or ``None`` if OSQP refused them (then never reused).

    Only what changed is handed over (a new x0, target or bound): OSQP keeps its KKT factorisation.  OSQP 1.1.3's
    ``OSQP.update`` neither returns nor raises the error code of its C call: a refused matrix update (a
    ``P`` with the session's pattern that is not positive semidefinite makes the KKT matrix not quasidefinite)
    is known only by what it prints ("ERROR in osqp_update_data_mat: ..."), and OSQP then goes on with the
    refused numbers (and solves to a saddle point).  So the update runs inside :func:`captured_output`, and
    anything it prints, returns or raises marks the form broken: the caller sets up afresh, whose verdict
    (a :class:`~qpcontrol.exceptions.NonConvexError` for such a ``P``) is the one a fresh solve gives.
    """
    m = session["solver"]
    Px, Ax = form.numbers(prog)
    l, u = form.sides(prog)
    vectors = form.changed(prog.q, l, u)
    if vectors or Px is not None or Ax is not None:
        form.held = None  # unknown until OSQP took them
        with captured_output() as said:
            try:
                code = m.update(**vectors, **({} if Px is None else {"Px": Px}), **({} if Ax is None else {"Ax": Ax}))
            except Exception as exc:  # a later osqp may raise its OSQPException here
                code = exc
        if code or said[0].strip():
            form.broken = True
            return None
    form.held = (prog.q, l, u)
    _start(m, form, session)
    return m


def _psd_to_round_off(P: Any) -> bool:
    """Whether ``P`` is positive semidefinite to the round-off allowance ``PSD_RTOL`` (our own factorisation)."""
    from .._validation import require_psd

    try:
        require_psd(P, "`P`")
    except NonConvexError:
        return False
    return True


def solve(prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with OSQP; reuse ``session`` (same sparsity) with ``update`` and a warm start.

    When only ``q``, ``l`` and ``u`` changed (the matrices are the same objects, as the DSL's replay
    keeps them), OSQP keeps its KKT factorisation and nothing of size ``nnz`` is rebuilt.
    """
    import osqp

    t0 = time.perf_counter()
    asked = settings
    check_setting_values("osqp", settings)  # OSQP runs on with NaN (rho = nan even reported "solved")
    for name, value in settings.items():
        if isinstance(value, (float, np.floating)) and np.isinf(value):
            raise InputError(f"osqp setting {name!r} must be finite; got {value!r}")
    settings, tight = resolved(settings, prog)
    key = tuple(sorted(settings.items()))
    form: _Form | None = session.get("form") if isinstance(session, dict) and session.get("key") == key else None
    m = _updated(session, form, prog) if form is not None and form.matches(prog) else None
    if form is None or m is None:  # a new solver: no session, another pattern, or OSQP refused the session's update
        unknown = sorted(set(settings) - _settings_names())
        if unknown:
            raise InputError(f"unknown OSQP setting(s) {unknown}; valid settings: {sorted(_settings_names())}")
        form = _Form(prog)
        l, u = form.sides(prog)
        m = osqp.OSQP()
        with captured_output() as said:  # OSQP prints its reasons for refusing settings, whatever `verbose` says
            try:
                m.setup(form.Pu, prog.q, form.A, l, u, **settings)
                form.held = (prog.q, l, u)
                err = None
            except Exception as exc:  # OSQPException carries only a code; the reason is what it printed
                err = exc
        if err is not None:
            why = " ".join(said[0].split()) if said and said[0].strip() else str(err)
            if "non-convex" in why and _psd_to_round_off(prog.P):  # OSQP's LDL broke down on badly scaled data
                return RawResult(status="solver_error", x=None, y=None, z=None, raw_status="setup failed",
                                 setup_time=time.perf_counter() - t0, version=osqp.__version__,
                                 message="OSQP's setup failed: its KKT factorisation broke down on badly scaled "
                                         f"data (P is positive semidefinite to round-off, max |P_ij| = "
                                         f"{float(np.max(np.abs(prog.P.data), initial=0.0)):.3g}): {why}")
            if "non-convex" in why:  # the data, not the settings: a P the caller vouched for (convexity="trust")
                raise NonConvexError(f"OSQP's setup found P not positive semidefinite (its KKT factorisation "
                                     f"failed; the program was built with convexity={prog.convexity!r}): {why}") from err
            raise InputError(f"invalid OSQP settings {settings}: {why}") from err
    cols = form.cols
    t1 = time.perf_counter()
    res = _solve(m, bool(settings.get("polishing")))  # failures become statuses, never exceptions
    ended = time.perf_counter()
    point = _point(prog, res, cols)
    iters, cert = int(res.info.iter), None
    if tight is not None:
        res, point, iters, cert = _finish(m, prog, res, point, cols, tight, asked, ended)
    form.token = token = object()  # OSQP's iterates are now this solve's final point
    t2 = time.perf_counter()
    status_text = str(res.info.status)
    status = _STATUS.get(status_text, "solver_error")
    x, yr, zb, y = point
    extras = {}
    if status == "infeasible":
        extras["certificate"] = np.array(res.prim_inf_cert)
    elif status == "unbounded":
        extras["certificate"] = np.array(res.dual_inf_cert)
    return RawResult(
        status=status, x=x, y=yr, z=zb, raw_status=status_text, iterations=iters,
        setup_time=t1 - t0, solve_time=t2 - t1,
        session={"key": key, "solver": m, "x": x, "y": y, "form": form, "token": token},
        extras=extras, version=osqp.__version__, residuals=None if cert is None else cert[0],
        objective=None if cert is None else cert[1],
    )

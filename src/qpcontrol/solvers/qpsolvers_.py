"""Every solver installed for qpsolvers, through ``qpsolvers.solve_problem``.

The adapter owns its form (:func:`qpsolvers_form`), checks option names where
a backend would drop unknown ones silently (piqp, HiGHS), maps the backends'
iteration-limit statuses to ``max_iter``, and keeps the C-level output of the
noisy backends (HiGHS' banner) off the process's streams.
"""

from __future__ import annotations

import functools
import time
import warnings
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from .base import RawResult
from .dense import DenseForm, dense_form

#: backends that take dense matrices only (we densify ourselves, so no conversion warning leaks).
DENSE_ONLY = {"quadprog", "daqp", "qpoases", "cvxopt"}
#: words in a backend's status that mean its iteration limit stopped it.
_LIMIT_WORDS = ("max_iter", "maxiter", "maxiterations", "max iter", "iteration limit", "reached max_iters")


def qpsolvers_form(prog: QuadraticProgram) -> dict[str, Any]:
    """Matrices for qpsolvers: ``G x <= h`` (upper rows, then negated lower rows), ``A x = b``, ``lb, ub``."""
    s = prog.row_split()
    C = prog.C.tocsr()
    G = sp.vstack([C[s["upper"]], -C[s["lower"]]], format="csc")
    h = np.concatenate([prog.u[s["upper"]], -prog.l[s["lower"]]])
    # copies: the program's arrays are read-only, and some backends (piqp) need writable buffers
    out: dict[str, Any] = {"P": prog.P.copy(), "q": prog.q.copy()}
    if G.shape[0]:
        out.update(G=G, h=h)
    if s["eq"].size:
        out.update(A=sp.csc_matrix(C[s["eq"]]), b=prog.l[s["eq"]].copy())
    if np.isfinite(prog.lb).any() or np.isfinite(prog.ub).any():
        out.update(lb=prog.lb.copy(), ub=prog.ub.copy())
    return out


class _Rows:
    """``G`` and ``A`` of :func:`qpsolvers_form` for one ``C`` and one split of its rows, kept per session."""

    def __init__(self, prog: QuadraticProgram, split: dict[str, np.ndarray], dense: np.ndarray | None):
        self.C, self.split, self.dense = prog.C, split, dense is not None
        if dense is not None:  # the session's dense C: row selections are plain fancy indexing
            self.G = np.vstack([dense[split["upper"]], -dense[split["lower"]]])
            self.A = dense[split["eq"]]
        else:
            C = prog.C.tocsr()
            self.G = sp.vstack([C[split["upper"]], -C[split["lower"]]], format="csc")
            self.A = sp.csc_matrix(C[split["eq"]])

    def matches(self, prog: QuadraticProgram, split: dict[str, np.ndarray], dense: bool) -> bool:
        """The same ``C`` object (programs are never mutated) and the same split."""
        return prog.C is self.C and dense == self.dense and all(
            split[k].shape == self.split[k].shape and np.array_equal(split[k], self.split[k]) for k in split)


def _form(name: str, prog: QuadraticProgram, session: dict[str, Any]
          ) -> tuple[dict[str, Any], dict[str, np.ndarray], DenseForm | None]:
    """:func:`qpsolvers_form` from the session's pieces: ``G``, ``A`` rebuilt only for a new ``C`` or row split.

    A small program also gets the session's :class:`~qpcontrol.solvers.dense.DenseForm` (refilled in
    place), which a dense-only backend takes and which the certificate uses.
    """
    split = prog.row_split()
    dense = dense_form(prog, session.get("form"))
    rows = session.get("rows")
    dense_C = dense.A if (name in DENSE_ONLY and dense is not None) else None
    if not (isinstance(rows, _Rows) and rows.matches(prog, split, dense_C is not None)):
        rows = _Rows(prog, split, dense_C)
    # copies: the session's buffer stays the certificate's, whatever the backend does with its input, and the
    # program's arrays are read-only where some backends (piqp) need writable buffers
    out: dict[str, Any] = {"P": dense.H.copy() if dense_C is not None and dense is not None else prog.P.copy(),
                           "q": prog.q.copy()}
    if rows.G.shape[0]:
        out.update(G=rows.G, h=np.concatenate([prog.u[split["upper"]], -prog.l[split["lower"]]]))
    if split["eq"].size:
        out.update(A=rows.A, b=prog.l[split["eq"]].copy())
    if np.isfinite(prog.lb).any() or np.isfinite(prog.ub).any():
        out.update(lb=prog.lb.copy(), ub=prog.ub.copy())
    if name in DENSE_ONLY and dense_C is None:
        out = {k: (v.toarray() if sp.issparse(v) else v) for k, v in out.items()}
    session["rows"], session["form"] = rows, dense
    return out, split, dense


@functools.lru_cache(maxsize=None)
def _piqp_settings() -> frozenset[str]:
    import piqp

    return frozenset(a for a in dir(piqp.SparseSolver().settings) if not a.startswith("_"))


def _check_settings(name: str, settings: dict[str, Any]) -> None:
    """Reject option names that the backend would silently ignore."""
    if name == "piqp":
        unknown = sorted(set(settings) - _piqp_settings())
        if unknown:
            raise InputError(f"unknown piqp setting(s) {unknown}; valid settings: {sorted(_piqp_settings())}")
    elif name == "highs":
        import highspy

        h = highspy.Highs()  # silent: HiGHS prints its banner only on a run with output_flag on
        h.setOptionValue("output_flag", False)  # else an unknown name is reported by C++ on fd 1 ("getOptionIndex")
        unknown = sorted(k for k in settings if h.getOptionValue(k)[0] != highspy.HighsStatus.kOk)
        if unknown:
            raise InputError(f"unknown HiGHS option(s) {unknown}; see HiGHS' option list (e.g. 'time_limit', "
                             "'primal_feasibility_tolerance', 'qp_iteration_limit')")


@functools.lru_cache(maxsize=None)
def _version(name: str) -> str:
    import importlib.metadata as md

    dist = {"proxqp": "proxsuite", "highs": "highspy"}.get(name, name)
    try:
        return md.version(dist)
    except md.PackageNotFoundError:
        return ""


def _run(name: str, problem: Any, initvals: Any, settings: dict[str, Any]) -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return qpsolvers_solve(problem, name, initvals, settings)


def qpsolvers_solve(problem: Any, name: str, initvals: Any, settings: dict[str, Any]) -> Any:
    """``qpsolvers.solve_problem`` with the backend's settings."""
    import qpsolvers

    return qpsolvers.solve_problem(problem, solver=name, initvals=initvals, **settings)


def solve(name: str, prog: QuadraticProgram, settings: dict[str, Any], session: Any) -> RawResult:
    """Solve with qpsolvers' backend ``name``; warm-start from the previous primal point."""
    import qpsolvers

    _check_settings(name, settings)
    if name == "piqp":  # PIQP kept in the session and updated in place (solvers/piqp_.py)
        from . import piqp_

        return piqp_.solve(prog, settings, session)
    if name == "proxqp":  # two-sided rows in ProxQP's own form (solvers/proxqp_.py)
        from . import proxqp_

        return proxqp_.solve(prog, settings, session)
    if name in ("clarabel", "scs"):  # called directly: qpsolvers' unconstrained path misfires (cone_form.py)
        from . import clarabel_, scs_

        return (clarabel_ if name == "clarabel" else scs_).solve(prog, settings, session)
    kept = dict(session) if isinstance(session, dict) else {}
    form, split, dense = _form(name, prog, kept)
    t0 = time.perf_counter()
    problem = qpsolvers.Problem(**form)
    initvals = kept.get("x")
    if initvals is not None and initvals.shape != (prog.n,):
        initvals = None
    t1 = time.perf_counter()
    message = ""
    try:
        sol = _run(name, problem, initvals, settings)
    except (TypeError, AttributeError) as exc:  # an option the backend's call does not take
        raise InputError(f"invalid settings {sorted(settings)} for {name}: {exc}") from exc
    except Exception as exc:  # the backend refused or crashed: report it as such
        t2 = time.perf_counter()
        return RawResult("failed", None, None, None, raw_status=f"{type(exc).__name__}: {exc}",
                         setup_time=t1 - t0, solve_time=t2 - t1, message=str(exc), version=_version(name),
                         session={"x": None, "rows": kept.get("rows"), "form": dense})
    t2 = time.perf_counter()
    x = sol.x if sol.x is not None and np.all(np.isfinite(sol.x)) else None
    y = z = None
    if x is not None:
        y, z, message = _multipliers(prog, sol, "lb" in form, name, split)
    raw = _raw_status(sol)
    status = "optimal" if sol.found else ("max_iter" if _hit_limit(raw) else "failed")
    budget = settings.get("time_limit") if name == "highs" else None
    if status == "failed" and isinstance(budget, (int, float)) and t2 - t1 >= budget:
        # qpsolvers keeps HiGHS's model status to itself ("not found"); HiGHS stops early only at its time limit
        status, message = "time_limit", (message + "; " if message else "") + (
            f"the solve ran for its whole time_limit ({budget:.3g} s) without an answer")
    return RawResult(status, None if x is None else np.asarray(x, dtype=np.float64), y, z, raw_status=raw,
                     iterations=_iterations(sol), setup_time=t1 - t0, solve_time=t2 - t1,
                     session={"x": x, "rows": kept.get("rows"), "form": dense}, message=message,
                     version=_version(name), dense=dense)


def _multipliers(prog: QuadraticProgram, sol: Any, has_box: bool, name: str,
                 split: dict[str, np.ndarray] | None = None) -> tuple[Any, Any, str]:
    """Rows' and bounds' multipliers in the program convention (``None`` if the backend gave none)."""
    split = prog.row_split() if split is None else split
    y = np.zeros(prog.m)
    ok = True
    if split["eq"].size:
        ok &= sol.y is not None
        if sol.y is not None:
            y[split["eq"]] = sol.y
    nu = split["upper"].size
    if nu + split["lower"].size:
        ok &= sol.z is not None
        if sol.z is not None:
            y[split["upper"]] += sol.z[:nu]
            y[split["lower"]] -= sol.z[nu:]
    z = np.zeros(prog.n)
    if has_box:
        ok &= sol.z_box is not None
        if sol.z_box is not None:
            z = np.asarray(sol.z_box, dtype=np.float64).copy()
    if not ok:
        return None, None, f"{name} returned no multipliers"
    return y, z, ""


def _hit_limit(raw: Any) -> bool:
    text = str(raw).lower().replace("_reached", "")
    return any(w in text for w in _LIMIT_WORDS)


def _raw_status(sol: Any) -> Any:
    ex = sol.extras or {}
    info = ex.get("info") if isinstance(ex, dict) else None
    for attr in ("status", "status_val"):
        if info is not None and hasattr(info, attr):
            return str(getattr(info, attr))
    if isinstance(ex, dict) and "status" in ex:
        return str(ex["status"])
    return "found" if sol.found else "not found"


def _iterations(sol: Any) -> int | None:
    ex = sol.extras or {}
    info = ex.get("info") if isinstance(ex, dict) else None
    for src in (info, ex):
        for attr in ("iter", "iterations", "iter_count", "iters"):
            v = getattr(src, attr, None) if not isinstance(src, dict) else src.get(attr)
            if isinstance(v, (int, np.integer)):
                return int(v)
    return None

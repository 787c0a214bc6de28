"""The DSL on real external problems: 18 small Maros–Mészáros QPs with published optima.

Each file (``../shared/data/maros_meszaros``) is entered through the DSL as a
user would: one variable, ``0.5 * quad(x, P) + q @ x + r``, the rows of ``A``
as double-sided constraints (equalities where ``u - l < 1e-10``) and the
identity rows as variable bounds.  Objectives are compared relatively at 1e-6
of ``max(1, |opt|, |r|)``: the references have about 8 significant figures of
the objective's terms, not of their sum.  HS268 shows why: its constant is
``r = 14463`` and its optimum about 0; the published 5.7310705e-07 is itself
that far from the true optimum (proxqp, DAQP and qpOASES reach ``|f| < 2e-12``),
and Clarabel's 2.6e-06 is a relative error of 1e-10 of the terms.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io
import scipy.sparse as sp

from qpcontrol import QP, Solution, Status, between, quad
from qpcontrol.exceptions import SolverCapabilityError

from ..conftest import QP_SOLVERS, SHARED

DATA = SHARED / "data" / "maros_meszaros"
OPT = {
    "HS21": -9.9960000e01, "HS35": 1.1111111e-01, "HS35MOD": 2.5000000e-01, "HS51": 8.88e-16, "HS52": 5.3266476e00,
    "HS53": 4.0930233e00, "HS76": -4.6818182e00, "HS118": 6.6482045e02, "HS268": 5.7310705e-07,
    "GENHS28": 9.2717369e-01, "QPTEST": 4.3718750e00, "TAME": 0.0, "ZECEVIC2": -4.1250000e00,
    "LOTSCHD": 2.3984159e03, "QAFIRO": -1.5907818e00, "DUALC1": 6.1552508e03, "PRIMALC1": -6.1552508e03,
    "CVXQP1_S": 1.1590718e04,
}
REL = 1e-6
INF = 9e19


def _build(name: str):
    if not DATA.is_dir():
        pytest.skip(f"{DATA} is absent: the Maros–Mészáros files live in ../shared beside the clone")
    d = scipy.io.loadmat(DATA / f"{name}.mat")
    P, A = sp.csc_matrix(d["P"]), sp.csr_matrix(d["A"])
    q, l, u = (np.asarray(d[k], dtype=float).ravel() for k in ("q", "l", "u"))
    r = float(np.asarray(d["r"]).ravel()[0])
    n = P.shape[0]
    l = np.where(l < -INF, -np.inf, l)
    u = np.where(u > INF, np.inf, u)
    rows, box = A[: A.shape[0] - n], A[A.shape[0] - n :]
    assert (box != sp.identity(n)).nnz == 0  # the README's layout: the last n rows are the identity
    qp = QP()
    x = qp.variable("x", n, lb=l[-n:], ub=u[-n:])
    qp.minimize(0.5 * quad(x, P) + q @ x + r)
    lr, ur = l[: rows.shape[0]], u[: rows.shape[0]]
    eq = (ur - lr) < 1e-10
    if eq.any():
        qp.subject_to(rows[eq] @ x == lr[eq], name="eq")
    if (~eq).any():
        qp.subject_to(between(lr[~eq], rows[~eq] @ x, ur[~eq]), name="ineq")
    return qp


_BUILT: dict[str, QP] = {}
_SOLVED: dict[tuple[str, str], Solution | SolverCapabilityError] = {}


def _solved(name: str, solver: str) -> Solution | SolverCapabilityError:
    """One cold solve per (problem, solver), shared by the tests below: the answer, or the up-front refusal."""
    if name not in _BUILT:
        _BUILT[name] = _build(name)
    if (name, solver) not in _SOLVED:
        try:
            _SOLVED[name, solver] = _BUILT[name].solve(solver, warm_start=False)
        except SolverCapabilityError as exc:
            _SOLVED[name, solver] = exc
    return _SOLVED[name, solver]


def _p_is_singular(name: str) -> bool:
    """Independent of the solver layer: P's smallest eigenvalue is round-off of its largest (dense eigvalsh)."""
    ev = np.linalg.eigvalsh(scipy.io.loadmat(DATA / f"{name}.mat")["P"].toarray())
    return bool(ev[0] <= 1e-9 * max(1.0, ev[-1]))


def _error(name: str, sol: Solution) -> float:
    return abs(sol.objective - OPT[name]) / max(1.0, abs(OPT[name]), abs(sol.program.r))


@pytest.mark.parametrize("solver", QP_SOLVERS)
@pytest.mark.parametrize("name", sorted(OPT))
def test_each_solver_reaches_the_optimum_or_says_it_did_not(name, solver):
    """Per solver: ``optimal`` only with the published objective (relative 1e-6); otherwise an honest status.

    A solver that needs a positive definite P (quadprog) refuses a singular one before the call, naming itself
    and P: that refusal is honest only where P is singular (checked here by its eigenvalues).
    """
    sol = _solved(name, solver)
    if isinstance(sol, SolverCapabilityError):
        assert _p_is_singular(name), f"{solver} refused a positive definite P: {sol}"
        assert solver in str(sol) and "P" in str(sol)
        return
    if sol.status == Status.OPTIMAL:
        assert _error(name, sol) <= REL, f"{solver} reported optimal with objective {sol.objective!r}; published {OPT[name]!r}"
    else:
        assert sol.x is None and np.isnan(sol.objective)
        assert sol.status in (Status.INACCURATE, Status.MAX_ITER, Status.SOLVER_ERROR), sol.status  # all are feasible


@pytest.mark.parametrize("name", sorted(OPT))
def test_published_optimum_is_reached_by_some_solver(name):
    answers = {s: _solved(name, s) for s in QP_SOLVERS}
    reached = [s for s, a in answers.items() if isinstance(a, Solution) and a.is_optimal and _error(name, a) <= REL]
    assert reached, f"no solver reached the published optimum of {name}"

"""A dozen small QPs on every installed solver: the same optimum, or the right status.

Tolerances come from each solver's tier in :mod:`qpcontrol.tolerances`.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import QP, InfeasibleProblem, SolverFailed, Status, available_solvers, between, get_solver, sqnorm

from ..conftest import EQ_SOLVERS, QP_SOLVERS

# --- problems with a unique optimum, each with its closed-form / brute-force answer
def _eq_only(mat=np.asarray):
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x - np.array([1.0, 2.0, 3.0])))
    qp.subject_to(mat(np.array([[1.0, 1.0, 1.0]])) @ x == 3.0)
    return qp, x, np.array([0.0, 1.0, 2.0]), 3.0


def _box(mat=np.asarray):
    qp = QP()
    x = qp.variable("x", 3, lb=-1.0, ub=1.0)
    qp.minimize(sqnorm(x - np.array([2.0, -3.0, 0.5])))
    return qp, x, np.array([1.0, -1.0, 0.5]), 1.0 + 4.0


def _general_ineq(mat=np.asarray):
    # min x1^2 + x2^2 s.t. x1 + x2 >= 1: x = (1/2, 1/2)
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(mat(np.ones((1, 2))) @ x >= 1.0)
    return qp, x, np.array([0.5, 0.5]), 0.5


def _degenerate(mat=np.asarray):
    # two identical active constraints (degenerate multipliers), unique primal
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - np.array([1.0, 1.0])))
    qp.subject_to(mat(np.array([[1.0, 1.0], [2.0, 2.0]])) @ x <= np.array([1.0, 2.0]))
    return qp, x, np.array([0.5, 0.5]), 0.5


def _rank_deficient_eq(mat=np.asarray):
    # a redundant equality row: x1 + x2 = 1 written twice
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(mat(np.array([[1.0, 1.0], [1.0, 1.0]])) @ x == np.array([1.0, 1.0]))
    return qp, x, np.array([0.5, 0.5]), 0.5


def _double_sided(mat=np.asarray):
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x - np.array([3.0, -3.0])))
    qp.subject_to(between(-1.0, mat(np.array([[1.0, 0.5], [0.0, 1.0]])) @ x, 1.0))
    # by hand (KKT): the row x2 >= -1 and the row x1 + x2/2 <= 1 are active -> x = (1.5, -1), multipliers > 0
    return qp, x, np.array([1.5, -1.0]), 2.25 + 4.0


def _trajectory(mat=np.asarray):
    # 2-D trajectory variable with a linear dynamics equality
    qp = QP()
    x = qp.variable("x", (4, 1))
    D3 = mat(np.eye(3))
    qp.minimize(sqnorm(D3 @ x[1:] - 1.0) + sqnorm(x[1:] - x[:-1], 2.0))
    qp.subject_to(x[0] == 0.0)
    # closed form by a direct linear solve of the normal equations
    n = 3
    D = np.eye(n) - np.eye(n, k=-1)
    H = np.eye(n) + 2 * D.T @ D
    z = np.linalg.solve(H, np.ones(n))
    val = float(((z - 1) ** 2).sum() + 2 * ((D @ z) ** 2).sum())
    return qp, x, np.concatenate([[0.0], z]).reshape(4, 1), val


UNIQUE = {"eq_only": _eq_only, "box": _box, "general_ineq": _general_ineq, "degenerate": _degenerate,
          "rank_deficient_eq": _rank_deficient_eq, "double_sided": _double_sided, "trajectory": _trajectory}
EQ_ONLY = {"eq_only", "trajectory"}
#: known solver limitations, kept as data (seen here): a redundant equality row makes these fail.
RANK_DEFICIENT_FAILS = {"casadi:daqp", "casadi:qrqp", "casadi:sqpmethod"}


def _cases():
    for pname, make in UNIQUE.items():
        names = QP_SOLVERS + (["kkt"] if pname in EQ_ONLY and "kkt" in EQ_SOLVERS else [])
        for s in names:
            marks = []
            if pname == "rank_deficient_eq" and s in RANK_DEFICIENT_FAILS:
                marks = [pytest.mark.xfail(reason=f"{s} needs linearly independent equality rows", strict=True)]
            for rep in ("dense", "sparse"):
                yield pytest.param(make, s, rep, id=f"{pname}-{s}-{rep}", marks=marks)


@pytest.mark.parametrize("make,solver,rep", list(_cases()))
def test_unique_optimum(make, solver, rep):
    """Dense and sparse data, a cold solve and a warm re-solve: the same optimum and certificates."""
    qp, x, x_ref, f_ref = make(np.asarray if rep == "dense" else sp.csr_matrix)
    tol = get_solver(solver).tolerance
    cold = qp.solve(solver)
    warm = qp.solve(solver)  # reuses the solver session and starts from the previous point
    for sol in (cold, warm):
        assert sol.status == Status.OPTIMAL, sol.message
        np.testing.assert_allclose(sol[x], x_ref, rtol=tol.rtol, atol=tol.atol)
        assert sol.objective == pytest.approx(f_ref, rel=tol.rtol, abs=tol.atol)
        assert sol.residuals["primal"] <= tol.atol and sol.residuals["dual"] <= tol.atol * 10


def _psd_non_unique():
    """min (x1 + x2 - 1)^2 + 3 on the unit box: a whole segment of minimisers, objective 3 (compare f only)."""
    qp = QP()
    x = qp.variable("x", 2, lb=0.0, ub=1.0)
    qp.minimize(sqnorm(np.ones(2) @ x - 1.0) + 3.0)
    return qp, x


def _lp_like():
    """A linear objective on a box plus one row: min -x1 - 2 x2 s.t. x1 + x2 <= 1.5, 0 <= x <= 1 -> f = -2.5."""
    qp = QP()
    x = qp.variable("x", 2, lb=0.0, ub=1.0)
    qp.minimize(np.array([-1.0, -2.0]) @ x)
    qp.subject_to(np.ones((1, 2)) @ x <= 1.5)
    return qp, x


SEMIDEFINITE = [s.name for s in available_solvers("semidefinite") if s.can("inequality")]
NEEDS_PD = [s for s in QP_SOLVERS if s not in SEMIDEFINITE]


@pytest.mark.parametrize("make,f_ref", [(_psd_non_unique, 3.0), (_lp_like, -2.5)], ids=["psd_non_unique", "lp_like"])
@pytest.mark.parametrize("solver", SEMIDEFINITE)
def test_degenerate_objective_only(make, f_ref, solver):
    """Non-unique or P = 0 problems: the optimal objective and the certificates, not x (RELIABILITY rule 4)."""
    qp, x = make()
    sol = qp.solve(solver)
    tol = get_solver(solver).tolerance
    assert sol.status == Status.OPTIMAL, sol.message
    assert sol.objective == pytest.approx(f_ref, rel=tol.rtol, abs=tol.atol * 10)


@pytest.mark.parametrize("make", [_psd_non_unique, _lp_like], ids=["psd_non_unique", "lp_like"])
@pytest.mark.parametrize("solver", NEEDS_PD)
def test_solver_without_semidefinite_capability_never_claims_a_wrong_optimum(make, solver):
    """Solvers that need P > 0 may refuse a singular P, but never report a wrong point as optimal."""
    from qpcontrol import SolverCapabilityError
    from qpcontrol.solvers.registry import REQUIRES_DEFINITE_P

    qp, x = make()
    try:
        sol = qp.solve(solver)
    except SolverCapabilityError as exc:  # quadprog could not factor this P by Cholesky: refused, nothing answered
        assert solver in REQUIRES_DEFINITE_P and "needs a positive definite P" in str(exc)
        return
    if sol.is_optimal:
        assert sol.residuals["gap_scaled"] <= 1e-5 and sol.residuals["dual_scaled"] <= 1e-5
    else:
        assert sol.x is None and np.isnan(sol.objective)


def _infeasible():
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    qp.subject_to(np.ones((1, 2)) @ x >= 1.0, np.ones((1, 2)) @ x <= -1.0)
    return qp, x


def _unbounded():
    # P = v v' singular, q orthogonal to v's direction: f -> -inf along (1, -1)
    qp = QP()
    x = qp.variable("x", 2)
    v = np.array([1.0, 1.0])
    qp.minimize(sqnorm(v @ x) + np.array([1.0, -1.0]) @ x)
    return qp


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_infeasible_is_reported(solver):
    qp, x = _infeasible()
    sol = qp.solve(solver)
    assert sol.status == Status.INFEASIBLE, (sol.status, sol.raw_status, sol.message)
    with pytest.raises(InfeasibleProblem):
        sol.raise_for_status()
    with pytest.raises(InfeasibleProblem):
        sol[x]  # no values that look like an answer


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_unbounded_is_reported(solver):
    sol = _unbounded().solve(solver)
    assert sol.status == Status.UNBOUNDED, (sol.status, sol.raw_status, sol.message)
    assert not sol.is_optimal


def test_max_iter_is_reported_distinctly():
    qp, x, _, _ = _general_ineq()
    sol = qp.solve("osqp", max_iter=1, polishing=False)
    assert sol.status == Status.MAX_ITER
    with pytest.raises(SolverFailed, match="max_iter"):
        sol[x]


def _feasibility(zero_term: bool):
    """No objective (or an explicit zero one): every point of {x <= 1, x1 + x2 >= -1} is optimal, objective 0."""
    qp = QP()
    x = qp.variable("x", 2)
    if zero_term:
        qp.minimize(0 * x[0])
    qp.subject_to(x <= 1.0)
    qp.subject_to(np.ones((1, 2)) @ x >= -1.0)
    return qp, x


@pytest.mark.parametrize("zero_term", [False, True], ids=["no_objective", "zero_objective"])
@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_a_feasibility_problem_is_certified_optimal_on_every_solver(solver, zero_term):
    """Was `inaccurate` on clarabel, piqp, casadi:qrqp, casadi:ipopt (casadi:qpoases with 0 * x): the dual
    residual of multipliers ~1e-14 (1e-308 for qrqp) was divided by a scale made of those multipliers."""
    from qpcontrol import SolverCapabilityError
    from qpcontrol.solution import accepted
    from qpcontrol.solvers.registry import REQUIRES_DEFINITE_P
    from qpcontrol.tolerances import ACCEPT_RTOL

    qp, x = _feasibility(zero_term)
    if solver in REQUIRES_DEFINITE_P:  # P = 0
        with pytest.raises(SolverCapabilityError, match="needs a positive definite P"):
            qp.solve(solver)
        return
    sol = qp.solve(solver)
    assert sol.status == Status.OPTIMAL, sol.message
    tier = get_solver(solver).tolerance
    v = np.asarray(sol[x])  # the answer, checked against the constraints themselves
    assert np.all(v <= 1.0 + tier.atol) and v.sum() >= -1.0 - tier.atol
    assert sol.objective == pytest.approx(0.0, abs=tier.atol)
    assert accepted(sol.residuals, ACCEPT_RTOL) and sol.residuals["dual"] <= ACCEPT_RTOL


def test_quadprog_refuses_a_semidefinite_P_before_the_call():
    """quadprog factors P by Cholesky: it was called and came back solver_error ('matrix P is not positive
    definite'); like kkt, it now refuses what it cannot take up front, naming the capability."""
    from qpcontrol import SolverCapabilityError

    if "quadprog" not in QP_SOLVERS:
        pytest.skip("quadprog is not installed")
    qp = QP()
    z = qp.variable("z", 2)
    qp.minimize(sqnorm(z[0] - 0.5) + z[1])
    qp.subject_to(between(-1, z, 1))
    with pytest.raises(SolverCapabilityError, match=r"'quadprog' needs a positive definite P .*smallest eigenvalue 0"):
        qp.solve("quadprog")
    qp2 = QP()
    w = qp2.variable("w", 2)
    qp2.minimize(sqnorm(w - 2.0))
    qp2.subject_to(w <= 1.0)
    np.testing.assert_allclose(qp2.solve("quadprog")[w], [1.0, 1.0], atol=get_solver("quadprog").tolerance.atol)

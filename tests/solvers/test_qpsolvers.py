"""The qpsolvers adapter's session: G and A kept for one C and row split, rebuilt when either changes."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, between, solver_tolerance, sqnorm
from qpcontrol.testing import random_spd

from ..conftest import QP_SOLVERS

# piqp keeps its own session (test_piqp.py); proxqp is called directly (test_proxqp.py)
SOLVERS = [s for s in ("quadprog",) if s in QP_SOLVERS]


def _problem(rng):
    qp = QP()
    x = qp.variable("x", 4)
    lo, hi = qp.parameter("lo", 2, -np.ones(2)), qp.parameter("hi", 2, np.ones(2))
    A = qp.parameter("A", (2, 4), rng.standard_normal((2, 4)))
    qp.minimize(sqnorm(x - 3.0, random_spd(rng, 4)))
    qp.subject_to(between(lo, np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]]) @ x, hi), name="fixed rows")
    qp.subject_to(A @ x <= 2.0, name="parametric rows")
    return qp


@pytest.mark.parametrize("solver", SOLVERS)
def test_session_rows_follow_the_program(rng, solver):
    qp = _problem(rng)
    tol = solver_tolerance(solver)
    first = qp.solve(solver)
    rows = first.session["rows"]

    def check(sol):
        cold = qp.solve(solver, warm_start=False)
        assert sol.is_optimal and cold.is_optimal, (sol.message, cold.message)
        np.testing.assert_allclose(sol.x, cold.x, rtol=tol.rtol, atol=tol.atol)

    qp.update(lo=[-0.5, -2.0], hi=[0.5, 2.0])  # new bounds only: the same C, the same split
    sol = qp.solve(solver)
    assert sol.session["rows"] is rows
    check(sol)
    qp.update(lo=[0.25, -2.0], hi=[0.25, 2.0])  # row 0 becomes an equality: a new split
    sol = qp.solve(solver)
    assert sol.session["rows"] is not rows
    assert sol.program.row_split()["eq"].tolist() == [0]
    check(sol)
    rows = sol.session["rows"]
    qp.update(A=rng.standard_normal((2, 4)))  # new numbers in C: a new C object
    sol = qp.solve(solver)
    assert sol.session["rows"] is not rows
    check(sol)

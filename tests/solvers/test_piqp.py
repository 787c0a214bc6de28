"""PIQP kept in the session: one solver per pattern and row split, updated in place with new numbers.

Every re-solve is compared with DAQP (an active-set method, another code) on the same program: the point and
the multipliers (the mapping of PIQP's z_l, z_u, z_bl, z_bu onto the program convention).
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, between, solver_tolerance, sqnorm
from qpcontrol.testing import random_spd

from ..conftest import QP_SOLVERS

pytestmark = pytest.mark.skipif(not {"piqp", "daqp"} <= set(QP_SOLVERS), reason="needs piqp and daqp")


def _problem(rng):
    qp = QP()
    x = qp.variable("x", 4)
    lo, hi = qp.parameter("lo", 2, -np.ones(2)), qp.parameter("hi", 2, np.ones(2))
    A = qp.parameter("A", (2, 4), rng.standard_normal((2, 4)))
    t = qp.parameter("t", 4, 3.0 * np.ones(4))
    qp.minimize(sqnorm(x - t, random_spd(rng, 4)))
    qp.subject_to(between(lo, np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, -1.0]]) @ x, hi), name="fixed rows")
    qp.subject_to(A @ x <= 2.0, name="parametric rows")
    qp.subject_to(between(-1.5, x[3], 1.5), name="box")
    return qp


def _agrees_with_daqp(qp, sol):
    ref = qp.solve("daqp", warm_start=False)
    tol = solver_tolerance("piqp")
    assert sol.is_optimal and ref.is_optimal, (sol.message, ref.message)
    for a, b in ((sol.x, ref.x), (sol.y, ref.y), (sol.z, ref.z)):
        np.testing.assert_allclose(a, b, rtol=tol.rtol, atol=tol.atol)


def test_the_session_is_updated_in_place_while_pattern_and_split_hold(rng):
    qp = _problem(rng)
    first = qp.solve("piqp")
    _agrees_with_daqp(qp, first)
    solver = first.session["piqp"]
    qp.update(lo=[-0.5, -2.0], hi=[0.5, 2.0], t=rng.standard_normal(4))  # new sides and cost: the same solver
    sol = qp.solve("piqp")
    assert sol.session["piqp"] is solver
    _agrees_with_daqp(qp, sol)
    qp.update(A=rng.standard_normal((2, 4)))  # new numbers in C, the same pattern: still the same solver
    sol = qp.solve("piqp")
    assert sol.session["piqp"] is solver
    _agrees_with_daqp(qp, sol)
    qp.update(lo=[0.25, -2.0], hi=[0.25, 2.0])  # row 0 becomes an equality: a new split, a new solver
    sol = qp.solve("piqp")
    assert sol.session["piqp"] is not solver and sol.program.row_split()["eq"].tolist() == [0]
    _agrees_with_daqp(qp, sol)


def test_a_cold_solve_builds_its_own_solver(rng):
    qp = _problem(rng)
    first = qp.solve("piqp")
    cold = qp.solve("piqp", warm_start=False)
    assert cold.session["piqp"] is not first.session["piqp"]
    _agrees_with_daqp(qp, cold)

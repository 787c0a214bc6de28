"""An optimum whose gradient terms all vanish (x* = 0, q = 0) is certified, and a wrong point still is not.

The tester's repro_zero.py: ``min |x - t|^2`` over a box, updated to ``t = 0`` (x* = 0, the everyday set-point
returning to zero).  A warm-started OSQP or SCS stops at |x| ~ 1e-14 / 1e-9: every term of the stationarity
residual is then round-off against round-off, so its scaled form is ~1 and the answer was called inaccurate.
The point is certified instead when the absolute dual residual is within what the solver's tier allows in x
(||P|| (atol + rtol |x|)) and the forward error, measured by the refinement step, is within that tier.
Ground truth: x* = clip(t, lb, ub) in closed form.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, Status, quad, sqnorm
from qpcontrol.solvers import available_solvers, solver_tolerance

SOLVERS = [s for s in ("osqp", "scs", "clarabel", "proxqp", "piqp", "daqp", "casadi:osqp")
           if s in {i.name for i in available_solvers()}]


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_set_point_returning_to_zero_is_optimal_warm_and_cold(solver):
    tol = solver_tolerance(solver)
    qp = QP()
    x = qp.variable("x", 3, lb=-3, ub=3)
    t = qp.parameter("t", 3, [1.0, -2.0, 0.5])
    qp.minimize(sqnorm(x - t))
    first = qp.solve(solver)
    assert first.status == Status.OPTIMAL
    qp.update(t=np.zeros(3))
    for sol in (qp.solve(solver), qp.solve(solver, warm_start=False)):
        assert sol.status == Status.OPTIMAL, sol.message
        assert np.abs(sol[x]).max() <= tol.atol


def test_a_wrong_point_at_zero_scale_is_still_refused():
    """The absolute test admits only what the tier admits in x: a point 1e-3 off is not certified."""
    from qpcontrol.solvers import _certify, get_solver  # _certify: the verdict on a backend's raw result
    from qpcontrol.solvers.base import RawResult

    qp = QP()
    x = qp.variable("x", 3, lb=-3, ub=3)
    qp.minimize(sqnorm(x))
    prog = qp.compile()
    info = get_solver("osqp")
    for err, want in ((1e-3, Status.INACCURATE), (1e-14, Status.OPTIMAL)):
        raw = RawResult(status="optimal", x=np.full(3, err), y=np.zeros(0), z=np.zeros(3), raw_status="solved")
        sol = _certify(prog, info, raw, allow_nonoptimal=True, raise_on_failure=False)
        assert sol.status == want, (err, sol.status, sol.message)


def test_a_wrong_multiplier_is_not_certified_by_the_zero_scale_rule():
    """The reviewer's r1: min 0.5 (1e6 x1^2 + x2^2) + 5 x2, x2 >= 0 has x* = 0 with z2* = -5 (worked by hand).

    The gradient's terms do not vanish there (q2 = 5), and a large curvature on x1 must not loosen the test on x2:
    z2 = -1 or 0 is refused, the exact z2 = -5 certified.
    """
    from qpcontrol.solvers import _certify, get_solver
    from qpcontrol.solvers.base import RawResult

    qp = QP()
    x = qp.variable("x", 2, lb=[-3, 0], ub=3)
    qp.minimize(0.5 * quad(x, np.diag([1e6, 1.0])) + 5 * x[1])
    prog = qp.compile()
    info = get_solver("osqp")
    for z2, want in ((-5.0, Status.OPTIMAL), (-1.0, Status.INACCURATE), (0.0, Status.INACCURATE)):
        raw = RawResult(status="optimal", x=np.zeros(2), y=np.zeros(0), z=np.array([0.0, z2]), raw_status="solved")
        sol = _certify(prog, info, raw, allow_nonoptimal=True, raise_on_failure=False)
        assert sol.status == want, (z2, sol.status, sol.message)

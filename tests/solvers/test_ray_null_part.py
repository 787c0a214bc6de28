"""A backend's ray whose curved part is round-off is checked on its part that P does not see.

The tester's defect 7: ``min |x|^2 - sum(y)`` s.t. ``y >= x`` is unbounded along ``d = (0, 1)`` (x = 0 and y
growing is feasible, the objective falls without bound).  OSQP's ray had an x part of 2.4e-7, and our exact
test (``is_ray``: a curvature below a relative round-off of its own terms) refuses any d'Pd > 0 on a diagonal
P, so beyond the LP checks' size an unbounded problem came back as a solver error.  The ray is now also tried
with its entries on the columns P touches set to zero, where d'Pd = 0 exactly.  Ground truth: the rays and
non-rays worked out by hand below, and a problem too large for the LP checks, built to be unbounded.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from qpcontrol import Status, solvers
from qpcontrol.program import QuadraticProgram
from qpcontrol.solvers import CLASSIFY_LP_MAX_SIZE
from qpcontrol.solvers.base import RawResult
from qpcontrol.solvers.certificates import ray_certificate

INF = np.inf


def _quadratic_plus_linear(k: int) -> QuadraticProgram:
    """``min |x|^2 - sum(y)`` over x, y in R^k, s.t. ``y - x >= 0``: the ray is (0, 1)."""
    n = 2 * k
    P = sp.block_diag([2.0 * sp.identity(k), sp.csc_matrix((k, k))], format="csc")
    C = sp.hstack([-sp.identity(k), sp.identity(k)], format="csc")
    return QuadraticProgram(P=P, q=np.r_[np.zeros(k), -np.ones(k)], r=0.0, C=C, l=np.zeros(k), u=np.full(k, INF),
                            lb=np.full(n, -INF), ub=np.full(n, INF), variables={"x": np.arange(n)}, constraints={})


def _raw(d):
    return RawResult(status="unbounded", x=None, y=None, z=None, raw_status="unbounded",
                     extras={"certificate": np.asarray(d, dtype=float)})


def test_a_ray_with_a_round_off_curved_part_is_proved_on_its_null_part():
    prog = _quadratic_plus_linear(1)
    assert ray_certificate(prog, _raw([2.4e-7, 1.0])) == "the solver's certificate"
    assert ray_certificate(prog, _raw([0.0, 1.0])) == "the solver's certificate"
    # no descent once its curved part is gone (in either sign): no ray
    assert ray_certificate(prog, _raw([1.0, 0.0])) is None
    # what is left is checked exactly: a null part, however small, is a ray of this problem
    assert ray_certificate(prog, _raw([1.0, 1e-30])) == "the solver's certificate"


def test_an_unbounded_problem_beyond_the_lp_size_is_reported_unbounded(lp_calls):
    prog = _quadratic_plus_linear(CLASSIFY_LP_MAX_SIZE // 3 + 1)  # n + m = 3 k
    assert prog.n + prog.m > CLASSIFY_LP_MAX_SIZE
    sol = solvers.solve(prog, "osqp")
    assert sol.status == Status.UNBOUNDED and sol.x is None, (sol.status, sol.message)
    assert lp_calls == []

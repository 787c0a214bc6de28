"""A finite value whose numbers overflow is refused by name, and changes nothing (the tester's d_huge_poison.py).

Ground truth: min ||x - c||^2 s.t. -hi <= x <= hi has the minimiser clip(c, -hi, hi); 1e300 (and 1e154, whose
square c.c overflows) are finite values whose numbers are not.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, InputError, between, sqnorm
from qpcontrol.solvers import solver_tolerance

ENGINES = ("daqp", "casadi:daqp")


def _box_loop(solver):
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    hi = qp.parameter("hi", 3, np.ones(3))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-hi, x, hi), name="box")
    return qp.loop(solver)


@pytest.mark.parametrize("solver", ENGINES)
@pytest.mark.parametrize("huge", [1e300, 1e154])
def test_overflowing_value_is_refused_by_name_and_changes_nothing(solver, huge):
    tol = solver_tolerance(solver).atol
    with _box_loop(solver) as loop:
        c0 = np.array([0.5, 2.0, -3.0])
        assert np.abs(loop.step(c=c0).x - np.clip(c0, -1, 1)).max() <= tol
        with pytest.raises(InputError, match="`c`"):
            loop.step(c=np.full(3, huge))
        assert np.array_equal(loop.values["c"], c0)
        s = loop.step(hi=2 * np.ones(3))  # a later step that does not set c again answers
        assert np.abs(s.x - np.clip(c0, -2, 2)).max() <= tol
        assert np.abs(loop.step().x - np.clip(c0, -2, 2)).max() <= tol
        with pytest.raises(InputError, match="`c`, `hi`"):  # the good value of the same call is restored too
            loop.step(c=np.full(3, -huge), hi=3 * np.ones(3))
        assert np.array_equal(loop.values["c"], c0) and np.array_equal(loop.values["hi"], 2 * np.ones(3))

"""A loop whose problem changed its structure refuses to answer for the old problem (tester defect 9).

Ground truth: after ``x[0] <= 0.1`` is added to min ||x - c||^2, -1 <= x <= 1, the minimiser at c = (0.5, 2, -3)
is (0.1, 1, -1), not the loop's old (0.5, 1, -1): a step that answered would be wrong, so it must raise.
Value updates (``qp.update``) are not structure: they do not reach the loop and do not stop it.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

from qpcontrol import UsageError, sqnorm
from qpcontrol.solvers import solver_tolerance
from .loop.boxes import clip_box_qp


_qp = clip_box_qp


@pytest.mark.parametrize("change", ["constraint", "variable", "objective"])
@pytest.mark.parametrize("solver", ["daqp", "casadi:daqp"])
def test_a_structural_change_makes_the_loop_refuse(solver, change):
    qp, x, c = _qp()
    loop = qp.loop(solver)
    assert np.abs(loop.step().x - [0.5, 1.0, -1.0]).max() <= solver_tolerance(solver).atol
    if change == "constraint":
        qp.subject_to(x[0] <= 0.1)
    elif change == "variable":
        qp.variable("w", 2)
    else:
        qp.minimize(sqnorm(x))
    with pytest.raises(UsageError, match="changed since the loop was made"):
        loop.step()
    with pytest.raises(UsageError, match="changed since the loop was made"):
        loop.step(c=np.zeros(3))
    loop.close()
    if change == "constraint":  # a new loop answers the new problem
        with qp.loop(solver) as new:
            assert np.abs(new.step().x - [0.1, 1.0, -1.0]).max() <= solver_tolerance(solver).atol


def test_value_updates_do_not_stop_the_loop_and_a_deleted_problem_does_not_either():
    qp, x, c = _qp()
    loop = qp.loop("daqp")
    qp.update(c=np.zeros(3))  # values: the loop keeps its own
    assert np.abs(loop.step().x - [0.5, 1.0, -1.0]).max() <= solver_tolerance("daqp").atol
    del qp, x, c
    gc.collect()
    assert np.abs(loop.step(c=np.array([0.2, 0.0, 0.0])).x - [0.2, 0.0, 0.0]).max() <= solver_tolerance("daqp").atol
    loop.close()

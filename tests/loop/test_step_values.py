"""A step's values: non-finite ones are refused by name wherever they sit, and an answer's deferred fields.

The loop checks the finiteness of the values its numbers read through the numbers' own flag, and of the
others (parameters that enter no number, only expressions read at an answer) by itself; either way the step
raises an InputError naming the parameter and changes nothing.  Ground truth: min ||x - c||^2 s.t.
-hi <= x <= hi has the minimiser clip(c, -hi, hi).
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, InputError, between, sqnorm
from qpcontrol.solvers import solver_tolerance

ENGINES = ("daqp", "casadi:daqp")


def _problem():
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    hi = qp.parameter("hi", 3, np.ones(3))
    w = qp.parameter("w", 3, np.zeros(3))  # enters no number: only expressions read at an answer
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-hi, x, hi), name="box")
    return qp, x, w


@pytest.mark.parametrize("solver", ENGINES)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("name", ["c", "hi", "w"])
def test_a_non_finite_value_is_refused_by_name_and_changes_nothing(solver, bad, name):
    qp, x, w = _problem()
    tol = solver_tolerance(solver).atol
    with qp.loop(solver) as loop:
        c0, w0 = np.array([0.5, 2.0, -3.0]), np.array([1.0, 2.0, 3.0])
        first = loop.step(c=c0, w=w0)
        assert np.abs(first.x - np.clip(c0, -1, 1)).max() <= tol
        before, steps = loop.values, loop.info["steps"]
        value = np.ones(3)
        value[1] = bad
        other = {"hi": 2 * np.ones(3)} if name == "c" else {"c": c0 + 1.0}  # restored too
        with pytest.raises(InputError, match=f"`{name}` must be finite"):
            loop.step(**{name: value, **other})
        for k, v in loop.values.items():
            np.testing.assert_array_equal(v, before[k])
        assert loop.info["steps"] == steps and loop.info["fallbacks"] == {}
        again = loop.step()
        assert np.abs(again.x - np.clip(c0, -1, 1)).max() <= tol
        np.testing.assert_array_equal(again[x + w], again.x + w0)


@pytest.mark.parametrize("solver", ENGINES)
def test_an_answers_deferred_fields_are_its_own(solver):
    qp, x, w = _problem()
    with qp.loop(solver) as loop:
        a = loop.step(c=np.array([0.2, -0.3, 0.4]))
        b = loop.step(c=np.array([3.0, -3.0, 0.0]))
        assert a.path.startswith("loop:") and b.path.startswith("loop:")
        assert a.extras is not b.extras and isinstance(a.extras, dict)
        a.extras["mine"] = 1
        assert "mine" not in b.extras
        # the residuals are those of each answer's own step: the box is active at b only
        np.testing.assert_array_equal(a.z, np.zeros(3))
        assert np.count_nonzero(b.z) == 2
        assert a.residuals.keys() == b.residuals.keys()


@pytest.mark.parametrize("solver", ENGINES)
def test_a_division_by_zero_is_refused_as_such_and_changes_nothing(solver):
    """min |x / s - c|^2 over a box: x* = clip(s c); at s = 0 the numbers divide by zero."""
    qp = QP()
    x = qp.variable("x", 2)
    s = qp.parameter("s", 2, np.ones(2))
    c = qp.parameter("c", 2, np.ones(2))
    qp.minimize(sqnorm(x / s - c))
    qp.subject_to(between(-5, x, 5))
    tol = solver_tolerance(solver)
    with qp.loop(solver) as loop:
        s0 = np.array([2.0, 4.0])
        assert np.abs(loop.step(s=s0).x - s0).max() <= tol.atol + tol.rtol * 4
        with pytest.raises(InputError, match="division by zero.*`s`"):
            loop.step(s=np.array([0.0, 1.0]))
        np.testing.assert_array_equal(loop.values["s"], s0)
        assert np.abs(loop.step().x - s0).max() <= tol.atol + tol.rtol * 4

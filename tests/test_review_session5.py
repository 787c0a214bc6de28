"""A cold review of session 5's landings (issues 17, 18, 22), as a host program and a new user would try them.

Each test names one defect found on 04ad08d and fails there for the reason its docstring states. Ground
truth is independent of the code under test: the box QP ``min ||x - c||^2, -hi <= x <= hi`` has the
optimum ``clip(c, -hi, hi)``; a refused value must leave the loop's state as it was (the next step equals
a step at the old values); library calls must emit no warning the caller did not cause.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from qpcontrol import QP, InputError, between, sqnorm
from qpcontrol.tolerances import EXACT


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "cache"))


def _box(n=3, name="c"):
    """min ||x - c||^2 s.t. -hi <= x <= hi: the optimum is clip(c, -hi, hi)."""
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter(name, n, np.zeros(n))
    hi = qp.parameter("hi", n, np.ones(n))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-hi, x, hi), name="box")
    return qp, x


# ------------------------------------------------------------------------------------------- issue 17: loop.step
def test_loop_step_refuses_a_ragged_value_with_an_input_error_and_changes_nothing():
    """A ragged list for the second parameter escaped as numpy's bare ValueError, and the first
    parameter's new value stayed in the loop's vector: the next ``step()`` solved at values the caller
    was told were refused (x = 0.3 instead of 0)."""
    qp, _ = _box()
    loop = qp.loop("daqp")
    with pytest.raises(InputError, match="hi"):
        loop.step(c=np.full(3, 0.3), hi=[1.0, [1.0], 1.0])
    np.testing.assert_array_equal(loop.values["c"], np.zeros(3))
    np.testing.assert_allclose(loop.step().x, np.zeros(3), atol=EXACT.atol)


@pytest.mark.parametrize("huge", [1e160, 1e200, 1e308])
def test_loop_step_with_a_huge_finite_value_emits_no_overflow_warning(huge):
    """The finiteness check ``z.dot(z)`` overflowed above 1e154 and emitted numpy's RuntimeWarning
    ('overflow encountered in dot') into the caller's program -- under ``-W error`` (pytest's
    filterwarnings = error) a raised RuntimeWarning instead of the answer.  The value is finite: the
    step must answer (clip to the box, here bound by hi) with no warning."""
    qp, _ = _box()
    loop = qp.loop("daqp")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = loop.step(c=np.zeros(3), hi=np.full(3, huge))
    np.testing.assert_allclose(sol.x, np.zeros(3), atol=EXACT.atol)
    assert sol.path == "loop:daqp:interpreted"


def test_loop_step_takes_a_parameter_named_self():
    """``QP.parameter("self", ...)`` is accepted, but ``loop.step(self=...)`` raised
    ``TypeError: got multiple values for argument 'self'`` (the method's own ``self`` was not
    positional-only)."""
    qp, _ = _box(2, name="self")
    loop = qp.loop("daqp")
    sol = loop.step(self=np.array([0.5, 3.0]))
    np.testing.assert_allclose(sol.x, [0.5, 1.0], atol=EXACT.atol)

"""numpy functions on DSL expressions: np.sum is exact, everything else is a UsageError saying what to write."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, sqnorm
from qpcontrol.exceptions import QPControlError, UsageError
from qpcontrol.tolerances import EXACT


def _xy(rng):
    qp = QP()
    x = qp.variable("x", (2, 3))
    return qp, x, rng.standard_normal((2, 3))


@pytest.mark.parametrize("axis", [None, 0, 1, -1], ids=["all", "axis0", "axis1", "axis-1"])
def test_np_sum_is_the_sum_of_the_entries(rng, axis):
    """Evaluated at a point by fixing x to it with equality constraints, np.sum(2x + 1) equals numpy's own sum."""
    qp, x, v = _xy(rng)
    e = np.sum(2 * x + 1.0, axis=axis) if axis is not None else np.sum(2 * x + 1.0)
    qp.subject_to(x == v)
    qp.minimize(sqnorm(x))
    sol = qp.solve("kkt")
    np.testing.assert_allclose(sol[e], np.sum(2 * v + 1.0, axis=axis), rtol=EXACT.rtol, atol=EXACT.atol)


def test_shape_ndim_size_read_the_expression(rng):
    _, x, _ = _xy(rng)
    assert (np.shape(x), np.ndim(x), np.size(x)) == ((2, 3), 2, 6)
    assert np.shape(x[0]) == (3,)


@pytest.mark.parametrize("call, pattern", [
    (lambda x: np.mean(x), r"`np\.mean` does not apply to qpcontrol expressions.*x\.sum\(\) / x\.size"),
    (lambda x: np.dot(np.ones(3), x[0]), r"`np\.dot` does not apply.*A @ x"),
    (lambda x: np.concatenate([x[0], x[1]]), r"`np\.concatenate`.*qpcontrol\.qp\.concatenate"),
    (lambda x: np.linalg.norm(x), r"`np\.linalg\.norm`.*sqnorm"),
    (lambda x: np.max(x), r"`np\.max` does not apply"),
    (lambda x: np.sum(x, axis=(0, 1)), r"`axis` must be None or an integer; got \(0, 1\)"),
    (lambda x: np.sum(x, keepdims=True), r"`np\.sum\(expr\)` takes only `axis`"),
    (lambda x: np.sum(sqnorm(x[0])), r"`np\.sum` does not apply to a quadratic objective"),
], ids=["mean", "dot", "concatenate", "norm", "max", "tuple-axis", "keepdims", "objective"])
def test_other_numpy_functions_raise_a_usage_error(rng, call, pattern):
    """np.mean(x) used to return x itself and np.dot(a, x) an object array: silent wrong answers."""
    _, x, _ = _xy(rng)
    with pytest.raises(UsageError, match=pattern) as info:
        call(x)
    assert isinstance(info.value, QPControlError)
    assert x.shape == (2, 3) and x.size == 6

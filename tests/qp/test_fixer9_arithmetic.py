"""Parameter arithmetic the DSL can represent: ``/`` by a constant or parameter, integer powers as products
(tester9 defect 9); a clear typed error for the rest, and parametric ``batch_matmul`` operands (defect 10).

Ground truth: ``min |x - c|^2`` is solved by ``x = c``, with ``c`` computed by numpy from the parameter values,
before and after an update (the replay) and on the general compile.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, sqnorm
from qpcontrol.qp import batch_matmul
from qpcontrol.exceptions import DimensionError, InputError, UsageError
from qpcontrol.tolerances import EXACT, HIGH

FORMS = {
    "a / 2": (lambda a, s: a / 2, lambda a, s: a / 2),
    "a / s": (lambda a, s: a / s, lambda a, s: a / s),
    "1 / s": (lambda a, s: 1 / s + 0 * a[:], lambda a, s: 1 / s + 0 * a),
    "1 / a[:]": (lambda a, s: 1 / a[:], lambda a, s: 1 / a),
    "[1, 3] / a": (lambda a, s: np.array([1.0, 3.0]) / a, lambda a, s: np.array([1.0, 3.0]) / a),
    "s ** 2": (lambda a, s: s ** 2 * a, lambda a, s: s ** 2 * a),
    "a ** 3": (lambda a, s: a ** 3, lambda a, s: a ** 3),
    "a ** -2": (lambda a, s: a ** -2, lambda a, s: a ** -2.0),
    "s ** 0": (lambda a, s: s ** 0 + a, lambda a, s: 1.0 + a),
    "a[:] ** 2 / s": (lambda a, s: a[:] ** 2 / s, lambda a, s: a ** 2 / s),
}


@pytest.mark.parametrize("form", sorted(FORMS))
def test_parameter_quotients_and_integer_powers_solve_as_their_values(form):
    dsl, ref = FORMS[form]
    qp = QP()
    x = qp.variable("x", 2)
    a, s = qp.parameter("a", 2, [1.0, 2.0]), qp.parameter("s", (), 2.0)
    qp.minimize(sqnorm(x - dsl(a, s)))
    for av, sv in (([1.0, 2.0], 2.0), ([-0.5, 3.0], 0.25), ([4.0, -1.5], -3.0)):
        qp.update(a=av, s=sv)
        want = ref(np.array(av), sv)
        np.testing.assert_allclose(qp.solve("clarabel")[x], want, rtol=HIGH.rtol, atol=HIGH.atol)
        np.testing.assert_allclose(qp.compile().q, qp.compile(replay=False).q, rtol=EXACT.rtol, atol=EXACT.atol)


def test_unsupported_powers_and_quotients_are_typed_errors_saying_what_to_write():
    qp = QP()
    x = qp.variable("x", 2)
    s = qp.parameter("s", (), 2.0)
    with pytest.raises(UsageError, match="only integer powers of a parameter"):
        s ** 0.5
    with pytest.raises(UsageError, match="exponent is not supported"):
        2 ** s
    with pytest.raises(InputError, match="a power of an expression of variables is not affine"):
        x ** 2
    with pytest.raises(InputError, match="division by an expression is not affine"):
        1 / x


_STACKS = {
    "B * s": (lambda B, s, X: batch_matmul(B * s, X), lambda Bv, sv: Bv * sv),
    "B[:]": (lambda B, s, X: batch_matmul(B[:], X), lambda Bv, sv: Bv),
    "ones * s": (lambda B, s, X: batch_matmul(np.ones((2, 3, 3)) * s, X), lambda Bv, sv: np.ones((2, 3, 3)) * sv),
}


@pytest.mark.parametrize("form", sorted(_STACKS))
def test_batch_matmul_with_parametric_operands_solves_as_its_value(form):
    """``batch_matmul(B * s, X)`` etc.: min |B_k X_k - t_k|^2 + 0.01 |X|^2 is solved by the regularised normal
    equations of each stage, with ``B_k`` the value (numpy, ``lstsq`` of the whitened stack)."""
    dsl, ref = _STACKS[form]
    rng = np.random.default_rng(4)
    qp = QP()
    X = qp.variable("X", (2, 3))
    B, s = qp.parameter("B", (2, 3, 3), rng.standard_normal((2, 3, 3))), qp.parameter("s", (), 2.0)
    t = rng.standard_normal((2, 3))
    qp.minimize(sqnorm(dsl(B, s, X) - t) + sqnorm(X, 1e-2))
    for Bv, sv in ((B.value, 2.0), (rng.standard_normal((2, 3, 3)), -0.5), (rng.standard_normal((2, 3, 3)), 3.0)):
        qp.update(B=Bv, s=sv)
        M = ref(Bv, sv)
        want = [np.linalg.lstsq(np.vstack([M[k], 0.1 * np.eye(3)]), np.concatenate([t[k], np.zeros(3)]),
                                rcond=None)[0] for k in range(2)]
        np.testing.assert_allclose(qp.solve("clarabel")[X], want, rtol=HIGH.rtol, atol=HIGH.atol)


def test_batch_matmul_of_a_variable_stack_is_a_typed_error_naming_mats():
    qp = QP()
    X = qp.variable("X", (2, 3))
    Y = qp.variable("Y", (2, 9))
    with pytest.raises(InputError, match="batch_matmul: `mats` must be constant"):
        batch_matmul(Y.reshape(2, 3, 3), X)
    with pytest.raises(DimensionError, match="batch_matmul needs matrices"):
        batch_matmul(qp.parameter("C", (2, 3), np.ones((2, 3))) * 1.0, X)

"""The planar arm: CasADi Jacobians against finite differences, dynamics against the textbook two-link formulas."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from qpcontrol.exceptions import DimensionError, InputError, QPControlError
from qpcontrol.models import PlanarArm
from qpcontrol.tolerances import EXACT, HIGH, ROUNDOFF


def test_jacobian_against_finite_differences(rng):
    arm = PlanarArm([0.5, 0.4, 0.3])
    q = rng.standard_normal(3)
    J = arm.evaluate("jacobian", q)
    h = 1e-6
    fd = np.column_stack([(arm.evaluate("fk", q + h * e) - arm.evaluate("fk", q - h * e)) / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(J, fd, atol=100 * EXACT.atol)
    qd = rng.standard_normal(3)
    Jdot_fd = (arm.evaluate("jacobian", q + h * qd) - arm.evaluate("jacobian", q - h * qd)) / (2 * h)
    np.testing.assert_allclose(arm.evaluate("jacobian_dot", q, qd), Jdot_fd, atol=HIGH.atol)


def test_two_link_dynamics_textbook(rng):
    l1, l2, m1, m2, g = 0.7, 0.5, 1.3, 0.8, 9.81
    arm = PlanarArm([l1, l2], [m1, m2], gravity=g)
    q, qd = rng.standard_normal(2), rng.standard_normal(2)
    lc1, lc2 = l1 / 2, l2 / 2
    I1, I2 = m1 * l1**2 / 12, m2 * l2**2 / 12
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    M = np.array([
        [m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2, m2 * (lc2**2 + l1 * lc2 * c2) + I2],
        [m2 * (lc2**2 + l1 * lc2 * c2) + I2, m2 * lc2**2 + I2],
    ])
    h = m2 * l1 * lc2 * s2
    coriolis = np.array([-h * (2 * qd[0] * qd[1] + qd[1] ** 2), h * qd[0] ** 2])
    grav = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * np.cos(q[0] + q[1]),
                     m2 * lc2 * g * np.cos(q[0] + q[1])])
    np.testing.assert_allclose(arm.evaluate("mass_matrix", q), M, rtol=100 * ROUNDOFF.rtol)
    np.testing.assert_allclose(arm.evaluate("bias", q, qd), -(coriolis + grav), rtol=100 * ROUNDOFF.rtol, atol=100 * ROUNDOFF.atol)


def test_bad_lengths():
    with pytest.raises(InputError, match="lengths"):
        PlanarArm([0.5, -0.1])


@pytest.mark.parametrize("name, args, exc, pattern", [
    ("fk", (np.ones(2),), DimensionError, r"`q` must have shape \(3,\); got shape \(2,\)"),
    ("bias", (np.ones(3), np.ones(4)), DimensionError, r"`qd` must have shape \(3,\); got shape \(4,\)"),
    ("jacobian_dot", (np.ones(3),), InputError, r"`jacobian_dot` takes 2 inputs \(q, qd\); got 1"),
    ("pose", (np.ones(3),), InputError, r"`name` must be one of \['fk', 'jacobian'"),
], ids=["short-q", "long-qd", "arity", "no-pose"])
def test_evaluate_rejects_bad_input_unchanged(name, args, exc, pattern):
    arm = PlanarArm([0.5, 0.4, 0.3])
    copies = [a.copy() for a in args]
    with pytest.raises(exc, match=pattern):
        arm.evaluate(name, *args)
    for a, c in zip(args, copies):
        np.testing.assert_array_equal(a, c)
    assert arm.n == arm.dof == 3


@pytest.mark.parametrize("kwargs, exc, pattern", [
    ({"gravity": float("nan")}, InputError, r"`gravity` is NaN"),
    ({"gravity": float("inf")}, InputError, r"`gravity` is infinite"),
    ({"gravity": -9.81}, InputError, r"`gravity` must be a magnitude >= 0.*got -9\.81"),
    ({"gravity": "9.81"}, InputError, r"`gravity` must be real numeric data; got dtype <U4"),
    ({"gravity": [9.81, 0.0]}, DimensionError, r"`gravity` must be a scalar"),
    ({"lengths": [0.5, float("nan")]}, InputError, r"`lengths\[1\]` is NaN"),
    ({"lengths": [0.5, float("inf")]}, InputError, r"`lengths\[1\]` is infinite"),
    ({"lengths": [0.5, 0.0]}, InputError, r"`lengths` must be positive"),
    ({"lengths": []}, InputError, r"`lengths` must hold at least one link length"),
    ({"lengths": ["0.5", "0.4"]}, InputError, r"`lengths` must be real numeric data; got dtype <U3"),
    ({"masses": [1.0, float("nan")]}, InputError, r"`masses\[1\]` is NaN"),
    ({"masses": [1.0, float("inf")]}, InputError, r"`masses\[1\]` is infinite"),
    ({"masses": [1.0, 0.0]}, InputError, r"`masses` must be positive"),
    ({"masses": [1.0]}, DimensionError, r"`masses` must have shape \(2,\)"),
], ids=lambda v: str(v) if not isinstance(v, dict) else "-".join(f"{k}={w}" for k, w in v.items()))
def test_bad_physical_parameters_are_rejected_unchanged(kwargs, exc, pattern):
    args = {"lengths": [0.5, 0.4], **kwargs}
    before = copy.deepcopy(args)  # floats are shared, so NaN entries compare equal by identity
    with pytest.raises(exc, match=pattern) as info:
        PlanarArm(**args)
    assert isinstance(info.value, QPControlError)
    assert args == before


def test_zero_gravity_is_a_gravity_free_arm(rng):
    """g = 0 is allowed: the bias force is then the Coriolis part alone, the g = 9.81 one minus its gravity part."""
    q, qd = rng.standard_normal(2), rng.standard_normal(2)
    heavy, free = PlanarArm([0.7, 0.5], gravity=9.81), PlanarArm([0.7, 0.5], gravity=0.0)
    static = PlanarArm([0.7, 0.5], gravity=9.81).evaluate("bias", q, np.zeros(2))  # -g(q): no velocity terms
    np.testing.assert_allclose(free.evaluate("bias", q, qd), heavy.evaluate("bias", q, qd) - static,
                               rtol=100 * ROUNDOFF.rtol, atol=100 * ROUNDOFF.atol)

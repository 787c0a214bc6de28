"""Task costs (eqs. 47-49, 66-68) against the exact task errors they expand."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol import PlanarArm
from qpcontrol.exceptions import DimensionError, InputError, QPControlError
from qpcontrol.laws.lqg.task_costs import (
    DynamicTask, KinematicTask, dynamic_task_costs, kinematic_task_costs, task_cost, task_cost_gradient,
)
from qpcontrol.tolerances import EXACT

from .problems import exact_gradient, reaching_tasks

T = 10


def test_task_costs_eq48_49_are_the_quadratic_expansion(rng):
    """x'Rx - 2r'x equals ||y* - phi(q_hat) - J (q - q_hat)||^2_{C^-1} up to a constant in q."""
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)[:1]
    q_hat = rng.standard_normal((T + 1, 3))
    R, r = kinematic_task_costs(tasks, q_hat)
    t = T
    J = arm.evaluate("jacobian", q_hat[t])
    y = arm.evaluate("fk", q_hat[t])
    C_inv = 1e3 * np.eye(2)

    def exact(qv):
        e = np.array([0.3, 0.9]) - y - J @ (qv - q_hat[t])
        return e @ C_inv @ e

    q1, q2 = rng.standard_normal(3), rng.standard_normal(3)
    quad = lambda qv: qv @ R[t] @ qv - 2 * r[t] @ qv  # noqa: E731
    assert quad(q1) - quad(q2) == pytest.approx(exact(q1) - exact(q2), rel=EXACT.rtol)


def test_dynamic_task_costs_eq67_68(rng):
    arm = PlanarArm([0.5, 0.4])
    task = DynamicTask(arm.fk, [0.5, 0.2], [0.1, -0.1], rho=10.0, nu=2.0)
    q_hat = rng.standard_normal((3, 2))
    R, r = dynamic_task_costs([task], q_hat)
    J, y = arm.evaluate("jacobian", q_hat[1]), arm.evaluate("fk", q_hat[1])
    x1, x2 = rng.standard_normal(4), rng.standard_normal(4)

    def exact(x):
        q, qd = x[:2], x[2:]
        return 10 * np.sum((np.array([0.5, 0.2]) - y - J @ (q - q_hat[1])) ** 2) + 2 * np.sum((np.array([0.1, -0.1]) - J @ qd) ** 2)

    quad = lambda x: x @ R[1] @ x - 2 * r[1] @ x  # noqa: E731
    assert quad(x1) - quad(x2) == pytest.approx(exact(x1) - exact(x2), rel=EXACT.rtol)


def test_exact_cost_gradient_against_casadi_ad(rng):
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)
    q = rng.standard_normal((T + 1, 3))
    H = 10 * np.eye(3) + np.diag([1.0, 2.0, 3.0])
    g, scale = task_cost_gradient(tasks, H, q)
    ref = exact_gradient(tasks, H, q)
    np.testing.assert_allclose(g, ref, rtol=EXACT.rtol, atol=EXACT.atol * max(1.0, scale))



def _nan_at(a, idx):
    a = np.array(a, dtype=float)
    a[idx] = np.nan
    return a


def _kinematic_case(case):
    """(tasks, q_hat, arrays to check unchanged) with one bad entry, for the negative tests."""
    arm = PlanarArm([0.5, 0.4, 0.3])
    q_hat = np.tile([0.3, 0.2, 0.1], (T + 1, 1))
    target, prec = np.tile([0.3, 0.9], (T + 1, 1)), np.full(T + 1, 10.0)
    if case == "nan-target":
        target = _nan_at(target, (4, 1))
    elif case == "nan-precision":
        prec = _nan_at(prec, 3)
    elif case == "nan-precision-matrix":
        prec = _nan_at(np.eye(2), (0, 1))
    elif case == "nan-q_hat":
        q_hat = _nan_at(q_hat, (2, 0))
    elif case == "string-target":
        target = np.array(["0.3", "0.9"])
    elif case == "wrong-shape-target":
        target = np.array([0.3, 0.9, 0.1])
    return [KinematicTask(arm.fk, target, prec)], q_hat, [target, prec, q_hat]


@pytest.mark.parametrize("case, exc, pattern", [
    ("nan-target", InputError, r"`tasks\[0\]\.target\[4, 1\]` is NaN"),
    ("nan-precision", InputError, r"`tasks\[0\]\.precision\[3\]` is NaN"),
    ("nan-precision-matrix", InputError, r"`tasks\[0\]\.precision\[0, 1\]` is NaN"),
    ("nan-q_hat", InputError, r"`q_hat\[2, 0\]` is NaN"),
    ("string-target", InputError, r"`tasks\[0\]\.target` must be real numeric data; got dtype <U3"),
    ("wrong-shape-target", DimensionError, r"`tasks\[0\]\.target` must be \(2,\) or \(\d+, 2\); got \(\d+, 3\)"),
])
def test_kinematic_task_costs_reject_nan_and_strings_unchanged(case, exc, pattern):
    tasks, q_hat, arrays = _kinematic_case(case)
    copies = [np.array(a, copy=True) for a in arrays]
    with pytest.raises(exc, match=pattern) as info:
        kinematic_task_costs(tasks, q_hat)
    assert isinstance(info.value, QPControlError)
    for a, c in zip(arrays, copies):
        np.testing.assert_array_equal(a, c)


def test_kinematic_task_costs_reject_a_non_task_and_a_map_that_is_not_finite():
    arm = PlanarArm([0.5, 0.4])
    q_hat = np.zeros((3, 2))
    with pytest.raises(InputError, match=r"`tasks\[0\]` must be a KinematicTask; got (Model)?Function"):
        kinematic_task_costs([arm.fk], q_hat)
    with pytest.raises(InputError, match=r"`tasks` must be a sequence of KinematicTask; got KinematicTask"):
        kinematic_task_costs(KinematicTask(arm.fk, [0.1, 0.2], 1.0), q_hat)
    z = ca.SX.sym("q", 2)
    log_map = ca.Function("logmap", [z], [ca.log(z)])  # -inf at q = 0, a finite input
    with pytest.raises(InputError, match=r"task `logmap` is not finite at step 0"):
        kinematic_task_costs([KinematicTask(log_map, [0.1, 0.2], 1.0)], q_hat)
    np.testing.assert_array_equal(q_hat, np.zeros((3, 2)))


@pytest.mark.parametrize("field, value, pattern", [
    ("target", [np.nan, 0.2], r"`tasks\[0\]\.target\[0\]` is NaN"),
    ("velocity_target", [0.0, np.inf], r"`tasks\[0\]\.velocity_target\[1\]` is infinite"),
    ("rho", np.nan, r"`tasks\[0\]\.rho` is NaN"),
    ("nu", [1.0, np.nan, 1.0], r"`tasks\[0\]\.nu\[1\]` is NaN"),
    ("rho", "10", r"`tasks\[0\]\.rho` must be real numeric data; got dtype <U2"),
    ("target", [0.5, 0.2, 0.1], r"`tasks\[0\]\.target` must be \(2,\) or \(3, 2\); got shape \(3,\)"),
])
def test_dynamic_task_costs_reject_bad_task_data_unchanged(field, value, pattern):
    arm = PlanarArm([0.5, 0.4])
    data = {"target": [0.5, 0.2], "velocity_target": [0.1, -0.1], "rho": 10.0, "nu": 2.0, field: value}
    before = np.array(value, copy=True)
    q_hat = np.zeros((3, 2))
    with pytest.raises((InputError, DimensionError), match=pattern):
        dynamic_task_costs([DynamicTask(arm.fk, **data)], q_hat)
    np.testing.assert_array_equal(np.asarray(value), before)
    np.testing.assert_array_equal(q_hat, np.zeros((3, 2)))


def test_task_cost_validates_H_and_q():
    arm = PlanarArm([0.5, 0.4, 0.3])
    tasks = reaching_tasks(arm, T)
    q = np.zeros((T + 1, 3))
    H = np.eye(3)
    with pytest.raises(DimensionError, match=r"`H` must have shape \(3, 3\); got shape \(2, 2\)"):
        task_cost(tasks, np.eye(2), q)
    with pytest.raises(InputError, match=r"`q\[1, 2\]` is NaN"):
        task_cost_gradient(tasks, H, _nan_at(q, (1, 2)))
    np.testing.assert_array_equal(q, np.zeros((T + 1, 3)))


def test_task_costs_that_overflow_are_refused_by_step():
    """A precision near 1e308 times a target of 10 overflows r; it used to come back as inf with a RuntimeWarning."""
    arm = PlanarArm([0.5, 0.4])
    q_hat = np.zeros((3, 2))
    prec = np.array([0.0, 0.0, 1e308])
    before = prec.copy()
    with pytest.raises(InputError, match=r"the task costs overflow at step 2: `q_hat\[2\]`, a target or a precision"):
        kinematic_task_costs([KinematicTask(arm.fk, [10.0, 10.0], prec)], q_hat)
    with pytest.raises(InputError, match=r"the task costs overflow at step 2"):
        dynamic_task_costs([DynamicTask(arm.fk, [10.0, 10.0], [0.0, 0.0], prec, 1.0)], q_hat)
    np.testing.assert_array_equal(prec, before)

"""JointLimits: the one box of an IK step, against the velocity and position limits written out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import InputError, JointLimits
from qpcontrol.tolerances import ROUNDOFF


def test_box_is_the_intersection_of_velocity_and_position_limits():
    lim = JointLimits(dq_min=-np.ones(3), dq_max=np.ones(3), q_min=-2 * np.ones(3), q_max=2 * np.ones(3), dt=0.5)
    lo, hi = lim.box(3, np.array([1.9, 0.0, -1.8]))
    # by hand: max(-1, (-2 - q)/0.5) and min(1, (2 - q)/0.5)
    np.testing.assert_allclose(lo, [-1.0, -1.0, -0.4], rtol=ROUNDOFF.rtol, atol=ROUNDOFF.atol)
    np.testing.assert_allclose(hi, [0.2, 1.0, 1.0], rtol=ROUNDOFF.rtol, atol=ROUNDOFF.atol)


def test_position_outside_its_limits_gives_an_empty_box_not_an_error():
    lim = JointLimits(dq_min=-np.ones(1), dq_max=np.ones(1), q_max=np.zeros(1), dt=0.1)
    lo, hi = lim.box(1, np.array([0.5]))  # 0.5 beyond q_max: one step of 0.1 at speed 1 cannot come back
    assert lo[0] > hi[0]  # the QP built with it reports 'infeasible'


@pytest.mark.parametrize("kwargs, message", [
    (dict(dq_min=[1.0, 2.0], dq_max=[0.0, 3.0]), r"`limits.dq_min\[0\]` = 1 exceeds `limits.dq_max\[0\]` = 0"),
    (dict(q_min=[np.inf, -1.0]), r"`limits.q_min\[0\]` is \+inf"),
    (dict(dq_max=[1.0, -np.inf]), r"`limits.dq_max\[1\]` is -inf"),
    (dict(dq_min=[np.nan]), r"`limits.dq_min\[0\]` is NaN"),
    (dict(dt=0.0), "`limits.dt` must be positive"),
])
def test_bad_limits_are_rejected(kwargs, message):
    with pytest.raises(InputError, match=message):
        JointLimits(**kwargs)


def test_position_limits_need_the_configuration():
    with pytest.raises(InputError, match="need the configuration `q`"):
        JointLimits(q_max=np.ones(2)).box(2)

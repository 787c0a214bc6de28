"""ProxQP called directly: two-sided rows in its own form, multipliers in the program convention."""

from __future__ import annotations

import numpy as np
import pytest

import qpcontrol as qc
from qpcontrol import QP, between, sqnorm
from qpcontrol.testing import random_spd

from ..conftest import QP_SOLVERS

pytestmark = pytest.mark.skipif("proxqp" not in QP_SOLVERS, reason="proxsuite is not installed")


def test_two_sided_rows_bounds_and_equalities_agree_with_daqp(rng):
    """Random strictly convex QPs with two-sided rows, equality rows and bounds, updated and re-solved: the
    point and the multipliers of every constraint equal DAQP's (an exact active-set method)."""
    tol = qc.solver_tolerance("proxqp")
    qp = QP()
    x = qp.variable("x", 5, lb=-np.ones(5), ub=np.ones(5))
    t = qp.parameter("t", 5, np.zeros(5))
    qp.minimize(sqnorm(x - t, random_spd(rng, 5)))
    M = rng.standard_normal((3, 5))
    qp.subject_to(between(-0.5, M @ x, 0.5), name="two-sided")
    qp.subject_to(x[:2].sum() == 0.1, name="eq")
    for _ in range(6):
        qp.update(t=3 * rng.standard_normal(5))
        a, b = qp.solve("proxqp"), qp.solve("daqp")
        assert a.is_optimal and b.is_optimal, a.message
        np.testing.assert_allclose(a[x], b[x], rtol=tol.rtol, atol=tol.atol)
        scale = 1.0 + float(np.abs(b.z).max(initial=0.0)) + float(np.abs(b.y).max(initial=0.0))
        for name in ("two-sided", "eq"):
            np.testing.assert_allclose(a.dual(name), b.dual(name), rtol=0, atol=tol.atol * scale, err_msg=name)
        np.testing.assert_allclose(a.z, b.z, rtol=0, atol=tol.atol * scale)


def test_unknown_settings_are_refused():
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(x))
    with pytest.raises(qc.InputError, match="unknown proxqp setting"):
        qp.solve("proxqp", eps_absolute=1e-9)

"""The models' public functions (robot.fk, .jacobian, .bias, ...) refuse bad numeric input (issue 18); symbols pass.

Before the fix, ``PlanarArm(...).fk(q_nan)`` returned NaN and a wrong-length q raised CasADi's multi-line
RuntimeError; only ``evaluate`` validated.  Now the call itself does, while CasADi symbols (SX, MX; the DSL's
``apply`` and the QP builders) pass through and ``Function.buffer()`` is the plain CasADi one.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from qpcontrol.exceptions import DimensionError, InputError
from qpcontrol.models import ModelFunction, Panda, PlanarArm, from_urdf
from qpcontrol.qp import QP, apply

TWO_LINK = Path(__file__).resolve().parents[2] / "problems" / "robots" / "two_link.urdf"

ROBOTS = {"planar3": lambda: PlanarArm([1.0, 0.8, 0.5]), "panda": Panda, "urdf": lambda: from_urdf(TWO_LINK)}


@pytest.fixture(params=list(ROBOTS), scope="module")
def robot(request):
    return ROBOTS[request.param]()


@pytest.mark.parametrize("name", ["fk", "jacobian", "mass_matrix", "bias", "jacobian_dot"])
def test_nan_q_is_refused(robot, name):
    n = robot.n
    q = np.linspace(0.1, 0.2, n)
    q[1] = np.nan
    args = (q, np.zeros(n)) if name in ("bias", "jacobian_dot") else (q,)
    with pytest.raises(InputError, match=r"`q\[1\]` is NaN; expected finite data"):
        getattr(robot, name)(*args)
    assert np.isnan(q[1]) and q[0] == 0.1  # the input is unchanged


@pytest.mark.parametrize("name", ["fk", "jacobian", "bias"])
@pytest.mark.parametrize("delta", [-1, 1], ids=["short", "long"])
def test_wrong_length_names_the_input_and_both_shapes(robot, name, delta):
    n = robot.n
    bad = np.ones(n + delta)
    with pytest.raises(DimensionError, match=rf"`q` must have shape \({n},\); got shape \({n + delta},\)"):
        getattr(robot, name)(*((bad, np.zeros(n)) if name == "bias" else (bad,)))
    if name == "bias":
        with pytest.raises(DimensionError, match=rf"`qd` must have shape \({n},\); got shape \({n + delta},\)"):
            robot.bias(np.zeros(n), bad)


def test_arity_infinite_and_named_inputs(robot):
    n = robot.n
    with pytest.raises(InputError, match=r"`F` takes 2 inputs \(q, qd\); got 1"):
        robot.bias(np.zeros(n))
    with pytest.raises(InputError, match=r"`qd\[0\]` is infinite"):
        robot.bias(np.zeros(n), np.r_[np.inf, np.zeros(n - 1)])
    with pytest.raises(InputError, match=r"`q\[0\]` is NaN"):
        robot.fk(q=np.r_[np.nan, np.zeros(n - 1)])
    with pytest.raises(InputError, match=r"`phi` has the inputs \['q'\]; got 'x'"):
        robot.fk(x=np.zeros(n))


def test_numeric_values_are_the_plain_casadi_call(robot, rng):
    """The checked call returns what CasADi's own call returns (a DM), for arrays, lists and DM inputs."""
    q, qd = rng.standard_normal(robot.n), rng.standard_normal(robot.n)
    for name in robot.FUNCTIONS:
        f = getattr(robot, name)
        assert isinstance(f, ModelFunction) and isinstance(f, ca.Function)
        args = (q, qd) if f.n_in() == 2 else (q,)
        plain = ca.Function.__call__(f, *args)
        for form in (args, tuple(a.tolist() for a in args), tuple(ca.DM(a) for a in args)):
            out = f(*form)
            assert isinstance(out, ca.DM)
            np.testing.assert_array_equal(np.array(out), np.array(plain))


def test_symbols_pass_through(robot):
    """SX and MX arguments build expressions (the iterated linearisation, the DSL's apply) as before."""
    n = robot.n
    for sym in (ca.SX, ca.MX):
        q, qd = sym.sym("q", n), sym.sym("qd", n)
        y = robot.fk(q)
        assert isinstance(y, sym) and y.shape == robot.fk.size_out(0)
        assert isinstance(robot.bias(q, qd), sym)
        assert isinstance(robot.jacobian_dot(q, np.zeros(n)), sym)  # a symbol beside a number
    qp = QP()
    x = qp.variable("q", n)
    assert apply(robot.fk, x).shape == (robot.fk.size_out(0)[0],)


def test_buffer_is_casadis_own(robot, rng):
    """The benchmarks' fast path: ``buffer()`` is not overridden and fills the same numbers, unchecked."""
    assert type(robot.fk).buffer is ca.Function.buffer
    q = np.ascontiguousarray(rng.standard_normal(robot.n))
    out = np.zeros(robot.fk.numel_out(0))
    fb, run = robot.fk.buffer()
    fb.set_arg(0, memoryview(q))
    fb.set_res(0, memoryview(out))
    run()
    np.testing.assert_array_equal(out, robot.evaluate("fk", q))

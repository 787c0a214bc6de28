"""The lowering of a parametric problem (qp/lowering.py -> ParametricProgram): both evaluators against the general compile.

Ground truth: ``qp.compile(replay=False)``, the general assembly from scratch, after random updates of
every parameter; the CasADi symbols (the loop's numbers) and the numpy reference (``program(z)``) must
both equal it, entry by entry.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, JointLimits, UsageError, between, build_multitask_ik_qp, sqnorm
from qpcontrol.qp.lowering import lower
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT


def _lowered(qp):
    qp.compile()
    return lower(qp._replay, list(qp.parameters.values()), qp._variable_positions(qp.compile()))


def _z(low, values):
    z = np.array(low.z0)
    for name, (a, b) in zip(low.names, low.slices):
        if name in values:
            z[a:b] = np.ravel(values[name])
    return z


def _dense_numbers(low, z):
    import casadi as ca

    s = low.symbols
    f = ca.Function("f", [low.z_sym], [s.H, s.At, s.q, s.l, s.u, s.lb, s.ub, s.r, s.check])
    return [np.asarray(ca.DM(v)) for v in f(z[:low.width])]


def _assert_equal(got, want, what):
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    np.testing.assert_array_equal(np.isfinite(got), np.isfinite(want), err_msg=what)
    fin = np.isfinite(want)
    np.testing.assert_array_equal(got[~fin], want[~fin], err_msg=what)
    np.testing.assert_allclose(got[fin], want[fin], rtol=0, atol=EXACT.atol * (1 + np.abs(want[fin]).max(initial=0)),
                               err_msg=what)


def _ik(rng):
    n = 7
    lim = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=-2 * np.ones(n), q_max=2 * np.ones(n), dt=0.5)
    J, C, W = rng.standard_normal((3, n)), random_spd(rng, 3), random_spd(rng, n)

    def build():
        return build_multitask_ik_qp([J, np.eye(n)], [np.zeros(3), np.zeros(n)], [C, np.eye(n)], W, limits=lim,
                                     q=np.zeros(n))

    return build, lambda r: {"J0": r.standard_normal((3, n)), "ydot0": r.standard_normal(3),
                             "ydot1": r.standard_normal(n), "q": r.uniform(-2.5, 2.5, n)}


def _rows(rng):
    def build():
        qp = QP()
        x = qp.variable("x", 5)
        lo, hi = qp.parameter("lo", 5, -np.ones(5)), qp.parameter("hi", 5, np.ones(5))
        A, b = qp.parameter("A", (2, 5), np.ones((2, 5))), qp.parameter("b", 2, np.ones(2))
        qp.minimize(sqnorm(x - 3.0))
        qp.subject_to(between(lo, x, hi), name="box")
        qp.subject_to(x[1:3] <= 0.5 * hi[1:3], name="tighter")
        qp.subject_to(between(-b, A @ x + 1.0, b + 3.0), name="two-sided")
        return qp

    return build, lambda r: {"lo": -r.uniform(0.5, 2, 5), "hi": r.uniform(0.5, 2, 5), "b": r.uniform(1, 2, 2),
                             "A": r.standard_normal((2, 5))}


def _some_columns_unbounded(rng):
    def build():  # columns 3, 4 have no bound (lb -inf, ub +inf), column 1 two lower sides, column 0 two upper
        qp = QP()
        x = qp.variable("x", 5)
        t = qp.parameter("t", 5, np.ones(5))
        s = qp.parameter("s", 3, np.ones(3))
        qp.minimize(sqnorm(x - t))
        qp.subject_to(x[:3] >= -s, name="low")
        qp.subject_to(x[1] >= -0.5 * s[1], name="low again")
        qp.subject_to(x[:2] <= s[:2], name="high")
        qp.subject_to(x[0] <= 2 * s[2], name="high again")
        return qp

    return build, lambda r: {"t": r.standard_normal(5) * 2, "s": r.uniform(0.2, 2, 3)}


@pytest.mark.parametrize("case", [_ik, _rows, _some_columns_unbounded])
def test_both_evaluators_equal_the_general_compile(rng, case):
    build, values = case(rng)
    qp, twin = build(), build()
    low = _lowered(qp)
    for _ in range(6):
        v = values(rng)
        twin.update(**v)
        ref = twin.compile(replay=False)
        z = _z(low, v)
        H, At, q, l, u, lb, ub, r, check = _dense_numbers(low, z)
        assert float(check.ravel()[0]) == 0.0
        for got, want, what in ((H, ref.P.toarray(), "P"), (At.T, ref.C.toarray(), "C"), (q.ravel(), ref.q, "q"),
                                (l.ravel(), ref.l, "l"), (u.ravel(), ref.u, "u"), (lb.ravel(), ref.lb, "lb"),
                                (ub.ravel(), ref.ub, "ub"), (r.ravel(), [ref.r], "r")):
            _assert_equal(got, want, what)
        prog = low.program(z)
        for name in ("q", "l", "u", "lb", "ub"):
            _assert_equal(getattr(prog, name), getattr(ref, name), name)
        _assert_equal(prog.P.toarray(), ref.P.toarray(), "P")
        for name, cm in ref.constraints.items():  # bound ownership: the numpy reference's, the general compile's
            if cm.kind == "bounds":
                np.testing.assert_array_equal(prog.constraints[name].owns_upper, cm.owns_upper, err_msg=name)
                np.testing.assert_array_equal(prog.constraints[name].owns_lower, cm.owns_lower, err_msg=name)
    assert not any(p.version for p in qp.parameters.values())  # lowering assigns nothing


def test_an_evaluator_that_disagrees_with_the_reference_is_refused(rng, monkeypatch):
    import qpcontrol.qp.lowering as lowering

    real = lowering._symbols

    def off(replay, z):
        s = real(replay, z)
        return type(s)(**{**s.__dict__, "q": s.q * (1 + 1e-6)})

    monkeypatch.setattr(lowering, "_symbols", off)
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x - qp.parameter("t", 3, np.ones(3))))
    with pytest.raises(UsageError, match="`q` differs"):
        qp.loop("daqp")

"""The daqp engine's call of DAQP (qpcontrol.loop.daqp): settings passed by position are the keyword call.

Ground truth: ``daqp.solve(H, f, A, bupper, blower, sense, **settings)``, DAQP's documented keyword call,
on the numbers the loop's step wrote into its buffers; and, for the argument builder, a hand-written
signature and the tuples expected from it.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, Status, between, sqnorm
from qpcontrol.loop.daqp import _positional


def _fake(H, f, A, bupper, blower=None, sense=None, alpha=1.0, beta=2, gamma="g", delta=None):
    """A stand-in with daqp.solve's leading arguments."""


def test_settings_become_the_positional_tail_with_the_defaults_between():
    assert _positional(_fake, {}) == ()
    assert _positional(_fake, {"alpha": 0.5}) == (0.5,)
    assert _positional(_fake, {"gamma": "x"}) == (1.0, 2, "x")
    assert _positional(_fake, {"delta": 7, "alpha": 3.0}) == (3.0, 2, "g", 7)
    with pytest.raises(ValueError, match="omega"):
        _positional(_fake, {"omega": 1})
    with pytest.raises(ValueError, match="sense"):
        _positional(_fake, {"sense": 1})  # an argument before the settings is not a setting


def _qp(rng, n=6):
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter("c", n, np.zeros(n))
    a = qp.parameter("a", n, np.ones(n))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1.0, x, 1.0), name="box")
    qp.subject_to(a @ x <= 0.5, name="row")
    return qp


@pytest.mark.parametrize("settings", [{}, {"primal_tol": 1e-8}, {"iter_limit": 3}, {"eps_prox": 0.0, "dual_tol": 1e-10},
                                      {"primal_tol": 1e-9, "pivot_tol": 1e-7, "cycle_tol": 5, "fval_bound": 1e20}])
def test_each_step_is_daqps_keyword_call_bit_for_bit(rng, settings):
    import daqp

    qp = _qp(rng)
    with qp.loop("daqp", settings=settings) as loop:
        merged = dict(loop._step.settings)
        for k in range(15):
            c, a = 2.0 * rng.standard_normal(6), rng.standard_normal(6)
            sol = loop.step(c=c, a=a)
            st = loop._step
            x, _, exitflag, info = daqp.solve(st.H, st.f, st.A, st.bu, st.bl, st.sense, **merged)
            if sol.path.startswith("loop:"):
                assert sol.status == Status.OPTIMAL and sol.raw_status == exitflag
                assert sol.iterations == info["iterations"]
                np.testing.assert_array_equal(sol.x, x)
                np.testing.assert_array_equal(np.concatenate((sol.z, sol.y)), info["lam"])
            else:  # declined: DAQP did not say optimal with these settings
                assert exitflag not in (1, 2) or sol.path == "general:fallback(residual)", sol.path

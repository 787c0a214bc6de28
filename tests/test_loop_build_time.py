"""info["build_time"] counts the whole of QP.loop: the assembly and lowering too (tester defect 15).

Ground truth: the wall-clock span of the ``qp.loop(...)`` call (an upper bound) and a lowering made to last
at least ``PAUSE`` seconds (``time.sleep`` inside it: a lower bound the old count, which started in
ControlLoop after the lowering, did not reach).  Accounting, not speed: nothing here is compared with a target.
"""

from __future__ import annotations

import time

import numpy as np

from qpcontrol import QP, between, sqnorm
from qpcontrol.qp import lowering

PAUSE = 0.3


def test_build_time_spans_the_lowering(monkeypatch):
    real = lowering.lower

    def slow_lower(*args, **kwargs):
        time.sleep(PAUSE)
        return real(*args, **kwargs)

    monkeypatch.setattr(lowering, "lower", slow_lower)
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1.0, x, 1.0))
    t0 = time.perf_counter()
    loop = qp.loop("daqp")
    wall = time.perf_counter() - t0
    assert PAUSE <= loop.info["build_time"] <= wall
    loop.close()

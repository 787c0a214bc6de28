"""The box QP several loop tests share: min ||x - c||^2 s.t. -1 <= x <= 1, whose minimiser is clip(c, -1, 1)."""

from __future__ import annotations

import numpy as np

from qpcontrol import QP, between, sqnorm

#: the parameter's value at creation; clip(C0, -1, 1) = (0.5, 1, -1)
C0 = (0.5, 2.0, -3.0)


def clip_box_qp():
    """``(qp, x, c)`` for the box QP of the module docstring, ``c = C0``."""
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.array(C0))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1.0, x, 1.0))
    return qp, x, c

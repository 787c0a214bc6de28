"""Solutions compare by identity, so a host program's ``sol in answers`` works (tester defect 12).

Ground truth: Python's identity semantics (``a == a``, ``a != b`` for two objects, ``in`` by identity).
"""

from __future__ import annotations

import numpy as np

from qpcontrol import QP, between, sqnorm


def test_solutions_compare_by_identity_general_and_loop():
    qp = QP()
    x = qp.variable("x", 3)
    c = qp.parameter("c", 3, np.zeros(3))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1.0, x, 1.0))
    qp.update(c=np.array([0.5, 2.0, -3.0]))
    a, b = qp.solve("daqp"), qp.solve("daqp")
    with qp.loop("daqp") as loop:
        s, t = loop.step(), loop.step()
    assert np.array_equal(a.x, b.x) and np.array_equal(s.x, t.x)  # equal answers, still distinct objects
    assert a == a and s == s
    assert a != b and s != t and a != s
    assert b in [a, b] and s not in [a, b, t]
    assert len({a, b, s, t, a}) == 4

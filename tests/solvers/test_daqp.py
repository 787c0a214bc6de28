"""DAQP called directly: infinite sides passed as they are mean what DAQP's own 1e30 means."""

from __future__ import annotations

import numpy as np
import pytest

daqp = pytest.importorskip("daqp")


def test_infinite_sides_equal_daqps_own_infinity(rng):
    """The adapter passes ``inf`` sides unclipped; DAQP documents |b| >= 1e30 as no side: the same answers."""
    for _ in range(100):
        n, m = 5, 3
        M = rng.standard_normal((n, n))
        H, f, A = M @ M.T + 0.1 * np.eye(n), 3 * rng.standard_normal(n), rng.standard_normal((m, n))
        bu, bl = rng.random(n + m), -rng.random(n + m)
        bu[rng.random(n + m) < 0.4], bl[rng.random(n + m) < 0.4] = np.inf, -np.inf
        sense = np.zeros(n + m, dtype=np.int32)
        x1, _, e1, i1 = daqp.solve(H, f, A, bu.copy(), bl.copy(), sense.copy())
        x2, _, e2, i2 = daqp.solve(H, f, A, np.minimum(bu, 1e30), np.maximum(bl, -1e30), sense.copy())
        assert e1 == e2
        np.testing.assert_array_equal(x1, x2)
        np.testing.assert_array_equal(i1["lam"], i2["lam"])

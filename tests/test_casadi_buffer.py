"""Binding numpy arrays to CasADi Function buffers."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from qpcontrol._casadi_buffer import bind, buffered


def test_a_buffered_function_reads_and_writes_the_bound_arrays():
    x = ca.SX.sym("x", 2, 2)
    f = ca.Function("f", [x], [2 * x.T])
    a, out = np.array([[1.0, 2.0], [3.0, 4.0]]), np.zeros(4)
    _, run = buffered(f, [a], [out])
    run()
    # the buffer holds column-major nonzeros: a row-major array is read as its transpose
    np.testing.assert_array_equal(out.reshape(2, 2, order="F"), 2 * a)
    a[0, 1] = 10.0
    run()
    assert out.reshape(2, 2, order="F")[0, 1] == 20.0


def test_only_contiguous_float64_arrays_bind():
    f = ca.Function("f", [ca.SX.sym("x", 3)], [ca.SX.sym("x", 3) * 0])
    fb, _ = f.buffer()
    for bad in (np.zeros(6)[::2], np.zeros(3, dtype=np.float32), np.asfortranarray(np.zeros((3, 2)))):
        with pytest.raises(ValueError, match="C-contiguous float64"):  # an F-ordered array would read differently
            bind(fb, 0, bad)

"""The boundary validators: real numeric data only, cast on a copy, messages that name the argument."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol._validation import (
    as_array, as_matrix, as_scalar, as_sequence, as_symmetric, as_vector, require_psd, symmetrize,
)
from qpcontrol.exceptions import InputError, QPControlError

_CALLS = {
    "as_scalar": lambda v: as_scalar(v, "w"),
    "as_vector": lambda v: as_vector(v, "w"),
    "as_matrix": lambda v: as_matrix(v, "w"),
    "as_symmetric": lambda v: as_symmetric(v, "w"),
    "as_array": lambda v: as_array(v, "w"),
    "as_sequence": lambda v: as_sequence([v], "w", 1, 0),
}


@pytest.mark.parametrize("value, dtype", [
    ("1.0", "<U3"), (["1", "2"], "<U1"), ([["1", "0"], ["0", "1"]], "<U1"), (np.array([b"1"]), "|S1"),
    ([1.0 + 0j], "complex128"), ([object()], "object"),
], ids=["str", "str-list", "str-matrix", "bytes", "complex", "object"])
@pytest.mark.parametrize("fn", sorted(_CALLS))
def test_non_numeric_data_is_rejected_by_name(fn, value, dtype):
    """Numeric strings were parsed as numbers by numpy's float cast; now every validator refuses them."""
    before = np.array(value, copy=True)
    with pytest.raises(InputError, match=rf"`w(\[0\])?` must be real numeric data; got dtype {dtype}") as info:
        _CALLS[fn](value)
    assert isinstance(info.value, QPControlError)
    if before.dtype != object:
        np.testing.assert_array_equal(np.array(value), before)


@pytest.mark.parametrize("value", [np.array([1, 2], dtype=np.int32), np.array([True, False]),
                                   np.array([1.5, 2.5], dtype=np.float32), np.array([3, 4], dtype=np.uint8)],
                         ids=["int32", "bool", "float32", "uint8"])
def test_real_kinds_are_cast_to_float64_on_a_copy(value):
    before = value.copy()
    out = as_vector(value, "w")
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [float(v) for v in before])  # the exact values, by Python's float
    assert not np.shares_memory(out, value)
    np.testing.assert_array_equal(value, before)
    assert value.dtype == before.dtype


def test_as_array_keeps_the_shape_and_names_the_non_finite_entry():
    a = np.zeros((2, 3, 4))
    a[1, 2, 3] = np.inf
    with pytest.raises(InputError, match=r"`w\[1, 2, 3\]` is infinite"):
        as_array(a, "w")
    out = as_array(a, "w", finite=False)
    assert out.shape == (2, 3, 4) and not np.shares_memory(out, a)


def test_symmetrize_near_the_largest_float_does_not_overflow():
    """(W + W') / 2 overflowed to inf for entries near 1e308 (then 'non-finite' was blamed on the wrong step)."""
    W = np.array([[1e308, 0.0], [0.0, 1e308]])
    np.testing.assert_array_equal(symmetrize(W, "W"), W)


def test_require_psd_names_a_weight_that_overflowed():
    with pytest.raises(InputError, match=r"weight of P has non-finite entries"):
        require_psd(np.array([[np.inf, 0.0], [0.0, 1.0]]), "weight of P")
    with pytest.raises(InputError, match=r"weight of P has non-finite entries"):
        require_psd(sp.csr_matrix(np.array([[np.inf, 0.0], [0.0, 1.0]])), "weight of P")

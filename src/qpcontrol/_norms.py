"""The largest stored magnitude of a matrix, remembered for read-only data (the certificate's scales).

A program's matrices are read-only, and the programs of a re-solve share them where no parameter reaches
them (:mod:`qpcontrol.qp.replay`), so the certificate (:mod:`qpcontrol.solution`) need not read ``nnz(C)``
entries again for ``max |C|`` at every solve.  The value is remembered by the identity of the data array,
only while that array lives (a weak reference, which drops the entry with it): no array is kept alive.
Data that is writable, or views a writable buffer, is read each time.
"""

from __future__ import annotations

import functools
import weakref
from typing import Any

import numpy as np

__all__ = ["largest", "immutable", "freeze"]

#: ``id(data) -> (weak reference to data, its largest magnitude)``
_REMEMBERED: dict[int, tuple[weakref.ref, float]] = {}


def immutable(a: np.ndarray) -> bool:
    """Read-only, and so is every array it views (a read-only view of a writeable buffer can still change)."""
    view: object = a
    while isinstance(view, np.ndarray):
        if view.flags.writeable:
            return False
        view = view.base
    return view is None or isinstance(view, bytes)


def freeze(a: np.ndarray) -> None:
    """Make ``a`` and every array it views read-only (for arrays the caller made and nobody else holds)."""
    view: object = a
    while isinstance(view, np.ndarray):
        view.setflags(write=False)
        view = view.base


def _amax(v: np.ndarray) -> float:
    return float(np.abs(v).max()) if v.size else 0.0


def _forget(key: int, _ref: Any) -> None:
    _REMEMBERED.pop(key, None)


def largest(a: Any) -> float:
    """The largest magnitude of a vector's entries or a sparse matrix's stored values (0 if there are none)."""
    if not hasattr(a, "nnz"):
        return _amax(np.asarray(a))
    data = a.data
    if not immutable(data):  # data that may change in place (or views a buffer that may) is read each time
        return _amax(data)
    key = id(data)
    hit = _REMEMBERED.get(key)
    if hit is not None and hit[0]() is data:
        return hit[1]
    value = _amax(data)
    _REMEMBERED[key] = (weakref.ref(data, functools.partial(_forget, key)), value)
    return value

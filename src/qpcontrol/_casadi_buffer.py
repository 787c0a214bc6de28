"""Binding numpy arrays to a CasADi ``Function.buffer()``: the call path of a few microseconds.

An ordinary call of a CasADi Function converts its arguments and allocates its
results (tens of microseconds for a small Function); ``Function.buffer()`` reads
and writes caller-owned contiguous float64 arrays instead.  The arrays must stay
alive, contiguous and of the same size while the buffer is used.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

__all__ = ["buffered"]


def buffered(f: Any, args: list[np.ndarray], results: list[np.ndarray]) -> tuple[Any, Callable[[], None]]:
    """``(buffer, run)`` of ``f`` with ``args[i]`` bound to input ``i`` and ``results[i]`` to output ``i``."""
    fb, run = f.buffer()
    for i, a in enumerate(args):
        bind(fb, i, a)
    for i, r in enumerate(results):
        bind(fb, i, r, result=True)
    return fb, run


def bind(fb: Any, i: int, a: np.ndarray, *, result: bool = False) -> None:
    """Bind the C-contiguous float64 array ``a`` to input or output ``i``.

    CasADi reads and writes the slot's nonzeros in column-major order: a row-major ``(r, c)`` array is
    the column-major ``(c, r)`` matrix, its transpose.  Only C-contiguous arrays are taken, so that this
    reading does not depend on the array's memory order.
    """
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        raise ValueError("a CasADi buffer needs a C-contiguous float64 array")
    # the runtime takes (slot, buffer); the bundled type stubs also ask for a byte size the wrapper refuses
    setter: Any = fb.set_res if result else fb.set_arg
    setter(i, memoryview(a))  # type: ignore[arg-type]  # numpy arrays are buffers; the stubs do not say so

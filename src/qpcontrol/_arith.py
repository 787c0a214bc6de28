"""Vector arithmetic that stays on the calling thread.

NumPy's ``a @ b`` of two long vectors is OpenBLAS's ``ddot``, which hands vectors longer than
about 10 000 entries to its worker threads.  On a machine whose cores are busy, waking them costs
a scheduler tick: measured here (2 cores, load 3-4), 16 012 entries took 12 ms at the median
against 5 us on one thread.  The certificate and the assembly take a few such products per solve,
so they use :func:`vdot`, a single-threaded loop of the same arithmetic (pairwise summation).
"""

from __future__ import annotations

import numpy as np

__all__ = ["vdot"]


def vdot(a: np.ndarray, b: np.ndarray) -> float:
    r"""The inner product :math:`a^\top b` of two real vectors of one length, as a Python float."""
    return float(np.multiply(a, b).sum())

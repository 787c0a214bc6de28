"""Checks of the replay (:mod:`qpcontrol.qp.replay`) against the general compile, and of replayed sides."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ..exceptions import InputError
from ..program import QuadraticProgram
from ..tolerances import EXACT

__all__ = ["check_sides", "close", "pattern_grew"]


def check_sides(fields: dict[str, Any]) -> None:
    """Lower sides below ``+inf``, upper sides above ``-inf``, as the general compile demands; arrays read-only.

    An overflow can give either kind of side; the replayed arrays are made read-only like the general
    compile's.

    Raises
    ------
    InputError
        Naming the first such entry, "no point satisfies it".
    """
    for name, bad in (("l", np.inf), ("lb", np.inf), ("u", -np.inf), ("ub", -np.inf)):
        a = fields.get(name)
        if a is not None and (hit := np.flatnonzero(a == bad)).size:
            raise InputError(f"`{name}[{int(hit[0])}]` is {'+' if bad > 0 else '-'}inf: no point satisfies it")
    for name in ("q", "l", "u", "lb", "ub"):
        if name in fields:
            fields[name].flags.writeable = False
    for name in ("P", "C"):
        if name in fields:
            fields[name].data.flags.writeable = False


def close(a: Any, b: Any) -> bool:
    """``a`` equals ``b`` (arrays or sparse matrices) to round-off.

    The same shape, the same non-finite entries, and the finite ones within ``EXACT.atol`` times
    ``1 +`` the largest of them.
    """
    if sp.issparse(b):
        if a.shape != b.shape:
            return False
        d = (a - b).tocsr()
        diff = float(abs(d).max()) if d.nnz else 0.0
        return diff <= EXACT.atol * (1.0 + (float(abs(b).max()) if b.nnz else 0.0))
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        return False
    fin = np.isfinite(b)
    if not np.array_equal(fin, np.isfinite(a)) or not np.array_equal(a[~fin], b[~fin]):
        return False
    scale = 1.0 + float(np.max(np.abs(b[fin]), initial=0.0))
    return bool(np.all(np.abs(a[fin] - b[fin]) <= EXACT.atol * scale))


def pattern_grew(base: QuadraticProgram, traced: QuadraticProgram, structured: bool) -> bool:
    """True if the replay's ``P`` or ``C`` has more stored entries than the general compile allows.

    A stage-structured program must keep its pattern exactly; others may gain the entries a parameter can
    reach beyond its current zeros, up to twice the general compile's count.
    """
    if structured:
        return not all(getattr(traced, k).shape == getattr(base, k).shape
                       and np.array_equal(getattr(traced, k).indptr, getattr(base, k).indptr)
                       and np.array_equal(getattr(traced, k).indices, getattr(base, k).indices) for k in ("P", "C"))
    return traced.P.nnz > 2 * base.P.nnz + 64 or traced.C.nnz > 2 * base.C.nnz + 64

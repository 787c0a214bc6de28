"""Dense copies of a small program's ``P`` and ``C``, refilled in place while the sparsity pattern is unchanged.

A control loop re-solves one problem whose pattern never changes (the DSL's
replay shares the pattern arrays between programs), so the dense matrices
that DAQP takes, and that the certificate uses for small programs, are
kept per session: a re-solve writes ``P.data`` and ``C.data`` through fixed
flat indices instead of allocating and densifying again.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp

from ..program import QuadraticProgram
from ..solution import residuals

__all__ = ["DenseForm", "dense_form", "DENSE_MAX"]

#: programs with at most this many entries in dense ``P`` plus dense ``C`` get dense certificates
DENSE_MAX = 40_000


def _flat(M: sp.csc_matrix) -> np.ndarray:
    """Row-major flat index of every stored entry of a CSC matrix."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices.astype(np.int64) * M.shape[1] + cols


class DenseForm:
    """``H`` (dense ``P``) and ``A`` (dense ``C``) for one sparsity pattern, refilled by :meth:`fill`."""

    def __init__(self, prog: QuadraticProgram):
        P, C = prog.P, prog.C
        self._keys = (P.indptr, P.indices, C.indptr, C.indices)
        self.shapes = (P.shape, C.shape)
        self.H = np.zeros(P.shape)
        self.A = np.zeros(C.shape)
        self._hpos, self._apos = _flat(P), _flat(C)
        self.fill(prog)

    def matches(self, prog: QuadraticProgram) -> bool:
        """True if ``prog`` has this pattern (the same arrays, or equal ones)."""
        P, C = prog.P, prog.C
        keys = (P.indptr, P.indices, C.indptr, C.indices)
        # the same pattern arrays and as many rows (C's columns and P's size follow from the index pointers)
        if all(a is b for a, b in zip(keys, self._keys)) and prog.l.size == self.shapes[1][0]:
            return True
        if (P.shape, C.shape) != self.shapes:
            return False
        if all(a.shape == b.shape and np.array_equal(a, b) for a, b in zip(keys, self._keys)):
            self._keys = keys
            return True
        return False

    def residuals(self, prog: QuadraticProgram, x: np.ndarray, y: np.ndarray | None, z: np.ndarray | None
                  ) -> tuple[dict[str, float], float]:
        """Our certificate (:func:`qpcontrol.solution.residuals`, on the dense ``H``, ``A``) and the objective."""
        return residuals(prog, x, y, z, P=self.H, C=self.A), float(0.5 * x @ (self.H @ x) + prog.q @ x + prog.r)

    def fill(self, prog: QuadraticProgram) -> tuple[np.ndarray, np.ndarray]:
        """Write ``prog``'s numbers into ``H`` and ``A`` (same pattern) and return them."""
        self.H.flat[self._hpos] = prog.P.data
        self.A.flat[self._apos] = prog.C.data
        return self.H, self.A


def dense_form(prog: QuadraticProgram, cached: Any) -> DenseForm | None:
    """The session's :class:`DenseForm` refilled for ``prog``, a new one, or ``None`` for a large program."""
    n = prog.q.size
    if n * (n + prog.l.size) > DENSE_MAX:
        return None
    if isinstance(cached, DenseForm) and cached.matches(prog):
        cached.fill(prog)
        return cached
    return DenseForm(prog)

r"""Numbers of a parametric problem as affine functions of one vector: the replay tape.

A problem's parameters are laid end to end in a vector :math:`\theta`.  Every
number that an update can change (a coefficient of ``M``, a constant, a bound)
is then an affine function :math:`A z + c` of the tape vector
:math:`z = (\theta, g_1, g_2, \dots)`, where the :math:`g_i` are the outputs
of the few non-affine steps (a product of two parametric factors, a division
by a parameter), each itself computed from affine functions of the entries
of :math:`z` before it.  :class:`Aff` is such a function and :class:`Tape`
the vector with its steps; :mod:`qpcontrol.qp.trace` builds them from the
expressions and :mod:`qpcontrol.qp.replay` evaluates them after an update.
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
import scipy.sparse as sp

__all__ = ["Aff", "Tape", "bilinear", "widen"]


def widen(A: sp.csr_matrix, width: int) -> sp.csr_matrix:
    """``A`` with ``width`` columns (the tape vector grew after ``A`` was made; the new columns are zero)."""
    if A.shape[1] == width:
        return A
    return sp.csr_matrix((A.data, A.indices, A.indptr), shape=(A.shape[0], width))


class Aff:
    """The affine function ``z -> A z + c`` of the tape vector (``A is None``: the constant ``c``).

    Attributes
    ----------
    A : scipy.sparse.csr_matrix or None, shape (k, width)
    c : ndarray, shape (k,)
    """

    __slots__ = ("A", "c")

    def __init__(self, A: sp.csr_matrix | None, c: np.ndarray):
        self.A = A
        self.c = np.asarray(c, dtype=np.float64)

    @property
    def size(self) -> int:
        """Number of values."""
        return int(self.c.size)

    @property
    def is_const(self) -> bool:
        """True if no parameter enters."""
        return self.A is None

    @staticmethod
    def const(c: Any) -> Aff:
        """A constant."""
        return Aff(None, np.asarray(c, dtype=np.float64).ravel())

    def lin(self, L: sp.spmatrix) -> Aff:
        """``L @ self`` for a constant sparse ``L``."""
        L = sp.csr_matrix(L)
        c = np.asarray(L @ self.c, dtype=np.float64).ravel()
        return Aff(None if self.A is None else sp.csr_matrix(L @ self.A), c)

    def take(self, idx: np.ndarray) -> Aff:
        """The entries ``idx``."""
        idx = np.asarray(idx, dtype=np.int64)
        return Aff(None if self.A is None else self.A[idx], self.c[idx])

    def scale(self, s: float) -> Aff:
        """``s * self``."""
        return Aff(None if self.A is None else self.A * s, self.c * s)

    def add(self, other: Aff) -> Aff:
        """``self + other`` (same size)."""
        if self.A is None or other.A is None:
            A = self.A if other.A is None else other.A
        else:
            w = max(self.A.shape[1], other.A.shape[1])
            A = sp.csr_matrix(widen(self.A, w) + widen(other.A, w))
        return Aff(A, self.c + other.c)

    @staticmethod
    def concat(parts: Sequence[Aff]) -> Aff:
        """The values of ``parts`` one after the other."""
        c = np.concatenate([p.c for p in parts]) if parts else np.empty(0)
        if all(p.A is None for p in parts):
            return Aff(None, c)
        w = max(p.A.shape[1] for p in parts if p.A is not None)
        blocks = [widen(p.A, w) if p.A is not None else sp.csr_matrix((p.size, w)) for p in parts]
        return Aff(sp.csr_matrix(sp.vstack(blocks, format="csr")), c)

    def eval(self, z: np.ndarray) -> np.ndarray:
        """The values at ``z``."""
        if self.A is None:
            return self.c
        return self.A @ z[: self.A.shape[1]] + self.c


class Tape:
    """The tape vector ``z``: a slot per parameter and the outputs of the non-affine steps, in creation order."""

    def __init__(self) -> None:
        self.width = 0
        #: the parameters with a slot, and where their values go: (parameter, first slot)
        self.params: list[tuple[Any, int]] = []
        self._slots: dict[int, Aff] = {}
        #: the non-affine steps: (function of the input values, input functions, first slot, size)
        self.steps: list[tuple[Callable[..., np.ndarray], list[Aff], int, int]] = []

    def _identity(self, first: int, size: int) -> Aff:
        A = sp.csr_matrix((np.ones(size), np.arange(first, first + size), np.arange(size + 1)),
                          shape=(size, self.width))
        return Aff(A, np.zeros(size))

    def parameter(self, p: Any) -> Aff:
        """The values of parameter ``p`` (row-major): the identity on its slot (made on first use)."""
        got = self._slots.get(id(p))
        if got is None:
            first, size = self.width, int(np.prod(p.shape, dtype=np.int64))
            self.width += size
            self.params.append((p, first))
            got = self._slots[id(p)] = self._identity(first, size)
        return got

    def step(self, fn: Callable[..., np.ndarray], inputs: list[Aff], size: int) -> Aff:
        """A non-affine step ``fn(*values of inputs)`` of ``size`` values: new slots of ``z``."""
        first = self.width
        self.width += size
        self.steps.append((fn, inputs, first, size))
        return self._identity(first, size)

    def vector(self, z: np.ndarray | None = None) -> np.ndarray:
        """A tape vector (``z``, filled in place, or a new one) holding the parameters' current values (steps not run)."""
        z = np.zeros(self.width) if z is None else z
        for p, first in self.params:
            v = p.value.ravel()
            z[first:first + v.size] = v
        return z

    def run(self, z: np.ndarray) -> None:
        """Evaluate the non-affine steps into ``z`` (its parameter slots already hold the values)."""
        for fn, inputs, first, size in self.steps:
            z[first:first + size] = fn(*[a.eval(z) for a in inputs])


class _Pairs:
    """``out[k] = sum over pairs p with pk[p] = k of x[pi[p]] * y[pj[p]]`` (a product with a fixed pattern)."""

    __slots__ = ("pi", "pj", "pk", "size")

    def __init__(self, pi: np.ndarray, pj: np.ndarray, pk: np.ndarray, size: int):
        self.pi, self.pj, self.pk, self.size = pi, pj, pk, size

    def __call__(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        return np.bincount(self.pk, weights=x[self.pi] * y[self.pj], minlength=self.size).astype(np.float64)


def bilinear(tape: Tape, x: Aff, y: Aff, pi: np.ndarray, pj: np.ndarray, pk: np.ndarray, size: int) -> Aff:
    """``out[k] = sum_{p: pk[p] = k} x[pi[p]] y[pj[p]]``: affine if one factor is constant, else a tape step."""
    pi, pj, pk = (np.asarray(a, dtype=np.int64) for a in (pi, pj, pk))
    if x.A is None and y.A is None:
        return Aff(None, np.bincount(pk, weights=x.c[pi] * y.c[pj], minlength=size).astype(np.float64))
    if x.A is None:
        return y.lin(sp.csr_matrix((x.c[pi], (pk, pj)), shape=(size, y.size)))
    if y.A is None:
        return x.lin(sp.csr_matrix((y.c[pj], (pk, pi)), shape=(size, x.size)))
    return tape.step(_Pairs(pi, pj, pk, size), [x, y], size)

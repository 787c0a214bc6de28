"""Dense copies of a small program's ``P`` and ``C``, refilled in place while the sparsity pattern is unchanged.

A control loop re-solves one problem whose pattern never changes (the DSL's
replay shares the pattern arrays between programs), so the dense matrices
that DAQP takes, and that the certificate uses for small programs, are
kept per session: a re-solve writes ``P.data`` and ``C.data`` through fixed
flat indices instead of allocating and densifying again.

The certificate of a small program re-solved in a loop (from its
:data:`CERTIFICATE_AFTER`-th solve, up to :data:`COMPILED_MAX` dense entries)
is evaluated by a compiled kernel: the definition of
:func:`qpcontrol.solution.residual_terms`, evaluated once on CasADi symbols of
the program's sizes and called through ``Function.buffer()`` (5.5 us at
n = 7, where the same arithmetic as ~40 numpy calls costs ~50; numpy wins
beyond about n = m = 60).  It is the same function of the same data, so the
two agree to round-off (the tests compare them); a non-finite point or
multiplier goes to numpy, whose NaN propagation the kernel's ``fmax`` lacks.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
import scipy.sparse as sp

from .._casadi_buffer import bind, buffered
from ..program import QuadraticProgram
from ..solution import RESIDUAL_KEYS, residual_terms

__all__ = ["DenseForm", "dense_form", "DENSE_MAX", "Certificate"]

#: programs with at most this many entries in dense ``P`` plus dense ``C`` get dense certificates
DENSE_MAX = 40_000
#: a dense form's certificates are compiled from its this-many-th solve on (a re-solve loop; compiling
#: costs 10-400 ms by size, which one-off solves would never earn back)
CERTIFICATE_AFTER = 3
#: ... and only for programs with at most this many entries in dense P plus dense C: the kernel evaluates
#: every entry as a scalar instruction, so numpy's vectorised products win on larger ones (measured, one
#: run, kernel against numpy: n = 7, m = 0: 5.5 against 53 us; n = m = 30: 29 against 60 us; n = m = 60:
#: 188 against 115 us)
COMPILED_MAX = 2500


def _flat(M: sp.csc_matrix) -> np.ndarray:
    """Row-major flat index of every stored entry of a CSC matrix."""
    cols = np.repeat(np.arange(M.shape[1]), np.diff(M.indptr))
    return M.indices.astype(np.int64) * M.shape[1] + cols


class _CasadiOps:
    """The operations of :func:`~qpcontrol.solution.residual_terms` on CasADi ``SX`` symbols."""

    @staticmethod
    def cat(a: Any, b: Any) -> Any:
        import casadi as ca

        return ca.vertcat(a, b)

    @staticmethod
    def finite(v: Any) -> Any:
        import casadi as ca

        return ca.fabs(v) < np.inf

    @staticmethod
    def keep(mask: Any, v: Any) -> Any:
        import casadi as ca

        return ca.if_else(mask, v, 0)  # exact for infinite v: no 0 * inf

    @staticmethod
    def drop(mask: Any, v: Any) -> Any:
        import casadi as ca

        return ca.if_else(mask, 0, v)

    @staticmethod
    def maximum(a: Any, b: Any) -> Any:
        import casadi as ca

        return ca.fmax(a, b)

    @staticmethod
    def amax(v: Any) -> Any:
        import casadi as ca

        return ca.mmax(ca.fabs(v)) if v.numel() else ca.SX(0)

    vmax = staticmethod(lambda v: __import__("casadi").mmax(v))
    norm = amax
    total = staticmethod(lambda v: __import__("casadi").sum1(v))
    dot = staticmethod(lambda a, b: __import__("casadi").dot(a, b))
    fabs = staticmethod(lambda v: __import__("casadi").fabs(v))

    @staticmethod
    def max(*values: Any) -> Any:
        import casadi as ca

        out = values[0]
        for v in values[1:]:
            out = ca.fmax(out, v)
        return out


class Certificate:
    """The compiled certificate of programs with ``n`` variables and ``m`` rows (module docstring).

    :meth:`__call__` takes the dense ``H`` (symmetric) and ``A`` (row-major ``(m, n)``, read as
    column-major ``A^T``) and the vectors of the program and point; it returns the residuals (a dict
    with the keys of :data:`~qpcontrol.solution.RESIDUAL_KEYS`) and the objective, or ``None`` if the
    point or a multiplier is not finite.  Its buffers are its own: one certificate serves one thread
    (:func:`_certificate`), and it binds the ``H``, ``A`` of the call.
    """

    def __init__(self, n: int, m: int):
        import casadi as ca

        self.n, self.m = n, m
        H, At = ca.SX.sym("H", n, n), ca.SX.sym("At", n, m)
        v = ca.SX.sym("v", 5 * n + 3 * m + 1)  # q, l, u, lb, ub, x, y, z, r
        q, l, u, lb, ub = (v[a:b] for a, b in _cuts(n, m)[:5])
        x, y, z = (v[a:b] for a, b in _cuts(n, m)[5:8])
        values, objective, finite = certificate_terms(H, At, q, l, u, lb, ub, x, y, z, v[5 * n + 3 * m])
        self._f = ca.Function("certificate", [H, At, v], [ca.vertcat(*values, objective, finite)])
        self._v = np.zeros(5 * n + 3 * m + 1)
        self._out = np.zeros(len(RESIDUAL_KEYS) + 2)
        self._fb, self._run = buffered(self._f, [], [self._out])
        bind(self._fb, 2, self._v)
        self._bound: tuple[Any, Any] = (None, None)

    def __call__(self, H: np.ndarray, A: np.ndarray, prog: QuadraticProgram, x: np.ndarray, y: np.ndarray,
                 z: np.ndarray) -> tuple[dict[str, float], float] | None:
        """Residuals and objective at ``(x, y, z)`` (finite multipliers) of ``prog``, whose dense matrices are ``H``, ``A``."""
        if self._bound[0] is not H or self._bound[1] is not A:
            bind(self._fb, 0, H)
            bind(self._fb, 1, A)
            self._bound = (H, A)  # the arrays stay alive in the DenseForm that owns them
        np.concatenate((prog.q, prog.l, prog.u, prog.lb, prog.ub, x, y, z, (prog.r,)), out=self._v)
        self._run()
        out = self._out.tolist()
        if math.isnan(out[-1]):  # the point or a multiplier is not finite
            return None
        return dict(zip(RESIDUAL_KEYS, out)), out[-2]


def certificate_terms(H: Any, At: Any, q: Any, l: Any, u: Any, lb: Any, ub: Any, x: Any, y: Any, z: Any, r: Any
                      ) -> tuple[list[Any], Any, Any]:
    """:func:`~qpcontrol.solution.residual_terms` on CasADi symbols: the residuals, the objective and a finiteness flag.

    ``H`` is the dense ``P``, ``At`` the dense ``C`` transposed.  The flag is 0 if the point and every
    multiplier are finite, else NaN: then the numpy definition applies (CasADi's ``fmax`` drops a NaN,
    numpy's ``maximum`` keeps it).
    """
    import casadi as ca

    primal, dual = residual_terms(_CasadiOps, H, q, At.T, l, u, lb, ub, x, y, z)
    assert dual is not None
    objective = 0.5 * ca.dot(x, H @ x) + ca.dot(q, x) + r
    finite = ca.sum1(ca.if_else(ca.fabs(ca.vertcat(x, y, z)) < np.inf, 0, np.nan))
    return primal + dual, objective, finite


def _cuts(n: int, m: int) -> list[tuple[int, int]]:
    sizes = (n, m, m, n, n, n, m, n)
    ends = np.cumsum(sizes).tolist()
    return [(e - s, e) for s, e in zip(sizes, ends)]


class DenseForm:
    """``H`` (dense ``P``) and ``A`` (dense ``C``) for one sparsity pattern, refilled by :meth:`fill`."""

    def __init__(self, prog: QuadraticProgram):
        P, C = prog.P, prog.C
        self._keys = (P.indptr, P.indices, C.indptr, C.indices)
        self.shapes = (P.shape, C.shape)
        self.H = np.zeros(P.shape)
        self.A = np.zeros(C.shape)
        self._hpos, self._apos = _flat(P), _flat(C)
        self._uses = 0
        n, m = P.shape[0], C.shape[0]
        #: writable vectors for a solver that takes ``q`` and the stacked sides (DAQP): ``(q, upper, lower)``
        self.buffers = (np.zeros(n), np.zeros(n + m), np.zeros(n + m))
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
        """Our certificate (:func:`qpcontrol.solution.residuals`, compiled, on the dense ``H``, ``A``) and the objective.

        Multipliers that are missing or not finite get the numpy definition (infinite dual residuals).
        """
        n, m = self.shapes[1][1], self.shapes[1][0]
        if y is not None and z is not None and n * (n + m) <= COMPILED_MAX:
            self._uses += 1  # one-off solves do not pay the kernel's compilation
            if self._uses >= CERTIFICATE_AFTER:
                got = _certificate(n, m)(self.H, self.A, prog, x, y, z)  # this thread's kernel
                if got is not None:  # else the point or a multiplier is not finite: the numpy definition says how
                    return got
        from ..solution import residuals

        return residuals(prog, x, y, z, P=self.H, C=self.A), float(0.5 * x @ (self.H @ x) + prog.q @ x + prog.r)

    def fill(self, prog: QuadraticProgram) -> tuple[np.ndarray, np.ndarray]:
        """Write ``prog``'s numbers into ``H`` and ``A`` (same pattern) and return them."""
        self.H.flat[self._hpos] = prog.P.data
        self.A.flat[self._apos] = prog.C.data
        return self.H, self.A


#: compiled certificates by size, per thread (a kernel's buffers are its own)
_CERTIFICATES = threading.local()


def _certificate(n: int, m: int) -> Certificate:
    """The compiled certificate for ``(n, m)``, built once per size and thread (a few milliseconds)."""
    cache = getattr(_CERTIFICATES, "by_size", None)
    if cache is None or len(cache) > 64:
        cache = _CERTIFICATES.by_size = {}
    cert = cache.get((n, m))
    if cert is None:
        cert = cache[(n, m)] = Certificate(n, m)
    return cert


def dense_form(prog: QuadraticProgram, cached: Any) -> DenseForm | None:
    """The session's :class:`DenseForm` refilled for ``prog``, a new one, or ``None`` for a large program."""
    n = prog.q.size
    if n * (n + prog.l.size) > DENSE_MAX:
        return None
    if isinstance(cached, DenseForm) and cached.matches(prog):
        cached.fill(prog)
        return cached
    return DenseForm(prog)

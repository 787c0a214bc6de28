r"""The level-by-level certificate of :mod:`~qpcontrol.laws.ik._hier_daqp` as one CasADi SX function, for a loop.

Where no inequality row is active at the answer (no joint at a limit, no soft row violated or at its side),
the certificate of :func:`~qpcontrol.laws.ik._hier_daqp.certify` is, level by level,
:math:`\|Z_k^\top g_k\| \le \text{tol}\,\max(1, s_k)` with :math:`Z_k` an orthonormal basis of the null space
of the tasks above and :math:`g_k = A_k^\top(A_k x - b_k)` (the final level: :math:`W(x - h)`).  For a loop
the sizes are fixed, and so are the nominal ranks :math:`r_k = \min(d_k, f_k)` (:math:`f_1 = n`,
:math:`f_{k+1} = f_k - r_k`); this module writes that computation once in CasADi symbols (Householder QR
of :math:`(A_k Z_k)^\top` without pivoting, the complete :math:`Q` accumulated) and evaluates it through
``Function.buffer()`` on arrays bound once: one interpreted call instead of about 30 numpy calls a level.

It answers only where its assumptions are checked: every pivot :math:`|R_{jj}|` above
``rcond`` :math:`\|A_k\|_F` (else a task lost rank, the nominal structure does not hold) and no row active; in
every other case the loop uses the numpy certificate.  The two are compared on random data in the tests.
Nothing is compiled unless the caller asks: ``hierarchical_loop(..., jit=True)`` builds the function's machine
code through :func:`qpcontrol.loop.jit.compiled` (the per-user cache, checked) and uses it only where it reproduces
the interpreter's outputs bit for bit (:meth:`SxCertificate.bind`, :meth:`SxCertificate.evaluate`).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ._hier_sxfn import BoundSx

__all__ = ["SxCertificate"]

F64 = NDArray[np.float64]


def _householder(B: Any, r: int) -> tuple[Any, list[Any]]:
    """Complete ``Q`` (f, f) and the pivots ``|R_jj|`` of the first ``r`` Householder steps on ``B`` (f, d)."""
    import casadi as ca

    f = B.shape[0]
    Q = ca.SX.eye(f)
    piv = []
    for j in range(r):
        col = B[j:, j]
        nrm = ca.sqrt(ca.sumsqr(col))
        alpha = -ca.if_else(col[0] >= 0, 1, -1) * nrm
        v = col - ca.vertcat(alpha, ca.SX.zeros(f - j - 1, 1))
        v = v / ca.fmax(ca.sqrt(ca.sumsqr(v)), 1e-300)
        if j + 1 < r:
            B[j:, j + 1:] = B[j:, j + 1:] - 2 * v @ (v.T @ B[j:, j + 1:])
        Q[:, j:] = Q[:, j:] - 2 * (Q[:, j:] @ v) @ v.T
        piv.append(ca.fabs(alpha))
    return Q, piv


class SxCertificate(BoundSx):
    """The certificate for tasks of row counts ``sizes`` on ``n`` joints, metric ``W``, built once.

    ``run(x, As, bs, h)`` returns ``None`` where the nominal structure does not hold (a pivot too small),
    else ``(ok, worst level, ratios, residuals)``: ``ratios[k] = ||Z_k' g_k|| / (tol max(1, s_k))``.
    """

    def __init__(self, n: int, sizes: Sequence[int], W: F64, tol: float, rcond: float,
                 bound: tuple[Sequence[F64], Sequence[F64]] | None = None):
        import casadi as ca

        self.n, self.sizes = n, tuple(sizes)
        x, h = ca.SX.sym("x", n), ca.SX.sym("h", n)
        # a row-major (d, n) array bound to a buffer is the column-major (n, d) matrix: A_k' is the symbol
        Ats = [ca.SX.sym(f"At{k}", n, d) for k, d in enumerate(sizes)]
        bs = [ca.SX.sym(f"b{k}", d) for k, d in enumerate(sizes)]
        Wd = ca.DM(np.asarray(W, dtype=np.float64))
        Z = ca.SX.eye(n)
        f = n
        ratios, margins, resid, Zs, gzs, bounds = [], [], [], [], [], []
        self.ranks, self.freedom = [], []
        for At, b, d in zip(Ats, bs, sizes):
            r = At.T @ x - b
            resid.append(r)
            nA = ca.sqrt(ca.sumsqr(At))
            self.freedom.append(f)
            if f == 0:
                ratios.append(ca.SX(0))
                self.ranks.append(0)
                continue
            gz = Z.T @ (At @ r)
            scale = nA * (ca.sqrt(ca.sumsqr(r)) + ca.sqrt(ca.sumsqr(b)))
            ratios.append(ca.sqrt(ca.sumsqr(gz)) / (tol * ca.fmax(1.0, scale)))
            Zs.append(Z)
            gzs.append(gz)
            bounds.append(tol * ca.fmax(1.0, scale))
            k = min(d, f)
            Q, piv = _householder(Z.T @ At, k)
            margins += [p / (rcond * ca.fmax(nA, 1e-300)) for p in piv]
            Z = Z @ Q[:, k:]
            self.ranks.append(k)
            f -= k
        self.final_freedom = f
        if f:
            e = x - h
            gz = Z.T @ (Wd @ e)
            scale = float(np.linalg.norm(W)) * (ca.sqrt(ca.sumsqr(x)) + ca.sqrt(ca.sumsqr(h)))
            ratios.append(ca.sqrt(ca.sumsqr(gz)) / (tol * ca.fmax(1.0, scale)))
            Zs.append(Z)
            gzs.append(gz)
            bounds.append(tol * ca.fmax(1.0, scale))
        else:
            ratios.append(ca.SX(0))
        # the levels with freedom, in order (their index: self.free_levels): Z_k (n, f_k) and Z_k' g_k for the
        # multipliers of joints at a limit, which the caller solves for where the projected gradient is not ~0
        self.free_levels = [k for k, fr in enumerate([*self.freedom, self.final_freedom]) if fr]
        outs = [ca.densify(o) for o in (ca.vertcat(*ratios), ca.vertcat(*margins) if margins else ca.SX.ones(1),
                                         ca.vertcat(*bounds) if bounds else ca.SX.zeros(1), *resid, *Zs, *gzs)]
        self._fn = ca.Function("hier_certificate", [x, h, *Ats, *bs], outs)
        self.x, self.h = np.zeros(n), np.zeros(n)
        # ``bound``: the caller's own arrays of A_k and b_k (C-contiguous float64, alive as long as this object),
        # read in place at every run (the loop's value buffers where no task is weighted): no copies
        A_own, b_own = bound if bound is not None else ((), ())
        self.bound = bound is not None and all(a.dtype == np.float64 and a.flags.c_contiguous
                                               for a in (*A_own, *b_own))
        self.A = list(A_own) if self.bound else [np.zeros((d, n)) for d in sizes]
        self.b = list(b_own) if self.bound else [np.zeros(d) for d in sizes]
        self.ratios = np.zeros(len(sizes) + 1)
        self.margins = np.zeros(max(1, len(margins)))
        self.bounds = np.zeros(max(1, len(bounds)))
        self.resid = [np.zeros(d) for d in sizes]
        fr = [*self.freedom, self.final_freedom]
        # Z_k is (n, f_k) column-major: bound as a row-major (f_k, n) array, i.e. Z_k' (rows: its basis vectors)
        self.Zt = [np.zeros((fr[k], n)) for k in self.free_levels]
        self.gz = [np.zeros(fr[k]) for k in self.free_levels]
        self._args = [self.x, self.h, *self.A, *self.b]
        self._outs = [self.ratios, self.margins, self.bounds, *self.resid, *self.Zt, *self.gz]
        self.bind(self._fn)


    def run(self, x: F64, As: Sequence[F64], bs: Sequence[F64], h: F64) -> bool | None:
        """Evaluate: ``None`` if a pivot is too small, else whether every projected gradient is within its bound.

        ``None`` leaves the verdict to the numpy certificate; ``True``/``False`` is the verdict where no joint
        is at a limit.
        """
        self.x[:] = x
        self.h[:] = h
        if not self.bound:
            for dst, src in zip(self.A, As):
                dst[:] = src
            for dst, src in zip(self.b, bs):
                dst[:] = src
        self._run()
        if not self.margins.min() > 1.0:  # NaN included
            return None
        return bool(self.ratios.max() <= 1.0)

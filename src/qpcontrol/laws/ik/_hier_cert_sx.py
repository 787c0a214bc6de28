r"""The level-by-level certificate of :mod:`~qpcontrol.laws.ik._hier_daqp` as one CasADi SX function, for a loop.

The certificate of :func:`~qpcontrol.laws.ik._hier_daqp.certify` for tasks only (no soft rows) under a hard
joint box, level by level: with :math:`Z_k` an orthonormal basis of the null space of the tasks above and
:math:`g_k = A_k^\top(A_k x - b_k)` (the final level: :math:`W(x - h)`),

.. math:: \min_{\mu \ge 0} \|Z_k^\top (g_k + N\mu)\| \le \text{tol}\,\max(1, s_k),

:math:`N` the outward normals of the joints at a limit.  For a loop the sizes are fixed, and so are the
nominal ranks :math:`r_k = \min(d_k, f_k)` (:math:`f_1 = n`, :math:`f_{k+1} = f_k - r_k`); this module
writes the whole verdict once in CasADi symbols and evaluates it through ``Function.buffer()`` on arrays
bound once:

* the point put back on the box, :math:`x_c = \min(\max(x, lo), hi)`, and the joints at a limit from
  :math:`x_c` by the rule of :func:`certify` (:math:`hi_i - x_i \le \text{tol}\max(1, |x_i|)`: sign +1; the
  lower side: -1);
* the null-space chain (Householder QR of :math:`(A_k Z_k)^\top` without pivoting, the complete :math:`Q`
  accumulated);
* per level with freedom, where the projected gradient is not within its bound, a candidate
  :math:`\mu \ge 0` from :func:`~qpcontrol.laws.ik._hier_nnls_sx.nnls_candidate` (closed form at the first
  level, :math:`Z = I`), and the residual :math:`\|Z_k^\top g_k + C\mu\|` **recomputed from it** against the
  bound: a level passes only on that check, so a wrong candidate can only refuse;
* per task level, the forward test of :func:`~qpcontrol.laws.ik._hier_daqp.forward_error` on the same
  factors (:math:`d_k \le f_k`: :math:`\|R_1^{-\top} r_k\|`, with multipliers
  :math:`\|R_1^{-\top}R_1^{-1}Q_1^\top\rho_k\|`; else :math:`\|R_1^{-1}\|_F^2\|\rho_k\|`) within
  :math:`\text{tol}\max(1, \|x_c\|)`: a level whose gradient passes without multipliers and fails it gets no
  verdict here (numpy's certificate then refuses it);
* the joints pinned by a positive multiplier (:math:`\mu_i > \sqrt{\text{tol}}\max(1, \|\mu\|_\infty)`), for
  the freedom each level below reports (the rank of :math:`Z_k^\top` on the pinned joints; where more than
  one joint is pinned on a level with several free directions the caller takes that rank by numpy);
* the outcomes' numbers: each task's residual :math:`A_k x_c - b_k`, its squared norm, and
  :math:`(x_c - h)^\top W (x_c - h)`.

Its verdict is ``ok = 1`` only where a lower bound of every level's smallest singular value over
:math:`\sqrt{r_k}` is above ``rcond`` :math:`\|A_k\|_F` (so the numpy certificate's pivoted rank is the nominal one:
:func:`_sigma_min_floor`), no joint is at both of its limits, :math:`x_c` is within the box and every level
passes; in every other case the caller asks the exact numpy :func:`certify` (never "not optimal" from here).
Nothing is compiled unless the caller asks: ``hierarchical_loop(..., jit=True)`` builds the function's machine
code through :func:`qpcontrol.loop.jit.compiled` (the per-user cache, checked) and uses it only where it
reproduces the interpreter's outputs bit for bit (:meth:`SxCertificate.bind`, :meth:`SxCertificate.evaluate`).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from ._hier_nnls import _norm, _rank
from ._hier_nnls_sx import nnls_candidate
from ._hier_sxfn import BoundSx

__all__ = ["SxCertificate", "SxMultipliers"]

F64 = NDArray[np.float64]


def _householder(B: Any, r: int) -> tuple[Any, Any]:
    """Complete ``Q`` (f, f) and the leading ``r x r`` triangle ``R_1`` of the first ``r`` Householder steps on ``B``.

    ``B`` is (f, d); row ``j`` of ``R`` right of its diagonal is ``B[j, j+1:]`` after step ``j`` (later steps touch
    only the rows below), its diagonal the steps' signed ``alpha``.
    """
    import casadi as ca

    f = B.shape[0]
    Q = ca.SX.eye(f)
    R1 = ca.SX.zeros(r, r)
    for j in range(r):
        col = B[j:, j]
        nrm = ca.sqrt(ca.sumsqr(col))
        alpha = -ca.if_else(col[0] >= 0, 1, -1) * nrm
        v = col - ca.vertcat(alpha, ca.SX.zeros(f - j - 1, 1))
        v = v / ca.fmax(ca.sqrt(ca.sumsqr(v)), 1e-300)
        if j + 1 < r:
            B[j:, j + 1:] = B[j:, j + 1:] - 2 * v @ (v.T @ B[j:, j + 1:])
            R1[j, j + 1:] = B[j, j + 1:r]
        Q[:, j:] = Q[:, j:] - 2 * (Q[:, j:] @ v) @ v.T
        R1[j, j] = alpha
    return Q, R1


def _inverse(R1: Any) -> Any:
    """:math:`R_1^{-1}` of the upper triangle ``R1`` by back substitution, column by column."""
    import casadi as ca

    r = R1.shape[0]
    X = ca.SX.zeros(r, r)
    for c in range(r):
        X[c, c] = 1 / R1[c, c]
        for i in range(c - 1, -1, -1):
            acc = 0
            for k in range(i + 1, c + 1):
                acc = acc + R1[i, k] * X[k, c]
            X[i, c] = -acc / R1[i, i]
    return X


def _sigma_min_floor(X: Any) -> Any:
    r"""A lower bound of :math:`\sigma_{\min}(R_1)/\sqrt r`: :math:`1/(\sqrt r\,\|X\|_F)`, ``X`` = :math:`R_1^{-1}`.

    Why this and not the pivots: the numpy certificate decides a level's rank by column-pivoted QR of the same
    ``B``, counting ``|R'_{kk}| > t``.  For any ``k <= r``, ``|R'_{kk}|`` is the largest distance of a remaining
    column of ``B`` to the span of the ``k - 1`` chosen ones, which is at least
    :math:`\|P_\perp B_1\|_F/\sqrt r \ge \sigma_{\min}(B_1)/\sqrt r` (:math:`B_1` the first ``r`` columns,
    :math:`\sigma_{\min}(B_1) = \sigma_{\min}(R_1) \ge 1/\|R_1^{-1}\|_F`).  So where this bound exceeds ``t``
    the pivoted rank is ``r`` too, and the two certificates take the same null space; unpivoted pivots above
    ``t`` alone do not imply it (``[[eps, 0], [1, 1]]``-like tasks near the threshold).
    """
    import casadi as ca

    return 1 / (math.sqrt(X.shape[0]) * ca.sqrt(ca.sumsqr(X)))


class SxCertificate(BoundSx):
    """The verdict for tasks of row counts ``sizes`` on ``n`` joints, metric ``W``, built once (module docstring).

    ``bound`` maps input names (``"x"``, ``"h"``, ``"lo"``, ``"hi"``, ``"A<k>"``, ``"b<k>"``) to the caller's own
    C-contiguous float64 arrays, read in place at every run (the loop's value buffers, DAQP's box); the others
    are this object's arrays, filled by :meth:`run`.
    """

    def __init__(self, n: int, sizes: Sequence[int], W: F64, tol: float, rcond: float,
                 bound: Mapping[str, F64] | None = None):
        import casadi as ca

        self.n, self.sizes, self.rcond = n, tuple(sizes), rcond
        x, h, lo, hi = (ca.SX.sym(s, n) for s in ("x", "h", "lo", "hi"))
        # a row-major (d, n) array bound to a buffer is the column-major (n, d) matrix: A_k' is the symbol
        Ats = [ca.SX.sym(f"At{k}", n, d) for k, d in enumerate(sizes)]
        bs = [ca.SX.sym(f"b{k}", d) for k, d in enumerate(sizes)]
        Wd = ca.DM(np.asarray(W, dtype=np.float64))
        xc = ca.fmin(ca.fmax(x, lo), hi)
        tx = tol * ca.fmax(1.0, ca.fabs(xc))
        up, dn = hi - xc <= tx, xc - lo <= tx
        s = up - dn  # +1 upper, -1 lower, 0 free
        both = ca.sum1(up * dn)
        outside = ca.sum1((xc > hi + tx) + (xc < lo - tx))
        Z = ca.SX.eye(n)
        f = n
        margins, resid, objs, gzs, bounds, firsts, Zs, steps, Ks = [], [], [], [], [], [], [], [], []
        self.ranks, self.freedom = [], []
        for k, (At, b, d) in enumerate(zip(Ats, bs, sizes)):
            r = At.T @ xc - b
            resid.append(r)
            objs.append(ca.sumsqr(r))
            nA = ca.sqrt(ca.sumsqr(At))
            self.freedom.append(f)
            if f == 0:
                self.ranks.append(0)
                continue
            scale = nA * (ca.sqrt(ca.sumsqr(r)) + ca.sqrt(ca.sumsqr(b)))
            gz = Z.T @ (At @ r)
            gzs.append(gz)
            bounds.append(tol * ca.fmax(1.0, scale))
            firsts.append(k == 0 and f == n)
            Zs.append(Z)
            rk = min(d, f)
            Q, R1 = _householder(Z.T @ At, rk)
            X = _inverse(R1)
            margins.append(_sigma_min_floor(X) / (rcond * ca.fmax(nA, 1e-300)))
            # the forward test (numpy's forward_error): the step to the level's optimum, B = A Z = R_1' Q_1'
            # where d <= f (B+ r exactly: ||R_1^{-T} r||; with multipliers ||R_1^{-T} R_1^{-1} Q_1' rho||), else
            # the bound ||R_1^{-1}||_F^2 ||rho|| (B of full column rank f, sigma_min(B) >= sigma_min(R_1))
            if d <= f:
                steps.append(ca.sqrt(ca.sumsqr(X.T @ r)))
                Ks.append(X.T @ X @ Q[:, :rk].T)
            else:
                steps.append(ca.sumsqr(X) * ca.sqrt(ca.sumsqr(gz)))
                Ks.append(ca.sumsqr(X) * Q.T)
            Z = Z @ Q[:, rk:]
            self.ranks.append(rk)
            f -= rk
        self.final_freedom = f
        e = xc - h
        objs.append(ca.dot(e, Wd @ e))
        if f:
            scale = float(np.linalg.norm(W)) * (ca.sqrt(ca.sumsqr(xc)) + ca.sqrt(ca.sumsqr(h)))
            gzs.append(Z.T @ (Wd @ e))
            bounds.append(tol * ca.fmax(1.0, scale))
            firsts.append(f == n)
            Zs.append(Z)
        ok: Any = (both == 0) * (outside == 0)
        for m in margins:
            ok = ok * (m > 1.0)  # NaN: false
        within: Any = ca.SX(1)
        step_bound = tol * ca.fmax(1.0, ca.sqrt(ca.sumsqr(xc)))
        for j, (gz, bd) in enumerate(zip(gzs, bounds)):
            inside = ca.sqrt(ca.sumsqr(gz)) <= bd
            within = within * inside
            if j < len(steps):  # a task level whose own gradient passes must pass the forward test too
                ok = ok * ca.logic_or(1 - inside, steps[j] <= step_bound)
        #: the levels with freedom, in order (the index of their outputs)
        self.free_levels = [k for k, fr in enumerate([*self.freedom, self.final_freedom]) if fr]
        # verdict: 1 certified with mu = 0 everywhere, 2 the structure holds but some level needs multipliers
        # (the second function, SxMultipliers), 0 not here (the numpy certificate decides)
        verdict = ok * ca.if_else(within, 1.0, 2.0)
        outs = [verdict, xc, ca.vertcat(*resid, *objs), s, ca.vertcat(*gzs) if gzs else ca.SX.zeros(1),
                ca.vertcat(*bounds, step_bound), *Zs, *Ks]
        self._fn = ca.Function("hier_certificate", [x, h, lo, hi, *Ats, *bs], [ca.densify(o) for o in outs])
        given = dict(bound or {})
        for a in given.values():
            if a.dtype != np.float64 or not a.flags.c_contiguous:
                raise ValueError("SxCertificate: a bound array must be C-contiguous float64")

        def arr(name: str, shape: tuple[int, ...], fill: float = 0.0) -> F64:
            return given[name] if name in given else np.full(shape, fill)

        self.x, self.h = arr("x", (n,)), arr("h", (n,))
        self.lo, self.hi = arr("lo", (n,), -np.inf), arr("hi", (n,), np.inf)
        self.A = [arr(f"A{k}", (d, n)) for k, d in enumerate(sizes)]
        self.b = [arr(f"b{k}", (d,)) for k, d in enumerate(sizes)]
        self.verdict, self.xc, self.s = np.zeros(1), np.zeros(n), np.zeros(n)
        #: the residuals A_k x_c - b_k of every level, then their squared norms and the final objective
        self.numbers = np.zeros(sum(sizes) + len(sizes) + 1)
        fr = [*self.freedom, self.final_freedom]
        self.gz = np.zeros(max(1, sum(fr[k] for k in self.free_levels)))
        self.bounds = np.zeros(len(bounds) + 1)  # the levels' dual bounds, then the forward test's
        # Z_k is (n, f_k) column-major: bound as a row-major (f_k, n) array, i.e. Z_k' (rows: its basis vectors)
        self.Zt = [np.zeros((fr[k], n)) for k in self.free_levels]
        # the forward test's matrices of the task levels with freedom, (rows, f) column-major: bound transposed
        self.Kt = [np.zeros((K.shape[1], K.shape[0])) for K in Ks]
        self._args = [self.x, self.h, self.lo, self.hi, *self.A, *self.b]
        self._outs = [self.verdict, self.xc, self.numbers, self.s, self.gz, self.bounds, *self.Zt, *self.Kt]
        self.bind(self._fn)
        #: the multipliers of the joints at a limit, on this function's outputs (evaluated where verdict is 2)
        self.multipliers = SxMultipliers(self, [fr[k] for k in self.free_levels], firsts, tol)
        self._mu_ran = False

    def run(self, x: F64, As: Sequence[F64], bs: Sequence[F64], h: F64, lo: F64, hi: F64) -> bool:
        """Copy the inputs that are not bound in place, evaluate: ``True`` where certified (else: ask numpy)."""
        for dst, src in ((self.x, x), (self.h, h), (self.lo, lo), (self.hi, hi)):
            if dst is not src:
                dst[:] = src
        for dst, src in zip((*self.A, *self.b), (*As, *bs)):
            if dst is not src:
                dst[:] = src
        return self.evaluate_bound()

    def evaluate_bound(self) -> bool:
        """Evaluate on the bound arrays as they are (and the multipliers where needed): ``True`` where certified."""
        self._run()
        v = self.verdict[0]
        self._mu_ran = v == 2.0
        if v == 1.0:
            return True
        if v == 2.0:
            return self.multipliers.evaluate_bound()
        return False

    def freedoms(self) -> list[int]:
        """After a certified run: the freedom of every level and of the final one (numpy only where flagged)."""
        fr = [*self.freedom, self.final_freedom]
        if not self._mu_ran:  # no multiplier: nothing pinned
            return fr
        m = self.multipliers
        got = m.fout.tolist()
        for j, k in enumerate(self.free_levels):
            v = got[j]
            if v < 0:  # several joints pinned above on a level with several free directions: numpy's rank
                P = self.Zt[j][:, m.pins[j] > 0]
                v = fr[k] - _rank(P, max(1.0, _norm(P)), self.rcond)
            fr[k] = int(v)
        return fr


class SxMultipliers(BoundSx):
    """The second function of :class:`SxCertificate`: the multipliers of the joints at a limit, level by level.

    Per level with freedom, where the projected gradient is not within its bound: the candidate multipliers, the
    level's pass on the recomputed residual, the joints pinned for the levels below.  Its inputs are the
    certificate's outputs (``s``, the projected gradients, the bounds, the bases), bound in place: evaluated right after the certificate, only where that says it is needed.
    """

    def __init__(self, cert: SxCertificate, dims: Sequence[int], firsts: Sequence[bool], tol: float):
        import casadi as ca

        n, rcond = cert.n, cert.rcond
        s = ca.SX.sym("s", n)
        gz_all = ca.SX.sym("gz", cert.gz.size)
        bounds = ca.SX.sym("bounds", cert.bounds.size)
        Zs = [ca.SX.sym(f"Z{j}", n, f) for j, f in enumerate(dims)]
        Ks = [ca.SX.sym(f"K{j}", Kt.shape[1], Kt.shape[0]) for j, Kt in enumerate(cert.Kt)]
        step_bound = bounds[len(dims)]
        ok: Any = ca.SX(1)
        fouts, pins_out = [], []
        pin = ca.SX.zeros(n)  # joints pinned by a positive multiplier of a level above
        at = 0
        for j, (f, first, Z) in enumerate(zip(dims, firsts, Zs)):
            gz, bound = gz_all[at:at + f], bounds[j]
            at += f
            within = ca.sqrt(ca.sumsqr(gz)) <= bound
            C = (ca.SX.eye(n) if first else Z).T @ ca.diag(s)
            mu = ca.if_else(within, ca.SX.zeros(n), nnls_candidate(gz, C, first))
            # the level passes on the residual recomputed from the candidate, never on the candidate's own account,
            # and (a task level) on the forward test of that residual
            rho = gz + C @ mu
            passed = ca.sqrt(ca.sumsqr(rho)) <= bound
            if j < len(Ks):
                passed = passed * (ca.sqrt(ca.sumsqr(Ks[j] @ rho)) <= step_bound)
            ok = ok * ca.logic_or(within, passed)
            # the freedom this level reports: f minus the rank of Z' on the joints pinned above (one joint or
            # one free direction: its norm; several of both: -1, the caller's numpy rank)
            count = ca.sum1(pin)
            drop = ca.if_else(ca.sqrt(ca.sumsqr(ca.diag(pin) @ Z)) > rcond, 1.0, 0.0)
            fouts.append(f - drop if f == 1 else ca.if_else(count <= 1, f - drop, -1.0))
            pins_out.append(pin)
            strong = mu > math.sqrt(tol) * ca.fmax(1.0, ca.mmax(mu))
            pin = ca.fmax(pin, strong)
        self._fn = ca.Function("hier_multipliers", [s, gz_all, bounds, *Zs, *Ks],
                               [ca.densify(o) for o in (ok, ca.vertcat(*fouts) if fouts else ca.SX.zeros(1),
                                                        *pins_out)])
        self.ok = np.zeros(1)
        self.fout = np.zeros(max(1, len(fouts)))
        self.pins = [np.zeros(n) for _ in dims]
        self._args = [cert.s, cert.gz, cert.bounds, *cert.Zt, *cert.Kt]
        self._outs = [self.ok, self.fout, *self.pins]
        self.bind(self._fn)

    def run(self) -> bool:
        """Evaluate on the certificate's current outputs: ``True`` where every level passes."""
        return self.evaluate_bound()

    def evaluate_bound(self) -> bool:
        """Evaluate on the certificate's current outputs: ``True`` where every level passes."""
        self._run()
        return bool(self.ok[0] == 1.0)

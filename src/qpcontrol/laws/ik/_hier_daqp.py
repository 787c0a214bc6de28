r"""The strict-priority step in one DAQP call, certified level by level, for :func:`solve_hierarchical`.

**What DAQP 0.11's hierarchical mode solves** (read from its source,
``src/hierarchical.c`` and ``src/factorization.c``, and measured here).
``daqp.solve(H, f, A, bupper, blower, sense, break_points=bp)`` with ``H``
positive definite (``H=None`` means an LP, handled by DAQP's proximal method,
which refuses a hierarchy: exit flag −8) and ``bp = [m_0, e_1, ..., e_p]``:
the constraints before ``m_0`` (the simple bounds first) are hard, level
:math:`i` is rows ``e_{i-1} .. e_i - 1``.  Level by level it solves the
least-distance problem :math:`\min \tfrac12\|v\|^2 + \tfrac1{2\rho}\|\hat s\|^2`
(:math:`v` the whitened :math:`x`, :math:`\rho` = ``rho_soft``) with the
level's rows softened, then fixes the level's bounds to the attained slack.
Two consequences decide how it can be used here:

* a level's slack is measured on **row-normalised** constraints
  (``daqp_normalize_M``): DAQP minimises
  :math:`\sum_i (a_i^\top x - b_i)^2 / \|a_i\|^2_{H^{-1}}`, the squared
  :math:`H`-distances to the rows' hyperplanes, not the task's least squares
  :math:`\|J x - \dot y\|^2_M` (two rows ``2 x_1 = 2`` and ``x_1 = 0`` in one
  level: DAQP answers :math:`x_1 = 1/2`, the least squares :math:`4/5`).  An
  equality task is therefore handed to DAQP rotated by an orthogonal
  :math:`Q` that makes its rows' :math:`H^{-1}`-norms equal
  (:func:`equal_norm_rows`): :math:`\|Q(Jx - \dot y)\| = \|Jx - \dot y\|`,
  and the normalisation becomes one common factor.  Inequality rows cannot be
  rotated; where such rows are violated at the optimum with unequal norms the
  answer can differ from the lexicographic one, and the certificate below
  refuses it;
* each level is solved only to :math:`O(\rho)` (the objective ``H, f`` is in
  every level's problem with weight :math:`\rho`): ``rho_soft`` is set to
  :data:`RHO_SOFT`, and where that answer is refused, once more to :data:`RHO_RETRY`
  (:func:`fast_step`: measured, DAQP at 1e-8 sometimes stops short of a bound or keeps a wrong one).

**The certificate** (:func:`certify`): given the returned :math:`x`, for each
level :math:`k` (highest first, then the final :math:`\min\|x - h\|^2_W`) the
level's optimality over :math:`S_{k-1}` is checked by its KKT conditions.
:math:`S_{k-1}` is described by :math:`x`'s own values: the task rows of the
levels above as equalities :math:`J_j x' = J_j x`, their rows violated at
:math:`x` as equalities, their other rows and the hard box as inequalities
(those active at :math:`x` with multipliers :math:`\mu \ge 0`).  By induction
this is exact: level 1's KKT makes :math:`x` optimal for level 1, so its
values are the unique optimal ones and :math:`S_1` is the set described, and
so on down.  With :math:`Z` an orthonormal basis of the equalities' null
space, level :math:`k`'s gradient :math:`g_k` must satisfy
:math:`\min_{\mu \ge 0} \|Z^\top(g_k + N\mu)\| \le \text{tol}` (:math:`N` the
outward normals of the active inequality rows, a non-negative least squares
problem); a row whose multiplier is positive is active on the whole optimal
set (complementary slackness) and joins the equalities below.  The dual residual alone cannot see a task
direction of small singular value :math:`\sigma` (the gradient there is :math:`\sigma` times the task's
residual), and DAQP gives such a direction up for the levels below where :math:`\sigma^2 \lesssim` ``rho_soft``
(singular values (1, 1e-3, 1e-6): level 1 missed by 6e-7, dq 0.65 from the strict-priority answer, certified;
the tester's defect 2, session 8), so each task level must also pass a **forward test**: the step from
:math:`x` to the level's optimum on :math:`S_{k-1}` (:func:`forward_error`) within
:math:`\text{tol}\max(1, \|x\|)`.  The rank convention is the cascade's and eq. (93)'s (errata E20): a
direction counts where its pivot exceeds ``rcond`` times the level's task norm; a direction that counts but
that the solver cannot resolve to the tier is refused, never traded for a lower level.  Any failure
(DAQP's exit flag, a violated hard bound, a level not certified) is reported
with its reason, and :func:`solve_hierarchical` answers by the cascade.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ._hier_nnls import _dtrtrs, _nnls_residual, _norm, _rrqr
from ._hier_types import HierarchicalSolution, LevelOutcome

__all__ = ["RHO_SOFT", "RHO_RETRY", "PATH", "LevelData", "HierCertificate", "DaqpHierarchy", "equal_norm_rows",
           "daqp_hierarchy", "certify", "fast_step", "daqp_solution"]

F64 = NDArray[np.float64]

#: DAQP's soft-constraint weight in the hierarchy: a level is solved to O(rho).  Measured on 120 random
#: hierarchies (tests/laws/ik/test_hierarchical_daqp.py's generator) against the brute-force solve: 1e-6 to 1e-8
#: certify the same 101 with errors <= 6e-9; from 1e-10 down DAQP's singularity test starts refusing dependent
#: soft rows (exit flag 3, a level unsolved): 99 at 1e-10, 34 at 1e-14
RHO_SOFT = 1e-8
#: the second try where DAQP's answer at RHO_SOFT is refused: on the Panda bench with limits DAQP at 1e-8 keeps a
#: joint at its bound that the lexicographic optimum leaves (38 of 10 000 closed-loop steps, refused at the
#: orientation level with dual residuals 0.1-0.6); the same problems at 1e-6 (and at 1e-10) are all certified
#: (issue 19, hier; measured on those 38 and 200 certified ones, which stay certified at 1e-6)
RHO_RETRY = 1e-6
#: DAQP's exit flags that mean "solved" (2: some soft constraint violated, the normal case of a hierarchy)
_DAQP_OK = (1, 2)


#: ``HierarchicalSolution.path`` of a certified answer of DAQP's hierarchical mode
PATH = "hierarchical:daqp"


@dataclass(frozen=True, eq=False)
class LevelData:
    r"""One level on validated data: the whitened task :math:`\|A x - b\|^2` and the soft rows :math:`G x \le g`.

    ``J``, ``y``: the task as given (``A = L^T J``, ``b = L^T y``), for the reported error; ``None`` without one.
    """

    A: F64  # (d, n): L' J, the task whitened by its metric M = L L'
    b: F64  # (d,)
    G: F64  # (s, n)
    g: F64  # (s,)
    name: str
    J: F64 | None = None
    y: F64 | None = None


@dataclass(frozen=True, eq=False)
class HierCertificate:
    """The outcome of :func:`certify`: certified or not (with the reason), and what each level achieved."""

    ok: bool
    reason: str
    freedom: tuple[int, ...]  # null-space dimension each level (and the final one) could move in
    ranks: tuple[int, ...]  # directions each level's task controlled
    final_freedom: int


def equal_norm_rows(B: F64, b: F64, Winv: NDArray[Any] | None) -> tuple[F64, F64]:
    r"""``(Q B, Q b)`` with :math:`Q` orthogonal and the rows of :math:`QB` of equal :math:`W^{-1}`-norm.

    :math:`S = B W^{-1} B^\top` (``Winv=None``: :math:`W = I`) has diagonal
    :math:`\mathrm{diag}(Q S Q^\top)` constant (its mean,
    :math:`\mathrm{tr}\,S/d`), which at most :math:`d - 1` plane rotations
    reach (the constructive Schur–Horn step: a rotation in the plane of an
    entry below the mean and one above sets the first to the mean, the trace
    is kept).  Least squares are invariant: :math:`\|Q(Bx - b)\| = \|Bx - b\|`.
    The rotations act on the small :math:`S` in Python floats (a few dozen
    flops; numpy calls on 3 x 3 arrays cost more than the arithmetic).
    """
    d = B.shape[0]
    if d < 2:
        return B, b
    S = (B @ B.T if Winv is None else B @ Winv @ B.T).tolist()
    D = [S[i][i] for i in range(d)]
    mu = sum(D) / d
    eps = 1e-15 * mu
    if max(D) - min(D) <= eps:
        return B, b
    Q = [[1.0 if i == j else 0.0 for j in range(d)] for i in range(d)]
    for _ in range(d - 1):
        i = min(range(d), key=D.__getitem__)
        j = max(range(d), key=D.__getitem__)
        a, c, sij = D[i], D[j], S[i][j]
        if c - mu <= eps or mu - a <= eps:
            break
        t = (sij + math.sqrt(sij * sij + (c - mu) * (mu - a))) / (c - mu)  # root of (c-mu)t^2 - 2 s t + (a-mu)
        cs = 1.0 / math.sqrt(1.0 + t * t)
        sn = t * cs
        for M in (S, Q):  # rows i, j <- G (rows i, j), G = [[cs, -sn], [sn, cs]]
            ri, rj = M[i], M[j]
            M[i] = [cs * u - sn * v for u, v in zip(ri, rj)]
            M[j] = [sn * u + cs * v for u, v in zip(ri, rj)]
        for row in S:  # columns i, j <- (columns i, j) G'
            u, v = row[i], row[j]
            row[i], row[j] = cs * u - sn * v, sn * u + cs * v
        D = [S[k][k] for k in range(d)]
    Qa = np.array(Q)
    return Qa @ B, Qa @ b


class DaqpHierarchy:
    """DAQP's arrays for one structure (joints, level sizes, box or not, ``W``), allocated once, refilled per solve.

    ``bp = [m_0, e_1, ..., e_p]`` (module docstring): the ``n`` simple bounds (if any) are the hard part.
    """

    def __init__(self, n: int, sizes: Sequence[tuple[int, int]], boxed: bool, W: F64, Winv: NDArray[Any]):
        self.n, self.sizes, self.boxed = n, tuple(sizes), boxed
        self.W, self.winv = W, None if bool(np.array_equal(W, np.eye(n))) else Winv
        ms = n if boxed else 0
        m = sum(d + s for d, s in sizes)
        self.A = np.zeros((m, n))
        self.bupper, self.blower = np.full(ms + m, np.inf), np.full(ms + m, -np.inf)
        self.sense = np.zeros(ms + m, dtype=np.intc)
        bp, end, self.slices = [ms], ms, []
        for d, s in sizes:
            self.slices.append((end - ms, end - ms + d, end - ms + d + s))
            end += d + s
            bp.append(end)
        self.bp = np.array(bp, dtype=np.intc)
        self.ms = ms
        self._h = np.zeros(n)
        self.f = np.zeros(n)  # -W h, DAQP's linear term
        #: the rotation of the tasks as one SX function writing into these arrays (:meth:`attach_rotation`)
        self.rot: Any = None

    def attach_rotation(self) -> Any:
        """Build the tasks' rotation as one SX function bound to these arrays (for a loop); returns it."""
        from ._hier_rot_sx import SxRotation

        ms = self.ms
        targets = [(self.A[r0:r1], self.bupper[ms + r0:ms + r1], self.blower[ms + r0:ms + r1])
                   for r0, r1, _ in self.slices]
        self.rot = SxRotation(self.n, [d for d, _ in self.sizes], self.winv, targets)
        return self.rot

    def solve(self, levels: Sequence[LevelData], lo: F64, hi: F64, h: F64, settings: dict[str, Any],
              rotate: bool = True) -> tuple[F64, int, int]:
        """One ``daqp.solve`` of the whole hierarchy: ``(x, exit flag, iterations)``.

        ``rotate=False`` hands the tasks over as they are: right wherever every level with unequal row norms is
        attained (zero error), where the rows' weights do not matter (module docstring).
        """
        import daqp

        n, ms, A, bu, bl = self.n, self.ms, self.A, self.bupper, self.blower
        rot = self.rot if rotate else None
        if rot is not None:  # tasks of two or three rows rotated in one SX call, straight into A, bu, bl
            rot.run([lev.A for lev in levels], [lev.b for lev in levels])
        redo = () if rot is None else [k for j, k in enumerate(rot.python) if rot.unequal[j] > 0.0]
        for k, (lev, (r0, r1, r2)) in enumerate(zip(levels, self.slices)):
            if r1 > r0 and (rot is None or k in redo):
                B, c = equal_norm_rows(lev.A, lev.b, self.winv) if rotate else (lev.A, lev.b)
                A[r0:r1] = B
                bu[ms + r0:ms + r1] = c
                bl[ms + r0:ms + r1] = c
            if r2 > r1:
                A[r1:r2] = lev.G
                bu[ms + r1:ms + r2] = lev.g
        fixed = None
        if ms:
            bu[:n] = hi
            bl[:n] = lo
            eq = lo == hi
            if eq.any():
                fixed = eq & np.isfinite(lo)
            self.sense[:n] = 0 if fixed is None else np.where(fixed, 5, 0)  # a fixed joint: a hard equality
        if not np.array_equal(h, self._h):
            self._h[:] = h
            self.f[:] = -(self.W @ h)
        x, _, flag, info = daqp.solve(self.W, self.f, A, bu, bl, self.sense, break_points=self.bp,
                                      **{"rho_soft": RHO_SOFT, "eps_prox": 0.0, **settings})
        if ms:
            # DAQP meets a simple bound to about 1e-7 in a hierarchy (measured on the Panda bench, primal_tol 1e-10):
            # the point is put back on the box (the certificate then judges the projected point); a fixed joint
            # is exactly its value
            np.clip(x, lo, hi, out=x)
        return x, int(flag), int(info["iterations"])


def daqp_hierarchy(levels: Sequence[LevelData], lo: F64, hi: F64, W: F64, Winv: F64, h: F64,
                   settings: dict[str, Any]) -> tuple[F64, int, int]:
    """One ``daqp.solve`` of the whole hierarchy on a fresh :class:`DaqpHierarchy`."""
    boxed = bool(np.isfinite(lo).any() or np.isfinite(hi).any())
    plan = DaqpHierarchy(W.shape[0], [(lev.A.shape[0], lev.G.shape[0]) for lev in levels], boxed, W, Winv)
    return plan.solve(levels, lo, hi, h, settings)


def forward_error(r: F64, rho: F64, Q: F64, R: F64, piv: NDArray[Any], k: int, exact: bool) -> float:
    r"""The length of the step from ``x`` to the level's optimum given the levels above: the forward test.

    The dual residual alone cannot see a task direction of small singular value :math:`\sigma`: the gradient
    there is :math:`\sigma` times the task's residual, and the dq error the residual divided by :math:`\sigma`
    (DAQP's soft-constraint regularisation gives such a direction up for the levels below wherever
    :math:`\sigma^2 \lesssim` ``rho_soft``; the tester's defect 2).  With :math:`B = A_k Z_k` and its
    pivoted QR :math:`B^\top\Pi = QR` of rank ``k`` (the certificate's own rank decision, so the step lies in
    the directions the level controls), :math:`R_{11}` its leading triangle:

    * ``exact`` (no multiplier, no soft row; the task's rows independent, ``k = d``): the least-squares step
      :math:`\delta = B^+ r`, :math:`\|\delta\| = \|R_{11}^{-\top}\Pi^\top r\|` (rounding: eps cond(B));
    * a full-rank task with multipliers or soft rows: :math:`\rho = Z^\top(A^\top r + G^\top w + N\mu)` (the
      stationarity residual, zero at the optimum) in task units and back,
      :math:`\|R_{11}^{-\top}R_{11}^{-1}Q_1^\top\rho\|`, i.e. :math:`\|(B^\top B)^+\rho\|` on the row space;
    * otherwise (``k < d``) the bound :math:`\|R_{11}^{-1}\|_F^2\,\|Q_1^\top\rho\|`
      (:math:`\sigma_k(B) \ge \sigma_{\min}(R_{11}) \ge 1/\|R_{11}^{-1}\|_F`).
    """
    if k == 0:
        return 0.0
    R11 = R[:k, :k]
    if k == r.size:
        if exact:
            return _norm(_dtrtrs(R11, r[piv[:k]], trans=1)[0])
        t = _dtrtrs(R11, Q[:, :k].T @ rho)[0]
        return _norm(_dtrtrs(R11, t, trans=1)[0])
    Xi = _dtrtrs(R11, np.eye(k))[0]
    return _norm(Xi) ** 2 * _norm(Q[:, :k].T @ rho)


def certify(x: F64, levels: Sequence[LevelData], lo: F64, hi: F64, W: F64, h: F64, tol: float,
            rcond: float) -> HierCertificate:
    """Check that ``x`` is the lexicographic optimum, level by level (module docstring).

    Rank decisions use ``rcond`` times the Frobenius norm of the level's task
    (an upper bound of its spectral norm, so never a smaller threshold).
    """
    n = x.size
    sx = np.maximum(1.0, np.abs(x))
    freedom: list[int] = []
    ranks: list[int] = []

    def fail(why: str) -> HierCertificate:
        return HierCertificate(False, why, tuple(freedom), tuple(ranks), 0)

    tx = tol * sx
    if (x > hi + tx).any() or (x < lo - tx).any():
        return fail("a hard joint limit is violated")
    # a row counts as active within the tier of its side (DAQP meets an active side to its primal_tol); a row a
    # little further in is inactive, and if it should have been active the dual residual says so: never the
    # other way round (a multiplier on a row that is not active would break complementarity)
    at_hi, at_lo = hi - x <= tx, x - lo <= tx
    normals = []  # outward normals of the active inequality rows, multipliers >= 0
    Z = None  # the identity until a level restricts it (no product with I)
    if at_hi.any() or at_lo.any():
        fixed = at_hi & at_lo & (lo == hi)
        if fixed.any():
            Z = np.eye(n)[:, ~fixed]
            at_hi, at_lo = at_hi & ~fixed, at_lo & ~fixed
        I = np.eye(n)
        normals = [I[at_hi], -I[at_lo]]
    pinned: list[F64] = []  # for the report only: rows pinned by a positive multiplier (the cascade's freedom)
    for lev in [*levels, None]:
        if lev is None:
            e = x - h
            grad, label = W @ e, "final level (min ||dq - h||_W)"
            scale = _norm(W) * (_norm(x) + _norm(h))
        else:
            r = lev.A @ x - lev.b
            grad = lev.A.T @ r
            scale = _norm(lev.A) * (_norm(r) + _norm(lev.b))
            if lev.G.shape[0]:
                v = lev.G @ x - lev.g
                w = np.maximum(v, 0.0)
                grad = grad + lev.G.T @ w
                scale += _norm(lev.G) * (_norm(w) + _norm(lev.g))
            label = f"level {lev.name!r}"
        nz = n if Z is None else Z.shape[1]
        if pinned and nz:
            P = np.vstack(pinned) if len(pinned) > 1 else pinned[0]
            if Z is not None:
                P = P @ Z
            if P.shape[0] == 1:
                freedom.append(nz - int(_norm(P) > rcond * max(1.0, _norm(pinned[0]))))
            else:
                freedom.append(nz - _rrqr(P.T, max(1.0, _norm(P)), rcond)[0])
        else:
            freedom.append(nz)
        if nz:
            bound = tol * max(1.0, scale)
            gz = grad if Z is None else Z.T @ grad
            res, rho = _norm(gz), None
            if normals and res > bound:  # mu = 0 is a valid multiplier where the projected gradient vanishes
                N = np.vstack(normals)
                C = N.T if Z is None else Z.T @ N.T
                res, mu = _nnls_residual(gz, C)
                rho = gz + C @ mu
                strong = mu > math.sqrt(tol) * max(1.0, float(mu.max()))
                if strong.any():
                    pinned.append(N[strong])
            if res > bound:
                return fail(f"{label}: not optimal given the levels above (dual residual {res:.1e} > {bound:.1e})")
        if lev is None:
            break
        # S_k: the task's values as equalities; every soft row as G_i x <= g_i + w_i (w the attained violation,
        # unique at the optimum), active where violated or at its side: an exact description of the optimal set
        if lev.A.shape[0] and nz:
            k, Q, R, piv = _rrqr((lev.A if Z is None else lev.A @ Z).T, _norm(lev.A), rcond)
            exact = rho is None and not lev.G.shape[0]  # the gradient is A'r alone: the step from r itself
            fe = forward_error(r, gz if rho is None else rho, Q, R, piv, k, exact)
            if fe > tol * max(1.0, _norm(x)):
                return fail(f"{label}: its task is not at its optimum given the levels above (the step to it "
                            f"{fe:.1e} > {tol * max(1.0, _norm(x)):.1e}: an ill-conditioned task DAQP gave up)")
            ranks.append(k)
            Z = Q[:, k:] if Z is None else Z @ Q[:, k:]
        else:
            ranks.append(0)
        if lev.G.shape[0]:
            act = v >= -tol * np.maximum(1.0, np.abs(lev.g))
            if act.any():
                normals.append(lev.G[act])
    return HierCertificate(True, "", tuple(freedom[:-1]), tuple(ranks), freedom[-1])


def fast_step(plan: DaqpHierarchy, levels: Sequence[LevelData], lo: F64, hi: F64, h: F64, settings: dict[str, Any],
              tol: float, rcond: float, sx: Any = None) -> tuple[F64, HierCertificate, int]:
    """DAQP's hierarchy and its certificate: ``(x, certificate, iterations)``; a bad exit flag is a failed one.

    Without hard limits and inequality rows, first with the tasks as given (attained tasks need no rotation);
    where that answer is not certified, once more at ``rho_soft`` :data:`RHO_RETRY` (unless the caller set
    ``rho_soft``), then with each task's rows rotated to equal norms (:func:`equal_norm_rows`); with limits or
    inequality rows the rotated form first.  The last answer's certificate is the verdict.  Deterministic: the
    route depends on the problem's structure and this step's data only.  ``sx``: a
    :class:`~qpcontrol.laws.ik._hier_cert_sx.SxCertificate` for these sizes, used where no soft row is present,
    no joint is fixed and its pivots check (else :func:`certify`).
    """
    iters = 0
    # with a hard box or inequality rows the tasks are often not attained (measured on the Panda bench: a third
    # of the steps), so the rotated form goes first there; without them the tasks as given first
    first = plan.boxed or any(lev.G.shape[0] for lev in levels)
    attempts = [(first, settings)]
    if "rho_soft" not in settings:  # the caller's own rho_soft is not second-guessed
        attempts.append((first, {**settings, "rho_soft": RHO_RETRY}))
    attempts.append((not first, settings))
    for rotate, opts in attempts:
        x, flag, it = plan.solve(levels, lo, hi, h, opts, rotate)
        iters += it
        if flag not in _DAQP_OK:
            cert = HierCertificate(False, f"DAQP's hierarchy ended with exit flag {flag}", (), (), 0)
        else:
            quick = _sx_verdict(sx, x, levels, lo, hi, h) if sx is not None else None
            cert = quick if quick is not None else certify(x, levels, lo, hi, plan.W, h, tol, rcond)
        if cert.ok:
            break
    return x, cert, iters


def _sx_verdict(sx: Any, x: F64, levels: Sequence[LevelData], lo: F64, hi: F64, h: F64) -> HierCertificate | None:
    """The certificate from ``sx``, or ``None`` where that does not certify (then :func:`certify` decides).

    ``sx`` is a :class:`~qpcontrol.laws.ik._hier_cert_sx.SxCertificate` for these sizes; ``None`` for a soft
    row, a joint at both limits, a task that lost rank, a level its multipliers do not pass.
    """
    if any(lev.G.shape[0] for lev in levels):
        return None
    if not sx.run(x, [lev.A for lev in levels], [lev.b for lev in levels], h, lo, hi):
        return None
    fr = sx.freedoms()
    return HierCertificate(True, "", tuple(fr[:-1]), tuple(sx.ranks), fr[-1])


def daqp_solution(plan: DaqpHierarchy, levels: Sequence[LevelData], lo: F64, hi: F64, h: F64,
                  settings: dict[str, Any], tol: float, rcond: float, sx: Any = None
                  ) -> tuple[HierarchicalSolution | None, str]:
    """The certified answer as a :class:`HierarchicalSolution` (``path`` :data:`PATH`), or ``(None, reason)``."""
    x, cert, iters = fast_step(plan, levels, lo, hi, h, settings, tol, rcond, sx)
    if not cert.ok:
        return None, cert.reason
    x.setflags(write=False)
    W = plan.W
    outcomes = []
    for lev, nz in zip(levels, cert.freedom):
        r = lev.A @ x - lev.b
        if lev.J is None or lev.y is None:
            err = None
        else:  # an unweighted task is its whitened one (the same arrays): its error is r
            err = r if lev.J is lev.A and lev.y is lev.b else lev.J @ x - lev.y
        obj = float(r @ r)
        w = None
        if lev.G.shape[0]:
            w = np.maximum(lev.G @ x - lev.g, 0.0)
            obj += float(w @ w)
        outcomes.append(LevelOutcome(lev.name, "optimal" if nz else "no_freedom", obj, err, w, int(nz),
                                     "daqp" if nz else ""))
    e = x - h
    fin = LevelOutcome("final", "optimal" if cert.final_freedom else "no_freedom", float(e @ W @ e), None, None,
                       int(cert.final_freedom), "daqp", iters)
    return HierarchicalSolution(dq=x, levels=tuple(outcomes), final=fin, ranks=cert.ranks, path=PATH), ""

r"""The level QPs of :func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical`: built once, re-solved.

Every level's QP is written in the null-space coordinates :math:`u` of the
levels above, :math:`\dot q = \dot q^*_{k-1} + Z_{k-1} u`, with all its data as
DSL parameters,

.. math::
    \min_{u, w}\ \|A u - b\|^2 + \|w\|^2 \quad\text{s.t.}\quad
    G_s u - w \le g_s \ (\text{name ``soft''}),\qquad G_h u \le g_h \ (\text{name ``hard''}),

with :math:`A = L^\top J Z`, :math:`b = L^\top(\dot y - J\dot q^*_{k-1})`
(:math:`M = LL^\top` the task metric), :math:`G_s, g_s` the level's own soft
rows and :math:`G_h, g_h` the hard box and the kept inequalities of the levels
above.  The problem's structure is only its sizes :math:`(d, r, s, m)`, so one
built :class:`~qpcontrol.QP` per size serves every call with that size: it is
updated (``qp.update``) and re-solved warm-started by the DSL's numeric replay
instead of being rebuilt (:class:`LevelCache`).  Implements the level problems
of eqs. (93)–(94) of the seed notes with inequalities.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...exceptions import SolveError
from ...qp import QP, between, sqnorm

__all__ = ["LevelQP", "LevelCache", "default_cache", "solve_level", "row_space", "restrict", "moving_rows",
           "strongly_active"]

F64 = NDArray[np.float64]

#: at most this many level QPs (distinct sizes) are kept per cache; beyond, the cache starts afresh
CACHE_MAX = 64


class LevelQP:
    r"""One parametric level QP of sizes ``(d, r, s, m1, m2)`` (module docstring).

    ``d`` task rows, ``r`` null-space coordinates ``u``, ``s`` soft rows with
    their slack ``w``, ``m1`` one-sided hard rows :math:`G_1 u \le g_1`
    (constraint ``"hard"``) and ``m2`` two-sided ones
    :math:`l_2 \le G_2 u \le u_2` (constraint ``"box"``: a joint limited on
    both sides is one row, not two opposite ones).  Built with the first values
    it is given (so that the DSL traces the dense pattern of the data), then
    only updated.  Where ``G2`` is the identity (the first level's box:
    :math:`Z = I`) the two-sided rows are bounds on ``u`` (``bounds=True``),
    which every backend takes as simple bounds (HiGHS 1.16 loops on the same
    box given as rows; measured on the Panda bench's first level).
    """

    def __init__(self, A: F64, b: F64, Gs: F64, gs: F64, G1: F64, g1: F64, G2: F64, l2: F64, u2: F64,
                 bounds: bool = False):
        d, r = A.shape
        s, m1, m2 = Gs.shape[0], G1.shape[0], G2.shape[0]
        self.sizes = (d, r, s, m1, m2)
        self.bounds = bounds
        qp = QP()
        self.u = qp.variable("u", r)
        self.w = qp.variable("w", s) if s else None
        obj: Any = 0.0
        if d:
            obj = sqnorm(qp.parameter("A", (d, r), A) @ self.u - qp.parameter("b", d, b))
        if self.w is not None:
            obj = obj + sqnorm(self.w)
            qp.subject_to(qp.parameter("Gs", (s, r), Gs) @ self.u - self.w <= qp.parameter("gs", s, gs), name="soft")
        if m1:
            qp.subject_to(qp.parameter("G1", (m1, r), G1) @ self.u <= qp.parameter("g1", m1, g1), name="hard")
        if m2:
            rows = self.u if bounds else qp.parameter("G2", (m2, r), G2) @ self.u
            qp.subject_to(between(qp.parameter("l2", m2, l2), rows, qp.parameter("u2", m2, u2)), name="box")
        qp.minimize(obj)
        self.qp = qp
        self._fresh = True

    def set(self, A: F64, b: F64, Gs: F64, gs: F64, G1: F64, g1: F64, G2: F64, l2: F64, u2: F64) -> None:
        """Install new data (same sizes)."""
        if self._fresh:  # built with these values
            self._fresh = False
            return
        d, _, s, m1, m2 = self.sizes
        vals: dict[str, F64] = {}
        if d:
            vals.update(A=A, b=b)
        if s:
            vals.update(Gs=Gs, gs=gs)
        if m1:
            vals.update(G1=G1, g1=g1)
        if m2:
            vals.update(l2=l2, u2=u2)
            if not self.bounds:
                vals.update(G2=G2)
        self.qp.update(**vals)


class LevelCache:
    """Level QPs keyed by their sizes ``(d, r, s, m1, m2)`` and ``bounds``: a repeated hierarchy re-solves.

    A level of the same sizes as one solved before updates that QP's parameters and re-solves it
    (warm-started where the solver allows) instead of building a new one.
    """

    def __init__(self) -> None:
        self._qps: dict[tuple[Any, ...], LevelQP] = {}

    def get(self, A: F64, b: F64, Gs: F64, gs: F64, G1: F64, g1: F64, G2: F64, l2: F64, u2: F64) -> LevelQP:
        """The cached QP of these sizes with this data installed (built on first use)."""
        r, m2 = A.shape[1], G2.shape[0]
        bounds = m2 == r and bool(np.array_equal(G2, np.eye(r)))
        key = (A.shape[0], r, Gs.shape[0], G1.shape[0], m2, bounds)
        lev = self._qps.get(key)
        if lev is None:
            if len(self._qps) >= CACHE_MAX:
                self._qps.clear()
            lev = self._qps[key] = LevelQP(A, b, Gs, gs, G1, g1, G2, l2, u2, bounds)
        lev.set(A, b, Gs, gs, G1, g1, G2, l2, u2)
        return lev

    def __len__(self) -> int:
        return len(self._qps)

    def clear(self) -> None:
        """Forget every built QP (and its solver sessions)."""
        self._qps.clear()


_LOCAL = threading.local()


def default_cache() -> LevelCache:
    """The calling thread's cache (a QP is updated in place, so threads do not share one)."""
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        cache = _LOCAL.cache = LevelCache()
    return cache


def solve_level(lev: LevelQP, solver: str, options: dict[str, Any], label: str
                ) -> tuple[F64, F64 | None, F64, F64, str, int | None]:
    """Solve one level's QP: ``(u, w, z1, z2, status, iterations)``; a failure re-raised with the level named.

    ``z1 >= 0`` are the multipliers of the one-sided hard rows, ``z2`` those of
    the two-sided ones (positive where the upper side is active).
    """
    sol = lev.qp.solve(solver, **options)
    try:
        sol.raise_for_status()
    except SolveError as exc:
        raise type(exc)(f"{label}: {exc}", status=exc.status, raw=exc.raw, solution=exc.solution) from exc
    u = np.asarray(sol[lev.u], dtype=np.float64)
    w = None if lev.w is None else np.asarray(sol[lev.w], dtype=np.float64)
    m1, m2 = lev.sizes[3:]
    z1 = np.asarray(sol.dual("hard"), dtype=np.float64).reshape(-1) if m1 else np.zeros(0)
    z2 = np.asarray(sol.dual("box"), dtype=np.float64).reshape(-1) if m2 else np.zeros(0)
    return u, w, z1, z2, sol.status.value, sol.iterations


def row_space(B: F64, scale: float, rcond: float) -> tuple[F64, F64]:
    """Right singular vectors of ``B`` split into (seen, null) by the relative rank tolerance."""
    if B.shape[1] == 0:
        return np.zeros((0, 0)), np.zeros((0, 0))
    _, s, Vt = np.linalg.svd(B, full_matrices=True)
    k = int(np.sum(s > rcond * scale)) if scale > 0 else 0
    return Vt[:k].T, Vt[k:].T


def restrict(Z: F64, E: F64, rcond: float) -> F64:
    r"""``Z`` times an orthonormal basis of :math:`\ker(E Z)`: the directions of ``Z`` that keep ``E q`` fixed."""
    if E.shape[0] == 0 or Z.shape[1] == 0:
        return Z
    return Z @ row_space(E @ Z, float(np.linalg.norm(E, 2)), rcond)[1]


def moving_rows(G: F64, lo: F64, hi: F64, base: F64, Z: F64, rcond: float, anchored: bool) -> dict[str, Any]:
    r"""The rows of :math:`lo \le G\dot q \le hi` that still vary on :math:`\dot q = \text{base} + Z u`, in ``u``.

    A row whose :math:`\|G_i Z\| \le \text{rcond}\,\|G_i\|` is constant on the
    set (a level above fixed it, and it holds at ``base``) and is left out.
    The sides become ``lo - G base`` and ``hi - G base``; once ``base`` is a
    solved level's point (``anchored``) they are widened to contain 0: a row
    that the previous solver met only to its tolerance is relaxed by that
    violation, never more, so that ``u = 0`` stays feasible.  Returned as the
    level QP's one-sided rows ``G1 u <= g1`` (lower-only rows negated) and
    two-sided rows ``l2 <= G2 u <= u2``, with their indices into ``G``
    (``i1``, ``s1`` the sign each one-sided row got; ``i2``).
    """
    GZ = G @ Z
    keep = np.flatnonzero(np.linalg.norm(GZ, axis=1) > rcond * np.linalg.norm(G, axis=1))
    Gb = G[keep] @ base
    lr, hr = lo[keep] - Gb, hi[keep] - Gb
    if anchored:
        lr, hr = np.minimum(lr, 0.0), np.maximum(hr, 0.0)
    fl, fh = np.isfinite(lr), np.isfinite(hr)
    two, up, dn = fl & fh, fh & ~fl, fl & ~fh
    GZk = GZ[keep]
    return dict(
        G1=np.vstack([GZk[up], -GZk[dn]]), g1=np.concatenate([hr[up], -lr[dn]]),
        i1=np.concatenate([keep[up], keep[dn]]), s1=np.concatenate([np.ones(int(up.sum())), -np.ones(int(dn.sum()))]),
        G2=GZk[two], l2=lr[two], u2=hr[two], i2=keep[two])


def strongly_active(rows: dict[str, Any], u: F64, z1: F64, z2: F64, tau: float) -> NDArray[np.int64]:
    r"""Indices (into the full ``G``) of the rows active at ``u`` with a multiplier above ``tau`` (relative).

    By complementary slackness such a row is active on the level's whole
    optimal set, whichever optimal point and multipliers the solver returned.
    """
    zmax = max(1.0, float(np.abs(z1).max(initial=0.0)), float(np.abs(z2).max(initial=0.0)))
    t = tau * zmax
    g1, l2, u2 = rows["g1"], rows["l2"], rows["u2"]
    a1, a2 = rows["G1"] @ u, rows["G2"] @ u
    s1 = (z1 > t) & (g1 - a1 <= tau * np.maximum(1.0, np.abs(g1)))
    s2 = ((z2 > t) & (u2 - a2 <= tau * np.maximum(1.0, np.abs(u2)))) | (
        (z2 < -t) & (a2 - l2 <= tau * np.maximum(1.0, np.abs(l2))))
    return np.concatenate([rows["i1"][s1], rows["i2"][s2]]).astype(np.int64)

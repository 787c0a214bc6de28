r"""The multipliers of the joints at a limit in CasADi symbols: a fixed-size NNLS, checked afterwards.

The certificate of a level (:func:`~qpcontrol.laws.ik._hier_daqp.certify`) asks whether some
:math:`\mu \ge 0` on the joints at a limit makes the projected gradient vanish,

.. math:: \min_{\mu \ge 0} \|g_z + C\mu\| \le \text{bound}, \qquad C = Z^\top \operatorname{diag}(s),

with :math:`s_i = +1` (upper limit), :math:`-1` (lower) or :math:`0` (free: a zero column, so
:math:`\mu_i = 0`: complementarity by construction).  :func:`nnls_candidate` returns a :math:`\mu \ge 0` by a
fixed sequence of operations (so one SX function can hold it): the least squares on every support of at
most ``f`` columns (:func:`_supports`) where they are few, the best non-negative one kept; else cyclic
coordinate descent
(:math:`\mu_i \leftarrow \max(0, \mu_i - c_i^\top r / \|c_i\|^2)`) for a fixed number of sweeps, then the least
squares on the support it found (:func:`masked_lstsq`, a Cholesky of the support's Gram matrix, every other
coordinate held at 0), kept where it is non-negative and lowers the residual.  It is a *candidate* only:
the caller recomputes :math:`\|g_z + C\mu\|` from it and accepts the level only where that is within the
bound, so an inaccurate or wrong candidate can only refuse (the exact numpy certificate then decides),
never accept a point that is not optimal.  Two cases are exact in one sweep: :math:`Z = I` (distinct unit
columns: :math:`\mu_i = \max(0, -s_i g_i)`) and one free direction (a scalar :math:`g`: the first column of
the opposite sign zeroes it).
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["nnls_candidate", "masked_lstsq", "positive"]

#: coordinate-descent sweeps before the support's least squares (where the supports are too many to enumerate)
SWEEPS = 6
#: at most this many supports are enumerated (seven joints: at most 127)
SUPPORTS = 128


def positive(v: Any) -> Any:
    """``v`` where it is > 0, else 0 (a NaN gives 0: the comparison is false)."""
    import casadi as ca

    return ca.if_else(v > 0, v, 0.0)


def masked_lstsq(G: Any, c: Any, P: list[Any]) -> list[Any]:
    r"""The least squares :math:`\mu` on the support ``P`` (0/1 each): :math:`G_{PP}\mu_P = -c_P`, 0 elsewhere.

    ``G`` is the Gram matrix :math:`C^\top C` (n, n) and ``c`` = :math:`C^\top g_z`; the masked system
    :math:`P G P + (I - P)` is factored by an unrolled Cholesky.  Where the support's columns are dependent a
    pivot is not positive and the entries come out NaN or huge: the caller's residual check refuses them.
    """
    import casadi as ca

    n = len(P)
    M = [[P[i] * P[j] * G[i, j] + (1.0 - P[i] if i == j else 0.0) for j in range(n)] for i in range(n)]
    L: list[list[Any]] = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        d = M[j][j] - sum((L[j][k] * L[j][k] for k in range(j)), ca.SX(0))
        L[j][j] = ca.sqrt(d)
        for i in range(j + 1, n):
            L[i][j] = (M[i][j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / L[j][j]
    y: list[Any] = []
    for i in range(n):  # L y = -P c
        y.append((-P[i] * c[i] - sum((L[i][k] * y[k] for k in range(i)), ca.SX(0))) / L[i][i])
    mu: list[Any] = [ca.SX(0)] * n
    for i in reversed(range(n)):  # L' mu = y
        mu[i] = (y[i] - sum((L[k][i] * mu[k] for k in range(i + 1, n)), ca.SX(0))) / L[i][i]
    return [P[i] * m for i, m in enumerate(mu)]


def _supports(G: Any, c: Any, n: int, f: int) -> list[tuple[tuple[int, ...], Any, list[Any], Any]]:
    r"""Every support :math:`S` of at most ``f`` of the ``n`` columns: ``(S, valid, mu_S, c_S' mu_S)``.

    The least squares on :math:`S`, :math:`G_{SS}\mu_S = -c_S`, by a Cholesky factor grown along a depth-first
    walk of the supports (a support extends its prefix's factor by one row, and the forward substitution by one
    entry: shared work), then the back substitution.  ``valid``: every pivot above :math:`10^{-10}` of its
    diagonal entry (independent columns) and :math:`\mu_S \ge 0`;
    :math:`c_S^\top\mu_S = \|g_z + C_S\mu_S\|^2 - \|g_z\|^2` ranks them.
    """
    import casadi as ca

    out: list[tuple[tuple[int, ...], Any, list[Any], Any]] = []

    def walk(S: tuple[int, ...], L: list[list[Any]], y: list[Any], ok: Any) -> None:
        k = len(S)
        mu: list[Any] = [ca.SX(0)] * k
        for i in reversed(range(k)):  # L' mu = y
            mu[i] = (y[i] - sum((L[t][i] * mu[t] for t in range(i + 1, k)), ca.SX(0))) / L[i][i]
        valid = ok
        for m in mu:
            valid = valid * (m >= 0)
        out.append((S, valid, mu, sum((c[S[i]] * mu[i] for i in range(k)), ca.SX(0))))
        if k == f:
            return
        for j in range(S[-1] + 1, n):
            row: list[Any] = []
            for i in range(k):
                row.append((G[j, S[i]] - sum((row[t] * L[i][t] for t in range(i)), ca.SX(0))) / L[i][i])
            d = G[j, j] - sum((v * v for v in row), ca.SX(0))
            piv = ca.sqrt(ca.fmax(d, 1e-300))
            Lj = [*row, piv]
            yj = (-c[j] - sum((row[t] * y[t] for t in range(k)), ca.SX(0))) / piv
            walk((*S, j), [[*r, ca.SX(0)] for r in L] + [Lj], [*y, yj], ok * (d > 1e-10 * G[j, j]))

    for j in range(n):
        d = G[j, j]
        piv = ca.sqrt(ca.fmax(d, 1e-300))
        walk((j,), [[piv]], [-c[j] / piv], d > 0)
    return out


def nnls_candidate(gz: Any, C: Any, identity: bool) -> Any:
    r"""A :math:`\mu \ge 0` (n, 1) for :math:`\min_{\mu\ge0}\|g_z + C\mu\|` (module docstring); ``identity``: Z = I.

    With ``f`` free directions and ``n`` columns: :math:`Z = I` in closed form; ``f = 1`` by one sweep of
    coordinate descent (exact); otherwise every support of at most ``f`` columns where there are at most
    :data:`SUPPORTS` of them (an optimum has a support of independent columns, Caratheodory: the enumeration
    is exact up to the Gram systems' rounding), else coordinate descent and the least squares on its support.
    """
    import casadi as ca

    f, n = C.shape
    if identity:  # C = diag(s): separable
        return ca.vertcat(*[positive(-C[i, i] * gz[i]) for i in range(n)])
    count = sum(math.comb(n, k) for k in range(1, min(f, n) + 1))
    if f > 1 and count <= SUPPORTS:
        found = _supports(C.T @ C, C.T @ gz, n, f)
        best_val: Any = ca.SX(0)  # mu = 0: the value 0
        best: Any = ca.SX(-1)  # the index of the best support (-1: mu = 0)
        for idx, (_, valid, _, val) in enumerate(found):
            take = valid * (val < best_val)
            best = ca.if_else(take, idx, best)
            best_val = ca.if_else(take, val, best_val)
        picked: list[Any] = [ca.SX(0)] * n
        for idx, (S, _, mS, _) in enumerate(found):
            pick = best == idx
            for i, m in zip(S, mS):
                picked[i] = picked[i] + ca.if_else(pick, m, 0.0)
        return ca.vertcat(*picked)
    cols = [C[:, i] for i in range(n)]
    cn = [ca.sumsqr(c) for c in cols]
    mu: list[Any] = [ca.SX(0)] * n
    r = gz
    for _ in range(1 if f == 1 else SWEEPS):
        for i in range(n):
            step = -ca.dot(cols[i], r) / ca.if_else(cn[i] > 0, cn[i], 1.0)
            new = positive(mu[i] + step)
            r = r + cols[i] * (new - mu[i])
            mu[i] = new
    cd = ca.vertcat(*mu)
    if f == 1:
        return cd
    P = [ca.if_else(m > 0, 1.0, 0.0) for m in mu]
    ref = ca.vertcat(*[positive(m) for m in masked_lstsq(C.T @ C, C.T @ gz, P)])
    better = ca.sumsqr(gz + C @ ref) < ca.sumsqr(gz + C @ cd)
    return ca.if_else(better, ref, cd)

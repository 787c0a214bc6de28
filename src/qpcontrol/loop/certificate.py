r"""The certificate of :func:`qpcontrol.solution.residual_terms` on CasADi symbols, for the compiled loop.

The definition is written once, in :mod:`qpcontrol.solution`, over an object of array operations;
`_CasadiOps` gives those operations on ``SX`` symbols, so the loop's compiled verdict is the
same function as the general path's numpy certificate (the twin tests compare their answers).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ..solution import residual_terms
from ..tolerances import ACCEPT_RTOL, PSD_RTOL

__all__ = ["certificate_terms", "box_refinement"]

_FLOOR = float(np.finfo(np.float64).tiny)
_TINY = _FLOOR  # the pivot floor: a pivot not above tau is refused, this only keeps the sqrt real


class _CasadiOps:
    """The operations of :func:`~qpcontrol.solution.residual_terms` on CasADi ``SX`` symbols (``NumpyOps``' twin)."""

    cat = staticmethod(ca.vertcat)
    finite = staticmethod(lambda v: ca.fabs(v) < np.inf)
    keep = staticmethod(lambda mask, v: ca.if_else(mask, v, 0))  # v where mask, else 0; exact for infinite v
    drop = staticmethod(lambda mask, v: ca.if_else(mask, 0, v))  # 0 where mask, else v
    maximum = staticmethod(ca.fmax)
    amax = staticmethod(lambda v: ca.mmax(ca.fabs(v)) if v.numel() else ca.SX(0))
    vmax = staticmethod(ca.mmax)
    norm = amax
    total = staticmethod(ca.sum1)
    dot = staticmethod(ca.dot)
    fabs = staticmethod(ca.fabs)

    @staticmethod
    def max(*values: Any) -> Any:
        out = values[0]
        for v in values[1:]:
            out = ca.fmax(out, v)
        return out


def certificate_terms(H: Any, At: Any, q: Any, l: Any, u: Any, lb: Any, ub: Any, x: Any, y: Any, z: Any, r: Any
                      ) -> tuple[list[Any], Any, Any]:
    """:func:`~qpcontrol.solution.residual_terms` on CasADi symbols: the residuals, the objective and a finiteness flag.

    ``H`` is the dense ``P``, ``At`` the dense ``C`` transposed.  The flag is 0 if the point and every
    multiplier are finite, else NaN: then the numpy definition applies (CasADi's ``fmax`` drops a NaN,
    numpy's ``maximum`` keeps it).
    """
    primal, dual = residual_terms(_CasadiOps, H, q, At.T, l, u, lb, ub, x, y, z)
    assert dual is not None
    objective = 0.5 * ca.dot(x, H @ x) + ca.dot(q, x) + r
    finite = ca.sum1(ca.if_else(ca.fabs(ca.vertcat(x, y, z)) < np.inf, 0, np.nan))
    return primal + dual, objective, finite


def box_refinement(H: Any, At: Any, q: Any, l: Any, u: Any, lb: Any, ub: Any, x: Any, y: Any, z: Any,
                   atol: float, rtol: float) -> tuple[Any, Any]:
    r"""The forward-error estimate of :func:`qpcontrol.solution.forward_error` where a cheap test proves it.

    Returns ``(estimate, sure)``.  ``sure`` is 1 only when the estimate is the general path's and within
    half the tier (``atol + rtol ||x||_inf``): DAQP's active set holds bounds only (every row multiplier
    ``y`` exactly 0; DAQP's inactive multipliers are exact zeros), so with :math:`B` the bounds of nonzero
    ``z`` and :math:`F` the free variables the refinement step of the module docstring of
    :mod:`qpcontrol.solution` is

    .. math::
        \delta_B = b_B - x_B, \qquad P_{FF}\,\delta_F = -(r_d + P\delta_B)_F, \qquad r_d = Px + q + C^\top y + z,

    solved by a Cholesky factorisation :math:`P_{FF} = LL^\top` of fixed size (the fixed variables masked to
    an identity block); and it is proved accurate and the optimum's: the factorisation's every pivot
    positive, :math:`n \max|P_{ij}|\, \|L^{-1}\|_1 \|L^{-1}\|_\infty \le 1/` :data:`~qpcontrol.tolerances.PSD_RTOL`
    (a bound on the condition number of :math:`P_{FF}`, the norms of :math:`L^{-1}` bounded through the comparison
    matrix of :math:`L`, so the computed step has a relative error far below 1/2), the refined point
    :math:`x + \delta` keeps every other side and its bound multipliers :math:`-(P(x+\delta)+q)_B` push the
    right way (both to :data:`~qpcontrol.tolerances.ACCEPT_RTOL`, as ``forward_error`` checks) — then
    :math:`x+\delta` is the minimiser and :math:`\|\delta\|_\infty` the error of ``x``.  Anything else
    (an active row, a singular or ill-conditioned reduced Hessian, a set to correct, an estimate near
    the tier, a NaN) gives ``sure = 0``: the caller then runs the numpy ``forward_error``, which decides.
    """
    n = int(H.size1())
    free = [ca.if_else(z[j] == 0, 1, 0) for j in range(n)]
    b = ca.if_else(z > 0, ub, lb)
    dB = ca.if_else(z == 0, 0, b - x)
    g = H @ (x + dB) + q + At @ y + z
    # max |P_ij| <= max P_jj for the positive semidefinite P of a convex QP (and a P_FF that is not has a pivot <= 0)
    hmax = ca.mmax(ca.diag(H)) if n else ca.SX(0)
    tau = PSD_RTOL * hmax
    # M = F P F + (I - F): the reduced Hessian with the fixed variables an identity block; M = L L'
    L: list[list[Any]] = [[ca.SX(0)] * n for _ in range(n)]
    sure = ca.SX(1)
    for j in range(n):
        s = free[j] * H[j, j] + (1 - free[j]) - sum((L[j][k] * L[j][k] for k in range(j)), ca.SX(0))
        sure = ca.logic_and(sure, ca.logic_or(free[j] == 0, s > tau))
        d = ca.sqrt(ca.fmax(s, _TINY))
        L[j][j] = d
        for i in range(j + 1, n):
            L[i][j] = (free[i] * free[j] * H[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), ca.SX(0))) / d
    # ||M^-1||_2 <= ||L^-1||_1 ||L^-1||_inf, each bounded by the comparison matrix C(L) (|diagonal|, -|rest|):
    # |L^-1| <= C(L)^-1 entrywise (Higham, Accuracy and Stability, 8.2), so one triangular solve each with e
    ones_f = [ca.SX(1)] * n
    row = _lower_solve(L, ones_f, comparison=True)  # C(L)^-1 e: ||L^-1||_inf <= max
    col = _upper_solve(L, ones_f, comparison=True)  # C(L)^-T e: ||L^-1||_1 <= max
    inv_bound = (ca.mmax(ca.vertcat(*row)) * ca.mmax(ca.vertcat(*col))) if n else ca.SX(0)
    sure = ca.logic_and(sure, n * hmax * inv_bound <= 1.0 / PSD_RTOL)  # ||M_FF||_2 <= n max|P_ij|
    # w = -M^{-1} (F g): forward then back substitution
    w = _upper_solve(L, _lower_solve(L, [-free[i] * g[i] for i in range(n)]))
    delta = dB + ca.vertcat(*[free[i] * w[i] for i in range(n)]) if n else ca.SX(0, 1)
    xr = x + delta
    estimate = ca.mmax(ca.fabs(delta)) if n else ca.SX(0)

    # the primal scale of forward_error without its finite sides: smaller, so the feasibility test is stricter
    cx = At.T @ x
    p_scale = ca.fmax(ca.fmax(ca.mmax(ca.fabs(cx)) if cx.numel() else ca.SX(0), ca.mmax(ca.fabs(x))), _FLOOR) \
        if n else ca.SX(_FLOOR)
    ok = ca.logic_and(sure, ca.sum1(ca.fabs(y)) == 0 if y.numel() else ca.SX(1))
    if y.numel():
        cr = cx + At.T @ delta
        ok = ca.logic_and(ok, ca.mmax(ca.fmax(cr - u, l - cr)) <= ACCEPT_RTOL * p_scale)
    free_v = ca.vertcat(*free) if n else ca.SX(0, 1)
    if n:
        viol = ca.if_else(free_v == 1, ca.fmax(xr - ub, lb - xr), 0)
        ok = ca.logic_and(ok, ca.mmax(viol) <= ACCEPT_RTOL * p_scale)
        gr = H @ xr + q
        grad_scale = ca.fmax(ca.mmax(ca.fabs(gr)), _FLOOR)
        # an upper bound (z > 0) pushes with -gr_j >= 0, a lower one with -gr_j <= 0; a fixed variable either way
        wrong = ca.if_else(ca.logic_or(free_v == 1, lb == ub), 0, ca.if_else(z > 0, gr, -gr))
        ok = ca.logic_and(ok, ca.mmax(wrong) <= ACCEPT_RTOL * grad_scale)
    tol = atol + rtol * (ca.mmax(ca.fabs(x)) if n else ca.SX(0))
    ok = ca.logic_and(ok, ca.logic_and(ca.sum1(ca.fabs(delta)) < np.inf if n else ca.SX(1), estimate <= 0.5 * tol))
    return estimate, ok


def _lower_solve(L: list[list[Any]], b: list[Any], comparison: bool = False) -> list[Any]:
    """``L v = b`` by forward substitution (``comparison``: with ``-|L_ik|`` off the diagonal, ``|L_ii|`` on it)."""
    v: list[Any] = []
    for i in range(len(b)):
        acc = sum(((-ca.fabs(L[i][k]) if comparison else L[i][k]) * v[k] for k in range(i)), ca.SX(0))
        v.append((b[i] - acc) / L[i][i])  # the diagonal is a square root: positive
    return v


def _upper_solve(L: list[list[Any]], b: list[Any], comparison: bool = False) -> list[Any]:
    """``L' w = b`` by back substitution (``comparison`` as in :func:`_lower_solve`)."""
    n = len(b)
    w: list[Any] = [ca.SX(0)] * n
    for i in reversed(range(n)):
        acc = sum(((-ca.fabs(L[k][i]) if comparison else L[k][i]) * w[k] for k in range(i + 1, n)), ca.SX(0))
        w[i] = (b[i] - acc) / L[i][i]
    return w

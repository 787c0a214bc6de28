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

    solved by a Cholesky factorisation :math:`P_{FF} = R^\top R` of fixed size (the fixed variables masked to
    an identity block); and it is proved accurate and the optimum's: the factorisation's every pivot
    positive, :math:`n \max|P_{ij}|\, \|R^{-1}\|_1 \|R^{-1}\|_\infty \le 1/` :data:`~qpcontrol.tolerances.PSD_RTOL`
    (a bound on the condition number of :math:`P_{FF}`, the norms of :math:`R^{-1}` bounded through the comparison
    matrix of :math:`R`, so the computed step has a relative error far below 1/2), the refined point
    :math:`x + \delta` keeps every other side and its bound multipliers :math:`-(P(x+\delta)+q)_B` push the
    right way (both to :data:`~qpcontrol.tolerances.ACCEPT_RTOL`, as ``forward_error`` checks) — then
    :math:`x+\delta` is the minimiser and :math:`\|\delta\|_\infty` the error of ``x``.  Anything else
    (an active row, a singular or ill-conditioned reduced Hessian, a set to correct, an estimate near
    the tier, a NaN) gives ``sure = 0``: the caller then runs the numpy ``forward_error``, which decides.
    """
    n = int(H.size1())
    if n == 0:
        return ca.SX(0), ca.SX(0)
    # matrix operations throughout: each CasADi call from Python costs some 20 us, an SX scalar loop milliseconds
    free = ca.if_else(z == 0, 1, 0)
    b = ca.if_else(z > 0, ub, lb)
    dB = ca.if_else(z == 0, 0, b - x)
    g = H @ (x + dB) + q + At @ y + z
    # max |P_ij| <= max P_jj for the positive semidefinite P of a convex QP (and a P_FF that is not has a pivot <= 0)
    hmax = ca.mmax(ca.diag(H))
    tau = PSD_RTOL * hmax
    # M = F P F + (I - F): the reduced Hessian with the fixed variables an identity block; M = R'R (R upper)
    M = (free @ free.T) * H + ca.diag(1 - free)
    R = ca.chol(M)  # a pivot <= 0 gives NaN, which fails every test below
    d = ca.diag(R)
    sure = ca.sum1(ca.if_else(ca.logic_or(free == 0, d * d > tau), 0, 1)) == 0
    # ||M^-1||_2 = ||R^-1||_2^2 <= ||R^-1||_1 ||R^-1||_inf, each bounded through the comparison matrix C(R)
    # (|diagonal|, -|rest|): |R^-1| <= C(R)^-1 entrywise (Higham, Accuracy and Stability, 8.2), one solve each
    absR = ca.fabs(R)
    C = 2 * ca.diag(ca.diag(absR)) - absR
    e = ca.DM.ones(n)
    inv_bound = ca.mmax(ca.solve(C, e)) * ca.mmax(ca.solve(C.T, e))
    sure = ca.logic_and(sure, n * hmax * inv_bound <= 1.0 / PSD_RTOL)  # ||M_FF||_2 <= n max|P_ij|
    # w = -M^{-1} (F g): two triangular solves (CasADi solves a triangular SX by substitution)
    w = ca.solve(R, ca.solve(R.T, -free * g))
    delta = dB + free * w
    xr = x + delta
    estimate = ca.mmax(ca.fabs(delta))

    # the primal scale of forward_error without its finite sides: smaller, so the feasibility test is stricter
    cx = At.T @ x
    p_scale = ca.fmax(ca.fmax(ca.mmax(ca.fabs(cx)) if cx.numel() else ca.SX(0), ca.mmax(ca.fabs(x))), _FLOOR)
    ok = ca.logic_and(sure, ca.sum1(ca.fabs(y)) == 0 if y.numel() else ca.SX(1))
    if y.numel():
        cr = cx + At.T @ delta
        ok = ca.logic_and(ok, ca.mmax(ca.fmax(cr - u, l - cr)) <= ACCEPT_RTOL * p_scale)
    viol = ca.if_else(free == 1, ca.fmax(xr - ub, lb - xr), 0)
    ok = ca.logic_and(ok, ca.mmax(viol) <= ACCEPT_RTOL * p_scale)
    gr = H @ xr + q
    grad_scale = ca.fmax(ca.mmax(ca.fabs(gr)), _FLOOR)
    # an upper bound (z > 0) pushes with -gr_j >= 0, a lower one with -gr_j <= 0; a fixed variable either way
    wrong = ca.if_else(ca.logic_or(free == 1, lb == ub), 0, ca.if_else(z > 0, gr, -gr))
    ok = ca.logic_and(ok, ca.mmax(wrong) <= ACCEPT_RTOL * grad_scale)
    tol = atol + rtol * ca.mmax(ca.fabs(x))
    ok = ca.logic_and(ok, ca.logic_and(ca.sum1(ca.fabs(delta)) < np.inf, estimate <= 0.5 * tol))
    return estimate, ok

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
    half the tier (``atol + rtol ||x||_inf``).  DAQP's active set is read from its multipliers (its
    inactive ones are exact zeros): the bounds :math:`B` of nonzero ``z`` (at :math:`b_B`), the rows
    :math:`W` of nonzero ``y`` (at :math:`b_W`), :math:`F` the free variables.  The refinement step of the
    module docstring of :mod:`qpcontrol.solution`, with :math:`g = P(x + \delta_B) + q` and
    :math:`A = C_{WF}`, is

    .. math::
        \delta_B = b_B - x_B, \qquad
        \begin{pmatrix} P_{FF} & A^\top \\ A & 0 \end{pmatrix}
        \begin{pmatrix} \delta_F \\ \nu \end{pmatrix} = -\begin{pmatrix} g_F \\ C_W(x + \delta_B) - b_W \end{pmatrix},

    solved by the range-space method on fixed sizes (the fixed variables and inactive rows masked to identity
    blocks): :math:`P_{FF} = R^\top R`, :math:`S = A P_{FF}^{-1} A^\top = R_S^\top R_S` (Cholesky both).  It is
    proved accurate and the optimum's: every pivot positive, the condition numbers of :math:`P_{FF}` and
    :math:`S` bounded (:func:`_factor`) with a product at most 1 / :data:`~qpcontrol.tolerances.PSD_RTOL`, so
    the computed step's relative error is far below 1/2; the refined point :math:`x + \delta` keeps every
    other side, and its multipliers (:math:`\nu` on the rows, :math:`-(P(x+\delta)+q+C_W^\top\nu)_B` on the
    bounds) push the right way, both to :data:`~qpcontrol.tolerances.ACCEPT_RTOL` as ``forward_error``
    checks — then :math:`x+\delta` is the minimiser and :math:`\|\delta\|_\infty` the error of ``x``.
    Anything else (a singular or ill-conditioned reduced Hessian or row set, a set to correct, an estimate
    near the tier, a NaN) gives ``sure = 0``: the caller then runs the numpy ``forward_error``, which decides.
    """
    n, m = int(H.size1()), int(At.size2())
    if n == 0:
        return ca.SX(0), ca.SX(0)
    # matrix operations throughout: each CasADi call from Python costs some 20 us, an SX scalar loop milliseconds
    free = ca.if_else(z == 0, 1, 0)
    dB = ca.if_else(z == 0, 0, ca.if_else(z > 0, ub, lb) - x)
    g = H @ (x + dB) + q
    # the reduced Hessian F P F, the fixed variables an identity block (scaled), factored R'R (R upper)
    R, sure, kappa = _factor((free @ free.T) * H, free)
    u0 = ca.solve(R.T, free * g)
    if m:
        act = ca.if_else(y == 0, 0, 1)
        A = ((act @ free.T) * At.T)  # the active rows on the free columns, zero elsewhere
        e = act * (At.T @ (x + dB) - ca.if_else(y > 0, u, l))
        Y = ca.solve(R.T, A.T)  # R^-T A'
        Rs, sure_s, kappa_s = _factor(Y.T @ Y, act)
        nu = -ca.solve(Rs, ca.solve(Rs.T, Y.T @ u0 - e))
        sure, kappa = ca.logic_and(sure, sure_s), kappa * kappa_s
        w = -ca.solve(R, u0 + Y @ nu)
        row_push = At @ (act * nu)
    else:
        w = -ca.solve(R, u0)
        row_push = ca.SX.zeros(n)
    sure = ca.logic_and(sure, kappa <= 1.0 / PSD_RTOL)
    delta = dB + free * w
    xr = x + delta
    estimate = ca.mmax(ca.fabs(delta))
    # the primal scale of forward_error without its finite sides: smaller, so the feasibility test is stricter
    cx = At.T @ x
    p_scale = ca.fmax(ca.fmax(ca.mmax(ca.fabs(cx)) if m else ca.SX(0), ca.mmax(ca.fabs(x))), _FLOOR)
    ok = sure
    gr = H @ xr + q + row_push
    grad_scale = ca.fmax(ca.mmax(ca.fabs(H @ xr + q)), _FLOOR)
    if m:
        cr = At.T @ xr
        ok = ca.logic_and(ok, ca.mmax(ca.if_else(act == 1, 0, ca.fmax(cr - u, l - cr))) <= ACCEPT_RTOL * p_scale)
        # a row active at its upper side (y > 0) pushes with nu >= 0, at its lower side with nu <= 0
        wrong_rows = ca.if_else(ca.logic_or(act == 0, l == u), 0, ca.if_else(y > 0, -nu, nu))
        ok = ca.logic_and(ok, ca.mmax(wrong_rows) <= ACCEPT_RTOL * grad_scale)
    viol = ca.if_else(free == 1, ca.fmax(xr - ub, lb - xr), 0)
    ok = ca.logic_and(ok, ca.mmax(viol) <= ACCEPT_RTOL * p_scale)
    # a bound active at its upper side (z > 0) pushes with -gr_j >= 0, at its lower one with -gr_j <= 0
    wrong = ca.if_else(ca.logic_or(free == 1, lb == ub), 0, ca.if_else(z > 0, gr, -gr))
    ok = ca.logic_and(ok, ca.mmax(wrong) <= ACCEPT_RTOL * grad_scale)
    tol = atol + rtol * ca.mmax(ca.fabs(x))
    ok = ca.logic_and(ok, ca.logic_and(ca.sum1(ca.fabs(delta)) < np.inf, estimate <= 0.5 * tol))
    return estimate, ok


def _factor(kept: Any, keep: Any) -> tuple[Any, Any, Any]:
    r"""``(R, pivots_ok, kappa)`` for ``M = kept + s (I - diag(keep))``, ``s`` the largest kept diagonal entry.

    ``kept`` is a positive semidefinite matrix, zero outside the rows and columns ``keep`` marks.  ``M = R'R``
    (Cholesky; a pivot <= 0 gives NaN, which fails every test), every kept pivot above ``PSD_RTOL s``, and
    ``kappa`` bounds the condition number of the kept block: :math:`\|M\|_2 \le k s`, and
    :math:`\|M^{-1}\|_2 = \|R^{-1}\|_2^2 \le \|R^{-1}\|_1 \|R^{-1}\|_\infty`, each bounded through the
    comparison matrix :math:`C(R)` (:math:`|R_{jj}|` on the diagonal, :math:`-|R_{ij}|` off it):
    :math:`|R^{-1}| \le C(R)^{-1}` entrywise (Higham, *Accuracy and Stability of Numerical Algorithms*, 8.2),
    one triangular solve each; the identity block adds no more than the kept block's own scale.
    """
    k = int(kept.size1())
    s = ca.fmax(ca.mmax(ca.diag(kept) * keep), _FLOOR)
    R = ca.chol(kept + s * ca.diag(1 - keep))
    d = ca.diag(R)
    ok = ca.sum1(ca.if_else(ca.logic_or(keep == 0, d * d > PSD_RTOL * s), 0, 1)) == 0
    absR = ca.fabs(R)
    C = 2 * ca.diag(ca.diag(absR)) - absR
    e = ca.DM.ones(k)
    kappa = k * s * ca.mmax(ca.solve(C, e)) * ca.mmax(ca.solve(C.T, e))
    return R, ok, kappa

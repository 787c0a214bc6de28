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

__all__ = ["certificate_terms"]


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

r"""Solutions with optimality certificates computed by us, never taken from the solver.

For the standard form of :mod:`qpcontrol.qp.program` and a returned point
``(x, y, z)``:

* primal residual :math:`r_p = \max(\|(Cx-u)_+\|_\infty, \|(l-Cx)_+\|_\infty,
  \|(x-ub)_+\|_\infty, \|(lb-x)_+\|_\infty)`;
* dual residual :math:`r_d = \|Px + q + C^\top y + z\|_\infty`;
* duality gap :math:`r_g = |x^\top P x + q^\top x + u^\top y_+ - l^\top y_- + ub^\top z_+ - lb^\top z_-|`
  (finite sides only);
* dual sign violation: the largest multiplier pushing against an infinite side.

A solver's "optimal" is accepted only if each residual, divided by its scale
(``1 +`` the largest term it sums), is at most
:data:`~qpcontrol.tolerances.ACCEPT_RTOL`; otherwise the status becomes
``inaccurate``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from ..exceptions import InfeasibleProblem, InputError, SolveError, SolverFailed, UnboundedProblem
from ..tolerances import ACCEPT_RTOL
from .program import CompiledQP

__all__ = ["Status", "Solution", "residuals"]


class Status(str, Enum):
    """Outcome of a solve (compares equal to its string value)."""

    OPTIMAL = "optimal"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    UNBOUNDED = "unbounded"
    MAX_ITER = "max_iter"
    SOLVER_ERROR = "solver_error"

    def __str__(self) -> str:
        return self.value


def _pos(v: np.ndarray) -> np.ndarray:
    return np.maximum(v, 0.0)


def _side_sum(hi: np.ndarray, lo: np.ndarray, mult: np.ndarray) -> tuple[float, float, float]:
    """``u'y+ - l'y-`` over finite sides, its scale, and the sign violation on infinite sides."""
    yp, ym = _pos(mult), _pos(-mult)
    fu, fl = np.isfinite(hi), np.isfinite(lo)
    terms = np.concatenate([hi[fu] * yp[fu], -lo[fl] * ym[fl]])
    viol = max(float(np.max(yp[~fu], initial=0.0)), float(np.max(ym[~fl], initial=0.0)))
    return float(terms.sum()), float(np.max(np.abs(terms), initial=0.0)), viol


def residuals(prog: CompiledQP, x: np.ndarray, y: np.ndarray | None, z: np.ndarray | None) -> dict[str, float]:
    """Primal/dual residuals, duality gap and their scaled forms (see the module docstring)."""
    Cx = prog.C @ x
    rp = max(
        float(np.max(_pos(Cx - prog.u), initial=0.0)),
        float(np.max(_pos(prog.l - Cx), initial=0.0)),
        float(np.max(_pos(x - prog.ub), initial=0.0)),
        float(np.max(_pos(prog.lb - x), initial=0.0)),
    )
    p_scale = 1.0 + max(float(np.max(np.abs(Cx), initial=0.0)), float(np.max(np.abs(x), initial=0.0)))
    out = {"primal": rp, "primal_scaled": rp / p_scale}
    if y is None or z is None or not (np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
        out.update(dual=np.inf, dual_scaled=np.inf, gap=np.inf, gap_scaled=np.inf, dual_sign=np.inf)
        return out
    Px = prog.P @ x
    Cty = prog.C.T @ y
    rd = float(np.max(np.abs(Px + prog.q + Cty + z), initial=0.0))
    d_scale = 1.0 + max(
        float(np.max(np.abs(Px), initial=0.0)),
        float(np.max(np.abs(prog.q), initial=0.0)),
        float(np.max(np.abs(Cty), initial=0.0)),
        float(np.max(np.abs(z), initial=0.0)),
    )
    s_rows, sc_rows, v_rows = _side_sum(prog.u, prog.l, y)
    s_box, sc_box, v_box = _side_sum(prog.ub, prog.lb, z)
    xPx, qx = float(x @ Px), float(prog.q @ x)
    gap = abs(xPx + qx + s_rows + s_box)
    g_scale = 1.0 + max(abs(xPx), abs(qx), sc_rows, sc_box)
    out.update(
        dual=rd,
        dual_scaled=rd / d_scale,
        gap=gap,
        gap_scaled=gap / g_scale,
        dual_sign=max(v_rows, v_box),
    )
    return out


def accepted(res: dict[str, float], rtol: float = ACCEPT_RTOL) -> bool:
    """True if every scaled residual (and the dual sign violation, scaled) is at most ``rtol``."""
    return (
        res["primal_scaled"] <= rtol
        and res["dual_scaled"] <= rtol
        and res["gap_scaled"] <= rtol
        and res["dual_sign"] <= rtol * (1.0 + res.get("dual", 0.0) + 1.0)
    )


@dataclass
class Solution:
    """The outcome of :meth:`qpcontrol.QP.solve`.

    Attributes
    ----------
    status : Status
        ``optimal`` only if the solver said so *and* our residuals agree.
    x : ndarray or None
        The flat primal point returned (for inspection even when not optimal).
    y, z : ndarray or None
        Multipliers of the rows of ``C`` and of the bounds (program convention).
    objective : float
        Value of the user's objective at ``x``, constants included (NaN if no point).
    residuals : dict
        ``primal``, ``dual``, ``gap``, ``dual_sign`` and the ``*_scaled`` forms.
    solver, solver_version : str
    raw_status : Any
        The solver's own status, unchanged.
    iterations : int or None
    setup_time, solve_time : float
        Seconds spent converting/setting up and in the solver's solve call.
    message : str
        Why the status is what it is, when not optimal.
    """

    status: Status
    x: np.ndarray | None
    y: np.ndarray | None
    z: np.ndarray | None
    objective: float
    residuals: dict[str, float]
    solver: str
    solver_version: str
    raw_status: Any
    iterations: int | None
    setup_time: float
    solve_time: float
    program: CompiledQP = field(repr=False)
    message: str = ""
    allow_nonoptimal: bool = False
    extras: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def is_optimal(self) -> bool:
        """True if the status is ``optimal``."""
        return self.status == Status.OPTIMAL

    @property
    def wall_time(self) -> float:
        """Setup plus solve time in seconds."""
        return self.setup_time + self.solve_time

    def raise_for_status(self) -> Solution:
        """Return ``self`` if optimal; raise the matching :class:`SolveError` subclass otherwise.

        Raises
        ------
        InfeasibleProblem, UnboundedProblem, SolverFailed
        """
        if self.is_optimal:
            return self
        cls = {Status.INFEASIBLE: InfeasibleProblem, Status.UNBOUNDED: UnboundedProblem}.get(self.status, SolverFailed)
        raise cls(
            f"solver {self.solver!r} ended with status {self.status.value!r} (raw: {self.raw_status!r}); {self.message}",
            status=self.status.value,
            raw=self.raw_status,
            solution=self,
        )

    def _point(self, allow_nonoptimal: bool) -> np.ndarray:
        if not (self.is_optimal or allow_nonoptimal or self.allow_nonoptimal):
            self.raise_for_status()
        if self.x is None:
            raise SolveError(f"solver {self.solver!r} returned no point (status {self.status.value!r})",
                             status=self.status.value, raw=self.raw_status, solution=self)
        return self.x

    def value(self, expr: Any, *, allow_nonoptimal: bool = False) -> Any:
        """Value of a variable, an affine/nonlinear expression or an objective at the solution.

        Raises
        ------
        SolveError
            If the solution is not optimal and ``allow_nonoptimal`` is false.
        """
        from .builder import evaluate

        return evaluate(self.program, self._point(allow_nonoptimal), expr)

    def __getitem__(self, expr: Any) -> Any:
        return self.value(expr)

    def dual(self, constraint: Any, *, allow_nonoptimal: bool = False) -> np.ndarray:
        r"""Multiplier of a named constraint (or a constraint handle), in the expression's shape.

        For ``lo <= e(x) <= hi`` the multiplier :math:`\lambda` satisfies
        :math:`\nabla f + \sum \lambda_i \nabla e_i = 0`: positive where the
        upper side is active, negative where the lower side is active.

        Raises
        ------
        InputError
            If no constraint has that name.
        """
        self._point(allow_nonoptimal)
        name = constraint if isinstance(constraint, str) else getattr(constraint, "name", None)
        cmap = self.program.constraints.get(name) if name is not None else None
        if cmap is None:
            raise InputError(f"no constraint named {name!r}; named constraints: {sorted(self.program.constraints)}")
        if cmap.kind == "rows":
            vals = self.y[cmap.index] if self.y is not None else np.full(cmap.index.size, np.nan)
        elif cmap.kind == "nonlinear":
            lam = self.extras.get("lam_nonlinear")
            vals = lam[cmap.index] if lam is not None else np.full(cmap.index.size, np.nan)
        else:
            zz = self.z[cmap.index] if self.z is not None else np.full(cmap.index.size, np.nan)
            vals = np.where(zz > 0, zz * cmap.owns_upper, zz * cmap.owns_lower)
        return np.asarray(vals, dtype=np.float64).reshape(cmap.shape)

r"""The compiled problem: one standard form, stated once.

.. math::
    \min_x \ \tfrac12 x^\top P x + q^\top x + r
    \quad \text{s.t.} \quad l \le C x \le u, \qquad lb \le x \le ub,

with ``P`` symmetric (both triangles stored), ``l = u`` on equality rows and
``±inf`` for absent sides.  Rows whose expression selects single variables
with unit coefficients are moved into the bounds ``lb, ub``.  Adapters
derive the solver-specific forms from this one: :meth:`CompiledQP.osqp_form`
(``l <= A x <= u`` with bound rows appended) and
:meth:`CompiledQP.qpsolvers_form` (``G x <= h, A x = b, lb <= x <= ub``).

Multipliers: ``y`` for the rows and ``z`` for the bounds, with the KKT
stationarity :math:`P x + q + C^\top y + z = 0`; ``y_i > 0`` where the upper
side is active and ``y_i < 0`` where the lower side is active (OSQP's and
qpsolvers' ``z_box`` convention).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

__all__ = ["CompiledQP", "ConstraintMap"]


@dataclass(frozen=True)
class ConstraintMap:
    """Where one user constraint landed: rows of ``C`` or entries of the bounds.

    Attributes
    ----------
    kind : {"rows", "bounds", "nonlinear"}
    index : ndarray of int
        Row indices of ``C`` (``rows``), column indices of ``x`` (``bounds``),
        or positions in the NLP's nonlinear constraint vector, one per entry
        of the constraint's expression (row-major).
    owns_lower, owns_upper : ndarray of float or None
        For ``bounds``: 1 where this constraint's entry is the binding lower
        (upper) bound of its column, so that a bound multiplier is attributed
        to one constraint only.
    shape : tuple of int
        Shape of the constraint's expression.
    """

    kind: str
    index: np.ndarray
    shape: tuple[int, ...]
    owns_lower: np.ndarray | None = None
    owns_upper: np.ndarray | None = None


@dataclass(frozen=True)
class CompiledQP:
    """A problem in the standard form of the module docstring.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix, shape (n, n)
    q : ndarray, shape (n,)
    r : float
        Constant of the objective.
    C : scipy.sparse.csc_matrix, shape (m, n)
    l, u : ndarray, shape (m,)
    lb, ub : ndarray, shape (n,)
    positions : dict[str, ndarray]
        For each variable, the positions of its entries in ``x`` (variable's shape).
    constraints : dict[str, ConstraintMap]
        For each named constraint, where it landed.
    nonlinear : Any
        ``None`` for a QP; otherwise the NLP description used by CasADi's nlpsol.
    structure : dict or None
        Stage structure (``N``, ``nx``, ``nu``, ``ng``) for structure-exploiting solvers.
    """

    P: sp.csc_matrix
    q: np.ndarray
    r: float
    C: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    positions: dict[str, np.ndarray]
    constraints: dict[str, ConstraintMap]
    nonlinear: Any = None
    structure: dict[str, Any] | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def n(self) -> int:
        """Number of scalar decision variables."""
        return self.q.size

    @property
    def m(self) -> int:
        """Number of general constraint rows."""
        return self.l.size

    @property
    def is_nonlinear(self) -> bool:
        """True if this is an NLP (casadi functions in objective or constraints)."""
        return self.nonlinear is not None

    @property
    def has_inequalities(self) -> bool:
        """True if some row or bound is an inequality."""
        eq = self.l == self.u
        return bool((~eq).any() or np.isfinite(self.lb).any() or np.isfinite(self.ub).any())

    def objective(self, x: np.ndarray) -> float:
        """The objective ``1/2 x'Px + q'x + r`` (the user's expression, constants included)."""
        return float(0.5 * x @ (self.P @ x) + self.q @ x + self.r)

    # ------------------------------------------------------------ solver forms
    def bounded_columns(self) -> np.ndarray:
        """Columns with a finite lower or upper bound."""
        return np.flatnonzero(np.isfinite(self.lb) | np.isfinite(self.ub))

    def osqp_form(self) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
        """``(P, q, A, l, u)`` for ``l <= A x <= u``, bound rows appended after ``C``'s rows."""
        cols = self.bounded_columns()
        E = sp.csc_matrix((np.ones(cols.size), (np.arange(cols.size), cols)), shape=(cols.size, self.n))
        A = sp.vstack([self.C, E], format="csc")
        return self.P, self.q, A, np.concatenate([self.l, self.lb[cols]]), np.concatenate([self.u, self.ub[cols]])

    def row_split(self) -> dict[str, np.ndarray]:
        """Row indices of ``C`` that are equalities, finite upper sides and finite lower sides."""
        eq = self.l == self.u
        return {
            "eq": np.flatnonzero(eq),
            "upper": np.flatnonzero(~eq & np.isfinite(self.u)),
            "lower": np.flatnonzero(~eq & np.isfinite(self.l)),
        }

    def qpsolvers_form(self) -> dict[str, Any]:
        """Matrices for qpsolvers: ``G x <= h`` (upper rows, then negated lower rows), ``A x = b``, ``lb, ub``."""
        s = self.row_split()
        C = self.C.tocsr()
        G = sp.vstack([C[s["upper"]], -C[s["lower"]]], format="csc")
        h = np.concatenate([self.u[s["upper"]], -self.l[s["lower"]]])
        out: dict[str, Any] = {"P": self.P, "q": self.q}
        if G.shape[0]:
            out.update(G=G, h=h)
        if s["eq"].size:
            out.update(A=sp.csc_matrix(C[s["eq"]]), b=self.l[s["eq"]])
        if np.isfinite(self.lb).any() or np.isfinite(self.ub).any():
            out.update(lb=self.lb, ub=self.ub)
        return out

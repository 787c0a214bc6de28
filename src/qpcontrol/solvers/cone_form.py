r"""The program as a cone program :math:`A x + s = b,\ s \in \{0\}^{m_0} \times \mathbb{R}_+^{m_+}` (Clarabel, SCS).

Both solvers take :math:`\min \tfrac12 x^\top P x + q^\top x` subject to :math:`A x + s = b` with
``s`` in a product of cones, and return multipliers :math:`z` with :math:`P x + q + A^\top z = 0`,
:math:`z` in the dual cone.  The program's rows become, in this order:

* the equality rows :math:`C_e x = l_e` (zero cone),
* the finite upper sides :math:`C_u x \le u`, the finite lower sides :math:`-C_l x \le -l`,
  and the finite bounds :math:`x \le u_b`, :math:`-x \le -l_b` (non-negative cone),

so the multipliers map back to the program convention (:math:`Px + q + C^\top y + z = 0`, positive at
an active upper side) as :math:`y_e = z_e`, :math:`y = z_u - z_l` on the inequality rows and
:math:`z = z_{ub} - z_{lb}` on the variables.

Called directly rather than through qpsolvers, because qpsolvers sends a program without
constraints to its ``solve_unconstrained`` (an LSQR solve with a null-space test that rejects
well-conditioned positive definite IK problems as "unbounded below", FIELD-NOTES) and drops the
caller's settings there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..program import QuadraticProgram

__all__ = ["ConeForm", "cone_form"]


@dataclass(frozen=True)
class ConeForm:
    """``A`` (csc), ``b``, the cone sizes ``(m_zero, m_nonneg)`` and the index sets to map multipliers back."""

    A: sp.csc_matrix
    b: np.ndarray
    m_zero: int
    m_nonneg: int
    eq: np.ndarray
    upper: np.ndarray
    lower: np.ndarray
    ub: np.ndarray
    lb: np.ndarray

    def multipliers(self, prog: QuadraticProgram, zc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y, z)`` in the program convention from the cone multipliers ``zc`` (length ``m_zero + m_nonneg``)."""
        parts = np.split(np.asarray(zc, dtype=np.float64),
                         np.cumsum([self.eq.size, self.upper.size, self.lower.size, self.ub.size]))
        y = np.zeros(prog.m)
        y[self.eq] = parts[0]
        y[self.upper] += parts[1]
        y[self.lower] -= parts[2]
        z = np.zeros(prog.n)
        z[self.ub] += parts[3]
        z[self.lb] -= parts[4]
        return y, z


def cone_form(prog: QuadraticProgram) -> ConeForm:
    """The rows of :mod:`this module's docstring <qpcontrol.solvers.cone_form>` for ``prog``."""
    split = prog.row_split()
    C = sp.csr_matrix(prog.C)
    ub, lb = np.flatnonzero(np.isfinite(prog.ub)), np.flatnonzero(np.isfinite(prog.lb))
    eye = sp.identity(prog.n, format="csr")
    A = sp.vstack([C[split["eq"]], C[split["upper"]], -C[split["lower"]], eye[ub], -eye[lb]], format="csc")
    b = np.concatenate([prog.l[split["eq"]], prog.u[split["upper"]], -prog.l[split["lower"]], prog.ub[ub],
                        -prog.lb[lb]])
    return ConeForm(sp.csc_matrix(A), b, int(split["eq"].size), int(A.shape[0] - split["eq"].size),
                    split["eq"], split["upper"], split["lower"], ub, lb)

r"""The LQ problem of :mod:`qpcontrol.laws.lqg.problem` as one QP through the DSL (seed section 2.1, eqs. 15-18).

.. math::
    \min_{x_{0:T}, u_{0:T-1}} \sum_{t=0}^{T} \left(x_t^\top R_t x_t - 2 r_t^\top x_t\right)
    + \sum_{t=0}^{T-1} u_t^\top H_t u_t
    \quad\text{s.t.}\quad A_t x_t + B_t u_t - x_{t+1} = -a_t,\qquad x_0 = \hat x_0.

Its optimum is the noise-free optimal trajectory of the Riccati policy and
its objective is :math:`J_0(\hat x_0)` for ``Q = 0``.  With
``layout="stagewise"`` variables are ordered ``x0 u0 x1 u1 ... xT`` and the
rows ``[gap_0, x_0 = x̂_0, gap_1, ..., gap_{T-1}]`` with the structure
(``N, nx, nu, ng``) that HPIPM needs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from ..._validation import as_vector
from ...exceptions import InputError
from ...qp import QP, batch_matmul, sqnorm, stagewise_layout
from .problem import LQProblem

__all__ = ["build_lq_qp"]


def build_lq_qp(problem: LQProblem, x0: ArrayLike, layout: str = "stagewise") -> QP:
    """Build the whole-horizon QP; variables ``x`` (T+1, n) and ``u`` (T, m), parameter ``x0``.

    Parameters
    ----------
    problem : LQProblem
    x0 : array_like (n,)
        Initial state; a parameter of the QP (``qp.update(x0=...)`` re-solves in place).
    layout : {"stagewise", "blocked"}
        ``stagewise``: ``x0 u0 x1 ...`` with HPIPM's stage structure; ``blocked``: all states, then all controls.

    Returns
    -------
    QP
        Constraints are named ``dynamics[0]``, ``x0`` and ``dynamics[1:]``.

    Raises
    ------
    InputError
        On an unknown layout.
    """
    if layout not in ("stagewise", "blocked"):
        raise InputError(f"`layout` must be 'stagewise' or 'blocked'; got {layout!r}")
    if not isinstance(problem, LQProblem):
        raise InputError(f"build_lq_qp() takes an LQProblem; got {type(problem).__name__}")
    T, n, m = problem.T, problem.n, problem.m
    x0v = as_vector(x0, "x0", n)
    qp = QP()
    x = qp.variable("x", (T + 1, n))
    u = qp.variable("u", (T, m))
    p0 = qp.parameter("x0", n, x0v)
    r = np.asarray(problem.r)
    qp.minimize(sqnorm(x, problem.R, name="state cost") - 2 * (r.ravel() @ x.flatten())
                + sqnorm(u, problem.H, name="control cost"))
    gap = batch_matmul(problem.A, x[:-1]) + batch_matmul(problem.B, u) - x[1:]
    # row order [gap_0, x_0, gap_1, ...]: the stage order HPIPM's interface requires
    qp.subject_to(gap[0] == -problem.a[0], name="dynamics[0]")
    qp.subject_to(x[0] == p0, name="x0")
    if T > 1:
        qp.subject_to(gap[1:] == -problem.a[1:], name="dynamics[1:]")
    if layout == "stagewise":
        qp.set_layout(stagewise_layout(x, u))
        qp.structure = {"N": T, "nx": [n] * (T + 1), "nu": [m] * T + [0], "ng": [n] + [0] * T}
    return qp

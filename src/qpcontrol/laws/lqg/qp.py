r"""The LQ problem of :mod:`qpcontrol.laws.lqg.problem` as one QP through the DSL (seed section 2.1, eqs. 15-18).

.. math::
    \min_{x_{0:T}, u_{0:T-1}} \sum_{t=0}^{T} \left(x_t^\top R_t x_t - 2 r_t^\top x_t\right)
    + \sum_{t=0}^{T-1} u_t^\top H_t u_t
    \quad\text{s.t.}\quad A_t x_t + B_t u_t - x_{t+1} = -a_t,\qquad x_0 = \hat x_0,

plus, with ``limits=``, the input and state boxes, stage polytopes, terminal set and soft state
limits of :class:`~qpcontrol.laws.lqg.limits.LQLimits`.

Without limits its optimum is the noise-free optimal trajectory of the Riccati policy and its
objective is :math:`J_0(\hat x_0)` for ``Q = 0``; with active limits Riccati no longer applies and
the QP is the only form.  With ``layout="stagewise"`` variables are ordered ``x0 u0 x1 u1 ... xT``
and the rows by stage (``[gap_0, x_0 = x̂_0, poly_0, gap_1, poly_1, ..., terminal]``), with the
structure (``N, nx, nu, ng``) that HPIPM needs; boxes on single variables become variable bounds,
so structure-exploiting solvers see them as bounds, not rows.  Soft limits add a slack vector
after the stages and no HPIPM structure (CasADi's interface has no slot for it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..._validation import as_vector
from ...exceptions import InputError
from ...qp import QP, Parameter, Variable, batch_matmul, sqnorm, stagewise_layout
from .limits import LQLimits, StageLimits
from .problem import LQProblem

__all__ = ["build_lq_qp", "lq_qp", "PARAMETRIC"]

#: data that :func:`lq_qp` can declare as parameters (the MPC loop updates them in place).
PARAMETRIC = frozenset({"A", "B", "a", "R", "r", "H", "u_min", "u_max", "x_min", "x_max", "E", "F", "f"})


def build_lq_qp(problem: LQProblem, x0: ArrayLike, layout: str = "stagewise", *,
                limits: LQLimits | None = None) -> QP:
    """Build the whole-horizon QP; variables ``x`` (T+1, n) and ``u`` (T, m), parameter ``x0``.

    Parameters
    ----------
    problem : LQProblem
    x0 : array_like (n,)
        Initial state; a parameter of the QP (``qp.update(x0=...)`` re-solves in place).
    layout : {"stagewise", "blocked"}
        ``stagewise``: ``x0 u0 x1 ...`` with HPIPM's stage structure; ``blocked``: all states, then all controls.
    limits : LQLimits, optional
        Input/state boxes, polytopes, terminal set, soft state limits.

    Returns
    -------
    QP
        Constraints are named ``dynamics[0]``, ``x0`` and ``dynamics[1:]`` (with polytopes in the
        stagewise layout: ``dynamics[t]`` and ``polytope[t]`` per stage, else ``polytope``), the boxes
        ``u_min``, ``u_max``, ``x_min``, ``x_max`` (variable bounds), ``terminal_min``/``terminal_max``
        (bounds) or ``terminal`` (rows, a parameter); soft state limits add the variable ``slack``
        (one entry per bounded state entry, in row-major order) and rows ``x_min``/``x_max``.

    Raises
    ------
    InputError
        On an unknown layout, a ``problem`` that is not an :class:`LQProblem` or ``limits`` that are
        not :class:`LQLimits`, or limits that contradict each other.
    DimensionError
        If ``x0`` or a field of ``limits`` has the wrong shape (the message names it).
    """
    if not isinstance(problem, LQProblem):
        raise InputError(f"build_lq_qp() takes an LQProblem; got {type(problem).__name__}")
    if limits is not None and not isinstance(limits, LQLimits):
        raise InputError(f"`limits` must be an LQLimits; got {type(limits).__name__}")
    x0v = as_vector(x0, "x0", problem.n)
    stage = limits.resolve(problem.T, problem.n, problem.m) if limits is not None else None
    return lq_qp(problem, x0v, layout, stage)


def _finite_pattern(lo: np.ndarray) -> np.ndarray:
    return np.flatnonzero(np.isfinite(lo.ravel()))


def _boxes(qp: QP, x: Variable, u: Variable, lim: StageLimits, parametric: frozenset[str]) -> None:
    """Hard input and state boxes as variable bounds; parametric ones over their finite entries only."""
    T = lim.T
    boxes: list[tuple[str, Any, np.ndarray, bool]] = [("u_min", u, lim.u_lo, True), ("u_max", u, lim.u_hi, False)]
    if not lim.soft:
        boxes += [("x_min", x, lim.x_lo, True), ("x_max", x, lim.x_hi, False)]
    for name, var, side, lower in boxes:
        J = _finite_pattern(side)
        if J.size == 0:
            continue
        if name in parametric:
            p = qp.parameter(name, J.size, side.ravel()[J])
            e = var.flatten()[J]
            qp.subject_to(e >= p if lower else e <= p, name=name)
        else:
            qp.subject_to(var >= side if lower else var <= side, name=name)
    for name, side, lower in (("terminal_min", lim.term_lo, True), ("terminal_max", lim.term_hi, False)):
        if np.isfinite(side).any():
            qp.subject_to(x[T] >= side if lower else x[T] <= side, name=name)


def _soft_state_box(qp: QP, x: Variable, lim: StageLimits, parametric: frozenset[str]) -> Variable:
    """Slacked state box rows and the slack penalty; the slack variable (one per bounded entry)."""
    J = np.flatnonzero((np.isfinite(lim.x_lo) | np.isfinite(lim.x_hi)).ravel())
    s = qp.variable("slack", J.size, lb=0.0)
    xf = x.flatten()[J]
    for name, side, sign in (("x_min", lim.x_lo, 1.0), ("x_max", lim.x_hi, -1.0)):
        vals = side.ravel()[J]
        idx = np.flatnonzero(np.isfinite(vals))
        if idx.size == 0:
            continue
        bound = qp.parameter(name, idx.size, vals[idx]) if name in parametric else vals[idx]
        e = xf[idx] + sign * s[idx]
        qp.subject_to(e >= bound if sign > 0 else e <= bound, name=name)
    return s


def lq_qp(problem: LQProblem, x0: np.ndarray, layout: str, lim: StageLimits | None,
          parametric: frozenset[str] = frozenset(), diagonal: frozenset[str] = frozenset()) -> QP:
    """The QP of :func:`build_lq_qp` from validated data; the names in ``parametric`` become parameters.

    ``parametric`` is a subset of :data:`PARAMETRIC`.  Parametric bounds cover only the entries that
    are finite in ``lim`` (the pattern a later update must keep): ``u_min`` is then a parameter of
    shape ``(J,)`` for the ``J`` finite entries of ``lim.u_lo`` in row-major order, and so on;
    ``r`` is flat, shape ``((T+1) n,)``.  The terminal point, when given, is always a parameter.
    A parametric weight named in ``diagonal`` (``R``, ``H``; the caller vouches that every value it
    will get is diagonal) is the parameter of its diagonals, shape ``(T+1, n)`` or ``(T, m)``: the
    QP's ``P`` then keeps the diagonal pattern instead of full per-stage blocks.

    Raises
    ------
    InputError
        On an unknown layout or parametric name, or a ``diagonal`` weight that is not diagonal.
    """
    if layout not in ("stagewise", "blocked"):
        raise InputError(f"`layout` must be 'stagewise' or 'blocked'; got {layout!r}")
    unknown = sorted(set(parametric) - PARAMETRIC)
    if unknown:
        raise InputError(f"unknown parametric data {unknown}; expected a subset of {sorted(PARAMETRIC)}")
    T, n, m = problem.T, problem.n, problem.m
    qp = QP()
    x = qp.variable("x", (T + 1, n))
    u = qp.variable("u", (T, m))
    p0 = qp.parameter("x0", n, x0)

    def data(name: str, value: np.ndarray) -> Any:
        return qp.parameter(name, value.shape, value) if name in parametric else value

    def weight(name: str, value: np.ndarray) -> Any:
        if name not in parametric or name not in diagonal:
            return data(name, value)
        d = np.diagonal(value, axis1=1, axis2=2)
        if np.any(value != d[:, :, None] * np.eye(value.shape[1])):
            raise InputError(f"`{name}` was declared diagonal but has off-diagonal entries")
        return qp.parameter(name, d.shape, d)

    A, B, a = data("A", problem.A), data("B", problem.B), data("a", problem.a)
    r = data("r", np.asarray(problem.r).ravel())
    objective = (sqnorm(x, weight("R", problem.R), name="state cost") - 2 * (r @ x.flatten())
                 + sqnorm(u, weight("H", problem.H), name="control cost"))
    whole: list[Any] = []

    def gap(t0: int, t1: int) -> Any:
        """``A_t x_t + B_t u_t - x_{t+1}`` for ``t0 <= t < t1``, shape ``(t1 - t0, n)``."""
        if isinstance(A, Parameter) or isinstance(B, Parameter):  # a parameter enters whole: rows of the product
            if not whole:
                whole.append(batch_matmul(A, x[:-1]) + batch_matmul(B, u) - x[1:])
            return whole[0][t0:t1]
        # x's two blocks first: the u block is then a disjoint shift (qp.affine_ops.align)
        return (batch_matmul(A[t0:t1], x[t0:t1]) - x[t0 + 1:t1 + 1]) + batch_matmul(B[t0:t1], u[t0:t1])

    k = 0 if lim is None else lim.k
    poly = None
    if k:
        assert lim is not None
        f = data("f", lim.f)
        terms = []
        if "E" in parametric or np.any(lim.E):
            terms.append(batch_matmul(data("E", lim.E), x[:-1]))
        if "F" in parametric or np.any(lim.F) or not terms:
            terms.append(batch_matmul(data("F", lim.F), u))
        poly = terms[0] if len(terms) == 1 else terms[0] + terms[1]
    if poly is not None and layout == "stagewise":
        # HPIPM's row order: per stage the dynamics gap, then that stage's own rows
        gaps = gap(0, T)
        for t in range(T):
            qp.subject_to(gaps[t] == -a[t], name=f"dynamics[{t}]")
            if t == 0:
                qp.subject_to(x[0] == p0, name="x0")
            qp.subject_to(poly[t] <= f[t], name=f"polytope[{t}]")
    else:
        # the two row blocks built apart (no selection of rows out of the whole trajectory's gap)
        qp.subject_to(gap(0, 1)[0] == -a[0], name="dynamics[0]")
        qp.subject_to(x[0] == p0, name="x0")
        if T > 1:
            qp.subject_to(gap(1, T) == -a[1:], name="dynamics[1:]")
        if poly is not None:
            qp.subject_to(poly <= f, name="polytope")
    slack = None
    if lim is not None:
        _boxes(qp, x, u, lim, parametric)
        if lim.soft:
            slack = _soft_state_box(qp, x, lim, parametric)
            if lim.soft_l1 > 0:
                objective = objective + lim.soft_l1 * slack.sum()
            if lim.soft_l2 > 0:
                objective = objective + sqnorm(slack, lim.soft_l2, name="slack penalty")
        if lim.terminal is not None:
            qp.subject_to(x[T] == qp.parameter("terminal", n, lim.terminal), name="terminal")
    qp.minimize(objective)
    if layout == "stagewise":
        qp.set_layout(stagewise_layout(x, u) + ([slack] if slack is not None else []))
        if slack is None:
            n_term = 0 if lim is None or lim.terminal is None else n
            qp.structure = {"N": T, "nx": [n] * (T + 1), "nu": [m] * T + [0],
                            "ng": [n + k] + [k] * (T - 1) + [n_term]}
    return qp

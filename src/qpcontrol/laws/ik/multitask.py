r"""Multiple regularised task variables (seed section 3.5, eqs. 88-92).

Tasks :math:`i = 1..m` with Jacobians :math:`J_i` (d_i x n), velocities :math:`\dot y_i` and
covariances :math:`C_i`:

.. math::
    \dot q^* = \arg\min_{\dot q}\ \|\dot q\|_W + \sum_i \|\dot y_i - J_i\dot q\|_{C_i^{-1}} - 2h^\top W\dot q
    \qquad (88)

    \dot q^* = \Big[\sum_i J_i^\top C_i^{-1} J_i + W\Big]^{-1}\Big[\sum_i J_i^\top C_i^{-1}\dot y_i + Wh\Big]
    \qquad (89)

The notes print :math:`J` where :math:`J_i` is meant inside the sums of (88), (89) and (92)
(errata E17, E18).  Stacking (90) — :math:`y = (y_1; \dots; y_m)`, :math:`J = (J_1; \dots; J_m)`,
:math:`C = \operatorname{blockdiag}(C_1, \dots, C_m)` — turns (88) into the single loss (69),
:math:`J^\top C^{-1} J = \sum_i J_i^\top C_i^{-1} J_i` and :math:`J^\top C^{-1}\dot y = \sum_i J_i^\top C_i^{-1}\dot y_i`.

Discrete time (91)-(92), each :math:`\phi_i` linearised at :math:`q_{t-1}`:
:math:`q_t = q_{t-1} + [\sum_i J_i^\top C_i^{-1} J_i + W]^{-1}[\sum_i J_i^\top C_i^{-1}(y_{i,t} - \phi_i(q_{t-1})) + Wh]`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import DimensionError, InputError
from ...qp import QP, sqnorm
from .._fast_path import multitask_fast
from .._loss_kernels import check_h, check_matrix, check_vector, check_weight, precision, soft_minimizer, spd_solve
from ._common import add_velocity_limits, check_limits, evaluate_map
from .limits import JointLimits

__all__ = ["StackedTasks", "stack_tasks", "multitask_ik", "multitask_ik_step", "build_multitask_ik_qp"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class StackedTasks:
    r"""The stacked task of eq. (90).

    Attributes
    ----------
    J : ndarray, shape (sum d_i, n)
        :math:`(J_1; \dots; J_m)`.
    y : ndarray, shape (sum d_i,)
        :math:`(\dot y_1; \dots; \dot y_m)`.
    C : ndarray, shape (sum d_i, sum d_i)
        :math:`\operatorname{blockdiag}(C_1, \dots, C_m)`.
    slices : tuple of slice
        Rows of task ``i`` in the stack.
    """

    J: F64
    y: F64
    C: F64
    slices: tuple[slice, ...]


def _sequence(value: Any, name: str, item_ndim: int) -> list[Any]:
    """One entry per task: a list/tuple, or an array with one more dimension than an entry."""
    if isinstance(value, np.ndarray) and value.dtype != object:
        if value.ndim != item_ndim + 1:
            raise InputError(f"`{name}` must be a sequence of {item_ndim}-D arrays (one per task); "
                             f"got an array of shape {value.shape}")
        return list(value)
    if not isinstance(value, (list, tuple)):
        raise InputError(f"`{name}` must be a sequence (one entry per task); got {type(value).__name__}")
    return list(value)


def _tasks(Js: Any, ydots: Any, Cs: Any, yname: str = "ydots") -> tuple[list[F64], list[F64], list[F64]]:
    Jl, yl, Cl = _sequence(Js, "Js", 2), _sequence(ydots, yname, 1), _sequence(Cs, "Cs", 2)
    if not Jl:
        raise InputError("`Js` must hold at least one task")
    if not len(Jl) == len(yl) == len(Cl):
        raise DimensionError(f"`Js`, `{yname}` and `Cs` must have one entry per task; got {len(Jl)}, {len(yl)} and {len(Cl)}")
    J0 = check_matrix(Jl[0], "Js[0]", (None, None))
    n = J0.shape[1]
    Jm, ym, Cm = [], [], []
    for i, (J, y, C) in enumerate(zip(Jl, yl, Cl)):
        Ji = J0 if i == 0 else check_matrix(J, f"Js[{i}]", (None, n), f"`Js[0]` has {n} columns")
        ctx = f"`Js[{i}]` has shape {Ji.shape}"
        Jm.append(Ji)
        ym.append(check_vector(y, f"{yname}[{i}]", Ji.shape[0], ctx))
        Cm.append(check_weight(C, f"Cs[{i}]", Ji.shape[0], ctx))
    return Jm, ym, Cm


def _stack(Jm: list[F64], ym: list[F64], Cm: list[F64]) -> StackedTasks:
    ends = np.cumsum([J.shape[0] for J in Jm])
    slices = tuple(slice(int(e - J.shape[0]), int(e)) for e, J in zip(ends, Jm))
    return StackedTasks(np.vstack(Jm), np.concatenate(ym), sla.block_diag(*Cm), slices)


def stack_tasks(Js: Sequence[ArrayLike], ydots: Sequence[ArrayLike], Cs: Sequence[ArrayLike]) -> StackedTasks:
    r"""Eq. (90): the stacked :math:`J`, :math:`\dot y` and block-diagonal :math:`C` of ``m`` tasks.

    Raises
    ------
    DimensionError
        If the sequences differ in length or a task's shapes do not agree (the message names the task).
    NonConvexError
        If a ``Cs[i]`` is not symmetric positive definite.
    InputError
        On an empty task list or NaN/Inf data.
    """
    return _stack(*_tasks(Js, ydots, Cs))


@np.errstate(over="ignore", invalid="ignore")  # an overflow reaches spd_solve, which names it
def _sum_form(Jm: list[F64], ym: list[F64], Cm: list[F64], W: F64, h: F64) -> F64:
    A, b = W.copy(), W @ h
    for J, y, C in zip(Jm, ym, Cm):
        CiJ = spd_solve(C, J, "C_i")  # C_i^-1 J_i
        A += J.T @ CiJ
        b += CiJ.T @ y
    return spd_solve(A, b, "sum J_i^T C_i^-1 J_i + W")


def multitask_ik(Js: Sequence[ArrayLike], ydots: Sequence[ArrayLike], Cs: Sequence[ArrayLike], W: ArrayLike,
                 h: ArrayLike | None = None, *, form: str = "auto") -> F64:
    r"""Eq. (89): the minimiser of the multi-task loss (88), with :math:`J_i` in the sums (errata E17).

    ``form="auto"`` (the default) or ``"stacked"``: the stacked task (90) through the loss (69),
    computed as :func:`~qpcontrol.quadratic_loss_minimizer` does: one least-squares problem of the
    whitened stack by a Householder QR (its minimum-norm dual when :math:`\sum d_i < n`), backward
    stable.  ``form="sum"``: (89) as printed (corrected), one ``(n, n)`` Cholesky solve of the normal
    equations, for teaching and tests: it squares the condition number of the stack.
    Implements eqs. (88)-(90) of the seed notes.

    Parameters
    ----------
    Js : sequence of array_like, shapes (d_i, n)
    ydots : sequence of array_like, shapes (d_i,)
    Cs : sequence of array_like, shapes (d_i, d_i)
        Symmetric positive definite task covariances.
    W : array_like, shape (n, n)
    h : array_like, shape (n,), optional
    form : {"auto", "sum", "stacked"}

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`stack_tasks`; for ``W``/``h`` that do not fit ``n``, or an unknown ``form``.

    Notes
    -----
    A control loop's call (float64 arrays, the same ``Cs`` and ``W`` as before) takes the fast
    path of :mod:`qpcontrol.laws._fast_path`: the weights' validation and factors are memoised
    by content, and the step is one LAPACK QR of the whitened stack.  Any
    other call, and any call the fast path cannot finish, runs the full validation below, so
    every bad input raises the same error either way.
    """
    if form == "auto":
        fast = multitask_fast(Js, ydots, Cs, W, h)
        if fast is not None:
            return fast
    Jm, ym, Cm = _tasks(Js, ydots, Cs)
    n = Jm[0].shape[1]
    Wm = check_weight(W, "W", n, f"the tasks have {n} columns")
    hm = check_h(h, "h", n, f"the tasks have {n} columns")
    if form not in ("auto", "sum", "stacked"):
        raise InputError(f"`form` must be 'auto', 'sum' or 'stacked'; got {form!r}")
    if form == "sum":
        return _sum_form(Jm, ym, Cm, Wm, hm)
    st = _stack(Jm, ym, Cm)
    return soft_minimizer(st.J, st.y, Wm, st.C, hm)


def multitask_ik_step(phis: Sequence[Any], Js: Sequence[Any], q_prev: ArrayLike, ys: Sequence[ArrayLike],
                      Cs: Sequence[ArrayLike], W: ArrayLike, h: ArrayLike | None = None) -> F64:
    r"""Eq. (92), corrected: :math:`q_t = q_{t-1} + [\sum_i J_i^\top C_i^{-1} J_i + W]^{-1}[\sum_i J_i^\top C_i^{-1}(y_{i,t} - \phi_i(q_{t-1})) + Wh]`.

    ``phis[i]``, ``Js[i]`` are the maps and Jacobians of task ``i`` (casadi Functions or
    callables), evaluated at :math:`q_{t-1}`.  Implements eqs. (91)-(92) of the seed
    notes; see docs/errata.md E18.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`multitask_ik`, and if a map fails or returns a wrong shape.
    """
    qv = as_vector(q_prev, "q_prev")
    pl, Jl = _sequence(phis, "phis", 0), _sequence(Js, "Js", 0)
    yl = [as_vector(y, f"ys[{i}]") for i, y in enumerate(_sequence(ys, "ys", 1))]
    if not len(pl) == len(Jl) == len(yl):
        raise DimensionError(f"`phis`, `Js` and `ys` must have one entry per task; got {len(pl)}, {len(Jl)} and {len(yl)}")
    Jv = [evaluate_map(J, qv, f"Js[{i}]", (yl[i].size, qv.size)) for i, J in enumerate(Jl)]
    ev = [yl[i] - evaluate_map(p, qv, f"phis[{i}]", (yl[i].size,)) for i, p in enumerate(pl)]
    return qv + multitask_ik(Jv, ev, Cs, W, h)


def build_multitask_ik_qp(Js: Sequence[ArrayLike], ydots: Sequence[ArrayLike], Cs: Sequence[ArrayLike],
                          W: ArrayLike, h: ArrayLike | None = None, *, limits: JointLimits | None = None,
                          q: ArrayLike | None = None) -> QP:
    r"""Problem (88) as a QP: variable ``dq``; parameters ``J0 .. J{m-1}``, ``ydot0 .. ydot{m-1}``, ``h`` (and ``q``).

    One soft term ``sqnorm(ydot_i - J_i dq, C_i^-1)`` per task (named ``task i``), plus
    :math:`\|\dot q\|_W - 2h^\top W\dot q`; ``limits`` as in :func:`~qpcontrol.build_motion_rate_qp`.
    Implements eq. (88) of the seed notes.

    Raises
    ------
    DimensionError, NonConvexError, InputError
        As :func:`multitask_ik`, and for ``limits`` that do not fit or lack ``q``.
    """
    Jm, ym, Cm = _tasks(Js, ydots, Cs)
    n = Jm[0].shape[1]
    Wm = check_weight(W, "W", n, f"the tasks have {n} columns")
    hm = check_h(h, "h", n, f"the tasks have {n} columns")
    lim = check_limits(limits, n, q)
    qp = QP()
    dq = qp.variable("dq", n)
    hp = qp.parameter("h", n, hm)
    objective = sqnorm(dq, Wm, name="||dq||_W") - 2 * ((hp @ Wm) @ dq)
    for i, (J, y, C) in enumerate(zip(Jm, ym, Cm)):
        Jp, yp = qp.parameter(f"J{i}", J.shape, J), qp.parameter(f"ydot{i}", y.size, y)
        objective = objective + sqnorm(yp - Jp @ dq, precision(C, f"Cs[{i}]"), name=f"task {i}")
    qp.minimize(objective)
    if lim is not None:
        qpar = qp.parameter("q", n, as_vector(q, "q", n)) if lim.needs_q else None
        add_velocity_limits(qp, dq, lim, qpar)
    return qp

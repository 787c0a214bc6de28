r"""Helpers shared by the IK laws of seed sections 3.3-3.5 (eqs. 78-92).

* :func:`evaluate_map`: the value of a kinematic map :math:`\phi(q)` or Jacobian
  :math:`J(q)` given as a ``casadi.Function`` or a Python callable, as a checked numpy array;
* :func:`linearized_error`: the right-hand side :math:`y_t - \phi(a) - J(a)(q_{t-1} - a)` of the
  linearised step (81)/(86) when :math:`\phi` is linearised at ``a`` (the notes take :math:`a = q_{t-1}`);
* :func:`add_velocity_limits` / :func:`add_step_limits`: a :class:`~qpcontrol.laws.ik.limits.JointLimits`
  as constraints of a QP whose variable is the velocity ``dq`` or the next posture ``q``, with the
  configuration as a parameter, so that ``qp.update(q=...)`` moves the position limits without a rebuild.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._validation import as_vector, check_finite
from .._loss_kernels import check_h, check_vector, check_weight
from ...exceptions import DimensionError, InputError
from ...qp import QP, Parameter, Variable, between
from .limits import JointLimits

__all__ = ["evaluate_map", "linearized_error", "step_args", "check_limits", "add_velocity_limits", "add_step_limits"]

F64 = NDArray[np.float64]


def evaluate_map(f: Any, q: F64, name: str, shape: tuple[int, ...] | None = None) -> F64:
    """``f(q)`` as a finite float array (casadi ``DM`` outputs converted; ``(k, 1)`` flattened for vectors).

    Raises
    ------
    InputError
        If ``f`` is not callable, fails, or returns NaN/Inf.
    DimensionError
        If the value does not have ``shape``.
    """
    if not callable(f):
        raise InputError(f"`{name}` must be a casadi.Function or a callable of q; got {type(f).__name__}")
    try:
        out = f(q)
    except Exception as exc:  # casadi raises RuntimeError on a size mismatch, callables anything
        raise InputError(f"`{name}` failed at q of shape {q.shape}: {exc}") from exc
    if isinstance(out, (list, tuple)) and len(out) == 1:
        out = out[0]
    try:
        arr = np.array(out, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"`{name}(q)` must be numeric; got {type(out).__name__}") from exc
    if shape is not None and len(shape) == 1 and arr.ndim == 2 and 1 in arr.shape:
        arr = arr.reshape(-1)
    if shape is not None and arr.shape != tuple(shape):
        raise DimensionError(f"`{name}(q)` must have shape {tuple(shape)}; got shape {arr.shape}")
    check_finite(arr, f"{name}(q)")
    return arr


def linearized_error(phi: Any, J: Any, q_prev: F64, y: F64, at: F64 | None) -> tuple[F64, F64]:
    r"""``(J(a), y - phi(a) - J(a) (q_prev - a))`` with ``a = at`` (default ``q_prev``).

    Raises
    ------
    DimensionError, InputError
        If ``phi(a)`` is not ``(d,)`` or ``J(a)`` not ``(d, n)``, or on non-finite values.
    """
    n, d = q_prev.size, y.size
    a = q_prev if at is None else at
    e = y - evaluate_map(phi, a, "phi", (d,))
    Jm = evaluate_map(J, a, "J", (d, n))
    if at is not None:
        e = e - Jm @ (q_prev - a)
    return Jm, e


def step_args(q_prev: Any, y: Any, W: Any, h: Any, at: Any, yname: str = "y_t"
              ) -> tuple[F64, F64, F64, F64, F64 | None]:
    """Validated ``(q_prev, y, W, h, at)`` of a discrete-time step: ``n`` from ``q_prev``, ``d`` from ``y``."""
    qv = as_vector(q_prev, "q_prev")
    n = qv.size
    ctx = f"`q_prev` has {n} joints"
    yv = as_vector(y, yname)
    Wm = check_weight(W, "W", n, ctx)
    hv = check_h(h, "h", n, ctx)
    av = None if at is None else check_vector(at, "at", n, ctx)
    return qv, yv, Wm, hv, av


def check_limits(limits: Any, n: int, q: Any) -> JointLimits | None:
    """Validate ``limits`` (a :class:`JointLimits` or ``None``) for ``n`` joints at configuration ``q``.

    Raises
    ------
    InputError
        If ``limits`` is not a ``JointLimits``, or position limits are set and ``q`` is missing.
    DimensionError
        If a limit or ``q`` does not have ``n`` entries.
    """
    if limits is None:
        return None
    if not isinstance(limits, JointLimits):
        raise InputError(f"`limits` must be a qpcontrol JointLimits; got {type(limits).__name__}")
    limits.box(n, q)  # validates the shapes and q
    return limits


def _finite(v: Any) -> NDArray[np.int64]:
    return np.flatnonzero(np.isfinite(np.asarray(v, dtype=np.float64)))


def add_velocity_limits(qp: QP, dq: Variable, limits: JointLimits, q: Parameter | None) -> None:
    r"""Constrain a velocity ``dq`` by ``limits`` (constraints ``limits.dq``, ``limits.q_min``, ``limits.q_max``).

    ``limits.dq``: :math:`\dot q_{\min} \le \dot q \le \dot q_{\max}`;
    ``limits.q_min`` / ``limits.q_max`` (:math:`q_{\min} \le q + \tau\dot q \le q_{\max}`, only on the joints
    with a finite limit, as :math:`\dot q \ge (q_{\min} - q)/\tau` with ``q`` the parameter).
    """
    n, dt = dq.size, float(limits.dt)
    if limits.dq_min is not None or limits.dq_max is not None:
        lo = np.full(n, -np.inf) if limits.dq_min is None else np.asarray(limits.dq_min, dtype=np.float64)
        hi = np.full(n, np.inf) if limits.dq_max is None else np.asarray(limits.dq_max, dtype=np.float64)
        qp.subject_to(between(lo, dq, hi), name="limits.dq")
    if limits.needs_q:
        if q is None:
            raise InputError("position limits (`limits.q_min`/`q_max`) need the configuration `q`")
        if limits.q_min is not None and (i := _finite(limits.q_min)).size:
            qmin = np.asarray(limits.q_min, dtype=np.float64)[i]
            qp.subject_to(dq[i] >= (qmin - q[i]) / dt, name="limits.q_min")
        if limits.q_max is not None and (i := _finite(limits.q_max)).size:
            qmax = np.asarray(limits.q_max, dtype=np.float64)[i]
            qp.subject_to(dq[i] <= (qmax - q[i]) / dt, name="limits.q_max")


def add_step_limits(qp: QP, q: Variable, limits: JointLimits, q_prev: Parameter) -> None:
    r"""Constrain the next posture ``q`` of a discrete step by ``limits`` (velocity :math:`(q - q_{t-1})/\tau`).

    ``limits.q`` (:math:`q_{\min} \le q \le q_{\max}`), ``limits.dq_min`` / ``limits.dq_max``
    (:math:`q \ge q_{t-1} + \tau\dot q_{\min}`, on the joints with a finite limit).
    """
    n, dt = q.size, float(limits.dt)
    if limits.needs_q:
        lo = np.full(n, -np.inf) if limits.q_min is None else np.asarray(limits.q_min, dtype=np.float64)
        hi = np.full(n, np.inf) if limits.q_max is None else np.asarray(limits.q_max, dtype=np.float64)
        qp.subject_to(between(lo, q, hi), name="limits.q")
    if limits.dq_min is not None and (i := _finite(limits.dq_min)).size:
        qp.subject_to(q[i] >= q_prev[i] + dt * np.asarray(limits.dq_min, dtype=np.float64)[i], name="limits.dq_min")
    if limits.dq_max is not None and (i := _finite(limits.dq_max)).size:
        qp.subject_to(q[i] <= q_prev[i] + dt * np.asarray(limits.dq_max, dtype=np.float64)[i], name="limits.dq_max")

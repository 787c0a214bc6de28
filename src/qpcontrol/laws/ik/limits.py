r"""Joint limits of one IK step, shared by every IK law's QP form.

A velocity-level step :math:`\dot q` taken for a time :math:`\tau` from the
configuration :math:`q` must respect

.. math::
    \dot q_{\min} \le \dot q \le \dot q_{\max}, \qquad
    q_{\min} \le q + \tau \dot q \le q_{\max},

which is one box on :math:`\dot q`:
:math:`\max(\dot q_{\min}, (q_{\min} - q)/\tau) \le \dot q \le \min(\dot q_{\max}, (q_{\max} - q)/\tau)`.
The closed-form IK laws, eqs. (78)–(94), cannot honour it; their QP forms take it as ``limits=``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_scalar, as_vector
from ...exceptions import InputError

__all__ = ["JointLimits"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class JointLimits:
    r"""Velocity and position limits of one IK step (module docstring).

    Attributes
    ----------
    dq_min, dq_max : ndarray, shape (n,), or None
        Joint-velocity bounds (``-inf``/``+inf`` entries allowed; ``None`` for none).
    q_min, q_max : ndarray, shape (n,), or None
        Joint-position bounds, applied to :math:`q + \tau \dot q`.
    dt : float
        The step duration :math:`\tau > 0` (1 for a discrete-time step :math:`q_t - q_{t-1}`).
    """

    dq_min: ArrayLike | None = None
    dq_max: ArrayLike | None = None
    q_min: ArrayLike | None = None
    q_max: ArrayLike | None = None
    dt: float = 1.0

    def __post_init__(self) -> None:
        dt = as_scalar(self.dt, "limits.dt")
        if not dt > 0:
            raise InputError(f"`limits.dt` must be positive; got {dt!r}")
        object.__setattr__(self, "dt", dt)
        for name in ("dq_min", "dq_max", "q_min", "q_max"):
            v = getattr(self, name)
            if v is not None:
                arr = as_vector(v, f"limits.{name}", finite=False)
                if np.isnan(arr).any():
                    raise InputError(f"`limits.{name}[{int(np.flatnonzero(np.isnan(arr))[0])}]` is NaN")
                wrong = np.inf if name.endswith("_min") else -np.inf
                if (arr == wrong).any():
                    i = int(np.flatnonzero(arr == wrong)[0])
                    raise InputError(f"`limits.{name}[{i}]` is {'+' if wrong > 0 else '-'}inf: a lower limit may be "
                                     "-inf (none) and an upper limit +inf (none), not the other way round")
                arr.setflags(write=False)
                object.__setattr__(self, name, arr)
        for lo, hi in (("dq_min", "dq_max"), ("q_min", "q_max")):
            a, b = getattr(self, lo), getattr(self, hi)
            if a is not None and b is not None:
                if a.shape != b.shape:
                    raise InputError(f"`limits.{lo}` and `limits.{hi}` must have the same shape; got {a.shape} and {b.shape}")
                bad = np.flatnonzero(a > b)
                if bad.size:
                    i = int(bad[0])
                    raise InputError(f"`limits.{lo}[{i}]` = {a[i]:.6g} exceeds `limits.{hi}[{i}]` = {b[i]:.6g}")

    @property
    def needs_q(self) -> bool:
        """True if position limits are set (the box then depends on the configuration ``q``)."""
        return self.q_min is not None or self.q_max is not None

    @np.errstate(over="ignore")
    def box(self, n: int, q: ArrayLike | None = None) -> tuple[F64, F64]:
        r"""The bounds ``(lo, hi)`` on :math:`\dot q` at configuration ``q`` (module docstring).

        Raises
        ------
        DimensionError
            If a limit or ``q`` does not have shape ``(n,)``.
        InputError
            If position limits are set and ``q`` is missing.

        Notes
        -----
        The box may be empty (``lo > hi``) when ``q`` lies outside its position
        limits by more than one velocity-limited step can repair; the QP built
        with it then reports ``infeasible``, naming the offending joints.
        """
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        for name, side in (("dq_min", lo), ("dq_max", hi)):
            v = getattr(self, name)
            if v is not None:
                side[:] = as_vector(v, f"limits.{name}", n, finite=False)
        if self.needs_q:
            if q is None:
                raise InputError("position limits (`limits.q_min`/`q_max`) need the configuration `q`")
            qv = as_vector(q, "q", n)
            # (q_lim - q) / dt may overflow to +-inf: the right limit of a huge number (a lower side of +inf
            # is then refused as infeasible downstream, an upper one of +inf is no limit)
            if self.q_min is not None:
                lo = np.maximum(lo, (as_vector(self.q_min, "limits.q_min", n, finite=False) - qv) / self.dt)
            if self.q_max is not None:
                hi = np.minimum(hi, (as_vector(self.q_max, "limits.q_max", n, finite=False) - qv) / self.dt)
        return lo, hi

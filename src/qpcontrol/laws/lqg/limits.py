r"""Limits of a constrained LQ problem: input and state boxes, stage polytopes, a terminal set, soft state limits.

For the LQ problem of :mod:`qpcontrol.laws.lqg.problem` (states :math:`x_0 \dots x_T`, controls
:math:`u_0 \dots u_{T-1}`), :class:`LQLimits` adds

.. math::
    u_{\min,t} \le u_t \le u_{\max,t} \quad (t < T), \qquad
    x_{\min,t} \le x_t \le x_{\max,t} \quad (t \le T), \qquad
    E_t x_t + F_t u_t \le f_t \quad (t < T),

and a terminal set, a box :math:`x_{T,\min} \le x_T \le x_{T,\max}` or a point :math:`x_T = x_T^*`.
The state box can be made soft: with one slack :math:`s_{t,i} \ge 0` per bounded entry,

.. math::
    x_{\min,t,i} - s_{t,i} \le x_{t,i} \le x_{\max,t,i} + s_{t,i},
    \qquad \text{cost} \mathrel{+}= \rho_1 \sum s_{t,i} + \rho_2 \sum s_{t,i}^2 .

With :math:`\rho_1` above the largest multiplier of the hard problem the penalty is exact (the soft
problem has the hard problem's solution whenever that is feasible); a quadratic penalty alone always
leaves some violation where a hard limit would be active.

The box on :math:`x_0` is part of the problem: a start state outside a hard state box makes the QP
infeasible (as in qpmpc, whose constraints start at :math:`k = 0`).  None of this is in the seed notes,
whose section 2 is unconstrained (the Riccati recursion (19)-(27) cannot honour limits).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._validation import as_scalar
from ...exceptions import DimensionError, InputError

__all__ = ["LQLimits", "StageLimits"]

F64 = NDArray[np.float64]

_BOXES = (("u_min", "u_max"), ("x_min", "x_max"), ("terminal_min", "terminal_max"))


def _array(value: Any, name: str, max_ndim: int, allow_inf: bool) -> F64:
    """A read-only float copy; NaN rejected (and infinities unless ``allow_inf``), at most ``max_ndim`` dims."""
    try:
        raw = np.array(value, copy=True)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"`limits.{name}` must be a rectangular numeric array; got {type(value).__name__} "
                             f"({exc})") from None
    if raw.dtype == object or np.iscomplexobj(raw) or not (np.issubdtype(raw.dtype, np.number)
                                                           or raw.dtype == np.bool_):
        raise InputError(f"`limits.{name}` must be real numeric data; got dtype {raw.dtype}")
    arr = raw.astype(np.float64)
    if arr.ndim > max_ndim:
        raise DimensionError(f"`limits.{name}` must have at most {max_ndim} dimensions; got shape {arr.shape}")
    bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
    if bad.any():
        idx = ", ".join(str(int(i)) for i in np.argwhere(bad)[0])
        kind = "NaN" if np.isnan(arr[bad]).any() else "infinite"
        raise InputError(f"`limits.{name}[{idx}]` is {kind}" if arr.ndim else f"`limits.{name}` is {kind}")
    arr.setflags(write=False)
    return arr


def _per_stage(arr: F64, name: str, rows: int, width: int, what: str) -> F64:
    """A scalar, an ``(width,)`` vector or ``(rows, width)`` per-stage rows, broadcast to ``(rows, width)``."""
    if arr.ndim == 0 or arr.shape == (width,) or arr.shape == (rows, width):
        return np.broadcast_to(arr, (rows, width)).copy()
    raise DimensionError(f"`limits.{name}` must be a scalar, a vector of shape ({width},) or one row per "
                         f"{what}, shape ({rows}, {width}); got shape {arr.shape}")


def _check_order(lo: F64, hi: F64, lo_name: str, hi_name: str) -> None:
    above = lo > hi
    if np.any(above):  # not np.argwhere(...).size: it is 0 for scalar sides, which then escaped the check
        idx = tuple(int(i) for i in np.argwhere(above)[0]) if above.ndim else ()
        where = f"[{', '.join(map(str, idx))}]" if idx else ""
        raise InputError(f"`limits.{lo_name}{where}` = {lo[idx]:.6g} exceeds `limits.{hi_name}{where}` = {hi[idx]:.6g}")


@dataclass(frozen=True)
class StageLimits:
    """:class:`LQLimits` resolved for a horizon ``T`` and sizes ``n``, ``m``: one row per stage.

    Attributes
    ----------
    u_lo, u_hi : ndarray (T, m)
    x_lo, x_hi : ndarray (T+1, n)
        ``-inf``/``+inf`` where unbounded.
    E : ndarray (T, k, n)
    F : ndarray (T, k, m)
    f : ndarray (T, k)
        The polytope rows (``k = 0`` for none).
    term_lo, term_hi : ndarray (n,)
        The terminal box (infinite for none).
    terminal : ndarray (n,) or None
        The terminal point.
    soft_l1, soft_l2 : float
        Penalty weights of the soft state box (both 0: the state box is hard).
    """

    u_lo: F64
    u_hi: F64
    x_lo: F64
    x_hi: F64
    E: F64
    F: F64
    f: F64
    term_lo: F64
    term_hi: F64
    terminal: F64 | None
    soft_l1: float
    soft_l2: float

    @property
    def T(self) -> int:
        """Horizon."""
        return self.u_lo.shape[0]

    @property
    def soft(self) -> bool:
        """True if the state box is soft."""
        return self.soft_l1 > 0 or self.soft_l2 > 0

    @property
    def k(self) -> int:
        """Number of polytope rows per stage."""
        return self.f.shape[1]

    def window(self, start: int, H: int) -> StageLimits:
        """The limits of stages ``start .. start+H-1`` (states up to ``start+H``); the terminal set is kept."""
        s, e = start, start + H
        return StageLimits(self.u_lo[s:e], self.u_hi[s:e], self.x_lo[s:e + 1], self.x_hi[s:e + 1], self.E[s:e],
                           self.F[s:e], self.f[s:e], self.term_lo, self.term_hi, self.terminal, self.soft_l1,
                           self.soft_l2)


@dataclass(frozen=True)
class LQLimits:
    r"""Limits of a constrained LQ problem (module docstring).

    Each box field is a scalar, a vector (one entry per input or state) or one row per stage
    (``(T, m)`` for inputs, ``(T+1, n)`` for states, rows ``t = 0 .. T``); ``None`` means no
    limit and ``±inf`` entries are one-sided.

    Attributes
    ----------
    u_min, u_max : scalar, (m,) or (T, m), optional
        Input box.
    x_min, x_max : scalar, (n,) or (T+1, n), optional
        State box (hard, or soft with ``soft_l1``/``soft_l2``).
    E, F, f : (k, n) or (T, k, n); (k, m) or (T, k, m); (k,) or (T, k); optional
        Stage polytopes :math:`E_t x_t + F_t u_t \le f_t`, ``t < T``; ``E`` or ``F`` may be omitted (zero),
        ``f`` is required with either.
    terminal_min, terminal_max : scalar or (n,), optional
        Terminal box on :math:`x_T`.
    terminal : (n,), optional
        Terminal point :math:`x_T = x_T^*` (not with a terminal box).
    soft_l1, soft_l2 : float
        Weights :math:`\rho_1, \rho_2 \ge 0` of the L1 and quadratic slack penalties; either positive makes
        the state box soft.

    Raises
    ------
    InputError
        On NaN, non-numeric data, a lower side above its upper side, ``+inf`` as a lower or ``-inf`` as an
        upper side, negative or non-finite penalty weights, soft weights without a state box, a polytope
        without ``f`` (or ``f`` alone), or a terminal point together with a terminal box.
    DimensionError
        On arrays with too many dimensions.
    """

    u_min: Any = None
    u_max: Any = None
    x_min: Any = None
    x_max: Any = None
    E: Any = None
    F: Any = None
    f: Any = None
    terminal_min: Any = None
    terminal_max: Any = None
    terminal: Any = None
    soft_l1: float = 0.0
    soft_l2: float = 0.0

    def __post_init__(self) -> None:
        for pair in _BOXES:
            for name in pair:
                v = getattr(self, name)
                if v is not None:
                    object.__setattr__(self, name, _array(v, name, 1 if name.startswith("terminal") else 2, True))
            lo, hi = (getattr(self, nm) for nm in pair)
            if lo is not None and np.any(lo == np.inf):
                raise InputError(f"`limits.{pair[0]}` has +inf entries: a lower limit must be finite or -inf")
            if hi is not None and np.any(hi == -np.inf):
                raise InputError(f"`limits.{pair[1]}` has -inf entries: an upper limit must be finite or +inf")
            if lo is not None and hi is not None:
                try:
                    lo_b, hi_b = np.broadcast_arrays(lo, hi)
                except ValueError:
                    raise DimensionError(f"`limits.{pair[0]}` and `limits.{pair[1]}` have shapes {lo.shape} and "
                                         f"{hi.shape}, which do not broadcast") from None
                _check_order(lo_b, hi_b, *pair)
        for name, nd in (("E", 3), ("F", 3), ("f", 2), ("terminal", 1)):
            v = getattr(self, name)
            if v is not None:
                object.__setattr__(self, name, _array(v, name, nd, False))
        if (self.E is not None or self.F is not None) != (self.f is not None):
            raise InputError("a polytope needs `limits.f` and at least one of `limits.E`, `limits.F`"
                             if self.f is None else "`limits.f` needs `limits.E` and/or `limits.F`")
        if self.terminal is not None and (self.terminal_min is not None or self.terminal_max is not None):
            raise InputError("give either a terminal point `limits.terminal` or a terminal box "
                             "(`limits.terminal_min`/`terminal_max`), not both")
        for name in ("soft_l1", "soft_l2"):
            w = as_scalar(getattr(self, name), f"limits.{name}")
            if w < 0:
                raise InputError(f"`limits.{name}` must be >= 0; got {w:.6g}")
            object.__setattr__(self, name, w)
        if (self.soft_l1 > 0 or self.soft_l2 > 0) and self.x_min is None and self.x_max is None:
            raise InputError("`limits.soft_l1`/`soft_l2` soften the state box, but neither `limits.x_min` nor "
                             "`limits.x_max` is given")

    def resolve(self, T: int, n: int, m: int) -> StageLimits:
        """One row per stage for horizon ``T``, ``n`` states and ``m`` inputs.

        Raises
        ------
        DimensionError
            If a field's shape fits neither the constant nor the per-stage form; the message names it.
        InputError
            If a lower side exceeds its upper side after broadcasting.
        """
        def box(lo_name: str, hi_name: str, rows: int, width: int, what: str) -> tuple[F64, F64]:
            lo = np.full((rows, width), -np.inf)
            hi = np.full((rows, width), np.inf)
            if getattr(self, lo_name) is not None:
                lo = _per_stage(getattr(self, lo_name), lo_name, rows, width, what)
            if getattr(self, hi_name) is not None:
                hi = _per_stage(getattr(self, hi_name), hi_name, rows, width, what)
            _check_order(lo, hi, lo_name, hi_name)
            return lo, hi

        u_lo, u_hi = box("u_min", "u_max", T, m, "stage t = 0 .. T-1")
        x_lo, x_hi = box("x_min", "x_max", T + 1, n, "state x_0 .. x_T")
        t_lo, t_hi = box("terminal_min", "terminal_max", 1, n, "")
        E, F, f = self._polytope(T, n, m)
        terminal = None
        if self.terminal is not None:
            if self.terminal.shape != (n,):
                raise DimensionError(f"`limits.terminal` must have shape ({n},); got shape {self.terminal.shape}")
            terminal = self.terminal.copy()
        return StageLimits(u_lo, u_hi, x_lo, x_hi, E, F, f, t_lo[0], t_hi[0], terminal, self.soft_l1, self.soft_l2)

    def _polytope(self, T: int, n: int, m: int) -> tuple[F64, F64, F64]:
        if self.f is None:
            return np.zeros((T, 0, n)), np.zeros((T, 0, m)), np.zeros((T, 0))
        f = self.f
        if f.ndim == 0:
            f = f.reshape(1)
        k = f.shape[-1]
        if not (f.ndim == 1 or f.shape == (T, k)):
            raise DimensionError(f"`limits.f` must have shape (k,) or one row per stage ({T}, k); got shape {f.shape}")
        out = [np.broadcast_to(f, (T, k)).copy()]
        for name, width in (("E", n), ("F", m)):
            M = getattr(self, name)
            if M is None:
                out.append(np.zeros((T, k, width)))
            elif M.shape == (k, width) or M.shape == (T, k, width):
                out.append(np.broadcast_to(M, (T, k, width)).copy())
            else:
                raise DimensionError(f"`limits.{name}` must have shape ({k}, {width}) or one matrix per stage "
                                     f"({T}, {k}, {width}) for {k} rows of `limits.f`; got shape {M.shape}")
        f_full, E, F = out
        return E, F, f_full

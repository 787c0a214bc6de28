r"""The DSL's lowering of a parametric problem to a :class:`~qpcontrol.parametric.ParametricProgram`.

The numbers of a :class:`~qpcontrol.qp.replay.Replay` (its function of :math:`z`, whose numeric
evaluation :meth:`Replay.program_at` is the reference) are called on CasADi ``SX`` symbols of
:math:`z`, dense as DAQP takes the program, for :class:`~qpcontrol.loop.ControlLoop`, and checked
against the reference at the current values before the record is returned.  A problem lowers if it
is a QP with constant weights, up to :data:`MAX_VARIABLES` variables, :data:`MAX_NUMBERS` numbers
and :data:`MAX_INSTRUCTIONS` scalar operations; :func:`why_not` says why not.
"""

from __future__ import annotations

import copy
import functools
import logging
import weakref
from typing import Any

import numpy as np

from ..exceptions import UsageError
from ..parametric import DenseSymbols, ParametricProgram
from .evaluate import SolveSnapshot
from .replay import HUGE, Replay, first_difference
from .symbolic import sx_of

__all__ = ["lower", "MAX_VARIABLES"]

_LOG = logging.getLogger("qpcontrol")

#: largest problem lowered for a loop: variables, numbers, and the scalar operations of its numbers (a loop
#: serves small dense problems; a CasADi function evaluates one operation per instruction)
MAX_VARIABLES = 64
MAX_NUMBERS = 4096
MAX_INSTRUCTIONS = 16384


def why_not(replay: Replay | None, prog: Any) -> str | None:
    """Why the problem cannot loop, or ``None`` if it can."""
    if prog.is_nonlinear:
        return "it is a nonlinear program (casadi functions): its numbers are not a fixed-pattern function of parameters"
    if replay is None:
        return ("no parameter reaches its numbers, or an expression the replay cannot read does "
                "(its numbers then come from the general compile after every update)")
    if replay.cmap.n > MAX_VARIABLES:
        return f"it has {replay.cmap.n} variables; a loop serves small dense problems (at most {MAX_VARIABLES})"
    if replay.weighted:
        return "a weight of the objective is a parameter (validated as PSD at each update by the general path)"
    if replay.c.size > MAX_NUMBERS:  # the numbers a replayed program holds anew
        return f"it has more than {MAX_NUMBERS} numbers"
    if replay.numbers.n_instructions() > MAX_INSTRUCTIONS:
        return f"its numbers take more than {MAX_INSTRUCTIONS} scalar operations"
    return None


def lower(replay: Replay, parameters: list[Any], positions: dict[int, tuple[Any, np.ndarray]],
          source: Any = None, started: float | None = None) -> ParametricProgram:
    """The :class:`ParametricProgram` of ``replay`` at the parameters' current values (module docstring).

    ``source`` (the :class:`~qpcontrol.qp.QP` lowered) gives :attr:`ParametricProgram.changed`: whether its
    structure version moved on (held weakly: a loop outlives its problem, and then stays valid);
    ``started`` becomes :attr:`ParametricProgram.started` (when the build began).

    Raises
    ------
    UsageError
        If the CasADi numbers do not reproduce the numpy reference at the current values.
    """
    import casadi as ca

    # the loop's own replay: its caches of the last program and bound maps are not the live problem's (the two
    # may be used from two threads); the pattern, the maps and the parameters' order are shared, never mutated
    replay = copy.copy(replay)
    cmap, base = replay.cmap, replay.base
    n = cmap.n
    reached = [p for p, _ in replay.params]
    others = [p for p in parameters if all(p is not q for q in reached)]
    ordered = reached + others
    names, shapes = [p.name for p in ordered], [tuple(p.shape) for p in ordered]
    ends = np.cumsum([0] + [p.size for p in ordered]).tolist()
    slices, start = list(zip(ends[:-1], ends[1:])), ends[-1]
    width = replay.width
    z0 = np.concatenate([np.ravel(p.value) for p in ordered]) if start else np.zeros(0)
    z0.flags.writeable = False
    z = ca.SX.sym("z", width)
    sym = _symbols(replay, z)
    prog0 = replay.program_at(z0[:width])
    _check(sym, z, z0[:width], prog0)

    def evaluator(zv: np.ndarray) -> SolveSnapshot:
        return SolveSnapshot(cmap, ordered, positions, functools.partial(_values_of, zv, slices, shapes))

    _LOG.debug("lowered a parametric problem: n=%d m=%d, %d parameters, z of %d entries", n, base.m, len(names), start)
    return ParametricProgram(
        names=tuple(names), shapes=tuple(shapes), slices=tuple(slices), width=width, z0=z0, n=n, m=base.m,
        equalities=np.asarray(prog0.l == prog0.u), program=lambda zv: replay.program_at(zv[:width]), symbols=sym,
        z_sym=z, evaluator=evaluator, changed=None if source is None else _changed_test(source), started=started)


def _changed_test(source: Any) -> Any:
    """``changed()``: True once ``source``'s structure version differs from now (False once it is gone)."""
    ref, version = weakref.ref(source), source._version

    def changed() -> bool:
        qp = ref()
        return qp is not None and qp._version != version

    return changed


def _values_of(z: np.ndarray, slices: list[tuple[int, int]], shapes: list[tuple[int, ...]]) -> list[np.ndarray]:
    """The parameters' values held in ``z`` (read-only views), in the order of ``slices``."""
    return [z[a:b].reshape(s) for (a, b), s in zip(slices, shapes)]


def _symbols(replay: Replay, z: Any) -> DenseSymbols:
    """The replay's numbers on the symbols ``z`` (:meth:`Replay.symbols`), dense as DAQP takes them."""
    import casadi as ca

    base, n = replay.base, replay.cmap.n
    nums = replay.symbols(z)
    H, C, l, u, q, r = (nums.get(k, sx_of(getattr(base, k).toarray() if k in "PC" else getattr(base, k)))
                        for k in ("P", "C", "l", "u", "q", "r"))
    if "lo" in nums:  # a column's lb: the largest lower side reaching it; its ub: the smallest upper side
        lb, ub = _largest(n, replay.positions, nums["lo"]), -_largest(n, replay.positions, -nums["hi"])
        sides = [nums["lo"], -nums["hi"]]
    else:
        lb, ub, sides = sx_of(base.lb), sx_of(base.ub), []
    # 0 if P, q, r, C are finite, no side is NaN, no lower side is +inf and no upper side -inf (an overflow can
    # give any of these; the general path then names it), else NaN: one scalar to test
    finite = ca.vertcat(*[v for k, v in nums["recomputed"].items() if k in ("P", "q", "r", "C")])
    below_inf = ca.vertcat(l, -u, *sides)
    check = (ca.sum1(ca.if_else(ca.fabs(finite) < np.inf, 0, np.nan))
             + ca.sum1(ca.if_else(below_inf < np.inf, 0, np.nan))
             + ca.if_else(ca.sum1(ca.if_else(ca.fabs(z) <= HUGE, 0, 1)) > 0, 4, 0))  # replay.HUGE: the general path
    return DenseSymbols(H=H, At=C.T, q=q, l=l, u=u, lb=lb, ub=ub, r=r, check=check)


def _largest(n: int, pos: np.ndarray, v: Any) -> Any:
    """``out[j]``: the largest ``v[k]`` with ``pos[k] = j`` (``fmax`` in the order of ``pos``), ``-inf`` if none."""
    import casadi as ca

    best: list[Any] = [None] * n
    for k, j in enumerate(pos.tolist()):
        best[j] = v[k] if best[j] is None else ca.fmax(best[j], v[k])
    return ca.vertcat(*[ca.SX(-np.inf) if b is None else b for b in best])


def _check(sym: DenseSymbols, z: Any, z0: np.ndarray, prog: Any) -> None:
    """The CasADi numbers at ``z0`` equal the numpy reference's program ``prog`` (to round-off), or UsageError."""
    import casadi as ca

    f = ca.Function("lowered", [z], [sym.H, sym.At.T, sym.q, sym.l, sym.u, sym.lb, sym.ub, sym.r, sym.check])
    *values, check = (np.asarray(ca.DM(v)) for v in f(z0))
    got = {k: v.reshape(np.shape(getattr(prog, k))) for k, v in zip(("P", "C", "q", "l", "u", "lb", "ub", "r"), values)}
    if (key := first_difference(got, prog)) is not None:
        raise UsageError(f"the loop's `{key}` differs from the general path's at the current values "
                         "(please report this problem): use qp.solve")
    if not float(check.ravel()[0]) == 0.0:
        raise UsageError(f"the problem's numbers are not finite at the current parameter values (or a value is beyond {HUGE:g})")

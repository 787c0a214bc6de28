r"""The explicit control loop: a parametric QP re-solved step after step on buffers bound once.

:class:`ControlLoop` is built, synchronously and once, from a
:class:`~qpcontrol.parametric.ParametricProgram` (the DSL's lowering; this module
knows nothing of the DSL): the CasADi functions of its numbers and of our
certificate, DAQP's buffers, and machine code for both when the caller asks
(``jit=True``, :mod:`qpcontrol.loop.jit`).  It starts no thread and leaves no file
outside the per-user cache, so a fork is safe at any time: there is no build for a child to wait on
or delete, and a child's loops get a free lock (``qpcontrol._forks.in_child``) whatever the parent's
threads were doing.

A step (:meth:`ControlLoop.step`) writes the new parameter values into the
loop's vector :math:`z` (the others keep theirs), evaluates the numbers, calls
DAQP once and certifies the point with the residuals of
:func:`qpcontrol.solution.residual_terms`.  A step the loop cannot certify
(DAQP not optimal, a residual above the tolerance, numbers that are not finite,
contradictory sides, another equality pattern) is solved again by the general
path (:func:`qpcontrol.solvers.solve` on the reference program at the same
:math:`z`), which reports it exactly as :meth:`QP.solve <qpcontrol.QP.solve>`
would; the answer's :attr:`~qpcontrol.solution.Solution.path` says which path
answered (``"loop:daqp:compiled"``, ``"general:fallback(max_iter)"``, ...).
"""

from __future__ import annotations

import logging
import math
import threading
import time
import weakref
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._forks import in_child
from ..exceptions import DimensionError, InputError, UsageError
from ..parametric import ParametricProgram
from ..solution import RESIDUAL_KEYS, Solution, Status, forward_error, within_tier
from .daqp import ESTIMATE, OBJECTIVE, SURE, DaqpStep
from .jit import compiled

__all__ = ["ControlLoop", "ENGINES"]

_LOG = logging.getLogger("qpcontrol")
_FLOAT64 = np.dtype(np.float64)

#: the solvers a loop runs, and the engine of :class:`~qpcontrol.loop.daqp.DaqpStep` each uses
ENGINES = {"daqp": "daqp", "casadi:daqp": "casadi"}

#: the reasons of a step whose values may not be finite (the flag of the numbers: NaN, or 4 for values beyond HUGE)
_NOT_FINITE = frozenset({"not_finite", "huge_values", "casadi_error"})

#: the loops of this process, for the fork handler (weak: a loop is not kept alive by it)
_LOOPS: weakref.WeakSet[ControlLoop] = weakref.WeakSet()


@in_child
def _after_fork_in_child() -> None:
    """A forked child gets each loop with a free lock: the thread that held it in the parent does not exist there."""
    for loop in list(_LOOPS):
        loop._lock = threading.Lock()



class ControlLoop:
    """A parametric QP re-solved in a loop (module docstring); made by :meth:`QP.loop <qpcontrol.QP.loop>`.

    Parameters
    ----------
    lowered : ParametricProgram
        The problem's lowering.
    solver : {"daqp", "casadi:daqp"}
    settings : dict, optional
        The solver's settings (DAQP's for ``"daqp"``; ``"casadi:daqp"`` runs at the registry's settings).
    jit : bool
        Compile the loop's functions to machine code now, in the per-user cache (0.1-1 s).
    allow_nonoptimal : bool
        As for :meth:`QP.solve <qpcontrol.QP.solve>`.

    Raises
    ------
    UsageError
        For a solver that has no loop, or settings ``"casadi:daqp"`` cannot honour in one.
    InputError
        For ``settings`` that are not a dict, ``jit`` or ``allow_nonoptimal`` not a bool, or unknown or
        invalid settings (the general path's check, made at creation: a DAQP count must be an integer).
    """

    def __init__(self, lowered: ParametricProgram, solver: str, settings: dict[str, Any] | None = None, *,
                 jit: bool = False, allow_nonoptimal: bool = False):
        from ..solvers import get_solver, merge_settings, solve

        t0 = time.perf_counter() if lowered.started is None else lowered.started
        if solver not in ENGINES:
            raise UsageError(f"solver {solver!r} has no control loop; loops run {sorted(ENGINES)} "
                             "(every solver is available through qp.solve)")
        engine = ENGINES[solver]
        for name, flag in (("jit", jit), ("allow_nonoptimal", allow_nonoptimal)):
            if not isinstance(flag, (bool, np.bool_)):
                raise InputError(f"`{name}` must be True or False; got {type(flag).__name__} {flag!r}")
        if settings is not None and not isinstance(settings, Mapping):
            raise InputError(f"`settings` must be a dict of the solver's settings (or None); got "
                             f"{type(settings).__name__} {settings!r}"[:300])
        if settings is not None and not all(isinstance(k, str) for k in settings):
            raise InputError(f"`settings` must have setting names (str) as keys; got {sorted(map(repr, settings))}")
        jit, allow_nonoptimal = bool(jit), bool(allow_nonoptimal)
        settings = dict(settings or {})
        if engine == "casadi" and settings:
            raise UsageError("a casadi:daqp loop runs at the registry's settings only: CasADi reports no status from a "
                             "solver inside a function, so settings that stop DAQP early would pass unseen; "
                             f"use qp.loop('daqp', settings={settings!r})")
        self._lowered = lowered
        self._changed = lowered.changed
        self.solver, self.engine = solver, engine
        self._settings = settings
        self._allow_nonoptimal = allow_nonoptimal
        self._general = solve
        # a general solve at the lowering's values checks the settings and opens the fallbacks' session
        first = solve(lowered.program(lowered.z0), solver, settings=settings)
        self._session = first.session
        self._solver_version = first.solver_version
        self._tier = get_solver(solver).tolerance
        self._step = DaqpStep(lowered.z_sym, lowered.symbols, lowered.equalities,
                              merge_settings(get_solver(solver).defaults, settings), engine, lowered.z0.size,
                              self._tier)
        # the parameter vector, all parameters: its first `width` entries are the numbers' input, bound once; a
        # step writes its values through `_views`, checks them, and keeps a read-only copy for its answer
        self._z = self._step.z
        np.copyto(self._z, lowered.z0)
        self._last = lowered.z0  # the values of the last step (read-only), all parameters
        self._layout = {name: (shape, a, b) for name, shape, (a, b) in
                        zip(lowered.names, lowered.shapes, lowered.slices)}
        self._views = {name: self._z[a:b].reshape(shape) for name, (shape, a, b) in self._layout.items()}
        # the entries after the numbers' input (parameters no number reads), whose finiteness the flag cannot see
        self._unread = lowered.width if lowered.width < self._z.size else None
        self._lock = threading.Lock()
        _LOOPS.add(self)
        self._closed = False
        self._steps = 0
        self._fallbacks: dict[str, int] = {}
        self._last_fallback = ""
        self._compiled = False
        self._jit_reason = "not asked (jit=False)"
        if jit:
            self._build_machine_code()
        self._build_time = time.perf_counter() - t0
        self._path = f"loop:{solver}:{'compiled' if self._compiled else 'interpreted'}"
        self._evaluator = lowered.evaluator
        self._fields: dict[str, Any] = {"status": Status.OPTIMAL, "x": None, "objective": math.nan, "solver": solver,
                                         "solver_version": self._solver_version, "raw_status": None,
                                         "iterations": None, "setup_time": 0.0, "solve_time": 0.0, "message": "",
                                         "allow_nonoptimal": allow_nonoptimal, "session": None, "evaluator": None,
                                         "path": self._path}
        _LOG.debug("loop built: solver %s, engine %s, %s, n=%d m=%d, %.1f ms (%s)", solver, engine,
                   "compiled" if self._compiled else "interpreted", lowered.n, lowered.m, 1e3 * self._build_time,
                   self._jit_reason or "machine code in use")

    # ------------------------------------------------------------------ building
    def _build_machine_code(self) -> None:
        """Compile both functions, and use them if they reproduce the interpreted outputs exactly at ``z0``."""
        step = self._step
        numbers, why = compiled(step.numbers_f)
        verdict, why_v = compiled(step.verdict_f) if numbers is not None else (None, "")
        if numbers is None or verdict is None:
            self._jit_reason = why or why_v
            _LOG.debug("loop: no machine code: %s", self._jit_reason)
            return
        want = step.evaluate()
        step.bind(numbers, verdict)
        got = step.evaluate()
        if all(np.array_equal(a, b, equal_nan=True) for a, b in zip(got, want)):
            self._compiled, self._jit_reason = True, ""
            return
        step.bind(step.numbers_f, step.verdict_f)  # never seen; the interpreter stays the definition
        self._jit_reason = "the machine code did not reproduce the interpreted numbers bit for bit"
        _LOG.debug("loop: %s", self._jit_reason)

    # ------------------------------------------------------------------- running
    def step(self, /, **values: Any) -> Solution:
        """Set the named parameters (the others keep their values), solve, and return the answer.

        Each value is checked (known name, the parameter's shape, finite) before anything changes.

        Returns
        -------
        Solution
            As :meth:`QP.solve <qpcontrol.QP.solve>` returns it, with :attr:`~Solution.path` saying
            which path answered, and its status by the general path's acceptance: the residuals, and
            the forward error of ``x`` within the solver's tier (:func:`~qpcontrol.solution.within_tier`;
            ``sol.forward_error`` is the estimate).  Two fields differ by construction: ``setup_time``
            is 0 (the loop has nothing to set up), and a ``casadi:daqp`` loop answer has ``raw_status``
            and ``iterations`` ``None``, because CasADi reports neither for a solver called inside a
            function (``qp.solve("casadi:daqp")`` reports CasADi's flag and its ``-1``, "not counted").

        Raises
        ------
        InputError, DimensionError
            For an unknown name or a bad value, or finite values whose numbers overflow (then nothing
            changes: the loop keeps its previous values).
        UsageError
            After :meth:`close`, after the problem's structure changed (the loop would answer the old
            problem), or when another thread (or a signal handler) is inside :meth:`step` of this loop.
        """
        # `with lock:` and nothing between: the lock's own C `__enter__`/`__exit__`, and the body inside the
        # statement's exception range from the instruction after the acquire, so no exception a signal handler
        # raises (a Ctrl-C) can leave the lock held.  A plain `acquire(blocking=False)` cannot be made so (a
        # Ctrl-C right after it returns skips any `try` after it).  Another thread inside this loop's step is
        # refused here; two calls racing past this check run one after the other (never on one buffer at once).
        lock = self._lock
        if lock.locked():
            raise UsageError("ControlLoop.step called from two threads at once (or from a signal handler during a "
                             "step): a loop's buffers are one caller's")
        with lock:
            try:
                if self._closed:
                    raise UsageError("this control loop is closed")
                if self._changed is not None and self._changed():
                    raise UsageError("this loop's problem has changed since the loop was made (a variable, constraint "
                                     "or objective added or replaced): the loop would answer the old problem; make a "
                                     "new loop with qp.loop(...)")
                before = self._last
                z = self._stage(values)
                try:
                    return self._solve(z)
                except BaseException as exc:  # a value is not finite, or the values' numbers are not
                    finite = bool(np.isfinite(z).all())
                    np.copyto(self._z, before)  # nothing changes: the next good step answers
                    self._last = before
                    if isinstance(exc, InputError) and finite:
                        raise _overflowed(values, exc) from exc
                    raise
            finally:
                if self._closed and self._step is not None:  # close() was called meanwhile: it left these to us
                    self._release()

    def _stage(self, values: dict[str, Any], nd: Any = np.ndarray, f64: Any = _FLOAT64) -> np.ndarray:
        """The new parameter vector (read-only), installed as the loop's after every value passed its checks.

        Finiteness is checked here only for the entries the numbers do not read: the numbers' flag sees any
        other non-finite value (:meth:`_solve` then names it).  ``nd`` and ``f64`` are bound as defaults so the
        per-value test reads locals (a step's hot path), not module globals; callers never pass them.
        """
        z = self._z
        try:
            for k, v in values.items():
                view = self._views.get(k)
                if view is None:
                    raise InputError(f"unknown parameter {k!r}; parameters: {sorted(self._views)}")
                if type(v) is not nd or v.dtype is not f64 or v.shape != view.shape:
                    v = _checked(k, v, view.shape)
                view[...] = v
            if self._unread is not None and not np.isfinite(z[self._unread:]).all():
                self._refuse_non_finite()
        except BaseException:  # a bad value, or an exception of a signal handler (Ctrl-C) between two writes
            np.copyto(z, self._last)  # nothing changes
            raise
        new = np.frombuffer(z.tobytes())  # a read-only copy (faster than copy + setflags), as DaqpStep.run's
        self._last = new
        return new

    def _refuse_non_finite(self) -> None:
        """Raise the InputError naming the first parameter with a NaN or infinite value (if there is one)."""
        bad = next((k for k, view in self._views.items() if not np.isfinite(view).all()), None)
        if bad is not None:
            raise InputError(f"parameter `{bad}` must be finite; got NaN or Inf")

    def _solve(self, z: np.ndarray) -> Solution:
        got = self._step.run()
        if isinstance(got, str):
            if got in _NOT_FINITE:  # a NaN or Inf value, or numbers that overflow (the general path names those)
                self._refuse_non_finite()
            self._steps += 1
            return self._fallback(z, got)
        self._steps += 1
        x, lam, exitflag, iterations, solve_time = got  # read-only arrays
        read = self._step.verdict_values  # Python floats through the array.array view (a numpy scalar costs more)
        values = read[:OBJECTIVE]  # a copy: no Python object per residual, none for the GC to track
        fe = read[ESTIMATE]
        if read[SURE] != 1.0:  # the cheap test did not prove the forward error: the general path's estimate decides
            n = self._lowered.n
            fe = forward_error(self._lowered.program(z), x, lam[n:], lam[:n])
            if not within_tier(fe, x, self._tier):
                return self._fallback(z, "forward_error")
        fields = self._fields.copy()  # the attributes every answer of this loop shares, then this step's
        fields["x"], fields["objective"], fields["raw_status"] = x, read[OBJECTIVE], exitflag
        fields["iterations"], fields["solve_time"] = iterations, solve_time
        fields["evaluator"] = _Evaluation(self._evaluator, z)
        return Solution.deferred(fields, (_later, self._lowered, lam, values, z, fe))

    def _fallback(self, z: np.ndarray, reason: str) -> Solution:
        """The general path's answer at ``z``, with the loop's reason for declining in its ``path``."""
        self._fallbacks[reason] = self._fallbacks.get(reason, 0) + 1
        self._last_fallback = reason
        _LOG.debug("loop step %d declined (%s): the general path answers", self._steps, reason)
        low = self._lowered
        sol = self._general(low.program(z), self.solver, settings=self._settings, session=self._session,
                            allow_nonoptimal=self._allow_nonoptimal)
        self._session = sol.session
        sol.evaluator = low.evaluator(z)
        sol.path = f"general:fallback({reason})"
        return sol

    # ---------------------------------------------------------------- reporting
    @property
    def info(self) -> dict[str, Any]:
        """What the loop built and did.

        ``solver``, ``engine``, ``compiled`` (and ``jit``: why not), ``build_time`` (seconds, from the
        start of :meth:`QP.loop <qpcontrol.QP.loop>`: the problem's assembly, its lowering and this loop's
        functions, first solve and machine code), ``steps``, ``answered`` (by the loop), ``fallbacks`` (reason -> count),
        ``last_fallback``, ``closed``, ``n``, ``m``.
        """
        declined = sum(self._fallbacks.values())
        return {"solver": self.solver, "engine": self.engine, "compiled": self._compiled, "jit": self._jit_reason,
                "build_time": self._build_time, "steps": self._steps, "answered": self._steps - declined,
                "fallbacks": dict(self._fallbacks), "last_fallback": self._last_fallback, "closed": self._closed,
                "n": self._lowered.n, "m": self._lowered.m}

    @property
    def values(self) -> dict[str, np.ndarray]:
        """The parameter values of the last step (copies)."""
        return {k: self._last[a:b].reshape(shape).copy() for k, (shape, a, b) in self._layout.items()}

    def close(self) -> None:
        """Release the loop's functions and buffers; later steps raise :class:`UsageError`.  Idempotent.

        Never waits: a step running meanwhile (another thread, or the step a signal handler interrupted to
        call this) finishes on its buffers and releases them when it returns.
        """
        self._closed = True
        lock = self._lock
        if not lock.locked():  # as in step: `with`, so a Ctrl-C cannot leave the lock held; a race waits one step
            with lock:
                if self._step is not None:
                    self._release()

    def _release(self) -> None:
        self._step = None  # type: ignore[assignment]
        self._session = None
        _LOG.debug("loop closed after %d steps", self._steps)

    def __enter__(self) -> ControlLoop:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError("a ControlLoop holds bound buffers and does not pickle; pickle the problem and call qp.loop again")

    def __repr__(self) -> str:
        state = "closed" if self._closed else f"{self._steps} steps"
        return f"ControlLoop({self.solver!r}, {'compiled' if self._compiled else 'interpreted'}, {state})"


class _Evaluation:
    """A loop answer's :attr:`~qpcontrol.solution.Solution.evaluator`: the lowering's at its step's ``z``, when used.

    Most answers of a loop are never indexed by an expression; this costs a step a third of making the
    evaluator.  It pickles as the evaluator itself.
    """

    __slots__ = ("_make", "_z", "_made")

    def __init__(self, make: Any, z: np.ndarray):
        self._make, self._z, self._made = make, z, None

    def _evaluator(self) -> Any:
        if self._made is None:
            self._made = self._make(self._z)
        return self._made

    def __call__(self, x: np.ndarray, expr: Any) -> Any:
        return self._evaluator()(x, expr)

    @property
    def positions(self) -> dict[int, Any]:
        """``id(variable) -> (variable, its positions in x)`` (the evaluator's)."""
        return self._evaluator().positions

    def __reduce__(self) -> Any:
        return _itself, (self._evaluator(),)


def _itself(obj: Any) -> Any:
    """``obj`` (an unpickled :class:`_Evaluation` is the evaluator it stood for)."""
    return obj


def _overflowed(values: dict[str, Any], exc: InputError) -> InputError:
    """The general path's refusal of a step's numbers, said of the parameters the step set.

    Finite values whose numbers overflow, such as ``c = 1e154`` in ``||x - c||^2``, or divide by zero (``x / s``
    at ``s = 0``).
    """
    names = ", ".join(f"`{k}`" for k in values) or "(none: the loop's current values)"
    return InputError(f"the numbers of this step are not finite although every value is (an overflow, or a division "
                      f"by zero); parameters set by this step: {names}; nothing changed, the loop keeps its previous "
                      f"values (the general path said: {exc})")


def _checked(name: str, v: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``v`` as a float64 array of ``shape`` (a 1-D value may come as any vector of its size), or a named error."""
    try:
        raw = np.asarray(v)
    except (ValueError, TypeError) as exc:  # a ragged list, or an object numpy cannot read as an array
        raise InputError(f"parameter `{name}` must be an array of shape {shape}; got {type(v).__name__}: "
                         f"{exc}") from None
    if raw.dtype.kind not in "biuf":
        if raw.dtype.kind == "O" and raw.ndim == 0 and hasattr(v, "value") and hasattr(v, "shape"):
            raise InputError(f"parameter `{name}` must be a value; got a {type(v).__name__} {getattr(v, 'name', '')!r} "
                             "(a modelling symbol, perhaps of another problem): pass numbers, e.g. its `.value`")
        raise InputError(f"parameter `{name}` must be real numeric data; got dtype {raw.dtype}")
    arr = raw.astype(np.float64)
    if arr.shape != shape:
        if len(shape) <= 1 and arr.size == math.prod(shape) and (arr.ndim <= 1 or 1 in arr.shape):
            return arr.reshape(shape)
        raise DimensionError(f"parameter `{name}` has shape {shape}; got a value of shape {arr.shape}")
    return arr


def _later(low: ParametricProgram, lam: np.ndarray, values: Any, z: np.ndarray, fe: float) -> dict[str, Any]:
    """The deferred attributes of a loop answer: multipliers, residuals, extras, and the program at its ``z``."""
    n = low.n
    return {"y": lam[n:], "z": lam[:n], "residuals": dict(zip(RESIDUAL_KEYS, values.tolist())),
            "program": low.program(z), "extras": {} if math.isnan(fe) else {"forward_error": fe}}

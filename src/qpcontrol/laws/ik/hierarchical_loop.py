r"""Strict-priority IK as an explicit control-loop object: built once, then one :meth:`~HierarchicalLoop.step` a period.

:func:`hierarchical_loop` takes a template of the levels (their shapes, weights, names, which have inequality
rows), the hard ``limits``, ``W`` and ``h``, checks them once, and keeps what does not change between steps:
the Cholesky factors of the task metrics, :math:`W^{-1}`, the limit vectors, DAQP's arrays and, without soft
rows, the certificate as CasADi SX functions (:mod:`qpcontrol.laws.ik._hier_cert_sx`).
:meth:`HierarchicalLoop.step` takes the new numbers by name, ``J<k>``, ``target<k>``, ``G<k>``, ``g<k>`` for
level ``k`` (0-based, highest priority first), ``q`` and ``h`` (the others keep their values), and answers as
:func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical` does: with ``solver="daqp"`` by DAQP's hierarchical
mode in one call, certified level by level (:mod:`qpcontrol.laws.ik._hier_daqp`), else by the cascade of level
QPs, which the loop owns (its own :class:`~qpcontrol.laws.ik.hierarchical.LevelCache`). On the common
structure (equality tasks with their default metric, hard ``limits``) a step is two CasADi calls around the
DAQP call, on the loop's own arrays (:mod:`qpcontrol.laws.ik._hier_fast`: DAQP's arrays and a finiteness flag;
the verdict, the multipliers of the joints at a limit and the outcomes' numbers), with the exact numpy
certificate and the general route behind it. Nothing runs in the background, nothing is compiled unless
``jit=True`` asks for it at build time, no counter changes the route: every step takes the same route unless
its answer is not certified, and then ``path`` and :attr:`HierarchicalLoop.info` say so. Mirrors the loop API
of the DSL (``QP.loop`` → ``ControlLoop.step / info / close``). The problem is prioritised IK, eqs. (93)–(94)
of the seed notes, with inequalities at any level.
"""

from __future__ import annotations

import threading
import time
from dataclasses import replace
from typing import Any, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import DimensionError, InputError, UsageError
from ...loop.jit import compiled
from ._hier_cert_sx import SxCertificate
from ._hier_daqp import DaqpHierarchy, LevelData, daqp_solution
from ._hier_fast import NONFINITE, READY, FastStep, SxPrepare
from ._hier_levels import LevelCache
from ._hier_types import MAX_MAGNITUDE, HierarchicalSolution, HierarchyLevel, within_range
from .hierarchical import (
    check_capability, check_options, level_inequalities, rank_rtol, solve_hierarchical, validate_levels,
)
from .limits import JointLimits

__all__ = ["HierarchicalLoop", "hierarchical_loop"]

F64 = NDArray[np.float64]


def _real_array(key: str, v: Any) -> F64:
    """A step's value as a float64 array, or an ``InputError`` naming it (a string, a complex number, ...).

    Only booleans, integers and reals (dtype kinds ``b i u f``), as ``ControlLoop.step`` takes: an object array
    or a ``datetime64`` (which numpy would turn into days) is refused by name.
    """
    if type(v) is np.ndarray and v.dtype == np.float64:
        return v
    try:
        a = np.asarray(v)
    except (TypeError, ValueError) as exc:
        raise InputError(f"HierarchicalLoop.step: `{key}` must be an array of real numbers; got "
                         f"{type(v).__name__} ({exc})") from exc
    if a.dtype.kind not in "biuf":
        raise InputError(f"HierarchicalLoop.step: `{key}` must be an array of real numbers; got "
                         f"{type(v).__name__} of dtype {a.dtype}")
    return a.astype(np.float64, copy=False)


def _too_large(values: dict[str, Any]) -> None:
    """Raise the ``InputError`` of the first of ``values`` beyond :data:`MAX_MAGNITUDE` (all finite, real)."""
    for k, v in values.items():
        within_range(np.asarray(v, dtype=np.float64), k, "HierarchicalLoop.step: ")


class HierarchicalLoop:
    """A strict-priority IK step built once (module docstring); create it with :func:`hierarchical_loop`."""

    def __init__(self, levels: Sequence[HierarchyLevel], solver: str, limits: JointLimits | None, q: Any, W: Any,
                 h: Any, rcond: Any, options: dict[str, Any], jit: bool = False):
        t0 = time.perf_counter()
        levels, n, qv, Wm, hv, _, _ = validate_levels(levels, limits, q, W, h)
        self._ineq0 = level_inequalities(levels, n, qv)  # joint counts checked
        info = check_capability(solver, limits, self._ineq0)
        check_options(solver, options)
        self._levels, self._n, self._solver, self._limits = levels, n, solver, limits
        self._options = dict(options)
        self._settings = {**info.defaults, **options}
        self._tol = info.tolerance.atol
        self._r = rank_rtol(rcond)
        self._W, self._Winv = Wm, np.linalg.inv(Wm)
        self._values: dict[str, F64] = {"h": hv.copy()}
        if qv is not None:
            self._values["q"] = qv.copy()
        self._Lt: list[F64 | None] = []
        self._names: list[str] = []
        for k, lev in enumerate(levels):
            self._names.append(lev.name or f"level {k + 1}")
            ident = lev.J is None or bool(np.array_equal(lev.weight, np.eye(lev.weight.shape[0])))
            self._Lt.append(None if ident else np.linalg.cholesky(lev.weight).T)
            for key, v in ((f"J{k}", lev.J), (f"target{k}", lev.target), (f"G{k}", lev.G), (f"g{k}", lev.g)):
                if v is not None:
                    self._values[key] = np.array(v, dtype=np.float64, order="C")  # C order: bound to buffers
        self._box = self._limit_vectors(limits, n)
        self._cache = LevelCache()
        self._plan: DaqpHierarchy | None = None
        self._pack_values()
        self._sx: SxCertificate | None = None
        self._static: list[LevelData] | None = None
        self._fast: FastStep | None = None
        if solver == "daqp":
            # the certificate's NNLS (scipy.optimize, imported on its first use) is imported now, at build time:
            # measured, the import is a 0.3 s stall in the first step with four or more joints at a limit
            import scipy.optimize  # noqa: F401

            data = self._data()
            self._plan = plan = self._new_plan(tuple((d.A.shape[0], d.G.shape[0]) for d in data))
            # without task weights and level joint boxes the levels' data are the value arrays themselves (updated
            # in place by step): built once
            if all(Lt is None for Lt in self._Lt) and all(lev.limits is None for lev in levels):
                self._static = data
            if not any(G.shape[0] for G, _ in self._ineq0) and all(lev.limits is None for lev in levels):
                # the certificate as one CasADi SX function, built now (interpreted, nothing compiled); on the
                # loop's own arrays where the tasks are unweighted
                bound: dict[str, F64] = {}
                if self._static is not None and all(lev.J is not None for lev in levels):
                    bound = {"h": self._values["h"]}
                    for k in range(len(levels)):
                        bound[f"A{k}"], bound[f"b{k}"] = self._values[f"J{k}"], self._values[f"target{k}"]
                    if plan.boxed:
                        bound["lo"], bound["hi"] = plan.blower[:n], plan.bupper[:n]
                self._sx = SxCertificate(n, [0 if lev.J is None else lev.J.shape[0] for lev in levels], Wm,
                                         self._tol, self._r, bound)
                if bound:  # the common structure: two SX calls around one DAQP call (_hier_fast)
                    prep = SxPrepare(plan, self._values, len(levels), self._box)
                    self._fast = FastStep(plan, prep, self._sx, data, self._settings, self._tol, self._r)
        self._compiled = False
        self._jit_reason = "not asked (jit=False)"
        if jit:
            self._build_machine_code()
        self._steps = 0
        self._general = 0  # steps of the fast structure that the general route answered
        self._fallbacks: dict[str, int] = {}
        self._last_fallback = ""
        self._closed = False
        self._lock = threading.RLock()  # it knows its owner: step and close release only their own hold
        self._build_time = time.perf_counter() - t0
        self._engine = "daqp:hierarchical (certified; cascade on refusal)" if solver == "daqp" else f"cascade:{solver}"

    def _new_plan(self, sizes: tuple[tuple[int, int], ...], rotation: bool = True) -> DaqpHierarchy:
        """DAQP's arrays for these level sizes; with ``rotation`` the tasks' rotation as one SX function.

        The function is bound to the arrays and built at build time only: a plan rebuilt in a step (a level's
        joint box changed its finite sides) rotates in Python rather than build a CasADi function in a step.
        """
        plan = DaqpHierarchy(self._n, sizes, self._box is not None, self._W, self._Winv)
        if rotation:
            plan.attach_rotation()
        return plan

    def _build_machine_code(self) -> None:
        """Compile the SX functions (rotation, preparation, certificate, multipliers), used if all are faithful.

        Compared bit for bit on the template's values (the certificate at a point away from the origin with
        joints at either limit; every output: verdict, clipped point, residuals, freedoms, pinned joints, bases;
        DAQP's arrays and flags); the interpreter stays the definition.  A plan rebuilt later (a level's joint box
        changed its finite sides) is interpreted.
        """
        data = self._data()
        As, bs = [d.A for d in data], [d.b for d in data]
        n = self._n
        x, h = np.linspace(-0.5, 0.7, n), self._values["h"]
        # a box with joints at either limit and free ones: the multipliers' part of the function runs too
        alt = np.arange(n) % 3
        lo, hi = np.where(alt == 1, x, x - 1.0), np.where(alt == 0, x, x + 1.0)
        prep = self._fast.prep if self._fast is not None else None
        parts = [(obj, args) for obj, args in ((self._plan.rot if self._plan is not None else None, (As, bs)),
                                               (prep, ()), (self._sx, (x, As, bs, h, lo, hi)),
                                               (self._sx.multipliers if self._sx is not None else None, ()))
                 if obj is not None]
        if not parts:
            self._jit_reason = "nothing to compile (the cascade answers every step)"
            return
        done: list[Any] = []
        for obj, args in parts:
            fn, why = compiled(obj.function)
            if fn is not None:
                want = obj.evaluate(*args)
                obj.bind(fn)
                if all(np.array_equal(a, b, equal_nan=True) for a, b in zip(obj.evaluate(*args), want)):
                    done.append(obj)
                    continue
                why = f"the machine code of {obj.function.name()} did not reproduce the interpreter"
            for o in (*done, obj):  # all or nothing: the interpreter answers
                o.bind(o.function)
            self._jit_reason = why
            return
        self._compiled, self._jit_reason = True, ""

    @staticmethod
    def _limit_vectors(limits: JointLimits | None, n: int) -> tuple[F64, ...] | None:
        if limits is None:
            return None
        vecs = []
        for name, fill in (("dq_min", -np.inf), ("dq_max", np.inf), ("q_min", -np.inf), ("q_max", np.inf)):
            v = getattr(limits, name)
            vecs.append(np.full(n, fill) if v is None else np.array(np.broadcast_to(np.asarray(v, float), (n,))))
        return (*vecs, np.array(float(limits.dt)) if limits.needs_q else np.array(np.nan))

    def _hard_box(self) -> tuple[F64, F64]:
        n = self._n
        if self._box is None:
            return np.full(n, -np.inf), np.full(n, np.inf)
        dmin, dmax, qmin, qmax, dt = self._box
        if self._limits is None or not self._limits.needs_q:
            return dmin, dmax
        q = self._values["q"]
        with np.errstate(over="ignore"):
            return np.maximum(dmin, (qmin - q) / dt), np.minimum(dmax, (qmax - q) / dt)

    def _pack_values(self) -> None:
        """Put every value array into one buffer (views of it): a step's values are backed up by one copy."""
        keys = sorted(self._values)
        z = np.zeros(sum(self._values[k].size for k in keys))
        at = 0
        for k in keys:
            v = self._values[k]
            view = z[at:at + v.size].reshape(v.shape)
            view[...] = v
            self._values[k] = view
            at += v.size
        self._z, self._zb = z, z.copy()

    def _install(self, values: dict[str, Any]) -> None:
        """Copy the named values in (the fast structure): unknown names and shapes raise, restoring the others.

        Finiteness is checked after, by the preparation's flag (:meth:`_refuse_nonfinite`).
        """
        vals = self._values
        self._zb[:] = self._z
        try:
            for key, v in values.items():
                old = vals.get(key)
                if old is None:
                    raise InputError(f"HierarchicalLoop.step: unknown value {key!r}; this loop takes {sorted(vals)}")
                a = _real_array(key, v)
                if a.shape != old.shape:
                    raise DimensionError(f"HierarchicalLoop.step: `{key}` must have shape {old.shape} (the "
                                         f"template's); got {a.shape}")
                old[...] = a
        except BaseException:
            self._z[:] = self._zb
            raise

    def _refuse_nonfinite(self, values: dict[str, Any]) -> None:
        """A value was not finite: restore the previous values (and DAQP's arrays from them), name it, raise."""
        self._z[:] = self._zb
        assert self._fast is not None
        self._fast.prepare()
        bad = next((k for k, v in values.items() if not np.isfinite(np.asarray(v, dtype=np.float64)).all()), None)
        if bad is None:
            _too_large(values)
            raise InputError(f"HierarchicalLoop.step: the values {sorted(values)} are finite but their numbers "
                             f"overflow (an entry beyond {MAX_MAGNITUDE:g})")
        raise InputError(f"HierarchicalLoop.step: `{bad}` must be finite; got a NaN or infinite entry")

    def _set(self, values: dict[str, Any]) -> None:
        staged = {}
        for key, v in values.items():
            old = self._values.get(key)
            if old is None:
                valid = sorted(self._values)
                raise InputError(f"HierarchicalLoop.step: unknown value {key!r}; this loop takes {valid}")
            a = _real_array(key, v)
            if a.shape != old.shape:
                raise DimensionError(f"HierarchicalLoop.step: `{key}` must have shape {old.shape} (the template's); "
                                     f"got {a.shape}")
            if not np.isfinite(a).all():
                raise InputError(f"HierarchicalLoop.step: `{key}` must be finite; got a NaN or infinite entry")
            within_range(a, key, "HierarchicalLoop.step: ")
            staged[key] = a
        for key, a in staged.items():  # nothing changes unless every value is valid
            np.copyto(self._values[key], a)

    def _data(self) -> list[LevelData]:
        out = []
        vals, n = self._values, self._n
        q = vals.get("q")
        for k, (lev, Lt, name) in enumerate(zip(self._levels, self._Lt, self._names)):
            J, y = vals.get(f"J{k}"), vals.get(f"target{k}")
            if J is None or y is None:
                A, b = np.zeros((0, n)), np.zeros(0)
            elif Lt is None:
                A, b = J, y
            else:
                A, b = Lt @ J, Lt @ y
            if lev.limits is None:
                G = vals.get(f"G{k}", self._ineq0[k][0])
                g = vals.get(f"g{k}", self._ineq0[k][1])
            else:  # the level's own joint box depends on q: rebuilt from the current values
                lv = HierarchyLevel(G=vals.get(f"G{k}"), g=vals.get(f"g{k}"), limits=lev.limits, name=name) \
                    if lev.G is not None else HierarchyLevel(limits=lev.limits, name=name)
                G, g = lv.inequalities(n, q)
            out.append(LevelData(A, b, G, g, name, J, y))
        return out

    def _current_levels(self) -> list[HierarchyLevel]:
        vals = self._values
        return [HierarchyLevel(J=vals.get(f"J{k}"), target=vals.get(f"target{k}"), weight=lev.weight if lev.J is not None
                               else None, G=vals.get(f"G{k}"), g=vals.get(f"g{k}"), limits=lev.limits, name=name)
                for k, (lev, name) in enumerate(zip(self._levels, self._names))]

    def step(self, **values: ArrayLike) -> HierarchicalSolution:
        """Install the named values (the others keep theirs) and answer the hierarchy.

        One caller at a time: the loop's arrays are one step's.  A second thread inside :meth:`step` of the
        same loop (or a signal handler calling it during a step) is refused, never waited for.

        Raises
        ------
        UsageError
            The loop is closed, or a step of this loop is running (another thread, a signal handler).
        InputError, DimensionError
            An unknown name, a shape other than the template's, a value that is not real numbers, not finite
            or beyond :data:`MAX_MAGNITUDE` (nothing is changed).
        InfeasibleProblem, SolverFailed
            As :func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical` (the cascade's answer).
        """
        lock = self._lock
        # this thread is inside a step of this loop (a signal handler's call): refused before anything is held
        if lock._is_owned():  # type: ignore[attr-defined]
            raise UsageError("HierarchicalLoop.step called during a step of the same loop (a signal handler?)")
        try:
            # acquired inside the try: an interrupt right after the acquire still reaches the release below
            if not lock.acquire(blocking=False):
                raise UsageError("HierarchicalLoop.step called from two threads at once: a loop's arrays are one "
                                 "caller's (make one loop per thread)")
            if self._closed:
                raise UsageError("HierarchicalLoop.step: the loop is closed")
            return self._step(values)
        finally:
            # one C call, the first of the clean-up (no bytecode where a signal handler runs between the try and
            # it), checked against the owner: it releases this thread's hold only, never another thread's
            try:
                lock.release()
            except RuntimeError:  # not acquired: another thread's step holds it
                pass

    def _step(self, values: dict[str, Any]) -> HierarchicalSolution:
        fast = self._fast
        if fast is not None:
            if values:
                self._install(values)
            state = fast.prepare()
            # the preparation's flag covers its own inputs; a value it does not read (q without position
            # limits), and a finite value too large for the products, are checked here, over the one buffer all
            # values live in (NaN fails the comparison)
            if state == NONFINITE or not float(np.abs(self._z).max(initial=0.0)) <= MAX_MAGNITUDE:
                self._refuse_nonfinite(values)
            self._steps += 1
            if state == READY:
                got = fast.solve()
                if got is not None:
                    return got
            self._general += 1
        else:
            if values:
                self._set(values)
            self._steps += 1
        reason = ""
        if self._solver == "daqp":
            lo, hi = self._hard_box()
            if not np.any(lo > hi):
                data = self._static if self._static is not None else self._data()
                plan = self._plan
                if self._static is None or plan is None:
                    sizes = tuple((d.A.shape[0], d.G.shape[0]) for d in data)
                    if plan is None or plan.sizes != sizes:  # a level's joint box changed its finite sides
                        plan = self._plan = self._new_plan(sizes, rotation=False)
                sol, reason = daqp_solution(plan, data, lo, hi, self._values["h"], self._settings, self._tol,
                                            self._r, self._sx)
                plan.sense[:] = 0  # a fixed joint's equality (sense 5) is this route's only
                if sol is not None:
                    return sol
                kind = reason.split(" (")[0]  # counted by kind (the figures differ every step): bounded memory
                self._fallbacks[kind] = self._fallbacks.get(kind, 0) + 1
                self._last_fallback = reason
        sol = solve_hierarchical(self._current_levels(), self._solver, limits=self._limits, q=self._values.get("q"),
                                 W=self._W, h=self._values["h"], rcond=self._r, cache=self._cache, cascade=True,
                                 **self._options)
        return replace(sol, path=f"hierarchical:cascade(fallback: {reason})") if reason else sol

    @property
    def info(self) -> dict[str, Any]:
        """What was built and what ran: engine, certificate, steps, fallbacks, build time, sizes.

        ``fast_step``: the common structure's two-call step is used (:mod:`~qpcontrol.laws.ik._hier_fast`);
        ``general_steps``: how many of its steps went to the general route (its verdict refused, an empty box
        or a fixed joint, a DAQP exit flag); ``fallbacks`` maps each kind of refusal to its count; ``last_fallback`` is the last reason in full.
        """
        kind = "compiled" if self._compiled else "interpreted"
        cert = (f"verdict and multipliers of the joints at a limit by two CasADi SX functions ({kind}), numpy where "
                "those do not certify"
                if self._sx is not None else "numpy")
        if self._plan is None:
            rot = "none (the cascade)"
        elif self._plan.rot is None:
            rot = "Python (equal_norm_rows; the plan was rebuilt in a step)"
        else:
            rot = f"tasks of 2-3 rows by one CasADi SX function ({kind}), more rows in Python"
        if self._fast is not None:
            rot = (f"{'tasks of 2-3 rows rotated, ' if self._plan is not None and self._plan.boxed else ''}hard box "
                   f"and flags by one CasADi SX function ({kind}) writing DAQP's arrays")
        return {"engine": self._engine, "fast_step": self._fast is not None, "solver": self._solver,
                "compiled": self._compiled, "jit": self._jit_reason,
                "certificate": cert, "rotation": rot,
                "steps": self._steps, "general_steps": self._general, "fallbacks": dict(self._fallbacks), "last_fallback": self._last_fallback,
                "build_time": self._build_time, "n": self._n,
                "levels": tuple(self._names), "values": tuple(sorted(self._values)), "closed": self._closed}

    def close(self) -> None:
        """Release the cascade's level QPs (their solver sessions); later steps raise :class:`UsageError`.

        Idempotent.  Never waits: while a step runs (another thread, or this thread's step interrupted by a
        signal handler that closes) the loop is marked closed and the running step's level QPs are left to it.
        """
        lock = self._lock
        self._closed = True
        # a signal handler closing during this thread's step: the step keeps its QPs
        if lock._is_owned():  # type: ignore[attr-defined]
            return
        try:
            if lock.acquire(blocking=False):
                self._cache.clear()
        finally:
            try:
                lock.release()
            except RuntimeError:
                pass

    def __enter__(self) -> HierarchicalLoop:
        if self._closed:
            raise UsageError("HierarchicalLoop: the loop is closed; build another with hierarchical_loop(...)")
        return self

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError("a HierarchicalLoop holds DAQP's arrays bound to CasADi functions and does not pickle; "
                        "pickle its levels (HierarchyLevel, JointLimits pickle) and call hierarchical_loop again")

    def __exit__(self, *exc: Any) -> None:
        self.close()


def hierarchical_loop(
    levels: Sequence[HierarchyLevel],
    solver: str = "daqp",
    *,
    limits: JointLimits | None = None,
    q: ArrayLike | None = None,
    W: ArrayLike | None = None,
    h: ArrayLike | None = None,
    rcond: float | None = None,
    jit: bool = False,
    **options: Any,
) -> HierarchicalLoop:
    r"""Build the strict-priority IK step once (module docstring); then ``loop.step(J0=..., target0=..., q=...)``.

    Parameters
    ----------
    levels : sequence of HierarchyLevel
        The template, highest priority first: its shapes, weights (fixed for the loop's life), names
        and first values.
    solver : str
        ``"daqp"`` (DAQP's hierarchical mode, certified; the cascade where it is not) or any backend
        :func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical` takes (the cascade).
    limits, q, W, h, rcond, **options
        As :func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical`; ``q`` and ``h`` may change per step.
    jit : bool
        Build the CasADi functions of the equal-norm rotation and of the certificate as machine code now (:func:`qpcontrol.loop.jit.compiled`: the
        system C compiler, once, into the checked per-user cache; a library already there is loaded after the
        cache's owner and mode checks), used only if it reproduces the interpreter bit for bit.  Where no
        machine code can be had (no compiler, ``QPCONTROL_JIT=0``, an unsafe cache: an
        :class:`~qpcontrol._cache.UnsafeCacheWarning`) the loop stays interpreted and ``info["jit"]`` says why.

    Returns
    -------
    HierarchicalLoop

    Raises
    ------
    InputError, DimensionError, SolverNotAvailable, SolverCapabilityError
        As :func:`~qpcontrol.laws.ik.hierarchical.solve_hierarchical`, at build time.

    Notes
    -----
    The level problems of eqs. (93)–(94) of the seed notes, with inequalities at any level.
    """
    return HierarchicalLoop(levels, solver, limits, q, W, h, rcond, options, jit=bool(jit))


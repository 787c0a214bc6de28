r"""DAQP in a control loop: the program's numbers, one DAQP call and our certificate, on buffers bound once.

A control step re-solves one small dense QP whose numbers are a compiled
function of the parameters (:mod:`qpcontrol.qp.replay_kernel`).  Through the
general path (:func:`qpcontrol.solvers.solve`) the step builds a program
record, densifies it, stacks DAQP's sides, certifies the answer and builds
a :class:`~qpcontrol.solution.Solution`: some 60 Python and 35 numpy calls
around a 3.5 us solve.  :class:`DaqpLoop` does the same arithmetic as two
compiled CasADi functions around the one DAQP call:

* ``numbers(z)``: the dense ``H`` (:math:`P`), ``A`` (:math:`C`, row-major),
  ``f`` (:math:`q`), DAQP's stacked sides ``bu = (ub, u)``, ``bl = (lb, l)``,
  ``r``, and a flag that is NaN if a number is not finite, a side is
  contradictory (``lb > ub``, ``l > u``: the general path reports
  "infeasible" without a solve) or a row's equality (``l = u``) differs from
  the ``sense`` the loop was built with;
* ``verdict(H, A, f, bu, bl, r, x, lam)``: the residuals of
  :func:`qpcontrol.solution.residual_terms` (the same definition, on CasADi
  symbols), the objective, and whether :func:`~qpcontrol.solution.accepted`
  would accept them.

Two engines run DAQP between them.  ``"daqp"`` calls the ``daqp`` package
(its exit flag and iteration count are reported); its inputs are the outputs
of ``numbers`` and the certificate reads the same arrays.  ``"casadi"`` (the
backend ``casadi:daqp``) calls the DAQP that CasADi bundles, as a
``casadi.conic`` inside one CasADi function with ``numbers`` and ``verdict``:
the whole step is one call (3.7 against 7.2 us for the two functions and the
``daqp`` call, measured on the Panda IK step); CasADi does not report the
status of a solver called inside a function, so our certificate alone
decides.  :meth:`DaqpLoop.run` returns the
answer only when DAQP says optimal and our certificate accepts it; anything
else returns ``None``, and the caller takes the general path, which solves
again and reports what happened (infeasible, iteration limit, ...).  After
:data:`JIT_AFTER` runs both functions are compiled to machine code where a C
compiler is at hand (:mod:`qpcontrol._casadi_jit`), by one background thread
for the whole process (the loop goes on meanwhile; loops queue, and a loop
gone by its turn is skipped), and used only if they reproduce the interpreted
results bit for bit.
"""

from __future__ import annotations

import array
import threading
import time
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._casadi_buffer import buffered
from .._casadi_jit import compiled
from ..solution import ACCEPTED_KEYS, RESIDUAL_KEYS
from ..tolerances import ACCEPT_RTOL
from .daqp_ import _EXIT, _daqp
from .dense import certificate_terms

__all__ = ["DaqpLoop", "ProgramSymbols", "JIT_AFTER", "BUILDS"]

#: runs of a loop before its two functions are compiled, in the background (0.2 s at n = 7, seconds for larger problems)
JIT_AFTER = 64
_OPTIMAL = frozenset(flag for flag, status in _EXIT.items() if status == "optimal")


class _Builder:
    """One background thread compiling the loops' functions, one loop at a time, oldest request first.

    A loop that is gone by its turn (only a weak reference is queued) is skipped: many short loops never
    pile up compiler processes on the machine.
    """

    def __init__(self) -> None:
        self._lock = threading.Condition()
        self._queue: list[Any] = []
        self._thread: threading.Thread | None = None
        self._busy = False

    def submit(self, loop: DaqpLoop) -> None:
        with self._lock:
            self._queue.append(weakref.ref(loop))
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="qpcontrol-jit", daemon=True)
                self._thread.start()
            self._lock.notify()

    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._queue:
                    self._busy = False
                    self._lock.notify_all()
                    self._lock.wait()
                ref = self._queue.pop(0)
                self._busy = True
            loop = ref()
            if loop is not None:
                try:
                    loop._build_compiled()
                except Exception:  # noqa: BLE001 - a loop whose build fails keeps the interpreter
                    pass
            del loop

    def wait(self, timeout: float | None = None) -> bool:
        """Wait until every request so far is done; True unless ``timeout`` (seconds) passed first."""
        with self._lock:
            return self._lock.wait_for(lambda: not self._queue and not self._busy, timeout)


#: the background builds of every loop in the process
BUILDS = _Builder()


@dataclass
class ProgramSymbols:
    """A dense program as CasADi ``SX`` expressions of the loop's inputs.

    ``H`` is the dense ``(n, n)`` ``P``, ``At`` the dense ``(n, m)`` transpose of ``C``; ``check`` is a
    scalar, 0 if the numbers may be used, NaN otherwise.
    """

    H: Any
    At: Any
    q: Any
    l: Any
    u: Any
    lb: Any
    ub: Any
    r: Any
    check: Any


class DaqpLoop:
    """One family of dense programs (fixed sizes and equality rows) solved by DAQP (module docstring).

    Parameters
    ----------
    inputs : list of casadi.SX
        The symbols the program's numbers depend on; :attr:`inputs` holds one array per symbol, to be
        written by the caller before each :meth:`run`.
    program : ProgramSymbols
        The program as expressions of ``inputs``.
    equalities : ndarray of bool
        The rows with ``l = u`` (DAQP's equality sense 5); a run whose rows differ returns ``None``.
    settings : dict
        The solver's settings: DAQP's (engine ``"daqp"``) or ``casadi.conic``'s (engine ``"casadi"``).
    engine : {"daqp", "casadi"}
        Which DAQP runs (module docstring).
    """

    def __init__(self, inputs: list[Any], program: ProgramSymbols, equalities: np.ndarray, settings: dict[str, Any],
                 engine: str = "daqp"):
        import casadi as ca

        p = program
        n, m = int(p.H.size1()), int(p.At.size2())
        self.n, self.m = n, m
        self.engine = engine
        self._one_call = engine == "casadi"
        self.settings = dict(settings)
        eq = ca.DM(np.asarray(equalities, dtype=np.float64))
        bu, bl = ca.vertcat(p.ub, p.u), ca.vertcat(p.lb, p.l)
        flag = (p.check + ca.sum1(ca.if_else(bl > bu, np.nan, 0))
                + ca.sum1(ca.if_else(ca.if_else(p.l == p.u, 1, 0) != eq, np.nan, 0)))
        self._numbers_f = ca.Function("loop_numbers", inputs, [p.H, p.At, p.q, bu, bl, p.r, flag])
        H, At = ca.SX.sym("H", n, n), ca.SX.sym("At", n, m)
        f, sbu, sbl, r = ca.SX.sym("f", n), ca.SX.sym("bu", n + m), ca.SX.sym("bl", n + m), ca.SX.sym("r")
        x, lam = ca.SX.sym("x", n), ca.SX.sym("lam", n + m)
        values, objective, finite = certificate_terms(H, At, f, sbl[n:], sbu[n:], sbl[:n], sbu[:n], x, lam[n:], lam[:n], r)
        ok = finite == 0
        for key in ACCEPTED_KEYS:
            ok = ca.logic_and(ok, values[RESIDUAL_KEYS.index(key)] <= ACCEPT_RTOL)
        self._verdict_f = ca.Function("loop_verdict", [H, At, f, sbu, sbl, r, x, lam],
                                      [ca.vertcat(*values, objective, ok)])
        if engine == "daqp":
            self._solve = _daqp().solve
        elif engine == "casadi":
            self._conic = ca.conic("loop", "daqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
                                   {"error_on_fail": False, **self.settings})
        else:
            raise ValueError(f"unknown engine {engine!r}")
        #: the arrays the inputs are read from
        self.inputs = [np.zeros(int(s.numel())) for s in inputs]
        self.H, self.A = np.zeros((n, n)), np.zeros((m, n))  # A row-major is At column-major
        self.f, self.bu, self.bl = np.zeros(n), np.zeros(n + m), np.zeros(n + m)
        self._r = np.zeros(1)
        # the flag and the verdict are read as Python floats through array.array views of their buffers: a
        # numpy scalar read costs several times more, in the loop
        self._flag_values = array.array("d", [0.0])
        self._flag = np.frombuffer(self._flag_values, dtype=np.float64)
        self._x, self._lam = np.zeros(n), np.zeros(n + m)
        self._verdict_values = array.array("d", [0.0] * (len(RESIDUAL_KEYS) + 2))
        #: the residuals of the last run, its objective and 1.0 (accepted)
        self.verdict = np.frombuffer(self._verdict_values, dtype=np.float64)
        self.sense = np.zeros(n + m, dtype=np.int32)
        self.sense[n:][np.asarray(equalities, dtype=bool)] = 5
        self._outputs = [self.H, self.A, self.f, self.bu, self.bl, self._r, self._flag]
        self._verdict_args = [self.H, self.A, self.f, self.bu, self.bl, self._r, self._x, self._lam]
        self._bind(self._numbers_f, self._verdict_f)
        self.runs = 0
        #: True once the compiled functions are in use
        self.compiled = False
        self._ready: list[tuple[Any, Any, Any]] = []  # the compiled functions, from the background build

    def _bind(self, numbers: Any, verdict: Any, step: Any = None) -> None:
        if self.engine == "daqp":
            self._fn: tuple[Any, ...] = (numbers, verdict)  # the buffers read these functions' memory: keep them
            self._nb, self._numbers = buffered(numbers, self.inputs, self._outputs)
            self._vb, self._verdict = buffered(verdict, self._verdict_args, [self.verdict])
        else:
            step = self._embedded(numbers, verdict) if step is None else step
            self._fn = (numbers, verdict, step)
            self._sb, self._step = buffered(step, self.inputs, [self._x, self._lam, self.verdict] + self._outputs)

    def _embedded(self, numbers: Any, verdict: Any) -> Any:
        """``numbers``, CasADi's DAQP and ``verdict`` as one function of the inputs."""
        import casadi as ca

        n = self.n
        zs = [ca.MX.sym(f"z{i}", a.size) for i, a in enumerate(self.inputs)]
        H, At, f, bu, bl, r, flag = numbers(*zs)
        Hm = ca.reshape(H, n, n)
        # numbers the flag refuses (non-finite, contradictory sides) reach DAQP as a trivial problem: CasADi
        # refuses such inputs with an error, and the flag sends the step to the general path anyway
        ok = flag == 0

        def safe(e: Any, other: Any) -> Any:
            return ca.if_else(ok, e, other)

        m = self.m
        sol = self._conic(h=safe(Hm, ca.DM.eye(n)), g=safe(f, ca.DM.zeros(n)), a=safe(At.T, ca.DM.zeros(m, n)),
                          lbx=safe(bl[:n], -np.inf), ubx=safe(bu[:n], np.inf), lba=safe(bl[n:], -np.inf),
                          uba=safe(bu[n:], np.inf))
        lam = ca.vertcat(sol["lam_x"], sol["lam_a"])
        return ca.Function("loop_step", zs, [sol["x"], lam, verdict(Hm, At, f, bu, bl, r, sol["x"], lam),
                                             H, At, f, bu, bl, r, flag])

    def run(self) -> tuple[np.ndarray, np.ndarray, int | None, dict[str, Any]] | None:
        """Solve at the current :attr:`inputs`: ``(x, lam, exitflag, info)``, or ``None``.

        ``x`` and ``lam`` (DAQP's multipliers: bounds first, then rows) are new arrays; ``exitflag`` and
        ``info`` (``iterations``, ``setup_time``, ``solve_time``) are DAQP's (engine ``"casadi"``: no flag,
        no iteration count, the time of the whole call).  :attr:`verdict` then holds the residuals in
        :data:`~qpcontrol.solution.RESIDUAL_KEYS` order, the objective and 1.0.  ``None`` unless DAQP
        reports optimal (engine ``"daqp"``) and the certificate accepts the point.
        """
        if self._ready:  # the compiled functions arrived from the background build
            self._switch(*self._ready.pop())
        if self._one_call:
            t0 = time.perf_counter()
            try:
                self._step()
            except RuntimeError:  # CasADi refused the step's data: the general path says why
                return None
            t1 = time.perf_counter()
            if self._flag_values[0] != 0.0 or self._verdict_values[-1] != 1.0:  # unusable numbers, or not certified
                return None
            got: tuple[np.ndarray, np.ndarray, int | None, dict[str, Any]] = (
                self._x.copy(), self._lam.copy(), None, {"iterations": None, "setup_time": 0.0, "solve_time": t1 - t0})
        else:
            self._numbers()
            if self._flag_values[0] != 0.0:  # NaN: a number the general path must name, or another sense
                return None
            x, _, exitflag, info = self._solve(self.H, self.f, self.A, self.bu, self.bl, self.sense, **self.settings)
            if exitflag not in _OPTIMAL:
                return None
            lam = info["lam"]
            self._x[:] = x
            self._lam[:] = lam
            self._verdict()
            if self._verdict_values[-1] != 1.0:  # not accepted, or a point or multiplier that is not finite
                return None
            got = (x, lam, exitflag, info)
        self.runs += 1
        if self.runs == JIT_AFTER:
            self._start_compiling()
        return got

    def verdict_values(self) -> list[float]:
        """:attr:`verdict` as a list of floats."""
        return self._verdict_values.tolist()

    def _evaluate(self) -> None:
        if self.engine == "casadi":
            self._step()
        else:
            self._numbers()
            self._verdict()

    def _start_compiling(self) -> None:
        """Queue this loop's functions for compiling (:data:`BUILDS`); :meth:`run` switches to them once ready.

        The compiler runs outside the interpreter lock, so the loop goes on at the interpreted speed meanwhile
        (a control loop never stalls on it).
        """
        BUILDS.submit(self)

    def _build_compiled(self) -> None:
        """In the background thread: the compiled functions (and the one-call step built on them)."""
        numbers, verdict = compiled(self._numbers_f), compiled(self._verdict_f)
        if numbers is not None and verdict is not None:
            step = self._embedded(numbers, verdict) if self.engine == "casadi" else None
            self._ready.append((numbers, verdict, step))

    def _switch(self, numbers: Any, verdict: Any, step: Any) -> None:
        """Use the compiled functions if they reproduce the interpreted outputs exactly at the current inputs."""
        arrays = [self._x, self._lam, self.verdict] + self._outputs
        try:
            self._evaluate()
            want = [a.copy() for a in arrays]
            self._bind(numbers, verdict, step)
            self._evaluate()
            same = all(np.array_equal(a, b, equal_nan=True) for a, b in zip(arrays, want))
        except Exception:  # noqa: BLE001 - CasADi refused this step's data: no comparison, the interpreter stays
            self._bind(self._numbers_f, self._verdict_f)
            return
        if same:
            self.compiled = True
        else:  # never seen; the interpreter stays the definition
            self._bind(self._numbers_f, self._verdict_f)

r"""The loop's step: the program's numbers, one DAQP call and our certificate, on buffers bound once.

Through the general path (:func:`qpcontrol.solvers.solve`) a control step builds
a program record, densifies it, stacks DAQP's sides, certifies the answer and
builds a :class:`~qpcontrol.solution.Solution`: some 60 Python and 35 numpy calls
around a 3.5 us solve.  :class:`DaqpStep` does the same arithmetic as two CasADi
functions around the one DAQP call:

* ``numbers(z)``: the dense ``H`` (:math:`P`), ``A`` (:math:`C`, row-major),
  ``f`` (:math:`q`), DAQP's stacked sides ``bu = (ub, u)``, ``bl = (lb, l)``,
  ``r``, and a flag: NaN if a number is not finite, else 0 unless a side is
  contradictory (``lb > ub``, ``l > u``: 1), a row's equality (``l = u``) differs
  from the ``sense`` the step was built with (2), or a parameter value is beyond the
  lowering's bound (4, ``"huge_values"``);
* ``verdict(H, A, f, bu, bl, r, x, lam)``: the residuals of
  :func:`qpcontrol.solution.residual_terms` (the same definition, on CasADi
  symbols: :mod:`qpcontrol.loop.certificate`), the objective, the forward-error
  estimate where a cheap test proves it (:func:`~qpcontrol.loop.certificate.box_refinement`:
  an active set of bounds, a well-conditioned reduced Hessian, an error within half the tier),
  and whether :func:`~qpcontrol.solution.accepted` would accept the residuals.

Two engines run DAQP between them.  ``"daqp"`` calls the ``daqp`` package's
solver directly on the bound buffers (its exit flag and iteration count are
reported).  ``"casadi"`` (the backend ``casadi:daqp``) calls the DAQP that CasADi
bundles, as a ``casadi.conic`` inside one CasADi function with ``numbers`` and
``verdict``: the whole step is one call; CasADi does not report the status of a
solver called inside a function, so our certificate alone decides.

:meth:`DaqpStep.run` returns the answer only when DAQP says optimal (engine
``"daqp"``) and our certificate accepts it; anything else returns the reason
(``"not_finite"``, ``"contradictory_sides"``, ``"equality_rows"``, ``"huge_values"``, ``"infeasible"``, ``"max_iter"``,
``"residual"``, ...), and the
caller takes the general path, which solves again and reports what happened.
"""

from __future__ import annotations

import array
import inspect
import time
from typing import Any

import numpy as np

from .._casadi_buffer import buffered
from ..parametric import DenseSymbols
from ..solution import ACCEPTED_KEYS, RESIDUAL_KEYS
from ..solvers.daqp_ import EXIT
from ..tolerances import ACCEPT_RTOL, Tolerance
from .certificate import box_refinement, certificate_terms

__all__ = ["DaqpStep", "OBJECTIVE", "ESTIMATE", "SURE"]

#: where :attr:`DaqpStep.verdict` holds the objective, the forward-error estimate and whether it is proved
OBJECTIVE, ESTIMATE, SURE = len(RESIDUAL_KEYS), len(RESIDUAL_KEYS) + 1, len(RESIDUAL_KEYS) + 2

#: the reasons of the numbers' flag (NaN: ``"not_finite"``)
_REFUSED = {1.0: "contradictory_sides", 2.0: "equality_rows", 3.0: "contradictory_sides",
            **{4.0 + k: "huge_values" for k in range(4)}}
#: ``_on_bytes(a.tobytes())``: a read-only float64 copy of ``a`` (faster than copy + setflags; no object for the GC)
_on_bytes = np.frombuffer
#: DAQP's exit flags of an optimum
_OPTIMAL = frozenset(flag for flag, status in EXIT.items() if status == "optimal")


class DaqpStep:
    """One family of dense programs (fixed sizes and equality rows) solved by DAQP (module docstring).

    Parameters
    ----------
    z_sym : casadi.SX
        The symbol the numbers depend on (the first entries of :attr:`z`).
    size : int
        The length of :attr:`z`, the array the numbers are read from (write it, then :meth:`run`); entries
        after those of ``z_sym`` are the caller's.
    program : DenseSymbols
        The program as expressions of ``z_sym``.
    equalities : ndarray of bool
        The rows with ``l = u`` (DAQP's equality sense 5); a run whose rows differ declines (``"equality_rows"``).
    settings : dict
        DAQP's settings (engine ``"daqp"``) or ``casadi.conic``'s (engine ``"casadi"``).
    engine : {"daqp", "casadi"}
    tier : Tolerance
        The solver's tolerance tier (:func:`~qpcontrol.solvers.solver_tolerance`), which the forward error
        of an accepted point must keep (:func:`~qpcontrol.solution.within_tier`).
    """

    def __init__(self, z_sym: Any, program: DenseSymbols, equalities: np.ndarray, settings: dict[str, Any],
                 engine: str, size: int, tier: Tolerance):
        import casadi as ca

        p = program
        n, m = int(p.H.size1()), int(p.At.size2())
        self.n, self.m, self.engine = n, m, engine
        self.settings = dict(settings)
        eq = ca.DM(np.asarray(equalities, dtype=np.float64))
        bu, bl = ca.vertcat(p.ub, p.u), ca.vertcat(p.lb, p.l)
        # NaN: a number is not finite; else 1 if a side is contradictory, + 2 if the equality rows differ
        flag = (p.check + ca.if_else(ca.sum1(ca.if_else(bl > bu, 1, 0)) > 0, 1, 0)
                + ca.if_else(ca.sum1(ca.if_else(ca.if_else(p.l == p.u, 1, 0) != eq, 1, 0)) > 0, 2, 0))
        self.numbers_f = ca.Function("loop_numbers", [z_sym], [p.H, p.At, p.q, bu, bl, p.r, flag])
        H, At = ca.SX.sym("H", n, n), ca.SX.sym("At", n, m)
        f, sbu, sbl, r = ca.SX.sym("f", n), ca.SX.sym("bu", n + m), ca.SX.sym("bl", n + m), ca.SX.sym("r")
        x, lam = ca.SX.sym("x", n), ca.SX.sym("lam", n + m)
        values, objective, finite = certificate_terms(H, At, f, sbl[n:], sbu[n:], sbl[:n], sbu[:n], x, lam[n:], lam[:n], r)
        ok = finite == 0
        for key in ACCEPTED_KEYS:
            ok = ca.logic_and(ok, values[RESIDUAL_KEYS.index(key)] <= ACCEPT_RTOL)
        estimate, sure = box_refinement(H, At, f, sbl[n:], sbu[n:], sbl[:n], sbu[:n], x, lam[n:], lam[:n],
                                        tier.atol, tier.rtol)
        # common subexpressions merged (the certificate and the refinement share products): 15 % fewer instructions
        self.verdict_f = ca.Function("loop_verdict", [H, At, f, sbu, sbl, r, x, lam],
                                     [ca.vertcat(*values, objective, estimate, sure, ok)], {"cse": True})
        if engine == "daqp":
            import daqp

            self._solve = daqp.solve
        else:  # "casadi" (control.ENGINES names the two)
            self._conic = ca.conic("loop", "daqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(m, n)},
                                   {"error_on_fail": False, **self.settings})
        #: the parameter vector the numbers are read from (its first ``z_sym.numel()`` entries)
        self.z = np.zeros(size)
        self._zin = self.z[:int(z_sym.numel())]
        self.H, self.A = np.zeros((n, n)), np.zeros((m, n))  # A row-major is At column-major
        self.f, self.bu, self.bl = np.zeros(n), np.zeros(n + m), np.zeros(n + m)
        self._r = np.zeros(1)
        # the flag and the verdict are read as Python floats through array.array views of their buffers: a
        # numpy scalar read costs several times more, in the loop
        self._flag_values = array.array("d", [0.0])
        self._flag = np.frombuffer(self._flag_values, dtype=np.float64)
        self._x, self._lam = np.zeros(n), np.zeros(n + m)
        self._verdict_values = array.array("d", [0.0] * (len(RESIDUAL_KEYS) + 4))
        #: the residuals of the last run (:data:`~qpcontrol.solution.RESIDUAL_KEYS` order), its objective, the
        #: forward-error estimate, 1.0 if that estimate is proved (:func:`~.certificate.box_refinement`), 1.0 if accepted
        self.verdict = np.frombuffer(self._verdict_values, dtype=np.float64)
        #: the same numbers as an ``array.array`` (read as Python floats)
        self.verdict_values = self._verdict_values
        self.sense = np.zeros(n + m, dtype=np.int32)
        self.sense[n:][np.asarray(equalities, dtype=bool)] = 5
        self._outputs = [self.H, self.A, self.f, self.bu, self.bl, self._r, self._flag]
        if engine == "daqp":  # daqp.solve's arguments, the settings passed by position (keywords cost 1 us a call)
            self._args = (self.H, self.f, self.A, self.bu, self.bl, self.sense, *_positional(self._solve, self.settings))
        self._verdict_args = [self.H, self.A, self.f, self.bu, self.bl, self._r, self._x, self._lam]
        self.bind(self.numbers_f, self.verdict_f)

    def bind(self, numbers: Any, verdict: Any) -> None:
        """Run with these ``numbers`` and ``verdict`` functions (the interpreted ones, or their compiled twins)."""
        if self.engine == "daqp":
            self._fn: tuple[Any, ...] = (numbers, verdict)  # the buffers read these functions' memory: keep them
            self._nb, self._numbers = buffered(numbers, [self._zin], self._outputs)
            self._vb, self._verdict = buffered(verdict, self._verdict_args, [self.verdict])
        else:
            step = self._embedded(numbers, verdict)
            self._fn = (numbers, verdict, step)
            self._sb, self._step = buffered(step, [self._zin], [self._x, self._lam, self.verdict] + self._outputs)

    def _embedded(self, numbers: Any, verdict: Any) -> Any:
        """``numbers``, CasADi's DAQP and ``verdict`` as one function of ``z``."""
        import casadi as ca

        n, m = self.n, self.m
        z = ca.MX.sym("z", self._zin.size)
        H, At, f, bu, bl, r, flag = numbers(z)
        Hm = ca.reshape(H, n, n)
        # numbers the flag refuses (non-finite, contradictory sides) reach DAQP as a trivial problem: CasADi
        # refuses such inputs with an error, and the flag sends the step to the general path anyway
        ok = flag == 0

        def safe(e: Any, other: Any) -> Any:
            return ca.if_else(ok, e, other)

        sol = self._conic(h=safe(Hm, ca.DM.eye(n)), g=safe(f, ca.DM.zeros(n)), a=safe(At.T, ca.DM.zeros(m, n)),
                          lbx=safe(bl[:n], -np.inf), ubx=safe(bu[:n], np.inf), lba=safe(bl[n:], -np.inf),
                          uba=safe(bu[n:], np.inf))
        lam = ca.vertcat(sol["lam_x"], sol["lam_a"])
        return ca.Function("loop_step", [z], [sol["x"], lam, verdict(Hm, At, f, bu, bl, r, sol["x"], lam),
                                              H, At, f, bu, bl, r, flag])

    def run(self) -> tuple[np.ndarray, np.ndarray, int | None, int | None, float] | str:
        """Solve at :attr:`z`: ``(x, lam, exitflag, iterations, solve_time)``, or the reason it declines.

        ``x`` and ``lam`` (DAQP's multipliers: bounds first, then rows) are new read-only arrays; engine
        ``"casadi"`` reports no exit flag and no iteration count.  :attr:`verdict` then holds the
        residuals, the objective and 1.0.
        """
        if self.engine == "casadi":
            t0 = time.perf_counter()
            try:
                self._step()
            except RuntimeError:  # CasADi refused the step's data: the general path says why
                return "casadi_error"
            t1 = time.perf_counter()
            if self._flag_values[0] != 0.0:
                return _REFUSED.get(self._flag_values[0], "not_finite")
            if self._verdict_values[-1] != 1.0:
                return "residual"
            return _on_bytes(self._x.tobytes()), _on_bytes(self._lam.tobytes()), None, None, t1 - t0
        self._numbers()
        flag = self._flag_values[0]
        if flag != 0.0:  # numbers the general path must name, or another equality pattern
            return _REFUSED.get(flag, "not_finite")
        t0 = time.perf_counter()
        x, _, exitflag, info = self._solve(*self._args)
        t1 = time.perf_counter()
        if exitflag not in _OPTIMAL:
            return EXIT.get(int(exitflag), "failed")
        self._x[...] = x  # (`[...] =` takes half the time of `[:] =` on a small array)
        self._lam[...] = info["lam"]
        self._verdict()
        if self._verdict_values[-1] != 1.0:  # not accepted, or a point or multiplier that is not finite
            return "residual"
        # read-only copies on bytes, not DAQP's arrays: each of those keeps a chain of four objects of its Cython
        # wrapper alive (memoryview, slice, managed buffer), which the cyclic GC would walk in every answer kept
        return _on_bytes(self._x.tobytes()), _on_bytes(self._lam.tobytes()), exitflag, info["iterations"], t1 - t0

    def evaluate(self) -> list[np.ndarray]:
        """Copies of every output of the bound functions at :attr:`z` (the comparison of a compiled twin)."""
        if self.engine == "casadi":
            self._step()
        else:
            self._numbers()
            self._verdict()
        return [a.copy() for a in [self._x, self._lam, self.verdict] + self._outputs]


def _positional(solve: Any, settings: dict[str, Any]) -> tuple[Any, ...]:
    """``settings`` as ``solve``'s positional arguments after ``sense``: each named one, the defaults between.

    The same call as ``solve(H, f, A, bu, bl, sense, **settings)``: the defaults are the signature's own
    objects, and a name the signature does not have (refused by the general path's check first) is an error.
    """
    params = list(inspect.signature(solve).parameters.values())
    names = [p.name for p in params]
    start = names.index("sense") + 1
    unknown = set(settings) - set(names[start:])
    if unknown:
        raise ValueError(f"daqp.solve has no setting {sorted(unknown)}")
    last = max((names.index(k) for k in settings), default=start - 1)
    return tuple(settings.get(p.name, p.default) for p in params[start:last + 1])

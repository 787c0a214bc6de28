r"""The loop's strict-priority step on its common structure in two CasADi calls around one DAQP call.

For a :class:`~qpcontrol.laws.ik.hierarchical_loop.HierarchicalLoop` whose levels are equality tasks with
their default metric (no soft rows, no level joint box) under the hard ``limits``, a step is

1. one SX call, :class:`SxPrepare`, from the loop's value arrays (``J<k>``, ``target<k>``, ``q``, ``h``,
   bound in place) to everything DAQP reads: each task's rows rotated to equal norms
   (:func:`~qpcontrol.laws.ik._hier_rot_sx.rotate_rows`, with limits) or as given (without), their sides,
   the hard box :math:`\max(\dot q_{\min}, (q_{\min} - q)/\Delta t) \le \dot q \le
   \min(\dot q_{\max}, (q_{\max} - q)/\Delta t)` and :math:`f = -Wh`, written straight into the
   :class:`~qpcontrol.laws.ik._hier_daqp.DaqpHierarchy` arrays; with flags: every value finite, the box
   with an interior (:math:`lo < hi` on every joint);
2. ``daqp.solve`` of the whole hierarchy;
3. one SX call, :class:`~qpcontrol.laws.ik._hier_cert_sx.SxCertificate`, the certificate's verdict and
   the outcomes' numbers; where it does not certify, the exact numpy
   :func:`~qpcontrol.laws.ik._hier_daqp.certify` decides.

Anything else — a non-finite value (the loop restores the previous values and raises), a box without
interior (an empty box, a fixed joint), a DAQP exit flag other than solved, a point neither certificate
accepts — is answered by the loop's general route (:func:`~qpcontrol.laws.ik._hier_daqp.daqp_solution`:
the retry at ``RHO_RETRY``, the tasks unrotated, then the cascade), which is unchanged: this module only
answers first where it can prove the answer.
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from ._hier_daqp import PATH, RHO_SOFT, DaqpHierarchy, LevelData, certify, equal_norm_rows
from ._hier_rot_sx import rotate_rows
from ._hier_sxfn import BoundSx
from ._hier_types import HierarchicalSolution, LevelOutcome, record

__all__ = ["SxPrepare", "FastStep", "NONFINITE", "READY", "GENERAL"]

F64 = NDArray[np.float64]

#: :meth:`FastStep.prepare`'s answers: a value is not finite / DAQP's arrays are ready / the general route answers
NONFINITE, READY, GENERAL = 0, 1, 2


class SxPrepare(BoundSx):
    """Step 1 of the module docstring for ``values`` (the loop's arrays) and ``plan`` (DAQP's), built once.

    ``box``: ``(dq_min, dq_max, q_min, q_max, dt)`` (``dt`` NaN: no position limits), ``None`` without limits.
    """

    def __init__(self, plan: DaqpHierarchy, values: dict[str, F64], nlev: int, box: tuple[F64, ...] | None):
        import casadi as ca

        n, ms = plan.n, plan.ms
        Wi = None if plan.winv is None else ca.DM(np.asarray(plan.winv, dtype=np.float64))
        ins, args, outs, dst, spread = [], [], [], [], []
        self.python: list[tuple[int, int, int]] = []  # (level, first row, last row) of tasks of four rows or more
        for k, (r0, r1, _) in enumerate(plan.slices[:nlev]):
            # a row-major (d, n) array bound to a buffer is the column-major (n, d) matrix J'
            Jt, y = ca.SX.sym(f"Jt{k}", n, r1 - r0), ca.SX.sym(f"y{k}", r1 - r0)
            ins += [Jt, y]
            args += [values[f"J{k}"], values[f"target{k}"]]
            Bt, b, gap = rotate_rows(Jt, y, Wi) if plan.boxed else (Jt, y, None)
            if gap is not None:
                spread.append(gap)
                self.python.append((k, r0, r1))
            outs += [Bt, b, b]
            dst += [plan.A[r0:r1], plan.bupper[ms + r0:ms + r1], plan.blower[ms + r0:ms + r1]]
        h = ca.SX.sym("h", n)
        ins.append(h)
        args.append(values["h"])
        outs.append(-(ca.DM(np.asarray(plan.W, dtype=np.float64)) @ h))
        dst.append(plan.f)
        strict: Any = ca.SX(1)
        if box is not None:
            dmin, dmax, qmin, qmax, dt = box
            lo, hi = ca.SX(ca.DM(dmin)), ca.SX(ca.DM(dmax))
            if not np.isnan(dt):
                q = ca.SX.sym("q", n)
                ins.append(q)
                args.append(values["q"])
                lo, hi = ca.fmax(lo, (ca.DM(qmin) - q) / float(dt)), ca.fmin(hi, (ca.DM(qmax) - q) / float(dt))
            outs += [lo, hi]
            dst += [plan.blower[:n], plan.bupper[:n]]
            strict = ca.mmin(ca.if_else(lo < hi, 1.0, 0.0))  # a box with an interior on every joint
        finite: Any = ca.SX(1)
        for v in ins:  # NaN and +-inf fail fabs(v) < inf
            finite = finite * ca.mmin(ca.if_else(ca.fabs(v) < ca.inf, 1.0, 0.0))
        #: [finite, box with interior, then per task of four rows or more: > 0 where equal_norm_rows must rotate it]
        self.flags = np.zeros(2 + len(spread))
        outs.append(ca.vertcat(finite, strict, *spread))
        dst.append(self.flags)
        self._fn = ca.Function("hier_prepare", ins, [ca.densify(o) for o in outs])
        self._plan, self._values = plan, values
        self._args, self._outs = args, dst
        self.bind(self._fn)

    def run(self) -> int:
        """Evaluate on the bound arrays: :data:`NONFINITE`, :data:`READY` or :data:`GENERAL`."""
        self._run()
        fl = self.flags
        if fl[0] != 1.0:
            return NONFINITE
        if fl[1] != 1.0:
            return GENERAL
        for j, (k, r0, r1) in enumerate(self.python):
            if fl[2 + j] > 0.0:  # rows of unequal norms: the data-dependent rotation, in Python
                plan, ms = self._plan, self._plan.ms
                B, c = equal_norm_rows(self._values[f"J{k}"], self._values[f"target{k}"], plan.winv)
                plan.A[r0:r1] = B
                plan.bupper[ms + r0:ms + r1] = c
                plan.blower[ms + r0:ms + r1] = c
        return READY


class FastStep:
    """Steps 1–3 of the module docstring on the loop's arrays; :meth:`solve` answers or says ``None``."""

    def __init__(self, plan: DaqpHierarchy, prep: SxPrepare, sx: Any, data: Sequence[LevelData],
                 settings: dict[str, Any], tol: float, rcond: float):
        self.plan, self.prep, self.sx, self.data = plan, prep, sx, list(data)
        self.tol, self.rcond = tol, rcond
        self.kw = {"rho_soft": RHO_SOFT, "eps_prox": 0.0, **settings}
        n = plan.n
        if plan.boxed:
            self.lo, self.hi = plan.blower[:n], plan.bupper[:n]
        else:
            self.lo, self.hi = np.full(n, -np.inf), np.full(n, np.inf)
        self.names = [d.name for d in data]
        ends = np.cumsum([0, *(d.A.shape[0] for d in data)])
        self.cuts = [(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])]
        self.nres = int(ends[-1])
        self.W = plan.W

    def prepare(self) -> int:
        """Step 1: :data:`NONFINITE`, :data:`READY` (DAQP's arrays filled) or :data:`GENERAL`."""
        return self.prep.run()

    def solve(self) -> HierarchicalSolution | None:
        """Steps 2–3 after :meth:`prepare` said :data:`READY`: the certified answer, or ``None``."""
        import daqp

        plan, sx = self.plan, self.sx
        x, _, flag, info = daqp.solve(plan.W, plan.f, plan.A, plan.bupper, plan.blower, plan.sense,
                                      break_points=plan.bp, **self.kw)
        if flag != 1 and flag != 2:
            return None
        sx.x[:] = x
        if sx.evaluate_bound():
            fr = sx.freedoms()
            ranks = tuple(sx.ranks)
        else:  # the exact certificate on the point put back on the box
            cert = certify(sx.xc.copy(), self.data, self.lo, self.hi, self.W, sx.h, self.tol, self.rcond)
            if not cert.ok:
                return None
            fr, ranks = [*cert.freedom, cert.final_freedom], cert.ranks
        dq = sx.xc.copy()
        dq.setflags(write=False)
        num = sx.numbers.copy()
        objs = num[self.nres:].tolist()
        levels = []
        for k, (name, (a, b)) in enumerate(zip(self.names, self.cuts)):
            nz = fr[k]
            levels.append(record(LevelOutcome, name=name, status="optimal" if nz else "no_freedom",
                                 objective=objs[k], error=num[a:b], slack=None, freedom=nz,
                                 solver="daqp" if nz else "", iterations=None))
        nz = fr[-1]
        final = record(LevelOutcome, name="final", status="optimal" if nz else "no_freedom", objective=objs[-1],
                       error=None, slack=None, freedom=nz, solver="daqp", iterations=int(info["iterations"]))
        return record(HierarchicalSolution, dq=dq, levels=tuple(levels), final=final, ranks=ranks, path=PATH)

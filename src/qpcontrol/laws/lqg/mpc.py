r"""Receding-horizon control (MPC) of a constrained LQ problem: one QP built once, updated and re-solved per step.

At closed-loop step :math:`k = 0, 1, \dots` the controller solves the constrained LQ problem of
:mod:`qpcontrol.laws.lqg.qp` over the window of stages :math:`k \dots k+N-1` (horizon :math:`N`)

.. math::
    \min \sum_{t=k}^{k+N} \left(x_t^\top R_t x_t - 2 r_t^\top x_t\right) + \sum_{t=k}^{k+N-1} u_t^\top H_t u_t
    \quad\text{s.t.}\quad x_{t+1} = A_t x_t + a_t + B_t u_t,\ x_k = \hat x_k,\ \text{limits},

whose last cost :math:`R_{k+N}, r_{k+N}` acts as terminal cost (the problem's own :math:`R_T, r_T`
when the window ends at :math:`T`), applies the first input :math:`u_k`, and moves the plant
:math:`\hat x_{k+1} = A_k \hat x_k + a_k + B_k u_k` (the nominal model, noise-free).  The terminal
set of the limits applies to the last state of every window (the usual MPC terminal set).  The
QP is built once with :math:`\hat x_k` and every window datum that changes with :math:`k` as
parameters, then updated in place and warm-started.  With a full horizon and inactive limits
the first input is the Riccati policy's (eq. 24).  None of this is in the seed notes (section 2
has no limits).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..._validation import as_vector
from ...exceptions import InfeasibleProblem, InputError, SolveError, SolverFailed, UnboundedProblem
from ...solution import Solution, Status
from ...solvers import get_solver
from ._checks import as_count
from .limits import LQLimits, StageLimits
from .problem import LQProblem
from .qp import lq_qp

__all__ = ["mpc", "MPCResult"]

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class MPCResult:
    """A closed-loop MPC run.

    Attributes
    ----------
    x : ndarray (k+1, n)
        The states reached, ``x[0] = x0``; ``k`` is the number of steps applied.
    u : ndarray (k, m)
        The inputs applied.
    status : tuple of Status
        The status of every attempted solve (one more than ``k`` if the run stopped at a failure).
    times : ndarray
        Wall time of every attempted step in seconds: parameter update + solve (the first includes
        the solver's setup; the QP's construction is ``build_time``).
    setup_times, solve_times : ndarray
        The solver's own setup and solve times per attempted step.
    iterations : tuple
        The solver's iteration counts (``None`` where it reports none).
    slack : ndarray (k,)
        Largest slack of each applied plan (0 without soft limits).
    violation : ndarray (k+1,)
        Largest violation of the state box by each state reached (hard limits: 0 up to round-off).
    build_time : float
        Seconds to build the QP (once).
    solver : str
    horizon : int
    failed_step : int or None
        The step whose solve failed (``on_failure="stop"``), else ``None``.
    message : str
        Why the run stopped, if it did.
    parametric : tuple of str
        The window data that changed with the step and were updated as parameters.
    """

    x: F64
    u: F64
    status: tuple[Status, ...]
    times: F64
    setup_times: F64
    solve_times: F64
    iterations: tuple[Any, ...]
    slack: F64
    violation: F64
    build_time: float
    solver: str
    horizon: int
    failed_step: int | None = None
    message: str = ""
    parametric: tuple[str, ...] = field(default=())

    @property
    def completed(self) -> int:
        """Number of steps applied."""
        return int(self.u.shape[0])

    @property
    def ok(self) -> bool:
        """True if every requested step was solved to a verified optimum."""
        return self.failed_step is None


def _varies(arr: np.ndarray, used: int) -> bool:
    """True if ``arr[0:used]`` is not one repeated value (then the windows differ from step to step)."""
    seg = arr[:used]
    return bool(np.any(seg != seg[:1]))


def _window_data(problem: LQProblem, lim: StageLimits | None, k: int, N: int) -> dict[str, np.ndarray]:
    s, e = k, k + N
    out = {"A": problem.A[s:e], "B": problem.B[s:e], "a": problem.a[s:e], "H": problem.H[s:e],
           "R": problem.R[s:e + 1], "r": problem.r[s:e + 1].ravel()}
    if lim is not None:
        w = lim.window(k, N)
        out.update({"u_min": w.u_lo, "u_max": w.u_hi, "x_min": w.x_lo, "x_max": w.x_hi, "E": w.E, "F": w.F,
                    "f": w.f})
    return out


def _parametric(problem: LQProblem, lim: StageLimits | None, steps: int, N: int) -> frozenset[str]:
    """The window data that change with the step; bounds must keep their finite/infinite pattern."""
    if steps == 1:
        return frozenset()
    stage_used, state_used = steps + N - 1, steps + N
    arrays: dict[str, tuple[np.ndarray, int]] = {
        "A": (problem.A, stage_used), "B": (problem.B, stage_used), "a": (problem.a, stage_used),
        "H": (problem.H, stage_used), "R": (problem.R, state_used), "r": (problem.r, state_used)}
    if lim is not None:
        arrays.update({"u_min": (lim.u_lo, stage_used), "u_max": (lim.u_hi, stage_used),
                       "x_min": (lim.x_lo, state_used), "x_max": (lim.x_hi, state_used),
                       "E": (lim.E, stage_used), "F": (lim.F, stage_used), "f": (lim.f, stage_used)})
    out = set()
    for name, (arr, used) in arrays.items():
        if not _varies(arr, used):
            continue
        out.add(name)
        if name in ("u_min", "u_max", "x_min", "x_max"):
            L = N if name.startswith("u") else N + 1
            pattern = np.isfinite(arr[:L])
            for k in range(1, steps):
                if not np.array_equal(np.isfinite(arr[k:k + L]), pattern):
                    raise InputError(f"`limits.{name}` changes which entries are bounded between the window of "
                                     f"step 0 and that of step {k}: time-varying limits must keep their "
                                     "finite/infinite pattern over the MPC windows")
    return frozenset(out)


def _diagonal(problem: LQProblem, parametric: frozenset[str], steps: int, N: int) -> frozenset[str]:
    """The parametric weights that are diagonal at every stage the windows use (updated as their diagonals)."""
    out = set()
    for name, arr, used in (("R", problem.R, steps + N), ("H", problem.H, steps + N - 1)):
        if name in parametric:
            seg = arr[:used]
            if np.array_equal(seg, np.diagonal(seg, axis1=1, axis2=2)[:, :, None] * np.eye(seg.shape[1])):
                out.add(name)
    return frozenset(out)


def _violation(lim: StageLimits | None, x: np.ndarray, t: int) -> float:
    if lim is None:
        return 0.0
    v = np.maximum(np.maximum(lim.x_lo[t] - x, x - lim.x_hi[t]), 0.0)
    return float(np.max(v, initial=0.0))


def _explain(problem: LQProblem, lim: StageLimits | None, k: int, N: int, xk: np.ndarray, layout: str,
             solver: str, sol: Solution, options: dict[str, Any]) -> str:
    """Why step ``k`` failed, in the user's terms (a second solve only for an infeasible terminal set)."""
    head = f"MPC step {k}: the window QP (stages {k}..{k + N - 1}) ended with status {sol.status.value!r}"
    if sol.status != Status.INFEASIBLE or lim is None:
        return f"{head}; {sol.message}"
    if not lim.soft:
        bad = np.flatnonzero((xk < lim.x_lo[k]) | (xk > lim.x_hi[k]))
        if bad.size:
            i = int(bad[0])
            return (f"{head}: the state x[{k}] violates the hard state limits (x[{k}][{i}] = {xk[i]:.6g} outside "
                    f"[{lim.x_lo[k, i]:.6g}, {lim.x_hi[k, i]:.6g}]): infeasible start state")
    has_terminal = lim.terminal is not None or np.isfinite(lim.term_lo).any() or np.isfinite(lim.term_hi).any()
    if has_terminal:
        w = lim.window(k, N)
        free = StageLimits(w.u_lo, w.u_hi, w.x_lo, w.x_hi, w.E, w.F, w.f, np.full_like(w.term_lo, -np.inf),
                           np.full_like(w.term_hi, np.inf), None, w.soft_l1, w.soft_l2)
        win = _window_problem(problem, k, N)
        check = lq_qp(win, xk, layout, free).solve(solver, **options)
        if check.is_optimal:
            return f"{head}: the terminal set cannot be reached from x[{k}] within {N} steps under the limits"
    return (f"{head}: no input sequence within the limits keeps the state within its limits over the horizon "
            f"from x[{k}] (infeasible start state)")


def _window_problem(problem: LQProblem, k: int, N: int) -> LQProblem:
    d = _window_data(problem, None, k, N)
    return LQProblem(d["A"], d["a"], d["B"], d["R"], problem.r[k:k + N + 1], d["H"], T=N)


#: HPIPM's mode for the windows of a receding-horizon loop, tried first (see :func:`mpc`)
WINDOW_HPIPM = {"hpipm": {"mode": "speed"}}


def _fast_settings(solver: str, options: dict[str, Any]) -> dict[str, Any] | None:
    """The settings of a window's first attempt: HPIPM in ``speed`` mode unless the caller chose a mode."""
    if solver != "casadi:hpipm" or "mode" in (options.get("hpipm") or {}):
        return None
    return {**options, "hpipm": {**(options.get("hpipm") or {}), **WINDOW_HPIPM["hpipm"]}}


def mpc(problem: LQProblem, x0: ArrayLike, steps: int, limits: LQLimits | None = None, *, solver: str = "osqp",
        horizon: int | None = None, layout: str = "stagewise", on_failure: str = "raise",
        **options: Any) -> MPCResult:
    r"""Closed-loop receding-horizon control of ``problem`` from ``x0`` for ``steps`` steps (module docstring).

    Parameters
    ----------
    problem : LQProblem
        Dynamics and costs over ``T >= steps + horizon - 1`` stages: the windows slide over its data.
    x0 : array_like (n,)
        Start state.
    steps : int
        Number of closed-loop steps (inputs applied).
    limits : LQLimits, optional
        Limits over the problem's whole time axis (per-stage rows are read per window); the terminal
        set applies to the last state of every window.
    solver : str
        Any backend of :func:`qpcontrol.available_solvers` with the capabilities the limits need.
    horizon : int, optional
        Window length :math:`N`; default ``T - steps + 1`` (the longest the data allow).
    layout : {"stagewise", "blocked"}
        Variable order of the QP (see :func:`~qpcontrol.laws.lqg.build_lq_qp`).
    on_failure : {"raise", "stop"}
        A step whose solve is not a verified optimum is never applied.  ``raise`` (default) raises
        the matching :class:`~qpcontrol.exceptions.SolveError` naming the step, its status and why,
        with the partial run as the exception's ``result``; ``stop`` returns the partial run with
        ``failed_step`` and ``message`` set.
    **options
        Solver settings passed to every :meth:`qpcontrol.QP.solve`.

    Returns
    -------
    MPCResult

    Raises
    ------
    InfeasibleProblem
        A window QP has no feasible point (an infeasible start state or an unreachable terminal
        set, named in the message), with ``on_failure="raise"``.
    SolverFailed, UnboundedProblem
        Any other failed step, with ``on_failure="raise"``.
    InputError, DimensionError
        On bad arguments (before anything is built or solved).
    SolverNotAvailable
        For an unknown or uninstalled solver (before anything is built).

    Notes
    -----
    Why raise by default: a run that silently ends early looks like a short successful run; the
    exception carries the partial run (``exc.result``) for callers that want the trajectory up
    to the failure, and ``on_failure="stop"`` returns it instead.

    With ``solver="casadi:hpipm"`` the limits reach HPIPM as real bounds (variable bounds in the
    stage-wise layout); CasADi's interface boxes every other variable at a stand-in ``±inf``, which
    the adapter sets from the program's own magnitudes (see
    :func:`qpcontrol.solvers.casadi_conic.hpipm_scaling`), so that HPIPM stops by its own test at
    tight tolerances (11-16 iterations on the chain benchmark).  A stand-in that binds is moved out
    and the window solved again.  Unless the caller sets HPIPM's ``mode``, each window is solved in
    HPIPM's ``speed`` mode first (every answer is certified by our residuals like any other) and,
    only if that is not a verified optimum, again at the registry's ``robust`` mode: on the chain
    benchmark (horizon 50) ``speed`` took 11-18 iterations where ``robust`` took 11-30, a step
    1.85-2.0 times the numpy Riccati + rollout against 2.2-2.3 times, with the same inputs (5.8e-13
    from DAQP's).  A window solved twice reports both attempts' times and iterations.  See
    docs/benchmarks.md.
    """
    if not isinstance(problem, LQProblem):
        raise InputError(f"mpc() takes an LQProblem; got {type(problem).__name__}")
    if limits is not None and not isinstance(limits, LQLimits):
        raise InputError(f"`limits` must be an LQLimits; got {type(limits).__name__}")
    if on_failure not in ("raise", "stop"):
        raise InputError(f"`on_failure` must be 'raise' or 'stop'; got {on_failure!r}")
    T, n, m = problem.T, problem.n, problem.m
    steps = as_count(steps, "steps")
    if steps > T:
        raise InputError(f"`steps` = {steps} exceeds the problem's horizon T = {T}")
    N = T - steps + 1 if horizon is None else as_count(horizon, "horizon")
    if steps + N - 1 > T:
        raise InputError(f"`steps` + `horizon` - 1 = {steps + N - 1} exceeds the problem's horizon T = {T}: the "
                         f"last window (stages {steps - 1}..{steps + N - 2}) needs data the problem does not have")
    xk = as_vector(x0, "x0", n)
    get_solver(solver)
    lim = limits.resolve(T, n, m) if limits is not None else None
    parametric = _parametric(problem, lim, steps, N)
    diagonal = _diagonal(problem, parametric, steps, N)
    t0 = time.perf_counter()
    qp = lq_qp(_window_problem(problem, 0, N), xk, layout, None if lim is None else lim.window(0, N), parametric,
               diagonal)
    build_time = time.perf_counter() - t0
    u_var, slack = qp.variables["u"], qp.variables.get("slack")
    fast = _fast_settings(solver, options)
    xs, us = [xk], []
    statuses: list[Status] = []
    times, setups, solves, iters, slacks = [], [], [], [], []
    violations = [_violation(lim, xk, 0)]
    failed, message, failure = None, "", None
    for k in range(steps):
        t_step = time.perf_counter()
        if k:
            values = _window_data(problem, lim, k, N)
            updates = {name: values[name] for name in parametric}
            for name in ("u_min", "u_max", "x_min", "x_max"):
                if name in updates:
                    flat = updates[name].ravel()
                    updates[name] = flat[np.isfinite(flat)]
            for name in diagonal:  # a diagonal stage-wise weight is the parameter of its diagonals
                updates[name] = np.diagonal(updates[name], axis1=1, axis2=2)
            qp.update(x0=xk, **updates)
        sol = qp.solve(solver, **fast) if fast is not None else qp.solve(solver, **options)
        spent = (sol.setup_time, sol.solve_time, sol.iterations or 0)
        if fast is not None and not sol.is_optimal and sol.status not in (Status.INFEASIBLE, Status.UNBOUNDED):
            sol = qp.solve(solver, **options)  # the window again at the caller's (robust) settings
            spent = (spent[0] + sol.setup_time, spent[1] + sol.solve_time, spent[2] + (sol.iterations or 0))
        times.append(time.perf_counter() - t_step)
        statuses.append(sol.status)
        setups.append(spent[0])  # both attempts' when the window was solved twice
        solves.append(spent[1])
        iters.append(spent[2] if sol.iterations is not None else None)
        if not sol.is_optimal:
            failed = k
            message = _explain(problem, lim, k, N, xk, layout, solver, sol, options)
            failure = sol
            break
        uk = np.asarray(sol[u_var][0], dtype=np.float64)
        slacks.append(float(np.max(sol[slack], initial=0.0)) if slack is not None else 0.0)
        xk = problem.A[k] @ xk + problem.a[k] + problem.B[k] @ uk
        us.append(uk)
        xs.append(xk)
        violations.append(_violation(lim, xk, k + 1))
    result = MPCResult(
        x=np.array(xs), u=np.array(us).reshape(len(us), m), status=tuple(statuses), times=np.array(times),
        setup_times=np.array(setups), solve_times=np.array(solves), iterations=tuple(iters),
        slack=np.array(slacks), violation=np.array(violations), build_time=build_time, solver=solver, horizon=N,
        failed_step=failed, message=message, parametric=tuple(sorted(parametric)))
    if failure is not None and on_failure == "raise":
        cls = {Status.INFEASIBLE: InfeasibleProblem, Status.UNBOUNDED: UnboundedProblem}.get(failure.status,
                                                                                           SolverFailed)
        exc: SolveError = cls(message, status=failure.status.value, raw=failure.raw_status, solution=failure)
        exc.result = result  # type: ignore[attr-defined]
        raise exc
    return result

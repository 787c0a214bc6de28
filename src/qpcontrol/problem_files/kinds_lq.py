r"""Kinds of seed section 2.1-2.2: ``lqg``, ``lq_qp`` and ``message_passing``.

* ``lqg`` (eqs. 17-27): time-varying LQG data, written or from a named model (``mass_chain``);
  the whole-horizon QP (:func:`qpcontrol.build_lq_qp`) against the Riccati policy's rollout.  The
  QP is noise-free; the policy does not depend on the noise ``Q`` (only the value does).
  Cross-check: the rollout's realised cost against the value :math:`J_0(x_0)`.
* ``lq_qp`` (eqs. 15-18): the same problem in a chosen variable layout; cross-check: a dense
  KKT solve of the compiled program with numpy against the Riccati rollout.
* ``message_passing`` (eqs. 28-44): the posterior mean of the states given :math:`x_0` and all
  task observations (forward x backward messages) against the QP in which the noise acts as a
  free extra control, :math:`x_{t+1} = A x_t + a + B u_t + L w_t`, :math:`LL^\top = Q`, cost
  :math:`u^\top H u + w^\top w` (errata E7, E9): its minimiser is the joint mode of the Gaussian
  posterior, hence its state marginal means.  Cross-check: those means against the Riccati
  rollout of that augmented problem (E9).
* ``constrained_lq`` (eqs. 15-18 with the limits of :class:`~qpcontrol.laws.lqg.limits.LQLimits`):
  input and state boxes, stage polytopes, a terminal box or point, soft state limits.  Where the
  Riccati rollout satisfies every limit it is the reference (cross-check: the certified
  active-set solve of :mod:`.active_set` reproduces it); where a limit binds, the reference is
  the certified active-set solve (cross-check: its KKT residual).
* ``mpc``: the closed loop of :func:`qpcontrol.laws.lqg.mpc.mpc` (receding horizon ``N``,
  ``steps`` applied inputs); every solver runs the whole loop (its session warm between steps);
  the reference is the same loop with every window QP solved by the certified active set.
  Compared: the states and inputs applied, and the closed-loop cost
  :math:`\sum_{t<K} (x_t^\top R_t x_t - 2 r_t^\top x_t + u_t^\top H_t u_t) + x_K^\top R_K x_K - 2 r_K^\top x_K`.
  Neither limits nor MPC are in the seed notes (section 2 is unconstrained).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .kinds import Case, Kind
from .schema import Key, check_sides, fail

__all__ = ["KINDS", "LQ_KEYS", "LIMIT_KEYS", "lq_problem", "lq_limits", "mass_chain", "closed_loop_cost"]

#: the data keys of an LQ problem (eqs. 17-18), shared by the three kinds.
LQ_KEYS: tuple[Key, ...] = (
    Key("T", "int", "horizon: states x_0..x_T, controls u_0..u_{T-1} (needed when every matrix is constant)",
        "20", default=None, minimum=1, maximum=100_000, binds="T", generated=True, in_template=True),
    Key("A", "matrix", "dynamics x_{t+1} = A_t x_t + a_t + B_t u_t + noise: one matrix, or one per step",
        "[[1.0, 0.1], [0.0, 1.0]]", shape=("n", "n"), over="T", generated=True),
    Key("a", "vector", "affine drift a_t (default 0)", "[0.0, 0.0]", default=None, shape=("n",), over="T"),
    Key("B", "matrix", "control matrix B_t", "[[0.005], [0.1]]", shape=("n", "m"), over="T", generated=True),
    Key("R", "weight", "state cost x'R_t x (PSD; a number means that multiple of I; T+1 entries, the last "
        "is the terminal cost)", "[[1.0, 0.0], [0.0, 0.1]]", shape=("n", "n"), over="T+1", definite="psd",
        generated=True),
    Key("r", "vector", "linear state cost -2 r_t'x (default 0; r = R x* tracks x*)", "[1.0, 0.0]", default=None,
        shape=("n",), over="T+1"),
    Key("H", "weight", "control cost u'H_t u (positive definite)", "0.01", shape=("m", "m"), over="T",
        definite="pd", generated=True),
    Key("x0", "vector", "the initial state", "[0.0, 0.0]", shape=("n",), generated=True),
)

_NOISE = Key("Q", "matrix", "process-noise covariance Q_t (PSD; default 0). The QP and the policy do not depend "
             "on it; the value does", "[[0.01, 0.0], [0.0, 0.01]]", default=None, shape=("n", "n"), over="T",
             definite="psd")

_LQ_RANDOM: tuple[Key, ...] = (
    Key("seed", "int", "seed of the generator (numpy default_rng)", "3", minimum=0),
    Key("n", "int", "state dimension", "4", default=4, minimum=1, maximum=64),
    Key("m", "int", "control dimension", "2", default=2, minimum=1, maximum=64),
    Key("T", "int", "horizon", "10", default=10, minimum=1, maximum=5_000),
    Key("noise", "float", "process-noise covariance noise * I", "0.0", default=0.0, minimum=0.0, maximum=1e6),
)

_MODEL_KEYS: tuple[Key, ...] = (
    Key("name", "str", "the model", '"mass_chain"', choices=("mass_chain",)),
    Key("masses", "int", "number of masses in the chain (n = 2 * masses)", "6", default=6, minimum=1),
    Key("mass", "float", "mass of each body [kg]", "1.0", default=1.0, minimum=1e-9),
    Key("stiffness", "float", "spring constant between neighbours and to the wall [N/m]", "1.0", default=1.0,
        minimum=0.0),
    Key("damping", "float", "damping of each spring [N s/m]", "0.0", default=0.0, minimum=0.0),
    Key("variation", "float", "relative amplitude of a sinusoidal change of the stiffness over the horizon "
        "(makes A_t, B_t time-varying)", "0.3", default=0.0, minimum=0.0),
    Key("dt", "float", "step of the exact zero-order-hold discretisation [s]", "0.05", default=0.05, minimum=1e-9),
    Key("actuated", "list[int]", "indices of the masses that carry a force (default: every other one)", "[0, 2, 4]",
        default=None),
)


def mass_chain(model: dict[str, Any], T: int | None) -> dict[str, Any]:
    r"""A chain of masses between a wall and a free end, springs between neighbours, exactly discretised.

    State :math:`(p_1..p_N, v_1..v_N)`, controls the forces on the ``actuated`` masses;
    :math:`\dot x = A_c x + B_c u` is discretised by the matrix exponential of
    :math:`\begin{pmatrix}A_c & B_c\\ 0 & 0\end{pmatrix}\Delta t`.
    """
    from scipy.linalg import expm

    N, dt = model["masses"], model["dt"]
    act = model.get("actuated") or list(range(0, N, 2))
    if any(i < 0 or i >= N for i in act):
        raise ValueError(f"actuated masses must be in 0..{N - 1}; got {act}")
    steps = T if (model["variation"] > 0 and T) else 1

    def discrete(k: float) -> tuple[np.ndarray, np.ndarray]:
        K = np.zeros((N, N))
        for i in range(N):
            K[i, i] -= k  # spring to the left neighbour (or the wall)
            if i > 0:
                K[i, i - 1] += k
            if i < N - 1:  # spring to the right neighbour
                K[i, i] -= k
                K[i, i + 1] += k
        D = K * (model["damping"] / k) if k > 0 else np.zeros((N, N))
        Ac = np.block([[np.zeros((N, N)), np.eye(N)], [K / model["mass"], D / model["mass"]]])
        Bc = np.zeros((2 * N, len(act)))
        for j, i in enumerate(act):
            Bc[N + i, j] = 1.0 / model["mass"]
        E = expm(np.block([[Ac, Bc], [np.zeros((len(act), 2 * N + len(act)))]]) * dt)
        return E[:2 * N, :2 * N], E[:2 * N, 2 * N:]

    mats = [discrete(model["stiffness"] * (1 + model["variation"] * np.sin(2 * np.pi * t / steps)))
            for t in range(steps)]
    if steps == 1:
        return {"A": mats[0][0], "B": mats[0][1]}
    return {"A": np.array([m[0] for m in mats]), "B": np.array([m[1] for m in mats])}


def _expand(model: dict[str, Any], raw: dict[str, Any] | None = None) -> dict[str, Any]:
    T = raw.get("T") if raw else None
    return mass_chain(model, T if isinstance(T, int) and not isinstance(T, bool) else None)


def _generate(rnd: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    from ..testing import random_spd

    n, m, T = rnd["n"], rnd["m"], rnd["T"]
    out: dict[str, Any] = {
        "T": T,
        "A": np.array([np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(T)]),
        "a": 0.1 * rng.standard_normal((T, n)),
        "B": rng.standard_normal((T, n, m)),
        "R": np.array([random_spd(rng, n) for _ in range(T + 1)]),
        "r": rng.standard_normal((T + 1, n)),
        "H": np.array([random_spd(rng, m) for _ in range(T)]),
        "x0": rng.standard_normal(n),
    }
    if rnd["noise"] > 0:
        out["Q"] = rnd["noise"] * np.eye(n)
    return out


def _horizon(data: dict[str, Any], file: str) -> dict[str, Any]:
    """The horizon from ``T`` or from the first stacked matrix; every matrix constant and no ``T`` is an error."""
    if "T" in data:
        return data
    for name, extra in (("A", 0), ("B", 0), ("a", 0), ("H", 0), ("Q", 0), ("R", 1), ("r", 1)):
        v = data.get(name)
        base = 1 if name in ("a", "r") else 2
        if isinstance(v, np.ndarray) and v.ndim == base + 1:
            return {**data, "T": int(v.shape[0]) - extra}
    raise fail(file, "data.T", "missing: every matrix is constant over time, so the horizon T must be given")


def lq_problem(data: dict[str, Any], noise: bool = True) -> Any:
    """The :class:`~qpcontrol.LQProblem` of validated LQ data (``a``, ``r`` default to 0)."""
    from .. import LQProblem

    n = data["x0"].size
    T = data["T"]
    a = data.get("a", np.zeros(n))
    r = data.get("r", np.zeros(n))
    return LQProblem(data["A"], a, data["B"], data["R"], r, data["H"], Q=data.get("Q") if noise else None, T=T)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b), initial=0.0) / max(1.0, float(np.max(np.abs(b), initial=0.0))))


def _build_lqg(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    from .. import build_lq_qp, riccati, rollout

    p = lq_problem(data, noise=False)
    res = riccati(p)
    traj = rollout(p, data["x0"], res)
    J0 = res.value(0, data["x0"])
    prog = build_lq_qp(p, data["x0"], layout=data.get("layout", "stagewise")).compile()
    extras: dict[str, Any] = {"x": traj.x, "u": traj.u}
    if data.get("Q") is not None:
        extras["expected_cost_with_noise"] = riccati(lq_problem(data)).value(0, data["x0"])
    return Case(prog, {"x": traj.x, "u": traj.u}, J0, "Riccati policy rolled out from x0 (eqs. 24-27); J_0(x0)",
                cross_check=abs(traj.cost - J0) / max(1.0, abs(J0)), extras=extras)


def _kkt(prog: Any) -> np.ndarray:
    """Dense KKT solve of an equality-constrained program with numpy (independent of every solver)."""
    P, C = prog.P.toarray(), prog.C.toarray()
    n, m = P.shape[0], C.shape[0]
    K = np.block([[P, C.T], [C, np.zeros((m, m))]])
    sol = np.linalg.solve(K, np.concatenate([-prog.q, prog.l]))
    return sol[:n]


def _build_lq_qp(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    case = _build_lqg(data, expected)
    prog = case.program
    x = _kkt(prog)
    dev = max(_rel(x[prog.variables[k]], case.reference[k]) for k in ("x", "u"))
    case.closed_form = "Riccati rollout (eqs. 24-27); cross-check: dense KKT solve with numpy"
    case.cross_check = dev
    return case


def _noise_factor(Q: np.ndarray) -> np.ndarray:
    w, U = np.linalg.eigh(Q)
    return U * np.sqrt(np.maximum(w, 0.0))


def _build_message_passing(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    from .. import LQProblem, build_lq_qp, riccati, rollout, state_posterior

    p = lq_problem(data)
    x0 = data["x0"]
    post = state_posterior(p, x0)
    L = np.array([_noise_factor(Qt) for Qt in p.Q])  # (T, n, n), L L' = Q
    n, m = p.n, p.m
    Baug = np.concatenate([p.B, L], axis=2)
    Haug = np.zeros((p.T, m + n, m + n))
    Haug[:, :m, :m] = p.H
    Haug[:, m:, m:] = np.eye(n)
    aug = LQProblem(p.A, p.a, Baug, p.R, p.r, Haug, T=p.T)
    res = riccati(aug)
    traj = rollout(aug, x0, res)
    prog = build_lq_qp(aug, x0).compile()
    return Case(prog, {"x": post.mean}, res.value(0, x0),
                "posterior mean of the states (forward x backward messages, eqs. 33-42); objective: Riccati value "
                "of the noise-as-control problem (errata E9)", cross_check=_rel(post.mean, traj.x),
                extras={"x": post.mean, "u": traj.u[:, :m]})


def _finish_lq(data: dict[str, Any], file: str) -> dict[str, Any]:
    for lower, upper in (("u_min", "u_max"), ("x_min", "x_max"), ("terminal_min", "terminal_max")):
        check_sides(file, data.get("limits"), lower, upper, "data.limits")
    return _horizon(data, file)


def _finish_mpc(data: dict[str, Any], file: str) -> dict[str, Any]:
    data = _finish_lq(data, file)
    N = data.get("horizon") or data["T"] - data["steps"] + 1
    if data["steps"] + N - 1 > data["T"]:
        raise fail(file, "data.steps", f"steps + horizon - 1 = {data['steps'] + N - 1} exceeds the horizon T = "
                   f"{data['T']} of the data: the last window needs stages the problem does not have")
    return data


def _plot_lq(case: Case, solution: Any, fig: Any) -> None:
    """States and controls over time: the solver's QP solution against the closed form."""
    x_ref, u_ref = case.extras["x"], case.extras["u"]
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    t = np.arange(x_ref.shape[0])
    import matplotlib

    cmap = matplotlib.colormaps["tab20" if x_ref.shape[1] > 10 else "tab10"]  # a distinct colour per state
    for i in range(x_ref.shape[1]):
        line, = ax1.plot(t, x_ref[:, i], lw=2, alpha=0.5, label=f"x{i + 1}", color=cmap(i % cmap.N))
        if solution is not None:
            ax1.plot(t, np.asarray(solution["x"])[:, i], ls="--", color=line.get_color())
    for i in range(u_ref.shape[1]):
        line, = ax2.step(t[:-1], u_ref[:, i], where="post", lw=2, alpha=0.5, label=f"u{i + 1}")
        if solution is not None:
            ax2.step(t[:-1], np.asarray(solution["u"])[:, i], where="post", ls="--", color=line.get_color())
    ax1.set_ylabel("state x_t")
    ax2.set_ylabel("control u_t")
    ax2.set_xlabel("time step t")
    for ax in (ax1, ax2):  # one entry per state / control, beside the axes (12 states do not fit inside)
        ax.legend(fontsize="x-small", ncol=1 + x_ref.shape[1] // 8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax1.set_title("closed form (thick) and QP solution (dashed)")


#: the keys of ``data.limits`` (:class:`~qpcontrol.laws.lqg.limits.LQLimits`): one row, or one per stage.
LIMIT_KEYS: tuple[Key, ...] = (
    Key("u_min", "vector", "input lower bound u_t >= u_min (-inf: none); one row, or one per stage t < T",
        "[-1.0]", default=None, shape=("m",), over="T", finite=False),
    Key("u_max", "vector", "input upper bound u_t <= u_max (inf: none)", "[1.0]", default=None, shape=("m",),
        over="T", finite=False),
    Key("x_min", "vector", "state lower bound on x_0..x_T (-inf: none; hard unless soft_l1/soft_l2 > 0); one row, "
        "or one per state", "[-0.5, -1.0]", default=None, shape=("n",), over="T+1", finite=False),
    Key("x_max", "vector", "state upper bound (inf: none)", "[1.2, 1.0]", default=None, shape=("n",), over="T+1",
        finite=False),
    Key("E", "matrix", "stage polytope E_t x_t + F_t u_t <= f_t, t < T: the state part (k rows)", "[[1.0, 1.0]]",
        default=None, shape=("k", "n"), over="T"),
    Key("F", "matrix", "the input part of the polytope", "[[0.5]]", default=None, shape=("k", "m"), over="T"),
    Key("f", "vector", "the right-hand side of the polytope", "[1.5]", default=None, shape=("k",), over="T"),
    Key("terminal_min", "vector", "terminal box x_T >= terminal_min (-inf: none)", "[0.9, -0.1]", default=None,
        shape=("n",), finite=False),
    Key("terminal_max", "vector", "terminal box x_T <= terminal_max (inf: none)", "[1.1, 0.1]", default=None,
        shape=("n",), finite=False),
    Key("terminal", "vector", "terminal point x_T = terminal (not with a terminal box)", "[1.0, 0.0]", default=None,
        shape=("n",)),
    Key("soft_l1", "float", "weight of the L1 penalty on the slack of a soft state box (exact above the largest "
        "multiplier)", "0.0", default=0.0, minimum=0.0),
    Key("soft_l2", "float", "weight of the quadratic slack penalty of a soft state box", "0.0", default=0.0,
        minimum=0.0),
)


def lq_limits(data: dict[str, Any]) -> Any:
    """The :class:`~qpcontrol.laws.lqg.limits.LQLimits` of validated data (None without ``data.limits``)."""
    from ..laws.lqg.limits import LQLimits

    lim = data.get("limits")
    return None if lim is None else LQLimits(**lim)


def _flat_point(prog: Any, values: dict[str, np.ndarray]) -> np.ndarray:
    """The program's flat vector with ``values`` placed by variable name (others 0)."""
    x = np.zeros(prog.n)
    for name, idx in prog.variables.items():
        if name in values:
            x[idx] = values[name]
    return x


def _feasible(prog: Any, x: np.ndarray) -> bool:
    """True if ``x`` satisfies every row and bound of ``prog`` within :data:`~qpcontrol.tolerances.EXACT`."""
    from ..tolerances import EXACT

    Cx = prog.C @ x
    scale = max(1.0, float(np.max(np.abs(x), initial=0.0)))
    viol = max(float(np.max(prog.l - Cx, initial=0.0)), float(np.max(Cx - prog.u, initial=0.0)),
               float(np.max(prog.lb - x, initial=0.0)), float(np.max(x - prog.ub, initial=0.0)))
    return viol <= EXACT.rtol * scale


def _certified_case(prog: Any, names: tuple[str, ...], what: str, start: np.ndarray | None = None) -> Case:
    """The case whose reference is the certified active-set solve of ``prog`` (entries where unique)."""
    from .active_set import certified_solve

    cert = certified_solve(prog, start)
    ref = {k: cert.x[prog.variables[k]] for k in names if k in prog.variables} if cert.unique else {}
    return Case(prog, ref, cert.objective, f"{what}: certified active-set solve ({len(cert.active)} active limits; "
                "KKT residual as cross-check)", cross_check=cert.residual,
                extras={"certificate": cert, "x": cert.x[prog.variables["x"]], "u": cert.x[prog.variables["u"]]})


def _build_constrained_lq(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    from .. import build_lq_qp, riccati, rollout
    from .active_set import certified_solve

    p = lq_problem(data, noise=False)
    prog = build_lq_qp(p, data["x0"], layout=data.get("layout", "stagewise"), limits=lq_limits(data)).compile()
    if expected.get("status", "optimal") != "optimal":
        return Case(prog, {}, None, f"limits that admit no trajectory; the file expects {expected['status']}")
    traj = rollout(p, data["x0"], riccati(p))
    names = ("x", "u", "slack")
    point = _flat_point(prog, {"x": traj.x, "u": traj.u})
    if _feasible(prog, point):  # no limit binds: the unconstrained Riccati optimum is the constrained one
        cert = certified_solve(prog)
        ref = {k: point[prog.variables[k]] for k in names if k in prog.variables}
        dev = max(_rel(cert.x[idx], ref[k]) for k, idx in prog.variables.items())
        return Case(prog, ref, prog.objective(point), "Riccati rollout (eqs. 24-27), inside every limit; cross-check: "
                    "the certified active-set solve", cross_check=dev, extras={"x": traj.x, "u": traj.u})
    return _certified_case(prog, names, "a limit binds on the Riccati rollout", start=point)


def closed_loop_cost(p: Any, x: np.ndarray, u: np.ndarray) -> float:
    """The cost of an applied trajectory (module docstring, ``mpc``), with the stage-``K`` state cost last."""
    K = u.shape[0]
    J = sum(float(x[t] @ p.R[t] @ x[t] - 2 * p.r[t] @ x[t] + u[t] @ p.H[t] @ u[t]) for t in range(K))
    return J + float(x[K] @ p.R[K] @ x[K] - 2 * p.r[K] @ x[K])


def mpc_reference(p: Any, limits: Any, x0: np.ndarray, steps: int, N: int, layout: str) -> tuple[Any, ...]:
    """The closed loop with each window solved by the certified active set: ``(x, u, residual, programs)``.

    ``programs`` are the window QPs (compiled), in order: the warm-start sequence of one loop.
    """
    from .. import LQProblem
    from ..laws.lqg.qp import lq_qp
    from .active_set import certified_solve

    lim = None if limits is None else limits.resolve(p.T, p.n, p.m)
    xs, us, worst, progs = [np.asarray(x0, dtype=float)], [], 0.0, []
    for k in range(steps):
        win = LQProblem(p.A[k:k + N], p.a[k:k + N], p.B[k:k + N], p.R[k:k + N + 1], p.r[k:k + N + 1], p.H[k:k + N],
                        T=N)
        prog = lq_qp(win, xs[-1], layout, None if lim is None else lim.window(k, N)).compile()
        cert = certified_solve(prog)
        worst = max(worst, cert.residual)
        uk = cert.x[prog.variables["u"]][0]
        us.append(uk)
        xs.append(p.A[k] @ xs[-1] + p.a[k] + p.B[k] @ uk)
        progs.append(prog)
    return np.array(xs), np.array(us), worst, progs


def _build_mpc(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    from .. import mpc

    p = lq_problem(data, noise=False)
    limits, x0, steps = lq_limits(data), data["x0"], data["steps"]
    N = data.get("horizon") or p.T - steps + 1
    layout = data.get("layout", "stagewise")
    xs, us, worst, progs = mpc_reference(p, limits, x0, steps, N, layout)

    def runner(solver: str) -> dict[str, np.ndarray]:
        res = mpc(p, x0, steps, limits, solver=solver, horizon=N, layout=layout)
        return {"x": res.x, "u": res.u}

    return Case(progs[0], {"x": xs, "u": us}, closed_loop_cost(p, xs, us),
                f"closed loop of {steps} steps, horizon {N}, every window by the certified active set; closed-loop "
                "cost", cross_check=worst,
                extras={"runner": runner, "objective_of": lambda v: closed_loop_cost(p, v["x"], v["u"]), "x": xs,
                        "u": us})


_MODEL = Key("model", "table", "a named process model instead of A and B", "", default=None, keys=_MODEL_KEYS)
_LQG_KEYS = (*LQ_KEYS, _NOISE, _MODEL)
_LAYOUT = Key("layout", "str", "variable order of the QP: stage-wise (x0 u0 x1 ..., with HPIPM's structure) or "
              "blocked (all states, then all controls)", '"stagewise"', default="stagewise",
              choices=("stagewise", "blocked"))

_LIMITS = Key("limits", "table", "limits of the LQ problem (LQLimits): boxes, polytope, terminal set, soft limits",
               "", default=None, keys=LIMIT_KEYS)
_STEPS = Key("steps", "int", "closed-loop steps (inputs applied)", "20", minimum=1, in_template=True)
_HORIZON = Key("horizon", "int", "window length N (default T - steps + 1)", "10", default=None, minimum=1)

KINDS = [
    Kind("lqg", "finite-horizon LQG: the whole-horizon QP against the Riccati policy", "(17)-(27)", _LQG_KEYS,
         _build_lqg, _LQ_RANDOM, _generate, _finish_lq, _expand, _plot_lq),
    Kind("lq_qp", "the LQ problem as one QP in a chosen layout, against Riccati and a dense KKT solve", "(15)-(27)",
         (*LQ_KEYS, _LAYOUT, _MODEL), _build_lq_qp, _LQ_RANDOM, _generate, _finish_lq, _expand, _plot_lq),
    Kind("message_passing", "posterior state means by forward-backward messages against the noise-as-control QP",
         "(28)-(44)", (*LQ_KEYS, _NOISE), _build_message_passing, _LQ_RANDOM, _generate, _finish_lq, None,
         _plot_lq),
    Kind("constrained_lq", "the LQ QP with input/state boxes, polytopes, terminal set or soft limits, against Riccati "
         "where no limit binds, else a certified active-set solve", "(15)-(18)",
         (*LQ_KEYS, _LAYOUT, _MODEL, _LIMITS), _build_constrained_lq, _LQ_RANDOM, _generate, _finish_lq, _expand,
         _plot_lq),
    Kind("mpc", "receding-horizon control: the closed loop of window QPs on every solver, against the loop of "
         "certified active-set solves", "(15)-(18), (24)", (*LQ_KEYS, _LAYOUT, _MODEL, _LIMITS, _STEPS, _HORIZON),
         _build_mpc, _LQ_RANDOM, _generate, _finish_mpc, _expand, _plot_lq),
]

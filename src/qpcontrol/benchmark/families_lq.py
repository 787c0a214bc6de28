r"""Test-set families of seed section 2 and its constrained extension: LQ, constrained LQ, MPC windows, infeasible.

* ``lq``: the finite-horizon LQ problem (eqs. 15-18) as one QP, random time-varying data at
  horizons ``T`` and sizes ``(n, m)``, stage-wise and blocked layouts, and the mass chain;
  reference: the Riccati rollout (eqs. 24-27).
* ``constrained_lq``: random LQ data with input boxes, state boxes, stage polytopes, terminal
  points and boxes, soft state boxes (:class:`~qpcontrol.laws.lqg.limits.LQLimits`), the limits
  sized from the unconstrained optimum so that they bind; reference: the certified active set.
* ``mpc_window``: window QPs of MPC closed loops (the double integrator and a random plant),
  each window from the certified closed loop of :func:`~qpcontrol.problem_files.kinds_lq.mpc_reference`.
* ``infeasible`` / ``unbounded``: constrained LQ problems whose start state leaves a hard state
  box, contradictory rows, and a flat direction of descent (known by construction).
"""

from __future__ import annotations

from typing import Any, Iterator

import numpy as np

from ..problem_files.active_set import CertificationFailed
from .members import Member, from_case, infeasible_or_none

__all__ = ["lq_members", "constrained_members", "mpc_window_members", "infeasible_members"]

LQ_EQS = [15, 16, 17, 18, 24, 25, 26, 27]


def _lq_data(n: int, m: int, T: int, seed: int) -> dict[str, Any]:
    from ..problem_files.kinds import get_kind

    generate = get_kind("lq_qp", "testset").generate
    assert generate is not None
    return generate({"n": n, "m": m, "T": T, "noise": 0.0}, np.random.default_rng(seed))


def lq_members(full: bool = True) -> Iterator[Member]:
    """The ``lq`` family (module docstring)."""
    from ..problem_files.kinds import get_kind
    from ..problem_files.kinds_lq import mass_chain

    kind = get_kind("lq_qp", "testset")
    horizons = (5, 10, 20, 40) if full else (5, 10)
    sizes = ((2, 1), (4, 2), (6, 3)) if full else ((2, 1),)
    seeds = (0, 1) if full else (0,)
    for T in horizons:
        for n, m in sizes:
            for layout in ("stagewise", "blocked"):
                for seed in seeds:
                    data = {**_lq_data(n, m, T, seed), "layout": layout}
                    params = {"T": T, "n": n, "m": m, "layout": layout}
                    # the kind's own cross-check is a dense KKT solve: no certificate needed on top
                    yield from_case(f"lq/T{T}_n{n}_m{m}_{layout}_s{seed}", kind.build(data, {}), "optimal",
                                    {"family": "lq", "parameters": params, "seed": seed, "equations": LQ_EQS},
                                    certify=False)
    for T in ((10, 20, 30) if full else (10,)):
        for layout in ("stagewise", "blocked"):
            model = {"masses": 4, "mass": 1.0, "stiffness": 1.0, "damping": 0.1, "variation": 0.3, "dt": 0.05,
                     "actuated": None}
            AB = mass_chain(model, T)
            data = {"T": T, **AB, "R": np.array([np.eye(8)] * (T + 1)), "H": np.array([0.1 * np.eye(2)] * T),
                    "x0": np.array([0.5, 0.2, 0.0, -0.1, 0.0, 0.0, 0.0, 0.0]), "layout": layout}
            yield from_case(f"lq/mass_chain_T{T}_{layout}", kind.build(data, {}), "optimal",
                            {"family": "lq", "parameters": {"model": "mass_chain", "masses": 4, "T": T,
                                                            "layout": layout}, "seed": None, "equations": LQ_EQS},
                            certify=False)


def _rollout(data: dict[str, Any]) -> Any:
    from .. import riccati, rollout
    from ..problem_files.kinds_lq import lq_problem

    p = lq_problem(data, noise=False)
    return rollout(p, data["x0"], riccati(p))


def _limit_sets(traj: Any, n: int, m: int, T: int) -> dict[str, dict[str, Any]]:
    """Limits that bind on the unconstrained optimum ``traj`` (each a data.limits table)."""
    umax = 0.5 * float(np.max(np.abs(traj.u)))
    xabs = np.max(np.abs(traj.x[1:]), axis=0)
    xcap = np.maximum(0.6 * xabs, np.abs(traj.x[0]) + 1e-3)  # x_0 stays inside the hard box
    F = np.vstack([np.ones(m), -np.ones(m)])
    s = 0.5 * float(np.max(np.abs(traj.u.sum(axis=1))))
    return {
        "input_box": {"u_min": np.full(m, -umax), "u_max": np.full(m, umax)},
        "state_box": {"x_min": -xcap, "x_max": xcap, "u_min": np.full(m, -10 * umax), "u_max": np.full(m, 10 * umax)},
        "polytope": {"E": np.zeros((2, n)), "F": F, "f": np.full(2, s)},
        "terminal_point": {"terminal": np.zeros(n)},
        "terminal_box": {"terminal_min": -0.1 * xabs, "terminal_max": 0.1 * xabs, "u_min": np.full(m, -2 * umax),
                         "u_max": np.full(m, 2 * umax)},
        "soft_state": {"x_min": -0.5 * xcap, "x_max": 0.5 * xcap, "soft_l1": 0.1, "soft_l2": 1.0},
    }


def constrained_members(full: bool = True) -> Iterator[Member]:
    """The ``constrained_lq`` family (module docstring)."""
    from ..problem_files.kinds import get_kind

    kind = get_kind("constrained_lq", "testset")
    sizes = ((2, 1, 12), (4, 2, 15)) if full else ((2, 1, 8),)
    seeds = (0, 1, 2) if full else (0,)
    for n, m, T in sizes:
        for seed in seeds:
            base = _lq_data(n, m, T, 100 + seed)
            base["A"] = 0.9 * base["A"]  # keep the random plants near the unit circle: limits then stay feasible
            traj = _rollout(base)
            for what, lim in _limit_sets(traj, n, m, T).items():
                data = {**base, "layout": "stagewise", "limits": lim}
                params = {"n": n, "m": m, "T": T, "limits": what}
                name = f"constrained_lq/{what}_n{n}_m{m}_s{seed}"
                prov = {"family": "constrained_lq", "parameters": params, "seed": 100 + seed,
                        "equations": [15, 16, 17, 18]}
                try:
                    yield from_case(name, kind.build(data, {}), "optimal", prov)
                except CertificationFailed as exc:  # limits this plant cannot meet: infeasible if an LP proves it
                    from .. import build_lq_qp
                    from ..problem_files.kinds_lq import lq_limits, lq_problem

                    prog = build_lq_qp(lq_problem(data, noise=False), data["x0"], limits=lq_limits(data)).compile()
                    member = infeasible_or_none(name, prog, prov, exc)
                    if member is not None:
                        yield member


def _window_member(name: str, prog: Any, params: dict[str, Any]) -> Member:
    from ..problem_files.kinds import Case

    return from_case(name, Case(prog, {}, None, "certified window"), "optimal",
                     {"family": "mpc_window", "parameters": params, "seed": params.get("seed"),
                      "equations": [15, 16, 17, 18, 24]})


def mpc_window_members(full: bool = True) -> Iterator[Member]:
    """Window QPs of two certified MPC closed loops (module docstring)."""
    from .. import LQLimits
    from ..problem_files.kinds_lq import lq_problem, mpc_reference

    T, steps, N = 44, 30, 15
    di: dict[str, Any] = {"T": T, "A": np.array([[[1.0, 0.1], [0.0, 1.0]]] * T), "B": np.array([[[0.005], [0.1]]] * T),
          "R": np.array([np.diag([1.0, 0.1])] * (T + 1)), "r": np.array([[1.0, 0.0]] * (T + 1)),
          "H": np.array([[[0.01]]] * T), "x0": np.array([0.0, 0.0])}
    lim = LQLimits(u_min=[-1.5], u_max=[1.5], x_min=[-10.0, -0.8], x_max=[10.0, 0.8])
    _, _, _, progs = mpc_reference(lq_problem(di, noise=False), lim, di["x0"], steps, N, "stagewise")
    every = 3 if full else 10
    for k in range(0, steps, every):
        yield _window_member(f"mpc_window/double_integrator_k{k:02d}", progs[k],
                             {"plant": "double_integrator", "step": k, "horizon": N, "u_max": 1.5, "v_max": 0.8})
    rnd = _lq_data(4, 2, 30, 7)
    rnd["A"] = 0.9 * rnd["A"]
    traj = _rollout(rnd)
    umax = 0.4 * float(np.max(np.abs(traj.u)))
    lim = LQLimits(u_min=np.full(2, -umax), u_max=np.full(2, umax))
    _, _, _, progs = mpc_reference(lq_problem(rnd, noise=False), lim, rnd["x0"], 20, 10, "stagewise")
    for k in range(0, 20, 2 if full else 10):
        yield _window_member(f"mpc_window/random_n4_m2_k{k:02d}", progs[k],
                             {"plant": "random", "n": 4, "m": 2, "seed": 7, "step": k, "horizon": 10,
                              "u_max": umax})


def infeasible_members(full: bool = True) -> Iterator[Member]:
    """Infeasible and unbounded members, known by construction (module docstring)."""
    from .. import QP, build_lq_qp, sqnorm
    from ..problem_files.kinds_lq import lq_limits, lq_problem

    for seed in ((0, 1, 2) if full else (0,)):
        data = _lq_data(2, 1, 8, 200 + seed)
        x0 = data["x0"]
        cap = 0.5 * np.abs(x0)  # the start state leaves the hard state box
        data["limits"] = {"x_min": -cap, "x_max": cap}
        prog = build_lq_qp(lq_problem(data, noise=False), x0, limits=lq_limits(data)).compile()
        yield Member(f"infeasible/lq_start_outside_box_s{200 + seed}", prog, "infeasible", None, None, None,
                     "by construction: x_0 violates the hard state box",
                     {"family": "infeasible", "parameters": {"n": 2, "m": 1, "T": 8}, "seed": 200 + seed,
                      "equations": [15, 16, 17, 18]})
    for k, gap in enumerate((0.5, 1e-3) if full else (0.5,)):
        qp = QP()
        x = qp.variable("x", 2, lb=0.0, ub=1.0)
        qp.minimize(sqnorm(x - np.array([0.3, 0.2])))
        qp.subject_to(x[0] + x[1] >= 2.0 + gap, name="sum")
        yield Member(f"infeasible/box_and_row_gap{k}", qp.compile(), "infeasible", None, None, None,
                     f"by construction: x0 + x1 <= 2 on the unit box, the row asks >= {2 + gap}",
                     {"family": "infeasible", "parameters": {"gap": gap}, "seed": None, "equations": []})
    for k, slope in enumerate((1.0, 1e-3) if full else (1.0,)):
        qp = QP()
        x = qp.variable("x", 3)
        qp.minimize(sqnorm(x[0]) + sqnorm(x[1] - x[2]) - slope * x[2])
        qp.subject_to(x[2] >= -1.0, name="half")
        yield Member(f"unbounded/flat_descent_slope{k}", qp.compile(), "unbounded", None, None, None,
                     f"by construction: along x1 = x2 -> inf the objective falls as -{slope} x2",
                     {"family": "unbounded", "parameters": {"slope": slope}, "seed": None, "equations": []})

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

from functools import partial
from typing import Any, Iterator

import numpy as np

from ..problem_files.active_set import CertificationFailed
from .members import Member, Planned, from_case, infeasible_or_raise

__all__ = ["lq_members", "constrained_members", "mpc_window_members", "infeasible_members", "LIMIT_SETS"]

LQ_EQS = [15, 16, 17, 18, 24, 25, 26, 27]


def _lq_data(n: int, m: int, T: int, seed: int) -> dict[str, Any]:
    from ..problem_files.kinds import get_kind

    generate = get_kind("lq_qp", "testset").generate
    assert generate is not None
    return generate({"n": n, "m": m, "T": T, "noise": 0.0}, np.random.default_rng(seed))


def _lq_member(name: str, n: int, m: int, T: int, layout: str, seed: int) -> Member:
    from ..problem_files.kinds import get_kind

    data = {**_lq_data(n, m, T, seed), "layout": layout}
    # the kind's own cross-check is a dense KKT solve: no certificate needed on top
    return from_case(name, get_kind("lq_qp", "testset").build(data, {}), "optimal",
                     {"family": "lq", "parameters": {"T": T, "n": n, "m": m, "layout": layout}, "seed": seed,
                      "equations": LQ_EQS}, certify=False)


def _chain_member(name: str, T: int, layout: str) -> Member:
    from ..problem_files.kinds import get_kind
    from ..problem_files.kinds_lq import mass_chain

    model = {"masses": 4, "mass": 1.0, "stiffness": 1.0, "damping": 0.1, "variation": 0.3, "dt": 0.05,
             "actuated": None}
    data = {"T": T, **mass_chain(model, T), "R": np.array([np.eye(8)] * (T + 1)),
            "H": np.array([0.1 * np.eye(2)] * T), "x0": np.array([0.5, 0.2, 0.0, -0.1, 0.0, 0.0, 0.0, 0.0]),
            "layout": layout}
    return from_case(name, get_kind("lq_qp", "testset").build(data, {}), "optimal",
                     {"family": "lq", "parameters": {"model": "mass_chain", "masses": 4, "T": T, "layout": layout},
                      "seed": None, "equations": LQ_EQS}, certify=False)


def lq_members(full: bool = True) -> Iterator[Planned]:
    """The ``lq`` family (module docstring)."""
    horizons = (5, 10, 20, 40) if full else (5, 10)
    sizes = ((2, 1), (4, 2), (6, 3)) if full else ((2, 1),)
    seeds = (0, 1) if full else (0,)
    for T in horizons:
        for n, m in sizes:
            for layout in ("stagewise", "blocked"):
                for seed in seeds:
                    name = f"lq/T{T}_n{n}_m{m}_{layout}_s{seed}"
                    yield Planned(name, "lq", {"T": T, "n": n, "m": m, "layout": layout, "seed": seed},
                                  partial(_lq_member, name, n, m, T, layout, seed))
    for T in ((10, 20, 30) if full else (10,)):
        for layout in ("stagewise", "blocked"):
            name = f"lq/mass_chain_T{T}_{layout}"
            yield Planned(name, "lq", {"model": "mass_chain", "T": T, "layout": layout},
                          partial(_chain_member, name, T, layout))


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


LIMIT_SETS = ("input_box", "state_box", "polytope", "terminal_point", "terminal_box", "soft_state")


def _constrained_member(name: str, n: int, m: int, T: int, seed: int, what: str) -> Member:
    from ..problem_files.kinds import get_kind

    base = _lq_data(n, m, T, 100 + seed)
    base["A"] = 0.9 * base["A"]  # keep the random plants near the unit circle: limits then stay feasible
    data = {**base, "layout": "stagewise", "limits": _limit_sets(_rollout(base), n, m, T)[what]}
    prov = {"family": "constrained_lq", "parameters": {"n": n, "m": m, "T": T, "limits": what}, "seed": 100 + seed,
            "equations": [15, 16, 17, 18]}
    try:
        return from_case(name, get_kind("constrained_lq", "testset").build(data, {}), "optimal", prov)
    except CertificationFailed as exc:  # limits this plant cannot meet: infeasible if an LP proves it
        from .. import build_lq_qp
        from ..problem_files.kinds_lq import lq_limits, lq_problem

        prog = build_lq_qp(lq_problem(data, noise=False), data["x0"], limits=lq_limits(data)).compile()
        return infeasible_or_raise(name, prog, prov, exc)


def constrained_members(full: bool = True) -> Iterator[Planned]:
    """The ``constrained_lq`` family (module docstring)."""
    for n, m, T in (((2, 1, 12), (4, 2, 15)) if full else ((2, 1, 8),)):
        for seed in ((0, 1, 2) if full else (0,)):
            for what in LIMIT_SETS:
                name = f"constrained_lq/{what}_n{n}_m{m}_s{seed}"
                yield Planned(name, "constrained_lq", {"n": n, "m": m, "T": T, "limits": what, "seed": 100 + seed},
                              partial(_constrained_member, name, n, m, T, seed, what))


def _double_integrator_windows(steps: int) -> list[Any]:
    from .. import LQLimits
    from ..problem_files.kinds_lq import lq_problem, mpc_reference

    T = 44
    di: dict[str, Any] = {"T": T, "A": np.array([[[1.0, 0.1], [0.0, 1.0]]] * T), "B": np.array([[[0.005], [0.1]]] * T),
          "R": np.array([np.diag([1.0, 0.1])] * (T + 1)), "r": np.array([[1.0, 0.0]] * (T + 1)),
          "H": np.array([[[0.01]]] * T), "x0": np.array([0.0, 0.0])}
    lim = LQLimits(u_min=[-1.5], u_max=[1.5], x_min=[-10.0, -0.8], x_max=[10.0, 0.8])
    return list(mpc_reference(lq_problem(di, noise=False), lim, di["x0"], steps, 15, "stagewise")[3])


def _random_windows(steps: int) -> tuple[list[Any], float]:
    from .. import LQLimits
    from ..problem_files.kinds_lq import lq_problem, mpc_reference

    rnd = _lq_data(4, 2, 30, 7)
    rnd["A"] = 0.9 * rnd["A"]
    umax = 0.4 * float(np.max(np.abs(_rollout(rnd).u)))
    lim = LQLimits(u_min=np.full(2, -umax), u_max=np.full(2, umax))
    return list(mpc_reference(lq_problem(rnd, noise=False), lim, rnd["x0"], steps, 10, "stagewise")[3]), umax


def mpc_window_members(full: bool = True) -> Iterator[Planned]:
    """Window QPs of two certified MPC closed loops (module docstring).

    Each loop is run on first use, only as far as the window asked for when that is the first one
    (a closed loop is causal: its first windows do not depend on its length), else once in full.
    """
    from ..problem_files.kinds import Case

    loops: dict[str, Any] = {}
    steps = {"double_integrator": 30, "random": 20}

    def window(name: str, plant: str, k: int, params: dict[str, Any]) -> Member:
        if plant not in loops or len(loops[plant][0]) <= k:
            n = 1 if k == 0 else steps[plant]
            loops[plant] = ((_double_integrator_windows(n), None) if plant == "double_integrator"
                            else _random_windows(n))
        progs, extra = loops[plant][0], ({} if loops[plant][1] is None else {"u_max": loops[plant][1]})
        params = {**params, **extra}
        return from_case(name, Case(progs[k], {}, None, "certified window"), "optimal",
                         {"family": "mpc_window", "parameters": params, "seed": params.get("seed"),
                          "equations": [15, 16, 17, 18, 24]})

    for k in range(0, steps["double_integrator"], 3 if full else 10):
        name = f"mpc_window/double_integrator_k{k:02d}"
        params = {"plant": "double_integrator", "step": k, "horizon": 15, "u_max": 1.5, "v_max": 0.8}
        yield Planned(name, "mpc_window", params, partial(window, name, "double_integrator", k, params))
    for k in range(0, steps["random"], 2 if full else 10):
        name = f"mpc_window/random_n4_m2_k{k:02d}"
        params = {"plant": "random", "n": 4, "m": 2, "seed": 7, "step": k, "horizon": 10}
        yield Planned(name, "mpc_window", params, partial(window, name, "random", k, params))


def _start_outside(name: str, seed: int) -> Member:
    from .. import build_lq_qp
    from ..problem_files.kinds_lq import lq_limits, lq_problem

    data = _lq_data(2, 1, 8, seed)
    x0 = data["x0"]
    cap = 0.5 * np.abs(x0)  # the start state leaves the hard state box
    data["limits"] = {"x_min": -cap, "x_max": cap}
    prog = build_lq_qp(lq_problem(data, noise=False), x0, limits=lq_limits(data)).compile()
    return Member(name, prog, "infeasible", None, None, None, "by construction: x_0 violates the hard state box",
                  {"family": "infeasible", "parameters": {"n": 2, "m": 1, "T": 8}, "seed": seed,
                   "equations": [15, 16, 17, 18]})


def _box_and_row(name: str, gap: float) -> Member:
    from .. import QP, sqnorm

    qp = QP()
    x = qp.variable("x", 2, lb=0.0, ub=1.0)
    qp.minimize(sqnorm(x - np.array([0.3, 0.2])))
    qp.subject_to(x[0] + x[1] >= 2.0 + gap, name="sum")
    return Member(name, qp.compile(), "infeasible", None, None, None,
                  f"by construction: x0 + x1 <= 2 on the unit box, the row asks >= {2 + gap}",
                  {"family": "infeasible", "parameters": {"gap": gap}, "seed": None, "equations": []})


def _flat_descent(name: str, slope: float) -> Member:
    from .. import QP, sqnorm

    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x[0]) + sqnorm(x[1] - x[2]) - slope * x[2])
    qp.subject_to(x[2] >= -1.0, name="half")
    return Member(name, qp.compile(), "unbounded", None, None, None,
                  f"by construction: along x1 = x2 -> inf the objective falls as -{slope} x2",
                  {"family": "unbounded", "parameters": {"slope": slope}, "seed": None, "equations": []})


def infeasible_members(full: bool = True) -> Iterator[Planned]:
    """Infeasible and unbounded members, known by construction (module docstring)."""
    for seed in ((200, 201, 202) if full else (200,)):
        name = f"infeasible/lq_start_outside_box_s{seed}"
        yield Planned(name, "infeasible", {"n": 2, "m": 1, "T": 8, "seed": seed}, partial(_start_outside, name, seed))
    for k, gap in enumerate((0.5, 1e-3) if full else (0.5,)):
        name = f"infeasible/box_and_row_gap{k}"
        yield Planned(name, "infeasible", {"gap": gap}, partial(_box_and_row, name, gap))
    for k, slope in enumerate((1.0, 1e-3) if full else (1.0,)):
        name = f"unbounded/flat_descent_slope{k}"
        yield Planned(name, "unbounded", {"slope": slope}, partial(_flat_descent, name, slope))

r"""The generic ``qp`` kind: a raw QP written as matrices, for cross-validating the solvers themselves.

.. math::
    \min_x \tfrac12 x^\top P x + q^\top x + r \quad\text{s.t.}\quad l \le C x \le u,\quad lb \le x \le ub

(the standard form of :mod:`qpcontrol.program`), built through the DSL.  There is no closed
form: the reference is the file's ``expected.objective`` (and ``expected.x`` where the minimiser
is unique), or for ``data.random`` a QP with a **planted** optimum: a point, an active set and
multipliers of the right signs are drawn first, and ``q`` is chosen so that they satisfy the KKT
conditions, so the optimum and its objective are known exactly without any solver.  Without
either, the solvers' median objective is the reference.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .kinds import Case, Kind
from .schema import Key, check_sides, fail

__all__ = ["KINDS", "planted_qp"]

_KEYS: tuple[Key, ...] = (
    Key("P", "matrix", "Hessian of the objective 1/2 x'Px (symmetric PSD)", "[[4.0, 1.0], [1.0, 2.0]]",
        shape=("n", "n"), definite="psd", generated=True),
    Key("q", "vector", "linear term q'x", "[1.0, 1.0]", shape=("n",), generated=True),
    Key("r", "float", "constant of the objective", "0.0", default=0.0),
    Key("C", "matrix", "constraint rows l <= Cx <= u", "[[1.0, 1.0]]", default=None, shape=("k", "n"),
        generated=True),
    Key("l", "vector", "lower sides of the rows (-inf: none; l = u: an equality)", "[1.0]", default=None,
        shape=("k",), finite=False, generated=True),
    Key("u", "vector", "upper sides of the rows (inf: none)", "[1.0]", default=None, shape=("k",), finite=False,
        generated=True),
    Key("lb", "vector", "lower bounds on x (-inf: none)", "[0.0, 0.0]", default=None, shape=("n",), finite=False,
        generated=True),
    Key("ub", "vector", "upper bounds on x (inf: none)", "[0.7, 0.7]", default=None, shape=("n",), finite=False,
        generated=True),
)

_RANDOM: tuple[Key, ...] = (
    Key("seed", "int", "seed of the generator (numpy default_rng)", "3", minimum=0),
    Key("n", "int", "number of variables", "8", default=8, minimum=1, maximum=2_000),
    Key("equalities", "int", "number of equality rows", "2", default=2, minimum=0, maximum=2_000),
    Key("inequalities", "int", "number of inequality rows (about half of them active at the optimum)", "6",
        default=6, minimum=0, maximum=5_000),
    Key("bounds", "bool", "box every variable (some bounds active at the optimum)", "true", default=True),
    Key("cond", "float", "condition number of P", "100.0", default=100.0, minimum=1.0),
)


def planted_qp(rnd: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    r"""A random strictly convex QP whose optimum ``x*`` is planted through its KKT conditions.

    Draw ``x*``, rows ``C`` and choose sides so that about half of the inequality rows and bounds
    are active at ``x*``; draw multipliers with the sign of the active side (0 elsewhere); then
    :math:`q = -(P x^* + C^\top y + z)` makes ``(x*, y, z)`` a KKT point, and since ``P`` is
    positive definite ``x*`` is the unique minimiser.
    """
    from ..testing import random_spd

    n, me, mi = rnd["n"], rnd["equalities"], rnd["inequalities"]
    P = random_spd(rng, n, rnd["cond"])
    x = rng.standard_normal(n)
    C = rng.standard_normal((me + mi, n))
    Cx = C @ x
    lo, hi = np.full(me + mi, -np.inf), np.full(me + mi, np.inf)
    y = np.zeros(me + mi)
    lo[:me] = hi[:me] = Cx[:me]
    y[:me] = rng.standard_normal(me)
    for i in range(me, me + mi):
        side = rng.integers(3)  # 0: upper active, 1: lower active, 2: inactive (a slack on both sides)
        if side == 0:
            hi[i], lo[i], y[i] = Cx[i], Cx[i] - 1 - rng.random(), rng.random() + 0.1
        elif side == 1:
            lo[i], hi[i], y[i] = Cx[i], Cx[i] + 1 + rng.random(), -(rng.random() + 0.1)
        else:
            lo[i], hi[i] = Cx[i] - 0.5 - rng.random(), Cx[i] + 0.5 + rng.random()
    z = np.zeros(n)
    out: dict[str, Any] = {"P": P}
    if rnd["bounds"]:
        lb, ub = x - 1 - rng.random(n), x + 1 + rng.random(n)
        for j in range(n):
            side = rng.integers(3)
            if side == 0:
                ub[j], z[j] = x[j], rng.random() + 0.1
            elif side == 1:
                lb[j], z[j] = x[j], -(rng.random() + 0.1)
        out.update(lb=lb, ub=ub)
    out["q"] = -(P @ x + C.T @ y + z)
    if me + mi:
        out.update(C=C, l=lo, u=hi)
    out["planted_x"] = x
    return out


def _generate(rnd: dict[str, Any], rng: np.random.Generator) -> dict[str, Any]:
    data = planted_qp(rnd, rng)
    x = data.pop("planted_x")
    data["_planted"] = x
    return data


def _finish(data: dict[str, Any], file: str) -> dict[str, Any]:
    if data.get("C") is not None and data.get("l") is None and data.get("u") is None:
        raise fail(file, "data.C", "constraint rows need their sides: give data.l, data.u or both")
    if data.get("C") is None and (data.get("l") is not None or data.get("u") is not None):
        raise fail(file, "data.l" if data.get("l") is not None else "data.u", "sides given without rows data.C")
    check_sides(file, data, "lb", "ub")
    check_sides(file, data, "l", "u")
    return data


def _build(data: dict[str, Any], expected: dict[str, Any]) -> Case:
    from .. import QP, between, quad

    n = data["q"].size
    qp = QP()
    x = qp.variable("x", n, lb=data.get("lb"), ub=data.get("ub"))
    qp.minimize(0.5 * quad(x, data["P"], name="P") + data["q"] @ x + data["r"])
    C = data.get("C")
    if C is not None:
        k = C.shape[0]
        lo = data.get("l", np.full(k, -np.inf))
        hi = data.get("u", np.full(k, np.inf))
        qp.subject_to(between(lo, C @ x, hi), name="rows")
    prog = qp.compile()
    planted = data.get("_planted")
    if planted is not None:
        return Case(prog, {"x": planted}, prog.objective(planted), "planted optimum (KKT conditions by construction)",
                    extras={"x": planted})
    ref = {} if expected.get("x") is None else {"x": np.asarray(expected["x"], dtype=float)}
    if "x" in ref and ref["x"].size != n:
        raise fail("<problem>", "expected.x", f"must have shape ({n},); got {ref['x'].shape}")
    obj = expected.get("objective")
    what = "expected.objective from the file" if obj is not None else "median objective of the optimal solvers"
    return Case(prog, ref, obj, what)


KINDS = [Kind("qp", "a raw QP as matrices (inline, from an .npz, or a random QP with a planted optimum)",
              "standard form", _KEYS, _build, _RANDOM, _generate, _finish, literal_x=True)]

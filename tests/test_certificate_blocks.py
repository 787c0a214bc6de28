"""The certificate taken block by block (rows, bounds), the free-block shortcut, the remembered norms.

Ground truth: the definitions of :mod:`qpcontrol.solution`'s module docstring evaluated entry by entry in
plain Python floats over the stacked rows and bounds (no numpy reductions, no blocks), and the objective
``1/2 x'Px + q'x + r`` from dense products.
"""

from __future__ import annotations

import gc
import math

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol.program import QuadraticProgram
from qpcontrol._norms import _REMEMBERED
from qpcontrol.solution import RESIDUAL_KEYS, NumpyOps, accepted, certificate, residual_terms, residuals
from qpcontrol.tolerances import EXACT, ROUNDOFF, SOLVER_EPS

TINY = float(np.finfo(np.float64).tiny)


def _by_entries(prog: QuadraticProgram, x, y, z) -> dict[str, float]:
    """The module docstring's certificate, one stacked entry at a time (plain floats)."""
    P, C = prog.P.toarray(), prog.C.toarray()
    n, m = prog.n, prog.m
    act = [sum(C[i, j] * x[j] for j in range(n)) for i in range(m)] + list(x)
    lo, hi = list(prog.l) + list(prog.lb), list(prog.u) + list(prog.ub)
    mult = list(y) + list(z)
    Px = [sum(P[i, j] * x[j] for j in range(n)) for i in range(n)]
    Cty = [sum(C[i, j] * y[i] for i in range(m)) for j in range(n)]
    viol, p_scale = 0.0, TINY
    sides_sum, sides_scale, sign, compl = 0.0, 0.0, 0.0, 0.0
    for a, lo_k, hi_k, w in zip(act, lo, hi, mult):
        viol = max(viol, a - hi_k, lo_k - a)
        p_scale = max(p_scale, abs(a), *(abs(s) for s in (lo_k, hi_k) if math.isfinite(s)))
        plus, minus = max(w, 0.0), max(-w, 0.0)
        if math.isfinite(hi_k):
            sides_sum += hi_k * plus
            sides_scale = max(sides_scale, abs(hi_k * plus))
            compl = max(compl, plus * max(hi_k - a, 0.0))
        else:
            sign = max(sign, plus)
        if math.isfinite(lo_k):
            sides_sum -= lo_k * minus
            sides_scale = max(sides_scale, abs(lo_k * minus))
            compl = max(compl, minus * max(a - lo_k, 0.0))
        else:
            sign = max(sign, minus)
    rd = max(abs(Px[j] + prog.q[j] + Cty[j] + z[j]) for j in range(n))
    xPx, qx = sum(a * b for a, b in zip(x, Px)), sum(a * b for a, b in zip(prog.q, x))
    gap = abs(xPx + qx + sides_sum)
    nP, nC = float(np.abs(P).max()), float(np.abs(C).max()) if m else 0.0
    d_scale = max(max(map(abs, Px)), float(np.abs(prog.q).max()), max(map(abs, Cty)), float(np.abs(z).max()),
                  nP * float(np.abs(x).max()), nC * (float(np.abs(y).max()) if m else 0.0), TINY)
    return {"primal": viol, "primal_scaled": viol / p_scale, "dual": rd, "dual_scaled": rd / d_scale, "gap": gap,
            "gap_scaled": gap / (1.0 + max(abs(xPx), abs(qx), sides_scale)), "complementarity": compl,
            "complementarity_scaled": compl / max(d_scale * p_scale, TINY), "dual_sign": sign / d_scale}


def _program(rng, n, m, free_columns: bool):
    M = rng.standard_normal((n, n))
    C = rng.standard_normal((m, n))
    l = rng.standard_normal(m) - 1
    u = l + rng.random(m) * (rng.random(m) < 0.6)  # equality rows among them
    l[rng.random(m) < 0.3], u[rng.random(m) < 0.3] = -np.inf, np.inf
    if free_columns:
        lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    else:
        lb, ub = -rng.random(n), rng.random(n)
        lb[rng.random(n) < 0.4], ub[rng.random(n) < 0.4] = -np.inf, np.inf
    return QuadraticProgram(P=sp.csc_matrix(M @ M.T), q=rng.standard_normal(n), C=sp.csc_matrix(C), l=l, u=u,
                            lb=lb, ub=ub, r=float(rng.standard_normal()), variables={}, constraints={})


def _close(got: dict[str, float], want: dict[str, float], tol=ROUNDOFF) -> None:
    for k in RESIDUAL_KEYS:
        assert got[k] == want[k] or abs(got[k] - want[k]) <= 64 * tol.rtol * max(1.0, abs(want[k])), (k, got[k], want[k])


@pytest.mark.parametrize("free_columns", [True, False], ids=["free columns", "bounded columns"])
def test_the_blocks_give_the_stacked_definition(rng, free_columns):
    """Every residual, block by block (and the free block's shortcut), equals the stacked definition entry by entry."""
    for _ in range(60):
        n, m = int(rng.integers(1, 7)), int(rng.integers(0, 5))
        prog = _program(rng, n, m, free_columns)
        x, y, z = rng.standard_normal(n), rng.standard_normal(m), rng.standard_normal(n)
        y[rng.random(m) < 0.3], z[rng.random(n) < 0.5] = 0.0, 0.0
        _close(residuals(prog, x, y, z), _by_entries(prog, x, y, z))


class _NoShortcut(NumpyOps):
    free = None  # every block through the general terms


def test_the_free_block_shortcut_changes_no_number(rng):
    """A block with no finite side: the shortcut's terms are those of the general block, to round-off."""
    for _ in range(40):
        n, m = int(rng.integers(1, 8)), int(rng.integers(0, 5))
        prog = _program(rng, n, m, free_columns=True)
        x, y, z = rng.standard_normal(n), rng.standard_normal(m), rng.standard_normal(n)
        z[rng.random(n) < 0.5] = 0.0
        args = (prog.P, prog.q, prog.C, prog.l, prog.u, prog.lb, prog.ub, x, y, z)
        fast, general = residual_terms(NumpyOps, *args), residual_terms(_NoShortcut, *args)
        got = dict(zip(RESIDUAL_KEYS, fast[0] + fast[1]))
        _close(got, dict(zip(RESIDUAL_KEYS, general[0] + general[1])))


def test_a_non_finite_point_is_refused_on_a_free_block(rng):
    """An infinite entry of x (a free column) takes the general terms, and the point is refused."""
    prog = _program(rng, 4, 2, free_columns=True)
    x = rng.standard_normal(4)
    x[1] = np.inf
    with np.errstate(invalid="ignore"):  # inf - inf in the rows' terms: NaN, which no check accepts
        assert not accepted(residuals(prog, x, np.zeros(2), np.zeros(4)), SOLVER_EPS)


def test_the_certificate_objective_is_the_objective(rng):
    for _ in range(20):
        n, m = int(rng.integers(1, 7)), int(rng.integers(0, 4))
        prog = _program(rng, n, m, free_columns=bool(rng.integers(2)))
        x, y, z = rng.standard_normal(n), rng.standard_normal(m), rng.standard_normal(n)
        _, objective = certificate(prog, x, y, z)
        dense = 0.5 * x @ prog.P.toarray() @ x + prog.q @ x + prog.r  # by hand
        assert abs(objective - dense) <= EXACT.rtol * (1.0 + abs(dense))
        _, without = certificate(prog, x, None, None)  # no multipliers: the objective all the same
        assert abs(without - dense) <= EXACT.rtol * (1.0 + abs(dense))


def test_remembered_norms_follow_the_data_and_hold_no_array(rng):
    """The norm of a read-only matrix is remembered while its data lives; new data gets its own, dropped data none."""
    prog = _program(rng, 5, 3, free_columns=False)
    x, y, z = rng.standard_normal(5), rng.standard_normal(3), rng.standard_normal(5)
    first = residuals(prog, x, y, z)
    assert id(prog.C.data) in _REMEMBERED
    scaled = QuadraticProgram(P=prog.P, q=prog.q, C=sp.csc_matrix(1e3 * prog.C.toarray()), l=1e3 * prog.l,
                              u=1e3 * prog.u, lb=prog.lb, ub=prog.ub, variables={}, constraints={})
    _close(residuals(scaled, x, y, z), _by_entries(scaled, x, y, z))  # its own norm, not the first C's
    _close(residuals(prog, x, y, z), first)
    key = id(scaled.C.data)
    del scaled
    gc.collect()
    assert key not in _REMEMBERED or _REMEMBERED[key][0]() is not None  # the entry went with its array

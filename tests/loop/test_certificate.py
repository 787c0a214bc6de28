"""The loop's certificate (qpcontrol.loop.certificate): residual_terms on CasADi symbols against numpy's residuals.

Ground truth: :func:`qpcontrol.solution.residuals` (numpy) on random programs and points, and the
objective computed by hand.
"""

from __future__ import annotations

import numpy as np

from qpcontrol.loop.certificate import certificate_terms
from qpcontrol.solvers.dense import DenseForm

from ..solvers.test_dense import _random_program


def _compiled_certificate(H, A, prog, x, y, z):
    import casadi as ca

    from qpcontrol.solution import RESIDUAL_KEYS

    n, m = H.shape[0], A.shape[0]
    Hs, Ats = ca.SX.sym("H", n, n), ca.SX.sym("At", n, m)
    vs = [ca.SX.sym(k, s) for k, s in (("q", n), ("l", m), ("u", m), ("lb", n), ("ub", n), ("x", n), ("y", m),
                                        ("z", n), ("r", 1))]
    values, objective, _ = certificate_terms(Hs, Ats, *vs)
    f = ca.Function("cert", [Hs, Ats, *vs], [ca.vertcat(*values, objective)])
    out = np.asarray(f(H, A.T, prog.q, prog.l, prog.u, prog.lb, prog.ub, x, y, z, prog.r)).ravel()
    return dict(zip(RESIDUAL_KEYS, out[:-1].tolist())), float(out[-1])


def test_compiled_certificate_equals_the_numpy_residuals(rng):
    """The loop's verdict is residual_terms on CasADi symbols: the same numbers as numpy's residuals, to round-off."""
    from qpcontrol.solution import RESIDUAL_KEYS, residuals
    from qpcontrol.tolerances import ROUNDOFF

    for _ in range(150):
        n, m = int(rng.integers(1, 7)), int(rng.integers(0, 6))
        prog = _random_program(rng, n, m)
        x = rng.standard_normal(n)
        y, z = rng.standard_normal(m), rng.standard_normal(n)
        y[rng.random(m) < 0.3], z[rng.random(n) < 0.3] = 0.0, 0.0  # inactive multipliers
        x[rng.random(n) < 0.2] = 0.0
        form = DenseForm(prog)
        got, objective = _compiled_certificate(form.H, form.A, prog, x, y, z)
        want = residuals(prog, x, y, z)
        assert set(got) == set(RESIDUAL_KEYS)
        for key in RESIDUAL_KEYS:
            assert got[key] == want[key] or abs(got[key] - want[key]) <= ROUNDOFF.rtol * abs(want[key]), key
        dense_value = 0.5 * x @ prog.P.toarray() @ x + prog.q @ x + prog.r  # the objective, by hand
        assert abs(objective - dense_value) <= ROUNDOFF.rtol * (1.0 + abs(dense_value))

"""CasADi's conic plugins through their bound buffers: re-solves after updates against closed forms.

The adapter binds a built solver's inputs and outputs to arrays once and copies new numbers into them
per solve; a re-solve must see every changed number (the cost, the rows' coefficients and sides, the
bounds) and return fresh outputs.  Ground truth: the projection closed form of a separable problem.
"""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol import QP, available_solvers, between, solver_tolerance, sqnorm
from qpcontrol.solvers.casadi_conic import hpipm_scaling

CONIC = [s.name for s in available_solvers("inequality") if s.family == "casadi-conic"]


def _truth(t, hi, w, b):
    """argmin |x - t|^2 s.t. x[:2] <= hi, w . x[2:] = b: a clip and a projection onto a hyperplane."""
    x = t.copy()
    x[:2] = np.minimum(t[:2], hi)
    x[2:] = t[2:] - w * (w @ t[2:] - b) / (w @ w)
    return x


def _draw(rng):
    return {"t": rng.standard_normal(4), "hi": rng.uniform(-0.5, 0.5, 2), "w": rng.uniform(0.5, 2.0, 2),
            "b": np.float64(rng.standard_normal())}


@pytest.mark.parametrize("solver", CONIC)
def test_resolves_after_updates_see_every_changed_number(rng, solver):
    qp = QP()
    x = qp.variable("x", 4)
    vals = _draw(rng)
    t, hi, w, b = (qp.parameter(k, np.shape(v), v) for k, v in vals.items())
    qp.minimize(sqnorm(x - t))
    qp.subject_to(x[:2] <= hi, name="box")
    qp.subject_to(w @ x[2:] == b, name="row")
    tol = solver_tolerance(solver)
    for k in range(4):
        if k:
            vals = _draw(rng)
            qp.update(**vals)
        sol = qp.solve(solver)  # the session's solver, refilled in place after the first
        assert sol.is_optimal, (k, sol.message)
        np.testing.assert_allclose(sol[x], _truth(vals["t"], vals["hi"], vals["w"], float(vals["b"])), rtol=tol.rtol,
                                   atol=tol.atol, err_msg=f"solve {k}")


def test_hpipm_scaling_follows_the_programs_own_magnitudes():
    """s_p: the smallest of the largest equality side, the smallest non-zero inequality side and the cost's
    |q|/max|P| (at least 1); s_d: the largest gradient entry at that scale (at least 1).  A large box does not set
    the scale, and a mixed-scale answer keeps the digits of its small part."""
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x - np.array([1.0, -4e4, 0.0]), np.array([1.0, 2.0, 3.0])))
    qp.subject_to(x[0] <= 250.0)
    qp.subject_to(x[1] >= -1e6)  # a box meaning "no limit"
    # q = -2 W target = (-2, 1.6e5, 0), P = 2 W = diag(2, 4, 6): s_p = min(250, 1.6e5 / 6), s_d = max(1.6e5, 250 * 6)
    assert hpipm_scaling(qp.compile()) == (250.0, 1.6e5)
    qp.subject_to(x[2] == 30.0)  # an equality side below the others: it sets the scale
    assert hpipm_scaling(qp.compile()) == (30.0, 1.6e5)
    small = QP()
    y = small.variable("y", 2)
    small.minimize(sqnorm(y, 1e-3))
    small.subject_to(between(-1e-3, y, 1e-3))
    assert hpipm_scaling(small.compile()) == (1.0, 1.0)


@pytest.mark.skipif("casadi:hpipm" not in {s.name for s in available_solvers()}, reason="casadi:hpipm not installed")
def test_a_binding_stand_in_is_moved_once_for_the_sessions_re_solves(monkeypatch):
    """A free variable far beyond the bounds' scale reaches HPIPM's stand-in box: the first solve moves it out
    and solves again; the re-solves keep it there (no new solver each time) and agree with the exact answer."""
    import casadi as ca

    built = []
    real = ca.conic
    monkeypatch.setattr(ca, "conic", lambda *a, **k: built.append(a[1]) or real(*a, **k))
    qp = QP()
    x = qp.variable("x", 3)
    t = qp.parameter("t", 3, np.array([5e3, 0.5, 0.3]))
    qp.minimize(sqnorm(x - t))
    qp.subject_to(between(-1.0, x[1:], 1.0), name="b")
    tol = solver_tolerance("casadi:hpipm")
    for k in range(5):
        target = np.array([5e3 + k, 0.5, 0.3])
        qp.update(t=target)
        sol = qp.solve("casadi:hpipm")
        assert sol.is_optimal
        np.testing.assert_allclose(sol[x], target, rtol=tol.rtol, atol=tol.atol * 10)
    assert built == ["hpipm", "hpipm"]  # the default stand-in, then the moved one, then only re-solves


@pytest.mark.skipif("casadi:osqp" not in CONIC, reason="needs casadi's osqp plugin")
@pytest.mark.parametrize("key", ["polish", "polishing"])
@pytest.mark.parametrize("active", [False, True])
def test_casadi_osqp_polished_answers_and_prints_nothing_from_c(capfd, key, active):
    """CasADi's OSQP 1.0 prints from C when a polished solve has no active constraint (solvers/silence.py).

    The adapter's empty equality row keeps it silent.  Ground truth: the closed form (a clip of the first two
    coordinates at ``hi``, the rest at ``t``: the row stays slack), and the KKT conditions of
    ``|x - t|^2``: the slack row's multiplier 0, a bound multiplier ``2 (t - x)`` on a clipped coordinate and 0
    elsewhere; the problem's own row only in ``y`` (the empty row's multiplier is dropped).  capfd reads fd 1.
    """
    t, hi, w = np.array([0.3, -0.2, 1.0, 2.0]), np.array([0.1 if active else 5.0, 5.0]), np.array([1.0, 2.0])
    qp = QP()
    x = qp.variable("x", 4)
    qp.minimize(sqnorm(x - t))
    qp.subject_to(x[:2] <= hi, name="box")
    qp.subject_to(between(-10.0, w @ x[2:], 10.0), name="row")  # slack: no row of the problem is active
    sol = qp.solve("casadi:osqp", osqp={key: True, "verbose": False})
    assert sol.is_optimal, sol.message
    tol = solver_tolerance("casadi:osqp")
    truth = t.copy()
    truth[:2] = np.minimum(t[:2], hi)
    np.testing.assert_allclose(sol[x], truth, rtol=tol.rtol, atol=tol.atol)
    assert sol.y.shape == (1,) and abs(sol.y[0]) <= tol.atol  # the problem's own row only, slack: 0
    z = np.asarray(sol.z)
    # d/dx of |x - t|^2 + z x = 0 on the clipped coordinate: z = 2 (t - x) there, 0 elsewhere
    np.testing.assert_allclose(z, np.concatenate([2 * (t[:2] - truth[:2]), [0.0, 0.0]]), rtol=tol.rtol,
                               atol=tol.atol)
    out, err = capfd.readouterr()
    assert out == "" and err == "", out + err

"""Processes (seed eqs. 45-65): models against direct simulation of their defining equations; structured Riccati."""

from __future__ import annotations

import numpy as np
import pytest

from qpcontrol.exceptions import DimensionError, InputError, NonConvexError, QPControlError
from qpcontrol.laws.lqg.processes import dynamic_process, kinematic_process, pseudo_dynamic_process, riccati_structured
from qpcontrol.laws.lqg.riccati import riccati
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

TAU = 0.05


def _costs(rng, n, m, T):
    R = [random_spd(rng, n) for _ in range(T + 1)]
    return R, rng.standard_normal((T + 1, n)), [random_spd(rng, m) for _ in range(T)]


def test_kinematic_process_eq45():
    p = kinematic_process(3, T=4)
    np.testing.assert_array_equal(p.A[0], np.eye(3))
    np.testing.assert_array_equal(p.B[2], np.eye(3))
    np.testing.assert_array_equal(p.a, 0.0)


def test_pseudo_dynamic_B_from_eqs_52_53(rng):
    """Simulating (52)-(53) noise-free gives B = (tau^2, tau), not (tau^2, 1) as (55) prints."""
    d = 2
    p = pseudo_dynamic_process(d, T=1, tau=TAU)
    q, qd, u = rng.standard_normal(d), rng.standard_normal(d), rng.standard_normal(d)
    qd_next = qd + TAU * u  # (53)
    q_next = q + TAU * qd_next  # (52)
    x = np.concatenate([q, qd])
    np.testing.assert_allclose(p.A[0] @ x + p.B[0] @ u, np.concatenate([q_next, qd_next]), rtol=EXACT.rtol)
    B55 = np.vstack([TAU**2 * np.eye(d), np.eye(d)])
    assert np.abs(p.A[0] @ x + B55 @ u - np.concatenate([q_next, qd_next])).max() > 1e-3


def test_noise_covariance_by_sampling(rng):
    """(52)-(53) with eta_q ~ N(0, W^-1), eta_v ~ N(0, Q): the state noise is correlated (errata E11)."""
    d = 2
    W, Q = random_spd(rng, d) * 20, random_spd(rng, d) * 0.5
    p = pseudo_dynamic_process(d, T=1, tau=0.3, W=W, Q=Q)
    N = 400_000
    eta_q = rng.multivariate_normal(np.zeros(d), np.linalg.inv(W), N)
    eta_v = rng.multivariate_normal(np.zeros(d), Q, N)
    xi = np.hstack([eta_q + 0.3 * eta_v, eta_v])
    emp = np.cov(xi.T)
    np.testing.assert_allclose(emp, p.Q[0], atol=0.01)
    block_diag = np.block([[np.linalg.inv(W), np.zeros((d, d))], [np.zeros((d, d)), Q]])
    assert np.abs(emp - block_diag).max() > 0.05


def test_dynamic_process_eq62(rng):
    d, T = 3, 4
    M = [random_spd(rng, d) + np.eye(d) for _ in range(T)]
    F = rng.standard_normal((T, d))
    p = dynamic_process(T, TAU, M, F)
    q, qd, u = rng.standard_normal(d), rng.standard_normal(d), rng.standard_normal(d)
    qdd = np.linalg.solve(M[1], u + F[1])
    qd_next = qd + TAU * qdd
    q_next = q + TAU * qd_next
    np.testing.assert_allclose(p.A[1] @ np.concatenate([q, qd]) + p.a[1] + p.B[1] @ u,
                               np.concatenate([q_next, qd_next]), rtol=EXACT.rtol)


@pytest.mark.parametrize("integrator", ["semi-implicit", "explicit"])
@pytest.mark.parametrize("kind", ["pseudo", "dynamic"])
def test_structured_riccati_equals_general(rng, kind, integrator):
    d, T = 3, 10
    if kind == "pseudo":
        proc = pseudo_dynamic_process(d, T, TAU, W=np.eye(d) * 100, Q=0.01 * np.eye(d), integrator=integrator)
        m = d
    else:
        M = [random_spd(rng, d) + np.eye(d) for _ in range(T)]
        proc = dynamic_process(T, TAU, M, rng.standard_normal((T, d)), Q=0.01 * np.eye(d), integrator=integrator)
        m = d
    prob = proc.problem(*_costs(rng, 2 * d, m, T))
    a, b = riccati(prob), riccati_structured(prob, proc)
    for name in ("V", "v", "c", "K", "k"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), rtol=EXACT.rtol, atol=EXACT.atol, err_msg=name)


def test_notes_eq56_holds_only_for_the_explicit_integrator(rng):
    """Eq. (56) literally (d = 1): it is the recursion for B = (0, tau), not for (54)'s B (errata E12)."""
    T = 1
    for integrator, should_match in (("explicit", True), ("semi-implicit", False)):
        proc = pseudo_dynamic_process(1, T, TAU, integrator=integrator)
        R, r, H = _costs(rng, 2, 1, T)
        prob = proc.problem(R, r, H)
        Vn = prob.R[1]
        V1, V2, V3, V4 = Vn[0, 0], Vn[0, 1], Vn[1, 0], Vn[1, 1]
        col = np.array([[V3], [TAU * V3 + V4]])
        eq56 = (prob.R[0] + Vn + TAU * np.array([[0, V1], [V1, V2 + V3 + TAU * V1]])
                - TAU**2 * col @ col.T / (prob.H[0, 0, 0] + TAU**2 * V4))
        assert np.allclose(eq56, riccati(prob).V[0], rtol=EXACT.rtol, atol=EXACT.atol) == should_match


def test_bad_input():
    with pytest.raises(InputError, match="tau"):
        pseudo_dynamic_process(2, 3, tau=-1.0)
    with pytest.raises(InputError, match="integrator"):
        pseudo_dynamic_process(2, 3, tau=0.1, integrator="rk4")
    with pytest.raises(InputError, match="kinematic|dynamic"):
        p = kinematic_process(2, 3)
        riccati_structured(p.problem(np.eye(2), np.zeros(2), np.eye(2)), p)


@pytest.mark.parametrize("T", [0, -2, 2.5, "3", True, None])
def test_bad_horizon_and_sizes_are_input_errors(T):
    """Sizes must be integers >= 1 (numpy integers accepted); never a raw TypeError or IndexError."""
    M, F = np.eye(2), np.zeros(2)
    with pytest.raises(InputError, match=r"`T` must be an integer >= 1"):
        dynamic_process(T, TAU, M, F)
    with pytest.raises(InputError, match=r"`T` must be an integer >= 1"):
        kinematic_process(2, T)
    with pytest.raises(InputError, match=r"`d` must be an integer >= 1"):
        pseudo_dynamic_process(T if T is not None else 0, 3, TAU)
    np.testing.assert_array_equal(M, np.eye(2))
    assert dynamic_process(np.int64(2), TAU, M, F).T == 2


def test_dynamic_process_bad_masses_named(rng):
    M = [random_spd(rng, 2) for _ in range(3)]
    M[1] = -M[1]
    before = [m.copy() for m in M]
    with pytest.raises(NonConvexError, match=r"^`M\[1\]` must be symmetric positive definite"):
        dynamic_process(3, TAU, M, np.zeros(2))
    for a, b in zip(M, before):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(DimensionError, match=r"`M` must have 3 entries"):
        dynamic_process(3, TAU, [np.eye(2)] * 2, np.zeros(2))
    with pytest.raises(DimensionError, match=r"`F` must have shape \(2,\)"):
        dynamic_process(3, TAU, np.eye(2), np.zeros(3))
    with pytest.raises(QPControlError, match=r"`M` must be a rectangular matrix"):
        dynamic_process(3, TAU, [[1.0, 0.0], [0.0]], np.zeros(2))
    with pytest.raises(InputError, match="takes an LQProblem and a ProcessModel"):
        riccati_structured("problem", pseudo_dynamic_process(2, 3, TAU))



@pytest.mark.parametrize("kind, kwargs, pattern", [
    ("pseudo", {"tau": 1e200}, r"B_t = \[tau\^2 G_t; tau G_t\] overflows for tau = 1e\+200: `tau` is too large"),
    ("pseudo", {"tau": 1e100, "Q": 1e300 * np.eye(2)}, r"noise covariance overflows: `Q` times tau\^2"),
    ("dynamic", {"tau": 1e100, "M": 1e-150 * np.eye(2)}, r"`tau` or `M` \(G = M\^-1\) is too large"),
], ids=["tau", "Q", "tau-M"])
def test_overflowing_process_data_are_refused_by_name(kind, kwargs, pattern):
    """tau = 1e200 used to give a process with inf and NaN entries in B (tau^2 overflows, inf * 0 = NaN)."""
    arrays = {k: v for k, v in kwargs.items() if isinstance(v, np.ndarray)}
    copies = {k: v.copy() for k, v in arrays.items()}
    with pytest.raises(InputError, match=pattern) as info:
        if kind == "pseudo":
            pseudo_dynamic_process(2, 3, **kwargs)
        else:
            dynamic_process(3, kwargs["tau"], kwargs["M"], np.zeros(2))
    assert isinstance(info.value, QPControlError)
    for k, v in arrays.items():
        np.testing.assert_array_equal(v, copies[k])

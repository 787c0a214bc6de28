"""The replayed program after parameter updates against a from-scratch compile of the general path.

Ground truth: ``qp.compile(replay=False)``, the general assembly (the kernels on
scipy.sparse, re-run from the recipe), compared entry by entry as matrices after
random updates of every parameter; plus solves of the replayed program against
closed forms.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import (
    QP, InputError, JointLimits, LQProblem, NonConvexError, between, build_lq_qp, build_multitask_ik_qp, build_operational_space_qp, build_regularized_ik_qp, build_regularized_ik_step_qp, regularized_ik, sqnorm,
)
from qpcontrol.qp import apply, batch_matmul, hstack
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT, HIGH


def _close(a, b, what):
    if sp.issparse(b):
        assert a.shape == b.shape, what
        a, b = a.toarray(), b.toarray()
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape, what
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b), err_msg=what)
    fin = np.isfinite(b)
    np.testing.assert_array_equal(a[~fin], b[~fin], err_msg=what)
    np.testing.assert_allclose(a[fin], b[fin], rtol=0, atol=EXACT.atol * (1 + np.max(np.abs(b[fin]), initial=0)),
                               err_msg=what)


def _same_program(fast, ref):
    for name in ("P", "q", "C", "l", "u", "lb", "ub"):
        _close(getattr(fast, name), getattr(ref, name), name)
    assert fast.r == pytest.approx(ref.r, rel=EXACT.rtol, abs=EXACT.atol)
    assert fast.constraints.keys() == ref.constraints.keys()
    for name, cm in ref.constraints.items():
        mine = fast.constraints[name]
        assert (mine.kind, mine.shape) == (cm.kind, cm.shape), name
        np.testing.assert_array_equal(mine.index, cm.index, err_msg=name)
        if cm.kind == "bounds":
            np.testing.assert_array_equal(mine.owns_lower, cm.owns_lower, err_msg=name)
            np.testing.assert_array_equal(mine.owns_upper, cm.owns_upper, err_msg=name)
    assert fast.variables.keys() == ref.variables.keys()


def _check_updates(qp, update, rng, rounds=4):
    """Compile, then ``rounds`` random updates: the replay equals the general path, the pattern stays."""
    first = qp.compile()
    assert qp.replays
    _same_program(first, qp.compile(replay=False))
    for _ in range(rounds):
        qp.update(**update(rng))
        prog = qp.compile()
        assert qp.replays
        _same_program(prog, qp.compile(replay=False))
        for name in ("P", "C"):  # one sparsity pattern for the life of the problem
            np.testing.assert_array_equal(getattr(prog, name).indptr, getattr(first, name).indptr)
            np.testing.assert_array_equal(getattr(prog, name).indices, getattr(first, name).indices)
    return prog


def _ik_limits(n, rng):
    return JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=-2 * np.ones(n), q_max=2 * np.ones(n), dt=0.5)


def test_regularized_ik_with_limits(rng):
    n, d = 7, 6
    qp = build_regularized_ik_qp(rng.standard_normal((d, n)), rng.standard_normal(d), random_spd(rng, n),
                                 random_spd(rng, d), limits=_ik_limits(n, rng), q=np.zeros(n))
    _check_updates(qp, lambda r: {"J": r.standard_normal((d, n)), "ydot": r.standard_normal(d),
                                  "h": r.standard_normal(n), "q": r.uniform(-2.5, 2.5, n)}, rng)


def test_multitask_ik_with_limits_and_exact_zeros(rng):
    n = 7
    Js = [rng.standard_normal((3, n)), rng.standard_normal((3, n)), np.eye(n)]
    Js[0][0, :3] = 0.0  # exact zeros: the pattern must keep their entries
    qp = build_multitask_ik_qp(Js, [rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(n)],
                               [random_spd(rng, 3), random_spd(rng, 3), np.eye(n)], random_spd(rng, n),
                               limits=_ik_limits(n, rng), q=np.zeros(n))
    _check_updates(qp, lambda r: {"J0": r.standard_normal((3, n)), "J1": r.standard_normal((3, n)),
                                  "ydot0": r.standard_normal(3), "ydot2": r.standard_normal(n),
                                  "q": r.uniform(-2.5, 2.5, n)}, rng)


def test_step_qp_with_a_bilinear_term(rng):
    """(86): J (q - q_prev) multiplies two parameters; the step limits move with q_prev."""
    n, d = 5, 3
    J0 = rng.standard_normal((d, n))
    lim = JointLimits(dq_min=-np.ones(n), dq_max=np.ones(n), q_min=-3 * np.ones(n), q_max=3 * np.ones(n))
    qp = build_regularized_ik_step_qp(lambda q: J0 @ q, lambda q: J0, np.zeros(n), rng.standard_normal(d),
                                      random_spd(rng, n), random_spd(rng, d), limits=lim)
    _check_updates(qp, lambda r: {"J": r.standard_normal((d, n)), "q_prev": r.standard_normal(n),
                                  "phi": r.standard_normal(d), "y": r.standard_normal(d)}, rng)


def test_operational_space_parametric_weight_and_rows(rng):
    """(96): a dense parametric weight H, (h' H) u with two parameters, and parametric rows T u == b."""
    n, d = 4, 2
    qp = build_operational_space_qp(rng.standard_normal((d, n)), rng.standard_normal((d, n)), rng.standard_normal(n),
                                    rng.standard_normal(d), random_spd(rng, n), rng.standard_normal(n),
                                    random_spd(rng, n), rng.standard_normal(n), u_min=-5 * np.ones(n),
                                    u_max=5 * np.ones(n))
    _check_updates(qp, lambda r: {"T": r.standard_normal((d, n)), "b": r.standard_normal(d),
                                  "H": random_spd(r, n), "h": r.standard_normal(n)}, rng)


@pytest.mark.parametrize("layout", ["stagewise", "blocked"])
def test_lq_qp_with_x0_parameter(rng, layout):
    T, n, m = 6, 3, 2
    p = LQProblem(A=[np.eye(n) + 0.1 * rng.standard_normal((n, n)) for _ in range(T)],
                  a=0.1 * rng.standard_normal((T, n)), B=rng.standard_normal((T, n, m)),
                  R=[random_spd(rng, n) for _ in range(T + 1)], r=rng.standard_normal((T + 1, n)),
                  H=[random_spd(rng, m) for _ in range(T)])
    qp = build_lq_qp(p, rng.standard_normal(n), layout=layout)
    prog0 = qp.compile()
    prog = _check_updates(qp, lambda r: {"x0": r.standard_normal(n)}, rng)
    assert prog.P is prog0.P and prog.C is prog0.C  # only l and u depend on x0: the matrices are shared
    # the objective has no parameter: q and r are the general compile's too, not read on symbols
    assert qp._replay.recomputed == ("l", "u") and prog.q is prog0.q and prog.r == prog0.r


def test_only_products_of_parameters_leave_the_affine_map(rng):
    """The numbers a parameter reaches are an affine map but for the products of parameters, counted by hand:
    sqnorm(J x) (J a parameter) gives P's 9 entries (x' J'J x: every pair of columns, J dense), sqnorm(x - t)
    gives r's t't (its P is 2 I, its q is -2 t: affine), h' x is affine, and the row a0 a1 x0 + x1 <= 1 + a0 has
    one product (the coefficient a0 a1; its side 1 + a0 is affine): 9 + 1 + 1 curved numbers.  Every update
    against the general compile (the ground truth) shows the map is exact on the others."""
    qp = QP()
    x = qp.variable("x", 3)
    J, t = qp.parameter("J", (2, 3), rng.standard_normal((2, 3))), qp.parameter("t", 3, rng.standard_normal(3))
    h, a = qp.parameter("h", 3, rng.standard_normal(3)), qp.parameter("a", 2, rng.uniform(1, 2, 2))
    qp.minimize(sqnorm(J @ x) + sqnorm(x - t) + h @ x)
    qp.subject_to((a[0] * a[1]) * x[0] + x[1] <= 1.0 + a[0], name="row")
    _check_updates(qp, lambda r: {"J": r.standard_normal((2, 3)), "t": r.standard_normal(3),
                                  "h": r.standard_normal(3), "a": r.uniform(-2, 2, 2)}, rng, rounds=6)
    replay = qp._replay
    assert replay.curved_at.size == 11
    assert set(replay.recomputed) == {"P", "q", "r", "C", "l", "u"}


def _mpc_window_qp(rng, N, n=4, m=2):
    """The MPC window QP as :func:`~qpcontrol.mpc` builds it: every window datum and x0 a parameter."""
    from qpcontrol import LQLimits
    from qpcontrol.laws.lqg.qp import lq_qp

    p = LQProblem(A=[np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(N)],
                  a=0.1 * rng.standard_normal((N, n)), B=rng.standard_normal((N, n, m)),
                  R=[random_spd(rng, n) for _ in range(N + 1)], r=rng.standard_normal((N + 1, n)),
                  H=[random_spd(rng, m) for _ in range(N)])
    lim = LQLimits(u_min=-0.5, u_max=0.5, x_min=-10.0).resolve(N, n, m)
    qp = lq_qp(p, rng.standard_normal(n), "stagewise", lim,
               frozenset({"A", "B", "a", "R", "r", "H", "u_min", "u_max", "x_min"}))

    def update(r):
        return {"A": np.eye(n) + 0.2 * r.standard_normal((N, n, n)), "B": r.standard_normal((N, n, m)),
                "a": 0.1 * r.standard_normal((N, n)), "r": r.standard_normal((N + 1) * n),
                "R": np.stack([random_spd(r, n) for _ in range(N + 1)]),
                "H": np.stack([random_spd(r, m) for _ in range(N)]), "x0": r.standard_normal(n),
                "u_min": -r.uniform(0.2, 1, N * m), "u_max": r.uniform(0.2, 1, N * m),
                "x_min": -r.uniform(5, 20, (N + 1) * n)}
    return qp, update


@pytest.mark.parametrize("N", [7, 40])
def test_mpc_window_qp_replays_with_the_general_compiles_stage_pattern(rng, N):
    """Stage-wise parametric weights R_t, H_t keep their block-diagonal pattern: the replay serves the MPC QP
    with exactly the pattern of the general compile (HPIPM's stage structure), over random updates."""
    qp, update = _mpc_window_qp(rng, N)
    prog = _check_updates(qp, update, rng)
    ref = qp.compile(replay=False)
    for name in ("P", "C"):
        np.testing.assert_array_equal(getattr(prog, name).indptr, getattr(ref, name).indptr, err_msg=name)
        np.testing.assert_array_equal(getattr(prog, name).indices, getattr(ref, name).indices, err_msg=name)
    n, m = 4, 2
    stage = n + m  # x_t u_t, then x_N: P is block-diagonal by stage, full within a stage's x_t and u_t blocks
    assert prog.P.nnz == (N + 1) * n * n + N * m * m
    rows, cols = prog.P.nonzero()
    assert np.all(rows // stage == cols // stage)


def test_mpc_window_qp_with_diagonal_stage_weights(rng):
    """Diagonal R_t, H_t declared diagonal: parameters of their diagonals, so P keeps the diagonal pattern of the
    general compile and replays; declared as full blocks with diagonal values, the structural pattern (full
    blocks) would exceed the general compile's (which drops the zeros), and the general path serves it."""
    from qpcontrol.laws.lqg.qp import lq_qp

    N, n, m = 12, 4, 2
    p = LQProblem(A=[np.eye(n) + 0.2 * rng.standard_normal((n, n)) for _ in range(N)],
                  a=0.1 * rng.standard_normal((N, n)), B=rng.standard_normal((N, n, m)),
                  R=[np.diag(rng.uniform(0.5, 2, n)) for _ in range(N + 1)], r=rng.standard_normal((N + 1, n)),
                  H=[np.diag(rng.uniform(0.5, 2, m)) for _ in range(N)])
    par = frozenset({"A", "B", "a", "R", "r", "H"})
    qp = lq_qp(p, rng.standard_normal(n), "stagewise", None, par, frozenset({"R", "H"}))

    def update(r):
        return {"A": np.eye(n) + 0.2 * r.standard_normal((N, n, n)), "B": r.standard_normal((N, n, m)),
                "a": 0.1 * r.standard_normal((N, n)), "r": r.standard_normal((N + 1) * n),
                "R": r.uniform(0.5, 2, (N + 1, n)), "H": r.uniform(0.5, 2, (N, m)), "x0": r.standard_normal(n)}

    prog = _check_updates(qp, update, rng)
    ref = qp.compile(replay=False)
    np.testing.assert_array_equal(prog.P.indices, ref.P.indices)
    assert prog.P.nnz == (N + 1) * n + N * m
    full = lq_qp(p, rng.standard_normal(n), "stagewise", None, par)
    full.compile()
    assert not full.replays


def test_parametric_weights_of_every_form(rng):
    """Every form of parametric weight (dense, diagonal, scalar, stage-wise), updated: the general compile's numbers."""
    qp = QP()
    x, X = qp.variable("x", 4), qp.variable("X", (3, 2))
    t = qp.parameter("t", 4, rng.standard_normal(4))
    Wd = qp.parameter("Wd", (4, 4), random_spd(rng, 4))
    wv = qp.parameter("wv", 4, rng.uniform(0.5, 2, 4))
    ws = qp.parameter("ws", (), 2.0)
    Ws = qp.parameter("Ws", (3, 2, 2), np.stack([random_spd(rng, 2) for _ in range(3)]))
    qp.minimize(sqnorm(x - t, Wd) + sqnorm(x, wv) + sqnorm(x[:2] + t[:2], ws) + sqnorm(X - 1.0, Ws))
    _check_updates(qp, lambda r: {"t": r.standard_normal(4), "Wd": random_spd(r, 4), "wv": r.uniform(0.5, 2, 4),
                                  "ws": r.uniform(0.5, 2), "Ws": np.stack([random_spd(r, 2) for _ in range(3)])}, rng)
    assert len(qp._replay.weighted) == 4


def test_parametric_bounds_rows_and_ownership(rng):
    qp = QP()
    x = qp.variable("x", 5)
    lo, hi, b = qp.parameter("lo", 5, -np.ones(5)), qp.parameter("hi", 5, np.ones(5)), qp.parameter("b", 2, np.ones(2))
    A = qp.parameter("A", (2, 5), rng.standard_normal((2, 5)))
    qp.minimize(sqnorm(x - 3.0))
    qp.subject_to(between(lo, x, hi), name="box")
    qp.subject_to(x[1:3] <= 0.5 * hi[1:3], name="tighter")  # owns the upper side where it binds
    qp.subject_to(A @ x <= b, name="rows")
    qp.subject_to(between(-b, A @ x + 1.0, b + 3.0), name="two-sided")
    _check_updates(qp, lambda r: {"lo": -r.uniform(0.5, 2, 5), "hi": r.uniform(0.5, 2, 5), "b": r.uniform(1, 2, 2),
                                  "A": r.standard_normal((2, 5))}, rng)


def test_large_parametric_terms_and_rows(rng):
    """Stage-wise dynamics with parametric matrices: big terms (a dense 120 x 120 weight) and parametric rows of C."""
    T, n = 30, 4
    qp = QP()
    X = qp.variable("X", (T + 1, n))
    A = qp.parameter("A", (T, n, n), np.eye(n) + 0.1 * rng.standard_normal((T, n, n)))
    Y = qp.parameter("Y", (T, n), rng.standard_normal((T, n)))
    W = random_spd(rng, T * n)
    qp.minimize(sqnorm(batch_matmul(A, X[:-1]) - Y) + sqnorm(batch_matmul(A, X[1:]) - X[:-1], W)
                + sqnorm(X, 0.1))
    qp.subject_to(batch_matmul(A, X[:-1]) - X[1:] <= Y, name="dynamics")
    prog = _check_updates(qp, lambda r: {"A": np.eye(n) + 0.1 * r.standard_normal((T, n, n)),
                                         "Y": r.standard_normal((T, n))}, rng, rounds=2)
    assert "P" in qp._replay.merges and "C" in qp._replay.merges  # both recomputed
    assert prog.P.nnz > 0


def test_replayed_solves_track_the_closed_form(rng):
    n, d = 6, 4
    W, C = random_spd(rng, n), random_spd(rng, d)
    qp = build_regularized_ik_qp(rng.standard_normal((d, n)), rng.standard_normal(d), W, C)
    for _ in range(5):
        J, y, h = rng.standard_normal((d, n)), rng.standard_normal(d), rng.standard_normal(n)
        qp.update(J=J, ydot=y, h=h)
        sol = qp.solve("daqp", raise_on_failure=True)
        np.testing.assert_allclose(sol[qp.variables["dq"]], regularized_ik(J, y, W, C, h), rtol=HIGH.rtol,
                                   atol=HIGH.atol)


def test_programs_are_never_mutated_by_later_updates(rng):
    qp = build_regularized_ik_qp(rng.standard_normal((3, 4)), rng.standard_normal(3), np.eye(4), np.eye(3),
                                 limits=_ik_limits(4, rng), q=np.zeros(4))
    first = qp.compile()
    saved = {k: (getattr(first, k).toarray() if sp.issparse(getattr(first, k)) else getattr(first, k).copy())
             for k in ("P", "q", "C", "l", "u", "lb", "ub")}
    qp.update(J=rng.standard_normal((3, 4)), ydot=rng.standard_normal(3), q=rng.standard_normal(4))
    assert qp.compile() is not first
    for k, v in saved.items():
        now = getattr(first, k)
        np.testing.assert_array_equal(now.toarray() if sp.issparse(now) else now, v)


def test_an_indefinite_parametric_weight_is_refused_and_changes_nothing(rng):
    qp = QP()
    x = qp.variable("x", 3)
    Wp = qp.parameter("W", (3, 3), np.eye(3))
    t = qp.parameter("t", 3, np.ones(3))
    qp.minimize(sqnorm(x - t, Wp))
    qp.compile()
    bad = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(NonConvexError, match=r"positive semidefinite; smallest eigenvalue -1"):
        qp.update(W=bad)  # refused at the update, before anything changes
    np.testing.assert_array_equal(Wp.value, np.eye(3))
    np.testing.assert_array_equal(bad, np.diag([1.0, -1.0, 1.0]))  # the caller's array is untouched
    W2 = random_spd(rng, 3)
    qp.update(W=W2, t=[1.0, 2.0, 3.0])
    sol = qp.solve("clarabel")
    fresh = QP()
    y = fresh.variable("x", 3)
    fresh.minimize(sqnorm(y - np.array([1.0, 2.0, 3.0]), W2))
    _same_program(qp.compile(), fresh.compile())
    np.testing.assert_allclose(sol[x], [1.0, 2.0, 3.0], rtol=HIGH.rtol, atol=HIGH.atol)


def test_overflowing_parameters_are_refused(rng):
    qp = QP()
    x = qp.variable("x", 2)
    J = qp.parameter("J", (2, 2), np.eye(2))
    qp.minimize(sqnorm(J @ x - 1.0))
    qp.compile()
    qp.update(J=np.full((2, 2), 1e200))
    with pytest.raises(InputError, match="`P` has non-finite entries"):
        qp.compile()


def test_an_overflow_to_nan_in_a_side_is_refused_as_on_the_general_path():
    """inf - inf in a product of parameters: both paths refuse it (InputError), and a later finite update answers."""
    qp = QP()
    x = qp.variable("x", 2)
    a = qp.parameter("a", 2, np.ones(2))
    qp.minimize(sqnorm(x - 1.0))
    qp.subject_to(x <= a * a - a * a, name="side")
    qp.subject_to(x[0] + x[1] <= a[0] * a[0] - a[1] * a[1], name="row")
    qp.compile()
    assert qp.replays
    qp.update(a=np.array([1.0, 1e200]))  # beyond replay.HUGE: the general compile's own refusal, word for word
    with pytest.raises(InputError) as general:
        qp.compile(replay=False)
    with pytest.raises(InputError, match=re.escape(str(general.value))):
        qp.compile()
    qp.update(a=np.array([2.0, 1.0]))
    _same_program(qp.compile(), qp.compile(replay=False))


def test_problems_the_replay_does_not_cover_use_the_general_path(rng):
    import casadi as ca

    plain = QP()
    x = plain.variable("x", 2)
    plain.minimize(sqnorm(x - 1.0))
    plain.compile()
    assert not plain.replays  # nothing to replay
    nlp = QP()
    z = nlp.variable("z", 2)
    t = nlp.parameter("t", 2, np.zeros(2))
    s = ca.SX.sym("s", 2)
    nlp.minimize(sqnorm(apply(ca.Function("f", [s], [ca.sin(s)]), z) - t))
    nlp.compile()
    assert not nlp.replays


def test_adding_a_constraint_rebuilds_the_replay(rng):
    qp = QP()
    x = qp.variable("x", 3)
    t = qp.parameter("t", 3, np.zeros(3))
    qp.minimize(sqnorm(x - t))
    qp.compile()
    qp.subject_to(x <= 0.5, name="cap")
    qp.update(t=[1.0, 0.0, 1.0])
    _same_program(qp.compile(), qp.compile(replay=False))
    np.testing.assert_allclose(qp.solve("daqp")[x], [0.5, 0.0, 0.5], atol=HIGH.atol)


def test_an_unreadable_expression_falls_back_to_the_general_path_and_a_bug_is_raised(rng, monkeypatch):
    """What the symbolic reading does not cover (Unsupported) takes the general compile; any other error is a bug."""
    from qpcontrol.qp import symbolic

    def unsupported(self, e):
        raise symbolic.Unsupported("no rule")

    monkeypatch.setattr(symbolic.Symbolic, "node", unsupported)
    qp = build_regularized_ik_qp(rng.standard_normal((3, 4)), rng.standard_normal(3), np.eye(4), np.eye(3))
    prog = qp.compile()
    assert not qp.replays
    _same_program(prog, qp.compile(replay=False))
    qp.update(J=rng.standard_normal((3, 4)))
    _same_program(qp.compile(), qp.compile(replay=False))

    def broken(self, e):
        raise RuntimeError("a bug of the symbolic reading")

    monkeypatch.setattr(symbolic.Symbolic, "node", broken)
    other = build_regularized_ik_qp(rng.standard_normal((3, 4)), rng.standard_normal(3), np.eye(4), np.eye(3))
    J0 = other.parameters["J"].value.copy()
    other.compile()  # a first compile is the general path: the replay is traced at the first update
    with pytest.raises(RuntimeError, match="a bug of the symbolic reading"):  # never a silent slowdown
        other.update(J=rng.standard_normal((3, 4)))
    np.testing.assert_array_equal(other.parameters["J"].value, J0)  # and the update changed nothing


def test_matrix_parameters_on_the_right_and_in_a_set_layout(rng):
    qp = QP()
    x, X = qp.variable("x", 3), qp.variable("X", (2, 3))
    R = qp.parameter("R", (3, 2), rng.standard_normal((3, 2)))
    S = qp.parameter("S", (3, 3), rng.standard_normal((3, 3)))
    t = qp.parameter("t", 2, rng.standard_normal(2))
    qp.minimize(sqnorm(x @ R - t) + sqnorm(X @ S + 1.0, 0.5) + sqnorm(x, 0.1))
    qp.subject_to(X @ R <= 1.0, name="right rows")
    qp.set_layout([X, x])  # the flat order is X first: positions go through the column map
    _check_updates(qp, lambda r: {"R": r.standard_normal((3, 2)), "S": r.standard_normal((3, 3)),
                                  "t": r.standard_normal(2)}, rng)


def test_replayed_programs_are_read_only(rng):
    qp = build_regularized_ik_qp(rng.standard_normal((3, 5)), rng.standard_normal(3), random_spd(rng, 5),
                                 random_spd(rng, 3), limits=_ik_limits(5, rng), q=np.zeros(5))
    for _ in range(3):
        qp.update(ydot=rng.standard_normal(3))
        prog = qp.compile()
        for a in (prog.q, prog.lb, prog.ub, prog.l, prog.u, prog.P.data, prog.C.data):
            assert not a.flags.writeable


def test_a_replayed_problem_deep_copies_and_pickles_its_replay(rng):
    import copy
    import pickle

    qp = build_regularized_ik_qp(rng.standard_normal((3, 5)), rng.standard_normal(3), random_spd(rng, 5),
                                 random_spd(rng, 3), limits=_ik_limits(5, rng), q=np.zeros(5))
    for _ in range(3):
        qp.update(ydot=rng.standard_normal(3))
        qp.compile()
    twin = copy.deepcopy(qp)
    _same_program(pickle.loads(pickle.dumps(qp._replay)).program(), qp.compile(replay=False))
    y = rng.standard_normal(3)
    twin.update(ydot=y)
    qp.update(ydot=y)
    np.testing.assert_allclose(twin.solve("daqp")[twin.variables["dq"]], qp.solve("daqp")[qp.variables["dq"]],
                               rtol=EXACT.rtol, atol=EXACT.atol)


def test_parameters_of_another_problem_are_refused():
    """A compile is cached on this problem's parameter versions: a foreign parameter would go stale."""
    other = QP()
    p = other.parameter("p", 2, np.ones(2))
    qp = QP()
    x = qp.variable("x", 2)
    with pytest.raises(InputError, match="parameter 'p' of another problem"):
        qp.minimize(sqnorm(x - p))
    with pytest.raises(InputError, match="parameter 'W' of another problem"):
        qp.minimize(sqnorm(x, other.parameter("W", 2, np.ones(2))))
    with pytest.raises(InputError, match="parameter 'p' of another problem"):
        qp.subject_to(x <= p)
    assert qp.constraints == [] and not qp.objective.terms


def test_update_before_any_variable_is_declared():
    qp = QP()
    qp.parameter("p", 2, np.zeros(2))
    qp.update(p=np.ones(2))
    np.testing.assert_array_equal(qp.parameters["p"].value, np.ones(2))


def test_tied_bound_sides_are_owned_by_the_first_constraint(rng):  # on both paths
    """Two constraints give the same side of a column: the first one owns it, as in the general compile."""
    qp = QP()
    x = qp.variable("x", 4)
    c = qp.parameter("c", 4, np.ones(4))
    qp.minimize(sqnorm(x - 3.0))
    qp.subject_to(x <= 1.0, name="box")
    qp.subject_to(x[1:3] <= c[1:3], name="second")
    qp.subject_to(x[::-1] >= -c, name="reversed")
    _check_updates(qp, lambda r: {"c": np.where(r.random(4) < 0.5, 1.0, r.uniform(0.5, 2, 4))}, rng, rounds=8)
    qp.update(c=np.ones(4))
    sol = qp.solve("daqp")
    assert np.all(sol.dual("second") == 0.0) and np.all(sol.dual("box") > 0)


def test_a_problem_with_parameter_arithmetic_pickles_and_its_copy_answers_alike(rng):
    """Every kernel's recipe is a module-level function (no lambda): pickle.dumps(qp) works, before and after the
    replay exists, and the copy's answers after the same updates are the original's."""
    import pickle

    qp = QP()
    x, X = qp.variable("x", 3), qp.variable("X", (2, 3))
    p, J = qp.parameter("p", 3, np.ones(3)), qp.parameter("J", (2, 3), rng.standard_normal((2, 3)))
    A = qp.parameter("A", (2, 3, 3), rng.standard_normal((2, 3, 3)))
    qp.minimize(sqnorm(J @ x - p[:2]) + sqnorm(x / (2.0 + p * p), 0.3) + sqnorm(batch_matmul(A, X) - 1.0)
                + sqnorm(hstack([X[0], x]) - p[0]) + sqnorm(X.sum(axis=0) * p))
    qp.subject_to(between(-p - 1.0, x, p + 1.0), name="box")
    qp.subject_to(p[1] * x[0] + x[1:] @ np.ones(2) <= 2.0, name="row")
    copies = [pickle.loads(pickle.dumps(qp))]
    qp.update(p=rng.uniform(0.5, 2, 3))
    qp.compile()
    assert qp.replays
    copies.append(pickle.loads(pickle.dumps(qp)))
    for _ in range(3):
        v = {"p": rng.uniform(0.5, 2, 3), "J": rng.standard_normal((2, 3)), "A": rng.standard_normal((2, 3, 3))}
        qp.update(**v)
        want = qp.solve("daqp")
        for c in copies:
            c.update(**v)
            got = c.solve("daqp")
            np.testing.assert_allclose(got.x, want.x, rtol=EXACT.rtol, atol=EXACT.atol)
            _same_program(c.compile(), qp.compile(replay=False))


def test_an_intermediate_overflow_that_cancels_below_huge_gives_the_exact_number():
    """(a a a) - (a a a) and 0 (a a a) at a = 1e120: the numbers are 0 in exact arithmetic; the general compile's
    floating point overflows in a a a and reports NaN, the replay's symbols (simplified by CasADi) give the exact 0.
    A documented difference, below replay.HUGE only; at values the arithmetic does not overflow the two agree, and
    beyond HUGE the general compile answers (next test)."""
    from qpcontrol.qp.replay import HUGE

    for side in ("difference", "zero times"):
        qp = QP()
        x = qp.variable("x", 2)
        a = qp.parameter("a", 2, np.ones(2))
        e = (a * a) * a
        if side == "difference":
            qp.subject_to(x[0] + x[1] <= (e - e)[0] + 1.0, name="row")
        else:
            qp.subject_to(x <= e * np.array([0.0, 1.0]) + 1.0, name="side")
        qp.minimize(sqnorm(x - 1.0))
        qp.compile()
        qp.update(a=np.array([2.0, 2.0]))
        _same_program(qp.compile(), qp.compile(replay=False))
        assert qp.replays
        assert 1e120 < HUGE
        qp.update(a=np.array([1e120, 1.0]))
        with pytest.raises(InputError, match="NaN"):
            qp.compile(replay=False)
        prog = qp.compile()
        if side == "difference":
            np.testing.assert_array_equal(prog.u, [1.0])
        else:
            np.testing.assert_array_equal(prog.ub, [1.0, 2.0])
        qp.update(a=np.array([2.0, 1.0]))
        _same_program(qp.compile(), qp.compile(replay=False))


def test_a_value_beyond_huge_then_an_ordinary_one_keeps_the_replays_pattern(rng):
    """Beyond HUGE the general compile answers, on its own (narrower) pattern; the next replayed program must be
    on the replay's pattern again, not the general one's with the replay's numbers."""
    qp = QP()
    x = qp.variable("x", 4)
    D = qp.parameter("D", (4, 4), np.diag([1.0, 2.0, 3.0, 4.0]))
    t = qp.parameter("t", 4, np.zeros(4))
    qp.minimize(sqnorm(x - t, D))
    qp.compile()
    qp.update(t=np.ones(4))
    P1 = qp.compile().P
    qp.update(t=2 * np.ones(4))
    assert qp.compile().P is P1  # unchanged numbers: the same matrix (a solver session recognises it)
    qp.update(t=np.array([1e151, 0.0, 0.0, 0.0]))
    qp.compile()
    qp.update(t=np.ones(4), D=np.eye(4) + 0.1)
    _same_program(qp.compile(), qp.compile(replay=False))
    assert qp.solve("osqp").status == "optimal"

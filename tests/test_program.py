"""The standard forms are plain records: they pickle, solve in another process, and validate their shapes."""

from __future__ import annotations

import pickle
from concurrent.futures import ProcessPoolExecutor

import casadi as ca
import multiprocessing
import numpy as np
import pytest
import scipy.sparse as sp

from qpcontrol import (
    QP, DimensionError, InputError, NonConvexError, NonlinearProgram, QuadraticProgram, between, solve, sqnorm,
)
from qpcontrol.qp import apply
from qpcontrol.tolerances import EXACT


def _problem(rng):
    qp = QP()
    x = qp.variable("x", 4)
    A = rng.standard_normal((2, 4))
    qp.minimize(sqnorm(x - rng.standard_normal(4)) + 1.5)
    qp.subject_to(between(-0.2, A @ x, 0.3), name="rows")
    qp.subject_to(x <= 0.4, name="box")
    return qp, x


def _solve_remote(blob: bytes) -> tuple[str, np.ndarray, float]:
    sol = solve(pickle.loads(blob), "clarabel")
    return sol.status.value, sol.x, sol.objective


def test_quadratic_program_holds_no_dsl_objects_and_pickles(rng):
    qp, _ = _problem(rng)
    prog = qp.compile()
    assert isinstance(prog, QuadraticProgram)
    back = pickle.loads(pickle.dumps(prog))
    for name in ("P", "C"):
        assert (getattr(back, name) != getattr(prog, name)).nnz == 0
    for name in ("q", "l", "u", "lb", "ub"):
        np.testing.assert_array_equal(getattr(back, name), getattr(prog, name))
    assert back.r == prog.r and set(back.constraints) == {"rows", "box"}


def test_program_solved_in_another_process_gives_the_same_answer(rng):
    qp, x = _problem(rng)
    local = qp.solve("clarabel")
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter: nothing shared but the bytes
    with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
        status, xr, obj = pool.submit(_solve_remote, pickle.dumps(qp.compile())).result(timeout=120)
    assert status == "optimal"
    np.testing.assert_allclose(xr, local.x, rtol=EXACT.rtol, atol=EXACT.atol)
    assert obj == pytest.approx(local.objective, rel=EXACT.rtol, abs=EXACT.atol)


def test_solution_of_a_bare_program_is_read_by_variable_name(rng):
    qp, x = _problem(rng)
    sol = solve(qp.compile(), "clarabel")
    np.testing.assert_array_equal(sol["x"], sol.x[qp.compile().variables["x"]])
    with pytest.raises(InputError, match="no modelling-DSL evaluator"):
        sol[x]


def test_nonlinear_program_pickles_and_solves(rng):
    q = ca.SX.sym("q", 2)
    phi = ca.Function("phi", [q], [ca.vertcat(ca.sin(q[0]) + q[1], q[1] ** 2)])
    qp = QP()
    x = qp.variable("x", 2)
    qp.minimize(sqnorm(apply(phi, x) - np.array([0.3, 0.2])) + 1e-2 * sqnorm(x))
    prog = qp.compile()
    assert isinstance(prog, NonlinearProgram)
    back = pickle.loads(pickle.dumps(prog))
    a, b = solve(prog, "casadi:ipopt"), solve(back, "casadi:ipopt")
    assert a.is_optimal and b.is_optimal
    np.testing.assert_allclose(a.x, b.x, rtol=EXACT.rtol, atol=EXACT.atol)


def test_record_validates_its_shapes():
    good = dict(P=sp.csc_matrix(np.eye(2)), q=np.zeros(2), r=0.0, C=sp.csc_matrix((0, 2)), l=np.zeros(0),
                u=np.zeros(0), lb=np.full(2, -np.inf), ub=np.full(2, np.inf), variables={"x": np.arange(2)},
                constraints={})
    QuadraticProgram(**good)
    with pytest.raises(DimensionError, match="`P` must be a sparse \\(2, 2\\)"):
        QuadraticProgram(**{**good, "P": sp.csc_matrix(np.eye(3))})
    with pytest.raises(DimensionError, match="`lb` must have shape \\(2,\\)"):
        QuadraticProgram(**{**good, "lb": np.zeros(3)})
    with pytest.raises(InputError, match="`q` and `r` must be finite"):
        QuadraticProgram(**{**good, "q": np.array([np.nan, 0.0])})


def _record(**changes):
    base = dict(P=sp.csc_matrix(np.eye(2)), q=np.zeros(2), r=0.0, C=sp.csc_matrix((0, 2)), l=np.zeros(0),
                u=np.zeros(0), lb=np.full(2, -np.inf), ub=np.full(2, np.inf), variables={"x": np.arange(2)},
                constraints={})
    return QuadraticProgram(**{**base, **changes})


@pytest.mark.parametrize("changes, exc, message", [
    (dict(P=sp.csc_matrix(np.array([[2.0, 1.0], [0.0, 2.0]]))), InputError, "`P` must be symmetric"),
    (dict(P=sp.csc_matrix(np.diag([1.0, -1.0]))), NonConvexError, "`P` must be positive semidefinite"),
    (dict(q=np.array([1j, 0.0])), InputError, "`q` must be real numeric"),
    (dict(lb=np.array([np.inf, 0.0])), InputError, r"`lb\[0\]` is \+inf"),
    (dict(C=sp.csc_matrix(np.ones((1, 2))), l=np.array([np.inf]), u=np.array([np.inf])), InputError, r"`l\[0\]` is \+inf"),
])
def test_hand_made_record_is_checked(changes, exc, message):
    with pytest.raises(exc, match=message):
        _record(**changes)


def test_indefinite_record_can_only_be_trusted_explicitly():
    prog = _record(P=sp.csc_matrix(np.diag([1.0, -1.0])), convexity="trust", lb=-np.ones(2), ub=np.ones(2))
    assert prog.convexity == "trust"  # the caller vouches; KKT residuals then certify a stationary point only


def test_compiled_program_and_solution_are_read_only(rng):
    qp, x = _problem(rng)
    prog = qp.compile()
    for arr in (prog.q, prog.l, prog.u, prog.lb, prog.ub, prog.P.data, prog.C.data):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1e3
    sol = qp.solve("clarabel")
    with pytest.raises(ValueError, match="read-only"):
        sol.x[0] = 1e3
    np.testing.assert_allclose(qp.solve("clarabel")[x], sol[x], atol=EXACT.atol)


def test_record_freezes_a_copy_and_leaves_the_callers_arrays_writeable():
    P, q, lb = sp.csc_matrix(np.eye(2)), np.array([1.0, -1.0]), np.full(2, -np.inf)
    before = (P.data.copy(), q.copy(), lb.copy())
    prog = _record(P=P, q=q, lb=lb)
    for mine, kept in ((q, prog.q), (lb, prog.lb), (P.data, prog.P.data)):
        assert mine.flags.writeable and not kept.flags.writeable
        assert not np.shares_memory(mine, kept)
    q[0] = 2.0  # the caller may go on using its own array
    assert prog.q[0] == before[1][0]
    np.testing.assert_array_equal(P.data, before[0])


def test_record_shares_an_array_that_is_already_read_only():
    q = np.array([1.0, -1.0])
    q.setflags(write=False)
    assert _record(q=q).q is q  # no copy where nothing can change it (the DSL's arrays)


def test_record_copies_a_read_only_view_of_a_writeable_buffer_and_integer_data():
    """A read-only view can still change through its buffer (the reviewer's stale OSQP vector and remembered
    norm); integer data becomes float64 (daqp and scs blamed their settings for an int64 P)."""
    from qpcontrol._norms import largest

    buf = np.array([1.0, -1.0])
    view = buf.view()
    view.setflags(write=False)
    data = np.array([1e6, 1e6])
    Pv = sp.csc_matrix((data.view(), np.arange(2), np.arange(3)), shape=(2, 2))
    Pv.data.setflags(write=False)
    prog = _record(q=view, P=Pv)
    assert not np.shares_memory(prog.q, buf) and not np.shares_memory(prog.P.data, data)
    buf[:] = 9.0
    data[:] = 1.0
    assert prog.q.tolist() == [1.0, -1.0] and largest(prog.P) == 1e6 and largest(Pv) == 1.0
    ints = _record(q=np.array([1, -1]), P=sp.csc_matrix(np.eye(2, dtype=np.int64)))
    assert ints.q.dtype == np.float64 and ints.P.dtype == np.float64
    for solver in ("daqp", "scs", "osqp"):
        np.testing.assert_allclose(solve(ints, solver)["x"], [-1.0, 1.0], atol=1e-5)


@pytest.mark.parametrize("changes, exc, message", [
    (dict(lb=np.array([1.0, 0.0]), ub=np.array([0.0, 1.0])), InputError, r"`lb` must not exceed `ub`: lb\[0\] = 1 > ub\[0\] = 0"),
    (dict(C=sp.csc_matrix(np.ones((1, 2))), l=np.array([2.0]), u=np.array([1.0])), InputError,
     r"`l` must not exceed `u`: l\[0\] = 2 > u\[0\] = 1"),
    (dict(P=sp.csc_matrix((0, 0)), q=np.zeros(0), C=sp.csc_matrix((0, 0)), lb=np.zeros(0), ub=np.zeros(0),
          variables={}), DimensionError, r"`q` must have at least one entry"),
    (dict(variables={"x": np.array([0, 5])}), DimensionError, r"`variables\['x'\]` must hold integer positions in \[0, 2\)"),
    (dict(variables={"x": np.array([0.0, 1.0])}), DimensionError, r"`variables\['x'\]` must hold integer positions"),
])
def test_hand_made_record_refuses_wrong_sides_and_positions(changes, exc, message):
    with pytest.raises(exc, match=message):
        _record(**changes)


def test_trusted_record_keeps_contradictory_sides_for_the_solver_layer_to_name():
    prog = _record(lb=np.array([1.0, 0.0]), ub=np.array([0.0, 1.0]), convexity="trust")
    sol = solve(prog, "clarabel")
    assert sol.status.value == "infeasible" and "x[0]: lower bound 1 > upper bound 0" in sol.message


def test_the_dsl_hands_over_read_only_arrays_so_its_build_copies_nothing(rng, monkeypatch):
    """Freezing a copy of writeable input must not cost the DSL's build (the LQ QP's 200 000 nonzeros)."""
    seen = []
    post_init = QuadraticProgram.__post_init__

    def spy(self):
        seen.append([getattr(self, k).flags.writeable for k in ("q", "l", "u", "lb", "ub")]
                    + [getattr(self, k).data.flags.writeable for k in ("P", "C")])
        post_init(self)

    monkeypatch.setattr(QuadraticProgram, "__post_init__", spy)
    qp, _ = _problem(rng)
    qp.compile()
    assert seen == [[False] * 7]

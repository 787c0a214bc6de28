"""Session-kept dense forms: refilled in place for one pattern, rebuilt for another."""

from __future__ import annotations

import copy

import numpy as np
import scipy.sparse as sp

from qpcontrol.program import QuadraticProgram
from qpcontrol.solvers.dense import DENSE_MAX, DenseForm, dense_form


def _prog(P, C):
    n, m = P.shape[0], C.shape[0]
    # convexity="trust": these records only test densification (random data, not a convex problem)
    return QuadraticProgram(P=sp.csc_matrix(P), q=np.zeros(n), C=sp.csc_matrix(C), l=-np.ones(m), u=np.ones(m),
                            lb=np.full(n, -np.inf), ub=np.full(n, np.inf), variables={}, constraints={},
                            convexity="trust")


def test_refill_equals_a_fresh_densification(rng):
    P = sp.random(5, 5, density=0.5, random_state=3, format="csc")
    P = sp.csc_matrix(P + P.T)
    C = sp.random(3, 5, density=0.5, random_state=4, format="csc")
    form = DenseForm(_prog(P, C))
    np.testing.assert_array_equal(form.H, P.toarray())
    P2, C2 = copy.copy(P), copy.copy(C)  # the same pattern arrays, other numbers
    P2.data, C2.data = rng.standard_normal(P.nnz), rng.standard_normal(C.nnz)
    prog2 = _prog(P2, C2)
    assert form.matches(prog2)
    again = dense_form(prog2, form)
    assert again is form
    np.testing.assert_array_equal(again.H, prog2.P.toarray())
    np.testing.assert_array_equal(again.A, prog2.C.toarray())


def test_another_pattern_gets_a_new_form(rng):
    form = DenseForm(_prog(sp.identity(4), sp.csc_matrix(np.ones((2, 4)))))
    other = _prog(sp.csc_matrix(np.ones((4, 4))), sp.csc_matrix(np.ones((2, 4))))
    assert not form.matches(other)
    new = dense_form(other, form)
    assert new is not form
    np.testing.assert_array_equal(new.H, np.ones((4, 4)))


def test_large_programs_are_not_densified():
    n = int(np.sqrt(DENSE_MAX)) + 1
    assert dense_form(_prog(sp.identity(n, format="csc"), sp.csc_matrix((0, n))), None) is None


def _random_program(rng, n, m):
    M = rng.standard_normal((n, n))
    C = rng.standard_normal((m, n))
    C[:, rng.random(n) < 0.3] = 0.0  # explicit structure: some columns untouched by the rows
    l = rng.standard_normal(m) - 1
    u = l + rng.random(m) * (rng.random(m) < 0.8)  # some equality rows
    l[rng.random(m) < 0.3], u[rng.random(m) < 0.3] = -np.inf, np.inf
    lb, ub = -rng.random(n), rng.random(n)
    lb[rng.random(n) < 0.4], ub[rng.random(n) < 0.4] = -np.inf, np.inf
    return QuadraticProgram(P=sp.csc_matrix(M @ M.T), q=rng.standard_normal(n), C=sp.csc_matrix(C), l=l, u=u,
                            lb=lb, ub=ub, r=float(rng.standard_normal()), variables={}, constraints={})


def test_threads_get_their_own_certificates(rng):
    """Two same-size problems certified from two threads at once: each answer judged on its own data."""
    import threading

    from qpcontrol.solution import residuals

    progs = [_random_program(rng, 4, 2) for _ in range(2)]
    points = [(rng.standard_normal(4), rng.standard_normal(2), rng.standard_normal(4)) for _ in range(2)]
    forms = [DenseForm(p) for p in progs]
    wrong = []

    def work(i):
        want = residuals(progs[i], *points[i])
        for _ in range(2000):
            got, _ = forms[i].residuals(progs[i], *points[i])
            if any(abs(got[k] - want[k]) > 1e-12 * max(1.0, abs(want[k])) for k in want):
                wrong.append(i)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not wrong

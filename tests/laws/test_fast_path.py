"""The fast path of the soft closed forms (laws/_fast_path.py): it is taken, it equals independent brute force,
its memo is keyed by content (a weight mutated in place is validated again), and every bad input still raises the
full path's error, naming the argument, with the inputs unchanged.

Ground truths: a dense solve of the stationarity condition with explicit numpy inverses, and numpy lstsq of the
stacked system whitened by eigendecomposition square roots; never the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

import qpcontrol.laws._fast_path as fp
import qpcontrol.laws.ik.multitask as mt
import qpcontrol.laws.ik.regularized as rg
import qpcontrol.laws.quadratic_loss as ql
from qpcontrol import (
    DimensionError, InputError, NonConvexError, multitask_ik, quadratic_loss_minimizer, regularized_ik,
)
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from . import exact
from .ik import kkt_solve

inv = np.linalg.inv


@pytest.fixture(autouse=True)
def cold_memo():
    """Every test starts (and leaves) with an empty memo."""
    fp.clear_memo()
    yield
    fp.clear_memo()


def _tasks(rng, dims=(2, 1, 3), n=4, scale=1.0):
    Js = [rng.standard_normal((d, n)) for d in dims]
    ydots = [rng.standard_normal(d) for d in dims]
    Cs = [scale * random_spd(rng, d) for d in dims]
    return Js, ydots, Cs, random_spd(rng, n), rng.standard_normal(n)


def normal_truth(Js, ydots, Cs, W, h):
    """Stationarity of (88) with J_i, by explicit inverses: (W + sum J'C^-1 J) dq = W h + sum J'C^-1 y."""
    P = 2 * (W + sum(J.T @ inv(C) @ J for J, C in zip(Js, Cs)))
    c = -2 * (W @ (np.zeros(W.shape[0]) if h is None else h) + sum(J.T @ inv(C) @ y for J, y, C in zip(Js, ydots, Cs)))
    return kkt_solve(P, c)


def _sqrt(S, power):
    w, V = np.linalg.eigh(S)
    return (V * w ** power) @ V.T


def lstsq_truth(Js, ydots, Cs, W, h):
    """(88) as one least-squares problem: ||dq||_W - 2h'W dq = ||dq - h||_W - h'Wh, every block whitened by eigh."""
    h = np.zeros(W.shape[0]) if h is None else h
    A = np.vstack([_sqrt(C, -0.5) @ J for J, C in zip(Js, Cs)] + [_sqrt(W, 0.5)])
    b = np.concatenate([_sqrt(C, -0.5) @ y for y, C in zip(ydots, Cs)] + [_sqrt(W, 0.5) @ h])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=EXACT.rtol, atol=EXACT.atol)


def _forbid(monkeypatch, module, name):
    """Make the full path's entry ``module.name`` fail loudly: a result proves the fast path computed it."""
    def refuse(*args, **kwargs):
        raise AssertionError(f"the full path ({name}) ran")
    monkeypatch.setattr(module, name, refuse)


# --------------------------------------------------------------------------- taken, and exact
@pytest.mark.parametrize("with_h", [False, True], ids=["h=None", "h"])
@pytest.mark.parametrize("dims,n,scale", [((2, 1, 3), 4, 1.0), ((3, 3, 7), 7, 1e-4), ((5,), 3, 1.0),
                                         ((3, 3), 7, 1e-4), ((1, 1), 5, 1.0)],
                         ids=["3 tasks", "panda-like", "one task", "pose only (74)", "two rows (74)"])
def test_multitask_fast_path_is_taken_and_equals_brute_force(rng, monkeypatch, dims, n, scale, with_h):
    Js, ydots, Cs, W, h = _tasks(rng, dims, n, scale)
    h = h if with_h else None
    Js[0] = np.asfortranarray(Js[0])  # the column-major layout of a buffer()-bound Jacobian
    _forbid(monkeypatch, mt, "_tasks")
    answers = []
    for _ in range(2):  # the first call fills the memo, the second uses it
        got = multitask_ik(Js, ydots, Cs, W, h)
        _close(got, normal_truth(Js, ydots, Cs, W, h))
        _close(got, lstsq_truth(Js, ydots, Cs, W, h))
        answers.append(got)
    np.testing.assert_array_equal(answers[0], answers[1])  # a memo hit repeats the miss bit for bit
    assert len(fp._STACKS) == 1


@pytest.mark.parametrize("d,n", [(2, 5), (5, 2), (3, 3)], ids=["form74", "form72", "square"])
def test_single_task_fast_path_is_taken_and_equals_brute_force(rng, monkeypatch, d, n):
    J, y, C, W, h = rng.standard_normal((d, n)), rng.standard_normal(d), random_spd(rng, d), random_spd(rng, n), \
        rng.standard_normal(n)
    _forbid(monkeypatch, ql, "soft_args")
    _forbid(monkeypatch, rg, "soft_args")
    for hh in (None, h):
        for _ in range(2):
            ref = lstsq_truth([J], [y], [C], W, hh)
            _close(normal_truth([J], [y], [C], W, hh), ref)
            _close(quadratic_loss_minimizer(J, y, W, C, hh), ref)
            _close(regularized_ik(J, y, W, C, hh), ref)


def test_other_calls_take_the_full_path_and_agree(rng, monkeypatch):
    """Lists, ints, (d, 1) vectors, form='stacked': the full path runs, the answer is brute force's."""
    Js, ydots, Cs, W, h = _tasks(rng)
    ref = normal_truth(Js, ydots, Cs, W, h)
    full = []
    real = mt._tasks

    def counting(*args, **kwargs):
        full.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(mt, "_tasks", counting)
    _close(multitask_ik([J.tolist() for J in Js], [y.tolist() for y in ydots], [C.tolist() for C in Cs],
                        W.tolist(), h.tolist()), ref)
    _close(multitask_ik(Js, [y[:, None] for y in ydots], Cs, W, h), ref)
    _close(multitask_ik(tuple(Js), tuple(ydots), tuple(Cs), W, h, form="stacked"), ref)
    Ji = [np.round(4 * J).astype(int) for J in Js]
    _close(multitask_ik(Ji, ydots, Cs, W, h), normal_truth([J.astype(float) for J in Ji], ydots, Cs, W, h))
    assert len(full) == 4
    _close(multitask_ik(Js, ydots, Cs, W, h), ref)
    assert len(full) == 4  # the plain float64 call did not


def test_pickled_big_endian_and_large_inputs(rng, monkeypatch):
    """Unpickled arrays (a float64 dtype that is not numpy's singleton) take the fast path; big-endian arrays and
    problems beyond MAX_SIZE take the full path; every answer is brute force's."""
    import pickle

    Js, ydots, Cs, W, h = _tasks(rng)
    ref = normal_truth(Js, ydots, Cs, W, h)
    loaded = pickle.loads(pickle.dumps((Js, ydots, Cs, W, h)))
    assert loaded[3].dtype is not np.dtype(np.float64)
    full = []
    real = mt._tasks
    monkeypatch.setattr(mt, "_tasks", lambda *a, **k: full.append(1) or real(*a, **k))
    _close(multitask_ik(*loaded), ref)
    assert full == []
    _close(multitask_ik([J.astype(">f8") for J in Js], ydots, [C.astype(">f8") for C in Cs], W.astype(">f8"), h),
           ref)
    assert full == [1]
    n = fp.MAX_SIZE + 1
    big = _tasks(rng, (n,), n)
    _close(multitask_ik(*big), normal_truth(*big))
    assert full == [1, 1] and len(fp._STACKS) == 1


@pytest.mark.parametrize("case", ["empty task", "n=0", "1x1"])
def test_degenerate_sizes_agree_with_brute_force_and_print_nothing(rng, capfd, case):
    """An empty task or W never reaches LAPACK through the fast path (xerbla would print, f2py would raise)."""
    Js, ydots, Cs, W = {
        "empty task": ([rng.standard_normal((0, 3)), rng.standard_normal((2, 3))], [np.zeros(0), rng.standard_normal(2)],
                       [np.zeros((0, 0)), random_spd(rng, 2)], random_spd(rng, 3)),
        "n=0": ([np.zeros((2, 0))], [rng.standard_normal(2)], [random_spd(rng, 2)], np.zeros((0, 0))),
        "1x1": ([np.full((1, 1), 2.0)], [np.ones(1)], [np.full((1, 1), 0.5)], np.full((1, 1), 3.0)),
    }[case]
    n = W.shape[0]
    truth = np.linalg.solve(W + sum(J.T @ inv(C) @ J for J, C in zip(Js, Cs) if J.size),
                            sum(J.T @ inv(C) @ y for J, y, C in zip(Js, ydots, Cs) if J.size)) if n else np.zeros(0)
    for _ in range(2):
        _close(multitask_ik(Js, ydots, Cs, W), truth)
        _close(regularized_ik(Js[-1], ydots[-1], W, Cs[-1]), np.linalg.solve(
            W + Js[-1].T @ inv(Cs[-1]) @ Js[-1], Js[-1].T @ inv(Cs[-1]) @ ydots[-1]) if n else np.zeros(0))
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""


# --------------------------------------------------------------------------- the memo
def test_same_bytes_skip_validation_and_a_mutated_weight_is_validated_again(rng, monkeypatch):
    Js, ydots, Cs, W, h = _tasks(rng)
    calls = []
    real = fp.check_weight

    def counting(value, name, *args, **kwargs):
        calls.append(name)
        return real(value, name, *args, **kwargs)

    monkeypatch.setattr(fp, "check_weight", counting)
    multitask_ik(Js, ydots, Cs, W, h)
    assert calls == ["Cs[0]", "Cs[1]", "Cs[2]", "W"]
    # new objects, the same bytes: no validation, no factorisation
    _close(multitask_ik(Js, ydots, [C.copy() for C in Cs], W.copy(), h), normal_truth(Js, ydots, Cs, W, h))
    assert len(calls) == 4
    # mutated in place, still SPD: validated again, and the answer follows the new content
    Cs[1] *= 3.0
    _close(multitask_ik(Js, ydots, Cs, W, h), normal_truth(Js, ydots, Cs, W, h))
    assert len(calls) == 8
    # mutated in place to an indefinite matrix: the full path's error, naming it
    Cs[1] *= -1.0
    before = [a.copy() for a in Js + ydots + Cs + [W, h]]
    with pytest.raises(NonConvexError, match=r"`Cs\[1\]` must be symmetric positive definite"):
        multitask_ik(Js, ydots, Cs, W, h)
    for a, b in zip(Js + ydots + Cs + [W, h], before):
        np.testing.assert_array_equal(a, b)
    # W mutated to a non-symmetric matrix after it was memoised
    Cs[1] *= -1.0
    W[0, 1] += 1.0
    with pytest.raises(InputError, match=r"`W` must be symmetric; got W\[0, 1\]"):
        multitask_ik(Js, ydots, Cs, W, h)


def test_single_task_memo_is_keyed_by_content(rng):
    J, y, C, W = rng.standard_normal((2, 5)), rng.standard_normal(2), random_spd(rng, 2), random_spd(rng, 5)
    _close(regularized_ik(J, y, W, C), lstsq_truth([J], [y], [C], W, None))
    C[0, 0] = -C[0, 0] - 1.0  # still symmetric, now indefinite
    with pytest.raises(NonConvexError, match=r"`C` must be symmetric positive definite"):
        regularized_ik(J, y, W, C)
    W *= 2.0
    C[0, 0] = 5.0
    _close(quadratic_loss_minimizer(J, y, W, C), lstsq_truth([J], [y], [C], W, None))


def test_memo_is_bounded_least_recently_used_first(rng):
    memo = fp.ContentMemo(3)
    for k in "abc":
        memo.put(k, k.upper())
    assert memo.get("a") == "A"  # a is now the most recent
    memo.put("d", "D")
    assert (memo.get("b"), memo.get("a"), memo.get("c"), memo.get("d"), len(memo)) == (None, "A", "C", "D", 3)
    Js, ydots, Cs, _, h = _tasks(rng)
    for k in range(fp.MEMO_SIZE + 5):
        multitask_ik(Js, ydots, Cs, (1.0 + k) * np.eye(4), h)
    assert len(fp._STACKS) == fp.MEMO_SIZE


def test_memo_entries_are_read_only_copies(rng):
    Js, ydots, Cs, W, h = _tasks(rng)
    multitask_ik(Js, ydots, Cs, W, h)
    (st,) = fp._STACKS._items.values()
    assert not st.whiten_t.flags.writeable and not st.template.flags.writeable
    assert not any(np.shares_memory(m, a) for m in (st.whiten_t, st.template) for a in Cs + [W])


# --------------------------------------------------------------------------- bad input through the fast path
def _nan(a, idx, value=np.nan):
    a = a.copy()
    a[idx] = value
    return a


BAD_MULTITASK = {
    "NaN in a Jacobian": (lambda Js, ys, h: ([Js[0], _nan(Js[1], (0, 2)), Js[2]], ys, h),
                          InputError, r"`Js\[1\]\[0, 2\]` is NaN"),
    "Inf in a column-major Jacobian": (lambda Js, ys, h: ([np.asfortranarray(_nan(Js[0], (1, 3), np.inf)), Js[1], Js[2]],
                                                          ys, h), InputError, r"`Js\[0\]\[1, 3\]` is infinite"),
    "Inf in a task velocity": (lambda Js, ys, h: (Js, [_nan(ys[0], 1, -np.inf), ys[1], ys[2]], h),
                               InputError, r"`ydots\[0\]\[1\]` is infinite"),
    "+inf and -inf (no warning: warnings are errors here)": (
        lambda Js, ys, h: ([Js[0], Js[1], _nan(_nan(Js[2], (0, 1), np.inf), (0, 3), -np.inf)], ys, h),
        InputError, r"`Js\[2\]\[0, 1\]` is infinite"),
    "NaN velocity of an all-zero task": (lambda Js, ys, h: ([np.zeros_like(Js[0]), Js[1], Js[2]],
                                                            [_nan(ys[0], 0), ys[1], ys[2]], h),
                                         InputError, r"`ydots\[0\]\[0\]` is NaN"),
    "NaN in h": (lambda Js, ys, h: (Js, ys, _nan(h, 3)), InputError, r"`h\[3\]` is NaN"),
    "complex Jacobian": (lambda Js, ys, h: ([Js[0], Js[1], Js[2] + 1j], ys, h), InputError,
                         r"`Js\[2\]` must be real numeric data"),
    "string velocity": (lambda Js, ys, h: (Js, [ys[0], np.array(["a"]), ys[2]], h), InputError,
                        r"`ydots\[1\]` must be real numeric data"),
    "Jacobian with too few columns": (lambda Js, ys, h: ([Js[0], Js[1][:, :3], Js[2]], ys, h), DimensionError,
                                      r"`Js\[1\]` must have shape \(\*, {n}\).*`Js\[0\]` has {n} columns"),
    "Jacobian with too many rows": (lambda Js, ys, h: ([Js[0], np.vstack([Js[1], Js[1]]), Js[2]], ys, h),
                                    DimensionError, r"`ydots\[1\]` must have shape \(2,\).*`Js\[1\]` has shape \(2, {n}\)"),
    "h of the wrong size": (lambda Js, ys, h: (Js, ys, h[:3]), DimensionError, r"`h` must have shape \({n},\)"),
    "one task velocity missing": (lambda Js, ys, h: (Js, ys[:2], h), DimensionError,
                                  r"`Js`, `ydots` and `Cs` must have one entry per task; got 3, 2 and 3"),
}


@pytest.mark.parametrize("case", list(BAD_MULTITASK))
@pytest.mark.parametrize("dims,n", [((2, 1, 3), 4), ((2, 1, 1), 5)], ids=["sum form", "stacked form (74)"])
def test_bad_per_call_data_after_the_memo_is_filled_raises_the_full_paths_error(rng, case, dims, n):
    Js, ydots, Cs, W, h = _tasks(rng, dims, n)
    ref = normal_truth(Js, ydots, Cs, W, h)
    _close(multitask_ik(Js, ydots, Cs, W, h), ref)  # weights memoised
    make, exc, msg = BAD_MULTITASK[case]
    bJs, bys, bh = make(Js, ydots, h)
    args = list(bJs) + list(bys) + [bh] + Cs + [W]
    before = [np.array(a, copy=True) for a in args]
    with pytest.raises(exc, match=msg.format(n=n)):
        multitask_ik(bJs, bys, Cs, W, bh)
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)
    _close(multitask_ik(Js, ydots, Cs, W, h), ref)  # nothing left behind


BAD_SINGLE = {
    "NaN in J": (lambda J, y, h: (_nan(J, (1, 0)), y, h), InputError, r"`J\[1, 0\]` is NaN"),
    "Inf in the target": (lambda J, y, h: (J, _nan(y, 0, np.inf), h), InputError, r"`{y}\[0\]` is infinite"),
    "NaN in h": (lambda J, y, h: (J, y, _nan(h, 4)), InputError, r"`h\[4\]` is NaN"),
    "+inf and -inf in h": (lambda J, y, h: (J, y, _nan(_nan(h, 1, np.inf), 2, -np.inf)), InputError,
                           r"`h\[1\]` is infinite"),
    "+inf and -inf in J": (lambda J, y, h: (_nan(_nan(J, (0, 1), np.inf), (1, 1), -np.inf), y, h), InputError,
                           r"`J\[0, 1\]` is infinite"),
    "complex J": (lambda J, y, h: (J * (1 + 0j), y, h), InputError, r"`J` must be real numeric data"),
    "target of the wrong size": (lambda J, y, h: (J, y[:1], h), DimensionError, r"`{y}` must have shape \(2,\)"),
    "J with a column too many": (lambda J, y, h: (np.hstack([J, J[:, :1]]), y, h), DimensionError,
                                 r"`W` must have shape \(6, 6\)"),
}


@pytest.mark.parametrize("case", list(BAD_SINGLE))
@pytest.mark.parametrize("law,yname", [(regularized_ik, "ydot"), (quadratic_loss_minimizer, "y")],
                         ids=["regularized_ik", "quadratic_loss_minimizer"])
def test_single_task_bad_data_after_the_memo_is_filled(rng, case, law, yname):
    J, y, C, W, h = rng.standard_normal((2, 5)), rng.standard_normal(2), random_spd(rng, 2), random_spd(rng, 5), \
        rng.standard_normal(5)
    ref = lstsq_truth([J], [y], [C], W, h)
    _close(law(J, y, W, C, h), ref)
    make, exc, msg = BAD_SINGLE[case]
    bJ, by, bh = make(J, y, h)
    args = [bJ, by, bh, C, W]
    before = [a.copy() for a in args]
    with pytest.raises(exc, match=msg.format(y=yname)):
        law(bJ, by, W, C, bh)
    for a, b in zip(args, before):
        np.testing.assert_array_equal(a, b)
    _close(law(J, y, W, C, h), ref)


def test_concurrent_callers_with_a_tiny_memo_get_their_own_answers(rng, monkeypatch):
    """Threads with different weights through a memo of 2 entries (constant eviction): each gets brute force's answer."""
    import sys
    import threading

    monkeypatch.setattr(fp, "_STACKS", fp.ContentMemo(2))
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as possible
    try:
        cases = [_tasks(rng) for _ in range(5)]
        truths = [normal_truth(*c) for c in cases]
        errors: list[str] = []

        def worker(k):
            for _ in range(100):
                got = multitask_ik(*cases[k])
                if not np.allclose(got, truths[k], rtol=EXACT.rtol, atol=EXACT.atol):
                    errors.append(f"thread {k}: {got} != {truths[k]}")

        threads = [threading.Thread(target=worker, args=(k,)) for k in range(len(cases))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert errors == []
    assert len(fp._STACKS) <= 2


def _exact_stacked(Js, ydots, Cs, W, h):
    import scipy.linalg as sla

    return exact.soft(np.vstack(Js), np.concatenate(ydots), W, sla.block_diag(*Cs), h)


def test_huge_jacobians_in_the_stacked_form_are_answered_without_overflow(rng):
    """Form (74) (fewer task rows than joints) with J ~ 1e160: the normal equations J W^-1 J' + C overflowed
    (the old path raised); the QR of the whitened stack never forms them and answers, lists or arrays alike,
    to the exact rational minimiser, with no RuntimeWarning (the suite turns warnings into errors)."""
    from qpcontrol import regularized_ik

    J, y = 1e160 * rng.standard_normal((3, 7)), rng.standard_normal(3)
    W, C, h = random_spd(rng, 7), random_spd(rng, 3), rng.standard_normal(7)
    regularized_ik(rng.standard_normal((3, 7)), y, W, C, h)  # weights memoised
    ref = exact.soft(J, y, W, C, h)
    for call in (lambda: regularized_ik(J, y, W, C, h), lambda: multitask_ik([J], [y], [C], W, h),
                 lambda: regularized_ik(J.tolist(), y, W, C, h)):
        np.testing.assert_allclose(call(), ref, rtol=EXACT.rtol, atol=EXACT.atol)


def test_huge_jacobians_whose_normal_equations_overflow_are_answered(rng):
    """Finite data whose normal equations overflow (J ~ 1e200; the old path raised): the fast path declines
    (magnitudes above its bound), the full path's QR answers the exact minimiser; the inputs are unchanged."""
    Js, ydots, Cs, W, h = _tasks(rng)
    multitask_ik(Js, ydots, Cs, W, h)  # weights memoised
    huge = [1e200 * J for J in Js]
    before = [a.copy() for a in huge]
    got = multitask_ik(huge, ydots, Cs, W, h)
    ref = _exact_stacked(huge, ydots, Cs, W, h)
    np.testing.assert_allclose(got, ref, rtol=EXACT.rtol, atol=EXACT.atol * float(np.abs(ref).max()))
    for a, b in zip(huge, before):
        np.testing.assert_array_equal(a, b)

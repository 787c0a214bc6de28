"""``hierarchical_loop(..., jit=True)``: the certificate's CasADi function as machine code, built when asked.

Ground truth: the interpreted SX function (the definition) on the same inputs, bit for bit, and the loop's
answers against the cascade of level QPs on the Panda bench's closed loop; the cache rules of
:mod:`qpcontrol._cache` (owner, mode, no link) for a hostile cache.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from qpcontrol._cc import compiler
from qpcontrol.laws.ik._hier_cert_sx import SxCertificate
from qpcontrol.laws.ik._hier_daqp import DaqpHierarchy
from qpcontrol.laws.ik.hierarchical import solve_hierarchical
from qpcontrol.laws.ik.hierarchical_loop import hierarchical_loop
from qpcontrol.loop.jit import compiled
from qpcontrol.tolerances import HIGH

from ...panda_bench_case import DT, PandaBenchCase
from .test_hierarchical_daqp import close, panda_levels

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler here")


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Machine code goes to this test's own cache directory (mode 0700, made by the loop)."""
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "cache"))


def _values(J, ys, q):
    return dict(J0=J[:3], J1=J[3:], target0=ys[0], target1=ys[1], target2=ys[2], q=q)


@needs_cc
def test_the_compiled_certificate_equals_the_interpreted_one_and_the_loop_its_cascade(rng):
    case = PandaBenchCase()
    q = case.q0.copy()
    _, _, levels = panda_levels(case, q)
    fast = hierarchical_loop(levels, "daqp", limits=case.limits, q=q, jit=True)
    slow = hierarchical_loop(levels, "daqp", limits=case.limits, q=q)
    assert fast.info["compiled"] and fast.info["jit"] == "" and "(compiled)" in fast.info["certificate"]
    assert not slow.info["compiled"] and slow.info["jit"] == "not asked (jit=False)"
    # the preparation's twin: DAQP's arrays and flags bit for bit on the same values, over a few closed-loop steps
    qf = q.copy()
    for _ in range(5):
        J, ys, _ = panda_levels(case, qf)
        a, b = fast.step(**_values(J, ys, qf)), slow.step(**_values(J, ys, qf))
        pa, pb = fast._plan, slow._plan  # DAQP's arrays (white box: the preparation writes them in place)
        assert all(np.array_equal(getattr(pa, k), getattr(pb, k)) for k in ("A", "bupper", "blower", "f", "sense"))
        assert np.array_equal(fast._fast.prep.flags, slow._fast.prep.flags)
        assert np.array_equal(a.dq, b.dq)
        qf = qf + DT * a.dq
    # the twin on random inputs, every output bit for bit (the interpreter is the definition)
    twin = SxCertificate(7, (3, 3, 7), np.eye(7), HIGH.atol, 1e-10)
    ref = SxCertificate(7, (3, 3, 7), np.eye(7), HIGH.atol, 1e-10)
    fn, why = compiled(twin.function)
    assert fn is not None, why
    twin.bind(fn)
    twin_mu = twin.multipliers
    fn, why = compiled(twin_mu.function)
    assert fn is not None, why
    twin_mu.bind(fn)
    for _ in range(20):
        x, h = rng.standard_normal(7), rng.standard_normal(7)
        As = [rng.standard_normal((d, 7)) for d in (3, 3, 7)]
        bs = [rng.standard_normal(d) for d in (3, 3, 7)]
        lo = x - rng.uniform(0.0, 1.0, 7) * (rng.random(7) < 0.6)  # joints at either limit, and free ones
        hi = x + rng.uniform(0.0, 1.0, 7) * (rng.random(7) < 0.6)
        got, want = twin.evaluate(x, As, bs, h, lo, hi), ref.evaluate(x, As, bs, h, lo, hi)
        assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(got, want))
        got, want = twin_mu.evaluate(), ref.multipliers.evaluate()  # on the outputs just computed
        assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(got, want))
    # the rotation's twin, on DAQP's arrays of two plans
    plans = [DaqpHierarchy(7, [(3, 0), (3, 0), (7, 0)], True, np.eye(7), np.eye(7)) for _ in range(2)]
    rots = [p.attach_rotation() for p in plans]
    fn, why = compiled(rots[0].function)
    assert fn is not None, why
    rots[0].bind(fn)
    for _ in range(20):
        Bs = [rng.standard_normal((d, 7)) * rng.uniform(0.1, 3.0, size=(d, 1)) for d in (3, 3, 7)]
        bs = [rng.standard_normal(d) for d in (3, 3, 7)]
        got, want = rots[0].evaluate(Bs, bs), rots[1].evaluate(Bs, bs)
        assert all(np.array_equal(a, b) for a, b in zip(got, want))
    # the compiled loop on the closed loop: the cascade's answers, the fast route
    loop = hierarchical_loop(levels, "daqp", limits=case.limits, q=q, jit=True)
    assert loop.info["compiled"]
    certified = 0
    for _ in range(100):
        J, ys, levels = panda_levels(case, q)
        res = loop.step(**_values(J, ys, q))
        ref = solve_hierarchical(levels, "daqp", limits=case.limits, q=q, cascade=True)
        assert close(res.dq, ref.dq, HIGH), np.max(np.abs(res.dq - ref.dq))
        certified += res.path == "hierarchical:daqp"
        q = q + DT * res.dq
    assert certified == 100


@needs_cc
@pytest.mark.parametrize("hostile", ["group-writable", "foreign owner", "symlink"])
def test_a_hostile_cache_is_refused_and_the_interpreter_answers(tmp_path, monkeypatch, hostile):
    from qpcontrol._cache import UnsafeCacheWarning

    case = PandaBenchCase()
    q = case.q0.copy()
    J, ys, levels = panda_levels(case, q)
    root = tmp_path / "cache"
    hierarchical_loop(levels, "daqp", limits=case.limits, q=q, jit=True).close()  # the good cache has the library
    assert sorted((root / "loop").glob("hier_certificate_*.so"))
    if hostile == "group-writable":
        os.chmod(root / "loop", 0o770)
    elif hostile == "foreign owner":
        monkeypatch.setattr(os, "getuid", lambda: os.stat(root).st_uid + 1)
    else:
        os.rename(root / "loop", tmp_path / "elsewhere")
        os.symlink(tmp_path / "elsewhere", root / "loop")
    with pytest.warns(UnsafeCacheWarning):
        loop = hierarchical_loop(levels, "daqp", limits=case.limits, q=q, jit=True)
    assert not loop.info["compiled"] and loop.info["jit"].startswith("unsafe cache")
    res = loop.step(**_values(J, ys, q))
    ref = solve_hierarchical(levels, "daqp", limits=case.limits, q=q, cascade=True)
    assert res.path == "hierarchical:daqp" and close(res.dq, ref.dq, HIGH)


def test_machine_code_off_by_environment_and_nothing_to_compile(monkeypatch):
    case = PandaBenchCase()
    q = case.q0.copy()
    _, _, levels = panda_levels(case, q)
    monkeypatch.setenv("QPCONTROL_JIT", "0")
    loop = hierarchical_loop(levels, "daqp", limits=case.limits, q=q, jit=True)
    assert not loop.info["compiled"] and "QPCONTROL_JIT=0" in loop.info["jit"]
    other = hierarchical_loop(levels, "piqp", limits=case.limits, q=q, jit=True)  # the cascade: no SX function
    assert not other.info["compiled"] and other.info["jit"].startswith("nothing to compile")

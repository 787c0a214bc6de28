"""The compiled Riccati kernel against the numpy recursion, and its build, cache and fallback paths."""

from __future__ import annotations

import os
import stat
import time

import numpy as np
import pytest

from qpcontrol import CompiledKernelWarning, InputError, SolverNotAvailable
from qpcontrol.laws.lqg._compiled import (
    build_wait, cache_dir, compiler, kernel_key, kernel_status, riccati_rollout_compiled,
)
from qpcontrol.laws.lqg.riccati import riccati, rollout
from qpcontrol.testing import random_spd
from qpcontrol.tolerances import EXACT

from .problems import random_problem

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler on this machine")

FIELDS = ("V", "v", "c", "K", "k")
FEATURES = "qpcontrol.laws.lqg._compiled.cpu_features"


def _same_as_numpy(p, res, bitwise=True):
    """``res`` is the numpy path's answer: bit for bit (a fallback) or to round-off (the compiled kernel)."""
    ref = riccati(p, backend="numpy")
    for name in FIELDS:
        if bitwise:
            np.testing.assert_array_equal(getattr(res, name), getattr(ref, name), err_msg=name)
        else:
            np.testing.assert_allclose(getattr(res, name), getattr(ref, name), rtol=EXACT.rtol, atol=EXACT.atol,
                                       err_msg=name)


def test_compiled_kernel_leaves_the_fpu_mode_alone(rng):
    """Loading the kernel must not switch the process to flush-to-zero (as -ffast-math libraries do)."""
    riccati(random_problem(rng), backend="compiled")
    tiny = np.array([1e-310])
    assert (tiny * 1.0)[0] != 0.0 and np.nextafter(0.0, 1.0) > 0.0


def test_compiled_rollout_matches_numpy(rng):
    p = random_problem(rng, n=6, m=3, T=30)
    x0 = rng.standard_normal(6)
    res, traj = riccati_rollout_compiled(p, x0)
    ref = rollout(p, x0, riccati(p, backend="numpy"))
    np.testing.assert_allclose(traj.x, ref.x, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(traj.u, ref.u, rtol=EXACT.rtol, atol=EXACT.atol)
    assert traj.cost == pytest.approx(ref.cost, rel=EXACT.rtol)


def test_kernel_source_is_package_data():
    """The horizon loop is a .c file beside the module, not a Python string."""
    from importlib import resources

    src = resources.files("qpcontrol.laws.lqg").joinpath("riccati_kernel.c").read_text()
    assert "int riccati_horizon(" in src and "double rollout(" in src


@pytest.mark.parametrize("n,m", [(1, 1), (3, 1), (5, 5), (9, 2), (13, 7), (17, 4)])
def test_kernel_equals_numpy_path_for_any_size(rng, n, m):
    """Time-varying data, singular R_t, process noise; sizes off the kernel's 6 x 8 tiles, m = 1, n = 1, m = n."""
    p = random_problem(rng, n=n, m=m, T=7, Q=[random_spd(rng, n) * 0.1 for _ in range(7)])
    _same_as_numpy(p, riccati(p, backend="compiled"), bitwise=False)


def test_compiled_rollout_with_noise_matches_numpy(rng):
    p = random_problem(rng, n=5, m=2, T=12, Q=0.2 * np.eye(5))
    x0, pol = rng.standard_normal(5), riccati(p, backend="numpy")
    a = rollout(p, x0, pol, rng=np.random.default_rng(7), backend="compiled")
    b = rollout(p, x0, pol, rng=np.random.default_rng(7), backend="numpy")
    np.testing.assert_allclose(a.x, b.x, rtol=EXACT.rtol, atol=EXACT.atol)
    np.testing.assert_allclose(a.u, b.u, rtol=EXACT.rtol, atol=EXACT.atol)
    assert a.cost == pytest.approx(b.cost, rel=EXACT.rtol)


def test_cache_is_keyed_by_cpu_features_and_compiler(rng, monkeypatch, tmp_path):
    """Code built with -march=native on one CPU is never loaded on a CPU with other features."""
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    p = random_problem(rng, n=2, m=1, T=5)
    cc = compiler()
    monkeypatch.setattr(FEATURES, lambda: "cpu-one")
    key_one = kernel_key(cc)
    _same_as_numpy(p, riccati(p, backend="compiled"), bitwise=False)
    assert [f.name for f in tmp_path.glob("*.so")] == [f"riccati_kernel_{key_one}.so"]
    assert kernel_status() == "loaded"
    monkeypatch.setattr(FEATURES, lambda: "cpu-two")
    assert kernel_key(cc) != key_one and kernel_status() == "absent"  # the other CPU's library is not used
    monkeypatch.setattr(FEATURES, lambda: None)  # unknown features: portable code under its own key
    assert kernel_key(cc) not in (key_one,)
    fake = tmp_path / "other-cc"
    fake.symlink_to(cc)
    monkeypatch.setattr(FEATURES, lambda: "cpu-one")
    assert kernel_key(str(fake)) != key_one


def test_missing_compiler_falls_back_to_numpy_with_a_warning(rng, monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    monkeypatch.setenv("QPCONTROL_CC", str(tmp_path / "no-such-cc"))
    p = random_problem(rng, n=3, m=2, T=6)
    with pytest.warns(CompiledKernelWarning, match=r"no C compiler found.*numpy path answered"):
        res = riccati(p)
    _same_as_numpy(p, res)
    with pytest.raises(SolverNotAvailable, match="no C compiler found"):
        riccati(p, backend="compiled")
    with pytest.warns(CompiledKernelWarning, match=r"no C compiler found"):
        traj = rollout(p, np.ones(3), res)
    np.testing.assert_array_equal(traj.x, rollout(p, np.ones(3), res, backend="numpy").x)
    assert not list(tmp_path.glob("*.so"))


def _script(path, body):
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(path.stat().st_mode | stat.S_IXUSR)
    return path


def test_failing_build_falls_back_to_numpy_with_a_warning(rng, monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    broken = _script(tmp_path / "broken-cc", "echo 'broken-cc: internal compiler error' >&2\nexit 1\n")
    monkeypatch.setenv("QPCONTROL_CC", str(broken))
    p = random_problem(rng, n=3, m=2, T=6)
    with pytest.warns(CompiledKernelWarning, match=r"compiling the Riccati kernel.*internal compiler error"):
        res = riccati(p)
    _same_as_numpy(p, res)
    with pytest.raises(SolverNotAvailable, match="internal compiler error"):  # remembered, not rebuilt
        riccati(p, backend="compiled")
    assert kernel_status() == "failed"


def test_unloadable_library_falls_back_to_numpy_with_a_warning(rng, monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    p = random_problem(rng, n=5, m=2, T=6)
    so = cache_dir() / f"riccati_kernel_{kernel_key(compiler())}.so"
    so.write_bytes(b"not a shared library")
    with pytest.warns(CompiledKernelWarning, match=r"could not be loaded"):
        res = riccati(p)
    _same_as_numpy(p, res)
    assert os.path.exists(so)


def test_slow_build_never_blocks_the_caller(rng, monkeypatch, tmp_path):
    """Past the bound the numpy path answers at once; the build finishes in the background and is used later."""
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    monkeypatch.setenv("QPCONTROL_BUILD_WAIT", "0.2")
    slow = _script(tmp_path / "slow-cc", f"sleep 2\nexec {compiler()} \"$@\"\n")
    monkeypatch.setenv("QPCONTROL_CC", str(slow))
    p = random_problem(rng, n=4, m=2, T=6)
    t0 = time.monotonic()
    with pytest.warns(CompiledKernelWarning, match=r"still being built \(more than 0.2 s"):
        res = riccati(p)
    assert time.monotonic() - t0 < 2.0  # it did not wait for the compiler, which sleeps 2 s first
    _same_as_numpy(p, res)
    with pytest.warns(CompiledKernelWarning, match="still being built"):  # no new wait, no second build
        riccati(p)
    deadline = time.monotonic() + 120
    while kernel_status() == "building" and time.monotonic() < deadline:
        time.sleep(0.1)
    assert kernel_status() == "built"
    _same_as_numpy(p, riccati(p), bitwise=False)  # now compiled, without a warning
    assert kernel_status() == "loaded"


def test_bad_build_wait(monkeypatch):
    monkeypatch.setenv("QPCONTROL_BUILD_WAIT", "soon")
    with pytest.raises(InputError, match=r"QPCONTROL_BUILD_WAIT must be a number of seconds >= 0; got 'soon'"):
        build_wait()

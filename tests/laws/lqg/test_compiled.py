"""The compiled Riccati kernel against the numpy recursion, and its build, cache and fallback paths."""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from qpcontrol import CompiledKernelWarning, SolverNotAvailable
from qpcontrol.laws.lqg._compiled import cache_dir, compiler, kernel_key, riccati_rollout_compiled
from qpcontrol.laws.lqg.riccati import riccati, rollout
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


def test_cache_is_keyed_by_cpu_features_and_compiler(rng, monkeypatch, tmp_path):
    """Code built with -march=native on one CPU is never loaded on a CPU with other features."""
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    p = random_problem(rng, n=2, m=1, T=5)
    cc = compiler()
    monkeypatch.setattr(FEATURES, lambda: "cpu-one")
    key_one = kernel_key(2, 1, cc)
    riccati(p, backend="compiled")
    monkeypatch.setattr(FEATURES, lambda: "cpu-two")
    key_two = kernel_key(2, 1, cc)
    assert key_one != key_two
    _same_as_numpy(p, riccati(p, backend="compiled"), bitwise=False)
    built = sorted(f.name for f in tmp_path.glob("*.so"))
    assert built == sorted([f"riccati_2x1_{key_one}.so", f"riccati_2x1_{key_two}.so"])
    # unknown features: portable code (no -march=native) under its own key
    monkeypatch.setattr(FEATURES, lambda: None)
    assert kernel_key(2, 1, cc) not in (key_one, key_two)
    fake = tmp_path / "other-cc"
    fake.symlink_to(cc)
    assert kernel_key(2, 1, str(fake)) != kernel_key(2, 1, cc)


def test_missing_compiler_falls_back_to_numpy_with_a_warning(rng, monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    monkeypatch.setenv("QPCONTROL_CC", str(tmp_path / "no-such-cc"))
    p = random_problem(rng, n=3, m=2, T=6)
    with pytest.warns(CompiledKernelWarning, match=r"no C compiler found.*numpy path answered"):
        res = riccati(p)
    _same_as_numpy(p, res)
    with pytest.raises(SolverNotAvailable, match="no C compiler found"):
        riccati(p, backend="compiled")
    assert not list(tmp_path.glob("*.so"))


def test_failing_build_falls_back_to_numpy_with_a_warning(rng, monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    broken = tmp_path / "broken-cc"
    broken.write_text("#!/bin/sh\necho 'broken-cc: internal compiler error' >&2\nexit 1\n")
    broken.chmod(broken.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv("QPCONTROL_CC", str(broken))
    p = random_problem(rng, n=3, m=2, T=6)
    with pytest.warns(CompiledKernelWarning, match=r"compiling the Riccati kernel.*internal compiler error"):
        res = riccati(p)
    _same_as_numpy(p, res)
    with pytest.raises(SolverNotAvailable, match="internal compiler error"):
        riccati(p, backend="compiled")


def test_unloadable_library_falls_back_to_numpy_with_a_warning(rng, monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path))
    p = random_problem(rng, n=5, m=2, T=6)
    so = cache_dir() / f"riccati_5x2_{kernel_key(5, 2, compiler())}.so"
    so.write_bytes(b"not a shared library")
    with pytest.warns(CompiledKernelWarning, match=r"could not be built or loaded"):
        res = riccati(p)
    _same_as_numpy(p, res)
    assert os.path.exists(so)

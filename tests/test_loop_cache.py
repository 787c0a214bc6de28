"""The loop's cache: a relative $QPCONTROL_CACHE is said, not silently ignored (tester defect 14), and the
temporary files of builds killed mid-compile are removed by a later build, and nothing else (defect 17).

Ground truth: the rules stated in :func:`qpcontrol._cache.cache_root` and :func:`qpcontrol._cc._sweep`
(a process that has exited is not alive; mtimes set with ``os.utime``).
"""

from __future__ import annotations

import logging
import os
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from qpcontrol import QP, between, sqnorm
from qpcontrol import _cache, _cc
from qpcontrol._cache import UnsafeCacheWarning, cache_root, checked_dir
from qpcontrol.solvers import solver_tolerance


def test_a_relative_qpcontrol_cache_is_said_once_and_the_default_used(monkeypatch, tmp_path, caplog):
    monkeypatch.setattr(_cache, "_IGNORED", set())
    monkeypatch.setenv("QPCONTROL_CACHE", "reltest")
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    with caplog.at_level(logging.DEBUG, logger="qpcontrol"):
        with pytest.warns(UnsafeCacheWarning, match="'reltest' is a relative path and is ignored"):
            assert cache_root() == tmp_path / "home" / ".cache" / "qpcontrol"
    assert any("reltest" in r.getMessage() for r in caplog.records)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache_root() == tmp_path / "home" / ".cache" / "qpcontrol"  # once per value, not per call


def test_a_relative_xdg_cache_home_is_logged(monkeypatch, tmp_path, caplog):
    monkeypatch.setattr(_cache, "_IGNORED", set())
    monkeypatch.delenv("QPCONTROL_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", "rel/xdg")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    with caplog.at_level(logging.DEBUG, logger="qpcontrol"):
        assert cache_root() == tmp_path / "home" / ".cache" / "qpcontrol"
    assert any("rel/xdg" in r.getMessage() for r in caplog.records)


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _plant(directory, name, age):
    path = directory / name
    path.write_bytes(b"\x7fELF partial")
    t = time.time() - age
    os.utime(path, (t, t))
    return path


def test_sweep_removes_only_old_temporaries_of_dead_builds(monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    d = checked_dir("loop")
    dead, old = _dead_pid(), _cc.COMPILE_TIMEOUT + 60
    orphan = _plant(d, f".loop_verdict_0123abcd.so.{dead}.140001.tmp", old)
    keep = [
        _plant(d, f".loop_verdict_0123abcd.so.{dead}.140002.tmp", 1.0),  # recent: a build elsewhere may be writing
        _plant(d, f".loop_verdict_0123abcd.so.{os.getpid()}.140003.tmp", old),  # this process: alive
        _plant(d, f".loop_verdict_0123abcd.so.{os.getppid()}.140004.tmp", old),  # a live process
        _plant(d, f".notes.{dead}.1.tmp", old),  # not one of our names
        _plant(d, "loop_verdict_0123abcd.so", old),  # a library
    ]
    _cc._sweep(d)
    assert not orphan.exists()
    assert all(p.exists() for p in keep)


def _box():
    """min |x - c|^2 over the box [-1, 1]^2: at c = (3, 0.5) the answer is (1, 0.5)."""
    qp = QP()
    x = qp.variable("x", 2)
    c = qp.parameter("c", 2, np.zeros(2))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-1.0, x, 1.0))
    return qp


@pytest.mark.skipif(_cc.compiler() is None, reason="no C compiler")
def test_a_jit_build_sweeps_the_orphans(monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    monkeypatch.delenv("QPCONTROL_JIT", raising=False)
    d = checked_dir("loop")
    orphan = _plant(d, f".loop_numbers_feedbeef.so.{_dead_pid()}.7.tmp", _cc.COMPILE_TIMEOUT + 60)
    qp = _box()
    with qp.loop("daqp", jit=True) as loop:
        assert loop.info["compiled"], loop.info["jit"]
        assert np.abs(loop.step(c=np.array([3.0, 0.5])).x - [1.0, 0.5]).max() <= solver_tolerance("daqp").atol
    assert not orphan.exists()
    assert not any(n.endswith(".tmp") for n in os.listdir(d))


@pytest.mark.skipif(_cc.compiler() is None, reason="no C compiler")
def test_a_refused_library_in_the_users_own_directory_is_replaced_not_loaded(monkeypatch, tmp_path):
    """A library the checks refuse (writable by others) in the user's own 0700 directory is never loaded: a
    jit=True loop compiles its own over it (as an explicit Riccati build does), 0700, and runs that."""
    import stat

    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    monkeypatch.delenv("QPCONTROL_JIT", raising=False)
    qp = _box()
    qp.loop("daqp", jit=True).close()
    libs = sorted((tmp_path / "c" / "loop").glob("*.so"))
    assert libs
    for lib in libs:
        lib.write_bytes(b"\x7fELF planted")
        os.chmod(lib, 0o666)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with qp.loop("daqp", jit=True) as loop:
            assert loop.info["compiled"], loop.info["jit"]
            assert np.abs(loop.step(c=np.array([3.0, 0.5])).x - [1.0, 0.5]).max() <= solver_tolerance("daqp").atol
    assert sorted((tmp_path / "c" / "loop").glob("*.so")) == libs
    assert all(stat.S_IMODE(os.lstat(lib).st_mode) == 0o700 and lib.read_bytes()[:4] == b"\x7fELF"
               and len(lib.read_bytes()) > 100 for lib in libs)


@pytest.mark.skipif(_cc.compiler() is None, reason="no C compiler")
def test_a_new_compiler_binary_at_the_same_path_is_a_new_library(monkeypatch, tmp_path):
    """The loop's key holds the compiler's identity (as the Riccati kernel's does): an upgraded compiler at the
    same path (here a wrapper script rewritten in place) builds new machine code rather than loading the old."""
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    monkeypatch.delenv("QPCONTROL_JIT", raising=False)
    wrapper, real = tmp_path / "cc", _cc.compiler()
    wrapper.write_text(f'#!/bin/sh\nexec {real} "$@"\n')
    wrapper.chmod(0o700)
    monkeypatch.setenv("QPCONTROL_CC", str(wrapper))
    qp = _box()
    qp.loop("daqp", jit=True).close()
    first = set(os.listdir(tmp_path / "c" / "loop"))
    wrapper.write_text(f'#!/bin/sh\n# version 2\nexec {real} "$@"\n')
    _cc.compiler_id.cache_clear()  # a new process would read the binary afresh
    with qp.loop("daqp", jit=True) as loop:
        assert loop.info["compiled"], loop.info["jit"]
    both = set(os.listdir(tmp_path / "c" / "loop"))
    assert first < both and len(both) == 2 * len(first)

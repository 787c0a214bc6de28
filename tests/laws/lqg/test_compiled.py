"""The compiled Riccati kernel against the numpy recursion, and its build, cache and fallback rules (issue 17).

Ground truths: the numpy recursion (a fallback answers bit for bit, the kernel to round-off); the file
system (what is in the cache, its modes); a planted library whose loading would leave a marker file (its
constructor writes it), so "nothing from a hostile directory is loaded" is observed, not assumed.
"""

from __future__ import annotations

import logging
import os
import stat
import subprocess
import sys
import threading

import numpy as np
import pytest

from qpcontrol import CompiledKernelWarning, InputError, KernelBuild, SolverNotAvailable, build_riccati_kernel
from qpcontrol._cache import UnsafeCacheWarning
from qpcontrol.laws.lqg import _compiled
from qpcontrol.laws.lqg._compiled import compiler, kernel_key, kernel_status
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


def _script(path, body):
    path.write_text("#!/bin/sh\n" + body)
    path.chmod(0o700)
    return path


def _kernel_files(cache):
    return sorted(f.name for f in (cache / "riccati").iterdir()) if (cache / "riccati").is_dir() else []


def test_compiled_kernel_leaves_the_fpu_mode_alone(rng):
    """Loading the kernel must not switch the process to flush-to-zero (as -ffast-math libraries do)."""
    riccati(random_problem(rng), backend="compiled")
    tiny = np.array([1e-310])
    assert (tiny * 1.0)[0] != 0.0 and np.nextafter(0.0, 1.0) > 0.0


def test_compiled_rollout_matches_numpy(rng):
    p = random_problem(rng, n=6, m=3, T=30)
    x0 = rng.standard_normal(6)
    traj = rollout(p, x0, riccati(p, backend="compiled"), backend="compiled")
    ref = rollout(p, x0, riccati(p, backend="numpy"), backend="numpy")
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


# --- nothing is built behind the caller's back -------------------------------------------------------------


def test_default_path_on_an_empty_cache_compiles_nothing_and_says_so_at_debug(rng, fresh_kernels, tmp_path,
                                                                             monkeypatch, caplog):
    marker = tmp_path / "compiler-ran"
    monkeypatch.setenv("QPCONTROL_CC", str(_script(tmp_path / "cc", f"touch {marker}\nexit 1\n")))
    p = random_problem(rng, n=4, m=2, T=9)
    threads = threading.active_count()
    with caplog.at_level(logging.DEBUG, logger="qpcontrol"):
        res = riccati(p)
        traj = rollout(p, np.ones(4), res)
    _same_as_numpy(p, res)  # the numpy path, bit for bit
    np.testing.assert_array_equal(traj.x, rollout(p, np.ones(4), res, backend="numpy").x)
    assert not marker.exists() and threading.active_count() == threads
    assert not fresh_kernels.exists() or _kernel_files(fresh_kernels) == []
    assert any("no compiled kernel for n=4, m=2 in the cache; the numpy path answers" in r.getMessage()
               for r in caplog.records)
    assert kernel_status() == "absent"


def test_build_riccati_kernel_is_an_explicit_step_with_a_visible_result(rng, fresh_kernels, caplog):
    p = random_problem(rng, n=5, m=2, T=11)
    threads = threading.active_count()
    build = build_riccati_kernel()
    assert isinstance(build, KernelBuild) and not build.reused and build.seconds > 0 and build.sizes is None
    assert build.path.parent == fresh_kernels / "riccati" and build.path.is_file()
    for path in (fresh_kernels, fresh_kernels / "riccati", build.path):
        assert stat.S_IMODE(os.lstat(path).st_mode) == 0o700, path
    assert _kernel_files(fresh_kernels) == [build.path.name]  # no temporary file left
    assert threading.active_count() == threads  # built in the calling thread
    again = build_riccati_kernel()
    assert again.reused and again.seconds == 0.0 and again.path == build.path
    with caplog.at_level(logging.DEBUG, logger="qpcontrol"):
        res = riccati(p)
    _same_as_numpy(p, res, bitwise=False)
    assert any("answer through the compiled kernel" in r.getMessage() for r in caplog.records)
    assert kernel_status() == "loaded"


def test_compiled_backend_builds_synchronously_when_asked(rng, fresh_kernels):
    p = random_problem(rng, n=3, m=2, T=6)
    assert kernel_status(3, 2) == "absent"
    threads = threading.active_count()
    _same_as_numpy(p, riccati(p, backend="compiled"), bitwise=False)
    assert kernel_status(3, 2) == "loaded" and threading.active_count() == threads
    assert len(_kernel_files(fresh_kernels)) == 1


@pytest.mark.parametrize("bad", [dict(n=0, m=1), dict(n=3, m=None), dict(n=2.5, m=1), dict(n=True, m=1)])
def test_build_riccati_kernel_rejects_bad_sizes(bad, fresh_kernels):
    with pytest.raises(InputError, match=r"build_riccati_kernel: `[nm]` must be a positive integer"):
        build_riccati_kernel(**bad)
    assert not fresh_kernels.exists()


# --- the cache rules: nothing is loaded from a directory or file that is not the user's own ---------------


@pytest.fixture
def planted(tmp_path):
    """A shared library whose loading writes a marker file (its constructor), and that marker's path."""
    marker = tmp_path / "planted-library-was-loaded"
    src = tmp_path / "planted.c"
    src.write_text('#include <stdio.h>\n__attribute__((constructor)) static void hit(void) '
                   f'{{ FILE* f = fopen("{marker}", "w"); if (f) fclose(f); }}\n'
                   "int riccati_horizon(void) { return 0; }\ndouble rollout(void) { return 0.0; }\n")
    so = tmp_path / "planted.so"
    subprocess.run([compiler(), "-shared", "-fPIC", str(src), "-o", str(so)], check=True)
    return so, marker


def _plant(directory, so, sizes):
    directory.mkdir(parents=True, exist_ok=True)
    cc = compiler()
    for s in (None, sizes):
        (directory / _compiled._file_name(cc, s)).write_bytes(so.read_bytes())
        os.chmod(directory / _compiled._file_name(cc, s), 0o700)


def _hostile(case, cache, so, monkeypatch, tmp_path):
    """Lay out one hostile cache at ``cache`` (every variant holds the planted library under the expected names)."""
    if case == "group-writable root":
        _plant(cache / "riccati", so, (3, 2))
        os.chmod(cache, 0o770)
    elif case == "group-writable kernel directory":
        _plant(cache / "riccati", so, (3, 2))
        os.chmod(cache / "riccati", 0o777)
    elif case == "foreign owner":
        _plant(cache / "riccati", so, (3, 2))
        monkeypatch.setattr(os, "getuid", lambda: os.stat(cache).st_uid + 1)
    elif case == "symlinked kernel directory":
        _plant(tmp_path / "elsewhere", so, (3, 2))
        cache.mkdir(mode=0o700)
        (cache / "riccati").symlink_to(tmp_path / "elsewhere")
    elif case == "library writable by others":
        _plant(cache / "riccati", so, (3, 2))
        for f in (cache / "riccati").iterdir():
            os.chmod(f, 0o777)
    else:  # pragma: no cover
        raise AssertionError(case)


HOSTILE = ["group-writable root", "group-writable kernel directory", "foreign owner", "symlinked kernel directory",
           "library writable by others"]


@pytest.mark.parametrize("case", HOSTILE)
def test_nothing_is_loaded_from_a_hostile_cache(case, rng, fresh_kernels, planted, monkeypatch, tmp_path):
    so, marker = planted
    _hostile(case, fresh_kernels, so, monkeypatch, tmp_path)
    p = random_problem(rng, n=3, m=2, T=6)
    with pytest.warns(UnsafeCacheWarning, match="nothing is loaded from it"):
        res = riccati(p)
    _same_as_numpy(p, res)  # the numpy path answered
    with pytest.warns(UnsafeCacheWarning):
        assert kernel_status() == "absent"
    if case == "library writable by others":
        # the directory is the user's own: an explicit build replaces the refused file by its own (0700)
        build = build_riccati_kernel()
        assert stat.S_IMODE(os.lstat(build.path).st_mode) == 0o700
    else:
        with pytest.raises(SolverNotAvailable, match=r"not built or loaded: cache (directory|path) .*(writable by "
                                                     r"group|owned by uid|symbolic link)"):
            riccati(p, backend="compiled")
        with pytest.raises(SolverNotAvailable):
            build_riccati_kernel(3, 2)
    assert not marker.exists()


def test_the_planted_library_is_detectable_when_loaded(planted):
    """The control of the test above: loading the planted library does leave the marker."""
    import ctypes

    so, marker = planted
    ctypes.CDLL(str(so))
    assert marker.exists()


# --- failures: reported, never a wrong answer ---------------------------------------------------------------


def test_missing_compiler(rng, monkeypatch, fresh_kernels, tmp_path):
    monkeypatch.setenv("QPCONTROL_CC", str(tmp_path / "no-such-cc"))
    p = random_problem(rng, n=3, m=2, T=6)
    _same_as_numpy(p, riccati(p))  # silently numpy: no compiler, nothing to warn about
    with pytest.raises(SolverNotAvailable, match="no C compiler found"):
        riccati(p, backend="compiled")
    with pytest.raises(SolverNotAvailable, match="no C compiler found"):
        build_riccati_kernel()
    assert kernel_status() == "no compiler"


def test_failing_build_raises_and_leaves_nothing(rng, monkeypatch, fresh_kernels, tmp_path):
    broken = _script(tmp_path / "broken-cc", "echo 'broken-cc: internal compiler error' >&2\nexit 1\n")
    monkeypatch.setenv("QPCONTROL_CC", str(broken))
    p = random_problem(rng, n=3, m=2, T=6)
    with pytest.raises(SolverNotAvailable, match="compiling the Riccati kernel.*internal compiler error"):
        riccati(p, backend="compiled")
    assert _kernel_files(fresh_kernels) == []
    _same_as_numpy(p, riccati(p))


def test_a_build_past_the_time_bound_is_stopped(rng, monkeypatch, fresh_kernels, tmp_path):
    slow = _script(tmp_path / "slow-cc", f"sleep 5\nexec {compiler()} \"$@\"\n")
    monkeypatch.setenv("QPCONTROL_CC", str(slow))
    monkeypatch.setattr(_compiled, "BUILD_TIMEOUT", 0.3)
    with pytest.raises(SolverNotAvailable, match=r"took more than 0.3 s; stopped"):
        build_riccati_kernel()
    assert _kernel_files(fresh_kernels) == []


def test_a_build_sweeps_the_temporaries_of_dead_builds_and_nothing_else(fresh_kernels):
    """The rule of the loop's machine code (qpcontrol._cc._sweep), now the kernel's too: a temporary of a build
    whose process has exited, older than any build may run, is removed; a recent one and other files stay."""
    from qpcontrol import _cc

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    d = fresh_kernels / "riccati"
    d.mkdir(parents=True)
    os.chmod(fresh_kernels, 0o700)
    os.chmod(d, 0o700)
    old = os.path.getmtime(d) - _cc.COMPILE_TIMEOUT - 60
    orphan, recent, other = (d / f".riccati_kernel_generic_0123.so.{dead.pid}.7.tmp",
                             d / f".riccati_kernel_generic_0123.so.{dead.pid}.8.tmp", d / "notes.txt")
    for path in (orphan, recent, other):
        path.write_bytes(b"partial")
    for path in (orphan, other):
        os.utime(path, (old, old))
    build = build_riccati_kernel()
    assert sorted(_kernel_files(fresh_kernels)) == sorted([build.path.name, recent.name, other.name])


def test_a_file_that_is_not_our_build_is_never_loaded_and_a_build_replaces_it(rng, fresh_kernels):
    p = random_problem(rng, n=5, m=2, T=6)
    (fresh_kernels / "riccati").mkdir(parents=True, mode=0o700)
    os.chmod(fresh_kernels, 0o700)
    so = fresh_kernels / "riccati" / _compiled._file_name(compiler(), None)
    so.write_bytes(b"not a shared library")
    os.chmod(so, 0o600)
    # a file that does not end with its build's digest is never mapped: as if absent, quietly (the numpy path)
    _same_as_numpy(p, riccati(p))
    assert kernel_status() == "absent"
    with pytest.raises(SolverNotAvailable, match="could not be loaded"):
        _compiled._load(so)  # and the loader itself refuses it, whoever calls it
    # a file with a matching digest that still does not load: said once, and the numpy path answers
    import hashlib

    from qpcontrol import _cc

    body = b"not a shared library either"
    so.write_bytes(body + _cc._TAG + hashlib.sha256(body).hexdigest().encode())
    _compiled._FAILED.pop(str(so), None)
    with pytest.warns(CompiledKernelWarning, match=r"could not be loaded.*build_riccati_kernel\(\) replaces it"):
        _same_as_numpy(p, riccati(p))
    _same_as_numpy(p, riccati(p))  # no second warning (filterwarnings = error)
    assert kernel_status() == "failed"
    build = build_riccati_kernel()
    assert not build.reused and build.path == so
    _same_as_numpy(p, riccati(p), bitwise=False)


def test_cache_is_keyed_by_cpu_features_compiler_and_sizes(rng, monkeypatch, fresh_kernels, tmp_path):
    """Code built with -march=native on one CPU is never loaded on a CPU with other features."""
    p = random_problem(rng, n=2, m=1, T=5)
    cc = compiler()
    monkeypatch.setattr(FEATURES, lambda: "cpu-one")
    key_one = kernel_key(cc)
    assert build_riccati_kernel().path.name == f"riccati_kernel_generic_{key_one}.so"
    _same_as_numpy(p, riccati(p, backend="compiled"), bitwise=False)
    assert _kernel_files(fresh_kernels) == [f"riccati_kernel_generic_{key_one}.so"]
    assert kernel_status() == "loaded"
    monkeypatch.setattr(FEATURES, lambda: "cpu-two")
    assert kernel_key(cc) != key_one and kernel_status() == "absent"  # the other CPU's library is not used
    monkeypatch.setattr(FEATURES, lambda: None)  # unknown features: portable code under its own key
    assert kernel_key(cc) != key_one
    monkeypatch.setattr(FEATURES, lambda: "cpu-one")
    fake = tmp_path / "other-cc"
    fake.symlink_to(cc)
    assert kernel_key(str(fake)) != key_one
    assert len({kernel_key(cc), kernel_key(cc, (2, 1)), kernel_key(cc, (1, 2))}) == 3


_FORK = """
import os, sys, threading
from qpcontrol import _cc
holder = threading.Thread(target=_cc._LOCK.acquire)  # a build "in progress" in another thread
holder.start(); holder.join()
pid = os.fork()
if pid == 0:
    os._exit(0 if _cc._LOCK.acquire(timeout=5) else 1)
_, status = os.waitpid(pid, 0)
print("child", os.waitstatus_to_exitcode(status))
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork")
def test_a_forked_child_never_waits_on_its_parents_build():
    out = subprocess.run([sys.executable, "-c", _FORK], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "child 0"


# --- kernels specialised to the sizes in use (issue 19) -------------------------------------------------------


@pytest.mark.parametrize("n,m", [(1, 1), (4, 1), (6, 3), (12, 4)])
def test_specialised_kernel_equals_the_numpy_recursion(rng, n, m, caplog):
    """Time-varying A_t, B_t, affine drift, singular R_t, process noise: the specialised kernel (built here, into
    the session cache) answers the default path for its sizes; one size up the generic kernel answers."""
    build = build_riccati_kernel(n, m)
    assert build.sizes == (n, m) and f"_n{n}_m{m}_" in build.path.name
    assert any(f"-DQPC_N={n}" == f for f in build.flags) and "-ffast-math" not in build.flags
    assert _compiled.cached_kernel(n, m) is _compiled._LIBS[str(build.path)]  # what the default path runs
    for nn in (n, n + 1):
        p = random_problem(rng, n=nn, m=m, T=23, Q=[random_spd(rng, nn) * 0.1 for _ in range(23)])
        caplog.clear()
        with caplog.at_level(logging.DEBUG, logger="qpcontrol"):
            res = riccati(p)
            traj = rollout(p, rng.standard_normal(nn), res)
        chosen = [r.getMessage() for r in caplog.records if "answer through the compiled kernel" in r.getMessage()]
        if chosen:  # the first call for these sizes in this process says which kernel it chose
            assert (f"_n{n}_m{m}_" in chosen[0]) == (nn == n) and (("_generic_" in chosen[0]) == (nn != n))
        _same_as_numpy(p, res, bitwise=False)
        ref = rollout(p, traj.x[0], res, backend="numpy")
        np.testing.assert_allclose(traj.x, ref.x, rtol=EXACT.rtol, atol=EXACT.atol)
        np.testing.assert_allclose(traj.u, ref.u, rtol=EXACT.rtol, atol=EXACT.atol)
        assert traj.cost == pytest.approx(ref.cost, rel=EXACT.rtol)


def test_a_specialised_kernel_refuses_other_sizes(rng):
    from qpcontrol import SolverFailed

    build_riccati_kernel(2, 1)
    lib = _compiled._LIBS[str(build_riccati_kernel(2, 1).path)]
    with pytest.raises(SolverFailed, match=r"built for other sizes than n=3, m=1"):
        _compiled._backward(random_problem(rng, n=3, m=1, T=4), lib)


@pytest.mark.parametrize("n,m,kind", [(5, 2, "n5_m2"), (_compiled.SPECIALISE_MAX_N + 1, 2, "generic")])
def test_compiled_backend_on_a_fresh_cache_builds_one_kernel_of_the_kind_that_pays(rng, fresh_kernels, n, m, kind):
    p = random_problem(rng, n=n, m=m, T=5)
    _same_as_numpy(p, riccati(p, backend="compiled"), bitwise=False)
    files = _kernel_files(fresh_kernels)
    assert len(files) == 1 and f"_{kind}_" in files[0]


@pytest.mark.parametrize("case", ["group-writable root", "group-writable kernel directory", "symlinked kernel directory"])
def test_one_refused_directory_warns_once_per_call(case, rng, fresh_kernels, planted, monkeypatch, tmp_path):
    """The specialised and the generic kernel were looked up in the same refused directory: two warnings."""
    import warnings

    so, _ = planted
    _hostile(case, fresh_kernels, so, monkeypatch, tmp_path)
    p = random_problem(rng, n=3, m=2, T=6)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        _same_as_numpy(p, riccati(p))
    assert [w.category for w in caught] == [UnsafeCacheWarning], [str(w.message) for w in caught]

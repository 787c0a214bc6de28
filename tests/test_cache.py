"""The per-user cache directory: created 0700, refused where it is not the user's own."""

from __future__ import annotations

import os
import stat

import pytest

from qpcontrol import _cache
from qpcontrol._cache import UnsafeCache, UnsafeCacheWarning, cache_root, checked_dir, checked_file, write_atomic


def test_root_follows_the_variables(monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "a"))
    assert cache_root() == tmp_path / "a"
    monkeypatch.delenv("QPCONTROL_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert cache_root() == tmp_path / "x" / "qpcontrol"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # ignored, as the XDG specification asks
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_root() == tmp_path / "home" / ".cache" / "qpcontrol"


def test_directories_are_created_0700(monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    d = checked_dir("riccati")
    assert d == tmp_path / "c" / "riccati"
    for p in (tmp_path / "c", d):
        assert stat.S_IMODE(os.lstat(p).st_mode) == 0o700
    assert checked_dir("other", create=False) is None and not (tmp_path / "c" / "other").exists()


def test_group_writable_directory_is_refused(monkeypatch, tmp_path):
    root = tmp_path / "c"
    root.mkdir(mode=0o700)
    os.chmod(root, 0o777)
    monkeypatch.setenv("QPCONTROL_CACHE", str(root))
    with pytest.warns(UnsafeCacheWarning, match="writable by group or others"):
        assert checked_dir("riccati") is None
    assert not (root / "riccati").exists()
    with pytest.raises(UnsafeCache, match="mode 0777"):
        checked_dir(warn=False)


def test_symlinked_directory_is_refused(monkeypatch, tmp_path):
    real = tmp_path / "real"
    real.mkdir(mode=0o700)
    (tmp_path / "link").symlink_to(real)
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "link"))
    with pytest.warns(UnsafeCacheWarning, match="symbolic link"):
        assert checked_dir() is None


def test_foreign_owner_is_refused(monkeypatch, tmp_path):
    root = tmp_path / "c"
    root.mkdir(mode=0o700)
    monkeypatch.setenv("QPCONTROL_CACHE", str(root))
    monkeypatch.setattr(_cache.os, "getuid", lambda: os.lstat(root).st_uid + 1)
    with pytest.warns(UnsafeCacheWarning, match="not by this user"):
        assert checked_dir() is None


def test_files_written_atomically_and_checked(monkeypatch, tmp_path):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    d = checked_dir()
    f = d / "lib.so"
    assert not checked_file(f)  # missing: no warning
    write_atomic(f, b"abc")
    assert f.read_bytes() == b"abc" and stat.S_IMODE(os.lstat(f).st_mode) == 0o600
    assert sorted(p.name for p in d.iterdir()) == ["lib.so"]
    assert checked_file(f)
    os.chmod(f, 0o666)
    with pytest.warns(UnsafeCacheWarning, match="cache file"):
        assert not checked_file(f)


def test_two_threads_writing_the_same_file_both_succeed(monkeypatch, tmp_path):
    """The temporary name was per process: a second thread writing the same path got FileExistsError."""
    import threading

    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "c"))
    f = checked_dir() / "lib.so"
    errors, start = [], threading.Barrier(4)

    def write(k):
        start.wait()
        try:
            for _ in range(50):
                write_atomic(f, bytes([k]) * 1000)
        except OSError as exc:  # pragma: no cover - the failure this test guards against
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    data = f.read_bytes()
    assert len(data) == 1000 and len(set(data)) == 1  # one writer's whole file, never a mix
    assert sorted(p.name for p in f.parent.iterdir()) == ["lib.so"]

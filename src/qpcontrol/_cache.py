"""The per-user cache of compiled code: where it is, and the checks made before anything in it is loaded.

Compiled artefacts (the Riccati kernel, a control loop's machine code) are
written and loaded only under one directory owned by the user:

* ``$QPCONTROL_CACHE`` if set, else ``$XDG_CACHE_HOME/qpcontrol``, else
  ``~/.cache/qpcontrol`` (:func:`cache_root`);
* every directory this module creates is made with mode ``0700``;
* before anything is loaded from a directory, the directory (and the file)
  must be owned by the current user and not writable by group or others, and
  must not be a symbolic link (:func:`checked_dir`, :func:`checked_file`).
  A directory that fails the check is refused with a
  :class:`UnsafeCacheWarning` and the caller falls back to its uncompiled
  path: nothing from it is loaded;
* files are written under a temporary name in the same directory and renamed
  into place (:func:`temporary`, :func:`write_atomic`), so no reader sees a partial file.

This is the rule the mission states ("compiled code only from the user's own
0700 cache directory"), written once.
"""

from __future__ import annotations

import logging
import os
import stat
import threading
import warnings
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Iterator

__all__ = ["UnsafeCacheWarning", "cache_root", "checked_dir", "checked_file", "write_atomic", "temporary",
           "UnsafeCache"]

_LOG = logging.getLogger("qpcontrol")

#: permission bits a cache directory or file must not have: writable by group or others
_FORBIDDEN = stat.S_IWGRP | stat.S_IWOTH


class UnsafeCacheWarning(RuntimeWarning):
    """A cache directory or file is not the user's own (owner, mode or a link): nothing is loaded from it."""


class UnsafeCache(OSError):
    """Raised by :func:`checked_dir` / :func:`checked_file` with ``warn=False``; the message says why."""


def cache_root() -> Path:
    """The cache directory: ``$QPCONTROL_CACHE``, else ``$XDG_CACHE_HOME/qpcontrol``, else ``~/.cache/qpcontrol``.

    Relative values of the variables are ignored (the XDG specification asks for absolute paths): a relative
    directory would move with the process's working directory (a service that changes to ``/``, a notebook
    started elsewhere), so machine code would be written to and loaded from wherever the program happens to
    run.  An ignored ``$QPCONTROL_CACHE`` — the caller's own explicit choice — is said once per value with an
    :class:`UnsafeCacheWarning` and a debug record; a relative ``$XDG_CACHE_HOME`` with a debug record.
    """
    explicit = os.environ.get("QPCONTROL_CACHE")
    if explicit and os.path.isabs(explicit):
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    root = Path(xdg) / "qpcontrol" if xdg and os.path.isabs(xdg) else Path.home() / ".cache" / "qpcontrol"
    if explicit and explicit not in _IGNORED:
        _IGNORED.add(explicit)
        _LOG.debug("$QPCONTROL_CACHE=%r is relative and ignored; the cache is %s", explicit, root)
        warnings.warn(f"$QPCONTROL_CACHE={explicit!r} is a relative path and is ignored (a cache must not move with "
                      f"the working directory): the cache is {root}; set an absolute path", UnsafeCacheWarning,
                      stacklevel=2)
    if xdg and not os.path.isabs(xdg) and xdg not in _IGNORED:
        _IGNORED.add(xdg)
        _LOG.debug("$XDG_CACHE_HOME=%r is relative and ignored (XDG base directory specification)", xdg)
    return root


#: relative values of the variables already reported (once each per process)
_IGNORED: set[str] = set()


def _problem(st: os.stat_result, path: Path, directory: bool) -> str | None:
    """Why nothing may be loaded from ``path`` (a cache directory or file, of status ``st``), or ``None``."""
    what = "cache directory" if directory else "cache file"
    if stat.S_ISLNK(st.st_mode):
        return f"{what} {path} is a symbolic link"
    if not (stat.S_ISDIR if directory else stat.S_ISREG)(st.st_mode):
        return f"{what} {path} is not a {'directory' if directory else 'regular file'}"
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        return f"{what} {path} is owned by uid {st.st_uid}, not by this user (uid {os.getuid()})"
    if st.st_mode & _FORBIDDEN:
        return f"{what} {path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    return None


def _refuse(reason: str, warn: bool) -> None:
    _LOG.debug("cache refused: %s", reason)
    if warn:
        warnings.warn(f"{reason}: nothing is loaded from it (the uncompiled path answers)", UnsafeCacheWarning,
                      stacklevel=3)
        return
    raise UnsafeCache(reason)


def checked_dir(sub: str = "", *, create: bool = True, warn: bool = True) -> Path | None:
    """The cache directory ``cache_root() / sub``, created ``0700`` if asked and checked; ``None`` if refused.

    Parameters
    ----------
    sub : str
        A relative sub-directory (for example ``"riccati"``); empty for the root itself.
    create : bool
        Create missing directories (mode ``0700``). Without it a missing directory gives ``None`` silently.
    warn : bool
        Refuse with an :class:`UnsafeCacheWarning` and return ``None`` (default), or raise :class:`UnsafeCache`.

    Returns
    -------
    pathlib.Path or None
        The directory, owned by the user, not a link and not writable by group or others; ``None`` where it
        is missing (``create=False``), cannot be created, or fails the check.
    """
    root, parts = cache_root(), Path(sub).parts
    for d in [root.joinpath(*parts[:i]) for i in range(len(parts) + 1)]:  # the root, then each level of sub
        try:
            st = os.lstat(d)
        except FileNotFoundError:
            if not create:
                return None
            try:
                os.makedirs(d, mode=0o700, exist_ok=True)
                st = os.lstat(d)
            except OSError as exc:
                _LOG.debug("cache directory %s cannot be created: %s", d, exc)
                return None
        except OSError as exc:
            _LOG.debug("cache directory %s cannot be read: %s", d, exc)
            return None
        reason = _problem(st, d, directory=True)
        if reason is not None:
            _refuse(reason, warn)
            return None
    return root / sub


def checked_file(path: Path, *, warn: bool = True) -> bool:
    """True if ``path`` exists and may be loaded: owned by the user, not a link, not writable by group or others.

    A missing file gives ``False`` silently; a file that fails the check gives ``False`` with an
    :class:`UnsafeCacheWarning` (or raises :class:`UnsafeCache` with ``warn=False``).
    """
    try:
        st = os.lstat(path)
    except OSError:
        return False
    reason = _problem(st, path, directory=False)
    if reason is not None:
        _refuse(reason, warn)
        return False
    return True


@contextmanager
def temporary(path: Path) -> Iterator[Path]:
    """A temporary name beside ``path`` for one writer, renamed onto it when the block ends, removed if it fails.

    The name, ``.<name>.<pid>.<thread>.tmp``, is per process and thread: two threads writing one file never
    write into each other's temporary.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with suppress(FileNotFoundError):
            os.unlink(tmp)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a :func:`temporary` name in the same directory (mode 0600).

    Raises
    ------
    OSError
        If the directory cannot be written; no partial file is left behind.
    """
    with temporary(path) as tmp:
        with os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600), "wb") as fh:
            fh.write(data)

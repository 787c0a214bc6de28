"""A control loop's CasADi functions as machine code, built when the caller asks, in the per-user cache.

CasADi evaluates an ``SX`` function by interpreting its instruction list, about
2 ns per instruction; the same function generated as C and compiled runs
about ten times faster (measured: 0.40 against 4.2 us for the 2280
instructions of an IK step's numbers).  :func:`compiled` is called by
:meth:`QP.loop(..., jit=True) <qpcontrol.QP.loop>` only, synchronously: the C
source of the function (``casadi.CodeGenerator``) names the artefact
``<function>_<sha256 of source, compiler identity and flags>.so`` in
``checked_dir("loop")``, which :func:`qpcontrol._cc.built` loads with
``casadi.external``, compiling it first where the cache does not hold a
loadable one (the rules of the cache and of a build are stated there).

The code is compiled without contraction to fused multiply-adds
(``-ffp-contract=off``) or any fast-math flag, so it rounds as the interpreter does;
the loop still compares each compiled function with its interpreted original
before it uses it.  Where no machine code can be had, :func:`compiled` says why
(no compiler, ``QPCONTROL_JIT=0``, a refused cache, a compiler error) and the loop
stays interpreted, with that reason in its ``info``.
"""

from __future__ import annotations

import hashlib
import logging
import os
import warnings
from typing import Any

from .._cache import UnsafeCache, UnsafeCacheWarning, checked_dir
from .._cc import BuildError, built, compiler, compiler_id

__all__ = ["compiled", "FLAGS"]

FLAGS = ("-O2", "-ffp-contract=off")

_LOG = logging.getLogger("qpcontrol")


def compiled(f: Any) -> tuple[Any | None, str]:
    """``(the compiled twin of the SX function f, "")`` or ``(None, why not)`` (module docstring)."""
    if os.environ.get("QPCONTROL_JIT", "1") == "0":
        return None, "machine code disabled by QPCONTROL_JIT=0"
    cc = compiler()
    if cc is None:
        return None, "no C compiler ($QPCONTROL_CC, $CC, cc, gcc)"
    try:
        directory = checked_dir("loop", warn=False)
    except UnsafeCache as exc:
        warnings.warn(f"{exc}: nothing is loaded from it (the loop stays interpreted)", UnsafeCacheWarning,
                      stacklevel=3)
        return None, f"unsafe cache: {exc}"
    if directory is None:
        return None, "the cache directory cannot be created"
    import casadi as ca

    cg = ca.CodeGenerator(f.name(), {"with_header": False})
    cg.add(f)
    src = cg.dump()
    key = hashlib.sha256("\0".join((src, cc, compiler_id(cc), *FLAGS)).encode()).hexdigest()[:32]
    lib = directory / f"{f.name()}_{key}.so"
    try:
        g, _ = built(lib, src, cc, FLAGS, lambda p: ca.external(f.name(), str(p)), (RuntimeError,),
                     what=f"the machine code of {f.name()}")
    except BuildError as exc:
        return None, str(exc)[:300]
    except RuntimeError as exc:  # CasADi could not load even a new build
        return None, f"loading {lib} failed: {exc}"[:300]
    _LOG.debug("loop: loaded machine code of %s from %s", f.name(), lib)
    return g, ""

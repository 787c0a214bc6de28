"""A CasADi SX function evaluated through ``Function.buffer()`` on arrays bound once, with a compiled twin.

The base of the loop's two SX functions (:mod:`~qpcontrol.laws.ik._hier_rot_sx`,
:mod:`~qpcontrol.laws.ik._hier_cert_sx`): the interpreted function is the definition; :meth:`BoundSx.bind`
switches the buffers to a twin of the same signature (machine code from :func:`qpcontrol.loop.jit.compiled`),
:meth:`BoundSx.evaluate` gives every output at given inputs, for the bit-for-bit comparison before a twin is
used.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..._casadi_buffer import buffered

__all__ = ["BoundSx"]


class BoundSx:
    """An SX function on bound arrays (module docstring).

    Subclasses set ``_fn`` (the SX function) and ``_args``/``_outs`` (its bound arrays), define ``run``, then
    call :meth:`bind` with ``_fn``.
    """

    _fn: Any
    _args: list[NDArray[np.float64]]
    _outs: list[NDArray[np.float64]]

    @property
    def function(self) -> Any:
        """The interpreted CasADi SX function (the definition; a compiled twin must reproduce it)."""
        return self._fn

    def bind(self, fn: Any) -> None:
        """Evaluate with ``fn``: the interpreted :attr:`function` or its compiled twin (same signature)."""
        self._bound_fn = fn  # the buffer reads this function's memory: keep it alive
        self._buf, self._run = buffered(fn, self._args, self._outs)

    def run(self, *args: Any) -> Any:
        raise NotImplementedError

    def evaluate(self, *args: Any) -> list[NDArray[np.float64]]:
        """Copies of every output after ``run(*args)`` (the comparison of a compiled twin with the interpreter)."""
        self.run(*args)
        return [a.copy() for a in self._outs]

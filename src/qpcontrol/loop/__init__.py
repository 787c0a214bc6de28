"""The explicit control loop: :class:`ControlLoop`, made by :meth:`QP.loop <qpcontrol.QP.loop>`.

It is built from a :class:`~qpcontrol.parametric.ParametricProgram` alone and knows nothing of the
modelling DSL: :mod:`~qpcontrol.loop.control` (the loop, its fallbacks and its report),
:mod:`~qpcontrol.loop.daqp` (the DAQP step on bound buffers), :mod:`~qpcontrol.loop.certificate`
(our certificate on CasADi symbols) and :mod:`~qpcontrol.loop.jit` (machine code in the per-user cache).
"""

from .control import ENGINES, ControlLoop  # noqa: F401 - ENGINES: a table the DSL reads, not API

__all__ = ["ControlLoop"]  # ENGINES stays importable (the DSL reads it) but is a table, not API

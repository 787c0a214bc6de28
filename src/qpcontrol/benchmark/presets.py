r"""qpbenchmark's four presets: validation tolerances, the time limit and the solver settings that go with them.

The tolerances are qpbenchmark 2.7's ``TestSet.define_tolerances`` (stated once here; a test
compares them with the installed qpbenchmark):

============  =======  =======  =======  ===========
preset        primal   dual     gap      time limit
============  =======  =======  =======  ===========
default       1        1        1        10 s
low_accuracy  1e-3     1e-3     1e-3     10 s
mid_accuracy  1e-6     1e-6     1e-6     10 s
high_accuracy 1e-9     1e-9     1e-9     10 s
============  =======  =======  =======  ===========

The settings of a preset for one of our backends (:func:`settings`) are qpbenchmark's own
``SolverSettings`` for the backend of the same name (``eps_abs``, ``eps_rel = 0``, the time limit,
``check_duality_gap``; ``default`` sets none), read from the installed qpbenchmark; backends
qpbenchmark does not know (the CasADi plugins, ``kkt``) and the ``default`` preset run at our
registry's settings (tight, :data:`~qpcontrol.tolerances.SOLVER_EPS`), which the report says.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

__all__ = ["Preset", "PRESETS", "PRESET_NAMES", "SHIFT", "settings"]


@dataclass(frozen=True)
class Preset:
    """One preset: tolerances on the primal residual, dual residual and duality gap, and the time limit [s]."""

    name: str
    primal: float
    dual: float
    gap: float
    runtime: float


#: the shift of qpbenchmark's shifted geometric means.
SHIFT = 10.0

#: qpbenchmark's presets (module docstring), in report order.
PRESETS: dict[str, Preset] = {
    "default": Preset("default", 1.0, 1.0, 1.0, 10.0),
    "low_accuracy": Preset("low_accuracy", 1e-3, 1e-3, 1e-3, 10.0),
    "mid_accuracy": Preset("mid_accuracy", 1e-6, 1e-6, 1e-6, 10.0),
    "high_accuracy": Preset("high_accuracy", 1e-9, 1e-9, 1e-9, 10.0),
}
PRESET_NAMES = tuple(PRESETS)

#: our backends whose settings are qpbenchmark's for the same name.
_SAME_NAME = ("osqp", "clarabel", "daqp", "highs", "piqp", "proxqp", "quadprog", "scs")


def _qpbenchmark_settings() -> dict[str, Any] | None:
    """The ``SolverSettings`` of qpbenchmark per preset, or None if qpbenchmark is not installed."""
    try:
        from qpbenchmark.solver_settings import SolverSettings
        from qpbenchmark.test_set import TestSet
    except ImportError:
        return None

    class _Probe(TestSet):  # the base class's own definitions, on no problems
        description = title = ""
        sparse_only = False

        def __iter__(self):  # type: ignore[no-untyped-def]
            return iter(())

    probe = _Probe.__new__(_Probe)
    probe.tolerances, probe.solver_settings = {}, {}
    TestSet.define_tolerances(probe)
    TestSet.define_solver_settings(probe)
    assert all(isinstance(s, SolverSettings) for s in probe.solver_settings.values())
    return {"tolerances": probe.tolerances, "settings": probe.solver_settings}


_CACHE: dict[str, Any] = {}


def settings(solver: str, preset: str) -> tuple[dict[str, Any], str]:
    """The backend settings of ``solver`` under ``preset`` and where they come from.

    Returns ``({}, "registry")`` where our registry's settings apply (module docstring).
    """
    if "qpb" not in _CACHE:
        _CACHE["qpb"] = _qpbenchmark_settings()
    qpb = _CACHE["qpb"]
    if preset == "default" or solver not in _SAME_NAME or qpb is None:
        return {}, "registry"
    out = dict(qpb["settings"][preset][solver])
    out.pop("verbose", None)
    if solver == "qpoases":
        out.pop("predefined_options", None)
    return out, "qpbenchmark"

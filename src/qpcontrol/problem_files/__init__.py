"""Declarative problem files (``problems/**/*.toml``): the schema, the loader and the kinds registry.

``load_problem(path)`` validates a file into a :class:`ProblemSpec`; ``build_case(spec)`` turns it
into the program every solver gets and the closed form it must reproduce.  See
``docs/problem-files.md`` (generated from :mod:`qpcontrol.problem_files.schema`).
"""

from __future__ import annotations

from .kinds import Case, Kind, get_kind, registry
from .load import ProblemSpec, expand_paths, load_problem, load_text, resolve_data

__all__ = ["ProblemSpec", "Case", "Kind", "load_problem", "load_text", "expand_paths", "registry", "get_kind",
           "resolve_data", "build_case"]


def build_case(spec: ProblemSpec, seed: int | None = None) -> Case:
    """Build the program and closed form of ``spec`` (with ``data.random`` generated from ``seed``, if any).

    Raises
    ------
    ProblemFileError
        If generated data violate the schema.
    """
    kind = get_kind(spec.kind, spec.path)
    data = resolve_data(kind, spec.path, spec.raw_data, seed if seed is not None else spec.seed)
    return kind.build(data, spec.expected)

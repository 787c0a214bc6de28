"""Declarative problem files (``problems/**/*.toml``): the schema, the loader and the kinds registry.

``load_problem(path)`` validates a file into a :class:`ProblemSpec`; ``build_case(spec)`` turns it
into the program every solver gets and the closed form it must reproduce.  See
``docs/problem-files.md`` (generated from :mod:`qpcontrol.problem_files.schema`).
"""

from __future__ import annotations

from ..exceptions import InputError, ProblemFileError
from .kinds import Case, Kind, get_kind, registry
from .load import ProblemSpec, expand_paths, load_problem, load_text, resolve_data

__all__ = ["ProblemSpec", "Case", "Kind", "load_problem", "load_text", "expand_paths", "registry", "get_kind",
           "resolve_data", "build_case"]


#: the file name of messages raised by a kind's ``build``, which sees the data but not the file.
_NO_FILE = "<problem>"


def build_case(spec: ProblemSpec, seed: int | None = None) -> Case:
    """Build the program and closed form of ``spec`` (with ``data.random`` generated from ``seed``, if any).

    Raises
    ------
    ProblemFileError
        If generated data violate the schema, the kind or its law refuse the data (an
        :class:`~qpcontrol.exceptions.InputError` of the law, with the file's name added), or the
        problem does not fit in memory.
    """
    kind = get_kind(spec.kind, spec.path)
    data = resolve_data(kind, spec.path, spec.raw_data, seed if seed is not None else spec.seed)
    try:
        return kind.build(data, spec.expected)
    except ProblemFileError as exc:  # a kind's own check, worded before it knew the file
        raise ProblemFileError(str(exc).replace(_NO_FILE, spec.path, 1)) from exc
    except InputError as exc:  # the law refused the file's data: name the file (the message names the argument)
        raise ProblemFileError(f"{spec.path}: data: {exc}") from exc
    except MemoryError as exc:
        raise ProblemFileError(f"{spec.path}: data: the problem is too large to build here ({exc})") from exc

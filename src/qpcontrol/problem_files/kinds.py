r"""The registry of problem kinds: for each ``kind``, its data keys, its builder and its closed form.

A :class:`Kind` is data plus two functions:

* ``build(data, rng) -> Case``: the file's validated ``[data]`` to a
  :class:`~qpcontrol.program.QuadraticProgram` (through the modelling DSL and ``QP.compile()``)
  together with the closed-form answer it must reproduce;
* ``generate(random, rng) -> dict`` (optional): the data of a ``data.random`` table for one seed.

A :class:`Case` says how to compare: entry by entry for the variables named in ``reference``
(where the minimiser is unique), or by the objective only (degenerate problems).

Adding kinds is one module: it defines its :class:`Kind` records and lists them in ``KINDS``;
:data:`MODULES` names it.  A kind whose law is not importable yet says so through ``available``:
its files are then reported as unavailable, while its schema, documentation and template exist.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..exceptions import ProblemFileError
from .schema import Key

__all__ = ["Kind", "Case", "KindUnavailable", "registry", "get_kind", "MODULES"]

#: modules that define kinds (each has a ``KINDS`` list).
MODULES = (
    "qpcontrol.problem_files.kinds_lq",
    "qpcontrol.problem_files.kinds_process",
    "qpcontrol.problem_files.kinds_qp",
    "qpcontrol.problem_files.kinds_ik",
)

class KindUnavailable(ProblemFileError):
    """A known kind whose law is not importable here (the section-3 laws before they are merged)."""


@dataclass
class Case:
    """One built problem: the program every solver gets and the closed form it must reproduce.

    Attributes
    ----------
    program : QuadraticProgram
        The standard form, built through the modelling DSL.
    reference : dict of str to ndarray
        Closed-form value of each compared variable block (``program.variables`` names). Empty:
        compare the objective only (the minimiser is not unique).
    objective : float or None
        The closed-form optimal objective (None: not known; then the solvers' median is the reference).
    closed_form : str
        What the reference is, for a person ("Riccati rollout (eqs. 24-27)").
    cross_check : float or None
        Largest deviation between two independent closed forms (e.g. the structured and the
        general Riccati recursion), shown on the closed-form row.
    extras : dict
        Whatever the plot of this kind needs (trajectories, configurations, targets).
    """

    program: Any
    reference: dict[str, np.ndarray]
    objective: float | None
    closed_form: str
    cross_check: float | None = None
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Kind:
    """A problem kind (module docstring).

    Attributes
    ----------
    name : str
    summary : str
        One line for the documentation.
    equations : str
        The seed equations it implements, e.g. ``"(17)-(27)"``.
    keys : tuple of Key
        The keys of its ``[data]`` table.
    build : callable
        ``(data: dict, expected: dict) -> Case``, on validated data (``expected`` is the file's table).
    random_keys : tuple of Key
        Keys of its ``data.random`` table (empty: the kind has no generator).
    generate : callable, optional
        ``(random: dict, rng) -> dict`` of data values, validated like inline data.
    finish : callable, optional
        ``(data: dict, file: str) -> dict``: rules across keys (a target's length against its task
        map, "A and B, or a model"), run after the key-by-key validation; raises
        :class:`~qpcontrol.exceptions.ProblemFileError` naming the key.
    expand : callable, optional
        ``(model: dict, raw: dict) -> dict``: the data keys a named model (the validated ``data.model`` table)
        stands for; a key given both ways is an error.
    plot : callable, optional
        ``(case, values, figure) -> None``: draws the picture of ``qpcontrol plot`` (``values``: the
        solver's variables, or None).
    available : callable, optional
        ``() -> reason or None``: why the kind cannot run here (its law is missing), checked at load.
    literal_x : bool
        True if its builder compares the solvers' point with ``expected.x`` (else that key is refused at load:
        the kind is compared with its closed form, and a literal point would be ignored).
    """

    name: str
    summary: str
    equations: str
    keys: tuple[Key, ...]
    build: Callable[..., Case]
    random_keys: tuple[Key, ...] = ()
    generate: Callable[..., dict[str, Any]] | None = None
    finish: Callable[..., dict[str, Any]] | None = None
    expand: Callable[..., dict[str, Any]] | None = None
    plot: Callable[..., Any] | None = None
    available: Callable[[], str | None] | None = None
    literal_x: bool = False

    @property
    def data_keys(self) -> tuple[Key, ...]:
        """The ``[data]`` keys including the ``random`` table where the kind has a generator."""
        npz = Key("file", "str", "an .npz archive in this file's folder or below it (no absolute path, no '..') "
                  "whose arrays are further data keys", '"matrices.npz"', default=None)
        if not self.random_keys:
            return (*self.keys, npz)
        rnd = Key("random", "table", "generate the keys marked *generated* from a seed instead of writing them "
                  "(`qpcontrol check --seeds N` re-generates them per seed)", "", default=None, keys=self.random_keys)
        return (*self.keys, npz, rnd)


_REGISTRY: dict[str, Kind] | None = None


def registry() -> dict[str, Kind]:
    """Every kind, by name."""
    global _REGISTRY
    if _REGISTRY is None:
        _REGISTRY = {k.name: k for mod in MODULES for k in importlib.import_module(mod).KINDS}
    return _REGISTRY


def get_kind(name: str, file: str = "<problem>", *, runnable: bool = True) -> Kind:
    """The kind called ``name`` (with ``runnable``: only if its law is importable here).

    Raises
    ------
    ProblemFileError
        If there is none; the message lists the kinds and the closest name.
    KindUnavailable
        With ``runnable``, if the kind's law is missing here.
    """
    import difflib

    reg = registry()
    if name in reg:
        kind = reg[name]
        why = kind.available() if (runnable and kind.available is not None) else None
        if why:
            raise KindUnavailable(f"{file}: kind: {name!r} is not available here: {why}")
        return kind
    near = difflib.get_close_matches(name, list(reg), n=1)
    hint = f" (did you mean {near[0]!r}?)" if near else ""
    raise ProblemFileError(f"{file}: kind: unknown kind {name!r}{hint}; expected one of {sorted(reg)}")

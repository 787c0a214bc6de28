r"""The control-QP test set: every family of :mod:`.families_lq` and :mod:`.families_ik`, in a fixed order.

``plan("full")`` lists the whole set (223 members: name, family, parameters) without building
anything; ``build("full")`` builds it (each member with its reference and provenance; about 15 s
on a quiet machine, one certified active-set solve per optimal member) and ``build("ci")`` a
slice of every family small enough for the test suite.  Names are unique and stable
(``family/parameters``), so records of different runs line up.  A planned member always builds
(a family that cannot certify a member raises), so the planned count is the built count.
"""

from __future__ import annotations

from typing import Any, Callable, Iterator

from ..exceptions import InputError
from .families_ik import eps_members, ik_members, level_members, loss_members, osc_members
from .families_lq import constrained_members, infeasible_members, lq_members, mpc_window_members
from .members import Member, Planned

__all__ = ["build", "plan", "FAMILIES", "SIZES", "summary"]

#: the families, in the order of the set.
FAMILIES: tuple[tuple[str, Callable[[bool], Iterator[Planned]]], ...] = (
    ("lq", lq_members), ("constrained_lq", constrained_members), ("mpc_window", mpc_window_members),
    ("ik", ik_members), ("loss", loss_members), ("hier_level", level_members), ("osc", osc_members),
    ("eps_sweep", eps_members), ("infeasible", infeasible_members))

#: the sizes :func:`build` takes.
SIZES = ("full", "ci")


def plan(size: str = "full", families: tuple[str, ...] | None = None) -> list[Planned]:
    """The members of the set, not yet built (module docstring).

    Parameters
    ----------
    size : {"full", "ci"}
    families : tuple of str, optional
        Only these families (names of :data:`FAMILIES`).

    Raises
    ------
    InputError
        On an unknown size or family.
    """
    if size not in SIZES:
        raise InputError(f"`size` must be one of {list(SIZES)}; got {size!r}")
    names = [f for f, _ in FAMILIES]
    unknown = sorted(set(families or ()) - set(names))
    if unknown:
        raise InputError(f"unknown test-set families {unknown}; expected some of {names}")
    out: list[Planned] = []
    for name, gen in FAMILIES:
        if families is None or name in families:
            out.extend(gen(size == "full"))
    seen = [p.name for p in out]
    assert len(seen) == len(set(seen)), "test-set names must be unique"
    return out


def build(size: str = "full", families: tuple[str, ...] | None = None) -> list[Member]:
    """The members of :func:`plan`, built (each with its reference and provenance).

    Raises
    ------
    InputError
        On an unknown size or family.
    """
    return [p.make() for p in plan(size, families)]


def summary(members: list[Member]) -> dict[str, Any]:
    """Counts by family, by expected status and by kind of reference."""
    fam: dict[str, int] = {}
    status: dict[str, int] = {}
    ref: dict[str, int] = {}
    for m in members:
        f = m.provenance.get("family", "?")
        fam[f] = fam.get(f, 0) + 1
        status[m.expected] = status.get(m.expected, 0) + 1
        key = m.reference.split(":")[0].split(" (")[0]
        ref[key] = ref.get(key, 0) + 1
    return {"members": len(members), "families": fam, "expected": status, "references": ref}

"""Virtual column ids of decision variables: unique within a process, renumbered when a problem is copied.

Each variable owns one *block* of ids, ``block << BLOCK_BITS`` + offset, blocks handed out in increasing order
by a per-process counter.  A problem's expressions, column maps and ownership checks compare these ids, so two
problems must never hold the same block.  Two ways could make them do so:

- a problem unpickled in another process (a Dask worker, a ``spawn`` child) brings the blocks of the process
  that pickled it, which this process's counter hands out again;
- a deep copy of a problem holds the original's blocks.

So every object holding ids pickles with a *mark* (:data:`MARK`): at load, the first occurrence in one
``pickle.load`` makes one :class:`Renumbering` shared by every object of that load (the unpickler's memo), which
shifts the ids by whole blocks into a range reserved now (order and offsets kept: ``cols`` stay sorted).  A load
in the process that pickled keeps the ids (they are its own: a pickled
:class:`~qpcontrol.solution.Solution` still answers for the problem's variables).  A deep copy of a problem
renumbers its blocks likewise (:meth:`qpcontrol.QP.__deepcopy__`).
"""

from __future__ import annotations

import threading
import uuid
from typing import Any

import numpy as np

from .._forks import in_child
from ..exceptions import InputError

__all__ = ["BLOCK_BITS", "new_columns", "reserve_blocks", "Renumbering", "KEEP", "MARK", "renumbering_of"]

#: a block's ids are ``block << BLOCK_BITS`` + offset: every variable has fewer than 2**32 entries
BLOCK_BITS = 32
#: blocks stay below 2**30, so that every id (and a shift of ids) fits an int64
_MAX_BLOCKS = 1 << 30

_lock = threading.Lock()
_next = 0
#: this process's identity, in each pickle's mark (a forked child gets its own)
_origin = uuid.uuid4().hex


def reserve_blocks(k: int) -> int:
    """Reserve ``k`` consecutive fresh blocks (above every earlier reservation); returns the first."""
    global _next
    with _lock:
        start = _next
        if start + k > _MAX_BLOCKS:
            raise InputError(f"this process has used up its {_MAX_BLOCKS} variable blocks (variables declared, "
                             "problems unpickled or copied)")
        _next = start + k
    return start


def new_columns(size: int) -> int:
    """Reserve ``size`` fresh virtual column ids (consecutive, above every earlier reservation); returns the first."""
    if size >= 1 << BLOCK_BITS:
        raise InputError(f"a variable of {size} entries is too large (at most {(1 << BLOCK_BITS) - 1})")
    return reserve_blocks(1) << BLOCK_BITS


@in_child
def _after_fork_in_child() -> None:
    global _lock, _origin
    _lock = threading.Lock()  # a thread of the parent may have held it
    _origin = uuid.uuid4().hex  # parent and child now hand out the same blocks: a pickle between them renumbers



class Renumbering:
    """Old ids -> new ids, a shift by ``shift`` whole blocks (one per load or copy; ``KEEP`` shifts nothing).

    Parameters
    ----------
    shift : int
        Blocks added to every id.
    lo, hi : int
        The range of old blocks it was reserved for (a copy's; a load's is every block of the pickling process).
    """

    def __init__(self, shift: int, lo: int = 0, hi: int = -1):
        self.shift = shift << BLOCK_BITS
        self.lo, self.hi = lo, hi
        self._done: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def cols(self, a: np.ndarray) -> np.ndarray:
        """The renumbered ids ``a`` (one array renumbered once: arrays shared before stay shared)."""
        if not self.shift or a.size == 0:
            return a
        hit = self._done.get(id(a))
        if hit is not None and hit[0] is a:
            return hit[1]
        out = a + np.int64(self.shift)
        out.flags.writeable = a.flags.writeable
        self._done[id(a)] = (a, out)
        return out

    def base(self, b: int) -> int:
        """The renumbered first id of a variable."""
        return b + self.shift

    def __reduce__(self) -> Any:
        return (_keep, ())


KEEP = Renumbering(0)


def _keep() -> Renumbering:
    return KEEP


def _renumbering(origin: str, count: int) -> Renumbering:
    """At load: the pickling process's blocks ``0 .. count-1`` shifted into fresh ones (none in that process)."""
    if origin == _origin:
        return KEEP
    return Renumbering(reserve_blocks(max(count, 1)), 0, count - 1)


class _Mark:
    """Pickled with every object holding ids: loaded once per ``pickle.load``, as that load's renumbering."""

    def __reduce__(self) -> Any:
        return (_renumbering, (_origin, _next))

    def __copy__(self) -> _Mark:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> Renumbering:
        return KEEP  # a deep copy of a problem put its own renumbering in the memo (QP.__deepcopy__)


MARK = _Mark()


def renumbering_of(mark: Any) -> Renumbering:
    """The renumbering an object was loaded or copied with (``MARK`` itself: a shallow copy, which keeps ids)."""
    return mark if isinstance(mark, Renumbering) else KEEP


def for_copy(bases: list[int], memo: dict[int, Any]) -> Renumbering:
    """The renumbering of a deep copy of a problem whose variables start at ``bases``, put in the copy's memo.

    One already there (another problem of the same copy) is reused when it covers these blocks (a problem and
    its linearisation share their variables).
    """
    blocks = [b >> BLOCK_BITS for b in bases] or [0]
    lo, hi = min(blocks), max(blocks)
    have = memo.get(id(MARK))
    if isinstance(have, Renumbering) and have.lo <= lo and hi <= have.hi:
        return have
    r = Renumbering(reserve_blocks(hi - lo + 1) - lo, lo, hi)
    memo[id(MARK)] = r
    return r

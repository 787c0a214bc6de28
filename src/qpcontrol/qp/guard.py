"""One re-entrant lock per problem: calls on one :class:`~qpcontrol.QP` from several threads are serialised.

A host program (a ROS node whose callback thread updates the parameters while a timer thread solves, two
Dask tasks sharing one problem) may call one problem from several threads.  Each public method that reads
or changes the problem's state holds its lock, so that

- an update is applied whole before or after a solve, never in between: the program solved, ``sol.x``,
  ``sol[expr]`` and the duals all belong to one complete set of parameter values;
- a parameter's ``p.value = ...`` waits likewise (a parameter holds its problem's lock);
- two solves never run at once on the one warm-start session of a backend (OSQP's C workspace is not
  re-entrant: two threads inside it crash the process).

The lock is re-entrant (a method may call another).  A forked child gets a free lock for every live problem
(the thread that held one in the parent does not exist there), and a pickled or copied problem gets its own.
"""

from __future__ import annotations

import functools
import threading
import weakref
from typing import Any, Callable, TypeVar

from .._forks import in_child

__all__ = ["give_lock", "locked"]

F = TypeVar("F", bound=Callable[..., Any])

#: every live problem, so that a forked child can give each a free lock
_PROBLEMS: weakref.WeakSet[Any] = weakref.WeakSet()


def give_lock(problem: Any) -> None:
    """Give ``problem`` a fresh lock, shared by its parameters (at creation, after unpickling or copying)."""
    problem._lock = threading.RLock()
    for p in getattr(problem, "parameters", {}).values():
        p._lock = problem._lock
    _PROBLEMS.add(problem)


@in_child
def _after_fork_in_child() -> None:
    for problem in list(_PROBLEMS):
        give_lock(problem)



def locked(method: F) -> F:
    """``method`` run while holding its problem's lock."""

    @functools.wraps(method)
    def run(problem: Any, /, *args: Any, **kwargs: Any) -> Any:  # positional-only: qp.update(self=...) works
        with problem._lock:
            return method(problem, *args, **kwargs)

    return run  # type: ignore[return-value]

"""Executors: where the tasks of a check run (:mod:`qpcontrol.check`) execute.

* :class:`LocalExecutor` (the default): a pool of ``jobs`` worker processes, started once and
  reused, since importing the solver stack costs about a second per interpreter.  Each task has a
  time limit: a worker that exceeds it is killed and replaced (the task is reported as
  ``timeout``), one that dies (a crashing solver) is replaced too (``solver_error``), and the run
  goes on.  Even with ``jobs = 1`` the tasks run in a worker, so a hang can always be stopped.
  The workers are the parallelism, and they inherit the caller's environment as it is: ``jobs``
  processes with a BLAS pool each oversubscribe the cores (measured on this 2-core machine under
  load: the same 108 benchmark tasks took 43 s with OpenBLAS' default threads and 13 s with one),
  so the ``qpcontrol`` command sets :data:`WORKER_THREADS` in its own environment where they are
  unset (:func:`qpcontrol.cli.main`); a host program that runs a pool itself chooses its own.
* :class:`DaskExecutor`: the same tasks submitted to a Dask distributed scheduler
  (``--cluster tcp://host:8786``; the ``distributed`` extra).  The time limit is enforced inside
  the task (a hung solve is abandoned in its thread, and the task reports ``timeout``); a worker
  that dies is restarted by its nanny and the task retried, then reported as ``solver_error``.

Both return the records in task order, whatever the order of completion.  They know nothing of
what a task is: the caller names the task function (``"module:function"``, imported by each
worker) and gives the factory of the record of a task that did not come back.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import time
from collections import deque
from multiprocessing.connection import wait
from typing import Any, Callable

from .exceptions import InputError, QPControlError

__all__ = ["LocalExecutor", "DaskExecutor", "MissingDependency"]

#: seconds a worker gets to import the solver stack and report ready.
START_TIMEOUT = 120.0


class MissingDependency(QPControlError, ImportError):
    """An optional dependency (matplotlib, dask distributed) is not installed; the message says which extra."""


#: ``(task, status, message) -> record``: the record of a task that did not come back.
Failure = Callable[[Any, str, str], dict[str, Any]]


#: the transports of a Dask scheduler address that ``--cluster`` takes
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")


def scheduler_address(address: str) -> str:
    """``address`` checked as a Dask scheduler address, ``scheme://host:port`` (``host:port`` means ``tcp://``).

    Checked before any connection is tried: Dask itself takes about 40 s to give up on a malformed address,
    with a traceback from its communication layer.

    Raises
    ------
    InputError
        If it is not ``scheme://host:port`` with a scheme of :data:`SCHEDULER_SCHEMES`, a host, and a port in
        1..65535; the message names ``--cluster``.
    """
    from urllib.parse import urlsplit

    text = address.strip() if isinstance(address, str) else ""
    full = text if "://" in text else f"tcp://{text}"
    why = ""
    try:
        parts = urlsplit(full)
        port = parts.port
    except ValueError as exc:
        parts, port, why = None, None, str(exc)
    if parts is not None and parts.scheme not in SCHEDULER_SCHEMES:
        why = f"unknown scheme {parts.scheme!r} (one of {', '.join(SCHEDULER_SCHEMES)})"
    elif parts is not None and not parts.hostname:
        why = "no host"
    elif parts is not None and port is None and not why:
        why = "no port"
    elif parts is not None and (parts.path not in ("", "/") or parts.query or parts.fragment):
        why = "a path or query after the port"
    if why or port is None or not 0 < port < 65536:
        raise InputError(f"--cluster must be a Dask scheduler address like tcp://host:8786; got {address!r}"
                         f" ({why or 'port out of range'})")
    return full


def resolve(target: str) -> Callable[[Any], dict[str, Any]]:
    """The function named ``"module:function"``."""
    mod, _, fn = target.partition(":")
    return getattr(importlib.import_module(mod), fn)  # type: ignore[no-any-return]


def _worker_main(conn: Any, target: str) -> None:
    """A worker: import once, then run tasks from the pipe until told to stop (``None``)."""
    fn = resolve(target)
    conn.send(("ready", None, None))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        idx, task = msg
        try:
            conn.send(("done", idx, fn(task)))
        except Exception as exc:  # reported as the task's outcome; the worker lives on
            conn.send(("error", idx, f"{type(exc).__name__}: {exc}"))


def run_batch(target: str, tasks: list[Any]) -> list[dict[str, Any]]:
    """Run ``target`` on each of ``tasks`` in turn (one Dask task per problem and seed)."""
    fn = resolve(target)
    return [fn(t) for t in tasks]


class _Queue:
    """Pending tasks, grouped by (problem, seed): a worker keeps to one group, so each problem is built once.

    A worker takes the next task of its group, else the next whole group, else the last task of the
    largest group another worker holds (so no worker idles while tasks remain).
    """

    def __init__(self, tasks: list[Any]) -> None:
        self.groups: deque[deque[int]] = deque()
        last: Any = object()
        for i, t in enumerate(tasks):
            key = (getattr(t.spec, "path", None), getattr(t, "seed", None))
            if key != last:
                self.groups.append(deque())
                last = key
            self.groups[-1].append(i)
        self.held: dict[int, deque[int]] = {}

    def __bool__(self) -> bool:
        return bool(self.groups) or any(self.held.values())

    def take(self, worker: Any) -> int:
        mine = self.held.get(id(worker))
        if mine:
            return mine.popleft()
        if self.groups:
            self.held[id(worker)] = g = self.groups.popleft()
            return g.popleft()
        donor = max((g for g in self.held.values() if g), key=len)
        return donor.pop()

    def release(self, worker: Any) -> None:
        """A replaced worker's unstarted tasks go back to the front."""
        g = self.held.pop(id(worker), None)
        if g:
            self.groups.appendleft(g)

    def clear(self) -> None:
        self.groups.clear()
        self.held.clear()


#: the thread-pool variables the ``qpcontrol`` command gives its workers where its environment has none (module docstring)
WORKER_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


class _Worker:
    def __init__(self, ctx: Any, target: str) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_main, args=(child, target), daemon=True)
        self.proc.start()
        child.close()
        self.ready = False
        self.started = time.monotonic()
        self.index: int | None = None
        self.deadline = 0.0

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        self.conn.close()


class LocalExecutor:
    """A pool of worker processes with a time limit per task (module docstring).

    Parameters
    ----------
    jobs : int
        Number of worker processes (at least 1).
    """

    def __init__(self, jobs: int = 1) -> None:
        self.jobs = max(1, int(jobs))
        self.restarts = 0

    def map(self, tasks: list[Any], *, target: str, failure: Failure,
            progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
        """Run ``target`` (``"module:function"``) on each task; return the records in task order.

        ``failure(task, status, message)`` makes the record of a task that timed out (``timeout``)
        or whose worker died or raised (``solver_error``).
        """
        failure_record = failure
        if not tasks:
            return []
        ctx = mp.get_context("spawn")
        pending = _Queue(tasks)
        results: list[dict[str, Any] | None] = [None] * len(tasks)
        workers = [_Worker(ctx, target) for _ in range(min(self.jobs, len(tasks)))]
        start_failures, why = 0, "no worker process could be started"

        def finish(i: int, rec: dict[str, Any]) -> None:
            results[i] = rec
            if progress is not None:
                progress(rec)

        def replace(w: _Worker) -> None:
            w.kill()
            pending.release(w)
            workers.remove(w)
            self.restarts += 1
            if pending:
                workers.append(_Worker(ctx, target))

        try:
            while pending or any(w.index is not None for w in workers):
                if not workers:  # every worker failed to start
                    break
                for w in workers:
                    if w.ready and w.index is None and pending:
                        i = pending.take(w)
                        w.index, w.deadline = i, time.monotonic() + tasks[i].timeout
                        w.conn.send((i, tasks[i]))
                now = time.monotonic()
                limits = [w.deadline if w.ready else w.started + START_TIMEOUT for w in workers
                          if w.index is not None or not w.ready]
                ready = wait([w.conn for w in workers], timeout=max(0.0, min(limits) - now) if limits else None)
                for w in list(workers):
                    if w.conn in ready:
                        try:
                            kind, i, rec = w.conn.recv()
                        except (EOFError, OSError):
                            w.proc.join(1)
                            code = w.proc.exitcode
                            if w.index is not None:
                                finish(w.index, failure_record(tasks[w.index], "solver_error",
                                                               f"the worker process died (exit code {code})"))
                            elif not w.ready:
                                start_failures += 1
                                if start_failures > 2 * self.jobs:
                                    pending.clear()  # the interpreter cannot even start: give up below
                                    why = f"worker processes fail to start (exit code {code})"
                            replace(w)
                            continue
                        if kind == "ready":
                            w.ready = True
                        elif kind == "error":
                            w.index = None
                            finish(i, failure_record(tasks[i], "solver_error", rec))
                        else:
                            w.index = None
                            finish(i, rec)
                now = time.monotonic()
                for w in list(workers):
                    if w.index is not None and now > w.deadline:
                        finish(w.index, failure_record(tasks[w.index], "timeout",
                                                       f"stopped after {tasks[w.index].timeout:g} s"))
                        w.index = None
                        replace(w)
                    elif not w.ready and now > w.started + START_TIMEOUT:
                        replace(w)
            for i, rec in enumerate(results):
                if rec is None:
                    finish(i, failure_record(tasks[i], "solver_error", why))
        finally:
            for w in workers:
                try:
                    w.conn.send(None)
                except (OSError, ValueError):
                    pass
            for w in workers:
                w.proc.join(2)
                w.kill()
        return [r for r in results if r is not None]

    def close(self) -> None:
        """Nothing to release: the workers of a run end with it."""


class DaskExecutor:
    """Submit the tasks to a Dask distributed scheduler (module docstring).

    Parameters
    ----------
    address : str
        The scheduler, ``tcp://host:8786``.

    Raises
    ------
    MissingDependency
        If ``distributed`` is not installed.
    QPControlError
        If the scheduler cannot be reached.
    """

    def __init__(self, address: str, *, connect_timeout: float = 20.0) -> None:
        address = scheduler_address(address)
        try:
            from distributed import Client
        except ImportError:
            raise MissingDependency("--cluster needs dask distributed: pip install 'qpcontrol[distributed]'") from None
        try:
            self.client = Client(address, timeout=f"{connect_timeout}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise QPControlError(f"cannot reach the Dask scheduler at {address}: {exc}") from None

    def map(self, tasks: list[Any], *, target: str, failure: Failure,
            progress: Callable[[dict[str, Any]], None] | None = None) -> list[dict[str, Any]]:
        """Run ``target`` (``"module:function"``, which must bound its own time) on each task, on the cluster.

        ``failure`` as in :meth:`LocalExecutor.map`.
        """
        from distributed import as_completed

        # one Dask task per (problem, seed): its solvers run in a row on one worker, which builds the
        # problem once; per-task scheduling costs about 15 ms here, 19 times more than the solves of a small QP
        keys: list[tuple[Any, Any]] = []
        batches: list[list[int]] = []
        for i, t in enumerate(tasks):
            key = (getattr(t.spec, "path", None), getattr(t, "seed", None))
            if keys and key == keys[-1]:
                batches[-1].append(i)
            else:
                keys.append(key)
                batches.append([i])
        futures = [self.client.submit(run_batch, target, [tasks[i] for i in idx], pure=False) for idx in batches]
        where = {f.key: idx for f, idx in zip(futures, batches)}
        results: list[dict[str, Any] | None] = [None] * len(tasks)
        for fut in as_completed(futures, loop=self.client.loop):
            idx = where[fut.key]
            try:
                recs = fut.result()
            except Exception as exc:  # KilledWorker (a crashing solver), or a failure of the cluster
                recs = [failure(tasks[i], "solver_error", f"{type(exc).__name__}: {exc}") for i in idx]
            for i, rec in zip(idx, recs):
                results[i] = rec
                if progress is not None:
                    progress(rec)
            fut.release()
        return [r for r in results if r is not None]

    def close(self) -> None:
        """Disconnect from the scheduler (the cluster keeps running)."""
        self.client.close()

"""Task targets that misbehave on purpose, run inside the executors' worker processes by tests/test_check.py."""

from __future__ import annotations

import os
import signal
import time

from qpcontrol.check import execute


def hang_or_crash(task):
    """``osqp`` hangs, ``clarabel`` kills its process (as a segfaulting solver would); the rest run normally."""
    if task.solver == "osqp":
        time.sleep(600)
    if task.solver == "clarabel":
        os.kill(os.getpid(), signal.SIGKILL)
    return execute(task)


def pid_of_worker(task):
    """The worker's process id, to show the pool is reused across tasks."""
    rec = execute(task)
    rec["message"] = str(os.getpid())
    return rec


def threads_of_worker(task):
    """The worker's BLAS/OpenMP thread variables, to show what a worker starts with."""
    rec = execute(task)
    rec["message"] = ",".join(f"{k}={os.environ.get(k)}" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"))
    return rec

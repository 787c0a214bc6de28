#!/usr/bin/env python3
r"""The control-QP test set of qpcontrol in qpbenchmark's format: run it with qpbenchmark itself, unchanged.

    qpbenchmark benchmarks/control_qpbenchmark.py --results-path results/control_qpbenchmark.csv \\
        run --solver osqp --settings high_accuracy --author qpcontrol
    qpbenchmark benchmarks/control_qpbenchmark.py --results-path results/control_qpbenchmark.csv \\
        report --author qpcontrol
    python benchmarks/control_qpbenchmark.py run        # the same, results beside this file

qpbenchmark loads this file, finds the class ``ControlQpbenchmark`` (its name from the file name)
and runs every problem with its four presets (``default``, ``low_accuracy``, ``mid_accuracy``,
``high_accuracy``), its 10 s time limit and its shifted geometric means (shift 10).  The problems
are the members of :func:`qpcontrol.benchmark.testset.build` (``QPCONTROL_TESTSET=ci`` for the
small slice), converted to qpsolvers' form ``min 1/2 x'Px + q'x  s.t. Gx <= h, Ax = b,
lb <= x <= ub``; the references (x*, f*) are not qpbenchmark's business: ``qpcontrol bench``
reports the errors against them.  qpcontrol must be importable (``pip install -e '.[bench]'``).

Building the set takes 15-60 s (a certified solve per member); to build it once, export
it to a Parquet file in qpbenchmark's own problem-list format and point ``QPCONTROL_TESTSET_FILE``
at it (every later ``qpbenchmark`` call then reads the file)::

    python benchmarks/control_qpbenchmark.py export results/control_testset.parquet
    export QPCONTROL_TESTSET_FILE=results/control_testset.parquet
"""

from __future__ import annotations

import os
from typing import Iterator

from qpbenchmark import Problem, TestSet


def to_problem(member) -> Problem:  # noqa: ANN001 - a qpcontrol.benchmark.members.Member
    """The qpbenchmark problem of a member: qpsolvers' matrices of its program, named by the member."""
    from qpcontrol.solvers.qpsolvers_ import qpsolvers_form

    form = qpsolvers_form(member.program)
    return Problem(form["P"], form["q"], form.get("G"), form.get("h"), form.get("A"), form.get("b"),
                   form.get("lb"), form.get("ub"), name=member.name.replace("/", "__"))


class ControlQpbenchmark(TestSet):
    """qpcontrol's control-QP test set (LQ, constrained LQ and MPC, IK, OSC) with closed-form references."""

    @property
    def description(self) -> str:
        """What the set holds, for qpbenchmark's report."""
        return ("QPs of the classical optimal-control laws of qpcontrol (finite-horizon LQ, constrained LQ and MPC "
                "windows, inverse kinematics with and without joint limits, strict-priority levels, operational "
                "space control, the eps-sweep, infeasible and unbounded members), each with a closed-form or "
                "certified active-set reference kept by qpcontrol.")

    @property
    def title(self) -> str:
        """The report's title."""
        return "Control QP test set (qpcontrol)"

    @property
    def sparse_only(self) -> bool:
        """Dense and sparse solvers alike (the members are small)."""
        return False

    def __init__(self) -> None:
        super().__init__()
        cached = os.environ.get("QPCONTROL_TESTSET_FILE")
        if cached and os.path.exists(cached):
            from qpbenchmark import ParquetTestSet

            self._problems = list(ParquetTestSet.__iter__(_Rows(cached)))
            return
        from qpcontrol.benchmark.testset import build

        self._problems = [to_problem(m) for m in build(os.environ.get("QPCONTROL_TESTSET", "full"))]

    def __iter__(self) -> Iterator[Problem]:
        yield from self._problems


class _Rows:
    """Just the data frame :meth:`qpbenchmark.ParquetTestSet.__iter__` reads (its own reader, no second one here)."""

    def __init__(self, path: str) -> None:
        import pandas

        self._ParquetTestSet__df = pandas.read_parquet(path, engine="pyarrow")


def export(path: str) -> None:
    """Write the test set to ``path`` in qpbenchmark's ``ProblemList`` Parquet format."""
    from qpbenchmark import ProblemList

    from qpcontrol.benchmark.testset import build

    plist = ProblemList()
    plist.extend([to_problem(m).to_dense() for m in build(os.environ.get("QPCONTROL_TESTSET", "full"))])
    plist.to_parquet(path)


if __name__ == "__main__":
    import sys

    if sys.argv[1:2] == ["export"] and len(sys.argv) == 3:
        export(sys.argv[2])
        sys.exit(0)
    from qpbenchmark.benchmark import main

    main(test_set_path=os.path.abspath(__file__),
         results_path=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results", "control_qpbenchmark.csv"))

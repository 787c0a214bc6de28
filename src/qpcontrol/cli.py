"""The ``qpcontrol`` command: argument parsing only (the work is in :mod:`qpcontrol.check` and :mod:`qpcontrol.report`).

Commands: ``check PATH...``, ``solve FILE``, ``solvers``, ``plot FILE -o out.png``, ``new KIND``.
Exit codes: 0 everything agrees, 1 a disagreement or an unexpected failure, 2 bad input (an
unreadable or invalid problem file, an unknown solver, a missing optional dependency).  Errors are
one line on stderr, with the traceback only under ``--debug``.  Heavy modules (numpy, the
solvers) are imported inside the commands, so ``qpcontrol --help`` starts fast.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import click

from . import __version__

__all__ = ["main", "cli"]

#: the solver ``solve`` and ``plot`` use when none is named, in order of preference.
PREFERRED = ("clarabel", "piqp", "proxqp", "osqp", "casadi:qpoases", "casadi:ipopt")

_debug = click.option("--debug", is_flag=True, help="Show the traceback of an error.")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(version=__version__, prog_name="qpcontrol", message="%(prog)s %(version)s")
@_debug
def cli(debug: bool) -> None:
    """Solve declarative control problems on every QP solver and check them against closed forms."""


def _specs(paths: Sequence[str]) -> tuple[list[Any], list[dict[str, Any]]]:
    """The valid problems, and a record for each file that is skipped (kind not available here) or does not load.

    A file named on the command line that does not load is an error (one line, exit 2, nothing run);
    a file found in a folder that does not load is an ``invalid`` record (the table names it and why;
    exit 2) and the folder's other files are still checked.
    """
    from .check import invalid_file_record, unavailable_record
    from .exceptions import ProblemFileError
    from .problem_files import expand_paths, load_problem
    from .problem_files.kinds import KindUnavailable

    specs, skipped = [], []
    for given in paths:
        in_folder = Path(given).is_dir()
        for p in expand_paths([given]):
            try:
                specs.append(load_problem(p))
            except KindUnavailable as exc:
                skipped.append(unavailable_record(str(p), str(exc)))
            except ProblemFileError as exc:
                if not in_folder:
                    raise
                skipped.append(invalid_file_record(str(p), str(exc)))
    return specs, skipped


def _check_solvers(names: Sequence[str]) -> None:
    from .solvers import get_solver

    for n in names:
        get_solver(n)


#: problem_files.schema.MAX_TIMEOUT (one day), not imported: `qpcontrol --help` imports no numpy
_MAX_TIMEOUT = 86400.0


def _not_nan(param: click.Parameter, value: float) -> float:
    """A FloatRange lets NaN through (every comparison with it is false)."""
    if value != value:
        raise click.BadParameter("expected a number of seconds; got nan", param=param)
    return value


@cli.command()
@click.argument("paths", nargs=-1, required=True, metavar="PATH...")
@click.option("--solver", "solvers", multiple=True, metavar="S", help="Only this solver (repeatable).")
@click.option("--json", "json_out", metavar="FILE|-", help="Also write the records as JSON lines ('-': stdout).")
@click.option("--records", "show_records", is_flag=True,
              help="Print the per-solver record table (and every known issue's reason) instead of the matrix.")
@click.option("--report", "report_dir", metavar="DIR", help="Also write the benchmark report (Markdown, figures, "
              "records) of this run into DIR.")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Local worker processes.")
@click.option("--seeds", type=click.IntRange(min=1), default=1, show_default=True,
              help="Re-generate `data.random` problems from N consecutive seeds.")
@click.option("--cluster", metavar="ADDR", help="Run on a Dask distributed scheduler, e.g. tcp://host:8786.")
@click.option("--timeout", type=click.FloatRange(min=0, min_open=True, max=_MAX_TIMEOUT), default=60.0,
              show_default=True, callback=lambda ctx, param, v: _not_nan(param, v),
              help="Seconds one solve may take (a file's `timeout` takes precedence).")
@_debug
def check(paths: tuple[str, ...], solvers: tuple[str, ...], json_out: str | None, show_records: bool,
          report_dir: str | None, jobs: int, seeds: int, cluster: str | None, timeout: float, debug: bool) -> int:
    """Solve every problem file (folders expanded) on every capable solver and in closed form.

    Prints one line per file with one glyph per solver (+ agrees, k known issue, . skipped,
    X disagrees, ! failed), the totals and every failure; `--records` prints one row per record.
    Exit 0 only if every solver agrees with the closed form within its tolerance tier, or fails
    where the file says it should; 2 if a file's data are refused when its problem is built (for a
    file named here, no --json or --report output is written, as for a file the loader refuses).
    """
    from . import check as engine
    from .report import render_matrix, render_summary, render_table, write_json

    if cluster is not None:  # before any file is read or connection tried
        from .executors import scheduler_address

        cluster = scheduler_address(cluster)
    specs, skipped = _specs(paths)
    _check_solvers(solvers)
    if json_out and json_out != "-":
        _check_writable(json_out)
    t0 = time.perf_counter()
    bar, progress = None, None
    if sys.stderr.isatty():
        total = len(engine.plan(specs, solvers=list(solvers) or None, seeds=seeds))
        bar = click.progressbar(length=total, label="solving", file=sys.stderr)
        bar.__enter__()

        def progress(rec: dict[str, Any]) -> None:
            bar.update(1)

    try:
        records = engine.run(specs, solvers=list(solvers) or None, seeds=seeds, jobs=jobs, cluster=cluster,
                             timeout=timeout, progress=progress)
    finally:
        if bar is not None:
            bar.__exit__(None, None, None)
    records += skipped
    wall = time.perf_counter() - t0
    human = sys.stderr if json_out == "-" else sys.stdout
    if show_records:
        click.echo(render_table(records), file=human)
        click.echo(render_summary(records, wall), file=human)
    else:
        click.echo(render_matrix(records, wall), file=human)
    invalid = [r for r in records if r.get("status") == "invalid"]
    reasons = list(dict.fromkeys(r.get("message", "") for r in invalid))  # a file's records share its reason
    more = f" and {len(reasons) - 1} more (see the table)" if len(reasons) > 1 else ""
    named = {str(Path(p)) for p in paths if not Path(p).is_dir()}
    if any(r.get("problem") in named for r in invalid):  # bad input named on the command line, as a loader error
        unwritten = [out for out in (report_dir, json_out) if out and out != "-"]
        said = f"; nothing written to {', '.join(unwritten)}" if unwritten else ""
        click.echo(f"qpcontrol: error: {reasons[0]}{more}{said}", err=True)
        raise click.exceptions.Exit(engine.exit_code(records))
    if report_dir:
        from .benchmark.from_check import write_check_report

        write_check_report(report_dir, records, "qpcontrol check " + " ".join(sys.argv[2:]), wall)
        click.echo(f"wrote the report into {report_dir}", file=human)
    if json_out == "-":
        write_json(records, sys.stdout)
    elif json_out:
        try:
            with open(json_out, "w", encoding="utf-8") as fh:
                write_json(records, fh)
        except OSError as exc:
            raise click.FileError(json_out, hint=exc.strerror or str(exc)) from None
    if invalid:  # a file found in a folder: the others were checked; an error exit says so on stderr too
        click.echo(f"qpcontrol: error: {reasons[0]}{more}", err=True)
    raise click.exceptions.Exit(engine.exit_code(records))


@cli.command()
@click.argument("outdir")
@click.option("--solver", "solvers", multiple=True, metavar="S", help="Only this solver (repeatable; default: all).")
@click.option("--preset", "presets", multiple=True, metavar="P",
              type=click.Choice(["default", "low_accuracy", "mid_accuracy", "high_accuracy"]),
              help="Only this qpbenchmark preset (repeatable; default: all four).")
@click.option("--size", type=click.Choice(["full", "ci"]), default="full", show_default=True,
              help="The whole test set or its CI slice.")
@click.option("--steps", type=click.IntRange(min=0), default=1000, show_default=True,
              help="Length of each warm-start sequence (0: none).")
@click.option("--jobs", type=click.IntRange(min=1), default=1, show_default=True, help="Local worker processes.")
@click.option("--cluster", metavar="ADDR", help="Run on a Dask distributed scheduler, e.g. tcp://host:8786.")
@_debug
def bench(outdir: str, solvers: tuple[str, ...], presets: tuple[str, ...], size: str, steps: int, jobs: int,
          cluster: str | None, debug: bool) -> int:
    """Benchmark every solver on the control-QP test set under qpbenchmark's presets; write a report to OUTDIR.

    The report (README.md, performance profiles, raw records) has qpbenchmark's metrics and the
    errors against each member's closed-form reference, and warm-start sequences of STEPS QPs.
    """
    from .benchmark.cli_run import run_bench

    _check_solvers(solvers)
    parent = os.path.dirname(os.path.abspath(outdir))
    if not os.path.isdir(parent):
        raise click.FileError(outdir, hint=f"the folder {parent} does not exist")
    command = "qpcontrol bench " + " ".join(sys.argv[2:])
    lines = run_bench(outdir, solvers=list(solvers) or None, presets=tuple(presets) or None, size=size, steps=steps,
                      jobs=jobs, cluster=cluster, command=command,
                      echo=lambda msg: click.echo(msg, file=sys.stderr))
    click.echo("\n".join(lines))
    return 0


def _check_writable(path: str) -> None:
    """Refuse an output file in a folder that does not exist (or is not writable) before any work is done."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise click.FileError(path, hint=f"the folder {folder} does not exist")
    if os.path.isdir(path) or not os.access(folder, os.W_OK):
        raise click.FileError(path, hint="it is a folder" if os.path.isdir(path) else f"cannot write in {folder}")


def _default_solver(spec: Any, case: Any, name: str | None) -> str:
    from .solvers import available_solvers, get_solver

    if name is not None:
        return get_solver(name).name
    needs = case.extras["needs"]
    names = [s.name for s in available_solvers() if needs <= set(s.capabilities) and s.name not in spec.known_issues]
    allowed = spec.solvers or names
    for s in (*PREFERRED, *names):
        if s in names and s in allowed:
            return s
    raise click.UsageError(f"no installed solver can take {spec.path}; name one with --solver")


def _solve_one(file: str, solver: str | None) -> tuple[Any, Any, dict[str, Any], dict[str, Any] | None]:
    """Load, build and solve one file: ``(spec, case, record, values of the variables or None)``."""
    from . import check as engine
    from .problem_files import build_case, load_problem
    from .solvers import get_solver

    if solver is not None:
        get_solver(solver)
    spec = load_problem(file)
    case = build_case(spec, spec.seed)
    case.extras.setdefault("needs", engine.needs(case.program))
    name = _default_solver(spec, case, solver)
    rec = engine.execute(engine.Task(spec, spec.seed, name, spec.timeout or 60.0))
    values, _ = engine.solve_case(case, name, {})
    return spec, case, rec, values


@cli.command()
@click.argument("file")
@click.option("--solver", metavar="S", help="The solver (default: the first capable of clarabel, piqp, ...).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of text.")
@_debug
def solve(file: str, solver: str | None, as_json: bool, debug: bool) -> int:
    """Solve one problem file and print the solution and its diagnostics."""
    import json

    from .check import RECORD_KEYS, clean
    from .report import render_solution

    spec, case, rec, values = _solve_one(file, solver)
    if as_json:
        out = {k: clean(rec.get(k)) for k in RECORD_KEYS}
        if values is not None:
            out["solution"] = {n: v.tolist() for n, v in values.items()}
        click.echo(json.dumps(out))
    else:
        click.echo(render_solution(spec, case, rec, values))
    raise click.exceptions.Exit(0 if rec["verdict"] not in ("disagree", "failed") else 1)


def _version(module: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(module)
    except PackageNotFoundError:
        return "?"


@cli.command()
@click.option("--json", "as_json", is_flag=True, help="Print JSON lines instead of a table.")
@_debug
def solvers(as_json: bool, debug: bool) -> int:
    """List the installed solvers: family, version, tolerance tier, capabilities."""
    import json

    from .report import render_solvers
    from .solvers import available_solvers

    rows = [{"name": s.name, "family": s.family, "version": _version(s.module), "tier": s.tolerance.name,
             "capabilities": sorted(s.capabilities)} for s in available_solvers()]
    click.echo("\n".join(json.dumps(r) for r in rows) if as_json else render_solvers(rows))
    return 0


@cli.command()
@click.argument("file")
@click.option("-o", "--output", required=True, metavar="OUT.png", help="Where to write the picture.")
@click.option("--solver", metavar="S", help="The solver whose solution is drawn beside the closed form.")
@_debug
def plot(file: str, output: str, solver: str | None, debug: bool) -> int:
    """Draw a problem: trajectories against the closed form, the arm and its targets, the eps curve."""
    from .executors import MissingDependency
    from .problem_files import get_kind

    _check_writable(output)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise MissingDependency("plot needs matplotlib: pip install 'qpcontrol[plot]'") from None
    spec, case, rec, values = _solve_one(file, solver)
    kind = get_kind(spec.kind, spec.path)
    if kind.plot is None:
        raise click.UsageError(f"there is no picture for kind {spec.kind!r}")
    fig = plt.figure(figsize=(10, 5))
    kind.plot(case, values, fig)
    fig.suptitle(f"{spec.path} ({spec.kind}, {rec['solver']}: {rec['status']})", fontsize="medium")
    fig.tight_layout()
    try:
        fig.savefig(output, dpi=110)
    except OSError as exc:
        raise click.FileError(output, hint=exc.strerror or str(exc)) from None
    finally:
        plt.close(fig)
    click.echo(f"wrote {output}")
    return 0


@cli.command()
@click.argument("kind")
@_debug
def new(kind: str, debug: bool) -> int:
    """Print a commented template problem file for KIND."""
    from .problem_files.docgen import template

    click.echo(template(kind), nl=False)
    return 0


def worker_thread_defaults(environ: Any) -> None:
    """Set :data:`~qpcontrol.executors.WORKER_THREADS` in ``environ`` where it has none of them.

    The command's worker processes inherit its environment: one BLAS/OpenMP thread each, since ``--jobs``
    processes with a BLAS pool each oversubscribe the cores (:mod:`qpcontrol.executors`).  A variable the
    user set is kept.
    """
    from .executors import WORKER_THREADS

    for key, value in WORKER_THREADS.items():
        environ.setdefault(key, value)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command with ``argv`` (default ``sys.argv[1:]``) and return its exit code.

    The command is a program of its own: it sets one BLAS thread per worker in its environment
    (:func:`worker_thread_defaults`) before any worker starts.
    """
    from .exceptions import InputError, ProblemFileError, QPControlError, SolverNotAvailable

    worker_thread_defaults(os.environ)
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    try:
        rv = cli.main(args=args, prog_name="qpcontrol", standalone_mode=False)
    except click.exceptions.Exit as exc:
        return int(exc.exit_code)
    except click.ClickException as exc:  # usage errors: one line on stderr, pointing to the command's help
        ctx = getattr(exc, "ctx", None)
        hint = f" (see '{ctx.command_path} --help')" if isinstance(exc, click.UsageError) and ctx is not None else ""
        click.echo(f"qpcontrol: error: {exc.format_message()}{hint}", err=True)
        return 2
    except click.exceptions.Abort:
        click.echo("qpcontrol: aborted", err=True)
        return 1
    except (ProblemFileError, SolverNotAvailable, InputError, QPControlError) as exc:
        if debug:
            raise
        click.echo(f"qpcontrol: error: {exc}", err=True)
        return 2
    except KeyboardInterrupt:
        click.echo("qpcontrol: interrupted", err=True)
        return 130
    except Exception as exc:
        if debug:
            raise
        click.echo(f"qpcontrol: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
                   err=True)
        return 1
    return int(rv or 0)

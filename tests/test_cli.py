"""The `qpcontrol` command as a user calls it: main([...]) in-process, click's CliRunner, and one real subprocess.

The whole problems/ folder runs once here, through `qpcontrol check problems --jobs 2` (the CI's command)."""

from __future__ import annotations

import re
import time

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from qpcontrol.check import RECORD_KEYS
from qpcontrol.cli import cli, main

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"


@pytest.fixture(scope="module")
def whole_folder(tmp_path_factory):
    """`qpcontrol check problems --jobs 2 --json out.jsonl`, run once for the module."""
    out = tmp_path_factory.mktemp("check") / "records.jsonl"
    cap = subprocess.run([sys.executable, "-m", "qpcontrol", "check", str(PROBLEMS), "--jobs", "2", "--json", str(out)],
                         capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT / "src")},
                         timeout=600)
    return cap, [json.loads(line) for line in out.read_text().splitlines()]


def test_whole_problems_folder_agrees(whole_folder):
    cap, records = whole_folder
    assert cap.returncode == 0, cap.stdout[-3000:] + cap.stderr[-3000:]
    files = sorted(str(p) for p in PROBLEMS.rglob("*.toml"))
    assert sorted({r["problem"] for r in records}) == files
    for f in files:  # every file: its closed form and at least three solvers that agree with it
        mine = [r for r in records if r["problem"] == f]
        assert mine[0]["solver"] == "closed-form"
        assert sum(r["verdict"] == "agree" for r in mine[1:]) >= 3, f
    assert {r["verdict"] for r in records} <= {"agree", "reference", "skipped", "known issue"}
    assert all(set(r) == set(RECORD_KEYS) for r in records)


def test_matrix_is_printed_without_progress_bar_when_piped(whole_folder):
    """By default one line per file (one glyph per solver), a legend, the totals: about 60 lines at most."""
    cap, records = whole_folder
    lines = cap.stdout.splitlines()
    files = sorted({r["problem"] for r in records})
    assert len(lines) <= 60, len(lines)
    assert lines[0].split()[:3] == ["problem", "closed", "form"]
    solvers = list(dict.fromkeys(r["solver"] for r in records if r["solver"] != "closed-form"))
    letters = "abcdefghijklmnopqrstuvwxyz"[:len(solvers)]
    assert lines[0].split()[3] == letters
    start = lines[0].index(letters)
    for f in files:  # each file's row: its glyphs are the verdicts of its records, column by column
        row = next(line for line in lines if line.startswith(os.path.relpath(f, PROBLEMS) + " "))
        mine = {r["solver"]: r["verdict"] for r in records if r["problem"] == f and r["solver"] != "closed-form"}
        want = "".join({"agree": "+", "known issue": "k", "skipped": "."}.get(mine.get(s, ""), " ") for s in solvers)
        assert row[start:start + len(solvers)] == want, (f, row, want)
    assert any(line.startswith("legend: + agrees") for line in lines)
    assert "problem(s)" in cap.stdout and "solving" not in cap.stderr  # no progress bar on a pipe
    assert "max dev" not in cap.stdout  # the record table only behind --records


def test_records_flag_prints_the_record_table(capsys):
    assert main(["check", str(PROBLEMS / "qp" / "hs21.toml"), "--solver", "daqp", "--solver", "osqp",
                 "--records"]) == 0
    lines = capsys.readouterr().out.splitlines()
    for col in ("problem", "solver", "status", "objective", "max dev", "primal", "dual", "time", "verdict"):
        assert col in lines[0]
    assert [line.split()[1] for line in lines[2:5]] == ["closed-form", "osqp", "daqp"]
    assert lines[5].startswith("1 problem(s), 3 record(s): 2 agree, 1 reference")


def test_help_as_a_subprocess():
    cap = subprocess.run([sys.executable, "-m", "qpcontrol", "--help"], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")}, timeout=60)
    assert cap.returncode == 0 and "check" in cap.stdout and "solvers" in cap.stdout
    # --help loads no numerical library (lazy imports keep the start-up short)
    probe = ("import sys, runpy; sys.argv = ['qpcontrol', '--help']\n"
             "try:\n    runpy.run_module('qpcontrol', run_name='__main__')\nexcept SystemExit:\n    pass\n"
             "print(sorted(m for m in ('numpy', 'scipy', 'casadi') if m in sys.modules), file=sys.stderr)")
    cap = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")}, timeout=60)
    assert cap.stderr.strip().endswith("[]"), cap.stderr


LQG = (PROBLEMS / "lqg" / "double_integrator.toml").read_text()

BAD = [
    ("missing key", LQG.replace("H = 0.01\n", ""), r"data\.H: missing required key"),
    ("unknown key", LQG.replace("H = 0.01", "HH = 0.01"), r"data\.HH: unknown key \(did you mean 'H'\?\)"),
    ("wrong shape", LQG.replace("B = [[0.005], [0.1]]", "B = [[0.005, 0.1]]"), r"data\.B: must have shape \(2, m\)"),
    ("non-SPD weight", LQG.replace("H = 0.01", "H = -0.01"), r"data\.H: must be a symmetric positive definite"),
    ("malformed TOML", LQG.replace("T = 25", "T = [25"), r"bad\.toml:\d+:\d+: "),
    ("unknown kind", LQG.replace('kind = "lqg"', 'kind = "lqgg"'), r"kind: unknown kind 'lqgg' \(did you mean"),
    ("unknown solver in file", 'solvers = ["clarabell"]\n' + LQG, r"solvers\[0\]: unknown solver"),
]


@pytest.mark.parametrize("text,pattern", [pytest.param(t, p, id=n) for n, t, p in BAD])
def test_bad_file_is_one_line_and_exit_2(tmp_path, capsys, text, pattern):
    import re

    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "out.jsonl"
    assert main(["check", str(f), "--json", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("qpcontrol: error: ") and "Traceback" not in err, err
    assert re.search(pattern, err), err
    assert not out.exists()  # nothing written on bad input


def test_a_folder_with_a_broken_file_checks_the_others_and_exits_2(tmp_path, capsys):
    """A file found in a folder that does not load is an `invalid` row naming it and why; the rest still run."""
    (tmp_path / "a_broken.toml").write_text(LQG.replace("T = 25", "T = [25"))
    (tmp_path / "b_good.toml").write_text((PROBLEMS / "qp" / "hs21.toml").read_text())
    assert main(["check", str(tmp_path), "--solver", "daqp"]) == 2
    out = capsys.readouterr().out
    assert "a_broken.toml" in out and "invalid" in out and "Unclosed array" in out
    assert "b_good.toml" in out and "agree" in out


def test_debug_shows_the_traceback(tmp_path):
    from qpcontrol import ProblemFileError

    f = tmp_path / "bad.toml"
    f.write_text(LQG.replace("H = 0.01\n", ""))
    with pytest.raises(ProblemFileError, match=r"data\.H"):
        main(["check", str(f), "--debug"])


def test_unknown_solver_option(capsys):
    assert main(["check", str(PROBLEMS / "qp" / "hs21.toml"), "--solver", "cplex"]) == 2
    err = capsys.readouterr().err
    assert "solver 'cplex' is unknown; installed solvers: [" in err and err.count("\n") == 1


def test_disagreement_exits_1_and_json_to_stdout(tmp_path, capsys):
    f = tmp_path / "wrong.toml"
    f.write_text((PROBLEMS / "qp" / "hs21.toml").read_text().replace("objective = -99.96", "objective = -99.0"))
    assert main(["check", str(f), "--solver", "clarabel", "--solver", "daqp", "--json", "-"]) == 1
    cap = capsys.readouterr()
    recs = [json.loads(line) for line in cap.out.splitlines()]  # stdout holds only the JSON lines
    assert [r["verdict"] for r in recs] == ["reference", "disagree", "disagree"]
    assert "DISAGREE" in cap.err and "problem" in cap.err  # the table went to stderr


def test_solve_prints_the_solution(capsys):
    assert main(["solve", str(PROBLEMS / "qp" / "hs35.toml")]) == 0
    out = capsys.readouterr().out
    assert "status     optimal" in out and "clarabel" in out and "0.111111111" in out
    assert main(["solve", str(PROBLEMS / "qp" / "hs35.toml"), "--solver", "osqp", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["solver"] == "osqp" and rec["verdict"] == "agree"
    assert rec["solution"]["x"] == pytest.approx([4 / 3, 7 / 9, 4 / 9], abs=1e-6)


def test_solve_of_an_infeasible_problem_prints_no_residuals_as_if_of_an_answer(capsys):
    """OSQP's last iterate on an infeasible QP printed 'residuals primal 2.14e+09 dual 6.43e+09 gap 9.19e+18'."""
    assert main(["solve", str(PROBLEMS / "qp" / "infeasible.toml"), "--solver", "osqp"]) == 0  # as the file expects
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("residuals"))
    assert "status     infeasible" in out and "e+0" not in line and "no answer: the problem is infeasible" in line
    assert main(["solve", str(PROBLEMS / "qp" / "hs35.toml"), "--solver", "osqp"]) == 0  # an answer keeps them
    assert re.search(r"residuals  primal \d\.\d\de[-+]\d\d  dual", capsys.readouterr().out)


def test_solvers_lists_versions_and_capabilities(capsys):
    from importlib.metadata import version

    from qpcontrol import available_solvers

    assert main(["solvers"]) == 0
    out = capsys.readouterr().out
    for s in available_solvers():
        assert s.name in out
    assert version("osqp") in out
    assert main(["solvers", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert {r["name"] for r in rows} == {s.name for s in available_solvers()}


def test_new_prints_a_template_that_checks(tmp_path, capsys):
    assert main(["new", "kinematic_process"]) == 0
    f = tmp_path / "new.toml"
    f.write_text(capsys.readouterr().out)
    assert main(["check", str(f), "--solver", "clarabel", "--solver", "kkt"]) == 0
    assert main(["new", "lqr"]) == 2
    assert "unknown kind 'lqr' (did you mean 'lqg'?)" in capsys.readouterr().err


@pytest.mark.parametrize("path", ["lqg/double_integrator.toml", "processes/kinematic_planar3_via.toml",
                                  "processes/kinematic_panda.toml"])
def test_plot_writes_a_png(tmp_path, path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "out.png"
    assert main(["plot", str(PROBLEMS / path), "-o", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_plot_without_matplotlib_is_one_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib now raises ImportError
    assert main(["plot", str(PROBLEMS / "lqg" / "double_integrator.toml"), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "pip install 'qpcontrol[plot]'" in err and err.count("\n") == 1
    assert main(["plot", str(PROBLEMS / "qp" / "hs21.toml"), "-o", str(tmp_path / "y.png")]) == 2


def test_cli_runner_and_usage_errors(tmp_path):
    from click.testing import CliRunner

    r = CliRunner().invoke(cli, ["check", str(PROBLEMS / "qp" / "hs35.toml"), "--solver", "daqp"])
    assert r.exit_code == 0 and "hs35.toml" in r.output and "agree" in r.output
    r = CliRunner().invoke(cli, ["check", str(PROBLEMS / "qp" / "unbounded.toml"), "--solver", "kkt"])
    assert r.exit_code == 0 and "skipped" in r.output
    wrong = (PROBLEMS / "qp" / "hs35.toml").read_text().replace("objective = 0.111", "objective = 0.222")
    (tmp_path / "w.toml").write_text(wrong)
    r = CliRunner().invoke(cli, ["check", str(tmp_path / "w.toml"), "--solver", "daqp"])
    assert r.exit_code == 1 and "DISAGREE" in r.output
    assert main(["check"]) == 2  # no PATH
    assert main(["check", str(PROBLEMS), "--jobs", "0"]) == 2
    assert main(["--version"]) == 0


HS21 = (PROBLEMS / "qp" / "hs21.toml").read_text()

#: files the loader's schema lets through but whose law refuses the data when the problem is built
REFUSED_AT_BUILD = [
    ("A not square", LQG.replace("A = [[1.0, 0.1], [0.0, 1.0]]", "A = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0]]"),
     r"bad\.toml: data: `A` must be a square \(n, n\) matrix; got shape \(2, 3\)"),
    ("expected.x length", HS21.replace("x = [2.0, 0.0]", "x = [2.0, 0.0, 1.0]"),
     r"bad\.toml: expected\.x: must have shape \(2,\); got \(3,\)"),  # was '<problem>: expected.x'
]


@pytest.mark.parametrize("text,pattern", [pytest.param(t, p, id=n) for n, t, p in REFUSED_AT_BUILD])
def test_data_refused_when_built_names_the_file_and_exits_2(tmp_path, capsys, text, pattern):
    """`solve`: one line naming the file (was 'qpcontrol: error: `A` must be ...', or a MemoryError as an
    internal error, exit 1); `check`: an 'invalid' record and exit 2 (was 'failed', exit 1)."""
    import re

    f = tmp_path / "bad.toml"
    f.write_text(text)
    assert main(["solve", str(f), "--solver", "clarabel"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("qpcontrol: error: ") and "Traceback" not in err, err
    assert re.search(pattern, err), err
    out, rep = tmp_path / "o.jsonl", tmp_path / "rep"
    assert main(["check", str(f), "--solver", "clarabel", "--json", str(out), "--report", str(rep)]) == 2
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and "Traceback" not in cap.err and re.search(pattern, cap.err), cap.err
    assert "nothing written to" in cap.err and "building the problem failed" not in cap.err
    assert not out.exists() and not rep.exists()  # as for a file the loader refuses (was: both written, exit 2)
    assert main(["check", str(f), "--solver", "clarabel", "--json", "-"]) == 2
    assert capsys.readouterr().out.count("{") == 0  # no records on stdout either


@pytest.mark.parametrize("command", ["solve", "check"])
def test_sizes_beyond_the_bound_are_refused_at_load_in_one_line(tmp_path, capsys, command):
    """T = 1e12 used to reach the build (a MemoryError reported as 'too large'; T = 1e9 of generated data hung)."""
    f = tmp_path / "bad.toml"
    f.write_text(LQG.replace("T = 25", "T = 1000000000000"))
    assert main([command, str(f), "--solver", "clarabel"]) == 2
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and "Traceback" not in cap.err, cap.err
    assert re.search(r"bad\.toml: data\.T: must be <= 100000 .*; got 1000000000000", cap.err), cap.err
    assert "problem(s)" not in cap.out  # nothing ran


@pytest.mark.parametrize("args, pattern", [
    (["check"], r"Missing argument 'PATH\.\.\.'\. \(see 'qpcontrol check --help'\)"),
    (["check", "problems", "--jobs", "0"], r"Invalid value for '--jobs'"),
    (["frob"], r"No such command 'frob'\. \(see 'qpcontrol --help'\)"),
    (["check", "problems", "--cluster", "notaurl"], r"--cluster must be a Dask scheduler address .*'notaurl'"),
    (["check", "problems", "--cluster", "http://host:80"], r"unknown scheme 'http'"),
    (["check", "problems", "--cluster", "tcp://host:99999"], r"--cluster must be"),
])
def test_every_cli_error_is_one_stderr_line(capsys, args, pattern):
    """Click's usage errors printed three lines; a malformed --cluster took 41 s and ten lines of traceback."""
    t0 = time.perf_counter()
    assert main(args) == 2
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and cap.err.startswith("qpcontrol: error: "), cap.err
    assert re.search(pattern, cap.err), cap.err
    assert cap.out == "" and time.perf_counter() - t0 < 10  # refused before any work or connection


def test_a_file_refused_at_build_in_check_says_so_on_stderr(tmp_path, capsys):
    """The table named the refused file, but stderr was empty for an exit 2."""
    f = tmp_path / "bad.toml"
    f.write_text(REFUSED_AT_BUILD[0][1])
    assert main(["check", str(f), "--solver", "clarabel"]) == 2
    cap = capsys.readouterr()
    assert cap.err.count("\n") == 1 and re.search(r"qpcontrol: error: refused: .*bad\.toml: data: `A` must be",
                                                   cap.err), cap.err


def test_json_output_into_a_missing_folder_is_refused_before_any_work(tmp_path, capsys):
    out = tmp_path / "no" / "such" / "folder" / "out.jsonl"
    assert main(["check", str(PROBLEMS / "qp" / "hs21.toml"), "--solver", "clarabel", "--json", str(out)]) == 2
    cap = capsys.readouterr()
    assert "Could not open file" in cap.err and "does not exist" in cap.err and "Traceback" not in cap.err
    assert "problem(s)" not in cap.out + cap.err  # nothing ran
    assert not out.exists() and not out.parent.exists()


@pytest.mark.parametrize("where, hint", [("folder", "it is a folder"), ("missing", "does not exist")])
def test_plot_output_that_cannot_be_written_is_refused_first(tmp_path, capsys, where, hint):
    """`plot -o /tmp` used to write /tmp.png (matplotlib adds the suffix); a missing folder was an internal error."""
    out = tmp_path if where == "folder" else tmp_path / "missing" / "x.png"
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["plot", str(PROBLEMS / "lqg" / "double_integrator.toml"), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert hint in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    assert not (tmp_path.parent / (tmp_path.name + ".png")).exists()

"""A cold review of session 5's landings (issues 17, 18, 22), as a host program and a new user would try them.

Each test names one defect found on 04ad08d and fails there for the reason its docstring states. Ground
truth is independent of the code under test: the box QP ``min ||x - c||^2, -hi <= x <= hi`` has the
optimum ``clip(c, -hi, hi)``; a refused value must leave the loop's state as it was (the next step equals
a step at the old values); library calls must emit no warning the caller did not cause.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from qpcontrol import QP, InputError, Status, available_solvers, between, get_solver, sqnorm
from qpcontrol.tolerances import EXACT


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / "cache"))


def _box(n=3, name="c"):
    """min ||x - c||^2 s.t. -hi <= x <= hi: the optimum is clip(c, -hi, hi)."""
    qp = QP()
    x = qp.variable("x", n)
    c = qp.parameter(name, n, np.zeros(n))
    hi = qp.parameter("hi", n, np.ones(n))
    qp.minimize(sqnorm(x - c))
    qp.subject_to(between(-hi, x, hi), name="box")
    return qp, x


# ------------------------------------------------------------------------------------------- issue 17: loop.step
def test_loop_step_refuses_a_ragged_value_with_an_input_error_and_changes_nothing():
    """A ragged list for the second parameter escaped as numpy's bare ValueError, and the first
    parameter's new value stayed in the loop's vector: the next ``step()`` solved at values the caller
    was told were refused (x = 0.3 instead of 0)."""
    qp, _ = _box()
    loop = qp.loop("daqp")
    with pytest.raises(InputError, match="hi"):
        loop.step(c=np.full(3, 0.3), hi=[1.0, [1.0], 1.0])
    np.testing.assert_array_equal(loop.values["c"], np.zeros(3))
    np.testing.assert_allclose(loop.step().x, np.zeros(3), atol=EXACT.atol)


@pytest.mark.parametrize("huge", [1e160, 1e200, 1e308])
def test_loop_step_with_a_huge_finite_value_emits_no_overflow_warning(huge):
    """The finiteness check ``z.dot(z)`` overflowed above 1e154 and emitted numpy's RuntimeWarning
    ('overflow encountered in dot') into the caller's program -- under ``-W error`` (pytest's
    filterwarnings = error) a raised RuntimeWarning instead of the answer.  The value is finite: the
    step must answer (clip to the box, here bound by hi) with no warning."""
    qp, _ = _box()
    loop = qp.loop("daqp")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sol = loop.step(c=np.zeros(3), hi=np.full(3, huge))
    np.testing.assert_allclose(sol.x, np.zeros(3), atol=EXACT.atol)
    # up to replay.HUGE the loop answers; beyond it the general path does (the symbols' simplifications could hide
    # an overflow the general compile reports), with the same answer
    from qpcontrol.qp.replay import HUGE

    assert sol.path == ("loop:daqp:interpreted" if huge <= HUGE else "general:fallback(huge_values)")


def test_loop_step_takes_a_parameter_named_self():
    """``QP.parameter("self", ...)`` is accepted, but ``loop.step(self=...)`` raised
    ``TypeError: got multiple values for argument 'self'`` (the method's own ``self`` was not
    positional-only)."""
    qp, _ = _box(2, name="self")
    loop = qp.loop("daqp")
    sol = loop.step(self=np.array([0.5, 3.0]))
    np.testing.assert_allclose(sol.x, [0.5, 1.0], atol=EXACT.atol)


# ------------------------------------------------------------------- issue 18: settings of the direct cone solvers
def _target_box():
    """min ||x - (1, 2, 3)||^2 s.t. -1 <= x <= 1: the optimum is (1, 1, 1), the first bound weakly active."""
    qp = QP()
    x = qp.variable("x", 3)
    qp.minimize(sqnorm(x - np.array([1.0, 2.0, 3.0])))
    qp.subject_to(between(-1.0, x, 1.0))
    return qp


@pytest.mark.parametrize("value", [-1, 2**40])
def test_clarabel_refuses_an_integer_setting_out_of_range_as_input_error(value):
    """``max_iter=-1`` (or 2**40) escaped Clarabel's setter as a bare ``OverflowError``."""
    with pytest.raises(InputError, match="max_iter"):
        _target_box().solve("clarabel", max_iter=value)


@pytest.mark.parametrize("value", [-1.0, float("nan")])
def test_clarabel_refuses_a_negative_or_nan_tolerance(value):
    """``tol_gap_abs=-1.0`` / NaN was accepted (Clarabel does not check) and the answer reported optimal."""
    with pytest.raises(InputError, match="tol_gap_abs"):
        _target_box().solve("clarabel", tol_gap_abs=value)


@pytest.mark.parametrize("setting", [{"max_iters": -1}, {"eps_abs": -1.0}, {"eps_abs": float("nan")},
                                     {"acceleration_lookback": -5}])
def test_scs_refuses_an_invalid_setting_value_as_input_error(setting):
    """SCS's own ``ValueError`` ('max_iters must be positive', ...) escaped bare, not as InputError."""
    with pytest.raises(InputError, match=next(iter(setting))):
        _target_box().solve("scs", **setting)


def test_scs_names_only_the_callers_bad_setting():
    """The message listed the registry's defaults (eps_abs, eps_rel, max_iters) as 'invalid scs settings'
    beside the one the caller mistyped."""
    with pytest.raises(InputError) as err:
        _target_box().solve("scs", bogus_option=3)
    assert "bogus_option" in str(err.value) and "eps_rel" not in str(err.value)


# --------------------------------------------------------- issue 18: an "optimal" answer outside its solver's tier
@pytest.mark.parametrize("solver", [s for s in ("clarabel", "piqp", "casadi:hpipm", "casadi:ipopt")
                                    if s in {i.name for i in available_solvers()}])
def test_an_optimal_answer_on_a_weakly_active_bound_is_within_the_solvers_tier(solver):
    """P = 2I (condition number 1) and the optimum (1, 1, 1) sits on a bound with a zero multiplier
    (weakly active).  Interior-point answers stop at x_0 = 1 - O(sqrt(mu)): clarabel 9.4e-6, piqp 2.1e-5,
    casadi:hpipm 1.8e-6, casadi:ipopt 5e-7 from the truth, each certified ``optimal`` at the 'high' tier
    (1e-7).  The certificate's residuals are small (complementarity ~ mu); the error in x is not: issue
    18's forward error bound must catch it (``inaccurate``) or the answer must be refined."""
    sol = _target_box().solve(solver, allow_nonoptimal=True)
    tol = get_solver(solver).tolerance
    if sol.status == Status.OPTIMAL:
        np.testing.assert_allclose(sol.x, np.ones(3), rtol=tol.rtol, atol=tol.atol)


# ------------------------------------------------------------------ issues 18/22: problem files naming a FIFO
def _fifo(path):
    import os

    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this platform")
    os.mkfifo(path)


def _load_in_child(path):
    """load_problem(path) in a child process, killed after 20 s: (exit code or None on a hang, stderr)."""
    import subprocess
    import sys

    code = ("import sys\nfrom qpcontrol.problem_files import load_problem\nfrom qpcontrol import ProblemFileError\n"
            "try:\n    load_problem(sys.argv[1])\nexcept ProblemFileError as e:\n    print(e, file=sys.stderr)\n"
            "    sys.exit(2)\n")
    try:
        done = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=20)
    except subprocess.TimeoutExpired:
        return None, ""
    return done.returncode, done.stderr


def test_a_data_file_that_is_a_fifo_is_refused_not_waited_on(tmp_path):
    """``data.file = "m.npz"`` naming a FIFO inside the folder (a tarball can carry one): loading blocked
    in ``read_bytes`` for ever.  A data file must be a regular file, refused by name otherwise."""
    _fifo(tmp_path / "m.npz")
    (tmp_path / "a.toml").write_text('kind = "qp"\n[data]\nfile = "m.npz"\n')
    rc, err = _load_in_child(tmp_path / "a.toml")
    assert rc == 2 and "data.file" in err, (rc, err)


def test_a_robot_urdf_that_is_a_fifo_is_refused_not_waited_on(tmp_path):
    """``robot = {urdf = "arm.urdf"}`` naming a FIFO: ``qpcontrol solve`` hung (killed by timeout)."""
    from pathlib import Path

    spec = (Path(__file__).resolve().parents[1] / "problems" / "robots" / "kinematic_two_link.toml").read_text()
    _fifo(tmp_path / "two_link.urdf")
    (tmp_path / "a.toml").write_text(spec)
    rc, err = _load_in_child(tmp_path / "a.toml")
    assert rc == 2 and "data.robot.urdf" in err, (rc, err)


# -------------------------------------------------------------------------- issue 18: one stderr line, exit 2
def _cli(*args, cwd):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-m", "qpcontrol", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=300)
    return done.returncode, done.stdout, done.stderr


@pytest.mark.parametrize("value", ["nan", "inf", "1e300"])
def test_check_timeout_option_not_finite_or_huge_is_one_line_exit_2(tmp_path, value):
    """``qpcontrol check --timeout nan`` ran (exit 0, NaN seconds accepted); ``inf`` and ``1e300`` ended
    with exit 1 'internal error: OverflowError' from the worker pool's wait."""
    (tmp_path / "a.toml").write_text('kind = "qp"\n[data]\nP = [[1.0]]\nq = [1.0]\n')
    rc, out, err = _cli("check", "a.toml", "--solver", "daqp", "--timeout", value, cwd=tmp_path)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "--timeout" in err and not out, (rc, out, err)


def test_problem_file_timeout_huge_is_refused_naming_the_key(tmp_path):
    """``timeout = 1e300`` in a problem file passed the schema (minimum only) and ``check`` ended with exit
    1 'internal error: OverflowError: timestamp too large'."""
    (tmp_path / "a.toml").write_text('kind = "qp"\ntimeout = 1e300\n[data]\nP = [[1.0]]\nq = [1.0]\n')
    rc, out, err = _cli("check", "a.toml", "--solver", "daqp", cwd=tmp_path)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "a.toml: timeout" in err, (rc, out, err)


# ------------------------------------------------------------------------------- issue 22: from_urdf, ModelFunction
def _two_link_text():
    from pathlib import Path

    return (Path(__file__).resolve().parents[1] / "problems" / "robots" / "two_link.urdf").read_text()


def test_from_urdf_takes_xml_text_with_leading_whitespace():
    """A URDF written in a triple-quoted string starts with a newline: ``from_urdf('''\\n<?xml ...''')`` was
    recognised as XML text (it starts with '<' after whitespace) and then refused as 'malformed XML: XML
    or text declaration not at start of entity'.  The same text without the newline loads."""
    from qpcontrol.models import from_urdf

    text = _two_link_text()
    ref = from_urdf(text)
    arm = from_urdf("\n    " + text)
    assert arm.joint_names == ref.joint_names
    q = np.array([0.3, -0.7])
    np.testing.assert_array_equal(np.array(arm.fk(q)), np.array(ref.fk(q)))


def test_from_urdf_of_an_empty_string_says_it_is_empty():
    """``from_urdf("")`` read the path '' as the current folder: "cannot read the URDF file '.': Is a directory"."""
    from qpcontrol.models import URDFError, from_urdf

    with pytest.raises(URDFError, match="empty"):
        from_urdf("")


def test_a_model_function_called_with_positional_and_named_inputs_is_an_input_error():
    """``arm.bias(q, qd=...)`` skipped the checks and reached CasADi, which raised a ``SyntaxError``
    ('Function evaluation requires all arguments to be named or none') -- a NaN in qd unseen."""
    from qpcontrol.models import from_urdf

    arm = from_urdf(_two_link_text())
    with pytest.raises(InputError, match="bias|F|named"):
        arm.bias([0.0, 0.0], qd=[0.0, np.nan])


# ------------------------------------------------------------------------ issue 17: jit=True from two threads
def test_two_threads_building_the_same_machine_code_both_get_it(tmp_path, monkeypatch):
    """Two threads of one process creating ``qp.loop("daqp", jit=True)`` for the same problem compiled to
    the same temporary names (``<lib>.<pid>.c``, ``<lib>.<pid>.so.tmp``): one thread's compiler wrote
    into the file the other had just renamed into place or deleted, so a loop stayed interpreted with
    'compiler failed: FileNotFoundError' or 'loading ... failed' (a half-written library handed to
    dlopen) -- 3 of 4 tries on 04ad08d.  Each build must use its own temporary names."""
    import threading

    from qpcontrol._cc import compiler

    if compiler() is None:
        pytest.skip("no C compiler here")
    for rep in range(3):
        monkeypatch.setenv("QPCONTROL_CACHE", str(tmp_path / f"cache{rep}"))
        infos: list = [None, None]
        barrier = threading.Barrier(2)

        def build(i):
            qp, _ = _box()
            barrier.wait()
            with qp.loop("daqp", jit=True) as loop:
                infos[i] = loop.info
                np.testing.assert_allclose(loop.step(c=np.full(3, 2.0)).x, np.ones(3), atol=EXACT.atol)

        threads = [threading.Thread(target=build, args=(i,)) for i in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert all(info is not None and info["compiled"] for info in infos), [i and i["jit"] for i in infos]


def test_a_damaged_library_in_the_users_cache_is_built_again(tmp_path):
    """A library of ours that no longer loads (truncated by a full disk, a crash of the machine) stayed in
    the cache for good: every later ``jit=True`` loop was interpreted ('loading ... failed') until the
    user found and deleted the file.  The cache is the user's own 0700 directory: rebuild it once."""
    from qpcontrol._cc import compiler

    if compiler() is None:
        pytest.skip("no C compiler here")
    qp, _ = _box()
    qp.loop("daqp", jit=True).close()
    libs = sorted((tmp_path / "cache" / "loop").glob("*.so"))
    assert libs
    for lib in libs:
        lib.write_bytes(b"\x7fELF truncated")
    with qp.loop("daqp", jit=True) as loop:
        assert loop.info["compiled"], loop.info["jit"]
        np.testing.assert_allclose(loop.step(c=np.array([2.0, 0.5, -2.0])).x, [1.0, 0.5, -1.0], atol=EXACT.atol)


def test_check_refusal_line_counts_other_reasons_not_the_same_files_other_records(tmp_path):
    """One file refused at build gives one record per solver and one for the closed form, all with the same
    reason; stderr said '... and 1 more (see the table)' as if a second file or reason were refused."""
    from pathlib import Path

    robots = Path(__file__).resolve().parents[1] / "problems" / "robots"
    (tmp_path / "six_link_prismatic.urdf").write_text((robots / "six_link_prismatic.urdf").read_text())
    text = (robots / "osc_six_link.toml").read_text()
    low = "u_max = [" + ", ".join(["-100.0"] * 6) + "]"  # below every u_min: refused when the problem is built
    text = text.replace("u_max = [120.0, 150.0, 200.0, 40.0, 25.0, 10.0]", low)
    assert "u_max = [-100.0" in text
    (tmp_path / "bad.toml").write_text(text)
    rc, out, err = _cli("check", "bad.toml", "--solver", "daqp", cwd=tmp_path)
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "more" not in err, err


# ------------------------------------------------- neighbours of issue 18's settings checks (not fixed here)
def test_daqp_refuses_an_iteration_limit_out_of_range_as_input_error():
    """``qp.solve("daqp", iter_limit=2**40)`` and ``qp.loop("daqp", settings={"iter_limit": 2**40})`` raised a bare
    ``OverflowError`` from DAQP's wrapper (solvers/daqp_.py, the loop owner's file)."""
    with pytest.raises(InputError, match="iter_limit"):
        _target_box().solve("daqp", iter_limit=2**40)
    with pytest.raises(InputError, match="iter_limit"):
        _box()[0].loop("daqp", settings={"iter_limit": 2**40})


@pytest.mark.parametrize("solver, setting", [("daqp", {"iter_limit": -5}), ("daqp", {"primal_tol": -1.0}),
                                             ("daqp", {"primal_tol": float("nan")}), ("piqp", {"eps_abs": -1.0}),
                                             ("proxqp", {"eps_abs": float("nan")})])
def test_a_negative_or_nan_solver_setting_is_refused_by_name(solver, setting):
    """Accepted, then reported as max_iter / solver_error / inaccurate (daqp iter_limit=-5, piqp eps_abs=-1,
    proxqp eps_abs=nan) or even answered (daqp primal_tol=-1): bad input must be an InputError naming it."""
    if solver not in {s.name for s in available_solvers()}:
        pytest.skip(f"{solver} not installed")
    with pytest.raises(InputError, match=next(iter(setting))):
        _target_box().solve(solver, **setting)


def test_qp_update_takes_a_parameter_named_self():
    """``qp.update(self=...)`` raised ``TypeError: multiple values`` (as ``loop.step`` did)."""
    from qpcontrol import QP, sqnorm

    qp = QP()
    x = qp.variable("x", 2)
    p = qp.parameter("self", 2, np.zeros(2))
    qp.minimize(sqnorm(x - p))
    qp.update(self=np.array([1.0, 2.0]))
    np.testing.assert_allclose(qp.solve("daqp")[x], [1.0, 2.0])


def test_generated_noise_beyond_its_bound_is_refused_naming_the_key():
    """``data.random.noise = 1e308`` ended in a Riccati message naming neither the file nor the key."""
    from qpcontrol.exceptions import ProblemFileError
    from qpcontrol.problem_files import load_text

    with pytest.raises(ProblemFileError, match=r"n\.toml: data\.random\.noise: must be <= 1e\+06"):
        load_text('kind = "lqg"\n[data]\nrandom = {seed = 1, noise = 1e308}\n', "n.toml")

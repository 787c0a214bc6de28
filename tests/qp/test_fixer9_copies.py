"""An unpickled or copied problem is an independent problem (tester9 defects 3 and 4).

Ground truth: closed forms (``min |x - t|^2`` over a box is ``clip(t)``), and the exception type and the
constraint it names for a variable of another problem.
"""

from __future__ import annotations

import copy
import os
import pickle
import subprocess
import sys

import numpy as np
import pytest

from qpcontrol import QP, sqnorm
from qpcontrol.exceptions import InputError
from qpcontrol.tolerances import HIGH

_SRC = os.path.dirname(os.path.dirname(os.path.abspath(__import__("qpcontrol").__file__)))


def _problem():
    qp = QP()
    x = qp.variable("x", 2, lb=-3.0, ub=3.0)
    t = qp.parameter("t", 2, [1.0, 1.0])
    qp.minimize(sqnorm(x - t))
    return qp, x, t


def test_a_problem_unpickled_in_a_fresh_process_refuses_its_variables_and_declares_new_ones(tmp_path):
    """A fresh process hands out the ids the pickling process used: they are renumbered at the load."""
    qp, x, _ = _problem()
    qp.subject_to(x[0] <= 2.0, name="cap")
    qp.solve("clarabel")
    path = tmp_path / "qp.pkl"
    path.write_bytes(pickle.dumps(qp))
    code = f"""
import pickle
import numpy as np
from qpcontrol import QP, sqnorm
from qpcontrol.exceptions import InputError
qp = pickle.loads(open({str(path)!r}, "rb").read())
twice = pickle.loads(open({str(path)!r}, "rb").read())
other = QP(); y = other.variable("y", 2)
out = []
for target, var in ((qp, y), (qp, twice.variables["x"]), (twice, qp.variables["x"])):
    try:
        target.subject_to(var >= 100.0, name="foreign")
        out.append("accepted")
    except InputError as e:
        out.append("refused" if "'foreign' uses a variable that does not belong" in str(e) else str(e))
z = qp.variable("z", 2, lb=0.5)
qp.minimize(sqnorm(qp.variables["x"] - qp.parameters["t"]) + sqnorm(z))
qp.update(t=[5.0, -5.0])
s = qp.solve("clarabel")
out.append(s.status.value)
print(" ".join(out)); print(repr(s[qp.variables["x"]].tolist())); print(repr(s[z].tolist()))
"""
    env = {**os.environ, "PYTHONPATH": _SRC}
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    words, xs, zs = run.stdout.strip().splitlines()
    assert words.split() == ["refused", "refused", "refused", "optimal"]
    np.testing.assert_allclose(eval(xs), [2.0, -3.0], rtol=HIGH.rtol, atol=HIGH.atol)  # clip(t) with x0 <= 2
    np.testing.assert_allclose(eval(zs), [0.5, 0.5], rtol=HIGH.rtol, atol=HIGH.atol)


@pytest.mark.parametrize("how", [copy.copy, copy.deepcopy])
def test_a_copied_problem_is_independent_of_the_original(how):
    qp, x, t = _problem()
    qp.solve("clarabel")
    c = how(qp)
    c.subject_to(c.variables["x"][0] <= 0.0, name="extra")
    c.update(t=[5.0, 5.0])
    assert [k.name for k in qp.constraints] == ["x.bounds"]
    np.testing.assert_array_equal(t.value, [1.0, 1.0])
    np.testing.assert_allclose(qp.solve("clarabel")[x], [1.0, 1.0], rtol=HIGH.rtol, atol=HIGH.atol)
    sc = c.solve("clarabel")
    np.testing.assert_allclose(sc[c.variables["x"]], [0.0, 3.0], rtol=HIGH.rtol, atol=HIGH.atol)
    assert float(sc.dual("extra")) != 0.0  # active
    with pytest.raises(InputError, match="no constraint named 'extra'"):
        qp.solve("clarabel").dual("extra")


@pytest.mark.parametrize("how", [copy.copy, copy.deepcopy])
def test_a_copy_refuses_the_original_variables_and_the_original_the_copy(how):
    qp, x, _ = _problem()
    c = how(qp)
    with pytest.raises(InputError, match="'mine' uses a variable that does not belong to this problem"):
        c.subject_to(x >= 0.0, name="mine")
    with pytest.raises(InputError, match="'theirs' uses a variable that does not belong to this problem"):
        qp.subject_to(c.variables["x"] >= 0.0, name="theirs")
    assert [k.name for k in c.constraints] == ["x.bounds"] == [k.name for k in qp.constraints]


def test_a_problem_copied_with_its_linearisation_keeps_them_sharing_their_variables():
    """``linearize`` shares the variables: one deep copy of both keeps one renumbering for the two."""
    qp, x, _ = _problem()
    lin = qp.linearize({"x": np.zeros(2)})
    qp2, lin2 = copy.deepcopy((qp, lin))
    assert qp2.variables["x"] is lin2.variables["x"]
    lin2.subject_to(qp2.variables["x"][1] <= -1.0, name="cut")
    np.testing.assert_allclose(lin2.solve("clarabel")[qp2.variables["x"]], [1.0, -1.0], rtol=HIGH.rtol,
                               atol=HIGH.atol)


def test_a_solution_pickled_in_its_process_still_answers_for_the_problem_variables():
    """A load in the pickling process keeps the ids: the answer reads the problem's own variables."""
    qp, x, _ = _problem()
    back = pickle.loads(pickle.dumps(qp.solve("clarabel")))
    np.testing.assert_allclose(back[x], [1.0, 1.0], rtol=HIGH.rtol, atol=HIGH.atol)


def test_a_problem_with_a_casadi_part_pickles_and_its_copy_solves_to_the_closed_form(tmp_path):
    """min |sin(x) - t|^2 over |x| <= 1 is solved by x = arcsin(t) (tester9 defect 8: pickling raised a raw
    AttributeError about a local lambda; every builder of the nonlinear tree is now a module-level function)."""
    ca = pytest.importorskip("casadi")
    z = ca.SX.sym("z", 2)
    f = ca.Function("s", [z], [ca.sin(z)])
    from qpcontrol.qp import apply

    qp = QP()
    x = qp.variable("x", 2, lb=-1.0, ub=1.0)
    t = qp.parameter("t", 2, [0.3, -0.2])
    qp.minimize(sqnorm(np.eye(2) @ (2.0 * (t - apply(f, x)))[::-1]))  # the tree's affine operations too
    qp.solve("casadi:ipopt")
    back = pickle.loads(pickle.dumps(qp))
    back.update(t=[0.5, 0.1])
    np.testing.assert_allclose(back.solve("casadi:ipopt")[back.variables["x"]], np.arcsin([0.5, 0.1]),
                               rtol=HIGH.rtol, atol=HIGH.atol)
    np.testing.assert_allclose(qp.solve("casadi:ipopt")[x], np.arcsin([0.3, -0.2]), rtol=HIGH.rtol, atol=HIGH.atol)


def test_a_problem_pickled_by_a_forked_child_is_renumbered_in_the_parent():
    """After a fork, parent and child hand out the same next ids: the child's pickle is from another process."""
    if not hasattr(os, "fork"):
        pytest.skip("no fork on this platform")
    code = """
import os, pickle
from qpcontrol import QP, sqnorm
from qpcontrol.exceptions import InputError
r, w = os.pipe()
pid = os.fork()
if pid == 0:
    os.close(r)
    qp = QP(); x = qp.variable("x", 2); qp.minimize(sqnorm(x - 1.0))
    os.write(w, pickle.dumps(qp)); os._exit(0)
os.close(w)
mine = QP(); y = mine.variable("y", 2)          # the block the child gave its x
data = b""
while chunk := os.read(r, 1 << 16):
    data += chunk
os.waitpid(pid, 0)
qp = pickle.loads(data)
try:
    qp.subject_to(y >= 0.0, name="foreign"); print("accepted")
except InputError:
    print("refused")
"""
    env = {**os.environ, "PYTHONPATH": _SRC}
    run = subprocess.run([sys.executable, "-W", "ignore::DeprecationWarning", "-c", code], capture_output=True,
                         text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    assert run.stdout.split() == ["refused"]

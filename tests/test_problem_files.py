"""Problem files: the schema's rejections (file:key messages), the generated docs, templates, archives, seeds,
and each kind's closed form against an independent ground truth (dense numpy KKT, Gaussian conditioning,
scipy's discretisation, cvxpy)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from qpcontrol import ProblemFileError
from qpcontrol.problem_files import build_case, load_problem, load_text, registry
from qpcontrol.problem_files.docgen import markdown, template
from qpcontrol.check import C_FACTOR
from qpcontrol.tolerances import HIGH, MID

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ROOT / "problems"

LQG = """kind = "lqg"
[data]
T = 5
A = [[1.0, 0.1], [0.0, 1.0]]
B = [[0.005], [0.1]]
R = [[1.0, 0.0], [0.0, 0.1]]
H = 0.01
x0 = [1.0, 0.0]
"""

PROCESS = """kind = "kinematic_process"
[data]
q0 = [0.3, 0.6, 0.9]
T = 6
H = 1.0
[[data.tasks]]
map = "position"
target = [1.2, 1.5]
[[data.tasks]]
map = "joints"
target = [0.3, 0.6, 0.9]
precision = 0.5
"""

#: (name, file text, regex of the message): each must be rejected at load, naming file and key path
BAD = [
    ("missing key", LQG.replace("H = 0.01\n", ""), r"bad\.toml: data\.H: missing required key"),
    ("unknown key", LQG.replace("H = 0.01", "Hh = 0.01"), r"bad\.toml: data\.Hh: unknown key \(did you mean 'H'\?\)"),
    ("unknown top key", "tolerence = 'mid'\n" + LQG, r"bad\.toml: tolerence: unknown key \(did you mean 'tolerance'\?\)"),
    ("wrong shape", LQG.replace("B = [[0.005], [0.1]]", "B = [[0.005], [0.1], [0.2]]"),
     r"bad\.toml: data\.B: must have shape \(2, m\) or \(5, 2, m\) \(T = 5 from data\.T; n = 2 from data\.A\); "
     r"got \(3, 1\)"),
    ("non-SPD weight", LQG.replace("H = 0.01", "H = [[-1.0]]"),
     r"bad\.toml: data\.H: must be a symmetric positive definite \(1, 1\) matrix; its smallest eigenvalue is -1"),
    ("not PSD", LQG.replace("R = [[1.0, 0.0], [0.0, 0.1]]", "R = [[1.0, 2.0], [2.0, 1.0]]"),
     r"data\.R: must be a symmetric positive semidefinite \(2, 2\) matrix; its smallest eigenvalue is -1"),
    ("not symmetric", LQG.replace("R = [[1.0, 0.0], [0.0, 0.1]]", "R = [[1.0, 1.0], [0.0, 1.0]]"),
     r"data\.R: must be a symmetric \(2, 2\) matrix; got \[0\]\[1\] = 1 but \[1\]\[0\] = 0"),
    ("malformed TOML", LQG.replace("T = 5", "T = = 5"), r"bad\.toml:3:5: Invalid value"),
    ("unknown kind", LQG.replace('"lqg"', '"lqr"'), r"bad\.toml: kind: unknown kind 'lqr' \(did you mean 'lqg'\?\)"),
    ("unknown solver", 'solvers = ["osqpp"]\n' + LQG,
     r"bad\.toml: solvers\[0\]: unknown solver 'osqpp' \(did you mean 'osqp'\?\)"),
    ("wrong type", LQG.replace("T = 5", 'T = "ten"'), r"data\.T: expected an integer; got the string 'ten'"),
    ("ragged rows", LQG.replace("[[1.0, 0.1], [0.0, 1.0]]", "[[1.0, 0.1], [0.0]]"),
     r"data\.A: expected a numeric matrix; got ragged rows \(lengths 2, 1\)"),
    ("non-numeric entry", LQG.replace("[[1.0, 0.1], [0.0, 1.0]]", '[[1.0, "a"], [0.0, 1.0]]'),
     r"data\.A: non-numeric entry at \[0\]\[1\]"),
    ("NaN literal", LQG.replace("x0 = [1.0, 0.0]", "x0 = [nan, 0.0]"), r"data\.x0\[0\]: is NaN"),
    ("infinite entry", LQG.replace("x0 = [1.0, 0.0]", "x0 = [inf, 0.0]"), r"data\.x0\[0\]: is inf; expected a finite"),
    ("missing horizon", LQG.replace("T = 5\n", ""), r"data\.T: missing: every matrix is constant"),
    ("bad tier", 'tolerance = "hihg"\n' + LQG, r"tolerance: unknown value 'hihg' \(did you mean 'high'\?\); "
     r"expected one of \['roundoff', 'exact', 'high', 'mid', 'low'\]"),
    ("bad expected", LQG + '[expected]\nstatus = "feasible"\n', r"expected\.status: unknown value 'feasible'"),
    ("no data", 'kind = "lqg"\n', r"bad\.toml: data: missing required table \[data\]"),
    ("task precision", PROCESS.replace("precision = 0.5", "precision = -1.0"),
     r"bad\.toml: data\.tasks\[1\]\.precision: must be >= 0; got -1\.0"),
    ("task target length", PROCESS.replace("target = [1.2, 1.5]", "target = [1.2, 1.5, 0.0]"),
     r"data\.tasks\[0\]\.target: must have shape \(2,\) for map 'position' of robot 'planar3'; got \(3,\)"),
    ("task unknown map", PROCESS.replace('map = "position"', 'map = "positon"'),
     r"data\.tasks\[0\]\.map: unknown value 'positon' \(did you mean 'position'\?\)"),
    ("robot size", PROCESS.replace("q0 = [0.3, 0.6, 0.9]", 'q0 = [0.3, 0.6]\nrobot = "panda"'),
     r"data\.q0: must have shape \(7,\) for robot 'panda'; got \(2,\)"),
    ("model and A", LQG.replace("x0 = [1.0, 0.0]", "x0 = [1.0, 0.0]\nmodel = {name = 'mass_chain', masses = 1}"),
     r"data\.A: given both here and by data\.model"),
    ("qp sides without rows", 'kind = "qp"\n[data]\nP = [[1.0]]\nq = [1.0]\nl = [0.0]\n',
     r"data\.l: sides given without rows data\.C"),
]


@pytest.mark.parametrize("text,pattern", [pytest.param(t, p, id=n) for n, t, p in BAD])
def test_bad_file_rejected_with_file_and_key(tmp_path, text, pattern):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    before = f.read_bytes()
    with pytest.raises(ProblemFileError, match=pattern) as exc:
        load_problem(f)
    assert str(exc.value).startswith(str(f)), str(exc.value)  # the file is named first
    assert f.read_bytes() == before  # nothing written


def test_unreadable_and_missing_paths(tmp_path):
    from qpcontrol.problem_files import expand_paths

    with pytest.raises(ProblemFileError, match="no such file or folder"):
        expand_paths([str(tmp_path / "nope.toml")])
    with pytest.raises(ProblemFileError, match=r"no problem files \(\*\.toml\)"):
        expand_paths([str(tmp_path)])
    (tmp_path / "bin.toml").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ProblemFileError, match="cannot read the file"):
        load_problem(tmp_path / "bin.toml")


def test_docs_are_generated_from_the_schema():
    """docs/problem-files.md is exactly what the schema generates (regenerate with the docgen module)."""
    doc = (ROOT / "docs" / "problem-files.md").read_text()
    assert doc == markdown(), "run: python -m qpcontrol.problem_files.docgen > docs/problem-files.md"
    for name, kind in registry().items():
        assert f"### `{name}`" in doc
        for key in kind.data_keys:
            assert f"`data.{key.name}`" in doc


@pytest.mark.parametrize("kind", sorted(registry()))
def test_template_of_every_kind_loads_and_builds(kind):
    spec = load_text(template(kind), f"{kind}.toml")
    case = build_case(spec)
    assert case.program.n > 0 and spec.kind == kind


def test_npz_archive_equals_inline(tmp_path):
    inline = 'kind = "qp"\n[data]\nP = [[4.0, 1.0], [1.0, 2.0]]\nq = [1.0, 1.0]\n'
    np.savez(tmp_path / "m.npz", P=np.array([[4.0, 1.0], [1.0, 2.0]]), q=np.array([1.0, 1.0]))
    (tmp_path / "a.toml").write_text('kind = "qp"\n[data]\nfile = "m.npz"\n')
    a = build_case(load_problem(tmp_path / "a.toml")).program
    b = build_case(load_text(inline, "b.toml")).program
    assert (a.P != b.P).nnz == 0 and np.array_equal(a.q, b.q)
    (tmp_path / "c.toml").write_text('kind = "qp"\n[data]\nfile = "m.npz"\nq = [0.0, 0.0]\n')
    with pytest.raises(ProblemFileError, match=r"c\.toml: data\.q: given both inline and in m\.npz"):
        load_problem(tmp_path / "c.toml")
    (tmp_path / "d.toml").write_text('kind = "qp"\n[data]\nfile = "missing.npz"\n')
    with pytest.raises(ProblemFileError, match=r"d\.toml: data\.file: cannot read"):
        load_problem(tmp_path / "d.toml")


def test_data_files_are_confined_to_the_problem_files_folder(tmp_path):
    """An archive outside the file's folder (``..``, an absolute path, a link leading out) is never read."""
    np.savez(tmp_path / "outside.npz", P=np.eye(2), q=np.ones(2))
    folder = tmp_path / "problems"
    (folder / "sub").mkdir(parents=True)
    np.savez(folder / "sub" / "m.npz", P=np.eye(2), q=np.ones(2))
    (folder / "link.npz").symlink_to(tmp_path / "outside.npz")
    for name in ("../outside.npz", str(tmp_path / "outside.npz"), "link.npz", "sub/../../outside.npz", ""):
        (folder / "a.toml").write_text(f'kind = "qp"\n[data]\nfile = "{name}"\n')
        with pytest.raises(ProblemFileError, match=r"a\.toml: data\.file: expected an \.npz archive in the "
                                                   r"problem file's folder"):
            load_problem(folder / "a.toml")
    (folder / "b.toml").write_text('kind = "qp"\n[data]\nfile = "sub/m.npz"\n')
    assert build_case(load_problem(folder / "b.toml")).program.n == 2  # below the folder: fine


@pytest.mark.parametrize("text, key", [
    ('kind = "ridge"\n[data]\nlam = 0.1\nrandom = {seed = 1, d = 1000000000}\n', "data.random.d"),
    ('kind = "ridge"\n[data]\nlam = 0.1\nrandom = {seed = 1, n = 1000000000}\n', "data.random.n"),
    ('kind = "lqg"\n[data]\nrandom = {seed = 1, T = 1000000000}\n', "data.random.T"),
    ('kind = "qp"\n[data]\nrandom = {seed = 1, n = 1000000000}\n', "data.random.n"),
])
def test_generated_sizes_beyond_the_stated_bound_are_refused_at_load(text, key):
    """Sizes that cannot be allocated (MemoryError, exit 1) or a horizon that never finishes (a hang) are
    refused at load, naming the key."""
    with pytest.raises(ProblemFileError, match=rf"big\.toml: {re.escape(key)}: must be <= \d+"):
        load_text(text, "big.toml")


def test_seeds_regenerate_random_data():
    spec = load_text('kind = "lqg"\n[data]\nrandom = {seed = 3, n = 3, m = 1, T = 4}\n', "r.toml")
    a, b, c = build_case(spec, 3), build_case(spec, 3), build_case(spec, 4)
    assert spec.seed == 3 and spec.with_seed(4).seed == 4
    np.testing.assert_array_equal(a.reference["x"], b.reference["x"])
    assert not np.allclose(a.reference["x"], c.reference["x"])
    for case in (a, c):  # each seed's program starts where its closed form starts
        np.testing.assert_array_equal(_x0_of(case.program), case.reference["x"][0])


def _x0_of(prog):
    """The initial state pinned by the program's ``x0`` equality rows."""
    idx = prog.constraints["x0"].index
    return prog.l[idx]


def _dense_kkt(prog):
    """Equality-constrained minimiser by one dense numpy solve (independent of every solver and of Riccati)."""
    P, C = prog.P.toarray(), prog.C.toarray()
    n, m = P.shape[0], C.shape[0]
    K = np.block([[P, C.T], [C, np.zeros((m, m))]])
    return np.linalg.solve(K, np.concatenate([-prog.q, prog.l]))[:n]


@pytest.mark.parametrize("path", ["lqg/mass_chain.toml", "lqg/double_integrator.toml", "lqg/stagewise_chain.toml",
                                  "processes/kinematic_planar3_via.toml", "processes/dynamic_planar2.toml",
                                  "processes/pseudo_dynamic_explicit.toml", "message_passing/noisy.toml"])
def test_closed_form_equals_dense_kkt_of_the_program(path):
    case = build_case(load_problem(PROBLEMS / path))
    prog = case.program
    x = _dense_kkt(prog)
    for name, ref in case.reference.items():
        got = x[prog.variables[name]]
        np.testing.assert_allclose(got, ref, rtol=HIGH.rtol, atol=HIGH.atol * max(1.0, np.abs(ref).max()))
    assert prog.objective(x) == pytest.approx(case.objective, rel=HIGH.rtol, abs=HIGH.atol)


def test_message_passing_reference_is_the_gaussian_posterior_mean():
    """Posterior mean of x_1..x_T by conditioning the joint Gaussian prior on the task likelihoods, densely."""
    from qpcontrol.problem_files.kinds_lq import lq_problem
    from qpcontrol.problem_files.load import resolve_data

    spec = load_problem(PROBLEMS / "message_passing/noisy.toml")
    data = resolve_data(registry()["message_passing"], spec.path, spec.raw_data, spec.seed)
    p = lq_problem(data)
    T, n = p.T, p.n
    Sig = [p.Q[t] + p.B[t] @ np.linalg.solve(p.H[t], p.B[t].T) for t in range(T)]
    # x_{t+1} = A_t x_t + a_t + e_t: stacked x = mu + G e with G lower block-triangular
    mu = np.zeros((T + 1, n))
    mu[0] = data["x0"]
    for t in range(T):
        mu[t + 1] = p.A[t] @ mu[t] + p.a[t]
    G = np.zeros((T * n, T * n))
    for i in range(T):
        M = np.eye(n)
        for j in range(i, -1, -1):
            G[i * n:(i + 1) * n, j * n:(j + 1) * n] = M
            M = M @ p.A[j]
    S = G @ _blockdiag(Sig) @ G.T
    Rb, rb = _blockdiag(list(p.R[1:])), p.r[1:].ravel()
    mean = np.linalg.solve(np.eye(T * n) + S @ Rb, mu[1:].ravel() + S @ rb)
    case = build_case(spec)
    np.testing.assert_allclose(case.reference["x"][1:].ravel(), mean, rtol=HIGH.rtol, atol=HIGH.atol)


def _blockdiag(mats):
    n = mats[0].shape[0]
    out = np.zeros((n * len(mats), n * len(mats)))
    for i, M in enumerate(mats):
        out[i * n:(i + 1) * n, i * n:(i + 1) * n] = M
    return out


def test_mass_chain_discretisation_against_scipy():
    from scipy.signal import cont2discrete

    from qpcontrol.problem_files.kinds_lq import mass_chain

    model = {"masses": 3, "mass": 2.0, "stiffness": 1.5, "damping": 0.0, "variation": 0.0, "dt": 0.1,
             "actuated": [0, 2]}
    out = mass_chain(model, None)
    K = np.array([[-3.0, 1.5, 0.0], [1.5, -3.0, 1.5], [0.0, 1.5, -1.5]])  # wall-m1-m2-m3, free end
    Ac = np.block([[np.zeros((3, 3)), np.eye(3)], [K / 2.0, np.zeros((3, 3))]])
    Bc = np.zeros((6, 2))
    Bc[3, 0] = Bc[5, 1] = 0.5
    Ad, Bd, *_ = cont2discrete((Ac, Bc, np.eye(6), np.zeros((6, 2))), 0.1, method="zoh")
    np.testing.assert_allclose(out["A"], Ad, rtol=HIGH.rtol, atol=HIGH.atol)
    np.testing.assert_allclose(out["B"], Bd, rtol=HIGH.rtol, atol=HIGH.atol)


def test_planted_qp_optimum_by_cvxpy(rng):
    cp = pytest.importorskip("cvxpy")
    from qpcontrol.problem_files.kinds_qp import planted_qp

    rnd = {"n": 6, "equalities": 2, "inequalities": 5, "bounds": True, "cond": 50.0}
    d = planted_qp(rnd, rng)
    x = cp.Variable(6)
    cons = [d["C"] @ x <= d["u"], d["C"] @ x >= np.where(np.isfinite(d["l"]), d["l"], -1e30), x >= d["lb"],
            x <= d["ub"]]
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(d["P"])) + d["q"] @ x), cons)
    prob.solve(solver=cp.CLARABEL)
    np.testing.assert_allclose(x.value, d["planted_x"], rtol=MID.rtol, atol=MID.atol)


@pytest.mark.parametrize("name", ["hs21", "hs35", "hs51", "hs76"])
def test_inline_hs_problems_against_cvxpy(name):
    """The literature objectives written in problems/qp/hs*.toml, re-derived by cvxpy from the same data."""
    cp = pytest.importorskip("cvxpy")
    spec = load_problem(PROBLEMS / "qp" / f"{name}.toml")
    d = spec.raw_data
    P, q = np.array(d["P"], float), np.array(d["q"], float)
    x = cp.Variable(q.size)
    cons = []
    if "C" in d:
        C = np.array(d["C"], float)
        lo, hi = np.array(d.get("l", [-np.inf] * len(C)), float), np.array(d.get("u", [np.inf] * len(C)), float)
        cons += [C[i] @ x >= lo[i] for i in range(len(C)) if np.isfinite(lo[i])]
        cons += [C[i] @ x <= hi[i] for i in range(len(C)) if np.isfinite(hi[i])]
    for key, op in (("lb", lambda a, b: a >= b), ("ub", lambda a, b: a <= b)):
        if key in d:
            b = np.array(d[key], float)
            cons += [op(x[i], b[i]) for i in range(b.size) if np.isfinite(b[i])]
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(x, cp.psd_wrap(P)) + q @ x + d.get("r", 0.0)), cons)
    prob.solve(solver=cp.CLARABEL)
    assert prob.value == pytest.approx(spec.expected["objective"], rel=C_FACTOR * HIGH.rtol, abs=C_FACTOR * HIGH.atol)
    if "x" in spec.expected:
        np.testing.assert_allclose(x.value, spec.expected["x"], rtol=MID.rtol, atol=MID.atol)


def test_every_problem_file_loads_and_documents_its_kind():
    files = sorted(PROBLEMS.rglob("*.toml"))
    assert len(files) >= 30
    kinds = {load_problem(f).kind for f in files}
    assert {"lqg", "lq_qp", "message_passing", "kinematic_process", "pseudo_dynamic_process", "dynamic_process",
            "qp", "quadratic_loss", "ridge", "motion_rate", "regularized_ik", "multitask_ik", "prioritized_ik",
            "hierarchical", "eps_limit", "operational_space"} <= kinds
    assert all(re.match(r"kind = ", f.read_text()) for f in files)


# ---------------------------------------------------------------- section 3
IK_FILES = sorted((PROBLEMS / "ik").glob("*.toml"))


@pytest.mark.parametrize("path", IK_FILES, ids=[f.stem for f in IK_FILES])
def test_section3_closed_forms_against_numpy(path):
    """Each section-3 case's closed form agrees with the dense numpy solve written in kinds_ik (its cross-check)."""
    case = build_case(load_problem(path))
    if case.cross_check is not None:
        assert case.cross_check <= C_FACTOR * HIGH.rtol, case.closed_form
    prog = case.program
    if case.reference and not prog.has_inequalities and "runner" not in case.extras:
        x = _dense_kkt(prog) if prog.m else np.linalg.lstsq(prog.P.toarray(), -prog.q, rcond=None)[0]
        for name, ref in case.reference.items():
            np.testing.assert_allclose(x[prog.variables[name]], ref, rtol=MID.rtol, atol=MID.atol)


def test_section3_prioritized_reference_is_lexicographic():
    """The prioritised stack's first task is met exactly and the second as well as the first allows (by lstsq)."""
    from qpcontrol.problem_files.kinds_process import make_robot

    case = build_case(load_problem(PROBLEMS / "ik" / "prioritized_overdetermined.toml"))
    dq = case.reference["dq"]
    J = make_robot("planar3").evaluate("jacobian", np.array([0.3, 0.6, 0.9]))
    np.testing.assert_allclose(J @ dq, [0.1, -0.2], rtol=HIGH.rtol, atol=HIGH.atol)
    # among solutions of task 1, dq minimises |dq - ydot_2|: dq = dq1 + N z with z by least squares
    N = np.eye(3) - np.linalg.pinv(J) @ J
    dq1 = np.linalg.pinv(J) @ np.array([0.1, -0.2])
    z = np.linalg.lstsq(N, np.array([0.3, -0.1, 0.2]) - dq1, rcond=None)[0]
    np.testing.assert_allclose(dq, dq1 + N @ z, rtol=HIGH.rtol, atol=HIGH.atol)


@pytest.mark.parametrize("eq", [0, 97, 1000])
def test_seed_equation_outside_the_notes_is_refused(eq):
    """The notes number their equations (1)..(96); seed_equations = [1000] used to be accepted."""
    with pytest.raises(ProblemFileError, match=rf"f\.toml: seed_equations\[1\]: must be an equation number of the "
                                               rf"seed notes, 1\.\.96; got {eq}"):
        load_text(f"seed_equations = [17, {eq}]\n" + LQG, "f.toml")


def test_non_utf8_file_says_so(tmp_path):
    f = tmp_path / "latin1.toml"
    f.write_bytes(('description = "Sch\xf6n"\n' + LQG).encode("latin-1"))
    before = f.read_bytes()
    with pytest.raises(ProblemFileError, match=r"latin1\.toml: cannot read the file: it is not UTF-8 text"):
        load_problem(f)
    assert f.read_bytes() == before


def test_a_folder_given_as_a_file_is_a_problem_file_error(tmp_path):
    with pytest.raises(ProblemFileError, match=r"cannot read the file: Is a directory"):
        load_problem(tmp_path)


QP2 = 'kind = "qp"\n[data]\nP = [[1.0, 0.0], [0.0, 1.0]]\nq = [0.0, 0.0]\n'
IK3 = ('kind = "regularized_ik"\n[data]\nrobot = "planar3"\nq = [0.3, 0.6, 0.9]\nydot = [0.1, -0.2]\nW = 1.0\n'
       'C = 0.01\n')
OSC2 = 'kind = "operational_space"\n[data]\nrobot = "planar2"\nyddot = [0.5, -0.5]\n'


@pytest.mark.parametrize("text, pattern", [
    (QP2 + "lb = [inf, 0.0]\n", r"data\.lb\[0\]: is \+inf: a lower side may be -inf"),
    (QP2 + "ub = [1.0, -inf]\n", r"data\.ub\[1\]: is -inf: an? upper side may be \+inf"),
    (QP2 + "lb = [0.0, 2.0]\nub = [1.0, 1.0]\n", r"data\.lb\[1\]: 2 exceeds data\.ub\[1\] = 1"),
    (QP2 + "C = [[1.0, 1.0]]\nl = [2.0]\nu = [1.0]\n", r"data\.l\[0\]: 2 exceeds data\.u\[0\] = 1"),
    (IK3 + "[data.limits]\ndq_min = [1.0, 1.0, 1.0]\ndq_max = [0.0, 0.0, 0.0]\n",
     r"data\.limits\.dq_min\[0\]: 1 exceeds data\.limits\.dq_max\[0\] = 0 .*3 such entries"),
    (IK3 + "[data.limits]\ndq_min = [inf, -1.0, -1.0]\n", r"data\.limits\.dq_min\[0\]: is \+inf"),
    (IK3 + "[data.limits]\nq_min = [0.0, 0.0, 0.0]\nq_max = [1.0, -1.0, 1.0]\n",
     r"data\.limits\.q_min\[1\]: 0 exceeds data\.limits\.q_max\[1\] = -1"),
    (OSC2 + "q = [0.4, 1.2]\nu_min = [1.0, 1.0]\nu_max = [0.0, 0.0]\n", r"data\.u_min\[0\]: 1 exceeds data\.u_max\[0\] = 0"),
    (OSC2 + "q = [0.4, 0.0]\n", r"data\.q: is a singular configuration of robot 'planar2' .* rank 1 < 2"),
])
def test_values_no_point_satisfies_are_refused_at_load_naming_the_key(text, pattern):
    """Each used to pass the loader and fail only when a worker built the problem, without the key path."""
    with pytest.raises(ProblemFileError, match=r"^bad\.toml: " + pattern):
        load_text(text, "bad.toml")


def test_lq_limits_in_the_wrong_order_are_refused_at_load():
    text = LQG + "[data.limits]\nu_min = [1.0]\nu_max = [0.0]\n"
    with pytest.raises(ProblemFileError, match=r"^bad\.toml: data\.limits\.u_min\[0\]: 1 exceeds data\.limits\.u_max"):
        load_text(text.replace('kind = "lqg"', 'kind = "constrained_lq"').replace("R = [[1.0, 0.0], [0.0, 0.1]]",
                  "R = 1.0"), "bad.toml")


RIDGE = 'kind = "ridge"\n[data]\ny = [1.0, 0.5]\nlam = 0.1\n'


@pytest.mark.parametrize("text, pattern", [
    (IK3 + "[expected]\nx = [100.0, 100.0, 100.0]\n", r"expected\.x: a 'regularized_ik' problem is compared with its "
     r"closed form, so a literal x would never be checked"),  # x = 100 still 'agreed'
    (IK3 + "J = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]\n", r"data\.robot: is not used: data\.J is the task Jacobian"),
    (RIDGE + "X = [[1.0, 0.0], [0.5, 1.0]]\nrandom = {seed = 1}\n", r"data\.X: given both here and by data\.random"),
    ('kind = "multitask_ik"\n[data]\nrobot = "planar3"\nq = [0.3, 0.6, 0.9]\nW = 1.0\n[[data.tasks]]\nJ = [[1.0, 0.0, 0.0]]\n'
     'ydot = [0.1]\nC = 0.01\n', r"data\.robot: is not used: every task gives its own J"),
])
def test_a_key_that_cannot_apply_is_an_error_naming_it(text, pattern):
    """Each was silently ignored: the literal x never compared, robot/q dropped for J, random dropped for X."""
    with pytest.raises(ProblemFileError, match=r"^bad\.toml: " + pattern):
        load_text(text, "bad.toml")


def test_a_qp_file_still_checks_its_literal_x_and_a_robot_used_for_limits_is_kept():
    spec = load_text(QP2 + "[expected]\nx = [0.0, 0.0]\n", "ok.toml")
    np.testing.assert_array_equal(spec.expected["x"], [0.0, 0.0])
    spec = load_text(IK3.replace('robot = "planar3"', 'robot = "panda"').replace("q = [0.3, 0.6, 0.9]",
                     "q = [0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.7]") + "J = [[1.0, 0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0, 0]]\n"
                     "[data.limits]\nrobot = true\n", "ok.toml")
    assert spec.kind == "regularized_ik"


def test_a_data_file_that_is_not_an_npz_archive_is_named_without_suggesting_pickles(tmp_path):
    """numpy's message ('... you can load it unsafely using the allow_pickle= keyword') nudged users to unpickle."""
    (tmp_path / "junk.npz").write_bytes(b"not an archive at all\n")
    (tmp_path / "p.toml").write_text('kind = "qp"\n[data]\nfile = "junk.npz"\n')
    with pytest.raises(ProblemFileError, match=r"p\.toml: data\.file: 'junk\.npz' is not an \.npz archive") as info:
        load_problem(tmp_path / "p.toml")
    assert "pickle=" not in str(info.value)

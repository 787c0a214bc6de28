"""The Panda model against Pinocchio (on example-robot-data's panda.urdf and on a URDF written from our
parameters), against the URDF's numbers and <limit> tags, and against finite differences and energy identities."""

from __future__ import annotations

import importlib.metadata
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

import qpcontrol
from qpcontrol.exceptions import DimensionError, InputError, QPControlError
from qpcontrol.models import Panda
from qpcontrol.models import panda_parameters as P
from qpcontrol.tolerances import EXACT

N_CONFIGS = 20
ERD_PANDA = "cmeel.prefix/share/example-robot-data/robots/panda_description/urdf/panda.urdf"


def _close(actual, desired, err_msg=""):
    np.testing.assert_allclose(actual, desired, rtol=EXACT.rtol, atol=EXACT.atol, err_msg=err_msg)


def _erd_urdf() -> Path:
    """The panda.urdf of the example-robot-data wheel (dev extra); skip with the install command otherwise."""
    try:
        path = Path(str(importlib.metadata.distribution("example-robot-data").locate_file(ERD_PANDA)))
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed (it is in the dev extra: pip install -e '.[dev]')")
    if not path.is_file():
        pytest.skip(f"example-robot-data is installed but has no {ERD_PANDA}")
    return path


@pytest.fixture(scope="module")
def pin():
    return pytest.importorskip("pinocchio", reason="Pinocchio is in the dev extra: pip install -e '.[dev]'")


@pytest.fixture(scope="module")
def panda() -> Panda:
    return Panda()


def _configurations(rng, robot, k=N_CONFIGS):
    """``k`` joint positions uniform within the limits, speeds uniform within +-dq_max, and the neutral posture."""
    qs = [robot.q_neutral] + [rng.uniform(robot.q_min, robot.q_max) for _ in range(k - 1)]
    return [(q, rng.uniform(-robot.dq_max, robot.dq_max)) for q in qs]


# --- Pinocchio models --------------------------------------------------------------------------------------------

def _fmt(v):
    return " ".join(repr(float(x)) for x in v)


def _inertial(b):
    ixx, ixy, ixz, iyy, iyz, izz = b.inertia
    return (f'<inertial><origin xyz="{_fmt(b.com)}" rpy="0 0 0"/><mass value="{b.mass!r}"/>'
            f'<inertia ixx="{ixx!r}" ixy="{ixy!r}" ixz="{ixz!r}" iyy="{iyy!r}" iyz="{iyz!r}" izz="{izz!r}"/>'
            '</inertial>')


def _fixed(name, parent, child, xyz, rpy=(0.0, 0.0, 0.0)):
    return (f'<joint name="{name}" type="fixed"><origin xyz="{_fmt(xyz)}" rpy="{_fmt(rpy)}"/>'
            f'<parent link="{parent}"/><child link="{child}"/></joint>')


def _written_urdf(hand: bool) -> str:
    """A URDF written from the package's parameters: the test of the recursions, independent of the wheel."""
    parts = ['<robot name="panda">', '<link name="panda_link0"/>']
    for i, (j, b) in enumerate(zip(P.ARM_JOINTS, P.ARM_LINKS), start=1):
        parts.append(f'<link name="{b.name}">{_inertial(b)}</link>')
        parts.append(f'<joint name="{j.name}" type="revolute"><origin xyz="{_fmt(j.xyz)}" rpy="{_fmt(j.rpy)}"/>'
                     f'<parent link="panda_link{i - 1}"/><child link="{b.name}"/><axis xyz="{_fmt(j.axis)}"/>'
                     f'<limit lower="{j.lower!r}" upper="{j.upper!r}" velocity="{j.velocity!r}" effort="{j.effort!r}"/>'
                     '</joint>')
    parts += ['<link name="panda_link8"/>', _fixed("panda_joint8", "panda_link7", "panda_link8", P.FLANGE_XYZ)]
    if hand:
        parts += [f'<link name="panda_hand">{_inertial(P.HAND)}</link>',
                  _fixed("panda_hand_joint", "panda_link8", "panda_hand", (0.0, 0.0, 0.0), P.HAND_RPY)]
        for f in P.FINGERS:
            parts += [f'<link name="{f.name}">{_inertial(f)}</link>',
                      _fixed(f"{f.name}_joint", "panda_hand", f.name, P.FINGER_XYZ)]
    parts.append("</robot>")
    return "\n".join(parts)


def _pin_erd(pin):
    """example-robot-data's panda.urdf with the two prismatic finger joints locked closed (q = 0)."""
    full = pin.buildModelFromUrdf(str(_erd_urdf()))
    assert full.nq == 9
    fingers = [full.getJointId(f"panda_finger_joint{k}") for k in (1, 2)]
    return pin.buildReducedModel(full, fingers, np.zeros(full.nq))


def _pin_values(pin, model, q, qd):
    data = model.createData()
    fid = model.getFrameId("panda_link8")
    pin.framesForwardKinematics(model, data, q)
    T = data.oMf[fid].homogeneous.copy()
    J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
    pin.computeJointJacobiansTimeVariation(model, data, q, qd)
    pin.updateFramePlacements(model, data)
    Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    M = np.triu(pin.crba(model, data, q))  # Pinocchio fills the upper triangle
    M = M + np.triu(M, 1).T
    nle = pin.nonLinearEffects(model, data, q, qd)  # C qd + g
    return {"pose": T, "fk": T[:3, 3], "jacobian": J, "jacobian_dot": Jdot, "mass_matrix": M, "bias": -nle}


def _compare_with_pinocchio(pin, robot, model, rng):
    assert model.nq == robot.n == 7
    for q, qd in _configurations(rng, robot):
        want = _pin_values(pin, model, q, qd)
        for name, value in want.items():
            args = (q, qd) if name in ("jacobian_dot", "bias") else (q,)
            _close(robot.evaluate(name, *args), value, err_msg=f"{name} at q={q.tolist()}")


def test_against_pinocchio_on_example_robot_data_urdf(pin, panda, rng):
    """fk, pose, J, Jdot, M and F at 20 configurations against Pinocchio on the published URDF, hand on."""
    _compare_with_pinocchio(pin, panda, _pin_erd(pin), rng)


@pytest.mark.parametrize("hand, gravity", [(True, 9.81), (False, 9.81), (False, 1.62)], ids=["hand", "bare", "moon"])
def test_against_pinocchio_on_written_urdf(pin, rng, hand, gravity):
    model = pin.buildModelFromXML(_written_urdf(hand))
    model.gravity.linear = np.array([0.0, 0.0, -gravity])
    _compare_with_pinocchio(pin, Panda(hand=hand, gravity=gravity), model, rng)


def test_end_effector_is_the_flange_link8_not_the_hand(pin, panda, rng):
    """fk/pose are panda_link8 (0.107 m beyond joint 7's frame along its z); the hand frame is turned by -pi/4."""
    model = _pin_erd(pin)
    data = model.createData()
    q = rng.uniform(panda.q_min, panda.q_max)
    pin.framesForwardKinematics(model, data, q)
    link7 = data.oMf[model.getFrameId("panda_link7")].homogeneous
    hand = data.oMf[model.getFrameId("panda_hand")].homogeneous
    T = panda.evaluate("pose", q)
    _close(T[:3, :3], link7[:3, :3])
    _close(T[:3, 3], link7[:3, 3] + 0.107 * link7[:3, 2])
    c, s = np.cos(-np.pi / 4), np.sin(-np.pi / 4)
    _close(hand[:3, :3], T[:3, :3] @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))
    _close(panda.evaluate("fk", q), T[:3, 3])
    np.testing.assert_array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


# --- the published numbers ----------------------------------------------------------------------------------------

def _floats(text):
    return tuple(float(x) for x in text.split())


def test_parameters_and_limits_equal_example_robot_data_urdf(panda):
    """Every joint origin, axis, <limit> tag and inertial of the package equals the wheel's panda.urdf."""
    root = ET.parse(_erd_urdf()).getroot()
    joints = {j.get("name"): j for j in root.iter("joint")}
    links = {lk.get("name"): lk for lk in root.iter("link")}

    def inertial(name):
        el = links[name].find("inertial")
        assert _floats(el.find("origin").get("rpy")) == (0.0, 0.0, 0.0)
        t = el.find("inertia")
        return (float(el.find("mass").get("value")), _floats(el.find("origin").get("xyz")),
                tuple(float(t.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")))

    revolute = [j for j in root.iter("joint") if j.get("type") == "revolute"]
    assert [j.get("name") for j in revolute] == [j.name for j in P.ARM_JOINTS]
    for i, (j, el) in enumerate(zip(P.ARM_JOINTS, revolute)):
        assert el.find("parent").get("link") == f"panda_link{i}" and el.find("child").get("link") == P.ARM_LINKS[i].name
        assert _floats(el.find("origin").get("xyz")) == j.xyz and _floats(el.find("origin").get("rpy")) == j.rpy
        assert _floats(el.find("axis").get("xyz")) == j.axis
        lim = el.find("limit")
        assert (panda.q_min[i], panda.q_max[i]) == (float(lim.get("lower")), float(lim.get("upper")))
        assert panda.dq_max[i] == float(lim.get("velocity")) and panda.tau_max[i] == float(lim.get("effort"))
    for b in P.ARM_LINKS + (P.HAND,) + P.FINGERS:
        assert inertial(b.name) == (b.mass, b.com, b.inertia), b.name
    flange, hand = joints["panda_joint8"], joints["panda_hand_joint"]
    assert flange.get("type") == hand.get("type") == "fixed"
    assert _floats(flange.find("origin").get("xyz")) == P.FLANGE_XYZ
    assert _floats(flange.find("origin").get("rpy")) == (0.0, 0.0, 0.0)
    assert _floats(hand.find("origin").get("xyz")) == (0.0, 0.0, 0.0)
    assert _floats(hand.find("origin").get("rpy")) == P.HAND_RPY
    for k, f in zip((1, 2), P.FINGERS):
        el = joints[f"panda_finger_joint{k}"]
        assert el.get("type") == "prismatic" and el.find("child").get("link") == f.name
        assert _floats(el.find("origin").get("xyz")) == P.FINGER_XYZ
        assert _floats(el.find("origin").get("rpy")) == (0.0, 0.0, 0.0)
        assert float(el.find("limit").get("lower")) == 0.0  # "closed" (q = 0) is a position the fingers can hold
    assert inertial("panda_link8")[0] == 0.0  # the flange link is massless


def test_limits_are_read_only_vectors_and_neutral_is_inside(panda):
    for name in ("q_min", "q_max", "dq_max", "tau_max", "q_neutral"):
        arr = getattr(panda, name)
        assert arr.shape == (7,) and arr.dtype == np.float64
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 0.0
    assert np.all(panda.q_min < panda.q_neutral) and np.all(panda.q_neutral < panda.q_max)
    assert np.all(panda.dq_max > 0) and np.all(panda.tau_max > 0)
    J = panda.evaluate("jacobian", panda.q_neutral)
    assert np.linalg.matrix_rank(J) == 6  # away from singularities


# --- independent identities: finite differences, definiteness, energy ---------------------------------------------

def _d(f, x, v, h=2e-3):
    """Sixth-order central difference of ``f`` at ``x`` along ``v`` (error ~1e-13 here)."""
    c = ((1, 45.0), (2, -9.0), (3, 1.0))
    return sum(w * (f(x + k * h * v) - f(x - k * h * v)) for k, w in c) / (60 * h)


def test_jacobian_against_finite_differences(panda, rng):
    """Linear rows: d fk / dq; angular rows: the axial vector of (dR/dq_i) R^T."""
    for q, _ in _configurations(rng, panda, 5):
        J = panda.evaluate("jacobian", q)
        R = panda.evaluate("pose", q)[:3, :3]
        for i, e in enumerate(np.eye(7)):
            _close(J[:3, i], _d(lambda x: panda.evaluate("fk", x), q, e))
            W = _d(lambda x: panda.evaluate("pose", x)[:3, :3], q, e) @ R.T
            _close(W, -W.T)
            _close(J[3:, i], [W[2, 1], W[0, 2], W[1, 0]])


def test_jacobian_dot_against_finite_differences(panda, rng):
    for q, qd in _configurations(rng, panda, 5):
        _close(panda.evaluate("jacobian_dot", q, qd), _d(lambda x: panda.evaluate("jacobian", x), q, qd))


def test_mass_matrix_symmetric_positive_definite(panda, rng):
    for q, _ in _configurations(rng, panda):
        M = panda.evaluate("mass_matrix", q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M)[0] > 0
        np.linalg.cholesky(M)


def test_power_balance_mdot_minus_2c_is_skew(panda, rng):
    r"""With F(q, qd) = -(C qd + g): qd'(C qd) = 1/2 qd' Mdot qd (Mdot - 2C skew), Mdot by finite differences."""
    for q, qd in _configurations(rng, panda):
        Cqd = -(panda.evaluate("bias", q, qd) - panda.evaluate("bias", q, np.zeros(7)))
        Mdot = _d(lambda x: panda.evaluate("mass_matrix", x), q, qd)
        _close(qd @ Cqd, 0.5 * qd @ Mdot @ qd)


def test_gravity_is_the_gradient_of_the_potential_energy(pin, panda, rng):
    """F(q, 0) = -g(q) = -dU/dq, U from Pinocchio's potential energy, differentiated by finite differences."""
    model = _pin_erd(pin)
    data = model.createData()

    def U(x):
        return np.array(pin.computePotentialEnergy(model, data, x))

    for q, _ in _configurations(rng, panda, 5):
        grad = np.array([_d(U, q, e) for e in np.eye(7)])
        _close(panda.evaluate("bias", q, np.zeros(7)), -grad)


def test_hand_is_rigid_payload(panda, rng):
    """Kinematics do not depend on the hand; the dynamics do (0.76 kg on the flange)."""
    bare = Panda(hand=False)
    q, qd = _configurations(rng, panda, 2)[1]
    for name in ("fk", "pose", "jacobian"):
        np.testing.assert_array_equal(bare.evaluate(name, q), panda.evaluate(name, q))
    assert np.abs(bare.evaluate("mass_matrix", q) - panda.evaluate("mass_matrix", q)).max() > 1e-3
    assert np.abs(bare.evaluate("bias", q, qd) - panda.evaluate("bias", q, qd)).max() > 1e-1


def test_buffer_call_equals_ordinary_call(panda, rng):
    """Dense outputs: ``Function.buffer()`` on preallocated arrays gives the ordinary call's values exactly."""
    q, qd = _configurations(rng, panda, 2)[1]
    for name in panda.FUNCTIONS:
        f = getattr(panda, name)
        args = [np.ascontiguousarray(a) for a in ((q, qd) if f.n_in() == 2 else (q,))]
        out = np.zeros(f.size_out(0)[0] * f.size_out(0)[1])
        fb, run = f.buffer()
        for i, a in enumerate(args):
            fb.set_arg(i, memoryview(a))
        fb.set_res(0, memoryview(out))
        run()
        want = panda.evaluate(name, *args)
        np.testing.assert_array_equal(out.reshape(f.size_out(0), order="F").squeeze(), want.squeeze())


# --- public names and bad input -----------------------------------------------------------------------------------

def test_public_names(panda):
    assert qpcontrol.Panda is Panda and "Panda" in qpcontrol.__all__
    assert panda.n == panda.dof == 7
    assert Panda() == panda and Panda(hand=False) != panda
    assert set(panda.FUNCTIONS) == {"fk", "pose", "jacobian", "jacobian_dot", "mass_matrix", "bias"}


@pytest.mark.parametrize("name, args, exc, pattern", [
    ("fk", ("q6",), DimensionError, r"`q` must have shape \(7,\); got shape \(6,\)"),
    ("jacobian", ("q8",), DimensionError, r"`q` must have shape \(7,\); got shape \(8,\)"),
    ("bias", ("q", "q6"), DimensionError, r"`qd` must have shape \(7,\); got shape \(6,\)"),
    ("jacobian_dot", ("q", "qmat"), DimensionError, r"`qd` must be a vector"),
    ("mass_matrix", ("qnan",), InputError, r"`q\[3\]` is NaN"),
    ("bias", ("q",), InputError, r"`bias` takes 2 inputs \(q, qd\); got 1"),
    ("coriolis", ("q",), InputError, r"`name` must be one of \['fk', 'pose'"),
], ids=["short-q", "long-q", "short-qd", "matrix-qd", "nan", "arity", "unknown"])
def test_bad_input_is_rejected_and_unchanged(panda, name, args, exc, pattern):
    values = {"q": np.linspace(0.1, 0.7, 7), "q6": np.ones(6), "q8": np.ones(8), "qmat": np.ones((7, 2)),
              "qnan": np.array([0.0, 0.1, 0.2, np.nan, 0.4, 0.5, 0.6])}
    inputs = [values[a] for a in args]
    copies = [a.copy() for a in inputs]
    with pytest.raises(exc, match=pattern):
        panda.evaluate(name, *inputs)
    for a, c in zip(inputs, copies):
        np.testing.assert_array_equal(a, c)


@pytest.mark.parametrize("kwargs, exc, pattern", [
    ({"gravity": float("nan")}, InputError, r"`gravity` is NaN"),
    ({"gravity": [9.81, 0.0]}, DimensionError, r"`gravity` must be a scalar"),
    ({"gravity": -9.81}, InputError, r"`gravity` must be a magnitude >= 0.*got -9\.81"),
    ({"gravity": float("inf")}, InputError, r"`gravity` is infinite"),
    ({"gravity": "9.81"}, InputError, r"`gravity` must be real numeric data; got dtype <U4"),
    ({"hand": "yes"}, InputError, r"`hand` must be a bool; got 'yes'"),
])
def test_bad_construction(kwargs, exc, pattern):
    before = {k: list(v) if isinstance(v, list) else v for k, v in kwargs.items()}
    with pytest.raises(exc, match=pattern) as info:
        Panda(**kwargs)
    assert isinstance(info.value, QPControlError)
    assert kwargs == before  # NaN compares equal here by identity (the same float object)

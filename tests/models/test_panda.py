"""The Panda model against Pinocchio (on example-robot-data's panda.urdf and on a URDF written from our
parameters), against the URDF's numbers and <limit> tags, and against finite differences and energy identities."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import qpcontrol
from qpcontrol.exceptions import DimensionError, InputError, QPControlError
from qpcontrol.models import Panda, describe_chain, from_urdf
from qpcontrol.models import panda_parameters as P
from qpcontrol.models.urdf_xml import parse_urdf
from qpcontrol.tolerances import EXACT, ROUNDOFF

from .pinocchio_reference import erd_file, pin_chain, pin_values
from .urdf_writer import write_urdf

N_CONFIGS = 20
ERD_PANDA = "panda_description/urdf/panda.urdf"
ARM = tuple(f"panda_joint{i}" for i in range(1, 8))
#: the Panda's outputs at bf54039, before it became an instance of from_urdf (tests/models/data/capture_panda.py)
CAPTURED = Path(__file__).parent / "data" / "panda_bf54039.npz"


def _close(actual, desired, err_msg=""):
    np.testing.assert_allclose(actual, desired, rtol=EXACT.rtol, atol=EXACT.atol, err_msg=err_msg)


def _erd_urdf() -> Path:
    return erd_file(ERD_PANDA)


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

def _compare_with_pinocchio(pin, robot, model, rng):
    assert model.nq == robot.n == 7
    for q, qd in _configurations(rng, robot):
        want = pin_values(pin, model, "panda_link8", q, qd)
        for name, value in want.items():
            if name == "jdot_qd":
                _close(robot.evaluate("jacobian_dot", q, qd) @ qd, value, err_msg=f"Jdot qd at q={q.tolist()}")
                continue
            args = (q, qd) if name in ("jacobian_dot", "bias") else (q,)
            _close(robot.evaluate(name, *args), value, err_msg=f"{name} at q={q.tolist()}")


def _pin_erd(pin):
    """example-robot-data's panda.urdf with the two prismatic finger joints locked closed (q = 0)."""
    return pin_chain(pin, _erd_urdf(), ARM)


def test_against_pinocchio_on_example_robot_data_urdf(pin, panda, rng):
    """fk, pose, J, Jdot, Jdot qd, M and F at 20 configurations against Pinocchio on the published URDF, hand on."""
    _compare_with_pinocchio(pin, panda, _pin_erd(pin), rng)


@pytest.mark.parametrize("hand, gravity", [(True, 9.81), (False, 9.81), (False, 1.62)], ids=["hand", "bare", "moon"])
def test_against_pinocchio_on_written_urdf(pin, rng, hand, gravity):
    """The shipped tree written out as a URDF and read by Pinocchio (independent of the wheel's file)."""
    tree = P.PANDA if hand else P.PANDA.without(set(P.HAND_LINKS))
    model = pin_chain(pin, write_urdf(tree), ARM, xml=True, gravity=gravity)
    _compare_with_pinocchio(pin, Panda(hand=hand, gravity=gravity), model, rng)


@pytest.mark.parametrize("tag, kwargs", [("hand", {}), ("bare", {"hand": False}),
                                         ("moon", {"hand": False, "gravity": 1.62})])
def test_same_numbers_as_the_panda_of_bf54039(tag, kwargs):
    """Every output at the 20 captured states equals the hand-built model of bf54039 (kinematics bit for bit,
    dynamics to round-off: the bodies are lumped in another order)."""
    ref = np.load(CAPTURED)
    robot = Panda(**kwargs)
    for name in robot.FUNCTIONS:
        two = name in ("jacobian_dot", "bias")
        got = np.stack([robot.evaluate(name, q, qd) if two else robot.evaluate(name, q)
                        for q, qd in zip(ref["q"], ref["qd"])])
        want = ref[f"{tag}/{name}"]
        scale = max(1.0, float(np.abs(want).max()))
        np.testing.assert_allclose(got, want, rtol=ROUNDOFF.rtol, atol=ROUNDOFF.atol * scale, err_msg=name)


def test_panda_is_from_urdf_of_the_published_file(panda, rng):
    """Panda() and from_urdf(panda.urdf, tip="panda_link8") are the same model: equal descriptions, equal outputs."""
    arm = from_urdf(_erd_urdf(), tip="panda_link8")
    assert arm.description == panda.description
    for q, qd in _configurations(rng, panda, 3):
        for name in panda.FUNCTIONS:
            args = (q, qd) if name in ("jacobian_dot", "bias") else (q,)
            np.testing.assert_array_equal(arm.evaluate(name, *args), panda.evaluate(name, *args))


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

def test_shipped_tree_equals_example_robot_data_urdf():
    """Every link, inertial, joint origin, axis and <limit> tag of the shipped tree equals the wheel's panda.urdf."""
    assert parse_urdf(_erd_urdf().read_text()) == P.PANDA


def test_limits_are_the_urdf_limit_tags(panda):
    for i, name in enumerate(ARM):
        j = P.PANDA.joint(name)
        assert (panda.q_min[i], panda.q_max[i], panda.dq_max[i], panda.tau_max[i]) == (j.lower, j.upper, j.velocity,
                                                                                       j.effort)
    assert panda.joint_names == ARM and panda.joint_types == ("revolute",) * 7
    assert describe_chain(P.PANDA, "panda_link0", "panda_link8").held == ("panda_finger_joint1", "panda_finger_joint2")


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


def test_written_urdf_round_trip():
    """The test's URDF writer and the package's reader are inverse: the shipped tree comes back equal."""
    assert parse_urdf(write_urdf(P.PANDA)) == P.PANDA
    assert parse_urdf(write_urdf(P.PANDA.without(set(P.HAND_LINKS)))) == P.PANDA.without(set(P.HAND_LINKS))

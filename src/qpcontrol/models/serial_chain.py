r"""Kinematics and dynamics of a serial chain of revolute and prismatic joints, as CasADi ``SX`` expressions.

A chain of :math:`n` joints is given by constant data: joint :math:`i` sits at the homogeneous
transform :math:`X_i` (rotation :math:`E_i`, translation :math:`p_i`) in the frame of link
:math:`i-1` (link 0 is the fixed base) and moves link :math:`i` along the unit axis :math:`a_i`
(in link :math:`i`'s frame).  A revolute joint turns it, so link :math:`i`'s frame in link
:math:`i-1`'s is :math:`R_i = E_i\,\mathrm{Rot}(a_i, q_i)` at :math:`t_i = p_i`; a prismatic joint
slides it, :math:`R_i = E_i` at :math:`t_i = p_i + q_i E_i a_i` (the URDF's conventions: the
joint's motion follows its origin).  Link :math:`i` has mass :math:`m_i`,
centre of mass :math:`c_i` and inertia :math:`I_i` about :math:`c_i` (both in link :math:`i`'s
axes); bodies rigidly attached to a link are merged into it by :func:`lump_bodies`.

* Forward kinematics: the chained transforms :math:`T_i = T_{i-1} (R_i, t_i)`.
* The geometric Jacobian of a point :math:`x(q)` of the last link, base frame, linear rows first:
  :math:`J = [\partial x/\partial q;\; z_1 \cdots z_n]` with :math:`z_i = {}^0R_i a_i` the axis of a
  revolute joint in the base frame and :math:`z_i = 0` for a prismatic one (automatic
  differentiation for the linear rows).
* Inverse dynamics :math:`\tau = M(q)\ddot q + C(q,\dot q)\dot q + g(q)` by the recursive
  Newton--Euler algorithm in link frames (outward: angular velocity and acceleration, linear
  acceleration of each frame origin with the base accelerating at :math:`-g` so that gravity comes
  out of the same recursion; inward: force and moment balance).
  A prismatic joint adds :math:`2\omega\times a_i\dot q_i + a_i\ddot q_i` to its frame's
  acceleration and transmits the force along its axis, :math:`\tau_i = a_i^\top f_i`.
* The mass matrix by the composite-rigid-body algorithm: composite mass, first moment and inertia
  about each joint's origin, accumulated inward; column :math:`i` is the momentum of the composite
  body :math:`i..n` moved at unit rate along joint :math:`i` (turning about :math:`a_i`: linear
  momentum :math:`a_i\times h`, angular :math:`I_O a_i`; sliding along it: :math:`m a_i` and
  :math:`h\times a_i`), carried inward and projected on each joint's axis (its moment for a
  revolute joint, its force for a prismatic one).

Both recursions work in 3-vector operations (:math:`O(n)` for Newton--Euler, :math:`O(n^2)` for the
mass matrix), which keeps the expression graphs small: on the Panda about 1,100 SX instructions each
for :math:`M` and :math:`F`, against about 8,000 for :math:`M` summed over the bodies' Jacobians and
75,000 for :math:`F` differentiated from the Lagrangian (as :class:`~qpcontrol.models.planar_arm.PlanarArm`
does), which evaluate about 10 and 80 times slower (4 µs and 3 µs per call through ``Function.buffer()``
here, against 42 µs and 262 µs).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import casadi as ca
import numpy as np
from numpy.typing import NDArray

__all__ = ["RigidBody", "SerialChain", "rpy_matrix", "skew_matrix", "lump_bodies"]

F64 = NDArray[np.float64]


def rpy_matrix(rpy: Sequence[float]) -> F64:
    r"""The URDF rotation of fixed angles ``(roll, pitch, yaw)``: :math:`R_z(y) R_y(p) R_x(r)`."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return Rz @ Ry @ Rx


def skew_matrix(v: F64) -> F64:
    """The cross-product matrix: ``skew_matrix(v) @ w == np.cross(v, w)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _axis_rotation(axis: F64, angle: ca.SX) -> ca.SX:
    r"""Rodrigues' formula :math:`I + \sin\theta K + (1 - \cos\theta) K^2`, ``K = skew(axis)``."""
    K = skew_matrix(axis)
    return ca.DM(np.eye(3)) + ca.sin(angle) * ca.DM(K) + (1 - ca.cos(angle)) * ca.DM(K @ K)


@dataclass(frozen=True)
class RigidBody:
    """Inertial data of one body in a reference frame.

    Attributes
    ----------
    mass : float
        [kg].
    com : ndarray, shape (3,)
        Centre of mass in the frame [m].
    inertia : ndarray, shape (3, 3)
        Inertia about the centre of mass, in the frame's axes [kg m^2].
    """

    mass: float
    com: F64
    inertia: F64

    def moved(self, rotation: F64, translation: F64) -> RigidBody:
        """The same body expressed in a parent frame in which this frame sits at ``(rotation, translation)``."""
        return RigidBody(self.mass, rotation @ self.com + translation, rotation @ self.inertia @ rotation.T)


def lump_bodies(bodies: Sequence[RigidBody]) -> RigidBody:
    r"""Merge rigidly attached bodies, all given in one frame, into one body in that frame.

    Total mass, mass-weighted centre :math:`c`, and the inertias moved to :math:`c` by the
    parallel-axis theorem, :math:`I = \sum_b I_b + m_b(\lVert d_b\rVert^2 I_3 - d_b d_b^\top)` with
    :math:`d_b = c_b - c`.
    """
    mass = sum(b.mass for b in bodies)
    com = sum((b.mass * b.com for b in bodies), np.zeros(3)) / mass
    inertia = np.zeros((3, 3))
    for b in bodies:
        d = b.com - com
        inertia += b.inertia + b.mass * (d @ d * np.eye(3) - np.outer(d, d))
    return RigidBody(mass, com, inertia)


@dataclass(frozen=True)
class SerialChain:
    """A serial chain of revolute and prismatic joints (module docstring).

    Attributes
    ----------
    rotations, translations : tuple of ndarray, shapes (3, 3) and (3,)
        :math:`E_i, p_i`: joint :math:`i`'s fixed placement in link :math:`i-1`'s frame.
    axes : tuple of ndarray, shape (3,)
        Unit joint axes :math:`a_i` in link :math:`i`'s frame.
    links : tuple of RigidBody
        Link :math:`i`'s inertial data in its own frame (attached bodies already lumped in).
    prismatic : tuple of bool
        Which joints slide along their axis (empty: every joint is revolute).
    """

    rotations: tuple[F64, ...]
    translations: tuple[F64, ...]
    axes: tuple[F64, ...]
    links: tuple[RigidBody, ...]
    prismatic: tuple[bool, ...] = ()

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.axes)

    def slides(self, i: int) -> bool:
        """True if joint ``i`` is prismatic."""
        return bool(self.prismatic) and bool(self.prismatic[i])

    def _local(self, q: ca.SX) -> list[tuple[ca.SX, ca.DM | ca.SX]]:
        """:math:`(R_i, t_i)`: link :math:`i`'s frame in link :math:`i-1`'s (``t_i`` constant for a revolute joint)."""
        out: list[tuple[ca.SX, ca.DM | ca.SX]] = []
        for i, (E, t, a) in enumerate(zip(self.rotations, self.translations, self.axes)):
            if self.slides(i):
                out.append((ca.SX(ca.DM(E)), ca.DM(t) + ca.DM(E @ a) * q[i]))
            else:
                out.append((ca.DM(E) @ _axis_rotation(a, q[i]), ca.DM(t)))
        return out

    def link_frames(self, q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """Base-frame rotation and origin ``(R, p)`` of every link, by chained transforms."""
        R, p = ca.SX.eye(3), ca.SX.zeros(3)
        frames = []
        for Ri, t in self._local(q):
            p = p + R @ t
            R = R @ Ri
            frames.append((R, p))
        return frames

    def joint_axes(self, q: ca.SX) -> ca.SX:
        """The ``(3, n)`` angular rows of the Jacobian: revolute axes :math:`z_i` in the base frame, 0 for sliders."""
        return ca.horzcat(*[ca.SX.zeros(3) if self.slides(i) else R @ ca.DM(a)
                            for i, ((R, _), a) in enumerate(zip(self.link_frames(q), self.axes))])

    def inverse_dynamics(self, q: ca.SX, qd: ca.SX, qdd: ca.SX, gravity: F64) -> ca.SX:
        r"""Joint torques :math:`\tau = M\ddot q + C\dot q + g` by recursive Newton--Euler.

        ``gravity`` is the gravitational acceleration in the base frame (e.g. ``(0, 0, -9.81)``).
        """
        local = self._local(q)
        w = ca.SX.zeros(3)  # angular velocity of the current link, its frame
        wd = ca.SX.zeros(3)  # angular acceleration
        a: ca.SX = ca.SX(ca.DM(-np.asarray(gravity, dtype=float)))  # linear acceleration of the frame origin
        forces, moments = [], []
        for i, ((Ri, t), ax, body) in enumerate(zip(local, self.axes, self.links)):
            ax_dm = ca.DM(ax)
            a = Ri.T @ (a + ca.cross(wd, t) + ca.cross(w, ca.cross(w, t)))
            w_in = Ri.T @ w
            if self.slides(i):  # the frame slides along ax: Coriolis and relative acceleration
                a = a + 2 * ca.cross(w_in, ax_dm * qd[i]) + ax_dm * qdd[i]
                w, wd = w_in, Ri.T @ wd
            else:
                w = w_in + ax_dm * qd[i]
                wd = Ri.T @ wd + ca.cross(w_in, ax_dm * qd[i]) + ax_dm * qdd[i]
            c, Ic = ca.DM(body.com), ca.DM(body.inertia)
            ac = a + ca.cross(wd, c) + ca.cross(w, ca.cross(w, c))
            f = body.mass * ac
            forces.append(f)
            moments.append(Ic @ wd + ca.cross(w, Ic @ w) + ca.cross(c, f))  # about the frame origin
        tau = [ca.SX(0)] * self.n
        f_out, n_out = ca.SX.zeros(3), ca.SX.zeros(3)
        for i in reversed(range(self.n)):
            if i + 1 < self.n:
                Rc, tc = local[i + 1]
                f_child = Rc @ f_out
                n_out = moments[i] + Rc @ n_out + ca.cross(tc, f_child)
                f_out = forces[i] + f_child
            else:
                f_out, n_out = forces[i], moments[i]
            tau[i] = ca.dot(ca.DM(self.axes[i]), f_out if self.slides(i) else n_out)
        return ca.vertcat(*tau)

    def mass_matrix(self, q: ca.SX) -> ca.SX:
        r"""The joint-space mass matrix :math:`M(q)` by the composite-rigid-body algorithm."""
        local = self._local(q)
        n = self.n
        # composite bodies i..n-1 in link i's frame: mass, first moment h = m c, inertia about the origin
        mass = [0.0] * n
        first: list[ca.SX] = [ca.SX.zeros(3)] * n
        inertia: list[ca.SX] = [ca.SX.zeros(3, 3)] * n
        for i in reversed(range(n)):
            body = self.links[i]
            c = body.com
            m_i, h_i = body.mass, ca.SX(ca.DM(body.mass * c))
            I_i = ca.SX(ca.DM(body.inertia + body.mass * (c @ c * np.eye(3) - np.outer(c, c))))
            if i + 1 < n:
                Rc, tc = local[i + 1]
                mc, hc = mass[i + 1], Rc @ first[i + 1]
                S = ca.DM(skew_matrix(self.translations[i + 1])) if isinstance(tc, ca.DM) else ca.skew(tc)
                H = ca.skew(hc)
                m_i = m_i + mc
                h_i = h_i + hc + mc * tc
                I_i = I_i + Rc @ inertia[i + 1] @ Rc.T - mc * (S @ S) - S @ H - H @ S
            mass[i], first[i], inertia[i] = m_i, h_i, I_i
        M = ca.SX.zeros(n, n)
        for i in range(n):
            ax = ca.DM(self.axes[i])
            force: ca.SX
            moment: ca.SX
            if self.slides(i):  # momentum of the composite body sliding at unit rate along ax
                force, moment = ca.SX(mass[i] * ax), ca.cross(first[i], ax)
            else:  # turning at unit rate about ax, about link i's origin
                force, moment = ca.cross(ax, first[i]), inertia[i] @ ax
            M[i, i] = ca.dot(ax, force if self.slides(i) else moment)
            for j in reversed(range(i)):
                Rc, tc_j = local[j + 1]
                force = Rc @ force
                moment = Rc @ moment + ca.cross(tc_j, force)
                M[j, i] = ca.dot(ca.DM(self.axes[j]), force if self.slides(j) else moment)
                M[i, j] = M[j, i]
        return M

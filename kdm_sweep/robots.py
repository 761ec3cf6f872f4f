"""Robot models of SPEC §2: ``mc2e``, ``one_dof`` and ``serial`` (standard DH).

Every model maps the *active* joint vector ``q`` (frozen joints held at their
values) to the pose of its tool point, the points of its instrument/contact line
and its joint-space inertia ``M(q)``. Jacobians come from JAX differentiation of
the forward kinematics (:func:`kdm_sweep.kinematics.geometric_jacobian`), in base
axes at the tool point, then moved with ``T(r)`` and re-expressed (SPEC §1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import jax.numpy as jnp
import numpy as np

from .kinematics import change_frame, change_point, geometric_jacobian, rot_x, rot_y, rot_z

E_X = np.array([1.0, 0.0, 0.0])
E_Y = np.array([0.0, 1.0, 0.0])
E_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Robot:
    """Base class: subclasses define ``joint_names``, ``_tool_pose_full``, ``_line``.

    ``active`` are the joints swept (n of them), ``frozen`` the others' values.
    ``inertia_constant`` (n x n), if given, replaces the body model (the paper's
    linearisation ``M = M(q0)``, §III-B).
    """

    active: tuple[str, ...]
    frozen: tuple[tuple[str, float], ...] = ()
    inertia_constant: Any = None  # numpy (n, n) or None

    joint_names: tuple[str, ...] = field(default=(), init=False)
    joint_types: tuple[str, ...] = field(default=(), init=False)  # "revolute" | "prismatic"

    # ---- joint vector -------------------------------------------------
    @property
    def n(self) -> int:
        return len(self.active)

    def _full_q(self, q):
        base = np.zeros(len(self.joint_names))
        for name, val in self.frozen:
            base[self.joint_names.index(name)] = val
        idx = np.array([self.joint_names.index(a) for a in self.active], dtype=int)
        return jnp.asarray(base, dtype=q.dtype).at[idx].set(q)

    @property
    def active_types(self) -> tuple[str, ...]:
        return tuple(self.joint_types[self.joint_names.index(a)] for a in self.active)

    # ---- kinematics ---------------------------------------------------
    def tool_pose(self, q):
        """(p, R): tool point position and tool-frame orientation in base axes."""
        return self._tool_pose_full(self._full_q(q))

    def line_direction(self, q):
        """Unit vector of the instrument/contact line at ``q``, pointing from the handle
        side to the tip (mc2e: ``u``), base axes."""
        raise NotImplementedError  # pragma: no cover - abstract

    def contact_point(self, q, c):
        """Position of the contact with coordinate ``c`` (SPEC §2, per model)."""
        raise NotImplementedError  # pragma: no cover - abstract

    def expression_point(self, q, point):
        """Position of an expression point: ``"tip"``, ``"fulcrum"`` or a distance from the tip.

        ``{distance_from_tip: d}`` is ``p_tip - d * line_direction`` (towards the handle).
        """
        p, _ = self.tool_pose(q)
        if point == "tip":
            return p
        if point == "fulcrum":
            return self.fulcrum(q)
        return p - float(point) * self.line_direction(q)

    def fulcrum(self, q):
        raise ValueError(f"{type(self).__name__} has no fulcrum")

    def tool_jacobian(self, q):
        """6 x n twist Jacobian at the tool point, base axes, by autodiff of the FK."""
        return geometric_jacobian(self.tool_pose, q)

    def jacobian(self, q, point="tip", frame="base"):
        """``J(q)`` at an expression point with base or tool axes (SPEC §1)."""
        p, R = self.tool_pose(q)
        J = self.tool_jacobian(q)
        if point != "tip":
            J = change_point(J, self.expression_point(q, point) - p)
        if frame == "tool":
            J = change_frame(J, R)
        return J

    # ---- dynamics -----------------------------------------------------
    def inertia(self, q):
        """Joint-space inertia ``M(q)`` (n x n, SPD) of the active joints."""
        if self.inertia_constant is not None:
            return jnp.asarray(self.inertia_constant, dtype=q.dtype)
        return self._inertia_model(q)

    def _inertia_model(self, q):
        raise ValueError(f"{type(self).__name__} has no body model: give robot.inertia.constant")

    def landmarks(self) -> dict[str, Any]:
        """Named contact coordinates (e.g. tip, handle) for plots; values may be axis names."""
        return {}


def _body_inertia(pose_fns, masses, inertias, q):
    """``sum_b m_b Jv_b^T Jv_b + Jw_b^T R_b I_b R_b^T Jw_b`` over bodies."""
    M = 0.0
    for pose_fn, m, I_b in zip(pose_fns, masses, inertias):
        J = geometric_jacobian(pose_fn, q)
        R = pose_fn(q)[1]
        Jv, Jw = J[:3], J[3:]
        I_w = R @ jnp.asarray(I_b, dtype=q.dtype) @ R.T
        M = M + m * Jv.T @ Jv + Jw.T @ I_w @ Jw
    return M


@dataclass(frozen=True)
class MC2E(Robot):
    """The paper's laparoscopic comanipulator (§VII-A), canonical kinematics (SPEC §2).

    Joints ``theta1`` (about x0), ``theta2`` (about ``Rx(theta1) e_y``), ``theta3``
    (spin about the instrument axis ``u = Rx(theta1) Ry(theta2) (-e_z)``) and ``d4``
    (translation along u). Tip ``P = O + d4 u``; tool axes ``Rx(θ1) Ry(θ2) Rx(π) Rz(θ3)``.
    Contact coordinate = distance from the tip towards the handle: ``p(δ) = P - δ u``.
    """

    instrument_length: float = 0.35
    rotor: tuple[float, float, float, float] = (0.9, 0.9, 0.01, 2.5)
    carriage_mass: float = 0.8
    carriage_offset: float = 0.06
    carriage_inertia: tuple[float, float, float] = (2e-3, 2e-3, 1e-3)
    instrument_mass: float = 0.15
    instrument_spin_inertia: float = 1e-6

    def __post_init__(self):
        object.__setattr__(self, "joint_names", ("theta1", "theta2", "theta3", "d4"))
        object.__setattr__(self, "joint_types", ("revolute", "revolute", "revolute", "prismatic"))

    @staticmethod
    def _orient(qf):
        return rot_x(qf[0]) @ rot_y(qf[1])

    def _tool_pose_full(self, qf):
        Rc = self._orient(qf)
        u = Rc @ jnp.asarray(-E_Z, dtype=qf.dtype)
        R = Rc @ rot_x(jnp.asarray(math.pi, dtype=qf.dtype)) @ rot_z(qf[2])
        return qf[3] * u, R

    def line_direction(self, q):
        qf = self._full_q(q)
        return self._orient(qf) @ jnp.asarray(-E_Z, dtype=q.dtype)

    def contact_point(self, q, c):
        p, _ = self.tool_pose(q)
        return p - c * self.line_direction(q)

    def fulcrum(self, q):
        return jnp.zeros(3, dtype=q.dtype)

    def _inertia_full(self, qf):
        L = self.instrument_length
        dt = qf.dtype

        def carriage(x):
            Rc = self._orient(x)
            u = Rc @ jnp.asarray(-E_Z, dtype=dt)
            return -self.carriage_offset * u, Rc

        def instrument(x):
            p, R = self._tool_pose_full(x)
            u = R[:, 2]
            return p - 0.5 * L * u, R

        m_i = self.instrument_mass
        I_inst = np.diag([m_i * L**2 / 12, m_i * L**2 / 12, self.instrument_spin_inertia])
        M = _body_inertia(
            [carriage, instrument],
            [self.carriage_mass, m_i],
            [np.diag(self.carriage_inertia), I_inst],
            qf,
        )
        return M + jnp.diag(jnp.asarray(self.rotor, dtype=dt))

    def _inertia_model(self, q):
        M = self._inertia_full(self._full_q(q))
        idx = np.array([self.joint_names.index(a) for a in self.active], dtype=int)
        return M[jnp.ix_(idx, idx)]

    def landmarks(self):
        return {"tip": 0.0, "fulcrum": "d4", "handle": float(self.instrument_length)}


@dataclass(frozen=True)
class OneDof(Robot):
    """The paper's Fig. 1 robot: one revolute joint ``theta`` about z0 at O.

    Link direction ``d(θ) = (-sin θ, cos θ, 0)``; tool (sensor) point ``O_s = l_s d``;
    contact coordinate = signed distance from O along the link: ``p(c) = c d``.
    """

    sensor_offset: float = 0.3
    inertia_value: float = 2.0

    def __post_init__(self):
        object.__setattr__(self, "joint_names", ("theta",))
        object.__setattr__(self, "joint_types", ("revolute",))

    @staticmethod
    def _d(theta):
        return jnp.stack([-jnp.sin(theta), jnp.cos(theta), jnp.zeros_like(theta)])

    def _tool_pose_full(self, qf):
        return self.sensor_offset * self._d(qf[0]), rot_z(qf[0])

    def line_direction(self, q):
        return self._d(self._full_q(q)[0])  # O -> O_s: a distance from the tip goes back towards O

    def contact_point(self, q, c):
        return c * self._d(self._full_q(q)[0])

    def _inertia_model(self, q):
        return jnp.full((1, 1), self.inertia_value, dtype=q.dtype)

    def landmarks(self):
        return {"pivot": 0.0, "sensor": float(self.sensor_offset)}


@dataclass(frozen=True)
class DHRow:
    """Standard DH row: ``A_i = Rz(θ) Tz(d) Tx(a) Rx(α)``; the joint adds to θ or d."""

    type: str
    a: float = 0.0
    alpha: float = 0.0
    d: float = 0.0
    theta: float = 0.0


@dataclass(frozen=True)
class Link:
    """Rigid body of link i: mass, centre of mass and inertia (about the com) in frame i."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Serial(Robot):
    """A chain of standard DH rows with a tool offset; contact line = tool z axis.

    Contact coordinate = signed distance along the tool z axis from the tool point.
    """

    rows: tuple[DHRow, ...] = ()
    names: tuple[str, ...] = ()
    tool_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tool_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    links: tuple[Link, ...] = ()

    def __post_init__(self):
        names = self.names or tuple(f"q{i + 1}" for i in range(len(self.rows)))
        object.__setattr__(self, "joint_names", tuple(names))
        object.__setattr__(self, "joint_types", tuple(r.type for r in self.rows))

    def _frames(self, qf):
        """Poses (p_i, R_i) of frames 1..N in base axes."""
        dt = qf.dtype
        p = jnp.zeros(3, dtype=dt)
        R = jnp.eye(3, dtype=dt)
        out = []
        for i, row in enumerate(self.rows):
            th = row.theta + (qf[i] if row.type == "revolute" else 0.0)
            d = row.d + (qf[i] if row.type == "prismatic" else 0.0)
            th = jnp.asarray(th, dtype=dt)
            Rz = rot_z(th)
            p = p + R @ (jnp.asarray([0.0, 0.0, 1.0], dtype=dt) * d)
            R = R @ Rz
            p = p + R @ jnp.asarray([row.a, 0.0, 0.0], dtype=dt)
            R = R @ rot_x(jnp.asarray(row.alpha, dtype=dt))
            out.append((p, R))
        return out

    def _tool_pose_full(self, qf):
        p, R = self._frames(qf)[-1]
        dt = qf.dtype
        r, pch, y = (jnp.asarray(v, dtype=dt) for v in self.tool_rpy)
        return p + R @ jnp.asarray(self.tool_translation, dtype=dt), R @ rot_z(y) @ rot_y(pch) @ rot_x(r)

    def line_direction(self, q):
        return self.tool_pose(q)[1][:, 2]

    def contact_point(self, q, c):
        p, R = self.tool_pose(q)
        return p + c * R[:, 2]

    def _inertia_model(self, q):
        if not self.links:
            return super()._inertia_model(q)

        def body(i, link):
            def pose(x):
                p, R = self._frames(self._full_q(x))[i]
                return p + R @ jnp.asarray(link.com, dtype=x.dtype), R

            return pose

        pose_fns = [body(i, l) for i, l in enumerate(self.links)]
        return _body_inertia(
            pose_fns, [l.mass for l in self.links], [np.asarray(l.inertia) for l in self.links], q
        )

    def landmarks(self):
        return {"tool": 0.0}


MODELS = {"mc2e": MC2E, "one_dof": OneDof, "serial": Serial}

"""``mc2e``: the paper's laparoscopic comanipulator MC²E (§VII-A), canonical kinematics (SPEC §2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import jax.numpy as jnp
import numpy as np

from ..io import keys as K
from ..physics.kinematics import rot_x, rot_y, rot_z
from .base import Robot, body_inertia

__all__ = ["MC2E"]

E_Z = np.array([0.0, 0.0, 1.0])
JOINTS = ("theta1", "theta2", "theta3", "d4")


@dataclass(frozen=True)
class MC2E(Robot):
    """The paper's laparoscopic comanipulator (§VII-A), canonical kinematics (SPEC §2).

    Joints ``theta1`` (about x0), ``theta2`` (about ``Rx(theta1) e_y``), ``theta3``
    (spin about the instrument axis ``u = Rx(theta1) Ry(theta2) (-e_z)``) and ``d4``
    (translation along u). Tip ``P = O + d4 u``; tool axes ``Rx(θ1) Ry(θ2) Rx(π) Rz(θ3)``.
    Contact coordinate = distance from the tip towards the handle: ``p(δ) = P - δ u``.
    Body model: reflected rotor inertias, a carriage moving with θ1, θ2 (its com at
    ``O - carriage_offset u``, inertia in the axes ``Rx(θ1) Ry(θ2)``) and the instrument
    (com at ``δ = L/2``, inertia in the tool axes).
    """

    instrument_length: float = 0.35
    rotor: tuple[float, float, float, float] = (0.9, 0.9, 0.01, 2.5)
    carriage_mass: float = 0.8
    carriage_offset: float = 0.06
    carriage_inertia: tuple[float, float, float] = (2e-3, 2e-3, 1e-3)
    instrument_mass: float = 0.15
    instrument_spin_inertia: float = 1e-6

    model = "mc2e"
    table_keys = ("instrument_length",)
    inertia_keys = ("rotor", "carriage_mass", "carriage_offset", "carriage_inertia", "instrument_mass",
                    "instrument_spin_inertia")
    named_points = ("tip", "fulcrum")
    joints_required = True

    def __post_init__(self):
        object.__setattr__(self, "joint_names", JOINTS)
        object.__setattr__(self, "joint_types", ("revolute", "revolute", "revolute", "prismatic"))

    @classmethod
    def example(cls):
        return cls(active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.3),))

    @classmethod
    def _parse_structure(cls, table, source_dir):
        kw = {}
        if "instrument_length" in table:
            kw["instrument_length"] = K.number(table["instrument_length"], "robot.instrument_length", positive=True)
        return kw, JOINTS

    @classmethod
    def _parse_body(cls, table, inertia, kw):
        out = {}
        if "rotor" in inertia:
            out["rotor"] = tuple(K.vector(inertia["rotor"], "robot.inertia.rotor", 4, positive=True))
        if "carriage_inertia" in inertia:
            out["carriage_inertia"] = tuple(K.vector(inertia["carriage_inertia"], "robot.inertia.carriage_inertia",
                                                     3, positive=True))
        for k in ("carriage_mass", "instrument_mass", "instrument_spin_inertia"):
            if k in inertia:
                out[k] = K.number(inertia[k], f"robot.inertia.{k}", positive=True)
        if "carriage_offset" in inertia:
            out["carriage_offset"] = K.number(inertia["carriage_offset"], "robot.inertia.carriage_offset")
        return out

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
        """The trocar point O, the origin of the base frame."""
        return jnp.zeros(3, dtype=q.dtype)

    def _named_point(self, q, name):
        return self.fulcrum(q)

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
        M = body_inertia([carriage, instrument], [self.carriage_mass, m_i],
                         [np.diag(self.carriage_inertia), I_inst], qf)
        return M + jnp.diag(jnp.asarray(self.rotor, dtype=dt))

    def _inertia_model(self, q):
        M = self._inertia_full(self._full_q(q))
        idx = np.array([self.joint_names.index(a) for a in self.active], dtype=int)
        return M[jnp.ix_(idx, idx)]

    def landmarks(self):
        return {"tip": 0.0, "fulcrum": "d4", "handle": float(self.instrument_length)}

    def contact_label(self):
        return "distance from the tip"

    def line_points(self, n_line):
        return [float(d) for d in np.linspace(0.0, self.instrument_length, max(int(n_line), 2))[1:]]

    def line_landmarks(self):
        return {"handle": float(self.instrument_length)}

    def paper_experiments(self):
        """§VII-B: θ3 frozen (n = 3), the same instrument; this robot if it is already so."""
        if self.active == ("theta1", "theta2", "d4"):
            return self
        return replace(self, active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.0),), inertia_constant=None)

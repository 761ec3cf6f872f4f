"""``one_dof``: the paper's Fig. 1 robot, one revolute joint co-manipulating a load (SPEC §2)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..io import keys as K
from ..physics.kinematics import rot_z
from .base import Robot

__all__ = ["OneDof"]


@dataclass(frozen=True)
class OneDof(Robot):
    """The paper's Fig. 1 robot: one revolute joint ``theta`` about z0 at O.

    Link direction ``d(θ) = (-sin θ, cos θ, 0)``; tool (sensor) point ``O_s = l_s d``;
    contact coordinate = signed distance from O along the link: ``p(c) = c d``.
    """

    sensor_offset: float = 0.3
    inertia_value: float = 2.0

    model = "one_dof"
    table_keys = ("sensor_offset",)
    inertia_keys = ("value",)

    def __post_init__(self):
        object.__setattr__(self, "joint_names", ("theta",))
        object.__setattr__(self, "joint_types", ("revolute",))

    @classmethod
    def example(cls):
        return cls(active=("theta",))

    @classmethod
    def _parse_structure(cls, table, source_dir):
        kw = {}
        if "sensor_offset" in table:
            kw["sensor_offset"] = K.number(table["sensor_offset"], "robot.sensor_offset")
        return kw, ("theta",)

    @classmethod
    def _parse_body(cls, table, inertia, kw):
        if "value" in inertia:
            return {"inertia_value": K.number(inertia["value"], "robot.inertia.value", positive=True)}
        return {}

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

    def contact_label(self):
        return "signed distance from the pivot along the link"

    def pivot_distance(self) -> float:
        """Distance from the tip (``expression.point.distance_from_tip``) of the pivot O.

        Read off the model (``tip − δ·line_direction = O``), not assumed: a positive
        distance moves from the sensor point O_s towards O, so the pivot sits at ``δ = l_s``.
        """
        q = jnp.zeros(self.n)
        p, _ = self.tool_pose(q)
        ell = np.asarray(self.line_direction(q))
        return float(np.asarray(p) @ ell / (ell @ ell))

    def line_points(self, n_line):
        """``linspace(0, 2 δ_O, m)`` without 0 (m = n_line rounded up to odd), the pivot
        distance δ_O put in exactly: from the sensor through the pivot to as far on the
        other side (operator B)."""
        n_line = max(int(n_line), 2)
        dp = self.pivot_distance()
        span = 2.0 * dp if dp != 0.0 else 2.0 * (abs(self.sensor_offset) or 0.3)
        m = n_line + 1 - n_line % 2  # odd: the pivot is the midpoint
        dists = [d for d in np.linspace(0.0, span, m)[1:] if not math.isclose(d, dp, abs_tol=1e-12)]
        if dp != 0.0:
            dists.append(dp)
        return [float(d) for d in sorted(dists, key=abs)]

    def line_landmarks(self):
        return {"pivot": self.pivot_distance()}

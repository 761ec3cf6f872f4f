"""``serial``: any chain of standard DH rows with a tool offset (SPEC §2)."""

from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from ..io import keys as K
from ..physics.kinematics import rot_x, rot_y, rot_z
from .base import Robot, body_inertia

__all__ = ["Serial", "DHRow", "Link"]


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
    """Rigid body of link i: mass, centre of mass and inertia (about the com), both in
    the axes of **DH frame i** (the frame after row i, ``A_1 ⋯ A_i``), not the joint frame."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Serial(Robot):
    """A chain of standard DH rows with a tool offset; contact line = tool z axis.

    Contact coordinate = signed distance along the tool z axis from the tool point.
    ``links[i]``: the body of DH frame i (:class:`Link`).
    """

    rows: tuple[DHRow, ...] = ()
    names: tuple[str, ...] = ()
    tool_translation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tool_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    links: tuple[Link, ...] = ()

    model = "serial"
    table_keys = ("dh", "tool")
    inertia_keys = ("links",)

    def __post_init__(self):
        names = self.names or tuple(f"q{i + 1}" for i in range(len(self.rows)))
        object.__setattr__(self, "joint_names", tuple(names))
        object.__setattr__(self, "joint_types", tuple(r.type for r in self.rows))

    @classmethod
    def example(cls):
        """A planar-plus-wrist arm: revolute, revolute, prismatic, with link bodies."""
        rows = (DHRow("revolute", a=0.4, d=0.1), DHRow("revolute", a=0.3, alpha=1.5707963267948966),
                DHRow("prismatic", theta=0.2))
        links = tuple(Link(m, c, tuple(map(tuple, np.diag(i)))) for m, c, i in (
            (2.0, (-0.2, 0.0, 0.0), (0.02, 0.03, 0.03)), (1.0, (-0.15, 0.0, 0.01), (0.01, 0.012, 0.011)),
            (0.5, (0.0, 0.0, -0.05), (0.004, 0.004, 0.001))))
        return cls(active=("q1", "q2", "q3"), rows=rows, links=links, tool_translation=(0.0, 0.0, 0.05),
                   tool_rpy=(0.1, -0.2, 0.3))

    @classmethod
    def _parse_structure(cls, table, source_dir):
        dh = table.get("dh")
        if not isinstance(dh, list) or not dh:
            raise K.ConfigError("robot.dh", "serial needs a non-empty list of DH rows")
        rows, names = [], []
        for i, row in enumerate(dh):
            p = f"robot.dh[{i}]"
            K.check_keys(row, p, ("type", "a", "alpha", "d", "theta", "name"), ("type",))
            rows.append(DHRow(type=K.string(row["type"], f"{p}.type", ("revolute", "prismatic")),
                              **{k: K.number(row.get(k, 0.0), f"{p}.{k}") for k in ("a", "alpha", "d", "theta")}))
            names.append(K.string(row.get("name", f"q{i + 1}"), f"{p}.name"))
        if len(set(names)) != len(names):
            raise K.ConfigError("robot.dh", "joint names must be unique")
        kw = dict(rows=tuple(rows), names=tuple(names))
        tool = K.check_keys(table.get("tool", {}), "robot.tool", ("translation", "rpy"))
        if "translation" in tool:
            kw["tool_translation"] = tuple(K.vector(tool["translation"], "robot.tool.translation", 3))
        if "rpy" in tool:
            kw["tool_rpy"] = tuple(K.vector(tool["rpy"], "robot.tool.rpy", 3))
        return kw, tuple(names)

    @classmethod
    def _parse_body(cls, table, inertia, kw):
        rows = kw["rows"]
        if "links" not in inertia:
            raise K.ConfigError("robot.inertia", "serial needs 'constant' or 'links'")
        links = inertia["links"]
        if not isinstance(links, list) or len(links) != len(rows):
            raise K.ConfigError("robot.inertia.links", f"must be a list of {len(rows)} link tables")
        out = []
        for i, link in enumerate(links):
            p = f"robot.inertia.links[{i}]"
            K.check_keys(link, p, ("mass", "com", "inertia"), ("mass", "com", "inertia"))
            out.append(Link(mass=K.number(link["mass"], f"{p}.mass", positive=True),
                            com=tuple(K.vector(link["com"], f"{p}.com", 3)),
                            inertia=tuple(map(tuple, K.matrix(link["inertia"], f"{p}.inertia", 3, spd=True)))))
        return {"links": tuple(out)}

    def _frames(self, qf):
        """Poses (p_i, R_i) of DH frames 1..N in base axes."""
        dt = qf.dtype
        p = jnp.zeros(3, dtype=dt)
        R = jnp.eye(3, dtype=dt)
        out = []
        for i, row in enumerate(self.rows):
            th = row.theta + (qf[i] if row.type == "revolute" else 0.0)
            d = row.d + (qf[i] if row.type == "prismatic" else 0.0)
            th = jnp.asarray(th, dtype=dt)
            p = p + R @ (jnp.asarray([0.0, 0.0, 1.0], dtype=dt) * d)
            R = R @ rot_z(th)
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

        pose_fns = [body(i, link) for i, link in enumerate(self.links)]
        return body_inertia(pose_fns, [link.mass for link in self.links],
                            [np.asarray(link.inertia) for link in self.links], q)

    def landmarks(self):
        return {"tool": 0.0}

    def contact_label(self):
        return "signed distance along the tool z axis"

    def reach(self) -> float:
        """Σ (|a_i| + |d_i|) over the DH rows + ‖tool translation‖ (1 m if that is 0)."""
        reach = sum(abs(r.a) + abs(r.d) for r in self.rows) + float(np.linalg.norm(self.tool_translation))
        return reach if reach > 0 else 1.0

    def line_points(self, n_line):
        """Signed distances ``linspace(−R, R, n_line)`` without 0 on both sides of the
        tool point along the contact line, R = :meth:`reach`."""
        reach = self.reach()
        return [float(d) for d in np.linspace(-reach, reach, max(int(n_line), 2)) if abs(d) > 1e-15]

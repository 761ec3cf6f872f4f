"""Sweep files (SPEC §7): parse TOML, validate into a typed, frozen :class:`SweepConfig`.

Every problem raises :class:`ConfigError` naming its key path, e.g.
``axes.ki[2]: must be > 0``. Nothing here touches the disk but the read.
"""

from __future__ import annotations

import difflib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .robots import MC2E, DHRow, Link, OneDof, Robot, Serial

SCHEMA_VERSION = 1
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")
IDENTITY_LABEL = ",".join(COMPONENTS)
CONTROLLER_KINDS = ("force", "joint_torque", "velocity", "damping_force", "damping_velocity")
CONTROLLER_KEYS = {
    "force": (), "joint_torque": (), "velocity": (),
    "damping_force": ("dissipation", "damper", "damper_reduced"),
    "damping_velocity": ("inverse_damping", "a", "A"),
}
GAIN_AXES = ("kp", "ki", "b")


class ConfigError(ValueError):
    """A sweep-file problem; ``str()`` is the one line shown to the user."""

    def __init__(self, path: str, message: str):
        self.path, self.message = path, message
        super().__init__(f"{path}: {message}" if path else message)


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep: the robot, where its Jacobian is expressed, and the grids."""

    name: str
    text: str
    robot: Robot
    model: str
    point: Any  # "tip" | "fulcrum" | float distance from the tip
    frame: str
    kind: str
    joint_axes: tuple[tuple[str, np.ndarray], ...]
    gains: tuple[tuple[str, np.ndarray], ...]  # kp, ki, b
    selections: tuple[str, ...]
    contact: np.ndarray | None
    stiffness: np.ndarray | None
    rotational_stiffness: float = 0.0
    damping: float = 0.0
    rotational_damping: float = 0.0
    omega: np.ndarray | None = None
    chunk_size: int = 512
    controller: tuple = ()  # kind-specific parameters, as (key, value) pairs
    atlas: tuple = ()  # extras for the atlas (kdm_sweep.extras), as (key, bool) pairs
    extras: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def has_closed_loop(self) -> bool:
        return self.contact is not None

    @property
    def has_passivity(self) -> bool:
        return self.omega is not None


# --------------------------------------------------------------------------- helpers
def _keys(table: dict, path: str, allowed, required=()):
    if not isinstance(table, dict):
        raise ConfigError(path, f"must be a table, got {type(table).__name__}")
    for k in table:
        if k not in allowed:
            near = difflib.get_close_matches(k, list(allowed), n=1)
            hint = f" (did you mean '{near[0]}'?)" if near else ""
            where = f"{path}.{k}" if path else k
            raise ConfigError(where, f"unknown key{hint}")
    for k in required:
        if k not in table:
            raise ConfigError(f"{path}.{k}" if path else k, "missing required key")


def _number(v, path, positive=False, nonneg=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(path, f"must be a number, got {type(v).__name__}")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(path, "must be finite (NaN/inf given)")
    if positive and not v > 0:
        raise ConfigError(path, "must be > 0")
    if nonneg and v < 0:
        raise ConfigError(path, "must be >= 0")
    return v


def _string(v, path, choices=None):
    if not isinstance(v, str):
        raise ConfigError(path, f"must be a string, got {type(v).__name__}")
    if choices is not None and v not in choices:
        near = difflib.get_close_matches(v, list(choices), n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        raise ConfigError(path, f"unknown value '{v}'{hint}; choose from {', '.join(choices)}")
    return v


def _vector(v, path, length=None, **kw):
    if not isinstance(v, list):
        raise ConfigError(path, f"must be a list, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise ConfigError(path, f"must have {length} entries, got {len(v)}")
    return np.array([_number(x, f"{path}[{i}]", **kw) for i, x in enumerate(v)])


def _matrix(v, path, n, spd=False):
    if not isinstance(v, list) or len(v) != n or not all(isinstance(r, list) for r in v):
        raise ConfigError(path, f"must be a {n}x{n} matrix (list of {n} lists)")
    A = np.stack([_vector(r, f"{path}[{i}]", length=n) for i, r in enumerate(v)])
    if spd:
        if not np.allclose(A, A.T, rtol=1e-12, atol=0.0):
            raise ConfigError(path, "must be symmetric")
        if np.linalg.eigvalsh(A)[0] <= 0:
            raise ConfigError(path, "must be positive definite")
    return A


def axis_values(spec, path, positive=False) -> np.ndarray:
    """An axis: a non-empty list, or ``{start, stop, num, spacing = "linear"|"log"}``."""
    if isinstance(spec, list):
        if not spec:
            raise ConfigError(path, "empty axis")
        vals = _vector(spec, path, positive=positive)
    elif isinstance(spec, dict):
        _keys(spec, path, ("start", "stop", "num", "spacing"), ("start", "stop", "num"))
        start = _number(spec["start"], f"{path}.start")
        stop = _number(spec["stop"], f"{path}.stop")
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int):
            raise ConfigError(f"{path}.num", "must be an integer")
        if num < 1:
            raise ConfigError(f"{path}.num", "empty axis (num must be >= 1)")
        spacing = _string(spec.get("spacing", "linear"), f"{path}.spacing", ("linear", "log"))
        if spacing == "log":
            if start <= 0 or stop <= 0:
                raise ConfigError(path, "log spacing needs start > 0 and stop > 0")
            vals = np.logspace(math.log10(start), math.log10(stop), num)
        else:
            vals = np.linspace(start, stop, num)
        if positive and np.any(vals <= 0):
            raise ConfigError(path, "must be > 0")
    else:
        raise ConfigError(path, f"must be a list or a {{start, stop, num}} table, got {type(spec).__name__}")
    return vals.astype(np.float64)


def selection_label(components) -> str:
    """Canonical label: comma-joined names in the order fx fy fz mx my mz."""
    chosen = set(components)
    return ",".join(c for c in COMPONENTS if c in chosen)


def all_selections(n: int) -> tuple[str, ...]:
    """All C(6, n) labels, then the identity (SPEC §1)."""
    labels = [",".join(c) for c in itertools.combinations(COMPONENTS, n)]
    if IDENTITY_LABEL not in labels:
        labels.append(IDENTITY_LABEL)
    return tuple(labels)


def selection_matrix(label: str) -> np.ndarray:
    """``S = R^T R``: the 6x6 diagonal 0/1 matrix of a label."""
    names = label.split(",")
    return np.diag([1.0 if c in names else 0.0 for c in COMPONENTS])


# --------------------------------------------------------------------------- robot
def _robot(table: dict) -> tuple[Robot, str]:
    _keys(table, "robot", ("model", "joints", "frozen", "instrument_length", "sensor_offset",
                           "inertia", "dh", "tool"), ("model",))
    model = _string(table["model"], "robot.model", ("mc2e", "one_dof", "serial"))
    allowed = {"mc2e": ("model", "joints", "frozen", "instrument_length", "inertia"),
               "one_dof": ("model", "joints", "frozen", "sensor_offset", "inertia"),
               "serial": ("model", "joints", "frozen", "dh", "tool", "inertia")}[model]
    _keys(table, "robot", allowed)

    if model == "serial":
        dh = table.get("dh")
        if not isinstance(dh, list) or not dh:
            raise ConfigError("robot.dh", "serial needs a non-empty list of DH rows")
        rows, names = [], []
        for i, row in enumerate(dh):
            p = f"robot.dh[{i}]"
            _keys(row, p, ("type", "a", "alpha", "d", "theta", "name"), ("type",))
            rows.append(DHRow(type=_string(row["type"], f"{p}.type", ("revolute", "prismatic")),
                              **{k: _number(row.get(k, 0.0), f"{p}.{k}") for k in ("a", "alpha", "d", "theta")}))
            names.append(_string(row.get("name", f"q{i + 1}"), f"{p}.name"))
        if len(set(names)) != len(names):
            raise ConfigError("robot.dh", "joint names must be unique")
        joint_names = tuple(names)
    else:
        joint_names = MC2E(active=()).joint_names if model == "mc2e" else ("theta",)

    joints = table.get("joints", list(joint_names) if model != "mc2e" else None)
    if joints is None:
        raise ConfigError("robot.joints", "missing required key")
    if not isinstance(joints, list) or not joints:
        raise ConfigError("robot.joints", "must be a non-empty list of joint names")
    for i, j in enumerate(joints):
        _string(j, f"robot.joints[{i}]", joint_names)
    if len(set(joints)) != len(joints):
        raise ConfigError("robot.joints", "joint names must be unique")
    if len(joints) >= 6:
        raise ConfigError("robot.joints", "a kinematically defective manipulator has n < 6 joints")
    frozen_t = table.get("frozen", {})
    _keys(frozen_t, "robot.frozen", [j for j in joint_names if j not in joints])
    frozen = tuple((k, _number(v, f"robot.frozen.{k}")) for k, v in frozen_t.items())
    n = len(joints)

    inertia = table.get("inertia", {})
    body_keys = {"mc2e": ("rotor", "carriage_mass", "carriage_offset", "carriage_inertia",
                          "instrument_mass", "instrument_spin_inertia"),
                 "one_dof": ("value",), "serial": ("links",)}[model]
    _keys(inertia, "robot.inertia", ("constant",) + body_keys)
    const = None
    if "constant" in inertia:
        if len(inertia) > 1:
            raise ConfigError("robot.inertia", "'constant' replaces the body model: give it alone")
        const = _matrix(inertia["constant"], "robot.inertia.constant", n, spd=True)
    common = dict(active=tuple(joints), frozen=frozen, inertia_constant=const)

    if model == "mc2e":
        kw = {}
        if "instrument_length" in table:
            kw["instrument_length"] = _number(table["instrument_length"], "robot.instrument_length", positive=True)
        if "rotor" in inertia:
            kw["rotor"] = tuple(_vector(inertia["rotor"], "robot.inertia.rotor", 4, positive=True))
        if "carriage_inertia" in inertia:
            kw["carriage_inertia"] = tuple(_vector(inertia["carriage_inertia"], "robot.inertia.carriage_inertia", 3, positive=True))
        for k in ("carriage_mass", "instrument_mass", "instrument_spin_inertia"):
            if k in inertia:
                kw[k] = _number(inertia[k], f"robot.inertia.{k}", positive=True)
        if "carriage_offset" in inertia:
            kw["carriage_offset"] = _number(inertia["carriage_offset"], "robot.inertia.carriage_offset")
        return MC2E(**common, **kw), model
    if model == "one_dof":
        kw = {}
        if "sensor_offset" in table:
            kw["sensor_offset"] = _number(table["sensor_offset"], "robot.sensor_offset")
        if "value" in inertia:
            kw["inertia_value"] = _number(inertia["value"], "robot.inertia.value", positive=True)
        return OneDof(**common, **kw), model

    tool = table.get("tool", {})
    _keys(tool, "robot.tool", ("translation", "rpy"))
    kw = dict(rows=tuple(rows), names=joint_names)
    if "translation" in tool:
        kw["tool_translation"] = tuple(_vector(tool["translation"], "robot.tool.translation", 3))
    if "rpy" in tool:
        kw["tool_rpy"] = tuple(_vector(tool["rpy"], "robot.tool.rpy", 3))
    if "links" in inertia:
        links = inertia["links"]
        if not isinstance(links, list) or len(links) != len(rows):
            raise ConfigError("robot.inertia.links", f"must be a list of {len(rows)} link tables")
        out = []
        for i, l in enumerate(links):
            p = f"robot.inertia.links[{i}]"
            _keys(l, p, ("mass", "com", "inertia"), ("mass", "com", "inertia"))
            out.append(Link(mass=_number(l["mass"], f"{p}.mass", positive=True),
                            com=tuple(_vector(l["com"], f"{p}.com", 3)),
                            inertia=tuple(map(tuple, _matrix(l["inertia"], f"{p}.inertia", 3, spd=True)))))
        kw["links"] = tuple(out)
    elif const is None:
        raise ConfigError("robot.inertia", "serial needs 'constant' or 'links'")
    return Serial(**common, **kw), model


def _controller_params(ctrl: dict, kind: str, n: int) -> tuple:
    """Parameters of the damping controllers (§VI), validated.

    damping_force: ``dissipation`` "eq40" (𝒟 = D J J̃^-1, ``damper`` = D: a scalar d for
    d·I6 or 6 diagonal values, default 100) or "eq43" (𝒟 = R^T D̃, ``damper_reduced`` = d̃
    for D̃ = d̃ I_n, default 100). damping_velocity: ``inverse_damping`` "eq48"
    (𝒟_-1 = J̃ A J^T with ``A`` an n x n matrix, or the practical choice (50)
    A = a Kp^-1 with ``a``, default 0.01) or "selection" (the naive 𝒟_-1 = a R).
    """
    out = {}
    if kind == "damping_force":
        out["dissipation"] = _string(ctrl.get("dissipation", "eq40"), "controller.dissipation", ("eq40", "eq43"))
        d = ctrl.get("damper", 100.0)
        if isinstance(d, list):
            out["damper"] = _vector(d, "controller.damper", 6, positive=True)
        else:
            out["damper"] = np.full(6, _number(d, "controller.damper", positive=True))
        out["damper_reduced"] = _number(ctrl.get("damper_reduced", 100.0), "controller.damper_reduced", positive=True)
    elif kind == "damping_velocity":
        out["inverse_damping"] = _string(ctrl.get("inverse_damping", "eq48"), "controller.inverse_damping",
                                         ("eq48", "selection"))
        out["a"] = _number(ctrl.get("a", 0.01), "controller.a", positive=True)
        if "A" in ctrl:
            if out["inverse_damping"] != "eq48":
                raise ConfigError("controller.A", "goes with inverse_damping = \"eq48\"")
            A = _matrix(ctrl["A"], "controller.A", n)
            if abs(np.linalg.det(A)) <= 1e-12 * max(1.0, np.abs(A).max()) ** n:
                raise ConfigError("controller.A", "must have rank n (48)")
            out["A"] = A
    return tuple(sorted(out.items()))


# --------------------------------------------------------------------------- top level
def parse_sweep(text: str, source: str = "<sweep>") -> SweepConfig:
    """Validate the TOML text of a sweep file into a :class:`SweepConfig`."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"{source}: malformed TOML: {e}") from None
    _keys(doc, "", ("schema", "name", "robot", "expression", "controller", "axes",
                    "environment", "selection", "frequency", "run", "atlas"), ("schema", "robot", "controller", "axes"))
    schema = doc["schema"]
    if isinstance(schema, bool) or not isinstance(schema, int):
        raise ConfigError("schema", "must be an integer")
    if schema > SCHEMA_VERSION:
        raise ConfigError("schema", f"version {schema} is from the future; this kdm_sweep reads up to {SCHEMA_VERSION}")
    if schema < 1:
        raise ConfigError("schema", f"unknown version {schema}")
    name = _string(doc.get("name", Path(source).stem), "name")
    robot, model = _robot(doc["robot"])

    expr = doc.get("expression", {})
    _keys(expr, "expression", ("point", "frame"))
    point = expr.get("point", "tip")
    points = ("tip", "fulcrum") if model == "mc2e" else ("tip",)
    if isinstance(point, dict):
        _keys(point, "expression.point", ("distance_from_tip",), ("distance_from_tip",))
        point = _number(point["distance_from_tip"], "expression.point.distance_from_tip")
    else:
        point = _string(point, "expression.point", points)
    frame = _string(expr.get("frame", "base"), "expression.frame", ("base", "tool"))

    ctrl = doc["controller"]
    _keys(ctrl, "controller", ("kind",) + tuple(k for v in CONTROLLER_KEYS.values() for k in v), ("kind",))
    kind = _string(ctrl["kind"], "controller.kind", CONTROLLER_KINDS)
    _keys(ctrl, "controller", ("kind",) + CONTROLLER_KEYS[kind])
    ctrl_params = _controller_params(ctrl, kind, robot.n)

    axes = doc["axes"]
    allowed_axes = tuple(robot.active) + GAIN_AXES + ("contact", "stiffness")
    _keys(axes, "axes", allowed_axes)
    joint_axes = []
    for j in robot.active:
        if j not in axes:
            raise ConfigError(f"axes.{j}", "missing: every active joint needs an axis")
        joint_axes.append((j, axis_values(axes[j], f"axes.{j}")))
    gains = []
    for g in GAIN_AXES:
        if g not in axes:
            raise ConfigError(f"axes.{g}", "missing required gain axis")
        gains.append((g, axis_values(axes[g], f"axes.{g}", positive=True)))
    contact = stiffness = None
    if ("contact" in axes) != ("stiffness" in axes):
        missing = "stiffness" if "contact" in axes else "contact"
        raise ConfigError(f"axes.{missing}", "contact and stiffness go together (omit both to skip the closed loop)")
    if "contact" in axes:
        contact = axis_values(axes["contact"], "axes.contact")
        stiffness = axis_values(axes["stiffness"], "axes.stiffness", positive=True)

    env = doc.get("environment", {})
    _keys(env, "environment", ("rotational_stiffness", "damping", "rotational_damping"))
    env_vals = {k: _number(env.get(k, 0.0), f"environment.{k}", nonneg=True)
                for k in ("rotational_stiffness", "damping", "rotational_damping")}

    sel = doc.get("selection", {})
    _keys(sel, "selection", ("components",))
    comp = sel.get("components", "all")
    n = robot.n
    if kind == "joint_torque":
        selections = (IDENTITY_LABEL,)
    elif comp == "all":
        selections = all_selections(n)
    elif isinstance(comp, list) and comp:
        labels = []
        for i, c in enumerate(comp):
            p = f"selection.components[{i}]"
            if not isinstance(c, list) or not c:
                raise ConfigError(p, "must be a non-empty list of component names")
            for k, x in enumerate(c):
                _string(x, f"{p}[{k}]", COMPONENTS)
            if len(set(c)) != len(c):
                raise ConfigError(p, "repeated component")
            if len(c) not in (n, 6):
                raise ConfigError(p, f"must select n = {n} components (or all 6), got {len(c)}")
            lab = selection_label(c)
            if lab in labels:
                raise ConfigError(p, f"duplicate selection '{lab}'")
            labels.append(lab)
        selections = tuple(labels)
    else:
        raise ConfigError("selection.components", "must be \"all\" or a non-empty list of lists")

    omega = None
    if "frequency" in doc:
        freq = doc["frequency"]
        _keys(freq, "frequency", ("omega",), ("omega",))
        omega = axis_values(freq["omega"], "frequency.omega", positive=True)
    if omega is None and contact is None:
        raise ConfigError("", "nothing to compute: give [frequency] (passivity) and/or axes.contact + axes.stiffness")

    run = doc.get("run", {})
    _keys(run, "run", ("chunk_size",))
    chunk = run.get("chunk_size", 512)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ConfigError("run.chunk_size", "must be a positive integer")

    at = doc.get("atlas", {})
    flags = ("frequency_plots", "prop2_plane", "finder", "experiments")
    _keys(at, "atlas", flags)
    atlas = []
    for k in flags:
        v = at.get(k, False)
        if not isinstance(v, bool):
            raise ConfigError(f"atlas.{k}", "must be true or false")
        atlas.append((k, v))
    if dict(atlas)["frequency_plots"] and omega is None:
        raise ConfigError("atlas.frequency_plots", "needs [frequency]")

    return SweepConfig(atlas=tuple(atlas), name=name, text=text, robot=robot, model=model, point=point, frame=frame,
                       kind=kind, joint_axes=tuple(joint_axes), gains=tuple(gains),
                       selections=selections, contact=contact, stiffness=stiffness,
                       omega=omega, chunk_size=chunk, controller=ctrl_params, **env_vals)


def load_sweep(path) -> SweepConfig:
    """Read and validate a sweep file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("", f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError("", f"{path}: cannot read: {e}") from None
    return parse_sweep(text, str(p))

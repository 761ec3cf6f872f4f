"""Sweep files (SPEC §7): parse TOML, validate into a typed, frozen :class:`SweepConfig`.

The generic tables are parsed here; ``[robot]`` by the robot model's class and
``[controller]`` by the controller kind's class, looked up in their registries
(:mod:`kdm_sweep.robots`, :mod:`kdm_sweep.controllers`). Every problem raises
:class:`ConfigError` naming its key path, e.g. ``axes.ki[2]: must be > 0``. Nothing
here touches the disk but the read.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .keys import ConfigError, boolean, check_keys, integer, number, string

__all__ = ["SweepConfig", "ConfigError", "parse_sweep", "load_sweep", "axis_values", "selection_label",
           "all_selections", "selection_matrix", "COMPONENTS", "IDENTITY_LABEL", "GAIN_AXES", "SCHEMA_VERSION",
           "ATLAS_FLAGS"]

SCHEMA_VERSION = 1
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")
IDENTITY_LABEL = ",".join(COMPONENTS)
GAIN_AXES = ("kp", "ki", "b")
ATLAS_FLAGS = ("frequency_plots", "prop2_plane", "finder", "experiments")
TABLES = ("schema", "name", "robot", "expression", "controller", "axes", "environment", "selection", "frequency",
          "run", "atlas")


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep: the robot and controller objects, where the Jacobian is
    expressed, and the grids."""

    name: str
    text: str
    robot: Any  # a kdm_sweep.robots.Robot
    controller: Any  # a kdm_sweep.controllers.Controller
    point: Any  # a named point ("tip", "fulcrum", ...) or a float distance from the tip
    frame: str
    joint_axes: tuple[tuple[str, np.ndarray], ...]
    gains: tuple[tuple[str, np.ndarray], ...]  # kp, ki, b
    selections: tuple[str, ...]
    contact: np.ndarray | None
    stiffness: np.ndarray | None
    rotational_stiffness: float = 0.0
    damping: float = 0.0
    rotational_damping: float = 0.0
    omega: np.ndarray | None = None
    exact_passivity: bool = True  # frequency.exact: Property 1 decided without the grid (SPEC §4)
    chunk_size: int = 512
    atlas: tuple = ()  # extras for the atlas (kdm_sweep.apps.extras), as (key, bool) pairs
    source: str = "<sweep>"
    extras: dict = field(default_factory=dict)

    @property
    def identity(self) -> str:
        """SHA-256 that names this sweep for resume and the workers: of the TOML text, and of
        what the robot model reads besides it (e.g. a URDF file, ``Robot.fingerprint``)."""
        extra = self.robot.fingerprint()
        return hashlib.sha256((self.text + ("\n" + extra if extra else "")).encode()).hexdigest()

    @property
    def n(self) -> int:
        return self.robot.n

    @property
    def model(self) -> str:
        return self.robot.model

    @property
    def kind(self) -> str:
        return self.controller.name

    @property
    def has_closed_loop(self) -> bool:
        return self.contact is not None

    @property
    def has_passivity(self) -> bool:
        return self.omega is not None


def axis_values(spec, path, positive=False) -> np.ndarray:
    """An axis: a non-empty list, or ``{start, stop, num, spacing = "linear"|"log"}``."""
    from .keys import vector

    if isinstance(spec, list):
        if not spec:
            raise ConfigError(path, "empty axis")
        vals = vector(spec, path, positive=positive)
    elif isinstance(spec, dict):
        check_keys(spec, path, ("start", "stop", "num", "spacing"), ("start", "stop", "num"))
        start = number(spec["start"], f"{path}.start")
        stop = number(spec["stop"], f"{path}.stop")
        num = integer(spec["num"], f"{path}.num")
        if num < 1:
            raise ConfigError(f"{path}.num", "empty axis (num must be >= 1)")
        spacing = string(spec.get("spacing", "linear"), f"{path}.spacing", ("linear", "log"))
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


def _selections(sel: dict, n: int) -> tuple[str, ...]:
    check_keys(sel, "selection", ("components",))
    comp = sel.get("components", "all")
    if comp == "all":
        return all_selections(n)
    if not isinstance(comp, list) or not comp:
        raise ConfigError("selection.components", "must be \"all\" or a non-empty list of lists")
    labels = []
    for i, c in enumerate(comp):
        p = f"selection.components[{i}]"
        if not isinstance(c, list) or not c:
            raise ConfigError(p, "must be a non-empty list of component names")
        for k, x in enumerate(c):
            string(x, f"{p}[{k}]", COMPONENTS)
        if len(set(c)) != len(c):
            raise ConfigError(p, "repeated component")
        if len(c) not in (n, 6):
            raise ConfigError(p, f"must select n = {n} components (or all 6), got {len(c)}")
        lab = selection_label(c)
        if lab in labels:
            raise ConfigError(p, f"duplicate selection '{lab}'")
        labels.append(lab)
    return tuple(labels)


def _expression_point(expr: dict, robot):
    return robot.parse_point(expr.get("point", "tip"), "expression.point")


def _table(table, path, key):
    """A table with a required ``key`` whose other keys its variant's parser checks."""
    if not isinstance(table, dict):
        raise ConfigError(path, f"must be a table, got {type(table).__name__}")
    return check_keys(table, path, tuple(table), (key,))


def parse_sweep(text: str, source: str = "<sweep>") -> SweepConfig:
    """Validate the TOML text of a sweep file into a :class:`SweepConfig`."""
    from .. import controllers, robots

    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"{source}: malformed TOML: {e}") from None
    check_keys(doc, "", TABLES, ("schema", "robot", "controller", "axes"))
    schema = integer(doc["schema"], "schema")
    if schema > SCHEMA_VERSION:
        raise ConfigError("schema", f"version {schema} is from the future; this kdm_sweep reads up to {SCHEMA_VERSION}")
    if schema < 1:
        raise ConfigError("schema", f"unknown version {schema}")
    name = string(doc.get("name", Path(source).stem), "name")

    rt = _table(doc["robot"], "robot", "model")
    source_dir = Path(source).parent if source != "<sweep>" else None
    robot = robots.lookup(rt["model"]).from_table(rt, source_dir)
    n = robot.n

    expr = check_keys(doc.get("expression", {}), "expression", ("point", "frame"))
    point = _expression_point(expr, robot)
    frame = string(expr.get("frame", "base"), "expression.frame", ("base", "tool"))

    ct = _table(doc["controller"], "controller", "kind")
    kind = controllers.lookup(ct["kind"])
    check_keys(ct, "controller", ("kind",) + kind.keys)
    controller = kind.from_table({k: v for k, v in ct.items() if k != "kind"}, n)

    axes = check_keys(doc["axes"], "axes", tuple(robot.active) + GAIN_AXES + ("contact", "stiffness"))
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

    env = check_keys(doc.get("environment", {}), "environment", ("rotational_stiffness", "damping",
                                                                  "rotational_damping"))
    env_vals = {k: number(env.get(k, 0.0), f"environment.{k}", nonneg=True)
                for k in ("rotational_stiffness", "damping", "rotational_damping")}

    selections = _selections(doc.get("selection", {}), n)
    if not controller.selects:
        selections = (IDENTITY_LABEL,)

    omega, exact = None, True
    if "frequency" in doc:
        freq = check_keys(doc["frequency"], "frequency", ("omega", "exact"), ("omega",))
        omega = axis_values(freq["omega"], "frequency.omega", positive=True)
        if len(omega) > 1 and np.any(np.diff(omega) <= 0):
            raise ConfigError("frequency.omega", "must be strictly increasing")
        exact = boolean(freq.get("exact", True), "frequency.exact")
    if omega is None and contact is None:
        raise ConfigError("", "nothing to compute: give [frequency] (passivity) and/or axes.contact + axes.stiffness")

    run = check_keys(doc.get("run", {}), "run", ("chunk_size",))
    chunk = run.get("chunk_size", 512)
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ConfigError("run.chunk_size", "must be a positive integer")

    at = check_keys(doc.get("atlas", {}), "atlas", ATLAS_FLAGS)
    atlas = tuple((k, boolean(at.get(k, False), f"atlas.{k}")) for k in ATLAS_FLAGS)
    if dict(atlas)["frequency_plots"] and omega is None:
        raise ConfigError("atlas.frequency_plots", "needs [frequency]")

    return SweepConfig(name=name, text=text, robot=robot, controller=controller, point=point, frame=frame,
                       joint_axes=tuple(joint_axes), gains=tuple(gains), selections=selections, contact=contact,
                       stiffness=stiffness, omega=omega, exact_passivity=exact, chunk_size=chunk, atlas=atlas, source=source, **env_vals)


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

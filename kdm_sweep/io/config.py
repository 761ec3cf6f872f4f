"""Sweep files (SPEC §7): parse TOML, validate into a typed, frozen :class:`SweepConfig`.

The generic tables are parsed here; ``[robot]`` by the robot model's class and
``[controller]`` by the controller kind's class, looked up in their registries
(:mod:`kdm_sweep.robots`, :mod:`kdm_sweep.controllers`). Every problem raises
:class:`ConfigError` naming its key path, e.g. ``axes.ki[2]: must be > 0``. Nothing
here touches the disk but the read.

Limits (besides the per-key number ranges and text lengths of :mod:`kdm_sweep.io.keys`):
a sweep file is at most :data:`MAX_SWEEP_BYTES` (checked before it is parsed; comments
count), a leading UTF-8 byte-order mark is ignored, an axis has at most
:data:`MAX_AXIS_POINTS` values (a range's ``num`` is checked before anything of that size
is allocated) and no value twice.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import os
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import keys
from .keys import ConfigError, boolean, check_keys, integer, number, string

__all__ = ["SweepConfig", "ConfigError", "parse_sweep", "load_sweep", "axis_values", "selection_label",
           "all_selections", "selection_matrix", "COMPONENTS", "IDENTITY_LABEL", "GAIN_AXES", "SCHEMA_VERSION",
           "ATLAS_FLAGS", "MAX_SWEEP_BYTES", "MAX_AXIS_POINTS"]

MAX_SWEEP_BYTES = 1_000_000  # 1 MB: the shipped sweeps are < 3 kB; the text is stored in every result
MAX_AXIS_POINTS = 10**6  # values per axis (an explicit list or a range's num): two such axes parse in < 100 MB
_BOM = "\ufeff"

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
    """An axis: a non-empty list, or ``{start, stop, num, spacing = "linear"|"log"}``, of
    at most :data:`MAX_AXIS_POINTS` distinct values, each in its key's range
    (:data:`kdm_sweep.io.keys.QUANTITY_LIMITS`)."""
    from .keys import vector

    if isinstance(spec, list):
        if not spec:
            raise ConfigError(path, "empty axis")
        if len(spec) > MAX_AXIS_POINTS:
            raise ConfigError(path, f"{len(spec)} values, over the limit of {MAX_AXIS_POINTS} per axis")
        vals = vector(spec, path, positive=positive)
        _no_duplicates(vals, path)
    elif isinstance(spec, dict):
        check_keys(spec, path, ("start", "stop", "num", "spacing"), ("start", "stop", "num"))
        start = number(spec["start"], f"{path}.start", positive=positive)
        stop = number(spec["stop"], f"{path}.stop", positive=positive)
        num = integer(spec["num"], f"{path}.num")
        if num < 1:
            raise ConfigError(f"{path}.num", "empty axis (num must be >= 1)")
        if num > MAX_AXIS_POINTS:  # before linspace/logspace allocate num values
            got = str(num) if num < 10**18 else f"a {len(str(num))}-digit number of"
            raise ConfigError(f"{path}.num", f"{got} values, over the limit of {MAX_AXIS_POINTS} per axis")
        spacing = string(spec.get("spacing", "linear"), f"{path}.spacing", ("linear", "log"))
        if num > 1 and start == stop:
            raise ConfigError(path, f"duplicate value {start!r}: start == stop with num = {num} (use num = 1)")
        if spacing == "log":
            if start <= 0 or stop <= 0:
                raise ConfigError(path, "log spacing needs start > 0 and stop > 0")
            vals = np.logspace(math.log10(start), math.log10(stop), num)
        else:
            vals = np.linspace(start, stop, num)
        if positive and np.any(vals <= 0):
            raise ConfigError(path, "must be > 0")
        same = np.flatnonzero(vals[1:] == vals[:-1])  # a range is monotonic: a repeat is a neighbour
        if same.size:
            raise ConfigError(path, f"duplicate value {float(vals[same[0]])!r} (start = {start!r}, stop = {stop!r}: "
                                    f"too close for num = {num})")
    else:
        raise ConfigError(path, f"must be a list or a {{start, stop, num}} table, got {type(spec).__name__}")
    return np.asarray(vals, dtype=np.float64)


def _no_duplicates(vals: np.ndarray, path: str) -> None:
    """Refuse a list axis that holds a value twice (a coordinate must name one point), at
    the index of the first repeat."""
    if len(vals) < 2:
        return
    _, first_at, which = np.unique(vals, return_index=True, return_inverse=True)
    repeats = np.flatnonzero(first_at[which] != np.arange(len(vals)))
    if not repeats.size:
        return
    i = int(repeats[0])  # the first repeat in file order
    first = int(first_at[which[i]])
    raise ConfigError(f"{path}[{i}]", f"duplicate value {float(vals[i])!r} (already at [{first}])")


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

    _check_size(len(text.encode("utf-8", "surrogatepass")) if 4 * len(text) > MAX_SWEEP_BYTES else len(text), source)
    if text.startswith(_BOM):  # a UTF-8 byte-order mark (Windows editors write one): not part of the TOML
        text = text[len(_BOM):]
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError("", f"{source}: malformed TOML: {e}") from None
    except ValueError:  # Python refuses integer literals of more than 4300 digits
        raise ConfigError("", f"{source}: malformed TOML: an integer literal too long to read") from None
    except RecursionError:
        raise ConfigError("", f"{source}: malformed TOML: arrays or tables nested too deeply") from None
    check_keys(doc, "", TABLES, ("schema", "robot", "controller", "axes"))
    schema = integer(doc["schema"], "schema")
    if schema > SCHEMA_VERSION:
        raise ConfigError("schema", f"version {schema} is from the future; this kdm_sweep reads up to {SCHEMA_VERSION}")
    if schema < 1:
        raise ConfigError("schema", f"unknown version {schema}")
    name = string(doc["name"], "name") if "name" in doc else Path(source).stem[:keys.MAX_TEXT_LENGTH]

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


def _check_size(size: int | None, source) -> None:
    """A sweep text of ``size`` bytes (None: more than the limit, of unknown size) is refused
    past :data:`MAX_SWEEP_BYTES`."""
    if size is None or size > MAX_SWEEP_BYTES:
        got = f"{size / 1e6:.3g} MB" if size is not None else f"more than {MAX_SWEEP_BYTES} bytes read"
        raise ConfigError("", f"{source}: sweep file too large ({got}); the limit is "
                              f"{MAX_SWEEP_BYTES / 1e6:g} MB ({MAX_SWEEP_BYTES} bytes), comments included")


def load_sweep(path) -> SweepConfig:
    """Read and validate a sweep file: at most :data:`MAX_SWEEP_BYTES` (checked before it
    is read in full), UTF-8 with or without a byte-order mark."""
    p = Path(path)
    try:
        with open(p, "rb") as f:
            st = os.fstat(f.fileno())
            if stat.S_ISREG(st.st_mode):
                _check_size(st.st_size, path)
            data = f.read(MAX_SWEEP_BYTES + 1)  # a device or pipe has no size: read one byte past the limit
    except FileNotFoundError:
        raise ConfigError("", f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError("", f"{path}: is a directory, not a sweep file") from None
    except OSError as e:
        raise ConfigError("", f"{path}: cannot read: {e.strerror or e}") from None
    if len(data) > MAX_SWEEP_BYTES:
        _check_size(None, path)
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise ConfigError("", f"{path}: the file is UTF-16 (it starts with a UTF-16 byte-order mark); "
                              "save it as UTF-8")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        raise ConfigError("", f"{path}: not UTF-8 text (byte 0x{data[e.start]:02x} on line {line}); "
                              "save it as UTF-8") from None
    return parse_sweep(text, str(p))

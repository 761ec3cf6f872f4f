"""Key-path validation of TOML tables (SPEC §7).

Every problem raises :class:`ConfigError` naming its key path, e.g.
``axes.ki[2]: must be > 0``; unknown keys and values get a "did you mean". The robot
models and controller kinds parse their own tables with these helpers.

Bounds on what a sweep file may say (the README cites these tables):

- every number is finite and within the range of its quantity, :data:`QUANTITY_LIMITS`,
  looked up from its key path in :data:`KEY_QUANTITIES` (e.g. ``axes.contact[3]`` is a
  length: ``|x| <= 1e6`` m); a number that must be > 0 is also ``>= MIN_POSITIVE``;
- free text (a string with no fixed choices, e.g. ``name``) has at most
  :data:`MAX_TEXT_LENGTH` characters (:data:`TEXT_LIMITS` for paths) and no control
  characters;
- a value or key echoed in a message is shortened to :data:`SHOWN_CHARS` characters, so
  the message stays one short line.
"""

from __future__ import annotations

import difflib
import fnmatch
import math
import re

import numpy as np

__all__ = ["ConfigError", "check_keys", "number", "string", "vector", "matrix", "integer", "boolean",
           "choose", "QUANTITY_LIMITS", "KEY_QUANTITIES", "MIN_POSITIVE", "MAX_TEXT_LENGTH", "TEXT_LIMITS",
           "quantity_of", "shown"]

# quantity: (largest |value|, unit). Wide enough for any robot, small enough that products
# of a few of them (J^T K J, M^-1 B, ...) stay far from float64 overflow (1.8e308).
QUANTITY_LIMITS = {
    "length": (1e6, "m"),
    "joint": (1e6, "rad or m"),  # a joint value: revolute (rad) or prismatic (m)
    "angle": (1e6, "rad"),
    "mass": (1e6, "kg"),
    "inertia": (1e6, "kg·m² (kg for a prismatic joint)"),
    "gain": (1e12, ""),  # kp, ki, b: SI units of their joints
    "stiffness": (1e12, "N/m or N·m/rad"),
    "damping": (1e12, "N·s/m or N·m·s/rad"),
    "frequency": (1e12, "rad/s"),
    "ratio": (1e12, ""),
    "other": (1e12, ""),
}
MIN_POSITIVE = 1e-12  # a number that must be > 0 is at least this (its inverse stays <= 1e12)

# (key-path pattern, quantity), first match wins; indices ``[i]`` are dropped from the path
# and an axis range's ``.start``/``.stop`` count as the axis. Unlisted keys are "other".
KEY_QUANTITIES = (
    ("axes.kp", "gain"), ("axes.ki", "gain"), ("axes.b", "gain"),
    ("axes.stiffness", "stiffness"),
    ("axes.contact", "length"),
    ("axes.*", "joint"),
    ("robot.frozen.*", "joint"),
    ("frequency.omega", "frequency"),
    ("environment.rotational_stiffness", "stiffness"),
    ("environment.damping", "damping"), ("environment.rotational_damping", "damping"),
    ("expression.point.distance_from_tip", "length"),
    ("robot.instrument_length", "length"), ("robot.sensor_offset", "length"),
    ("robot.dh.a", "length"), ("robot.dh.d", "length"),
    ("robot.dh.alpha", "angle"), ("robot.dh.theta", "angle"),
    ("robot.tool.translation", "length"), ("robot.tool.rpy", "angle"),
    ("robot.inertia.carriage_offset", "length"), ("robot.inertia.links.com", "length"),
    ("robot.inertia.*mass", "mass"),
    ("robot.inertia.*", "inertia"),  # constant, rotor, carriage_inertia, *_inertia, value, links.inertia, armature.*
    ("controller.damper*", "damping"),
    ("controller.a", "ratio"), ("controller.A", "ratio"),
)

MAX_TEXT_LENGTH = 200  # characters of a free-text string (name, a DH row's name, ...)
TEXT_LIMITS = {"robot.urdf": 4096}  # a file path: PATH_MAX
SHOWN_CHARS = 60  # longest value or key echoed in a message
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")
_INDEX = re.compile(r"\[\d+\]")
_RANGE_END = re.compile(r"^((?:axes\.[^.]+)|frequency\.omega)\.(?:start|stop)$")


class ConfigError(ValueError):
    """A sweep-file problem; ``str()`` is the one line shown to the user."""

    def __init__(self, path: str, message: str):
        self.path, self.message = path, message
        super().__init__(f"{path}: {message}" if path else message)


def shown(v) -> str:
    """``v`` for a message: at most :data:`SHOWN_CHARS` characters, control characters escaped."""
    text = str(v)
    if len(text) > SHOWN_CHARS:
        text = f"{text[:SHOWN_CHARS]}... ({len(text)} characters)"
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1], text)


def _g(x) -> str:
    """A number for a message: 6 significant digits if they say it exactly, else all of them;
    the exponent without '+' and leading zeros (1e12)."""
    text = f"{x:.6g}"
    if float(text) != x:
        text = repr(float(x))
    return re.sub(r"e\+?(-?)0*(\d)", r"e\1\2", text)


def _hint(word, choices) -> str:
    if len(str(word)) > MAX_TEXT_LENGTH:  # difflib is quadratic: nothing that long is a typo
        return ""
    near = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean '{near[0]}'?)" if near else ""


def quantity_of(path: str) -> str:
    """The quantity of a key path (a :data:`QUANTITY_LIMITS` key), from :data:`KEY_QUANTITIES`."""
    key = _INDEX.sub("", path)
    key = _RANGE_END.sub(r"\1", key)
    for pattern, quantity in KEY_QUANTITIES:
        if fnmatch.fnmatchcase(key, pattern):
            return quantity
    return "other"


def check_keys(table, path: str, allowed, required=()) -> dict:
    """``table`` must be a table whose keys are in ``allowed`` and include ``required``."""
    if not isinstance(table, dict):
        raise ConfigError(path, f"must be a table, got {type(table).__name__}")
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{path}.{shown(k)}" if path else shown(k), f"unknown key{_hint(k, allowed)}")
    for k in required:
        if k not in table:
            raise ConfigError(f"{path}.{k}" if path else k, "missing required key")
    return table


def number(v, path, positive=False, nonneg=False) -> float:
    """A finite float (``positive``: > 0, ``nonneg``: >= 0) within the range of its key's
    quantity (:data:`QUANTITY_LIMITS`, :func:`quantity_of`)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(path, f"must be a number, got {type(v).__name__}")
    quantity = quantity_of(path)
    limit, unit = QUANTITY_LIMITS[quantity]
    unit = f" {unit}" if unit else ""
    try:
        v = float(v)
    except OverflowError:  # a TOML integer past float64
        raise ConfigError(path, f"out of range: |value| must be <= {_g(limit)}{unit} ({quantity})") from None
    if not math.isfinite(v):
        raise ConfigError(path, "must be finite (NaN/inf given)")
    if positive and not v > 0:
        raise ConfigError(path, "must be > 0")
    if nonneg and v < 0:
        raise ConfigError(path, "must be >= 0")
    if abs(v) > limit:
        raise ConfigError(path, f"out of range: |value| must be <= {_g(limit)}{unit} ({quantity}), got {_g(v)}")
    if positive and v < MIN_POSITIVE:
        raise ConfigError(path, f"out of range: must be >= {_g(MIN_POSITIVE)}{unit} ({quantity}), got {_g(v)}")
    return v


def integer(v, path, minimum=None) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(path, "must be an integer")
    if minimum is not None and v < minimum:
        raise ConfigError(path, f"must be >= {minimum}")
    return v


def boolean(v, path) -> bool:
    if not isinstance(v, bool):
        raise ConfigError(path, "must be true or false")
    return v


def string(v, path, choices=None, max_length=None) -> str:
    """A string, one of ``choices`` if given; otherwise free text of at most ``max_length``
    characters (default: :data:`TEXT_LIMITS` for the key, else :data:`MAX_TEXT_LENGTH`)
    without control characters."""
    if not isinstance(v, str):
        raise ConfigError(path, f"must be a string, got {type(v).__name__}")
    if choices is not None:
        if v not in choices:
            raise ConfigError(path, f"unknown value '{shown(v)}'{_hint(v, choices)}; choose from {', '.join(choices)}")
        return v
    if max_length is None:
        max_length = TEXT_LIMITS.get(_INDEX.sub("", path), MAX_TEXT_LENGTH)
    if len(v) > max_length:
        raise ConfigError(path, f"too long: {len(v)} characters, at most {max_length}")
    bad = _CONTROL.search(v)
    if bad:
        raise ConfigError(path, f"control character {bad.group()!r} at position {bad.start()} (text must be one line)")
    return v


def choose(v, path, choices):
    """``choices[v]`` for a string ``v`` (a registry lookup with the errors of :func:`string`)."""
    return choices[string(v, path, tuple(choices))]


def vector(v, path, length=None, **kw) -> np.ndarray:
    """A list of numbers (``length`` entries if given); ``kw`` as :func:`number`."""
    if not isinstance(v, list):
        raise ConfigError(path, f"must be a list, got {type(v).__name__}")
    if length is not None and len(v) != length:
        raise ConfigError(path, f"must have {length} entries, got {len(v)}")
    return np.array([number(x, f"{path}[{i}]", **kw) for i, x in enumerate(v)])


def matrix(v, path, n, spd=False) -> np.ndarray:
    """An n x n matrix given as a list of rows (``spd``: symmetric positive definite)."""
    if not isinstance(v, list) or len(v) != n or not all(isinstance(r, list) for r in v):
        raise ConfigError(path, f"must be a {n}x{n} matrix (list of {n} lists)")
    A = np.stack([vector(r, f"{path}[{i}]", length=n) for i, r in enumerate(v)])
    if spd:
        if not np.allclose(A, A.T, rtol=1e-12, atol=0.0):
            raise ConfigError(path, "must be symmetric")
        low = np.linalg.eigvalsh(A)[0]
        if low <= 0:
            raise ConfigError(path, "must be positive definite")
        if low < MIN_POSITIVE:  # as a scalar that must be > 0: its inverse stays <= 1e12
            raise ConfigError(path, f"out of range: smallest eigenvalue {_g(low)}, must be >= {_g(MIN_POSITIVE)}")
    return A

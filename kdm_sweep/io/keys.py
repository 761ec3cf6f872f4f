"""Key-path validation of TOML tables (SPEC §7).

Every problem raises :class:`ConfigError` naming its key path, e.g.
``axes.ki[2]: must be > 0``; unknown keys and values get a "did you mean". The robot
models and controller kinds parse their own tables with these helpers.
"""

from __future__ import annotations

import difflib
import math

import numpy as np

__all__ = ["ConfigError", "check_keys", "number", "string", "vector", "matrix", "integer", "boolean",
           "choose"]


class ConfigError(ValueError):
    """A sweep-file problem; ``str()`` is the one line shown to the user."""

    def __init__(self, path: str, message: str):
        self.path, self.message = path, message
        super().__init__(f"{path}: {message}" if path else message)


def _hint(word, choices) -> str:
    near = difflib.get_close_matches(word, list(choices), n=1)
    return f" (did you mean '{near[0]}'?)" if near else ""


def check_keys(table, path: str, allowed, required=()) -> dict:
    """``table`` must be a table whose keys are in ``allowed`` and include ``required``."""
    if not isinstance(table, dict):
        raise ConfigError(path, f"must be a table, got {type(table).__name__}")
    for k in table:
        if k not in allowed:
            raise ConfigError(f"{path}.{k}" if path else k, f"unknown key{_hint(k, allowed)}")
    for k in required:
        if k not in table:
            raise ConfigError(f"{path}.{k}" if path else k, "missing required key")
    return table


def number(v, path, positive=False, nonneg=False) -> float:
    """A finite float (``positive``: > 0, ``nonneg``: >= 0)."""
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


def string(v, path, choices=None) -> str:
    """A string, one of ``choices`` if given."""
    if not isinstance(v, str):
        raise ConfigError(path, f"must be a string, got {type(v).__name__}")
    if choices is not None and v not in choices:
        raise ConfigError(path, f"unknown value '{v}'{_hint(v, choices)}; choose from {', '.join(choices)}")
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
        if np.linalg.eigvalsh(A)[0] <= 0:
            raise ConfigError(path, "must be positive definite")
    return A

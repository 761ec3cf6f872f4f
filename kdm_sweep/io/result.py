"""A finished sweep as plain data (SPEC §8): coordinates, variables with CF masks,
root attributes. NumPy only, so reading and drawing a result needs no JAX."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Variable", "Result", "BOOL_ATTRS"]

BOOL_ATTRS = {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "false true"}


@dataclass
class Variable:
    """``data`` over the named ``dims``; ``mask`` True where undefined (stored as ``_FillValue``)."""

    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)
    mask: np.ndarray | None = None


@dataclass
class Result:
    """Coordinates (ordered, ``name -> (values, attrs)``), variables and root attributes."""

    coords: dict[str, tuple[np.ndarray, dict]]
    variables: dict[str, Variable]
    attrs: dict
    timings: dict = field(default_factory=dict)

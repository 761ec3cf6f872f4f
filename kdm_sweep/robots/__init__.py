"""Robot models (SPEC §2), one module each, and the registry that maps a sweep file's
``robot.model`` to its class. Register a model of your own with :func:`register`."""

from __future__ import annotations

from .base import MAX_JOINTS, Robot, body_inertia
from .mc2e import MC2E
from .one_dof import OneDof
from .serial import DHRow, Link, Serial

__all__ = ["REGISTRY", "register", "unregister", "lookup", "Robot", "MC2E", "OneDof", "Serial", "DHRow", "Link",
           "body_inertia", "MAX_JOINTS"]

REGISTRY: dict[str, type[Robot]] = {}


def register(cls: type[Robot]) -> type[Robot]:
    """Add a :class:`Robot` subclass under its ``model`` name (usable as a decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Robot)) or not isinstance(getattr(cls, "model", None), str):
        raise TypeError(f"{cls!r} is not a Robot subclass with a 'model' name")
    REGISTRY[cls.model] = cls
    return cls


def unregister(model: str) -> None:
    REGISTRY.pop(model, None)


def lookup(model: str, path: str = "robot.model") -> type[Robot]:
    """The class of a model name (``ConfigError`` naming ``path`` with a "did you mean")."""
    from ..io.keys import choose

    return choose(model, path, REGISTRY)


for _cls in (MC2E, OneDof, Serial):
    register(_cls)

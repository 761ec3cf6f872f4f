"""Controller kinds (paper §III–VI, SPEC §3), one module each, and the registry that maps
a sweep file's ``controller.kind`` to its class. Register a kind of your own with
:func:`register` (tests/test_controllers_registry.py does, from the test suite alone)."""

from __future__ import annotations

from .base import Controller, Point
from .damping_force import DampingForce
from .damping_velocity import DampingVelocity
from .force import Force
from .joint_torque import JointTorque
from .velocity import Velocity

__all__ = ["REGISTRY", "register", "unregister", "lookup", "Controller", "Point", "Force", "JointTorque",
           "Velocity", "DampingForce", "DampingVelocity"]

REGISTRY: dict[str, type[Controller]] = {}


def register(cls: type[Controller]) -> type[Controller]:
    """Add a :class:`Controller` subclass under its ``name`` (usable as a decorator)."""
    if not (isinstance(cls, type) and issubclass(cls, Controller)) or not isinstance(getattr(cls, "name", None), str):
        raise TypeError(f"{cls!r} is not a Controller subclass with a 'name'")
    REGISTRY[cls.name] = cls
    return cls


def unregister(name: str) -> None:
    REGISTRY.pop(name, None)


def lookup(kind: str, path: str = "controller.kind") -> type[Controller]:
    """The class of a kind name (``ConfigError`` naming ``path`` with a "did you mean")."""
    from ..io.keys import choose

    return choose(kind, path, REGISTRY)


for _cls in (Force, JointTorque, Velocity, DampingForce, DampingVelocity):
    register(_cls)

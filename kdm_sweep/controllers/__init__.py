"""Controller kinds (paper §III–VI, SPEC §3), one module each, and the registry that maps
a sweep file's ``controller.kind`` to its class. Register a kind of your own with
:func:`register` (tests/test_controllers_registry.py does, from the test suite alone)."""

from __future__ import annotations

from ..registry import Registry
from .base import Controller, Point
from .damping_force import DampingForce
from .damping_velocity import DampingVelocity
from .force import Force
from .joint_torque import JointTorque
from .velocity import Velocity

__all__ = ["REGISTRY", "register", "unregister", "lookup", "Controller", "Point", "Force", "JointTorque",
           "Velocity", "DampingForce", "DampingVelocity"]

REGISTRY: Registry[Controller] = Registry(Controller, "name", "controller.kind")
register, unregister, lookup = REGISTRY.register, REGISTRY.unregister, REGISTRY.lookup

for _cls in (Force, JointTorque, Velocity, DampingForce, DampingVelocity):
    register(_cls)

"""The pieces of every output admittance (SPEC §3), evaluated at complex ``s``.

- ``Y_r(s) = (M s + B)^-1``                                  (11)
- ``C(s) = Kp + Ki / s``                                     (17), (19)

Sign convention: ``v = Y(s) (-w_e)``, ``w_e`` the wrench applied by the robot. Each
controller kind (:mod:`kdm_sweep.controllers`) builds its own admittance from these.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["robot_admittance", "pi_compensator", "quadratic_poles"]


def robot_admittance(s, M, B):
    """``Y_r(s) = (M s + B)^-1`` (11)."""
    return jnp.linalg.inv(s * M + B)


def pi_compensator(s, Kp, Ki):
    """``C(s) = Kp + Ki / s`` (17), (19)."""
    return Kp + Ki / s


def quadratic_poles(M, C1, C0):
    """Roots of ``det(M s^2 + C1 s + C0) = 0``: eigenvalues of the companion matrix."""
    n = M.shape[0]
    comp = jnp.block([[jnp.zeros((n, n)), jnp.eye(n)],
                      [-jnp.linalg.solve(M, C0), -jnp.linalg.solve(M, C1)]])
    return jnp.linalg.eigvals(comp)

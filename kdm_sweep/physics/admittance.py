"""The pieces of every output admittance (SPEC §3), evaluated at complex ``s``.

- ``Y_r(s) = (M s + B)^-1``                                  (11)
- ``C(s) = Kp + Ki / s``                                     (17), (19)
- :func:`pi_realisation`: the state-space form every kind's ``Y(s)`` takes with a PI
  integral, for the exact passivity test (:mod:`kdm_sweep.physics.exact_passivity`)

Sign convention: ``v = Y(s) (-w_e)``, ``w_e`` the wrench applied by the robot. Each
controller kind (:mod:`kdm_sweep.controllers`) builds its own admittance from these.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..numerics import smallmat

__all__ = ["robot_admittance", "pi_compensator", "quadratic_poles", "pi_realisation"]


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


def pi_realisation(M, Bq, Ki, E, Bu, Bz, L):
    """``(A, Bm, C)`` with ``Y(s) = C (sI - A)^-1 Bm`` for the loop, ``x = [q̇; z]``, ``u = -w_e``::

        M q̈ = -Bq q̇ + Ki z + Bu u,    ż = Bz u - E q̇,    v = L q̇

    i.e. ``A = [[-M⁻¹Bq, M⁻¹Ki], [-E, 0]]``, ``Bm = [M⁻¹Bu; Bz]``, ``C = [L, 0]`` (2n
    states). Each kind states its ``Bq, E, Bu, Bz, L`` (e.g. ``force`` (32): ``B, 0,
    Jᵀ + Kp Jᵀ S, Jᵀ S, J``); tests check ``C (sI - A)⁻¹ Bm`` against the kind's ``Y(s)``."""
    n = M.shape[0]
    Linv = smallmat.lower_inverse(smallmat.cholesky(M))  # M = L Lᵀ (SPD): no LAPACK in the kernels
    Minv = Linv.T @ Linv
    A = jnp.block([[-Minv @ Bq, Minv @ Ki], [-E, jnp.zeros((n, n), M.dtype)]])
    Bm = jnp.concatenate([Minv @ Bu, Bz], axis=0)
    C = jnp.concatenate([L, jnp.zeros_like(L)], axis=1)
    return A, Bm, C

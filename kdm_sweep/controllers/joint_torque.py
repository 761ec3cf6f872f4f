"""``joint_torque``: the PI loop on the measured joint torques ``τ_e = Jᵀ w_e`` (paper (19), (20)).

Admittance (20), joint level, n x n::

    Y_τ(s) = Y_r(s) (I + C(s)) = (M s + B)^-1 (I + Kp + Ki/s)

Closed forms: poles ``det(Ms + B) = 0``; residue at ``s = 0`` ``K0 = B^-1 Ki`` (proof of
Prop. 2); Markov parameter ``M^-1 (I + Kp)``. Prop. 2: ``Y_τ`` is passive iff (21 a–d)
(:mod:`kdm_sweep.physics.conditions`). The sweep stores ν of this n x n ``Y_τ``;
``Y_τ`` is the force admittance (32) with ``J = S = I``, so its modal factors give a
LAPACK-free verdict (:func:`joint_torque_passivity_fast`, Prop. 2's numeric side).

Closed loop: the force loop with ``S = I`` (the sensor measures ``Jᵀ w_e``,
docs/derivations.md); the selection axis is the identity only.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..numerics import smallmat
from ..physics import passivity as pas
from ..physics.admittance import pi_compensator, pi_realisation
from .base import Controller, Point
from .force import (force_hermitian_modal, force_modal_factors, force_pencil_lists, force_state_matrix,
                    modal_closed_forms)

__all__ = ["JointTorque", "joint_torque_admittance", "joint_torque_residue0", "joint_torque_markov",
           "finite_poles", "joint_torque_passivity", "joint_torque_passivity_fast"]


def joint_torque_admittance(s, M, B, Kp, Ki):
    """``Y_tau(s) = (M s + B)^-1 (I + Kp + Ki / s)`` (20), n x n."""
    n = M.shape[0]
    return jnp.linalg.solve(s * M + B, jnp.eye(n) + pi_compensator(s, Kp, Ki))


def finite_poles(M, B):
    """Poles other than ``s = 0``: roots of ``det(M s + B) = 0``, i.e. ``eig(-M^-1 B)``."""
    return jnp.linalg.eigvals(-jnp.linalg.solve(M, B))


def joint_torque_residue0(B, Ki):
    """Residue of ``Y_tau`` at ``s = 0``: ``K0 = B^-1 Ki`` (proof of Prop. 2)."""
    return jnp.linalg.solve(B, Ki)


def joint_torque_markov(M, Kp):
    """``lim_{s->inf} s Y_tau(s) = M^-1 (I + Kp)``; ``Y_tau`` is strictly proper."""
    return jnp.linalg.solve(M, jnp.eye(M.shape[0]) + Kp)


def joint_torque_closed_forms(M, B, Kp, Ki):
    return finite_poles(M, B), joint_torque_residue0(B, Ki), joint_torque_markov(M, Kp)


def joint_torque_passivity(M, B, Kp, Ki, omega, tol=pas.DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_tau`` (20)."""
    return pas.reference_verdict(lambda s: joint_torque_admittance(s, M, B, Kp, Ki),
                                 joint_torque_closed_forms(M, B, Kp, Ki), omega, tol)


def joint_torque_passivity_fast(M, B, Kp, Ki, omega, tol=pas.DEFAULT_TOL):
    """``(passive, verified)``: the verdict of :func:`joint_torque_passivity` (Prop. 2's
    numeric side) without eigenvalues or LAPACK.

    ``Y_tau`` is ``Y_w`` (32) with ``J = S = I``, so its modal factors give ``H(ω)`` and
    the closed forms. ``ν(ω) >= -tol`` means ``H + tol max|λ| I ⪰ 0``; with
    ``lo = max(||H||_F / sqrt(n), max_i |H_ii|) <= max|λ| <= ||H||_F`` two ``LDLᴴ``
    inertia tests decide it except in a band of ν within a factor ``||H||_F / lo <=
    sqrt(n)`` of ``-tol`` (then ``verified`` is False and the caller uses
    :func:`joint_torque_passivity`).
    """
    n = M.shape[0]
    eye = jnp.eye(n)
    modal = force_modal_factors(eye, M, B, Kp, Ki, eye)
    H = force_hermitian_modal(modal, omega)  # (W, n, n)
    fro = jnp.sqrt(jnp.sum(jnp.real(H * jnp.conj(H)), axis=(-2, -1)))
    diag = jnp.max(jnp.abs(jnp.real(jnp.diagonal(H, axis1=-2, axis2=-1))), axis=-1)
    zero = fro == 0
    passes = smallmat.positive_definite(H, tol * jnp.maximum(fro / jnp.sqrt(n), diag)) | zero  # ν > -tol
    fails = ~smallmat.positive_definite(H, tol * fro) & ~zero  # ν <= -tol
    index_ok = jnp.all(passes)
    ok = pas.closed_form_conditions(*modal_closed_forms(modal), tol) & index_ok
    return ok, index_ok | jnp.any(fails)


class JointTorque(Controller):
    """PI on the joint torques, ``τ_c = τ_d + C(s)(τ_d - Jᵀ w_e)`` (19), admittance (20)."""

    name = "joint_torque"
    equation = "(20)"
    selects = False

    def admittance(self, s, p: Point):
        """``Y_τ`` (20), n x n: the admittance the sweep tests (joint level)."""
        return joint_torque_admittance(s, p.M, p.B, p.Kp, p.Ki)

    def closed_forms(self, p: Point):
        return joint_torque_closed_forms(p.M, p.B, p.Kp, p.Ki)

    def realisation(self, p: Point):
        """``M q̈ = -B q̇ + Ki z + (I + Kp) u``, ``ż = u``, output ``q̇`` (20), ``u = -τ_e``."""
        I = jnp.eye(p.M.shape[0])
        return pi_realisation(p.M, p.B, p.Ki, jnp.zeros_like(p.M), I + p.Kp, I, I)

    def state_matrix(self, p: Point, r, K_e, D_e):
        return force_state_matrix(p.J, p.M, p.B, p.Kp, p.Ki, jnp.eye(6), r, K_e, D_e)

    def pencil(self, p: Point, r, K_e, D_e, one=None):
        """The force loop's cubic pencil with ``S = I``."""
        return force_pencil_lists(p.J, p.M, p.B, p.Kp, p.Ki, jnp.eye(6), r, K_e, D_e, one)

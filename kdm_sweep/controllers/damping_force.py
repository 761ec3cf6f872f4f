"""``damping_force``: damping control with an inner force loop (paper (36)–(44)).

Outer loop (37): ``w_d = 𝒟 (ṽ_r - ṽ) = -𝒟 J̃ q̇``, so ``τ_d = Jᵀ w_d = -P q̇`` with
``P = Jᵀ 𝒟 J̃``: (40) ``𝒟 = D J J̃⁻¹`` gives ``P = Jᵀ D J`` (41); (43) ``𝒟 = Rᵀ D̃``
gives ``P = J̃ᵀ D̃ J̃ = d̃ Jᵀ S J`` (44) for ``D̃ = d̃ I``. Admittance (38)::

    Y_D(s) = J [I + Y_τ Jᵀ 𝒟 J̃]^-1 Y_τ Jᵀ = J [s(Ms + B) + (K's + Ki) P]^-1 (K's + Ki) Jᵀ

with ``K' = I + Kp``: poles ``det(Ms² + (B + K'P)s + Ki P) = 0`` (none at 0 for a
regular P), Markov parameter ``J M^-1 K' Jᵀ``. Prop. 4 (sufficient): ``Y_τ`` PR and
``Jᵀ 𝒟 J̃ ≻ 0``.

Closed loop, inner force loop (19) with S = I, ``x = [Δq; q̇; z]``::

    A = [[ 0,          I,                       0      ],
         [ -M⁻¹K' G_a, -M⁻¹(B + K'(P + G_a^D)), M⁻¹ Ki ],
         [ -G_a,       -(P + G_a^D),            0      ]]
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from ..io import keys as K
from ..numerics import hurwitz
from ..physics import environment as env
from ..physics import passivity as pas
from ..physics.admittance import pi_realisation, quadratic_poles
from .base import Controller, Point
from .joint_torque import joint_torque_admittance

__all__ = ["DampingForce", "damping_force_admittance", "damping_force_poles", "damping_force_markov",
           "damping_matrix_eq40", "damping_matrix_eq43", "damping_force_state_matrix", "damping_force_pencil_lists",
           "damping_force_closed_forms", "damping_force_passivity"]


def damping_force_admittance(s, J, M, B, Kp, Ki, P):
    """``Y_D(s) = J [I + Y_tau J^T 𝒟 J̃]^-1 Y_tau J^T`` (38), with ``P = J^T 𝒟 J̃`` given."""
    Yt = joint_torque_admittance(s, M, B, Kp, Ki)
    return J @ jnp.linalg.solve(jnp.eye(M.shape[0]) + Yt @ P, Yt @ J.T)


def damping_force_poles(M, B, Kp, Ki, P):
    """Poles of (38): ``det(M s^2 + (B + (I + Kp) P) s + Ki P) = 0``; none at s = 0 if P is regular."""
    n = M.shape[0]
    return quadratic_poles(M, B + (jnp.eye(n) + Kp) @ P, Ki @ P)


def damping_force_markov(J, M, Kp):
    """``lim s Y_D(s) = J M^-1 (I + Kp) J^T``."""
    return J @ jnp.linalg.solve(M, (jnp.eye(M.shape[0]) + Kp) @ J.T)


def damping_force_closed_forms(J, M, B, Kp, Ki, P):
    """``(poles, K0 = 0, lim s Y_D)`` of (38)."""
    return damping_force_poles(M, B, Kp, Ki, P), jnp.zeros((6, 6)), damping_force_markov(J, M, Kp)


def damping_force_passivity(J, M, B, Kp, Ki, P, omega, tol=pas.DEFAULT_TOL):
    """``(index, ω, passive)`` of ``Y_D`` (38) for a given ``P = Jᵀ 𝒟 J̃``."""
    return pas.reference_verdict(lambda s: damping_force_admittance(s, J, M, B, Kp, Ki, P),
                                 damping_force_closed_forms(J, M, B, Kp, Ki, P), omega, tol)


def damping_matrix_eq40(J, D):
    """``P = J^T 𝒟 J̃`` with ``𝒟 = D J J̃^-1`` (40): ``P = J^T D J`` (41)."""
    return J.T @ D @ J


def damping_matrix_eq43(J, S, d_tilde):
    """``P = J^T 𝒟 J̃`` with ``𝒟 = R^T D̃`` (43), ``D̃ = d̃ I``: ``P = d̃ J̃^T J̃ = d̃ J^T S J`` (44)."""
    return d_tilde * (J.T @ S @ J)


def damping_force_state_matrix(J, M, B, Kp, Ki, P, r, K_e, D_e):
    """Damping control with an inner force loop (37), (38); ``x = [Δq; q̇; z]`` (module docstring)."""
    n = J.shape[1]
    _, _, Ga, GaD = env.contact_terms(J, r, K_e, D_e)
    Minv = jnp.linalg.inv(M)
    Kq = jnp.eye(n) + Kp
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([
        [Z, I, Z],
        [-Minv @ Kq @ Ga, -Minv @ (B + Kq @ (P + GaD)), Minv @ Ki],
        [-Ga, -(P + GaD), Z],
    ])


def damping_force_pencil_lists(J, M, B, Kp, Ki, P, r, K_e, D_e, one=None):
    """The cubic pencil of :func:`damping_force_state_matrix` (nested lists):
    ``X0 = K' G_a``, ``X1 = B + K'(P + G_a^D)``, ``K = Ki``, ``U0 = G_a``,
    ``U1 = P + G_a^D``, ``K' = I + Kp`` (:func:`~kdm_sweep.physics.environment.pi_pencil_lists`)."""
    keep = (lambda t: t) if one is None else (lambda t: hurwitz.materialise(t, one))
    n = M.shape[0]
    J, M, B, Kq, Ki, P, K_e, D_e = map(hurwitz.as_lists, (J, M, B, jnp.eye(n) + Kp, Ki, P, K_e, D_e))
    Ga, _ = env.contact_gain_lists(J, r, K_e, keep=keep)
    GaD, _ = env.contact_gain_lists(J, r, D_e, keep=keep)
    mm, add = hurwitz.lists_matmul, hurwitz.lists_add
    U1 = keep(add(P, GaD))
    return env.pi_pencil_lists(M, mm(Kq, Ga), add(B, mm(Kq, U1)), Ki, keep(Ga), U1, keep)


class DampingForce(Controller):
    """Damping control with an inner force loop (38).

    ``dissipation``: ``"eq40"`` (𝒟 = D J J̃⁻¹ with ``damper`` = diag D, 6 values) or
    ``"eq43"`` (𝒟 = Rᵀ D̃ with D̃ = ``damper_reduced`` · I_n).
    """

    dissipation: str = dataclasses.field(default="eq40", metadata={"static": True})
    damper: tuple[float, ...] = (100.0,) * 6
    damper_reduced: float = 100.0

    name = "damping_force"
    equation = "(38)"
    keys = ("dissipation", "damper", "damper_reduced")

    @classmethod
    def from_table(cls, table, n):
        dissipation = K.string(table.get("dissipation", "eq40"), "controller.dissipation", ("eq40", "eq43"))
        d = table.get("damper", 100.0)
        if isinstance(d, list):
            damper = K.vector(d, "controller.damper", 6, positive=True)
        else:
            damper = [K.number(d, "controller.damper", positive=True)] * 6
        reduced = K.number(table.get("damper_reduced", 100.0), "controller.damper_reduced", positive=True)
        return cls(dissipation=dissipation, damper=tuple(float(x) for x in damper), damper_reduced=reduced)

    @classmethod
    def example(cls, n):
        return cls(dissipation="eq40", damper=(30.0, 40.0, 50.0, 3.0, 4.0, 5.0))

    def damping_matrix(self, p: Point):
        """``P = Jᵀ 𝒟 J̃`` ((41) or (44))."""
        if self.dissipation == "eq40":
            return damping_matrix_eq40(p.J, jnp.diag(jnp.asarray(self.damper)))
        return damping_matrix_eq43(p.J, p.S, self.damper_reduced)

    def admittance(self, s, p: Point):
        return damping_force_admittance(s, p.J, p.M, p.B, p.Kp, p.Ki, self.damping_matrix(p))

    def closed_forms(self, p: Point):
        return damping_force_closed_forms(p.J, p.M, p.B, p.Kp, p.Ki, self.damping_matrix(p))

    def realisation(self, p: Point):
        """Inner loop (19) on ``τ = Jᵀ u - P q̇``: ``M q̈ = -(B + K'P) q̇ + Ki z + K' Jᵀ u``,
        ``ż = Jᵀ u - P q̇``, ``v = J q̇``, ``K' = I + Kp`` (38)."""
        P = self.damping_matrix(p)
        Kq = jnp.eye(p.M.shape[0]) + p.Kp
        return pi_realisation(p.M, p.B + Kq @ P, p.Ki, P, Kq @ p.J.T, p.J.T, p.J)

    def state_matrix(self, p: Point, r, K_e, D_e):
        return damping_force_state_matrix(p.J, p.M, p.B, p.Kp, p.Ki, self.damping_matrix(p), r, K_e, D_e)

    def pencil(self, p: Point, r, K_e, D_e, one=None):
        return damping_force_pencil_lists(p.J, p.M, p.B, p.Kp, p.Ki, self.damping_matrix(p), r, K_e, D_e, one)

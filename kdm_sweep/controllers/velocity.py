"""``velocity``: velocity control of the selected twist components (paper (13)–(18)).

Admittance (16), (18)::

    Y_v(s) = J [I + Y_r C]^-1 Y_r J^T = J (M s + B + Kp + Ki/s)^-1 J^T

Closed forms: poles ``det(Ms² + (B + Kp)s + Ki) = 0``, no pole at ``s = 0``, Markov
parameter ``J M^-1 J^T``. Prop. 1: always passive.

Closed loop: ``ε_q̇ = J̃^-1 (0 - J̃ q̇) = -q̇`` (15), the selection cancels under
Assumption 1; the PI integral of ``ε_q̇`` is ``-Δq``, ``x = [Δq; q̇]``::

    A = [[ 0,               I                   ],
         [ -M^-1(Ki + G_a), -M^-1(B + Kp + G_a^D)]]
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..numerics import hurwitz
from ..physics import environment as env
from ..physics import passivity as pas
from ..physics.admittance import pi_realisation, quadratic_poles
from .base import Controller, Point

__all__ = ["Velocity", "velocity_admittance", "velocity_hermitian", "velocity_poles", "velocity_markov", "velocity_state_matrix",
           "velocity_pencil_lists",
           "velocity_closed_forms", "velocity_passivity"]


def velocity_admittance(s, J, M, B, Kp, Ki):
    """``Y_v(s) = J [I + Y_r C]^-1 Y_r J^T = J (M s + B + Kp + Ki/s)^-1 J^T`` (16), (18)."""
    return J @ jnp.linalg.solve(s * M + B + Kp + Ki / s, J.T)


def velocity_hermitian(w, J, M, B, Kp, Ki):
    """``H(ω) = Xᴴ (Z + Zᴴ) X`` with ``Z = jωM + B + Kp + Ki/(jω)``, ``X = Z⁻ᴴ Jᵀ``: ``Y_v + Y_vᴴ``
    of (16) without its cancellation (``Z + Zᴴ = (B + Kp) + (B + Kp)ᵀ`` for symmetric ``M``,
    ``Ki``, so ``H ⪰ 0`` by construction; the ``Y + Yᴴ`` route loses ``|Y|/|H| ~ 1/ω``
    digits as ω -> 0 and fakes ``ν ~ -1e-9`` at 1e-6 rad/s)."""
    Z = 1j * w * M + B + Kp + Ki / (1j * w)
    D = (B + Kp) + (B + Kp).T + 1j * w * (M - M.T) - 1j / w * (Ki - Ki.T)
    X = jnp.linalg.solve(jnp.conj(Z.T), J.T)
    H = jnp.conj(X.T) @ D @ X
    return 0.5 * (H + jnp.conj(H.T))


def velocity_poles(M, B, Kp, Ki):
    """Poles of (16), (18) and (47): ``det(M s^2 + (B + Kp) s + Ki) = 0``; none at s = 0."""
    return quadratic_poles(M, B + Kp, Ki)


def velocity_markov(J, M):
    """``lim s Y_v(s) = J M^-1 J^T``."""
    return J @ jnp.linalg.solve(M, J.T)


def velocity_state_matrix(J, M, B, Kp, Ki, r, K_e, D_e):
    """Velocity control with ``ṽ_d = 0`` on the environment; ``x = [Δq; q̇]`` (module docstring)."""
    n = J.shape[1]
    _, _, Ga, GaD = env.contact_terms(J, r, K_e, D_e)
    Minv = jnp.linalg.inv(M)
    return jnp.block([[jnp.zeros((n, n)), jnp.eye(n)],
                      [-Minv @ (Ki + Ga), -Minv @ (B + Kp + GaD)]])


def velocity_pencil_lists(J, M, B, Kp, Ki, r, K_e, D_e, one=None):
    """``(C0, C1, C2) = (Ki + G_a, B + Kp + G_a^D, M)`` as nested lists:
    ``det(λI - A) = det(λ² M + λ C1 + C0) / det M`` for :func:`velocity_state_matrix`."""
    keep = (lambda t: t) if one is None else (lambda t: hurwitz.materialise(t, one))
    J, M, B, Kp, Ki, K_e, D_e = map(hurwitz.as_lists, (J, M, B, Kp, Ki, K_e, D_e))
    Ga, _ = env.contact_gain_lists(J, r, K_e, keep=keep)
    GaD, _ = env.contact_gain_lists(J, r, D_e, keep=keep)
    add = hurwitz.lists_add
    return keep((add(Ki, Ga), add(add(B, Kp), GaD))) + (M,)


def velocity_closed_forms(J, M, B, Kp, Ki):
    """``(poles, K0 = 0, lim s Y_v)``: no pole at ``s = 0``."""
    return velocity_poles(M, B, Kp, Ki), jnp.zeros((6, 6)), velocity_markov(J, M)


def velocity_passivity(J, M, B, Kp, Ki, omega, tol=pas.DEFAULT_TOL):
    """``(index, ω, passive)`` of ``Y_v`` (16) (Prop. 1: always passive)."""
    nu = pas.normalized_min_eig(jax.vmap(lambda w: velocity_hermitian(w, J, M, B, Kp, Ki))(omega))
    index, where = pas.grid_index(nu, omega)
    return index, where, pas.property1(*velocity_closed_forms(J, M, B, Kp, Ki), index, tol)


class Velocity(Controller):
    """Velocity control (13)–(18), admittance (16)."""

    name = "velocity"
    equation = "(16)"

    def admittance(self, s, p: Point):
        return velocity_admittance(s, p.J, p.M, p.B, p.Kp, p.Ki)

    def closed_forms(self, p: Point):
        return velocity_closed_forms(p.J, p.M, p.B, p.Kp, p.Ki)

    def hermitian(self, w, p: Point):
        return velocity_hermitian(w, p.J, p.M, p.B, p.Kp, p.Ki)

    def realisation(self, p: Point):
        """``ε = -q̇``: ``M q̈ = -(B + Kp) q̇ + Ki z + Jᵀ u``, ``ż = -q̇``, ``v = J q̇`` (16)."""
        n = p.M.shape[0]
        return pi_realisation(p.M, p.B + p.Kp, p.Ki, jnp.eye(n), p.J.T, jnp.zeros((n, 6)), p.J)

    def state_matrix(self, p: Point, r, K_e, D_e):
        return velocity_state_matrix(p.J, p.M, p.B, p.Kp, p.Ki, r, K_e, D_e)

    def pencil(self, p: Point, r, K_e, D_e, one=None):
        """``P(λ) = λ² M + λ (B + Kp + G_a^D) + Ki + G_a`` (``x = [Δq; q̇]``)."""
        return velocity_pencil_lists(p.J, p.M, p.B, p.Kp, p.Ki, r, K_e, D_e, one)

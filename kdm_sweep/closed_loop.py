"""Force-controlled robot clamped to a spring/damper environment (SPEC §5).

Environment at the contact c: ``w_c = K_e J_c Δq + D_e J_c q̇`` with ``J_c = T(r) J``,
``r = p_c - p_expr``, ``K_e = diag(k_t I3, k_r I3)``, ``D_e = diag(d_t I3, d_r I3)``.
The sensor reads ``w_e = T(r)^T w_c``. Plant (6): ``M q̈ + B q̇ = τ_c - J^T w_e``;
control (19), (25), (26): ``τ_c = -(Kp + Ki/s) J^T S w_e``. With ``x = [Δq; q̇; z]``,
``z = -∫ J^T S w_e``::

    A = [[ 0,                  I,                            0     ],
         [ -M^-1(G_a + Kp G_m), -M^-1(B + G_a^D + Kp G_m^D),  M^-1 Ki],
         [ -G_m,               -G_m^D,                       0     ]]

``G_a = J_c^T K_e J_c``, ``G_m = J^T S T^T K_e J_c`` (and ``^D`` with ``D_e``).
"""

from __future__ import annotations

import jax.numpy as jnp

from .kinematics import twist_transform

STABLE, MARGINAL, UNSTABLE, UNDEFINED = 0, 1, 2, -1
FLAG_VALUES = (UNDEFINED, STABLE, MARGINAL, UNSTABLE)
FLAG_MEANINGS = "undefined stable marginal unstable"
EPS_REL = 1e-9


def environment_matrix(translational, rotational):
    """``diag(t I3, r I3)``."""
    return jnp.diag(jnp.concatenate([jnp.full(3, translational), jnp.full(3, rotational)]))


def force_state_matrix(J, M, B, Kp, Ki, S, r, K_e, D_e):
    """State matrix ``A`` (3n x 3n) of SPEC §5."""
    n = J.shape[1]
    T = twist_transform(r)
    Jc = T @ J
    JtS_Tt = J.T @ S @ T.T
    Ga, Gm = Jc.T @ K_e @ Jc, JtS_Tt @ K_e @ Jc
    GaD, GmD = Jc.T @ D_e @ Jc, JtS_Tt @ D_e @ Jc
    Minv = jnp.linalg.inv(M)
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([
        [Z, I, Z],
        [-Minv @ (Ga + Kp @ Gm), -Minv @ (B + GaD + Kp @ GmD), Minv @ Ki],
        [-Gm, -GmD, Z],
    ])


def spectral_abscissa(A):
    """``α = max Re λ(A)`` and ``max|λ(A)|``."""
    lam = jnp.linalg.eigvals(A)
    return jnp.max(jnp.real(lam)), jnp.max(jnp.abs(lam))


def stability_class(alpha, lam_max, eps_rel=EPS_REL):
    """0 stable (α < -ε), 1 marginal (|α| <= ε), 2 unstable (α > ε); ε = eps_rel·max(1, max|λ|)."""
    eps = eps_rel * jnp.maximum(1.0, lam_max)
    return jnp.where(alpha > eps, UNSTABLE, jnp.where(alpha < -eps, STABLE, MARGINAL)).astype(jnp.int8)


def _env_terms(J, r, K_e, D_e):
    T = twist_transform(r)
    Jc = T @ J
    return T, Jc, Jc.T @ K_e @ Jc, Jc.T @ D_e @ Jc


def velocity_state_matrix(J, M, B, Kp, Ki, r, K_e, D_e):
    """Velocity control (13)-(17) with ``ṽ_d = 0`` on the environment; ``x = [Δq; q̇]``.

    ``ε_q̇ = J̃^-1 (0 - J̃ q̇) = -q̇``, so the PI integral is ``-Δq`` and
    ``M q̈ = -(B + Kp + G_a^D) q̇ - (Ki + G_a) Δq``.
    """
    n = J.shape[1]
    _, _, Ga, GaD = _env_terms(J, r, K_e, D_e)
    Minv = jnp.linalg.inv(M)
    return jnp.block([[jnp.zeros((n, n)), jnp.eye(n)],
                      [-Minv @ (Ki + Ga), -Minv @ (B + Kp + GaD)]])


def damping_force_state_matrix(J, M, B, Kp, Ki, P, r, K_e, D_e):
    """Damping control with an inner force loop (37), (38); ``x = [Δq; q̇; z]``.

    ``τ_d = J^T w_d = -P q̇`` (``P = J^T 𝒟 J̃``), inner loop (19) with S = I:
    ``τ_c = (I + Kp) τ_d - Kp τ_e + Ki z``, ``ż = τ_d - τ_e``, ``τ_e = G_a Δq + G_a^D q̇``.
    """
    n = J.shape[1]
    _, _, Ga, GaD = _env_terms(J, r, K_e, D_e)
    Minv = jnp.linalg.inv(M)
    Kq = jnp.eye(n) + Kp
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([
        [Z, I, Z],
        [-Minv @ Kq @ Ga, -Minv @ (B + Kq @ (P + GaD)), Minv @ Ki],
        [-Ga, -(P + GaD), Z],
    ])


def damping_velocity_state_matrix(J, M, B, Kp, Ki, W, r, K_e, D_e):
    """Damping control with an inner velocity loop (46), (47); ``x = [Δq; q̇; z]``.

    ``ε_q̇ = J̃^-1 (ṽ_d - ṽ) = -W w_e - q̇`` (``W = J̃^-1 𝒟_-1``), ``τ_c = Kp ε_q̇ + Ki z``,
    ``ż = ε_q̇``, ``w_e = T^T K_e J_c Δq + T^T D_e J_c q̇``.
    """
    n = J.shape[1]
    T, Jc, Ga, GaD = _env_terms(J, r, K_e, D_e)
    Gx, GxD = W @ T.T @ K_e @ Jc, W @ T.T @ D_e @ Jc
    Minv = jnp.linalg.inv(M)
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([
        [Z, I, Z],
        [-Minv @ (Kp @ Gx + Ga), -Minv @ (B + Kp + Kp @ GxD + GaD), Minv @ Ki],
        [-Gx, -(I + GxD), Z],
    ])

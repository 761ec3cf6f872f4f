"""The spring/damper environment at the contact and the closed-loop class (SPEC §5).

Environment at the contact c: ``w_c = K_e J_c Δq + D_e J_c q̇`` with ``J_c = T(r) J``,
``r = p_c - p_expr``, ``K_e = diag(k_t I3, k_r I3)``, ``D_e = diag(d_t I3, d_r I3)``.
The sensor reads ``w_e = T(r)^T w_c``; the joint torque of the contact is
``τ_e = J^T w_e = G_a Δq + G_a^D q̇`` with ``G_a = J_c^T K_e J_c``,
``G_a^D = J_c^T D_e J_c``. Each controller kind builds its state matrix from these
(docs/derivations.md).

``stability_class``: 0 stable (α < -ε), 1 marginal (|α| <= ε), 2 unstable (α > ε),
-1 undefined (Assumption 1 fails); ε = 1e-9·max(1, max|λ|).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..numerics.hurwitz import EPS_REL, MARGINAL, STABLE, UNSTABLE
from .kinematics import twist_transform

__all__ = ["STABLE", "MARGINAL", "UNSTABLE", "UNDEFINED", "FLAG_VALUES", "FLAG_MEANINGS", "EPS_REL",
           "environment_matrix", "contact_terms", "spectral_abscissa", "stability_class"]

UNDEFINED = -1
FLAG_VALUES = (UNDEFINED, STABLE, MARGINAL, UNSTABLE)
FLAG_MEANINGS = "undefined stable marginal unstable"


def environment_matrix(translational, rotational):
    """``diag(t I3, r I3)``."""
    return jnp.diag(jnp.concatenate([jnp.full(3, translational), jnp.full(3, rotational)]))


def contact_terms(J, r, K_e, D_e):
    """``(T(r), J_c, G_a, G_a^D)``: the twist transform to the contact, ``J_c = T(r) J``,
    ``G_a = J_c^T K_e J_c`` and ``G_a^D = J_c^T D_e J_c``."""
    T = twist_transform(r)
    Jc = T @ J
    return T, Jc, Jc.T @ K_e @ Jc, Jc.T @ D_e @ Jc


def spectral_abscissa(A):
    """``α = max Re λ(A)`` and ``max|λ(A)|``."""
    lam = jnp.linalg.eigvals(A)
    return jnp.max(jnp.real(lam)), jnp.max(jnp.abs(lam))


def stability_class(alpha, lam_max, eps_rel=EPS_REL):
    """0 stable (α < -ε), 1 marginal (|α| <= ε), 2 unstable (α > ε); ε = eps_rel·max(1, max|λ|)."""
    eps = eps_rel * jnp.maximum(1.0, lam_max)
    return jnp.where(alpha > eps, UNSTABLE, jnp.where(alpha < -eps, STABLE, MARGINAL)).astype(jnp.int8)

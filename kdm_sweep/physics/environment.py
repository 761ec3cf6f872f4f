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

from ..numerics import hurwitz as hw
from ..numerics.hurwitz import EPS_REL, MARGINAL, STABLE, UNSTABLE
from .kinematics import twist_transform

__all__ = ["STABLE", "MARGINAL", "UNSTABLE", "UNDEFINED", "FLAG_VALUES", "FLAG_MEANINGS", "EPS_REL",
           "environment_matrix", "contact_terms", "contact_gain_lists", "pi_pencil_lists", "spectral_abscissa",
           "stability_class"]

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


def _cross_rows(r, V):
    """``r × v`` for every column ``v`` of the 3 x k list-matrix ``V``."""
    k = range(len(V[0]))
    return [[r[1] * V[2][j] - r[2] * V[1][j] for j in k],
            [r[2] * V[0][j] - r[0] * V[2][j] for j in k],
            [r[0] * V[1][j] - r[1] * V[0][j] for j in k]]


def contact_gain_lists(J, r, E, left=None, keep=lambda t: t):
    """``(G_a, left(Tᵀ E J_c))`` with ``G_a = J_cᵀ E J_c``, ``J_c = T(r) J``, as nested
    lists of per-point scalars (``J``: 6 x n and ``E``: 6 x 6 lists, ``r``: 3 scalars;
    the form :mod:`kdm_sweep.numerics.hurwitz` works on). ``left`` maps the 6 x n
    ``Tᵀ E J_c`` to the n x n gain of the kind (e.g. ``Jᵀ S ·`` for ``G_m``); None: omitted.
    ``keep`` materialises shared intermediates (:func:`~kdm_sweep.numerics.hurwitz.materialise`)."""
    r = [r[i] for i in range(3)]
    # T(r) V = [V_lin - r × V_ang; V_ang];  T(r)^T W = [W_lin; r × W_lin + W_ang]
    cr = _cross_rows(r, J[3:])
    Jc = [[a - b for a, b in zip(J[i], cr[i])] for i in range(3)] + J[3:]
    X = keep(hw.lists_matmul(E, Jc))
    Ga = hw.lists_matmul(hw.lists_transpose(Jc), X)
    if left is None:
        return Ga, None
    cx = _cross_rows(r, X[:3])
    return Ga, left(X[:3] + [[a + b for a, b in zip(X[3 + i], cx[i])] for i in range(3)])


def pi_pencil_lists(M, X0, X1, K, U0, U1, keep=lambda t: t):
    """``(C0, C1, C2, C3)`` of ``P(λ) = λ³ M + λ² X1 + λ (X0 + K U1) + K U0`` (lists):
    for the state matrix ``[[0, I, 0], [-M⁻¹X0, -M⁻¹X1, M⁻¹K], [-U0, -U1, 0]]`` of
    ``x = [Δq; q̇; z]``, ``Ax = λx`` gives ``P(λ)Δq = 0`` and
    ``det(λI - A) = det P(λ) / det M`` (docs/derivations.md)."""
    mm, add = hw.lists_matmul, hw.lists_add
    return keep((mm(K, U0), add(X0, mm(K, U1)), X1)) + (M,)


def spectral_abscissa(A):
    """``α = max Re λ(A)`` and ``max|λ(A)|``."""
    lam = jnp.linalg.eigvals(A)
    return jnp.max(jnp.real(lam)), jnp.max(jnp.abs(lam))


def stability_class(alpha, lam_max, eps_rel=EPS_REL):
    """0 stable (α < -ε), 1 marginal (|α| <= ε), 2 unstable (α > ε); ε = eps_rel·max(1, max|λ|)."""
    eps = eps_rel * jnp.maximum(1.0, lam_max)
    return jnp.where(alpha > eps, UNSTABLE, jnp.where(alpha < -eps, STABLE, MARGINAL)).astype(jnp.int8)

"""Analytic conditions stored beside the numbers (SPEC §6).

- ``assumption1``: rank J = n and rank RJ = n, as ``σ_min/σ_max > 1e-9``; the
  singular values of ``RJ`` are those of ``SJ`` (``R^T`` has orthonormal columns).
- ``c1_holds``: ``S J = J`` (Prop. 3, C1), to 1e-12 relative to ``max|J|``.
- ``prop2_analytic``: (21 a-d), (21c) read as its symmetric part
  ``K'B + BK' - (Ki M + M Ki) ⪰ 0`` with ``K' = I + Kp`` (57).
- ``prop2_margin``: for scalar gains ``b (kp + 1) / ki - σ_max(M)`` (24).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..numerics import smallmat

RANK_TOL = 1e-9
C1_TOL = 1e-12
PROP2_TOL = 1e-9


def _rank_full(A, tol):
    s = smallmat.svdvals(A)  # one-sided Jacobi: no LAPACK in the sweep's kernels
    return jnp.min(s) > tol * jnp.max(s)


def assumption1(J, S, tol=RANK_TOL, j_full=None):
    """Assumption 1: ``J`` and ``RJ`` of full column rank n (``j_full``: the first part,
    if already known; it depends on the configuration only)."""
    return (full_column_rank(J, tol) if j_full is None else j_full) & full_column_rank(S @ J, tol)


def full_column_rank(A, tol=RANK_TOL):
    """``σ_min(A) > tol σ_max(A)``."""
    return _rank_full(A, tol)


def c1_holds(J, S, tol=C1_TOL):
    """Condition C1 of Prop. 3: ``S J = J``."""
    return jnp.max(jnp.abs(S @ J - J)) <= tol * jnp.max(jnp.abs(J))


def c1_residual(J, S):
    """``||S J - J||_max / ||J||_max``."""
    return jnp.max(jnp.abs(S @ J - J)) / jnp.max(jnp.abs(J))


def _sym(A):
    return 0.5 * (A + A.T)


def _psd(A, shift):
    """``λ_min(A) >= -shift`` (symmetric A), as the inertia test ``A + shift I ≻ 0``
    (equal but for the measure-zero tie ``λ_min = -shift``; true where A = 0)."""
    return smallmat.positive_definite(A, shift) | (jnp.max(jnp.abs(A)) == 0)


def _close(A, B, scale, tol):
    return jnp.max(jnp.abs(A - B)) <= tol * scale


def prop2_conditions(M, B, Kp, Ki, tol=PROP2_TOL):
    """The four conditions (21 a-d) as booleans ``(a, b, c, d)``."""
    n = M.shape[0]
    Linv = smallmat.lower_inverse(smallmat.cholesky(B))  # B⁻¹ = L⁻ᵀ L⁻¹, no LAPACK
    BiKi = Linv.T @ (Linv @ Ki)
    s_a = jnp.max(jnp.abs(BiKi))
    a = _close(BiKi, BiKi.T, s_a, tol) & _psd(_sym(BiKi), tol * s_a)
    s_b = jnp.max(jnp.abs(M)) * jnp.max(jnp.abs(Kp))
    b = _close(Kp @ M, M @ Kp, s_b, tol)
    Kq = jnp.eye(n) + Kp
    H2r = Kq @ B + B @ Kq - (Ki @ M + M @ Ki)
    s_c = jnp.max(jnp.abs(Kq @ B)) + jnp.max(jnp.abs(Ki @ M))
    c = _psd(_sym(H2r), tol * s_c)
    s_d = jnp.max(jnp.abs(B)) * jnp.max(jnp.abs(Ki))
    d = _close(B @ Ki, Ki @ B, s_d, tol)
    return a, b, c, d


def prop2_analytic(M, B, Kp, Ki, tol=PROP2_TOL):
    """Prop. 2: ``Y_tau`` passive iff (21 a-d)."""
    a, b, c, d = prop2_conditions(M, B, Kp, Ki, tol)
    return a & b & c & d


def prop2_margin(M, b, kp, ki):
    """Closed form (24) for scalar gains: ``b (kp + 1) / ki - σ_max(M)`` (>= 0 iff passive)."""
    return b * (kp + 1.0) / ki - sigma_max_sym(M)


def sigma_max_sym(M):
    """``σ_max`` of a symmetric ``M``: ``max |λ(M)|`` (Jacobi, no LAPACK)."""
    return jnp.max(jnp.abs(smallmat.eigh(M)[0]))

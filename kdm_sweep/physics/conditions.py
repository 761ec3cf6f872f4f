"""Analytic conditions stored beside the numbers (SPEC §6).

- ``assumption1``: rank J = n and rank RJ = n, as ``σ_min/σ_max > 1e-9``; the
  singular values of ``RJ`` are those of ``SJ`` (``R^T`` has orthonormal columns).
- ``c1_holds``: ``S J = J`` (Prop. 3, C1), to 1e-12 relative to ``max|J|``.
- ``prop2_analytic``: (21 a-d), (21c) read as its symmetric part
  ``K'B + BK' - (Ki M + M Ki) ⪰ 0`` with ``K' = I + Kp`` (57).
- ``prop2_margin``: for scalar gains ``b (kp + 1) / ki - σ_max(M)`` (24).
- ``prop5_exact``: (47) with (48), (50) ``A = a Kp⁻¹`` is passive iff
  ``ω²C₀ − jωN + C₂ ⪰ 0`` for every ω (the corrected (76), README "Prop. 5"), decided
  without a grid; ``prop5_margin``: for scalar gains ``(1+a)(b+kp)kp / (a σ_max(M)) − ki``.
"""

from __future__ import annotations

import jax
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


def prop5_terms(M, B, Kp, Ki, a):
    """``H5(ω) = C0 + C2/ω² + N/(jω)`` of (47) with (48), (50) ``A = a Kp⁻¹``, ``B' = B + Kp``::

        C0 = 2(1+a)B' − a(M Kp⁻¹ Ki + Ki Kp⁻¹ M),  C2 = 2a Ki Kp⁻¹ Ki,  N = a(Ki Kp⁻¹ B' − B' Kp⁻¹ Ki)
    """
    Bp, Kpi = B + Kp, jnp.linalg.inv(Kp)
    C0 = 2 * (1 + a) * Bp - a * (M @ Kpi @ Ki + Ki @ Kpi @ M)
    return _sym(C0), 2 * a * Ki @ Kpi @ Ki, a * (Ki @ Kpi @ Bp - Bp @ Kpi @ Ki)


def prop5_exact(M, B, Kp, Ki, a, tol=PROP2_TOL):
    """``P(ω) = ω²C0 − jωN + C2 ⪰ 0`` for every ω > 0, grid-free. ``C2 ≻ 0``, so an
    eigenvalue of P changes sign only where ``det P(ω) = 0``, i.e. at ``ω = 1/μ`` for the
    real eigenvalues μ of the companion pencil of ``C0 − jμN + μ²C2``; λ_min(P) is tested
    once between consecutive breakpoints ``1/|Re μ|`` of every eigenvalue (extra ones are
    harmless) and beyond both ends, to ``−tol max|P|``."""
    C0, C2, N = prop5_terms(M, B, Kp, Ki, a)
    n = C0.shape[0]
    L = jnp.block([[jnp.zeros((n, n)), jnp.eye(n)], [-jnp.linalg.solve(C2, C0), 1j * jnp.linalg.solve(C2, N)]])
    re = jnp.abs(jnp.real(jnp.linalg.eigvals(L)))
    b = jnp.sort(jnp.clip(1.0 / jnp.maximum(re, 1e-300), 1e-12, 1e12))
    probes = jnp.concatenate([jnp.sqrt(b[:-1] * b[1:]), jnp.stack([b[0] * 1e-3, b[-1] * 1e3])])

    def ok(w):
        P = w * w * C0 - 1j * w * N + C2
        return jnp.linalg.eigvalsh(P)[0] >= -tol * jnp.max(jnp.abs(P))

    return smallmat.positive_definite(C2) & jnp.all(jax.vmap(ok)(probes))


def prop5_margin(M, b, kp, ki, a):
    """Scalar gains with (50): ``(1+a)(b+kp)kp / (a σ_max(M)) − ki`` (>= 0 iff passive), the
    analogue of (24)."""
    return (1 + a) * (b + kp) * kp / (a * sigma_max_sym(M)) - ki

"""``force``: the force-control loop on n selected wrench components (paper (19), (25)–(32)).

Admittance (32), ``v = Y_w(s)(-w_e)``::

    Y_w(s) = J (M s + B)^-1 [J^T + (Kp + Ki/s) J^T S],   S = selection or I   (6 x 6)

Closed forms (SPEC §4): finite poles ``det(Ms + B) = 0``; residue at ``s = 0``
``K0 = J B^-1 Ki J^T S``; Markov parameter ``lim s Y_w = J M^-1 (J^T + Kp J^T S)``.

Fast paths (no LAPACK in the compiled kernels, docs/notes.md "Performance choices"):
passivity by the modal form ``Y_w(jω) = U diag(1/(1 + jωλ)) (P0 + P1/(jω))`` and the
structured extremes of :mod:`kdm_sweep.numerics.spectral` (n <= 5, certified, with the
``eigvalsh`` reference as fallback); the closed loop by the characteristic polynomial
of the cubic pencil below and Routh tests (:mod:`kdm_sweep.numerics.hurwitz`).

Closed loop (SPEC §5), ``τ_c = -(Kp + Ki/s) J^T S w_e``, ``x = [Δq; q̇; z]``,
``z = -∫ J^T S w_e``, ``G_a = J_c^T K_e J_c``, ``G_m = J^T S T^T K_e J_c`` (``^D``
with ``D_e``)::

    A = [[ 0,                  I,                            0     ],
         [ -M^-1(G_a + Kp G_m), -M^-1(B + G_a^D + Kp G_m^D),  M^-1 Ki],
         [ -G_m,               -G_m^D,                       0     ]]

``Ax = λx`` gives ``P(λ)Δq = 0`` for the n x n cubic pencil ::

    P(λ) = λ³ M + λ² (B + G_a^D + Kp G_m^D) + λ (G_a + Kp G_m + Ki G_m^D) + Ki G_m

and ``det(λI - A) = det P(λ) / det M`` (tests/test_hurwitz.py checks both against
``np.poly(A)``).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..numerics import hurwitz, smallmat, spectral
from ..physics import environment as env
from ..physics import passivity as pas
from ..physics.admittance import pi_compensator, pi_realisation
from .base import Controller, Point

__all__ = ["Force", "force_admittance", "force_residue0", "force_markov", "force_modal_factors",
           "modal_closed_forms", "force_hermitian_modal", "force_nu", "force_nu_fast", "force_nu_reference",
           "force_passivity", "force_passivity_fast", "force_passivity_reference", "force_state_matrix",
           "force_pencil", "force_pencil_lists", "force_charpoly", "force_abscissa_class"]


# --------------------------------------------------------------------------- admittance
def force_admittance(s, J, M, B, Kp, Ki, S):
    """``Y_w(s) = J (M s + B)^-1 [J^T + (Kp + Ki/s) J^T S]`` (32), 6 x 6."""
    rhs = J.T + pi_compensator(s, Kp, Ki) @ (J.T @ S)
    return J @ jnp.linalg.solve(s * M + B, rhs)


def force_residue0(J, B, Ki, S):
    """Residue of ``Y_w`` at ``s = 0``: ``K0 = J B^-1 Ki J^T S`` (SPEC §4)."""
    return J @ jnp.linalg.solve(B, Ki @ (J.T @ S))


def force_markov(J, M, Kp, S):
    """``lim_{s->inf} s Y_w(s) = J M^-1 (J^T + Kp J^T S)``; ``Y_w`` is strictly proper."""
    return J @ jnp.linalg.solve(M, J.T + Kp @ (J.T @ S))


# --------------------------------------------------------------------------- modal form
def force_modal_factors(J, M, B, Kp, Ki, S):
    """Modal form of ``Y_w`` (32) for fast frequency sweeps.

    With ``B = L L^T`` and ``L^-1 M L^-T = W Λ W^T``, ``V = L^-T W``:
    ``(jωM + B)^-1 = V diag(1 / (1 + jωλ)) V^T``, so
    ``Y_w(jω) = U diag(1 / (1 + jωλ)) (P0 + P1 / (jω))`` with ``U = J V``,
    ``P0 = V^T (J^T + Kp J^T S)``, ``P1 = V^T Ki J^T S``. No solve per frequency.
    """
    Linv = smallmat.lower_inverse(smallmat.cholesky(B))
    lam, W = smallmat.eigh(Linv @ M @ Linv.T)  # cyclic Jacobi: no LAPACK in the kernel
    V = Linv.T @ W
    JtS = J.T @ S
    return lam, J @ V, V.T @ (J.T + Kp @ JtS), V.T @ (Ki @ JtS)


def modal_closed_forms(modal):
    """``(poles, K0, lim s Y)`` of ``Y = U diag(1/(1 + sλ)) (P0 + P1/s)`` (modal factors):
    ``det(Ms + B) = 0 <=> s = -1/λ``; ``B⁻¹ = V Vᵀ`` gives ``K0 = U P1`` and
    ``M⁻¹ = V Λ⁻¹ Vᵀ`` gives ``lim s Y = U Λ⁻¹ P0``. No solve."""
    lam, U, P0, P1 = modal
    return -1.0 / lam + 0j, U @ P1, U @ (P0 / lam[:, None])


def force_hermitian_modal(factors, omega):
    """``H(ω) = Y_w(jω) + Y_w(jω)^H`` for every ω from :func:`force_modal_factors`."""
    lam, U, P0, P1 = factors
    s = 1j * omega[:, None]
    d = 1.0 / (1.0 + s * lam[None, :])  # (W, n)
    X = P0[None] + P1[None] / s[..., None]  # (W, n, 6)
    Y = jnp.einsum("ik,wk,wkj->wij", U, d, X)
    return pas.hermitian_part(Y)


# --------------------------------------------------------------------------- ν and Property 1
def _nu_fast(modal, J, omega):
    if J.shape[1] <= spectral.MAX_N:
        return spectral.force_nu_checked(spectral.force_block_factors(modal, J), omega)
    return pas.normalized_min_eig(force_hermitian_modal(modal, omega)), jnp.ones(omega.shape, bool)


def force_nu_fast(J, M, B, Kp, Ki, S, omega):
    """``(ν(ω), verified)`` by the structured path (n <= 5; otherwise eigvalsh, verified).

    ``H`` has a zero ``(6-n)`` block in the basis of ``range(J)``; extremes by Laguerre
    on ``det(x² I - x A - G)`` + Newton on the Schur complement, no eigen-decomposition;
    ``verified``: both extremes within 1e-10 ``||H||_F`` by inertia tests.
    """
    return _nu_fast(force_modal_factors(J, M, B, Kp, Ki, S), J, omega)


def force_nu_reference(J, M, B, Kp, Ki, S, omega):
    """``ν(ω)`` of ``Y_w`` by ``eigvalsh`` of ``H(ω)`` (the straightforward path)."""
    return pas.normalized_min_eig(force_hermitian_modal(force_modal_factors(J, M, B, Kp, Ki, S), omega))


def force_nu(J, M, B, Kp, Ki, S, omega):
    """``ν(ω)`` of ``Y_w`` (32): the structured path where its inertia check certifies it
    (n <= 5), else ``eigvalsh``. (Per point both are evaluated; the sweep avoids that
    with :func:`force_passivity_fast` and a batch-level fallback.)"""
    nu, ok = force_nu_fast(J, M, B, Kp, Ki, S, omega)
    return jnp.where(jnp.all(ok), nu, force_nu_reference(J, M, B, Kp, Ki, S, omega))


def _verdict(nu, modal, omega, tol):
    idx, w = pas.grid_index(nu, omega)
    return idx, w, pas.property1(*modal_closed_forms(modal), idx, tol)


def force_passivity_fast(J, M, B, Kp, Ki, S, omega, tol=pas.DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive, verified)`` of ``Y_w`` (32) by the
    structured path; where ``verified`` is False use :func:`force_passivity_reference`."""
    modal = force_modal_factors(J, M, B, Kp, Ki, S)
    nu, ok = _nu_fast(modal, J, omega)
    return (*_verdict(nu, modal, omega, tol), jnp.all(ok))


def force_passivity_reference(J, M, B, Kp, Ki, S, omega, tol=pas.DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_w`` with ``eigvalsh``."""
    modal = force_modal_factors(J, M, B, Kp, Ki, S)
    return _verdict(pas.normalized_min_eig(force_hermitian_modal(modal, omega)), modal, omega, tol)


def force_passivity(J, M, B, Kp, Ki, S, omega, tol=pas.DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_w`` (32) (modal evaluation)."""
    *fast, good = force_passivity_fast(J, M, B, Kp, Ki, S, omega, tol)
    ref = force_passivity_reference(J, M, B, Kp, Ki, S, omega, tol)
    return tuple(jnp.where(good, f, r) for f, r in zip(fast, ref))


# --------------------------------------------------------------------------- closed loop
def force_state_matrix(J, M, B, Kp, Ki, S, r, K_e, D_e):
    """State matrix ``A`` (3n x 3n) of SPEC §5 (module docstring)."""
    n = J.shape[1]
    T, Jc, Ga, GaD = env.contact_terms(J, r, K_e, D_e)
    JtS_Tt = J.T @ S @ T.T
    Gm, GmD = JtS_Tt @ K_e @ Jc, JtS_Tt @ D_e @ Jc
    Minv = jnp.linalg.inv(M)
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([
        [Z, I, Z],
        [-Minv @ (Ga + Kp @ Gm), -Minv @ (B + GaD + Kp @ GmD), Minv @ Ki],
        [-Gm, -GmD, Z],
    ])


def force_pencil_lists(J, M, B, Kp, Ki, S, r, K_e, D_e, one=None):
    """The pencil's coefficients ``(C0, C1, C2, C3)`` as nested lists of scalars (the
    form :mod:`kdm_sweep.numerics.hurwitz` works on: elementwise arithmetic only)."""
    keep = (lambda t: t) if one is None else (lambda t: hurwitz.materialise(t, one))
    J, M, B, Kp, Ki, S, K_e, D_e = map(hurwitz.as_lists, (J, M, B, Kp, Ki, S, K_e, D_e))
    JT = hurwitz.lists_transpose(J)

    def gains(E):  # G_a = J_c^T E J_c, G_m = J^T S T^T E J_c
        return env.contact_gain_lists(J, r, E, lambda Z: keep(hurwitz.lists_matmul(JT, keep(hurwitz.lists_matmul(S, Z)))),
                                      keep)

    Ga, Gm = gains(K_e)
    GaD, GmD = gains(D_e)
    mm, add = hurwitz.lists_matmul, hurwitz.lists_add
    return env.pi_pencil_lists(M, add(Ga, mm(Kp, Gm)), add(add(B, GaD), mm(Kp, GmD)), Ki, Gm, GmD, keep)


def force_pencil(J, M, B, Kp, Ki, S, r, K_e, D_e):
    """Ascending coefficient matrices ``(C0, C1, C2, C3)`` of ``P(λ) = Σ_k C_k λ^k``
    (n x n arrays): ``C0 = Ki G_m``, ``C1 = G_a + Kp G_m + Ki G_m^D``,
    ``C2 = B + G_a^D + Kp G_m^D``, ``C3 = M``."""
    return tuple(jnp.stack([jnp.stack(row) for row in C])
                 for C in force_pencil_lists(J, M, B, Kp, Ki, S, r, K_e, D_e))


def force_charpoly(J, M, B, Kp, Ki, S, r, K_e, D_e):
    """Monic characteristic polynomial of :func:`force_state_matrix`: ``3n + 1`` real
    coefficients, highest degree first (the order of ``np.poly``)."""
    one = hurwitz.opaque_one(J[0, 0])  # materialised minors: also ~3x faster to compile
    C = force_pencil_lists(J, M, B, Kp, Ki, S, r, K_e, D_e, one)
    n = len(C[0])
    c = hurwitz.poly_det([[[C[k][i][j] for k in range(4)] for j in range(n)] for i in range(n)], one=one)
    return jnp.stack([x / c[-1] for x in c[::-1]])


def force_abscissa_class(J, M, B, Kp, Ki, S, r, K_e, D_e, eps_rel=env.EPS_REL, certify=False):
    """``(α, max|λ|, class)`` of :func:`force_state_matrix`, with the meaning of
    ``env.spectral_abscissa`` and ``env.stability_class`` (int8: 0 stable, 1 marginal,
    2 unstable); with ``certify``, ``verified`` last (False: recompute with ``eig``).
    One point, no LAPACK: apply ``jax.vmap`` / ``jax.jit`` outside (``eps_rel`` may be
    a traced scalar). Accuracy and speed: :mod:`~kdm_sweep.numerics.hurwitz`."""
    one = hurwitz.opaque_one(J[0, 0])
    return hurwitz.pencil_abscissa_class(force_pencil_lists(J, M, B, Kp, Ki, S, r, K_e, D_e, one), eps_rel, one,
                                         certify)


# --------------------------------------------------------------------------- the kind
class Force(Controller):
    """Force control on the selected components (32): ``τ_c = -C(s) Jᵀ S w_e``."""

    name = "force"
    equation = "(32)"

    def admittance(self, s, p: Point):
        return force_admittance(s, p.J, p.M, p.B, p.Kp, p.Ki, p.S)

    def closed_forms(self, p: Point):
        return modal_closed_forms(force_modal_factors(p.J, p.M, p.B, p.Kp, p.Ki, p.S))

    def realisation(self, p: Point):
        """``x = [q̇; z]``, ``M q̈ = -B q̇ + Ki z + (Jᵀ + Kp Jᵀ S) u``, ``ż = Jᵀ S u``, ``v = J q̇`` (32)."""
        JtS = p.J.T @ p.S
        return pi_realisation(p.M, p.B, p.Ki, jnp.zeros_like(p.M), p.J.T + p.Kp @ JtS, JtS, p.J)

    def nu_function(self, p: Point, fast: bool = True):
        """The structured, certified ν of :mod:`kdm_sweep.numerics.spectral` (n <= 5)."""
        if not fast or p.J.shape[1] > spectral.MAX_N:
            return super().nu_function(p, fast)
        blocks = spectral.force_block_factors(force_modal_factors(p.J, p.M, p.B, p.Kp, p.Ki, p.S), p.J)

        return lambda w: spectral.force_nu_checked(blocks, w)

    def passivity(self, p: Point, omega):
        return force_passivity_fast(p.J, p.M, p.B, p.Kp, p.Ki, p.S, omega, self.tol)

    def passivity_reference(self, p: Point, omega):
        return force_passivity_reference(p.J, p.M, p.B, p.Kp, p.Ki, p.S, omega, self.tol)

    def state_matrix(self, p: Point, r, K_e, D_e):
        return force_state_matrix(p.J, p.M, p.B, p.Kp, p.Ki, p.S, r, K_e, D_e)

    def pencil(self, p: Point, r, K_e, D_e, one=None):
        """The cubic pencil of the module docstring."""
        return force_pencil_lists(p.J, p.M, p.B, p.Kp, p.Ki, p.S, r, K_e, D_e, one)

    def lapack_free(self, stage: str, n: int) -> bool:
        return super().lapack_free(stage, n) or (stage == "passivity" and n <= spectral.MAX_N)

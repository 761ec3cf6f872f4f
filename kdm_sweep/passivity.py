"""Passivity (Property 1 of the paper, SPEC §4).

- ``H(ω) = Y(jω) + Y(jω)^H``
- ``ν(ω) = λ_min(H) / max|λ(H)|`` in [-1, 1], 0 where ``H = 0`` (scale free: for
  S ≠ I the residue term makes ``λ_min(H) ~ -c/ω`` as ω -> 0).
- ``passivity_index = min_ω ν(ω)`` over the grid.
- :func:`property1`: (1) poles ``Re <= 0``; (2) imaginary-axis poles simple with
  Hermitian PSD residues: in closed form at the PI pole ``s = 0`` (eq. (9)); every
  admittance here is strictly proper, so there is no pole at infinity (eq. (10)
  gives ``K_inf = 0``) and (3) at ω -> ∞ reduces, exactly, to the first Markov
  parameter ``lim s Y(s)`` being symmetric PSD (the ``1/ω`` term of ``H``);
  (3) ``ν >= -tol`` on the grid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import admittance as adm
from . import smallmat, spectral
from .smallmat import positive_definite  # noqa: F401  (re-exported)

DEFAULT_TOL = 1e-9


def hermitian_part(Y):
    """``H = Y + Y^H``."""
    return Y + jnp.conj(jnp.swapaxes(Y, -1, -2))


def normalized_min_eig(H):
    """``ν = λ_min(H) / max|λ(H)|`` (0 where ``H = 0``)."""
    lam = jnp.linalg.eigvalsh(H)
    scale = jnp.max(jnp.abs(lam), axis=-1)
    safe = jnp.where(scale > 0, scale, 1.0)
    return jnp.where(scale > 0, lam[..., 0] / safe, 0.0)


def nu_curve(Y_of_s, omega):
    """``ν(ω)`` of ``Y_of_s`` on the grid ``omega`` (vectorised over ω)."""
    Ys = jax.vmap(lambda w: Y_of_s(1j * w))(omega)
    return normalized_min_eig(hermitian_part(Ys))


def hermitian_psd(K, tol=DEFAULT_TOL):
    """True where ``K`` is Hermitian and PSD, both to ``tol`` relative to ``max|K|``:
    ``λ_min(sym K) >= -tol max|K|``, tested as ``sym K + tol max|K| I ≻ 0``."""
    top = jnp.max(jnp.abs(K))
    scale = jnp.where(top > 0, top, 1.0)
    herm = jnp.max(jnp.abs(K - jnp.conj(K.T))) <= tol * top
    return herm & (positive_definite(0.5 * (K + jnp.conj(K.T)) / scale, tol) | (top == 0))


def closed_form_conditions(poles, residue0, markov, tol=DEFAULT_TOL):
    """Conditions (1)-(2) of Property 1 and its ω -> ∞ part (SPEC §4): every finite pole
    other than ``s = 0`` in ``Re s < 0``; the residue at ``s = 0`` and the first Markov
    parameter Hermitian PSD."""
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(poles)))
    poles_ok = jnp.all(jnp.real(poles) < -tol * scale)  # none on the axis but s = 0
    return poles_ok & hermitian_psd(residue0, tol) & hermitian_psd(markov, tol)


def property1(poles, residue0, markov, index, tol=DEFAULT_TOL):
    """Property 1 in full, from closed forms and the grid index (SPEC §4).

    ``poles``: the finite poles other than the PI pole ``s = 0``.
    """
    return closed_form_conditions(poles, residue0, markov, tol) & (index >= -tol)


def grid_index(nu, omega):
    """``(min ν, ω at the min)``."""
    k = jnp.argmin(nu)
    return nu[k], omega[k]


def force_nu(J, M, B, Kp, Ki, S, omega):
    """``ν(ω)`` of ``Y_w`` (32) on the grid ``omega``: the structured path of
    :mod:`kdm_sweep.spectral` where its inertia check certifies it (n <= 3), else
    ``eigvalsh``. (Per point both are evaluated; the sweep avoids that with
    :func:`force_passivity_fast` and a batch-level fallback.)"""
    nu, ok = force_nu_fast(J, M, B, Kp, Ki, S, omega)
    return jnp.where(jnp.all(ok), nu, force_nu_reference(J, M, B, Kp, Ki, S, omega))


def force_nu_fast(J, M, B, Kp, Ki, S, omega):
    """``(ν(ω), verified)`` by the structured path (n <= 3; otherwise eigvalsh, verified).

    ``H`` has a zero ``(6-n)`` block in the basis of ``range(J)``; extremes by Laguerre
    on ``det(x² I - x A - G)`` + Newton on the Schur complement, no eigen-decomposition;
    ``verified``: both extremes within 1e-10 ``||H||_F`` by inertia tests.
    """
    modal = force_modal_factors(J, M, B, Kp, Ki, S)
    if J.shape[1] <= spectral.MAX_N:
        return spectral.force_nu_checked(spectral.force_block_factors(modal, J), omega)
    return normalized_min_eig(force_hermitian_modal(modal, omega)), jnp.ones(omega.shape, bool)


def force_nu_reference(J, M, B, Kp, Ki, S, omega):
    """``ν(ω)`` of ``Y_w`` by ``eigvalsh`` of ``H(ω)`` (the straightforward path)."""
    return normalized_min_eig(force_hermitian_modal(force_modal_factors(J, M, B, Kp, Ki, S), omega))


def modal_closed_forms(modal):
    """``(poles, K0, lim s Y)`` of ``Y = U diag(1/(1 + sλ)) (P0 + P1/s)`` (modal factors):
    ``det(Ms + B) = 0 <=> s = -1/λ``; ``B⁻¹ = V Vᵀ`` gives ``K0 = U P1`` and
    ``M⁻¹ = V Λ⁻¹ Vᵀ`` gives ``lim s Y = U Λ⁻¹ P0``. No solve."""
    lam, U, P0, P1 = modal
    return -1.0 / lam + 0j, U @ P1, U @ (P0 / lam[:, None])


def _force_verdict(nu, modal, omega, tol):
    idx, w = grid_index(nu, omega)
    return idx, w, property1(*modal_closed_forms(modal), idx, tol)


def force_passivity_fast(J, M, B, Kp, Ki, S, omega, tol=DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive, verified)`` of ``Y_w`` (32) by the
    structured path; where ``verified`` is False use :func:`force_passivity_reference`."""
    modal = force_modal_factors(J, M, B, Kp, Ki, S)
    if J.shape[1] <= spectral.MAX_N:
        nu, ok = spectral.force_nu_checked(spectral.force_block_factors(modal, J), omega)
    else:
        nu, ok = normalized_min_eig(force_hermitian_modal(modal, omega)), jnp.ones(omega.shape, bool)
    return (*_force_verdict(nu, modal, omega, tol), jnp.all(ok))


def force_passivity_reference(J, M, B, Kp, Ki, S, omega, tol=DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_w`` with ``eigvalsh``."""
    modal = force_modal_factors(J, M, B, Kp, Ki, S)
    nu = normalized_min_eig(force_hermitian_modal(modal, omega))
    return _force_verdict(nu, modal, omega, tol)


def force_passivity(J, M, B, Kp, Ki, S, omega, tol=DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_w`` (32) (modal evaluation)."""
    *fast, good = force_passivity_fast(J, M, B, Kp, Ki, S, omega, tol)
    ref = force_passivity_reference(J, M, B, Kp, Ki, S, omega, tol)
    return tuple(jnp.where(good, f, r) for f, r in zip(fast, ref))


def joint_torque_passivity(M, B, Kp, Ki, omega, tol=DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_tau`` (20)."""
    nu = nu_curve(lambda s: adm.joint_torque_admittance(s, M, B, Kp, Ki), omega)
    idx, w = grid_index(nu, omega)
    ok = property1(adm.finite_poles(M, B), adm.joint_torque_residue0(B, Ki),
                   adm.joint_torque_markov(M, Kp), idx, tol)
    return idx, w, ok


def joint_torque_passivity_fast(M, B, Kp, Ki, omega, tol=DEFAULT_TOL):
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
    ok = closed_form_conditions(*modal_closed_forms(modal), tol) & index_ok
    return ok, index_ok | jnp.any(fails)


def _verdict(Y_of_s, poles, residue0, markov, omega, tol):
    nu = nu_curve(Y_of_s, omega)
    idx, w = grid_index(nu, omega)
    return idx, w, property1(poles, residue0, markov, idx, tol)


def velocity_passivity(J, M, B, Kp, Ki, omega, tol=DEFAULT_TOL):
    """``(index, ω, passive)`` of ``Y_v`` (16); no pole at s = 0 (Prop. 1: always passive)."""
    return _verdict(lambda s: adm.velocity_admittance(s, J, M, B, Kp, Ki), adm.velocity_poles(M, B, Kp, Ki),
                    jnp.zeros((6, 6)), adm.velocity_markov(J, M), omega, tol)


def damping_force_passivity(J, M, B, Kp, Ki, P, omega, tol=DEFAULT_TOL):
    """``(index, ω, passive)`` of ``Y_D`` (38), ``P = J^T 𝒟 J̃``."""
    return _verdict(lambda s: adm.damping_force_admittance(s, J, M, B, Kp, Ki, P),
                    adm.damping_force_poles(M, B, Kp, Ki, P), jnp.zeros((6, 6)),
                    adm.damping_force_markov(J, M, Kp), omega, tol)


def damping_velocity_passivity(J, M, B, Kp, Ki, W, omega, tol=DEFAULT_TOL):
    """``(index, ω, passive)`` of (47), ``W = J̃^-1 𝒟_-1``."""
    return _verdict(lambda s: adm.damping_velocity_admittance(s, J, M, B, Kp, Ki, W),
                    adm.velocity_poles(M, B, Kp, Ki), jnp.zeros((6, 6)),
                    adm.damping_velocity_markov(J, M, Kp, W), omega, tol)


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


def force_hermitian_modal(factors, omega):
    """``H(ω) = Y_w(jω) + Y_w(jω)^H`` for every ω from :func:`force_modal_factors`."""
    lam, U, P0, P1 = factors
    s = 1j * omega[:, None]
    d = 1.0 / (1.0 + s * lam[None, :])  # (W, n)
    X = P0[None] + P1[None] / s[..., None]  # (W, n, 6)
    Y = jnp.einsum("ik,wk,wkj->wij", U, d, X)
    return hermitian_part(Y)

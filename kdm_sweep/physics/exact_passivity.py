"""Property 1's condition (3), ``H(ω) ⪰ 0`` for every ω > 0, decided without a frequency
grid; and the passivity index refined between grid points (SPEC §4, docs/notes.md).

Every kind gives a realisation ``Y(s) = C (sI - A)^-1 Bm`` (strictly proper, 2n states,
:meth:`kdm_sweep.controllers.Controller.realisation`). On the imaginary axis
``H(ω) = Φ(jω)`` for the para-Hermitian ::

    Φ(s) = C (sI - A)^-1 Bm - Bmᵀ (sI + Aᵀ)^-1 Cᵀ,   Ā = diag(A, -Aᵀ), B̄ = [Bm; -Cᵀ], C̄ = [C, Bmᵀ], D̄ = 0

1. **Range.** ``col H(ω) ⊆ R = col C + col Bmᵀ`` for every ω, so ``H ⪰ 0`` iff
   ``Qᵀ H Q ⪰ 0`` for an orthonormal basis ``Q`` of ``R`` (:func:`range_basis`). The
   directions outside ``R`` (e.g. the ``6 - n`` of ``range J`` for S = I) are padded
   with a constant ``c I``: they add no zeros.
2. **Zeros.** An eigenvalue of ``H(ω)`` changes sign only where ``det Φ_R(jω) = 0``.
   ``D̄ = 0``, so the zeros are taken after the Möbius map ``s = σ + 1/p`` (σ off both
   axes), which makes the feedthrough ``D̂ = Φ_R(σ)`` regular: with ``F = (σI - Ā)^-1``,
   ``Φ_R(σ + 1/p) = D̂ + Ĉ (pI - Â)^-1 B̂``, ``Â = -F``, ``B̂ = F B̄``, ``Ĉ = -C̄ F``, and
   the zeros are ``p = eig(Â - B̂ D̂^-1 Ĉ)`` (4n of them; ``p = 0`` is ``s = ∞``).
3. **Verdict.** The breakpoints ``|Im s_i|`` of *every* zero (off-axis zeros only add
   breakpoints, so no tolerance decides which zeros lie on the axis), clipped to
   ``[ω_lo, ω_hi]``, cut the axis into intervals on each of which the inertia of ``H`` is
   constant; ν is tested once inside each (geometric mean). Outside
   ``[ω_lo, ω_hi] = [min(ω_1, |λ|_min)/100, 100 max(ω_W, |λ|_max)]`` (λ: the poles) the
   closed forms at 0 and ∞ decide, as on the grid. ``certified`` is False where
   ``D̂`` is singular to ``RCOND`` (``Φ_R`` singular for every s); the verdict there is
   the grid's.
4. **Index.** ν is minimised by golden-section search in ``log ω`` inside the band
   ``[ω_1, ω_W]``: in the two grid cells around the grid's minimum, and in the interval
   (between breakpoints) with the lowest tested ν. The index is the least of those, the
   tested points in the band and the grid minimum: a refinement only moves it towards
   the infimum.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import passivity as pas

__all__ = ["range_basis", "popov_zeros", "reference_nu", "exact_verdict", "RCOND", "GOLDEN_ITERS", "BAND_PAD",
           "SIGMA_DIRECTION"]

RCOND = 1e-10  # D̂ = Φ_R(σ) regular to this (1-norm-free: σ_min / σ_max)
GOLDEN_ITERS = 20  # bracket x 0.618^20 = 7e-5 of its log width: ν within ~1e-8 of a smooth minimum
BAND_PAD = 100.0  # [ω_lo, ω_hi]: the grid and the poles, two decades wider on each side
SIGMA_DIRECTION = 0.6 + 0.8j  # σ = ρ (0.6 + 0.8j): off the real axis (real poles) and the imaginary one


def range_basis(C, Bm, rtol=1e-10):
    """``(Q, keep)``: eigenvectors ``Q`` (m x m) of ``Ĉ Ĉᵀ + B̂ᵀ B̂`` (each scaled to max 1);
    the columns with ``keep`` span ``col C + col Bmᵀ ⊇ col H(ω)``."""
    Cn = C / jnp.maximum(jnp.max(jnp.abs(C)), jnp.finfo(C.dtype).tiny)
    Bn = Bm / jnp.maximum(jnp.max(jnp.abs(Bm)), jnp.finfo(Bm.dtype).tiny)
    g, Q = jnp.linalg.eigh(Cn @ Cn.T + Bn.T @ Bn)
    return Q, g > rtol * g[-1]


def popov_zeros(A, Bm, C):
    """``(s, rcond)``: the finite and infinite zeros of ``Φ_R`` (4n complex values, ``inf``
    for ``s = ∞``) and the reciprocal condition of ``D̂ = Φ_R(σ)`` (module docstring)."""
    N = A.shape[0]
    Q, keep = range_basis(C, Bm)
    Qk = Q * keep[None, :]
    Bbar = jnp.concatenate([Bm @ Qk, -C.T @ Qk], axis=0)  # 2N x m
    Cbar = jnp.concatenate([Qk.T @ C, Qk.T @ Bm.T], axis=1)  # m x 2N
    rho = jnp.maximum(jnp.sqrt(jnp.sum(A * A) / N), 1e-6)
    sigma = rho * SIGMA_DIRECTION
    eye = jnp.eye(N, dtype=complex)
    F1, F2 = jnp.linalg.inv(sigma * eye - A), jnp.linalg.inv(sigma * eye + A.T)
    Z = jnp.zeros((N, N), complex)
    F = jnp.block([[F1, Z], [Z, F2]])
    D0 = Cbar @ F @ Bbar
    pad = jnp.maximum(jnp.max(jnp.abs(D0)), jnp.finfo(A.dtype).tiny)
    Dh = D0 + jnp.diag(jnp.where(keep, 0.0, pad))
    sv = jnp.linalg.svd(Dh, compute_uv=False)
    rcond = sv[-1] / jnp.maximum(sv[0], jnp.finfo(A.dtype).tiny)
    p = jnp.linalg.eigvals(-F + F @ Bbar @ jnp.linalg.solve(Dh, Cbar @ F))
    s = jnp.where(p == 0, jnp.inf + 0j, sigma + 1.0 / jnp.where(p == 0, 1.0, p))
    return s, rcond


def _golden_points(a, b):
    """The two interior points of a golden-section bracket ``[a, b]``."""
    g = 0.5 * (jnp.sqrt(5.0) - 1.0)
    return b - g * (b - a), a + g * (b - a)


def reference_nu(Y_of_s):
    """``ω -> (ν(ω), True)`` by ``eigvalsh`` of ``H(ω)``."""
    return lambda w: (pas.normalized_min_eig(pas.hermitian_part(Y_of_s(1j * w))), jnp.asarray(True))


def exact_verdict(nu, realisation, closed_forms, omega, grid, tol=pas.DEFAULT_TOL, iters=GOLDEN_ITERS):
    """``(passivity_index, passivity_omega, passive, certified, verified)`` (module docstring).

    ``nu``: ``ω -> (ν(ω), verified)`` (:func:`reference_nu`, or a kind's certified fast
    path: where ``verified`` is False the engine recomputes the point with the reference);
    ``realisation``: ``(A, Bm, C)`` of the admittance; ``closed_forms``:
    ``(poles, K0, lim s Y)``; ``omega``: the sweep's grid (ascending); ``grid``: the grid
    verdict ``(index, ω at the min, passive)`` of the same point.
    """
    g_index, g_omega, g_passive = grid
    w1, wW = omega[0], omega[-1]
    poles = jnp.abs(closed_forms[0])
    poles = jnp.where(poles > 0, poles, w1)
    lo, hi = jnp.minimum(w1, jnp.min(poles)) / BAND_PAD, jnp.maximum(wW, jnp.max(poles)) * BAND_PAD

    s, rcond = popov_zeros(*realisation)
    b = jnp.abs(jnp.imag(s))
    b = jnp.where(jnp.isfinite(b), jnp.clip(b, lo, hi), hi)
    b = jnp.sort(jnp.concatenate([jnp.stack([lo, hi]), b]))
    mids = jnp.sqrt(b[:-1] * b[1:])
    tests = jnp.concatenate([mids, jnp.stack([lo, hi])])
    nt = tests.shape[0]
    in_band = (mids >= w1) & (mids <= wW)

    k = jnp.argmin(jnp.abs(omega - g_omega))
    la = jnp.log(omega[jnp.maximum(k - 1, 0)])
    ha = jnp.log(omega[jnp.minimum(k + 1, omega.shape[0] - 1)])
    c_a, d_a = _golden_points(la, ha)
    fill = jnp.concatenate([tests, jnp.exp(jnp.stack([c_a, d_a]))])
    n_fill = -(-fill.shape[0] // 2)
    fill = jnp.concatenate([fill, jnp.full(2 * n_fill - fill.shape[0], lo)])
    f = jax.vmap(nu)  # called once per step of one loop: a single compiled copy of ν
    g = 0.5 * (jnp.sqrt(5.0) - 1.0)

    def second_bracket(buf):
        i = jnp.argmin(jnp.where(in_band, buf[:nt - 2], jnp.inf))
        lb = jnp.log(jnp.clip(b[i], w1, wW))
        hb = jnp.maximum(lb, jnp.log(jnp.clip(b[i + 1], w1, wW)))
        return lb, hb

    # One loop: steps < n_fill evaluate the tests and the first bracket's start, two points
    # a step; step n_fill starts the second bracket (the tested interval of lowest ν); then
    # ``iters`` golden steps on both brackets at once.
    def body(step, st):
        buf, okb, A, B, C, D, FC, FD, ok = st
        lb, hb = second_bracket(buf)
        c_b, d_b = _golden_points(lb, hb)
        left = FC < FD
        A2, B2 = jnp.where(left, A, C), jnp.where(left, D, B)
        X = jnp.where(left, B2 - g * (B2 - A2), A2 + g * (B2 - A2))
        p1, p2 = step < n_fill, step == n_fill
        pts = jnp.where(p1, jax.lax.dynamic_slice(fill, (2 * jnp.minimum(step, n_fill - 1),), (2,)),
                        jnp.where(p2, jnp.exp(jnp.stack([c_b, d_b])), jnp.exp(X)))
        v, okv = f(pts)
        at = (2 * jnp.minimum(step, n_fill - 1),)
        buf = jnp.where(p1, jax.lax.dynamic_update_slice(buf, v, at), buf)
        okb = jnp.where(p1, jax.lax.dynamic_update_slice(okb, okv, at), okb)
        # phase 2: start both brackets; phase 3: one golden step
        init = (jnp.stack([la, lb]), jnp.stack([ha, hb]), jnp.stack([c_a, c_b]), jnp.stack([d_a, d_b]),
                jnp.stack([buf[nt], v[0]]), jnp.stack([buf[nt + 1], v[1]]))
        Cn, Dn = jnp.where(left, X, D), jnp.where(left, C, X)
        FCn, FDn = jnp.where(left, v, FD), jnp.where(left, FC, v)
        new = (A2, B2, Cn, Dn, FCn, FDn)
        old = (A, B, C, D, FC, FD)
        out = tuple(jnp.where(p2, i_, jnp.where(p1, o_, n_)) for i_, o_, n_ in zip(init, old, new))
        ok = ok & jnp.where(p1, True, jnp.all(okv)) & jnp.where(p2, okb[nt] & okb[nt + 1], True)
        return (buf, okb) + out + (ok,)

    z2 = jnp.zeros(2)
    st = (jnp.zeros(2 * n_fill), jnp.ones(2 * n_fill, bool), z2, z2, z2, z2, z2, z2, jnp.asarray(True))
    buf, okb, A, B, C, D, FC, FD, ok = jax.lax.fori_loop(0, n_fill + 1 + iters, body, st)
    t_nu, t_ok = buf[:nt], okb[:nt]
    certified = (rcond > RCOND) & jnp.all(jnp.isfinite(t_nu))
    passive = jnp.where(certified, g_passive & jnp.all(t_nu >= -tol), g_passive)
    left = FC < FD
    gmin, gw = jnp.where(left, FC, FD), jnp.exp(jnp.where(left, C, D))
    cand = jnp.concatenate([jnp.stack([g_index]), gmin, jnp.where(in_band, t_nu[:-2], jnp.inf)])
    where = jnp.concatenate([jnp.stack([g_omega]), gw, mids])
    j = jnp.argmin(cand)
    return cand[j], where[j], passive, certified, ok & jnp.all(t_ok)

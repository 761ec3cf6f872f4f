"""Property 1's condition (3), ``H(ω) ⪰ 0`` for every ``0 < ω < ∞``, decided without a
frequency grid, and the global passivity index over the band (docs/format.md §4,
docs/notes.md "Property 1").

Every kind gives a realisation ``Y(s) = C (sI - A)^-1 Bm`` (strictly proper, 2n states,
:meth:`kdm_sweep.controllers.Controller.realisation`). On the imaginary axis
``H(ω) = Φ(jω)`` for the para-Hermitian ::

    Φ(s) = C (sI - A)^-1 Bm - Bmᵀ (sI + Aᵀ)^-1 Cᵀ,   Ā = diag(A, -Aᵀ), B̄ = [Bm; -Cᵀ], C̄ = [C, Bmᵀ], D̄ = 0

**Verdict** (:func:`exact_verdict`, run only where the grid verdict is passive: it can
only remove passivity, :func:`skipped_verdict` elsewhere).

1. *Range.* ``col H(ω) ⊆ R = col C + col Bmᵀ`` for every ω, so ``H ⪰ 0`` iff
   ``Qᵀ H Q ⪰ 0`` for an orthonormal basis ``Q`` of ``R`` (:func:`range_basis`); the
   directions outside ``R`` are padded with a constant ``c I`` (they add no zeros).
2. *Breakpoints.* An eigenvalue of ``H(ω)`` changes sign only where
   ``det Φ_R(jω) = 0``. ``D̄ = 0``, so the zeros are taken after the Möbius map
   ``s = σ + 1/p`` (σ off both axes): ``p = eig(Â - B̂ D̂^-1 Ĉ)``, 4n of them
   (:func:`popov_zeros`). ``|Im s|`` of *every* zero off the real axis is a breakpoint
   (an off-axis zero only adds one); none is clipped to the grid: the breakpoints in
   ``[ω_lo, ω_hi] = [min(ω_1, |λ|_min) / BAND_PAD, BAND_PAD · max(ω_W, |λ|_max)]``
   (λ the poles, ``BAND_PAD = 1e4``) cut it into intervals of constant inertia, and
   ν is tested once inside each (geometric mean) and at both ends.
3. *Tails.* ``(0, ω_lo)`` and ``(ω_hi, ∞)`` are decided by the expansions: at ∞
   ``H(ω) = H_1/ω + H_2/ω² + O(ω⁻³)``, ``H_1 = -j(M_1 - M_1ᵀ)``,
   ``H_2 = -(M_2 + M_2ᵀ)``, ``M_k = C A^(k-1) Bm`` (Markov parameters): ``H_1 = 0`` and
   ``M_1 ⪰ 0`` (closed forms), ``H_2 ⪰ 0`` (:func:`tail_conditions`), and where
   ``H_2`` is singular the next terms' sign is the one ν has at ``ω_hi``, already in
   the ``1/ω²`` regime; at 0 the residue ``K_0`` Hermitian PSD (the ``1/ω`` term,
   closed forms) and ν at ``ω_lo``.
4. ``certified`` is False where ``D̂`` is singular to ``RCOND`` (``Φ_R`` singular
   for every s): the breakpoints are then unknown and the verdict rests on the grid,
   the tails and the band's end tests.

**Index** (:func:`refined_index`, every defined point, in the grid stage). ν is
sampled on the grid plus :data:`SAMPLES_PER_DECADE` points per decade where the
grid is coarser (:func:`index_plan`, static); the ``INDEX_BASINS`` lowest local
minima of the samples (each a basin) are refined by golden-section search in
``log ω`` over their two neighbouring cells, ``GOLDEN_ITERS`` steps, then one
parabolic step through the best three points. The index is the least value
evaluated, so it only moves towards the infimum; the verdict stage's in-band tests
may lower it further.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import passivity as pas

__all__ = ["range_basis", "popov_zeros", "zeros_inputs", "breakpoints_host", "reference_nu", "exact_verdict",
           "skipped_verdict", "tail_conditions",
           "IndexPlan", "index_plan", "index_lanes", "refined_index", "RCOND", "GOLDEN_ITERS", "BAND_PAD", "SIGMA_DIRECTION",
           "SAMPLES_PER_DECADE", "INDEX_BASINS", "REAL_ZERO_REL"]

RCOND = 1e-10  # D̂ = Φ_R(σ) regular to this (σ_min / σ_max)
GOLDEN_ITERS = 12  # bracket x 0.618^12 = 3e-3 of its log width, then one parabolic step
INDEX_BASINS = 2  # local minima of the samples refined per point
SAMPLES_PER_DECADE = 10  # the index's samples: the grid, refined to at least this density
BAND_PAD = 1e4  # [ω_lo, ω_hi]: the grid and the poles, four decades wider on each side
SIGMA_DIRECTION = 0.6 + 0.8j  # σ = ρ (0.6 + 0.8j): off the real axis (real poles) and the imaginary one
REAL_ZERO_REL = 1e-8  # a zero with |Im s| <= this |s| is on the real axis (no breakpoint)


def range_basis(C, Bm, rtol=1e-10):
    """``(Q, keep)``: eigenvectors ``Q`` (m x m) of ``Ĉ Ĉᵀ + B̂ᵀ B̂`` (each scaled to max 1);
    the columns with ``keep`` span ``col C + col Bmᵀ ⊇ col H(ω)``. NumPy, stacked over
    leading axes."""
    tiny = np.finfo(float).tiny
    Cn = C / np.maximum(np.abs(C).max(axis=(-2, -1), keepdims=True), tiny)
    Bn = Bm / np.maximum(np.abs(Bm).max(axis=(-2, -1), keepdims=True), tiny)
    g, Q = np.linalg.eigh(Cn @ _T(Cn) + _T(Bn) @ Bn)
    return Q, g > rtol * g[..., -1:]


def _T(X):
    return np.swapaxes(X, -1, -2)


def _zeros_numpy(A, Bm, C):
    """:func:`popov_zeros` in NumPy on stacks of realisations (leading axes)."""
    A, Bm, C = (np.asarray(x, float) for x in (A, Bm, C))
    N = A.shape[-1]
    Q, keep = range_basis(C, Bm)
    Qk = Q * keep[..., None, :]
    Bbar = np.concatenate([Bm @ Qk, -_T(C) @ Qk], axis=-2)  # 2N x m
    Cbar = np.concatenate([_T(Qk) @ C, _T(Qk) @ _T(Bm)], axis=-1)  # m x 2N
    rho = np.maximum(np.sqrt(np.sum(A * A, axis=(-2, -1)) / N), 1e-6)
    sigma = (rho * SIGMA_DIRECTION)[..., None, None]
    eye = np.eye(N)
    F1, F2 = np.linalg.inv(sigma * eye - A), np.linalg.inv(sigma * eye + _T(A))
    Z = np.zeros(F1.shape, complex)
    F = np.concatenate([np.concatenate([F1, Z], -1), np.concatenate([Z, F2], -1)], -2)
    D0 = Cbar @ F @ Bbar
    pad = np.maximum(np.abs(D0).max(axis=(-2, -1)), np.finfo(float).tiny)
    Dh = D0 + np.where(keep, 0.0, pad[..., None])[..., None, :] * np.eye(D0.shape[-1])
    sv = np.linalg.svd(Dh, compute_uv=False)
    rcond = sv[..., -1] / np.maximum(sv[..., 0], np.finfo(float).tiny)
    with np.errstate(all="ignore"):
        p = np.linalg.eigvals(-F + F @ Bbar @ np.linalg.solve(Dh, Cbar @ F))
        s = np.where(p == 0, np.inf + 0j, sigma[..., 0] + 1.0 / np.where(p == 0, 1.0, p))
    return s.astype(complex), rcond.astype(float)


def popov_zeros(A, Bm, C):
    """``(s, rcond)``: the finite and infinite zeros of ``Φ_R`` (4n complex values, ``inf``
    for ``s = ∞``) and the reciprocal condition of ``D̂ = Φ_R(σ)`` (module docstring).
    NumPy (its LAPACK), stacked over leading axes: it runs on the host between the two
    compiled kernels of the exact test (:func:`breakpoints_host`), never inside one
    (XLA:CPU's batched LAPACK deadlocks sporadically, docs/notes.md)."""
    return _zeros_numpy(A, Bm, C)


def zeros_inputs(realisation, closed_forms, omega):
    """``(A, Bm, C, ω_lo, ω_hi)`` of a point: what :func:`breakpoints_host` needs (compiled,
    LAPACK-free where the kind's realisation and closed forms are)."""
    lo, hi = _band(closed_forms, omega)
    return (*realisation, lo, hi)


def breakpoints_host(A, Bm, C, lo, hi):
    """``(b, rcond)`` for stacks of points (NumPy): ``b`` the sorted breakpoints in
    ``[ω_lo, ω_hi]`` (4n of them, a zero on the real axis, at ∞ or beyond the band counted
    at ``ω_hi``) with ``ω_lo`` and ``ω_hi`` themselves, ``rcond`` that of ``D̂`` (0 for a
    realisation that is not finite)."""
    A, Bm, C, lo, hi = (np.asarray(x, float) for x in (A, Bm, C, lo, hi))
    good = (np.isfinite(A).all(axis=(-2, -1)) & np.isfinite(Bm).all(axis=(-2, -1))
            & np.isfinite(C).all(axis=(-2, -1)) & np.isfinite(lo) & np.isfinite(hi) & (lo > 0))
    g3 = good[..., None, None]
    s, rcond = _zeros_numpy(np.where(g3, A, -np.eye(A.shape[-1])), np.where(g3, Bm, 0.0), np.where(g3, C, 0.0))
    lo, hi = np.where(good, lo, 1.0), np.where(good, hi, 1.0)
    with np.errstate(invalid="ignore"):
        im = np.abs(s.imag)
        off_real = np.isfinite(im) & (im > REAL_ZERO_REL * np.abs(s))
    b = np.where(off_real, np.clip(np.where(off_real, im, 1.0), lo[..., None], hi[..., None]), hi[..., None])
    b = np.sort(np.concatenate([lo[..., None], hi[..., None], b], axis=-1), axis=-1)
    return b, np.where(good, rcond, 0.0)


def reference_nu(Y_of_s):
    """``ω (array) -> (ν(ω), verified)`` by ``eigvalsh`` of ``H(ω)`` (always verified)."""
    return lambda w: (pas.nu_curve(Y_of_s, w), jnp.ones(w.shape, bool))


def tail_conditions(realisation, tol=pas.DEFAULT_TOL):
    """``H_2 = -(M_2 + M_2ᵀ) ⪰ 0`` with ``M_2 = C A Bm``: the ``1/ω²`` term of ``H`` at
    ω -> ∞, necessary once ``H_1 = -j(M_1 - M_1ᵀ)`` vanishes (the closed form tests
    that). The PSD test is relative to ``max(max|H_2|, ρ max|M_1|)`` (ρ: the RMS size of
    A, the frequency scale), so a term that vanishes but for rounding passes."""
    A, Bm, C = realisation
    M1 = C @ Bm
    M2 = C @ (A @ Bm)
    H2 = -(M2 + M2.T)
    rho = jnp.sqrt(jnp.sum(A * A) / A.shape[0])
    scale = jnp.maximum(jnp.max(jnp.abs(H2)), rho * jnp.max(jnp.abs(M1)))
    scale = jnp.where(scale > 0, scale, 1.0)
    return pas.positive_definite(H2 / scale, tol)


def _band(closed_forms, omega):
    """``(ω_lo, ω_hi)`` of the module docstring."""
    w1, wW = omega[0], omega[-1]
    poles = jnp.abs(closed_forms[0])
    poles = jnp.where(poles > 0, poles, w1)
    return jnp.minimum(w1, jnp.min(poles)) / BAND_PAD, jnp.maximum(wW, jnp.max(poles)) * BAND_PAD


def exact_verdict(nu, realisation, omega, grid, zeros, tol=pas.DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive, certified, verified)`` at a point whose
    grid verdict is passive (module docstring, "Verdict").

    ``nu``: ``ω (array) -> (ν, verified)`` (:func:`reference_nu`, or a kind's certified
    fast path: where ``verified`` is False the engine recomputes the point with the
    reference); ``realisation``: ``(A, Bm, C)``; ``omega``: the sweep's grid (ascending);
    ``grid``: the grid stage's ``(index_grid, ω, passive_grid, index, ω at the index)`` at
    the same point; ``zeros``: its ``(b, rcond)`` from :func:`breakpoints_host`.
    """
    _, _, g_passive, r_index, r_omega = grid
    b, rcond = zeros
    mids = jnp.sqrt(b[:-1] * b[1:])
    tests = jnp.concatenate([mids, b[:1], b[-1:]])  # between the breakpoints; ω_lo, ω_hi
    t_nu, t_ok = nu(tests)
    certified = (rcond > RCOND) & jnp.all(jnp.isfinite(t_nu))
    t_nu = jnp.where(jnp.isfinite(t_nu), t_nu, 0.0)
    band_tests = jnp.all(t_nu[-2:] >= -tol)  # ω_lo, ω_hi: valid whatever the zeros
    passive = g_passive & tail_conditions(realisation, tol) & band_tests & (~certified | jnp.all(t_nu >= -tol))
    in_band = (tests >= omega[0]) & (tests <= omega[-1])
    cand = jnp.concatenate([jnp.stack([r_index]), jnp.where(in_band, t_nu, jnp.inf)])
    where = jnp.concatenate([jnp.stack([r_omega]), tests])
    j = jnp.argmin(cand)  # first of equal values: the grid stage's index wins a tie
    return cand[j], where[j], passive, certified, jnp.all(t_ok)


def skipped_verdict(grid):
    """The exact stage's outputs where the grid verdict is not passive (NumPy, per point
    arrays): a refinement could only remove passivity, so the grid's 0 is final and
    certified; the index is the grid stage's refined one."""
    _, _, g_passive, r_index, r_omega = grid[:5]
    return [np.asarray(r_index), np.asarray(r_omega), np.zeros_like(np.asarray(g_passive)),
            np.ones_like(np.asarray(g_passive))]


# --------------------------------------------------------------------------- the index
class IndexPlan(NamedTuple):
    """The index's samples (static): ``samples`` (ascending, ⊇ the grid), ``grid`` the
    positions of the grid points in it."""

    samples: np.ndarray
    grid: np.ndarray


def index_plan(omega, density=SAMPLES_PER_DECADE) -> IndexPlan:
    """The grid, each cell wider than ``1/density`` decade cut into equal log steps."""
    omega = np.asarray(omega, float)
    pts, where = [omega[:1]], [0]
    for a, b in zip(omega[:-1], omega[1:]):
        k = max(1, int(np.ceil(np.log10(b / a) * density - 1e-9)))
        inner = np.exp(np.linspace(np.log(a), np.log(b), k + 1)[1:-1])
        pts += [inner, np.array([b])]
        where.append(where[-1] + len(inner) + 1)
    return IndexPlan(np.concatenate(pts), np.asarray(where))


def index_lanes(plan: IndexPlan, basins=INDEX_BASINS, iters=GOLDEN_ITERS) -> int:
    """ν evaluations per point of the grid stage with the index (samples, then the
    brackets' start, golden steps and parabolic step): sizes its calls."""
    return len(plan.samples) + basins * (iters + 3)


def _local_minima(v):
    """True at the samples no larger than their neighbours (ends: one neighbour)."""
    left = jnp.concatenate([jnp.array([True]), v[1:] <= v[:-1]])
    right = jnp.concatenate([v[:-1] <= v[1:], jnp.array([True])])
    return left & right


def refined_index(nu, plan: IndexPlan, values, iters=GOLDEN_ITERS, basins=INDEX_BASINS):
    """``(index, ω at the index, verified)``: the least ν found over the band
    ``[samples[0], samples[-1]]`` (module docstring, "Index"). ``values``: ν at the samples
    (finite). Golden-section search on ``basins`` brackets at once, then a parabolic step."""
    w_s = jnp.asarray(plan.samples)
    x = jnp.log(w_s)
    ns = x.shape[0]
    v = values
    cand = jnp.where(_local_minima(v), v, jnp.inf)
    picks = []
    for _ in range(basins):  # the lowest local minima, lowest first (first index on ties)
        i = jnp.argmin(cand)
        picks.append(i)
        cand = cand.at[i].set(jnp.inf)
    i = jnp.stack(picks)
    ia, ib = jnp.maximum(i - 1, 0), jnp.minimum(i + 1, ns - 1)
    A, B, FA, FB = x[ia], x[ib], v[ia], v[ib]
    g = 0.5 * (jnp.sqrt(5.0) - 1.0)
    C, D = B - g * (B - A), A + g * (B - A)
    FCD, ok0 = nu(jnp.exp(jnp.concatenate([C, D])))
    FC, FD = FCD[:basins], FCD[basins:]

    def step(_, st):
        A, B, C, D, FA, FB, FC, FD, ok = st
        left = FC < FD  # the minimum is in [A, D]
        A2, B2 = jnp.where(left, A, C), jnp.where(left, D, B)
        FA2, FB2 = jnp.where(left, FA, FC), jnp.where(left, FD, FB)
        X = jnp.where(left, B2 - g * (B2 - A2), A2 + g * (B2 - A2))
        FX, okx = nu(jnp.exp(X))
        Cn, Dn = jnp.where(left, X, D), jnp.where(left, C, X)
        FCn, FDn = jnp.where(left, FX, FD), jnp.where(left, FC, FX)
        return A2, B2, Cn, Dn, FA2, FB2, FCn, FDn, ok & jnp.all(okx)

    A, B, C, D, FA, FB, FC, FD, ok = jax.lax.fori_loop(0, iters, step, (A, B, C, D, FA, FB, FC, FD, jnp.all(ok0)))
    # one parabolic step through the best interior point and its neighbours, kept inside them
    left = FC <= FD
    x0, x1, x2 = jnp.where(left, A, C), jnp.where(left, C, D), jnp.where(left, D, B)
    f0, f1, f2 = jnp.where(left, FA, FC), jnp.where(left, FC, FD), jnp.where(left, FD, FB)
    num = (x1 - x0) ** 2 * (f1 - f2) - (x1 - x2) ** 2 * (f1 - f0)
    den = (x1 - x0) * (f1 - f2) - (x1 - x2) * (f1 - f0)
    xp = x1 - 0.5 * num / jnp.where(den != 0, den, 1.0)
    xp = jnp.where((den != 0) & jnp.isfinite(xp), jnp.clip(xp, x0, x2), x1)
    FP, okp = nu(jnp.exp(xp))
    pts = jnp.concatenate([w_s, jnp.exp(jnp.concatenate([C, D, xp]))])
    vals = jnp.concatenate([v, FC, FD, FP])
    vals = jnp.where(jnp.isfinite(vals), vals, jnp.inf)
    j = jnp.argmin(vals)  # the first of equal values: the samples (grid) first
    return vals[j], pts[j], ok & jnp.all(okp)

"""Batched extreme eigenvalues of small Hermitian matrices (cyclic Jacobi).

The passivity index needs ``λ_min`` and ``max|λ|`` of millions of small (k <= 6)
Hermitian matrices. ``jax.vmap(jnp.linalg.eigvalsh)`` lowers to one LAPACK call
per matrix. Here the *batch* is the vector dimension instead: every matrix element
is its own ``(batch,)`` array (real diagonal entries, real and imaginary parts of
the upper off-diagonal entries) and the cyclic Jacobi method is unrolled over all
pairs ``(p, q)`` with elementwise ``jnp`` operations only, so XLA fuses it into a
few vectorised loops (no LAPACK, no scatter updates).

Rotation for the pair ``(p, q)`` (``a_pq = |a_pq| e^{iφ}``): the diagonal phase
``D = diag(.., e^{-iφ} at q, ..)`` makes ``(Dᴴ A D)_pq = |a_pq|`` real, then the
real rotation ``[[c, s], [-s, c]]`` with
``t = sign(τ) / (|τ| + sqrt(1 + τ²))``, ``τ = (a_qq - a_pp) / (2|a_pq|)``
zeroes it. ``t`` is evaluated in the equivalent division-free-in-``a_pq`` form
``t = 2|a_pq| sgn(δ) / (|δ| + sqrt(δ² + 4|a_pq|²))``, ``δ = a_qq - a_pp``
(``sgn(0) = +1``), which needs no guard for tiny ``a_pq``; ``a_pq = 0`` gives
``t = 0`` (identity rotation, unit phase).

Each matrix is first scaled by a power of two (exact) so its largest entry is in
``[0.5, 1)``; this keeps every intermediate square far from over/underflow for any
input scale, and the eigenvalues are scaled back exactly.

Sweeps: :data:`DEFAULT_SWEEPS` = 6 for k = 6 (fewer for smaller k, see
:func:`default_sweeps`). Measured on 10^5 random 6×6 Hermitian matrices
(including rank-deficient, clustered and repeated-eigenvalue families): after 5
sweeps the worst ``|Δλ| / max|λ|`` against LAPACK is ~1e-13 for the hardest
(clustered) family, after 6 sweeps it is at the rounding floor (~3e-15 worst,
typical 5e-16); more sweeps change nothing. See ``tests/test_fastpath.py``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "DEFAULT_SWEEPS", "default_sweeps", "jacobi_extremes_split", "hermitian_extremes",
    "symmetric_extremes", "normalized_min_eig_fast", "normalized_min_eig_fast_chunked",
]

DEFAULT_SWEEPS = 6


def default_sweeps(k):
    """Fixed sweep count reaching the rounding floor for ``k × k`` (measured)."""
    return {1: 0, 2: 1, 3: 4, 4: 5, 5: 6}.get(k, DEFAULT_SWEEPS)


def _pairs(k):
    return [(p, q) for p in range(k - 1) for q in range(p + 1, k)]


def _sweep(d, re, im):
    """One cyclic sweep over all pairs ``(p, q)``; lists in, new lists out."""
    k = len(d)
    d = list(d)
    keys = _pairs(k)
    re = dict(zip(keys, re))
    cplx = im is not None
    im = dict(zip(keys, im)) if cplx else None

    def get(r, c):  # A_rc as (re, im or None)
        if r < c:
            return re[(r, c)], (im[(r, c)] if cplx else None)
        return re[(c, r)], (-im[(c, r)] if cplx else None)

    def put(r, c, x, y):
        if r < c:
            re[(r, c)] = x
            if cplx:
                im[(r, c)] = y
        else:
            re[(c, r)] = x
            if cplx:
                im[(c, r)] = -y

    for p, q in keys:
        # Materialise the pivot inputs (see the barrier below).
        if cplx:
            x, y, d[p], d[q] = jax.lax.optimization_barrier(
                (re[(p, q)], im[(p, q)], d[p], d[q]))
        else:
            x, d[p], d[q] = jax.lax.optimization_barrier((re[(p, q)], d[p], d[q]))
        if cplx:
            ab2 = x * x + y * y
            ab = jnp.sqrt(ab2)
        else:
            ab2 = x * x
            ab = jnp.abs(x)
        nz = ab > 0
        delta = d[q] - d[p]
        den = jnp.abs(delta) + jnp.sqrt(delta * delta + 4.0 * ab2)
        sgn = jnp.where(delta < 0, -1.0, 1.0)
        t = jnp.where(nz, (2.0 * sgn) * ab / jnp.where(nz, den, 1.0), 0.0)
        c = jax.lax.rsqrt(1.0 + t * t)
        s = t * c
        tab = t * ab
        # phase e^{-iφ} = conj(a_pq)/|a_pq| (1 where a_pq = 0), folded into c and s
        if cplx:
            inv = jnp.where(nz, 1.0 / jnp.where(nz, ab, 1.0), 0.0)
            ph_re = jnp.where(nz, x * inv, 1.0)
            ph_im = -y * inv
            u_re, u_im = c * ph_re, c * ph_im   # c e^{-iφ}
            v_re, v_im = s * ph_re, s * ph_im   # s e^{-iφ}
        else:
            ph = jnp.where(x < 0, -1.0, 1.0)
            u_re, v_re = c * ph, s * ph
        # Materialise the rotation once: XLA may otherwise recompute (duplicate) it in
        # several fusions, and with FMA contraction each copy can round differently;
        # the phase of a rounding-level a_pq is O(1)-sensitive to that, and mixing
        # copies makes the transformation non-unitary.
        if cplx:
            tab, c, s, u_re, u_im, v_re, v_im = jax.lax.optimization_barrier(
                (tab, c, s, u_re, u_im, v_re, v_im))
        else:
            tab, c, s, u_re, v_re = jax.lax.optimization_barrier((tab, c, s, u_re, v_re))
        d[p] = d[p] - tab
        d[q] = d[q] + tab
        for r in range(k):
            if r == p or r == q:
                continue
            a_re, a_im = get(r, p)
            b_re, b_im = get(r, q)
            if cplx:
                # A_rp' = c A_rp - s e^{-iφ} A_rq ;  A_rq' = s A_rp + c e^{-iφ} A_rq
                bv_re = b_re * v_re - b_im * v_im
                bv_im = b_re * v_im + b_im * v_re
                bu_re = b_re * u_re - b_im * u_im
                bu_im = b_re * u_im + b_im * u_re
                put(r, p, c * a_re - bv_re, c * a_im - bv_im)
                put(r, q, s * a_re + bu_re, s * a_im + bu_im)
            else:
                put(r, p, c * a_re - v_re * b_re, None)
                put(r, q, s * a_re + u_re * b_re, None)
        zero = jnp.zeros_like(x)
        put(p, q, zero, zero if cplx else None)
    return d, [re[key] for key in keys], ([im[key] for key in keys] if cplx else None)


def jacobi_extremes_split(d, re, im, sweeps=None, unroll=1):
    """Cyclic Jacobi on split element arrays; returns ``(lam_min, lam_max)``.

    ``d``: list of ``k`` real diagonal arrays; ``re``/``im``: lists, in the order
    ``(0,1), (0,2), .., (0,k-1), (1,2), ..`` (row-major upper triangle), of the
    real/imaginary parts of the off-diagonal entries, all of one shape.
    ``im=None`` means a real symmetric matrix (imaginary work skipped).
    One sweep (all pairs, unrolled) is the body of a ``fori_loop`` over
    ``sweeps``; ``unroll`` sweeps are unrolled per iteration (compile time grows
    steeply with it). No scaling is done here (see :func:`hermitian_extremes`).
    """
    k = len(d)
    sweeps = default_sweeps(k) if sweeps is None else int(sweeps)
    cplx = im is not None
    state = (list(d), list(re), list(im) if cplx else [])

    def body(_, st):
        dd, rr, ii = st
        dd, rr, ii = _sweep(dd, rr, ii if cplx else None)
        return dd, rr, (ii if cplx else [])

    if sweeps > 0 and k > 1:
        state = jax.lax.fori_loop(0, sweeps, body, state, unroll=unroll)
    d = state[0]
    lam_min = d[0]
    lam_max = d[0]
    for i in range(1, k):
        lam_min = jnp.minimum(lam_min, d[i])
        lam_max = jnp.maximum(lam_max, d[i])
    return lam_min, lam_max


def _pow2_scale(parts):
    """``(inv, back)`` powers of two with ``max|parts| * inv`` in [0.5, 1) (1 at 0)."""
    m = jnp.abs(parts[0])
    for a in parts[1:]:
        m = jnp.maximum(m, jnp.abs(a))
    _, e = jnp.frexp(m)  # m = f 2^e, f in [0.5, 1); frexp(0) -> e = 0
    e = jnp.where(jnp.isfinite(m), e, 0)
    return jnp.ldexp(jnp.ones_like(m), -e), jnp.ldexp(jnp.ones_like(m), e)


def _extremes(H, sweeps, symmetrize, complex_):
    H = jnp.asarray(H)
    k = H.shape[-1]
    if H.ndim < 2 or H.shape[-2] != k:
        raise ValueError(f"expected (..., k, k), got {H.shape}")
    batch = H.shape[:-2]
    if k == 0:
        raise ValueError("k must be >= 1")
    Hf = H.reshape((-1, k, k))
    d = [jnp.real(Hf[:, i, i]) for i in range(k)]
    re, im = {}, ({} if complex_ else None)
    for p, q in _pairs(k):
        a = Hf[:, p, q]
        if symmetrize:
            a = 0.5 * (a + jnp.conj(Hf[:, q, p]))
        re[(p, q)] = jnp.real(a)
        if complex_:
            im[(p, q)] = jnp.imag(a)
    parts = d + list(re.values()) + (list(im.values()) if complex_ else [])
    inv, back = _pow2_scale(parts)
    d = [a * inv for a in d]
    re = [re[key] * inv for key in _pairs(k)]
    if complex_:
        im = [im[key] * inv for key in _pairs(k)]
    lo, hi = jacobi_extremes_split(d, re, im, sweeps)
    return (lo * back).reshape(batch), (hi * back).reshape(batch)


def hermitian_extremes(H, sweeps=None, symmetrize=True):
    """``(λ_min, λ_max)`` of Hermitian ``H`` of shape ``(..., k, k)`` (k static, small).

    ``symmetrize=True`` uses ``(H + Hᴴ)/2`` like ``jnp.linalg.eigvalsh``; with
    ``False`` only the upper triangle and the real part of the diagonal are read.
    ``sweeps=None``: :func:`default_sweeps` (6 for k = 6). Real input is accepted
    (treated as complex with zero imaginary part; see :func:`symmetric_extremes`).
    Jit-compatible; intended to be called under ``jax.jit``.
    """
    H = jnp.asarray(H)
    if not jnp.iscomplexobj(H):
        return symmetric_extremes(H, sweeps, symmetrize)
    return _extremes(H, sweeps, symmetrize, True)


def symmetric_extremes(S, sweeps=None, symmetrize=True):
    """Real symmetric float64 variant of :func:`hermitian_extremes`."""
    S = jnp.asarray(S)
    if jnp.iscomplexobj(S):
        raise TypeError("symmetric_extremes needs real input; use hermitian_extremes")
    return _extremes(S, sweeps, symmetrize, False)


def _nu(lo, hi):
    scale = jnp.maximum(jnp.abs(lo), jnp.abs(hi))
    safe = jnp.where(scale > 0, scale, 1.0)
    return jnp.where(scale > 0, lo / safe, 0.0)


def normalized_min_eig_fast(H, sweeps=None):
    """``ν = λ_min(H) / max|λ(H)|`` (0 where ``H = 0``), as
    :func:`kdm_sweep.passivity.normalized_min_eig`, via :func:`hermitian_extremes`."""
    lo, hi = hermitian_extremes(H, sweeps)
    return _nu(lo, hi)


@partial(jax.jit, static_argnames=("sweeps",))
def _nu_jit(H, sweeps=None):
    return normalized_min_eig_fast(H, sweeps)


def normalized_min_eig_fast_chunked(H, chunk=2**16, sweeps=None):
    """Host-side loop of the jitted ``ν`` over chunks of ``chunk`` matrices.

    ``H``: array ``(n, k, k)`` (NumPy or JAX). Pads the last chunk (with zeros) so
    one compiled shape serves all chunks. Returns a NumPy ``(n,)`` array.
    """
    H = np.asarray(H)
    n, k = H.shape[0], H.shape[-1]
    if n == 0:
        return np.zeros((0,), dtype=np.float64)
    chunk = int(min(chunk, n))
    out = np.empty((n,), dtype=np.float64)
    pending = []
    for start in range(0, n, chunk):
        blk = H[start:start + chunk]
        m = blk.shape[0]
        if m < chunk:
            blk = np.concatenate([blk, np.zeros((chunk - m, k, k), dtype=blk.dtype)])
        pending.append((start, m, _nu_jit(blk, sweeps)))  # async dispatch
        if len(pending) > 2:
            s0, m0, r0 = pending.pop(0)
            out[s0:s0 + m0] = np.asarray(r0)[:m0]
    for s0, m0, r0 in pending:
        out[s0:s0 + m0] = np.asarray(r0)[:m0]
    return out

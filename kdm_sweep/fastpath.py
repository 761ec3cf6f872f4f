"""Batched extreme eigenvalues of small Hermitian matrices (cyclic Jacobi).

The passivity index needs ``λ_min`` and ``max|λ|`` of millions of small (k <= 6)
Hermitian matrices; ``jax.vmap(jnp.linalg.eigvalsh)`` lowers to one LAPACK call
per matrix. Here the *batch* is the vector dimension: each matrix element is its
own ``(batch,)`` array (``k`` real diagonal arrays, ``k(k-1)/2`` complex upper
off-diagonal arrays) and Jacobi rotations over all pairs ``(p, q)`` are unrolled
with elementwise ``jnp`` operations only (no LAPACK, no scatter updates).

Rotation of the pair ``(p, q)``, ``a_pq = |a_pq| e^{iφ}``: the diagonal phase
``e^{-iφ}`` at ``q`` makes ``a_pq`` real, then the real rotation ``[[c, s], [-s, c]]``
with ``t = sign(τ)/(|τ| + sqrt(1 + τ²))``, ``τ = (a_qq - a_pp)/(2|a_pq|)``
zeroes it: ``a_pp -= t|a_pq|``, ``a_qq += t|a_pq|``. ``t``, ``c``, ``s`` and the
phase are evaluated from three square roots (see :func:`_rotation`) in a form
that needs no division by ``|a_pq|``; rotations with ``|a_pq| <= 1e-50`` (matrices
are pre-scaled to a largest entry in [0.5, 1)) are skipped and ``a_pq`` dropped.

Ordering: the parallel (round-robin) cyclic ordering. A *round* rotates the
disjoint pairs ``(0,1), (2,3), (4,5)`` and relabels the indices by a fixed
permutation σ (free: Python-level renaming); ``k - 1`` rounds (``k`` for odd
``k``) visit every pair once (one sweep) and restore the labelling.

XLA:CPU specifics, measured on jaxlib 0.10 (they shape the code):

- XLA recomputes cheap elementwise producers inside every consumer fusion and
  contracts ``a*b + c`` to FMA differently per copy. The phase of a rounding-level
  ``a_pq`` is O(1)-sensitive to its last bits, so chaining dependent rotations in
  one fused graph gave *non-unitary* transformations (eigenvalue errors up to
  1e115 on matrices with repeated eigenvalues). ``optimization_barrier`` is
  dropped by the CPU pipeline and does not help. Every round therefore runs in a
  ``lax.cond`` (always-true, data-dependent predicate) so its inputs are
  materialised buffers; within a round the disjoint rotations' parameters come
  only from those inputs, and every quantity derived from ``a_pq`` is computed
  from materialised values.
- A ``fori_loop`` over rounds with the relabelling needs ~35-60 buffer copies per
  round; ``lax.cond`` rounds unrolled inside a ``fori_loop`` over *sweeps* need
  none (σ^rounds = identity).
- XLA:CPU emits one loop per output array, so cost ~ number of live arrays per
  round: complex off-diagonal arrays (one array per entry rather than re/im) are
  ~1.4x faster than split re/im arrays, and the pivots zeroed by a round are
  tracked as structural zeros in the next round (not stored, not read).

Sweeps (:func:`default_sweeps`): 7 for k = 6 (also k = 5), 5 for k = 3, 4; 1 for
k = 2. Measured for k = 6 against LAPACK (``numpy.linalg.eigvalsh``), worst
``|Δλ_min|, |Δλ_max|`` over ``max|λ|``: 5 sweeps reach the rounding floor (~2e-15)
for Gaussian, 1e-8..1e8-scaled, integer-spectrum and rank-deficient J A Jᴴ
matrices but leave up to 1e-8 on clustered spectra; 6 sweeps leave up to 5e-12
on clustered spectra (2^19 samples, cluster widths 1e-12..1e-2); 7 sweeps give
<= 3.6e-15 (|Δν| <= 2.5e-15) in every family tested (2^19 samples each), and
more sweeps change nothing. ``sweeps=5`` is ~1.35x faster where spectra are
known not to cluster. For PSD J A Jᴴ (λ_min = 0 exactly) |ν| <= 7.4e-16 over
2e5 samples (LAPACK: 5.9e-16).

Throughput (2 cores, k = 6, complex): ~0.28 M matrices/s unloaded with chunks of
2^14 through one jitted shape (see :func:`normalized_min_eig_fast_chunked`); the
whole 2^20 batch in one call is ~0.8x of that (arrays fall out of cache). Under CPU
contention it drops most (it needs both cores), e.g. to ~0.18 M/s at load ~5.
"""

from __future__ import annotations

import itertools
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

__all__ = [
    "DEFAULT_SWEEPS", "default_sweeps", "jacobi_extremes_split", "hermitian_extremes",
    "symmetric_extremes", "normalized_min_eig_fast", "normalized_min_eig_fast_chunked",
]

DEFAULT_SWEEPS = 7

# |a_pq|^2 below this (relative to a largest entry ~1) -> no rotation, a_pq := 0.
# Keeps |a_pq|^2 * w^2 * (w^2 + 4|a_pq|^2) (see _rotation) above the normal range.
_TINY2 = 1e-100


def default_sweeps(k):
    """Fixed sweep count reaching the rounding floor for ``k × k`` (measured)."""
    return {1: 0, 2: 1, 3: 5, 4: 5}.get(k, DEFAULT_SWEEPS)


def _pairs(k):
    """Row-major upper-triangle pairs ``(0,1), (0,2), .., (k-2,k-1)``."""
    return [(p, q) for p in range(k - 1) for q in range(p + 1, k)]


_SIGMA = {}


def _round_robin(k):
    """``(σ, rounds)``: rotate pivots ``(0,1), (2,3), ..``, relabel ``new[i] = old[σ[i]]``;
    ``rounds`` rounds visit every pair once and return to the identity labelling."""
    if k not in _SIGMA:
        pivots = [(2 * i, 2 * i + 1) for i in range(k // 2)]
        rounds = k - 1 if k % 2 == 0 else k
        for sigma in itertools.permutations(range(k)):
            cur, seen = list(range(k)), set()
            for _ in range(rounds):
                seen.update(tuple(sorted((cur[a], cur[b]))) for a, b in pivots)
                cur = [cur[sigma[i]] for i in range(k)]
            if len(seen) == k * (k - 1) // 2 and cur == list(range(k)):
                _SIGMA[k] = (tuple(sigma), rounds)
                break
        else:  # pragma: no cover (exists for every k >= 2)
            raise AssertionError(k)
    return _SIGMA[k]


# -- arithmetic on (re, im) pairs; None is a structural zero ------------------------

def _mul(a, b):
    return None if a is None or b is None else a * b


def _add(a, b):
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def _sub(a, b):
    if b is None:
        return a
    if a is None:
        return -b
    return a - b


def _rmul(r, z):  # real * complex
    return _mul(r, z[0]), _mul(r, z[1])


def _cmul(w, z):  # complex * complex
    return _sub(_mul(w[0], z[0]), _mul(w[1], z[1])), _add(_mul(w[0], z[1]), _mul(w[1], z[0]))


def _cjmul(w, z):  # conj(w) * z
    return _add(_mul(w[0], z[0]), _mul(w[1], z[1])), _sub(_mul(w[0], z[1]), _mul(w[1], z[0]))


def _csub(a, b):
    return _sub(a[0], b[0]), _sub(a[1], b[1])


def _cadd(a, b):
    return _add(a[0], b[0]), _add(a[1], b[1])


def _rotation(dp, dq, x, cplx):
    """Rotation zeroing the pivot ``x = a_pq`` ((re, im) pair) between ``dp``, ``dq``.

    Returns ``(c, s, u, v, tab)`` with ``u = c e^{-iφ}``, ``v = s e^{-iφ}`` as
    (re, im) pairs and ``tab = t |a|``. With ``δ = dq - dp``, the signed
    ``ω = δ + sgn(δ) sqrt(δ² + 4|a|²)`` (``sgn(0) = +1``), ``e = ω² + 4|a|²`` and
    ``G = 1/(|a| |ω| sqrt(e))``: ``t = 2|a|/ω``, ``c = |a| ω² G``, ``s = 2|a|² ω G``,
    ``u = ω² G conj(a)``, ``v = 2|a| ω G conj(a)``, ``tab = 2|a|²/ω = 2|a|⁴ ω e G²``.
    Square roots only (``sqrt(δ² + 4|a|²)``, ``|a|``, ``G``), no divisions; the
    three are what XLA materialises (expensive ops), everything else is recomputed
    per consumer from them and the round's inputs.
    """
    xr, xi = x
    if cplx:
        ab2 = xr * xr + xi * xi
        ab = jnp.sqrt(ab2)
    else:
        ab2 = xr * xr
        ab = jnp.abs(xr)
    # no rotation for |a|^2 <= _TINY2 (the where()s below); the unselected branch
    # may hold inf/NaN there, never selected
    nz = ab2 > _TINY2
    delta = dq - dp
    root = jnp.sqrt(delta * delta + 4.0 * ab2)
    om = delta + jnp.where(delta < 0, -root, root)
    om2 = om * om
    e = om2 + 4.0 * ab2
    g = jax.lax.rsqrt(ab2 * om2 * e)
    om2g = om2 * g
    omg = om * g
    c = jnp.where(nz, ab * om2g, 1.0)
    s = jnp.where(nz, 2.0 * ab2 * omg, 0.0)
    tab = jnp.where(nz, 2.0 * (ab2 * ab2) * (om * e) * (g * g), 0.0)
    vs = 2.0 * ab * omg
    if cplx:
        u = (jnp.where(nz, om2g * xr, 1.0), jnp.where(nz, -om2g * xi, 0.0))
        v = (jnp.where(nz, vs * xr, 0.0), jnp.where(nz, -vs * xi, 0.0))
    else:  # e^{-iφ} = sign(a)
        u = (jnp.where(nz, om2g * xr, 1.0), None)
        v = (jnp.where(nz, vs * xr, 0.0), None)
    return c, s, u, v, tab


def _round(d, A, mode):
    """One round: rotate the pivots ``(0,1), (2,3), ..``, then relabel by σ.

    ``d``: list of ``k`` real arrays; ``A``: dict ``(i, j) -> array or None``
    (``i < j``, None = exact zero): real arrays (``mode="real"``), complex arrays
    (``"complex"``) or ``(re, im)`` pairs of real arrays (``"split"``). The pivots are
    disjoint, so the rotations commute and each one's parameters come from this
    round's inputs only. Returns ``(d, A)`` relabelled; the new pivot positions of
    this round are None (exact zeros).
    """
    k = len(d)
    sigma, _ = _round_robin(k)
    npiv = k // 2
    d = list(d)
    cplx = mode != "real"

    def part(z):
        if z is None:
            return (None, None)
        if mode == "split":
            return z
        return (jnp.real(z), jnp.imag(z)) if cplx else (z, None)

    P = {key: part(z) for key, z in A.items()}
    rot = []
    for a in range(npiv):
        p, q = 2 * a, 2 * a + 1
        x = A[(p, q)]
        if x is None:  # cannot happen with the round-robin ordering; keep it general
            rot.append(None)
            continue
        c, s, u, v, tab = _rotation(d[p], d[q], P[(p, q)], cplx)
        d[p] = d[p] - tab
        d[q] = d[q] + tab
        P[(p, q)] = (None, None)
        rot.append((c, s, u, v))

    def right(x, y, r):  # [x, y] U,  U = [[c, s], [-v, u]]
        if r is None:
            return x, y
        c, s, u, v = r
        return _csub(_rmul(c, x), _cmul(v, y)), _cadd(_rmul(s, x), _cmul(u, y))

    def left(x, y, r):  # U^H [x; y] = [c x - conj(v) y; s x + conj(u) y]
        if r is None:
            return x, y
        c, s, u, v = r
        return _csub(_rmul(c, x), _cjmul(v, y)), _cadd(_rmul(s, x), _cjmul(u, y))

    for a in range(npiv):
        p, q = 2 * a, 2 * a + 1
        for b in range(a + 1, npiv):
            r0, r1 = 2 * b, 2 * b + 1
            # block rows {p, q} x cols {r0, r1} (all upper triangle): Ua^H B Ub
            b00, b01 = right(P[(p, r0)], P[(p, r1)], rot[b])
            b10, b11 = right(P[(q, r0)], P[(q, r1)], rot[b])
            P[(p, r0)], P[(q, r0)] = left(b00, b10, rot[a])
            P[(p, r1)], P[(q, r1)] = left(b01, b11, rot[a])
        if k % 2:  # idle index z = k-1: column [A_pz; A_qz] -> Ua^H [A_pz; A_qz]
            z = k - 1
            P[(p, z)], P[(q, z)] = left(P[(p, z)], P[(q, z)], rot[a])

    def build(re, im):
        if re is None and im is None:
            return None
        if not cplx:
            return re
        if re is None:
            re = jnp.zeros_like(im)
        if im is None:
            im = jnp.zeros_like(re)
        return (re, im) if mode == "split" else jax.lax.complex(re, im)

    nd = [d[sigma[i]] for i in range(k)]
    nA = {}
    for i, j in _pairs(k):
        a, b = sigma[i], sigma[j]
        re, im = P[(a, b)] if a < b else P[(b, a)]
        if a > b and im is not None:
            im = -im
        nA[(i, j)] = build(re, im)
    return nd, nA


def jacobi_extremes_split(d, A, sweeps=None, layout=None):
    """Jacobi on split element arrays; returns ``(lam_min, lam_max)``.

    ``d``: list of ``k`` real diagonal arrays; ``A``: list, in :func:`_pairs` order
    ``(0,1), (0,2), .., (k-2,k-1)``, of the upper off-diagonal entries, all of one
    shape: complex arrays (``layout="complex"``, the default for complex input),
    ``(re, im)`` pairs of real arrays (``"split"``), or real arrays for a real
    symmetric matrix (``"real"``, the default for real input). Entries should be
    O(1): no scaling here (:func:`hermitian_extremes` scales). ``sweeps`` full
    sweeps (default :func:`default_sweeps`).
    """
    k = len(d)
    keys = _pairs(k)
    sweeps = default_sweeps(k) if sweeps is None else int(sweeps)
    A = list(A)
    if layout is None:
        layout = "complex" if (A and jnp.iscomplexobj(A[0])) else "real"
    if layout not in ("real", "complex", "split"):
        raise ValueError(f"layout must be 'real', 'complex' or 'split', not {layout!r}")
    d = [jnp.asarray(x, jnp.float64) for x in d]
    if layout == "split":
        A = [(jnp.asarray(a[0], jnp.float64), jnp.asarray(a[1], jnp.float64)) for a in A]
    else:
        A = [jnp.asarray(x, jnp.complex128 if layout == "complex" else jnp.float64) for x in A]
    if sweeps < 0:
        raise ValueError(f"sweeps must be >= 0, got {sweeps}")
    if k > 1 and sweeps > 0:
        _, rounds = _round_robin(k)
        # always true, but opaque to XLA (so the cond stays a fusion barrier)
        probe = d[0].reshape(-1)[:1]
        flag = jnp.all((jax.lax.bitcast_convert_type(probe, jnp.int64) | 1) != 0)
        zero = jax.tree_util.tree_map(jnp.zeros_like, A[0])

        def sweep(_, state):
            dd, aa = state
            cur = dict(zip(keys, aa))
            for _ in range(rounds):
                live = [key for key in keys if cur[key] is not None]

                def rnd(st, live=live):
                    return _round(st[0], {**dict.fromkeys(keys), **dict(zip(live, st[1]))},
                                  layout)

                # the round's output None pattern (structural zeros) is static
                shapes = jax.eval_shape(rnd, (dd, [cur[key] for key in live]))[1]
                out_live = [key for key in keys if shapes[key] is not None]

                def branch(st, rnd=rnd, out_live=out_live):
                    nd, nA = rnd(st)
                    return nd, [nA[key] for key in out_live]

                def skip(st, out_live=out_live, live=live):  # never taken
                    m = dict(zip(live, st[1]))
                    return list(st[0]), [m.get(key, zero) for key in out_live]

                dd, vals = jax.lax.cond(flag, branch, skip, (dd, [cur[key] for key in live]))
                cur = {**dict.fromkeys(keys), **dict(zip(out_live, vals))}
            return dd, [zero if cur[key] is None else cur[key] for key in keys]

        d, A = jax.lax.fori_loop(0, sweeps, sweep, (d, A))
    lam_min = d[0]
    lam_max = d[0]
    for i in range(1, k):
        lam_min = jnp.minimum(lam_min, d[i])
        lam_max = jnp.maximum(lam_max, d[i])
    return lam_min, lam_max


def _extremes(H, sweeps, symmetrize, complex_, layout="complex"):
    H = jnp.asarray(H)
    if H.ndim < 2 or H.shape[-1] != H.shape[-2] or H.shape[-1] == 0:
        raise ValueError(f"expected shape (..., k, k) with k >= 1, got {H.shape}")
    k = H.shape[-1]
    batch = H.shape[:-2]
    H = H.astype(jnp.complex128 if complex_ else jnp.float64).reshape((-1, k, k))
    # power-of-two scale (exact): largest |Re|, |Im| in [0.5, 1); one reduction pass
    if complex_:
        m = jnp.maximum(jnp.max(jnp.abs(jnp.real(H)), axis=(-2, -1)),
                        jnp.max(jnp.abs(jnp.imag(H)), axis=(-2, -1)))
    else:
        m = jnp.max(jnp.abs(H), axis=(-2, -1))
    # (XLA:CPU's max reduction need not propagate NaN: test finiteness explicitly)
    finite = jnp.all(jnp.isfinite(H), axis=(-2, -1)) & jnp.isfinite(m)
    _, e = jnp.frexp(jnp.where(finite, m, 1.0))   # frexp(0) -> e = 0
    e = jnp.clip(e, -1020, 1020)
    one = jnp.ones_like(m)
    inv = jnp.ldexp(one, -e)
    back = jnp.where(finite, jnp.ldexp(one, e), jnp.nan)  # NaN/inf in -> NaN out
    d = [jnp.real(H[:, i, i]) * inv for i in range(k)]
    A = []
    for p, q in _pairs(k):
        a = H[:, p, q]
        if symmetrize:
            a = 0.5 * (a + (jnp.conj(H[:, q, p]) if complex_ else H[:, q, p]))
        A.append(a * inv.astype(a.dtype) if complex_ else a * inv)
    if not complex_:
        layout = "real"
    elif layout == "split":
        A = [(jnp.real(a), jnp.imag(a)) for a in A]
    lo, hi = jacobi_extremes_split(d, A, sweeps, layout)
    return (lo * back).reshape(batch), (hi * back).reshape(batch)


def hermitian_extremes(H, sweeps=None, symmetrize=True, layout="complex"):
    """``(λ_min, λ_max)`` of Hermitian ``H``, shape ``(..., k, k)`` (k static, small).

    ``symmetrize=True`` uses ``(H + Hᴴ)/2`` like ``jnp.linalg.eigvalsh``; with False
    only the upper triangle and the real diagonal are read. ``sweeps=None``:
    :func:`default_sweeps` (7 for k = 6). ``layout``: how the off-diagonal entries
    are carried, ``"complex"`` (one complex array per entry; fastest) or
    ``"split"`` (real and imaginary arrays). Real input goes to
    :func:`symmetric_extremes`. Non-finite input gives NaN. Use under ``jax.jit``
    (``sweeps``/``layout`` static); compiles in ~3 s for k = 6.
    """
    H = jnp.asarray(H)
    if not jnp.iscomplexobj(H):
        return symmetric_extremes(H, sweeps, symmetrize)
    return _extremes(H, sweeps, symmetrize, True, layout)


def symmetric_extremes(S, sweeps=None, symmetrize=True):
    """Real symmetric float64 variant of :func:`hermitian_extremes`."""
    S = jnp.asarray(S)
    if jnp.iscomplexobj(S):
        raise TypeError("symmetric_extremes needs real input; use hermitian_extremes")
    return _extremes(S, sweeps, symmetrize, False)


def _nu(lo, hi):
    scale = jnp.maximum(jnp.abs(lo), jnp.abs(hi))
    safe = jnp.where(scale > 0, scale, 1.0)
    return jnp.where(scale > 0, lo / safe, jnp.where(jnp.isnan(scale), jnp.nan, 0.0))


def normalized_min_eig_fast(H, sweeps=None):
    """``ν = λ_min(H) / max|λ(H)|`` (0 where ``H = 0``), as
    :func:`kdm_sweep.passivity.normalized_min_eig`, via :func:`hermitian_extremes`."""
    lo, hi = hermitian_extremes(H, sweeps)
    return _nu(lo, hi)


@partial(jax.jit, static_argnames=("sweeps",))
def _nu_jit(H, sweeps=None):
    return normalized_min_eig_fast(H, sweeps)


def normalized_min_eig_fast_chunked(H, chunk=2**14, sweeps=None):
    """``ν`` of a stack ``H`` ``(n, k, k)`` through one jitted chunk shape.

    A host loop over chunks of ``chunk`` matrices (the last one zero-padded, so one
    compilation serves all); dispatch is asynchronous, two chunks in flight.
    Returns a NumPy ``(n,)`` float64 array.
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
        pending.append((start, m, _nu_jit(blk, sweeps)))
        if len(pending) > 2:
            s0, m0, r0 = pending.pop(0)
            out[s0:s0 + m0] = np.asarray(r0)[:m0]
    for s0, m0, r0 in pending:
        out[s0:s0 + m0] = np.asarray(r0)[:m0]
    return out

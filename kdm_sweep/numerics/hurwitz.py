"""Spectral abscissa and stability class of a matrix polynomial's roots without ``eig``.

``max Re eig(A)`` of a closed-loop state matrix costs one serial LAPACK ``geev`` per
matrix. Here the same three numbers (α, max|λ|, class) come from the characteristic
polynomial and Routh–Hurwitz tests, in elementwise arithmetic only (no LAPACK, no
Python control flow on traced values), so ``jax.jit(jax.vmap(...))`` runs as a few
dozen fused loops over the batch.

Characteristic polynomial. A closed loop ``ẋ = A x`` of a controlled KDM reduces by
block elimination to an n x n matrix polynomial ``P(λ) = Σ_k C_k λ^k`` with
``det(λI - A) = det P(λ) / det C_top`` (e.g. the cubic pencil of the force loop,
:func:`kdm_sweep.controllers.force.force_pencil`). The coefficients are formed as the
determinant of the polynomial matrix by Laplace expansion along the rows, each of the
``2^n`` minors once (:func:`poly_det`, unrolled; n is static).

Class and abscissa (:func:`poly_abscissa_class`):

1. *Structural zero roots.* Selections or contacts that make ``G_m`` singular put
   exact roots at λ = 0 (up to ``n`` of them in the paper sweep). The computed low
   coefficients are then rounding residue, and a d-fold zero root of a polynomial
   moves by ``residue^(1/d)``: ~1e-8 of the root scale for d = 2, far above the class
   threshold ε = 1e-9 ``max(1, max|λ|)`` (eig keeps them at ~1e-14: they are
   semisimple eigenvalues of A). So ``c_0, c_1, ...`` are set to exactly 0 while
   ``|c_k| <= DEFLATE_TOL · m_k``, ``m_k`` the same coefficient of the *permanent* of
   ``|P|`` (entrywise absolute values): a bound of the terms that cancel in ``c_k``,
   so the test compares a coefficient with its own rounding error (<~ 30 u for n <= 4).
2. *Root scale.* ``max|λ|`` by 16 Graeffe root-squaring steps (renormalised by exact
   powers of two every 4), then the largest root modulus of the leading quadratic of
   the squared polynomial, clamped to the Fujiwara-type bounds ``[E/N, 2E]``
   (``E = max_j |b_j|^(1/j)``). Relative error ~1e-15 when the largest modulus is a
   simple real root or a simple complex pair, at most ``(2N)^(1/65536) - 1`` (4.4e-5
   for N = 9) when several roots share it; measured <= 1.5e-8 over W2 and <= 4e-6
   over 150k random systems. ε needs far less.
3. *Scaling.* ``λ = ρμ``, ρ the power of two nearest ``max|λ|`` (exact). The d
   deflated zero roots are replaced by roots at ``μ = -1`` (``q(μ)(1 + μ)^d``, exact
   additions): the Routh tests below then see a degree-N polynomial ``q̃`` with no
   root on the axis, and once zero roots are known those extra roots cannot change
   the class or α.
4. *Class.* Routh tests of ``q̃(μ ∓ ε/ρ)`` (Taylor shift by synthetic division, then a
   division-free Routh array rescaled by exact powers of two; Hurwitz iff every
   first-column entry is > 0, so an exactly zero or NaN pivot counts as *not*
   Hurwitz): unstable (2) if ``q̃(μ + ε/ρ)`` is not Hurwitz (a root with Re λ >= ε),
   else marginal (1) if zero roots were deflated or ``q̃(μ - ε/ρ)`` is not Hurwitz,
   else stable (0). These are the definitions of ``kdm_sweep.physics.environment.stability_class``.
5. *Abscissa.* α is bracketed by the class: ``[-U, -ε]``, ``[-ε, ε]`` or ``[ε, U]``
   (``U = 1.01 max|λ| + 2ε``); with deflated zero roots α = max(0, α of the rest),
   exactly 0 unless another root lies in ``[0, ε]``. Then ``BISECTION_STEPS`` (32)
   bisections on the Hurwitz test of ``q̃(μ + σ)``, on the order-preserving integer
   image of the doubles (geometric while the bracket spans binades, so |α| gets
   relative accuracy whatever its size, then arithmetic), and Newton on
   ``F(σ) = q̃(σ) Δ_{N-1}(q̃(μ + σ)) = ± Π_i (λ_i - σ) Π_{i<j} (λ_i + λ_j - 2σ)``
   (Orlando's formula; Δ_{N-1} is the product of the Routh first column 1..N-1,
   differentiated in forward mode): one evaluation at the Hurwitz end, then
   ``NEWTON_STEPS`` (1) Newton points, then a last Newton correction. Every zero of
   F has real part <= α and F vanishes at α whether the rightmost root is real or a
   pair, so Newton from the Hurwitz end decreases monotonically to α, quadratically
   once the bracket has separated α from the other zeros of F (a step that fails to
   halve falls back to bisection). The result is clipped to the bracket, which
   always contains α (every point is classified by the Hurwitz test). Per system:
   2 + 32 Routh tests, 2 dual Routh evaluations, 16 Graeffe steps.
6. *Certificate* (``certify=True``, :func:`_certified`). The char-poly route is only
   as good as the conditioning of the rightmost root as a function of the
   coefficients: a k-fold cluster (the n integral modes of a stiff, lightly damped
   loop bunch near ``-ki/(1 + kp)``) moves by ~u^(1/k) of the root scale (1.7e-4
   absolute seen at n = 5), where eig, backward stable in A, keeps it at ~u. So each
   coefficient is perturbed by ``NOISE_U · m_k`` (``m_k`` the cancellation bound of
   step 1) with the sign patterns ``s_k = ±1`` and ``±(-1)^k`` (the worst case to
   first order for a real root on either side of 0), and α is *verified* when every
   perturbed polynomial is Hurwitz at ``α + tol`` and not at ``α - tol``, ``tol =
   VERIFY_REL · max(1, max|λ|)``, and α is farther than ``tol`` from ``±ε`` (the class
   is then the truth's); with deflated zero roots and α = 0 the test is that the
   other roots stay left of ``-tol``. 8 more Routh tests (one loop). Callers
   recompute the unverified points with eig. ``NOISE_U = 4u`` is calibrated: the
   permanent bound is loose by orders of magnitude for clustered small roots, and on
   1,152 youBot points (n = 5, 118 of them off by more than 1e-9 max(1, max|λ|)) no
   accepted α was off by more than 3.4e-12 max(1, max|λ|) for 1u..64u; 4u flags
   184 (64u: 268). Tests: tests/test_hurwitz.py (constructed clusters, both sides of
   the threshold), tests/test_cluster_accuracy.py (an independent Pinocchio + NumPy
   oracle on the youBot, the cluster point of the report included).

Accuracy, measured (``tests/test_hurwitz.py`` asserts it with margin). Full W2 of
SPEC §10 (172,032 systems, ``max|λ|`` 46..73): classes identical to the eig path and
to NumPy, ``|Δα| <= 3.9e-12``; W2 has near-double roots 8e-7 apart, which the 32
bisections separate before Newton (24 left |Δα| up to 6e-9). ~200k random systems
(n = 1..4, root scales 0.01..1.6e7, stiffness 1e2..1e5, with and without damping,
random 0/1 selections): no class differs, ``|Δα| <= 4e-12 max(1, max|λ|)``
(<= 1e-13 for n <= 3; checked against exact rational arithmetic on the worst n = 4
case, the rest is the rounding of the coefficients). Limits: the char-poly route is
bound by the conditioning of polynomial roots, so a *nonzero double* root moves by
~sqrt(u) ≈ 1e-8 of the root scale (eig keeps a semisimple one at ~u): that bounds α
there, and the class could differ only if such a cluster sat within ~1e-8 max|λ|
of ``Re λ = ±ε``. Structural zero roots are exact (step 1); roots that are non-zero
but within ~DEFLATE_TOL^(1/d) of 0 as a d-fold cluster (d >= 2) would be classified
marginal. Zeros that are exact only up to rounding *of the inputs* (e.g. a contact
at the fulcrum, not representable exactly) are not deflated; like eig, the path then
sees the split Jordan blocks as roots of ~1e-9 (below ε in the paper's sweeps).

Speed (W2, 172,032 systems, 2-core AMD EPYC, float64, min of 4 runs, the same
gather/pad loop as ``bench.kdm_w2``): ``jax.jit(jax.vmap(force_abscissa_class))`` on
chunks of 8192 (best; 4096: -10%, 16384: -4%, 65536: ~-35%, out of cache): 0.28 s =
619k systems/s, 12x the NumPy peer (52k/s) and 7.8x the LAPACK eig path (80k/s).
While another process kept ~1.7 cores busy: 366k/s (XLA then ran it on one thread),
7.4x NumPy. First call (compile): ~6-8 s for n = 3, ~15 s for n = 4.

XLA:CPU notes (they shape the code; measured with jaxlib 0.10 on 2 cores):

- Matrices are nested Python lists of scalars (under vmap: one (batch,) array per
  entry), so XLA sees elementwise arithmetic only; batched 6x6 dot_generals and
  (..., k, k) broadcasts made the pencil alone ~8x slower.
- XLA:CPU emits one loop per output array and fuses cheap elementwise producers into
  every consumer, recomputing them: an unfused Routh test read by 8 loop-state
  updates ran ~8x. Float division is "expensive" for XLA and never duplicated, so
  :func:`materialise` divides by an opaque runtime 1.0 (exact) to materialise a value
  once; it is used where a value feeds several loops, and not inside chains with one
  final output (Graeffe: 3.6x slower with per-step keeps). The bisection carries only
  one int64 (its width is a power of two known in advance), so its body has a single
  output.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax


__all__ = [
    "poly_abscissa_class", "pencil_abscissa_class", "pencil_charpoly", "poly_det", "opaque_one", "materialise",
    "as_lists", "lists_matmul", "lists_add", "lists_transpose",
    "STABLE", "MARGINAL", "UNSTABLE", "EPS_REL", "DEFLATE_TOL", "VERIFY_REL", "NOISE_U", "GRAEFFE_STEPS", "BISECTION_STEPS", "NEWTON_STEPS",
]

STABLE, MARGINAL, UNSTABLE = 0, 1, 2  # the class of a polynomial's roots (SPEC §5)
EPS_REL = 1e-9  # ε = EPS_REL · max(1, max|λ|)

DEFLATE_TOL = 1e-13
GRAEFFE_STEPS = 16   # a multiple of _RENORM
BISECTION_STEPS = 32
NEWTON_STEPS = 1     # Newton evaluations after the one at the Hurwitz end
VERIFY_REL = 5e-10   # certified |Δα| / max(1, max|λ|) of a verified abscissa (ε: 1e-9)
NOISE_U = 4 * 2.0**-53  # rounding of a char-poly coefficient, relative to its cancellation bound (calibrated, notes 6)
_RENORM = 4          # Graeffe steps between renormalisations
_RESCALE = 1         # Routh rows between power-of-two rescalings: every 3 rows let entries
                     # reach 2^-1021 for n = 4 (random systems); every row: >= 2^-218


# --------------------------------------------------------------------------- materialisation
def opaque_one(x):
    """1.0, computed from data so that XLA cannot fold ``x / one``."""
    bits = lax.bitcast_convert_type(jnp.asarray(x, jnp.float64), jnp.int64)
    return ((bits | 1) != 0).astype(jnp.float64)


def materialise(tree, one):
    """Materialise every leaf once (see the module notes)."""
    return jax.tree_util.tree_map(lambda x: x / one, tree)


# --------------------------------------------------------------------------- scalar lists
# A matrix as nested Python lists of per-point scalars: under vmap each entry is its own
# (batch,) array and XLA sees elementwise arithmetic only (module notes).
def _sum(xs):
    xs = list(xs)
    out = xs[0]
    for x in xs[1:]:
        out = out + x
    return out


def as_lists(A):
    """The entries of an array ``A`` (m x k) as nested lists."""
    return [[A[i, j] for j in range(A.shape[1])] for i in range(A.shape[0])]


def lists_matmul(A, B):
    return [[_sum(A[i][l] * B[l][j] for l in range(len(B))) for j in range(len(B[0]))]
            for i in range(len(A))]


def lists_add(A, B):
    return [[a + b for a, b in zip(ra, rb)] for ra, rb in zip(A, B)]


def lists_transpose(A):
    return [list(col) for col in zip(*A)]


# --------------------------------------------------------------------------- determinant
def _conv(a, b):
    out = [None] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            t = x * y
            out[i + j] = t if out[i + j] is None else out[i + j] + t
    return out


def poly_det(P, odd_sign=-1.0, one=None):
    """Ascending coefficients of ``det P(λ)``.

    ``P[i][j]``: ascending coefficient list of entry (i, j) (nested Python lists, n
    static). Laplace expansion along the rows, each of the ``2^n`` minors formed once
    (materialised with ``one``). ``odd_sign`` multiplies the odd-position terms of
    each expansion: -1 gives the determinant, +1 the permanent (with entrywise
    ``|.|``: a bound of the terms that cancel in each coefficient of the
    determinant); an array ``[-1, 1]`` with entries stacked the same way gives both."""
    n = len(P)
    memo = {}

    def minor(k, cols):
        if k == n - 1:
            return P[k][cols[0]]
        if cols in memo:
            return memo[cols]
        acc = None
        for idx, j in enumerate(cols):
            term = _conv(P[k][j], minor(k + 1, cols[:idx] + cols[idx + 1:]))
            if idx % 2:
                term = [odd_sign * t for t in term]
            acc = term if acc is None else [a + t for a, t in zip(acc, term)]
        if one is not None and k > 0:
            acc = materialise(acc, one)
        memo[cols] = acc
        return acc

    return minor(0, tuple(range(n)))


def _charpoly_lists(C, one=None):
    """``(c, m)``: ascending coefficients of ``det P`` and of the permanent of ``|P|``."""
    n = len(C[0])
    # determinant and permanent in one pass over stacked (value, |value|) entries
    P = [[[jnp.stack([c[i][j], jnp.abs(c[i][j])], axis=-1) for c in C] for j in range(n)]
         for i in range(n)]
    both = poly_det(P, jnp.array([-1.0, 1.0]), one)
    if one is not None:
        both = materialise(both, one)
    return [x[..., 0] for x in both], [x[..., 1] for x in both]


# --------------------------------------------------------------------------- float helpers
def _pow2(t):
    """``2.0**t`` exactly for integer-valued float ``t`` (clamped to the normal range)."""
    t = jnp.clip(t, -1022.0, 1023.0).astype(jnp.int64)
    return lax.bitcast_convert_type((t + 1023) << 52, jnp.float64)


def _exponent(x):
    """Float ``e`` with ``|x|`` in ``[2^(e-1), 2^e)`` for normal x; -2000 for 0/denormals."""
    e = ((lax.bitcast_convert_type(x, jnp.int64) >> 52) & 0x7FF).astype(jnp.float64) - 1022.0
    return jnp.where(e <= -1022.0, -2000.0, e)


def _pow2_recip(x):
    """The power of two ``2^-e`` with ``|x| 2^-e`` in ``[1, 2)`` for normal x (4 integer
    ops: the exponent field subtracted from that of 2^1023); 2^1023 for 0 and
    denormals, NaN-producing for inf/NaN."""
    bits = lax.bitcast_convert_type(x, jnp.int64) & 0x7FF0000000000000
    return lax.bitcast_convert_type(0x7FE0000000000000 - bits, jnp.float64)


def _pow2_int(t):
    """``2**t`` as int64 for integer-valued float ``t`` in [0, 62]."""
    return jnp.left_shift(jnp.int64(1), jnp.clip(t, 0.0, 62.0).astype(jnp.int64))


_MAG = 0x7FFFFFFFFFFFFFFF


def _float_key(x):
    """Order-preserving int64 image of a float64 (-0 and +0 both map to 0)."""
    b = lax.bitcast_convert_type(x, jnp.int64)
    return jnp.where(b < 0, -(b & _MAG), b)


def _key_float(k):
    """Inverse of :func:`_float_key`."""
    b = jnp.where(k < 0, (-k) | ~_MAG, k)
    return lax.bitcast_convert_type(b, jnp.float64)


def _maximum(xs):
    out = xs[0]
    for x in xs[1:]:
        out = jnp.maximum(out, x)
    return out


def _add(x, y):
    if isinstance(x, float) and x == 0.0:
        return y
    if isinstance(y, float) and y == 0.0:
        return x
    return x + y


def _neg(x):
    return -x  # (-0.0 for the Python 0.0, which _add drops)


def _mul(x, y):
    """``x * y`` with the Python constants 0.0 / 1.0 of the recurrences folded."""
    if isinstance(x, float):
        return 0.0 if x == 0.0 else (y if x == 1.0 else x * y)
    if isinstance(y, float):
        return _mul(y, x)
    return x * y


# --------------------------------------------------------------------------- polynomial kernels
def _taylor_shift(b, s):
    """Descending coefficients of ``p(μ + s)`` (repeated synthetic division)."""
    b = list(b)
    N = len(b) - 1
    for i in range(N):
        for j in range(1, N + 1 - i):
            b[j] = b[j] + s * b[j - 1]
    return b


def _routh(b, db=None):
    """Division-free Routh array of the descending coefficients ``b`` (``b[0] > 0``).

    Row ``k+1`` is ``s_k (c_k · row_{k-1} - p_k · row_k)``, ``c_k, p_k`` the leading
    entries of rows ``k, k-1``, with ``s_k`` every ``_RESCALE`` rows the exact power of
    two that brings ``c_k`` to ``[1, 2)`` (else 1): the textbook row times
    ``g_{k+1} = g_{k-1} s_k c_k``. While the pivots are positive so are the ``g``, and
    the signs are the textbook ones. Returns ``hurwitz``: every first-column entry
    > 0 (a zero or NaN pivot fails).

    With ``db`` (derivatives of ``b`` along a parameter) it returns
    ``(hurwitz, dlogD)``: the logarithmic derivative of the product of the textbook
    first-column entries 1..N-1 (the Hurwitz determinant Δ_{N-1} for monic ``b``), as
    ``Σ_k (c_k'/c_k - g_k'/g_k)`` with ``(g'/g)_{k+1} = (g'/g)_{k-1} + c_k'/c_k``
    (forward mode; ``s_k`` is piecewise constant). The products themselves
    under/overflow for N = 12 with roots over a few decades (1e-183 seen); their
    log-derivatives do not.
"""
    N = len(b) - 1
    dual = db is not None
    prev, cur = list(b[0::2]), list(b[1::2])
    col = [cur[0]]
    if dual:
        dprev, dcur = list(db[0::2]), list(db[1::2])
        dcol = [dcur[0]]
    for row in range(N - 1):
        if row % _RESCALE == 0:
            s = _pow2_recip(cur[0])
            cs, ps = cur[0] * s, prev[0] * s
        else:
            s, cs, ps = 1.0, cur[0], prev[0]
        new = []
        for i in range(len(prev) - 1):
            x = cs * prev[i + 1]
            if i + 1 < len(cur):
                x = x - ps * cur[i + 1]
            new.append(x)
        if dual:
            dcs, dps = _mul(dcur[0], s), _mul(dprev[0], s)
            dnew = []
            for i in range(len(prev) - 1):
                dx = _add(_mul(dcs, prev[i + 1]), _mul(cs, dprev[i + 1]))
                if i + 1 < len(cur):
                    dx = _add(dx, _neg(_add(_mul(dps, cur[i + 1]), _mul(ps, dcur[i + 1]))))
                dnew.append(dx)
            dprev, dcur = dcur, dnew
            dcol.append(dcur[0])
        prev, cur = cur, new
        col.append(cur[0])
    ok = col[0] > 0
    for x in col[1:]:
        ok = ok & (x > 0)
    if not dual:
        return ok
    ratios = [dx / x for x, dx in zip(col[:N - 1], dcol[:N - 1])]
    lg = [0.0, ratios[0]] if N > 2 else [0.0]
    for j in range(2, N - 1):
        lg.append(_add(lg[j - 2], ratios[j - 1]))
    return ok, _sum(_add(r, _neg(g)) for r, g in zip(ratios, lg))


def _hurwitz(q, s):
    """Every root of ``q`` (descending coefficients) has Re < s."""
    return _routh(_taylor_shift(q, s))


def _newton_z(q, s):
    """Newton step ``F/F'`` of F (module notes) at ``s`` if ``q(μ + s)`` is Hurwitz, else -1.

    ``F = b_N · Δ_{N-1}`` with ``b_N = q(s)``, ``b_N' = b_{N-1} = q'(s)``; the
    s-derivatives of the shifted coefficients are ``db_j = (N - j + 1) b_{j-1}``."""
    N = len(q) - 1
    b = _taylor_shift(q, s)
    db = [0.0] + [float(N - j + 1) * b[j - 1] for j in range(1, N + 1)]
    ok, dlogD = _routh(b, db)
    step = 1.0 / (b[N - 1] / b[N] + dlogD)  # F/F' = 1 / ((log F)')
    return jnp.where(ok, step, -1.0)


def _graeffe_max_modulus(b, one, steps=GRAEFFE_STEPS):
    """Largest root modulus of the monic polynomial with descending coefficients ``b``
    (module notes, step 2). ``steps`` must be a multiple of ``_RENORM``."""
    N = len(b) - 1

    def renormalise(b, scale_log2):
        # t = max_j ceil(e_j / j): then |b_j| 2^(-j t) < 1 for every j
        t = _maximum([jnp.ceil(_exponent(b[j]) * (1.0 / j)) for j in range(1, N + 1)])
        t = jnp.where(t < -1000.0, 0.0, t)
        s = _pow2(-t)
        out, sj = [b[0]], s
        for j in range(1, N + 1):
            out.append(b[j] * sj)
            sj = sj * s
        return out, scale_log2 + t

    def squarings(_, state):  # roots -> roots^(2^_RENORM), then renormalised
        b, scale_log2 = state
        for _ in range(_RENORM):
            nb = [b[0]]
            for j in range(1, N + 1):
                acc = b[j] * b[j]
                for i in range(1, min(j, N - j) + 1):
                    t = b[j - i] * b[j + i]
                    acc = acc + 2.0 * t if i % 2 == 0 else acc - 2.0 * t
                nb.append(-acc if j % 2 else acc)
            b, scale_log2 = nb, 2.0 * scale_log2
        return renormalise(b, scale_log2)

    # current roots = (original roots)^(2^g) / 2^scale_log2
    state = renormalise(list(b), jnp.zeros_like(b[1]))
    for k in range(steps // _RENORM):  # unrolled: a fori_loop here measured ~0.5 us/system slower
        state = squarings(k, state)
    b, scale_log2 = state
    # E = max_j |b_j|^(1/j) bounds the largest modulus R of the current roots: E/N <= R <= 2E
    tiny = 1e-300
    logE = _maximum([jnp.log(jnp.maximum(jnp.abs(b[j]), tiny)) * (1.0 / j) for j in range(1, N + 1)])
    E = jnp.exp(logE)
    if N >= 2:  # largest root modulus of y^2 + b1 y + b2 (exact for a dominant real root or pair)
        b1, b2 = b[1], b[2]
        disc = b1 * b1 - 4.0 * b2
        quad = jnp.where(disc < 0, jnp.sqrt(jnp.abs(b2)), 0.5 * (jnp.abs(b1) + jnp.sqrt(jnp.abs(disc))))
    else:
        quad = jnp.abs(b[1])
    R = jnp.clip(quad, E * (1.0 / N), 2.0 * E)
    out = jnp.exp2((scale_log2 + jnp.log2(jnp.maximum(R, tiny))) * (1.0 / 2.0**steps))
    return materialise(jnp.where(logE < -600.0, 0.0, out), one)


# --------------------------------------------------------------------------- the certificate
def _zeros_to_minus_one(a, d):
    """``p(μ) (1 + μ)^d / μ^d`` for the ascending ``a`` whose ``d`` (traced) lowest
    coefficients are exact zeros: ``a_k <- a_k + a_{k+1}``, d times (exact additions)."""
    N = len(a) - 1
    for j in range(N):
        nv = [a[k] + a[k + 1] for k in range(N)] + [a[N]]
        a = [jnp.where(j < d, x, y) for x, y in zip(nv, a)]
    return a


def _certified(a, noise, d, sigma, tol, zero_abscissa):
    """Module notes, 6: the abscissa ``σ`` of the scaled polynomial ``a`` (ascending,
    ``d`` deflated zero roots) holds to ``tol`` for the perturbed polynomials
    ``a ± noise·s`` with the sign patterns ``s_k = 1`` and ``s_k = (-1)^k``: each is
    Hurwitz at ``σ + tol`` and not at ``σ - tol``; where ``zero_abscissa`` (α = 0 by
    the deflated roots) each is Hurwitz at ``-tol`` (the other roots stay left of 0).
    One loop over the 8 tests (one compiled Routh test)."""
    upper = jnp.where(zero_abscissa, -tol, sigma + tol)

    def test(j, ok):
        sign = 1.0 - 2.0 * (j // 4).astype(jnp.float64)
        alt = (j // 2) % 2 == 1
        pert = [jnp.where(k < d, 0.0, x + jnp.where(alt & (k % 2 == 1), -sign, sign) * e)
                for k, (x, e) in enumerate(zip(a, noise))]
        q = _zeros_to_minus_one(pert, d)[::-1]
        below = j % 2 == 1  # the test at σ - tol: must fail
        h = _hurwitz(q, jnp.where(below, sigma - tol, upper))
        return ok & jnp.where(below, zero_abscissa | ~h, h)

    return lax.fori_loop(0, 8, test, jnp.ones(jnp.shape(sigma), bool))


# --------------------------------------------------------------------------- class and abscissa
def poly_abscissa_class(c, mag=None, eps_rel=EPS_REL, deflate_tol=DEFLATE_TOL,
                        bisection_steps=BISECTION_STEPS, newton_steps=NEWTON_STEPS,
                        graeffe_steps=GRAEFFE_STEPS, one=None, certify=False, verify_rel=None):
    """``(α, max|λ|, class)`` of the roots of a real polynomial (module notes, 1-5);
    with ``certify`` also ``verified`` (module notes, 6: α within
    ``verify_rel · max(1, max|λ|)`` of the roots of every polynomial within the
    coefficients' rounding bound, and the class theirs; needs ``mag``).

    ``c``: ascending coefficients (list of scalars or 1-D array), ``c[-1] != 0``.
    ``mag``: same layout, a bound of the terms that cancel in each coefficient (the
    permanent of ``|P|``); None switches the zero-root deflation off. ``one``: see
    :func:`materialise` (computed from ``c`` when None)."""
    if certify and mag is None:
        raise ValueError("certify needs the cancellation bound mag")
    c = [c[k] for k in range(len(c))]
    N = len(c) - 1
    if one is None:
        one = opaque_one(c[N])
    lead = c[N]
    a = [x / lead for x in c]
    d = jnp.zeros((), jnp.int32)
    if mag is not None:
        neg = jnp.ones((), bool)
        for k in range(N):
            neg = neg & (jnp.abs(a[k]) <= deflate_tol * (mag[k] / jnp.abs(lead)))
            a[k] = jnp.where(neg, 0.0, a[k])
            d = d + neg.astype(jnp.int32)
    a, d = materialise(a, one), materialise(d.astype(jnp.float64), one)
    lam = _graeffe_max_modulus(a[::-1], one, graeffe_steps)

    # λ = ρ μ with ρ = 2^t: exact scaling of the coefficients
    t = jnp.round(jnp.log2(jnp.where(lam > 0, lam, 1.0)))
    rho, inv = materialise(_pow2(t), one), _pow2(-t)
    f = inv
    noise = [None] * N
    for k in range(N - 1, -1, -1):
        a[k] = a[k] * f
        if certify:
            noise[k] = (NOISE_U * f) * (mag[k] / jnp.abs(lead))
        f = f * inv
    deflated = list(a)  # the scaled polynomial, zero roots still at 0
    # the d deflated zero roots -> μ = -1: p <- p (1 + μ) / μ, i.e. a_k <- a_k + a_{k+1}
    q = materialise(_zeros_to_minus_one(a, d)[::-1], one)

    eps = eps_rel * jnp.maximum(1.0, lam)
    e = materialise(eps / rho, one)
    h_m = materialise(_hurwitz(q, -e).astype(jnp.float64), one) > 0  # α < -ε
    h_p = materialise(_hurwitz(q, e).astype(jnp.float64), one) > 0   # α < ε
    zeros = d > 0
    cls = jnp.where(~h_p, UNSTABLE, jnp.where(h_m & ~zeros, STABLE, MARGINAL)).astype(jnp.int8)

    # α in [lo, hi): lo is never Hurwitz, hi always
    U = 1.01 * lam / rho + 2.0 * e
    st, un = cls == STABLE, cls == UNSTABLE
    lo = jnp.where(st, -U, jnp.where(un, e, -e))
    hi = jnp.where(st, -e, jnp.where(un, U, e))

    # Bisection on the order-preserving integer image of the doubles. The width is
    # rounded up to a power of two 2^m (raising hi keeps it Hurwitz), so it is
    # 2^(m-k) after k steps and lo is the only loop state.
    lo_key = _float_key(lo)
    m = _exponent((_float_key(hi) - lo_key).astype(jnp.float64))  # 2^m > width

    def bisect(k, lo_key):
        mid = lo_key + jnp.where(m - 1.0 - k >= 0, _pow2_int(m - 1.0 - k), 0)
        return jnp.where(_hurwitz(q, _key_float(mid)), lo_key, mid)

    lo_key = lax.fori_loop(0, bisection_steps, bisect, lo_key)
    lo = _key_float(lo_key)
    width = jnp.where(m - bisection_steps >= 0, _pow2_int(m - bisection_steps), 1)
    hi = jnp.minimum(_key_float(lo_key + width), hi)

    if newton_steps > 0:
        def newton(_, state):  # from the Hurwitz end; bisection when a step fails to halve
            lo, hi, z, dx_old = state
            s_newton = hi - z
            use = (s_newton > lo) & (2.0 * z <= dx_old)
            s = jnp.where(z < 0, hi, jnp.where(use, s_newton, 0.5 * (lo + hi)))
            dx = jnp.where(z < 0, dx_old, jnp.where(use, z, 0.5 * (hi - lo)))
            zs = materialise(_newton_z(q, s), one)
            h = zs >= 0
            return jnp.where(h, lo, s), jnp.where(h, s, hi), jnp.where(h, zs, z), dx

        # the first pass evaluates the step at hi (z < 0 marks "unknown")
        state = (lo, hi, -jnp.ones_like(lo), hi - lo)
        lo, hi, z, _ = lax.fori_loop(0, newton_steps + 1, newton, state)
        alpha = jnp.clip(hi - jnp.where(z >= 0, z, 0.0), lo, hi)
    else:
        alpha = 0.5 * (lo + hi)
    if certify:
        tol = (VERIFY_REL if verify_rel is None else verify_rel) * jnp.maximum(1.0, lam) / rho
        zero_abscissa = zeros & (cls == MARGINAL)
        ok = _certified(deflated, noise + [jnp.zeros_like(alpha)], d, alpha, tol, zero_abscissa)
        # the class is then that of the truth
        ok = ok & (zero_abscissa | ((jnp.abs(alpha - e) > tol) & (jnp.abs(alpha + e) > tol)))
    # with deflated zero roots α = max(0, α of the others); only a marginal class needs it
    alpha = jnp.where(zeros & (cls == MARGINAL), jnp.maximum(alpha, 0.0), alpha) * rho
    # non-finite input: NaN and marginal, as stability_class(NaN, NaN) gives
    finite = jnp.isfinite(_sum(q)) & jnp.isfinite(lam)
    nan = jnp.full_like(alpha, jnp.nan)
    out = (jnp.where(finite, alpha, nan), jnp.where(finite, lam, nan), jnp.where(finite, cls, jnp.int8(MARGINAL)))
    return out + (ok | ~finite,) if certify else out


def pencil_charpoly(C, one=None):
    """Ascending coefficients of ``det P(λ)`` and of the permanent of ``|P|`` for the
    matrix polynomial ``P(λ) = Σ_k C[k] λ^k`` (``C[k]``: n x n nested lists of scalars)."""
    return _charpoly_lists(C, one)


def pencil_abscissa_class(C, eps_rel=EPS_REL, one=None, certify=False):
    """``(α, max|λ|, class)`` of the roots of ``det P(λ)`` (:func:`poly_abscissa_class`
    with the permanent bound of :func:`pencil_charpoly` for the zero-root deflation);
    with ``certify``, ``verified`` last (module notes, 6)."""
    if one is None:
        one = opaque_one(C[-1][0][0])
    c, mag = _charpoly_lists(C, one)
    return poly_abscissa_class(c, mag, eps_rel, one=one, certify=certify)

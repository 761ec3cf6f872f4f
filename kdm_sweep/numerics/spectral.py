"""Extreme eigenvalues of ``H = Y + Yᴴ`` for the rank-structured admittances of a KDM.

For ``n < 6`` joints the force admittance (32) factors as ``Y_w(s) = J X(s)``
(``X`` is n × 6), so ``Q⊥ᵀ H Q⊥ = 0`` for an orthonormal basis ``Q⊥`` of
``range(J)⊥``. In the basis ``[Q, Q⊥]`` (``J = Q R``)::

    H' = [[A, C], [Cᴴ, 0]],   A = Qᵀ H Q (n × n),   C = Qᵀ Y Q⊥ (n × (6 - n)),

hence, by Courant-Fischer on ``range(Q⊥)``, ``λ_min(H) <= 0 <= λ_max(H)``, and by the
Schur complement of the zero block, for ``x ≠ 0``::

    det(x I - H') = x^(6 - 2n) q(x),   q(x) = det(x² I - x A - G),   G = C Cᴴ ⪰ 0,

a real-rooted polynomial of degree ``2n`` (n ≤ 3) whose roots are the eigenvalues of
``H`` other than the ``6 - 2n`` structural zeros. For n = 4, 5, ``G`` has rank
``<= 6 - n < n`` and ``q`` a ``(2n - 6)``-fold structural root 0: the polynomial is then
the sextic ``p(x) = q(x) / x^(2n - 6) = det(x I - H')`` (its coefficients from power sums,
:func:`_charpoly6`). (``C = 0`` exactly when ``S`` maps ``range(J)`` into itself, Prop. 3.)

The extremes, per point, without an eigen-decomposition (SPEC §10, issue 6):

1. scale: ``s = ||H||_F = sqrt(||A||_F² + 2 tr G)``;
2. *Laguerre's method* on ``q(x)`` (top root) and ``q(-x)`` (bottom root) (n = 4, 5:
   on ``p``) from the Laguerre-Samuelson bound ``μ + σ sqrt(N - 1)`` of its N = 2n
   (n = 4, 5: 6) roots (``Σ r = tr A``, ``Σ r² = s²``). For a real-rooted polynomial
   started outside its roots it converges monotonically and cubically to the extreme
   root (linearly, ratio <= 0.42 for ``N = 6``, at a cluster); stopped at a step
   <= 1e-8 s, or where ``|q|`` is down to the noise of its coefficients;
3. *Newton polish* on ``log det(x I - H')`` evaluated from the n × n Schur complement
   ``F(x) = x I - A - G/x``: n <= 3 by its adjugate,
   ``d/dx log q = n/x + tr(F⁻¹ (I + G/x²))``; n = 4, 5 by the pivots ``d_k`` of
   ``F = L D Lᴴ``, ``d/dx log p = (6 - n)/x + Σ d_k'/d_k`` (forward mode; from above
   ``λ_max`` ``F ≻ 0``, a Cholesky factorisation). Unlike the coefficients of ``q`` this
   is backward stable in ``H`` (error ~ ε s, like LAPACK) for clustered spectra too;
4. a zero cluster (``C = 0``, ``A ⪰ 0``: λ_min = 0 with multiplicity ``6 - n``, where
   Laguerre is only linear) is recognised by an inertia test: if
   ``F_-(τ) = τ I + A - G/τ ≻ 0`` (``LDLᴴ`` pivots) then ``λ_min ∈ (-τ s, 0]`` and
   λ_min := 0 (``τ = 1e-14``); the same test from above for ``λ_max``.

The ``*_checked`` variants certify each result by two more inertia tests
(:func:`_verified`): ``|Δλ| <= VERIFY_TOL s`` or ``verified`` False (the callers then
use ``eigvalsh``).

Measured against ``numpy.linalg.eigvalsh`` in tests/test_spectral.py (n = 1 .. 5).
All of it is unrolled elementwise arithmetic on per-point scalars (n <= 5 =
``MAX_N``): no LAPACK call and no batched small dot in the compiled kernels.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import smallmat

__all__ = ["MAX_N", "block_form", "block_charpoly", "block_extremes", "block_extremes_checked", "block_nu",
           "force_nu", "force_nu_checked", "force_extremes_checked",
           "force_block_factors", "force_block"]

MAX_N = 5
TAU = 1e-14  # zero-cluster inertia test, relative to ||H||_F
LAGUERRE_TOL = 1e-8  # relative step that ends the polynomial phase
NEWTON_TOL = 1e-12  # relative step that ends the polish (error ≤ step, or step²/gap)
VERIFY_TOL = 1e-10  # certified |Δλ| / ||H||_F of a verified result
ERR_COEF = 64 * 2.2e-16  # n >= 4: coefficient error bound of p per unit of its majorant
NOISE = 256 * 2.2e-16  # |q| below NOISE Σ|c_k||x|^k: q is rounding residue there
LAGUERRE_MAXIT = 40  # ratio <= 0.42 at clusters: 2 -> 1e-8 in < 23 steps
COMPACT_AFTER = 7  # Laguerre steps on the whole ω grid before compaction (mean ~5-7 on W1)
NEWTON_MAXIT = 40  # linear (ratio 1/2) only inside a cluster tighter than the noise


# Internally a Hermitian n × n matrix is ``(d, o)``: ``d[i]`` the real diagonal and
# ``o[i, j] = (re, im)`` for ``i < j``, every entry a per-point real scalar. Under ``vmap``
# each is its own (batch,) array and XLA fuses the unrolled real arithmetic; measured on
# XLA:CPU this is ~1.8x faster than 3 × 3 array ops (tiny batched dots and reductions)
# and ~1.4x faster than complex128 scalars.
def _herm(X):
    n = X.shape[-1]
    return ([jnp.real(X[i, i]) for i in range(n)],
            {(i, j): (jnp.real(X[i, j]), jnp.imag(X[i, j])) for i in range(n) for j in range(i + 1, n)})


def _herm_array(h):
    d, o = h
    n = len(d)
    rows = []
    for i in range(n):
        row = []
        for j in range(n):
            if i == j:
                row.append(d[i] + 0j)
            elif i < j:
                row.append(o[i, j][0] + 1j * o[i, j][1])
            else:
                row.append(o[j, i][0] - 1j * o[j, i][1])
        rows.append(jnp.stack(row))
    return jnp.stack(rows)


# -- real polynomials as coefficient lists, low degree first -------------------------------
def _pmul(a, b):
    out = [0.0] * (len(a) + len(b) - 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            out[i + j] = out[i + j] + x * y
    return out


def _padd(*ps, signs=None):
    m = max(len(p) for p in ps)
    signs = signs or [1.0] * len(ps)
    return [sum(sg * p[k] for sg, p in zip(signs, ps) if k < len(p)) for k in range(m)]


def _charpoly(A, G):
    """``q(x) = det(x² I - x A - G)`` (low -> high; monic, the leading 1 left implicit)."""
    (dA, oA), (dG, oG) = A, G
    n = len(dA)
    m = [[-dG[i], -dA[i], 1.0] for i in range(n)]
    re = {k: [-oG[k][0], -oA[k][0]] for k in oA}
    im = {k: [-oG[k][1], -oA[k][1]] for k in oA}

    def ab2(k):  # |m_k|²
        return _padd(_pmul(re[k], re[k]), _pmul(im[k], im[k]))

    if n == 1:
        q = m[0]
    elif n == 2:
        q = _padd(_pmul(m[0], m[1]), ab2((0, 1)), signs=[1.0, -1.0])
    else:  # m00 m11 m22 + 2 Re(m01 m12 conj(m02)) - m00|m12|² - m11|m02|² - m22|m01|²
        pr = _padd(_pmul(re[0, 1], re[1, 2]), _pmul(im[0, 1], im[1, 2]), signs=[1.0, -1.0])
        pi = _padd(_pmul(re[0, 1], im[1, 2]), _pmul(im[0, 1], re[1, 2]))
        cyc = _padd(_pmul(pr, re[0, 2]), _pmul(pi, im[0, 2]))
        q = _padd(_pmul(_pmul(m[0], m[1]), m[2]), cyc, cyc,
                  _pmul(m[0], ab2((1, 2))), _pmul(m[1], ab2((0, 2))), _pmul(m[2], ab2((0, 1))),
                  signs=[1.0, 1.0, 1.0, -1.0, -1.0, -1.0])
    return q[:-1]


# -- n = 4, 5: the sextic p(x) = det(x I - H') = q(x) / x^(2n - 6) by power sums -----------
# Complex entries are ``(re, im)`` pairs, ``im`` None where the entry is real (a diagonal
# entry of a Hermitian matrix): no multiplications by a zero imaginary part are emitted.
def _ent(h, i, j):
    """Entry ``(i, j)`` of the Hermitian ``h = (d, o)``."""
    d, o = h
    if i == j:
        return d[i], None
    if i < j:
        return o[i, j]
    r, im = o[j, i]
    return r, -im


def _mul(a, b):
    """``a b`` of two ``(re, im)`` entries."""
    (ar, ai), (br, bi) = a, b
    if ai is None:
        return ar * br, (None if bi is None else ar * bi)
    if bi is None:
        return ar * br, ai * br
    return ar * br - ai * bi, ar * bi + ai * br


def _csum(terms):
    re = sum(t[0] for t in terms)
    ims = [t[1] for t in terms if t[1] is not None]
    return re, (sum(ims) if ims else None)


def _re_mul(a, b):
    """``Re(a b)``."""
    (ar, ai), (br, bi) = a, b
    return ar * br if ai is None or bi is None else ar * br - ai * bi


def _hprod(X, Y):
    """``X Y`` as ``(d, o)`` for Hermitian ``X``, ``Y`` whose product is Hermitian (they
    commute: ``A A²``, ``G G``): the diagonal and the upper triangle only."""
    n = len(X[0])
    d = [sum(_re_mul(_ent(X, i, k), _ent(Y, k, i)) for k in range(n)) for i in range(n)]
    o = {(i, j): _csum([_mul(_ent(X, i, k), _ent(Y, k, j)) for k in range(n)])
         for i in range(n) for j in range(i + 1, n)}
    return d, o


def _hdot(X, Y):
    """``tr(X Y)`` of Hermitian ``X``, ``Y`` (real)."""
    (dx, ox), (dy, oy) = X, Y
    return sum(a * b for a, b in zip(dx, dy)) + 2.0 * sum(ox[k][0] * oy[k][0] + ox[k][1] * oy[k][1] for k in ox)


def _traces(A, G, C):
    """The traces of ``A`` and ``G`` that the power sums of :func:`_charpoly6` need (n = 4, 5):
    ``ta[k] = tr A^k`` (k = 1..n), ``g[j] = tr(A^j G)`` (j = 0..n-1) and, for m = 6 - n = 2,
    ``h = (tr G², tr AG², tr A²G², tr (AG)²)``. From ``C`` (n × m, ``G = C Cᴴ``) through
    the m × m moments ``W_j = Cᴴ A^j C`` (cheaper than n × n products), else from ``G``."""
    n = len(A[0])
    A2 = _hprod(A, A)
    A3 = _hprod(A, A2) if n == 5 else None
    ta = [sum(A[0]), _hdot(A, A), _hdot(A, A2), _hdot(A2, A2)] + ([_hdot(A2, A3)] if n == 5 else [])
    h = None
    if C is not None:
        m = 6 - n
        V0 = C
        V1 = {(i, l): _csum([_mul(_ent(A, i, k), V0[k, l]) for k in range(n)]) for i in range(n) for l in range(m)}
        V2 = {(i, l): _csum([_mul(_ent(A, i, k), V1[k, l]) for k in range(n)]) for i in range(n) for l in range(m)}

        def gram(X, Y):  # Xᴴ Y (Hermitian here: Cᴴ A^j C), diagonal and upper triangle
            d = [sum(X[i, l][0] * Y[i, l][0] + X[i, l][1] * Y[i, l][1] for i in range(n)) for l in range(m)]
            o = {(l, k): (sum(X[i, l][0] * Y[i, k][0] + X[i, l][1] * Y[i, k][1] for i in range(n)),
                          sum(X[i, l][0] * Y[i, k][1] - X[i, l][1] * Y[i, k][0] for i in range(n)))
                 for l in range(m) for k in range(l + 1, m)}
            return d, o

        W = [gram(V0, V0), gram(V0, V1), gram(V1, V1), gram(V1, V2)] + ([gram(V2, V2)] if n == 5 else [])
        g = [sum(w[0]) for w in W]
        if m == 2:  # tr(A^a G A^b G) = tr(W_a W_b)
            h = (_hdot(W[0], W[0]), _hdot(W[1], W[0]), _hdot(W[2], W[0]), _hdot(W[1], W[1]))
        return ta, g, h
    pairs = [(i, j) for i in range(n) for j in range(n)]
    K = {(i, j): _csum([_mul(_ent(A, i, k), _ent(G, k, j)) for k in range(n)]) for i, j in pairs}  # A G
    g = [sum(G[0]), _hdot(A, G), _hdot(A2, G)]
    if n == 4:
        g.append(sum(_re_mul(_ent(A2, i, j), K[j, i]) for i, j in pairs))  # tr(A² · A G)
        h = (_hdot(G, G), sum(_re_mul(K[i, j], _ent(G, j, i)) for i, j in pairs),
             sum(K[k][0] * K[k][0] + K[k][1] * K[k][1] for k in pairs),  # tr(A G G A) = ||A G||_F²
             sum(_re_mul(K[i, j], K[j, i]) for i, j in pairs))
    else:
        g += [_hdot(A3, G), sum(_re_mul(_ent(A3, i, j), K[j, i]) for i, j in pairs)]  # tr(A³ · A G)
    return ta, g, h


def _tmul(a, b, m):
    """Product of two polynomials in ``t`` (coefficient lists, Python 0.0 = structural
    zero) truncated at degree ``m``."""
    out = [0.0] * (m + 1)
    for i, x in enumerate(a):
        for j, y in enumerate(b):
            if i + j <= m and not _zero(x) and not _zero(y):
                out[i + j] = out[i + j] + x * y
    return out


def _charpoly6(A, G, C=None, errors=False):
    """``p(x) = det(x I - H') = q(x) / x^(2n - 6)`` for n = 4, 5 (low -> high, monic, the
    leading 1 left implicit) by Newton's identities on the power sums
    ``p_k = tr(H'^k) = tr(L^k)``, ``L = [[A, G], [I, 0]]`` (q's companion: H's eigenvalues
    and 2n - 6 zeros), the words in ``A`` and ``G`` of weight k::

        p1 = tr A,  p2 = tr A² + 2 tr G,  p3 = tr A³ + 3 tr AG,
        p4 = tr A⁴ + 4 tr A²G + 2 tr G²,  p5 = tr A⁵ + 5 tr A³G + 5 tr AG²,
        p6 = tr A⁶ + 6 tr A⁴G + 6 tr A²G² + 3 tr (AG)² + 2 tr G³.

    Each sum is split by its degree j in ``G`` (``G -> t G``): ``e_k = Σ_j t^j e_k^(j)``,
    ``e_k^(j)`` the principal k × k minors of ``H'`` with j rows in its zero m × m block,
    so ``e_k^(j) = 0`` for ``j > m`` or ``k > n + j``. Those are set to 0 exactly (the
    identities would leave rounding residue ~ ε there) and every other part carries an
    error ~ ε relative to its own size: a small ``C`` (a cluster of tiny eigenvalues at 0,
    ~ ||C||²) gives the low coefficients (``e_6 = det H'`` ~ ||C||^(2m)) to a few ulps of
    themselves, as the determinant expansion of n <= 3 does. But ``e_k^(0) = e_k(A)`` comes
    from the power sums of ``A`` with an error ~ ε (absolute, ``||H'||_F = 1``) also where
    it is tiny (by interlacing, A has tiny eigenvalues when H has a cluster of 3 (n = 4)
    or 2 (n = 5) tiny ones): with ``errors``, also bounds ``~ ε Σ |terms|`` on the error
    of each coefficient, from the same recursion, unsigned, on majorants of the parts
    (``a^k`` for ``tr A^k``, ``a^j g`` for ``tr A^j G``, ``a^j g²`` for the terms in ``G²``;
    ``a = ||A||_F``, ``g = tr G``), for Laguerre's noise test: ``NOISE |c_k| + ERR_COEF
    Σ|terms|`` (Horner's rounding and the error of c_k; against exact rational arithmetic
    the errors measured <= 0.04 of that bound). Returns ``(c, err)`` (``err``: None
    without ``errors``)."""
    n = len(A[0])
    m = 6 - n
    ta, g, h = _traces(A, G, C)
    # power sums as t-polynomials, only the parts the nonzero e_k^(j) use (p_i^(0), i <= n;
    # p_i^(1), i <= n + 1; p_i^(2), i = 4..6)
    ps = [[ta[k - 1] if k <= n else 0.0] for k in range(1, 7)]
    for k in range(2, n + 2):
        ps[k - 1].append(k * g[k - 2])
    if m == 2:
        ps[3].append(2.0 * h[0])
        ps[4].append(5.0 * h[1])
        ps[5] = [0.0, 0.0, 6.0 * h[2] + 3.0 * h[3]]
    e = _newton_identities(ps, n, m, signed=True)
    tot = [sum(x for x in ek if not _zero(x)) for ek in e]
    c = [tot[6 - j] if j % 2 == 0 else -tot[6 - j] for j in range(6)]
    if not errors:
        return c, None
    a2 = ta[1]  # ||A||_F²
    a = jnp.sqrt(a2)
    g0 = g[0]
    pw = [1.0, a, a2, a2 * a, a2 * a2, a2 * a2 * a]
    mj = [[pw[k] if k <= n else 0.0] for k in range(1, 7)]
    for k in range(2, n + 2):
        mj[k - 1].append(k * g0 * pw[k - 2])
    if m == 2:
        g2 = g0 * g0
        mj[3].append(2.0 * g2)
        mj[4].append(5.0 * g2 * a)
        mj[5] = [0.0, 0.0, 9.0 * g2 * a2]
    E = _newton_identities(mj, n, m, signed=False)
    return c, [NOISE * jnp.abs(ck) + ERR_COEF * sum(x for x in E[6 - j] if not _zero(x)) for j, ck in enumerate(c)]


def _zero(x):
    return isinstance(x, float) and x == 0.0


def _newton_identities(ps, n, m, signed):
    """``e_k`` (k = 0..6) as t-polynomials (degree <= m) from the power sums ``ps``
    (``k e_k = Σ_i (-1)^(i-1) e_(k-i) p_i``); unsigned: the same sums of absolute
    values (``ps`` majorants). ``e_k^(j) = 0`` for ``k > n + j`` (structural)."""
    e = [[1.0]]
    for k in range(1, 7):
        acc = [0.0] * (m + 1)
        for i in range(1, k + 1):
            term = _tmul(e[k - i], ps[i - 1], m)
            sg = 1.0 if (i % 2 or not signed) else -1.0
            acc = [a if _zero(t) else a + sg * t for a, t in zip(acc, term)]
        e.append([0.0 if k > n + j or _zero(a) else a / k for j, a in enumerate(acc)])
    return e


def block_charpoly(A, G):
    """Coefficients (low -> high, real, monic) of ``q(x) = det(x² I - x A - G)``.

    ``A``, ``G``: n × n Hermitian. n <= 3: the expansion of the Hermitian determinant of
    the quadratic matrix polynomial (degree 2n). n = 4, 5: the sextic ``q(x) / x^(2n - 6)
    = det(x I - H')`` (``G`` of rank <= 6 - n), by power sums (:func:`_charpoly6`).
    """
    A, G = _herm(A), _herm(G)
    c = _charpoly(A, G) if len(A[0]) <= 3 else _charpoly6(A, G)[0]
    return jnp.stack(c + [jnp.ones_like(c[0])])


def _horner(c, x):
    """``q(x), q'(x), q''(x) / 2`` of the monic ``c`` (low -> high, leading 1 implicit)."""
    p, dp, d2 = jnp.ones_like(x), jnp.zeros_like(x), jnp.zeros_like(x)
    for a in c[::-1]:
        d2 = d2 * x + dp
        dp = dp * x + p
        p = p * x + a
    return p, dp, d2


def _laguerre(c, x, act, maxit, err=None):
    """Laguerre steps toward the largest root of the monic real-rooted ``c`` from ``x``
    above it (monotone), on the lanes where ``act``; a lane stops at a step <= tol.
    ``err`` (n >= 4): per-coefficient noise levels ``NOISE |c_k| + (the error bound of
    c_k)``, in place of ``NOISE |c_k|`` (the leading 1 is exact)."""
    N = len(c)

    def body(st):
        x, act, k = st
        p, dp, d2 = _horner(c, x)
        ip = 1.0 / p
        g = dp * ip
        h = g * g - 2.0 * d2 * ip
        step = N / (g + jnp.sqrt(jnp.maximum((N - 1) * (N * h - g * g), 0.0)))
        # |p| at the level of its own rounding error (Horner: <= 2Nε Σ|c_k||x|^k): a
        # (near-)multiple root whose coefficients have split it off the real axis, where
        # a step could jump past it. Stop; the Newton polish (matrix form) finishes.
        ax = jnp.abs(x)
        if err is None:
            bound = jnp.ones_like(x)
            for a in c[::-1]:
                bound = bound * ax + jnp.abs(a)
            noise = NOISE * bound
        else:  # also where the coefficients' own errors reach |p| (a cluster below ~sqrt(ε))
            noise = jnp.full_like(x, NOISE)
            for a in err[::-1]:
                noise = noise * ax + a
        good = act & jnp.isfinite(step) & (step > 0) & (jnp.abs(p) > noise)
        return jnp.where(good, x - step, x), good & (step > LAGUERRE_TOL), k + 1

    x, act, _ = jax.lax.while_loop(lambda st: (st[2] < maxit) & jnp.any(st[1]), body, (x, act, 0))
    return x, act


def _laguerre_top(c, x0, done, err=None):
    """Largest root of ``c`` from ``x0``. Over a vector of lanes (the ω grid of a point)
    the loop runs to the slowest lane, so after ``COMPACT_AFTER`` steps the (few) lanes
    still moving are gathered into a ``1/8``-width buffer and finished there."""
    act = ~done
    W = x0.shape[0] if x0.ndim == 1 else 0
    if W < 32:
        return _laguerre(c, x0, act, LAGUERRE_MAXIT, err)[0]
    x, act = _laguerre(c, x0, act, COMPACT_AFTER, err)
    L = max(4, W // 8)
    idx = jnp.nonzero(act, size=L, fill_value=W)[0]
    take = [jnp.take(a, idx, mode="clip") for a in c]
    terr = None if err is None else [jnp.take(a, idx, mode="clip") for a in err]
    xs, acts = _laguerre(take, jnp.take(x, idx, mode="clip"), idx < W, LAGUERRE_MAXIT - COMPACT_AFTER, terr)
    x = x.at[idx].set(xs, mode="drop")
    act = act.at[idx].set(acts, mode="drop")
    return _laguerre(c, x, act, LAGUERRE_MAXIT, err)[0]  # lanes beyond the buffer (rare): 0 steps


def _shifted(A, G, x):
    """``F(x) = x I - A - G/x`` as ``(d, o)``."""
    (dA, oA), (dG, oG) = A, G
    ix = 1.0 / x
    return ([x - a - g * ix for a, g in zip(dA, dG)],
            {k: (-oA[k][0] - oG[k][0] * ix, -oA[k][1] - oG[k][1] * ix) for k in oA}), ix


def _adjugate(F, full=True):
    """``(adj F as (d, o), det F, leading minors > 0)`` of a Hermitian ``F`` (n <= 3).
    ``full=False`` skips the entries the determinant does not need."""
    d, o = F
    n = len(d)
    if n == 1:
        return ([jnp.ones_like(d[0])], {}), d[0], d[0] > 0
    if n == 2:
        r, i = o[0, 1]
        det = d[0] * d[1] - (r * r + i * i)
        return ([d[1], d[0]], {(0, 1): (-r, -i)}), det, (d[0] > 0) & (det > 0)
    (r01, i01), (r02, i02), (r12, i12) = o[0, 1], o[0, 2], o[1, 2]
    a00 = d[1] * d[2] - (r12 * r12 + i12 * i12)
    a22 = d[0] * d[1] - (r01 * r01 + i01 * i01)
    a01 = (r02 * r12 + i02 * i12 - r01 * d[2], i02 * r12 - r02 * i12 - i01 * d[2])  # f02 f12* - f01 f22
    a02 = (r01 * r12 - i01 * i12 - r02 * d[1], r01 * i12 + i01 * r12 - i02 * d[1])  # f01 f12 - f02 f11
    det = d[0] * a00 + (r01 * a01[0] + i01 * a01[1]) + (r02 * a02[0] + i02 * a02[1])
    pd = (d[0] > 0) & (a22 > 0) & (det > 0)
    if not full:
        return None, det, pd
    a11 = d[0] * d[2] - (r02 * r02 + i02 * i02)
    a12 = (r02 * r01 + i02 * i01 - d[0] * r12, i02 * r01 - r02 * i01 - d[0] * i12)  # f02 f01* - f00 f12
    return ([a00, a11, a22], {(0, 1): a01, (0, 2): a02, (1, 2): a12}), det, pd


def _ldl_pivots(F):
    """The pivots of ``F = L D Lᴴ`` (no pivoting) of a Hermitian ``F`` (any n), each
    step ``F_ij -= conj(F_ki) F_kj / F_kk`` on the trailing upper triangle."""
    d, o = F
    n = len(d)
    d, o = list(d), dict(o)
    piv = []
    for k in range(n):
        piv.append(d[k])
        if k == n - 1:
            break
        ik = 1.0 / d[k]
        for i in range(k + 1, n):
            ar, ai = o[k, i]
            d[i] = d[i] - (ar * ar + ai * ai) * ik
            for j in range(i + 1, n):
                br, bi = o[k, j]
                r, im = o[i, j]
                o[i, j] = (r - (ar * br + ai * bi) * ik, im - (ar * bi - ai * br) * ik)
    return piv


def _dlogp(A, G, x):
    """n = 4, 5: ``d/dx log det(x I - H') = (6 - n)/x + d/dx log det F(x)``, the latter
    ``Σ_k d_k'/d_k`` over the ``LDLᴴ`` pivots of ``F(x)`` (forward mode). The polish runs
    from above ``λ_max``, where ``F(x) ≻ 0``: there the pivots are those of a backward
    stable Cholesky factorisation (the adjugate of a 4 × 4 or 5 × 5 would cost more)."""
    n = len(A[0])

    def pivots(x):
        return _ldl_pivots(_shifted(A, G, x)[0])

    p, dp = jax.jvp(pivots, (x,), (jnp.ones_like(x),))
    return (6 - n) / x + sum(b / a for a, b in zip(p, dp))


def _dlogq(A, G, x):
    """``d/dx log q(x) = n/x + tr(F⁻¹ (I + G/x²))``, ``F = x I - A - G/x`` (n <= 3;
    n = 4, 5: :func:`_dlogp`, without q's structural zeros)."""
    n = len(A[0])
    if n > 3:
        return _dlogp(A, G, x)
    F, ix = _shifted(A, G, x)
    (da, oa), det, _ = _adjugate(F)
    dG, oG = G
    tr = sum(da)
    trg = sum(a * g for a, g in zip(da, dG)) + 2.0 * sum(oa[k][0] * oG[k][0] + oa[k][1] * oG[k][1] for k in oa)
    return n * ix + (tr + ix * ix * trg) / det


def _pd(F):
    """``F ≻ 0`` by the pivots of ``LDLᴴ`` (no pivoting): if they are all > 0 the
    factorisation is that of ``F + E``, ``||E|| ~ ε ||F||`` (as Cholesky), so the test is
    right to rounding even for clustered eigenvalues (unlike minors/determinants)."""
    d, o = F
    n = len(d)
    if n > 3:
        ok = None
        for p in _ldl_pivots(F):
            ok = p > 0 if ok is None else ok & (p > 0)
        return ok
    d1 = d[0]
    if n == 1:
        return d1 > 0
    r01, i01 = o[0, 1]
    d2 = d[1] - (r01 * r01 + i01 * i01) / d1
    if n == 2:
        return (d1 > 0) & (d2 > 0)
    (r02, i02), (r12, i12) = o[0, 2], o[1, 2]
    # l21 = (conj(f12) - conj(f02) f01 / d1) / d2
    tr = r12 - (r02 * r01 + i02 * i01) / d1
    ti = -i12 - (r02 * i01 - i02 * r01) / d1
    d3 = d[2] - (r02 * r02 + i02 * i02) / d1 - (tr * tr + ti * ti) / d2
    return (d1 > 0) & (d2 > 0) & (d3 > 0)


def _below(A, G, x):
    """``λ_max(H') < x`` for ``x > 0``: ``F(x) ≻ 0`` (Sylvester's law of inertia)."""
    F, _ = _shifted(A, G, x)
    return _pd(F)


def _newton_top(A, G, x0, done):
    def body(st):
        x, act, k = st
        step = 1.0 / _dlogq(A, G, x)
        good = act & jnp.isfinite(step) & (jnp.abs(step) < 1e-3)
        return jnp.where(good, x - step, x), good & (jnp.abs(step) > NEWTON_TOL), k + 1

    x, _, _ = jax.lax.while_loop(lambda st: (st[2] < NEWTON_MAXIT) & jnp.any(st[1]), body, (x0, ~done, 0))
    return x


def _top(A, G, c, mean, err=None):
    """``λ_max`` of ``[[A, C], [Cᴴ, 0]]`` with ``||H'||_F = 1``; ``c``: q's coefficients
    (n >= 4: p's, ``err`` their error bounds)."""
    N = len(c)
    at_zero = _below(A, G, jnp.asarray(TAU))  # λ_max < τ (and >= 0): a zero cluster
    x0 = mean + jnp.sqrt(jnp.maximum((N - 1) * (1.0 / N - mean * mean), 0.0)) * (1 + 1e-12) + 1e-15
    x = _laguerre_top(c, jnp.where(at_zero, TAU, x0), at_zero, err)
    x = _newton_top(A, G, x, at_zero)
    return jnp.where(at_zero, 0.0, x)


def _verified(A, G, x):
    """``|x - λ_max(H')| <= VERIFY_TOL`` by two inertia tests (backward stable, unlike
    the coefficients of q): ``x + δ`` is above every eigenvalue and ``x - δ`` is not
    (the latter is implied by ``λ_max >= 0`` when ``x - δ <= 0``). ``F(y) ≻ 0`` means
    ``λ_max < y`` only for ``y > 0``: an ``x <= -δ`` (a root below the structural
    ``λ_max >= 0``, reached through a cluster at 0) is never verified."""
    hi = x + VERIFY_TOL
    up = (hi > 0) & _below(A, G, jnp.where(hi > 0, hi, 1.0))
    lo = x - VERIFY_TOL
    return up & ((lo <= 0) | ~_below(A, G, jnp.where(lo > 0, lo, 1.0)))


def _extremes(A, G, check=False, C=None):
    """``C`` (n >= 4 only, optional): ``G = C Cᴴ``'s factor, ``{(i, l): (re, im)}``."""
    (dA, oA), (dG, oG) = A, G
    n = len(dA)
    s2 = sum(a * a for a in dA) + 2.0 * sum(r * r + i * i for r, i in oA.values()) + 2.0 * sum(dG)
    s = jnp.sqrt(s2)
    s = jnp.where(s > 0, s, 1.0)
    iss = 1.0 / s
    iss2 = iss * iss
    An = ([a * iss for a in dA], {k: (r * iss, i * iss) for k, (r, i) in oA.items()})
    Gn = ([g * iss2 for g in dG], {k: (r * iss2, i * iss2) for k, (r, i) in oG.items()})
    Am = ([-a for a in An[0]], {k: (-r, -i) for k, (r, i) in An[1].items()})
    err = None
    if n <= 3:
        c = _charpoly(An, Gn)
    else:
        Cn = None if C is None else {k: (r * iss, i * iss) for k, (r, i) in C.items()}
        c, err = _charpoly6(An, Gn, Cn, errors=True)
    # q(-x) (n <= 3) or p(-x) (n >= 4), monic: the degree len(c) is even
    c_minus = [ck if k % 2 == 0 else -ck for k, ck in enumerate(c)]
    mean = sum(An[0]) / len(c)  # len(c) = 2n (n <= 3), 6: the number of roots
    hi = _top(An, Gn, c, mean, err)
    lo = -_top(Am, Gn, c_minus, -mean, err)
    if check:
        return s * lo, s * hi, _verified(An, Gn, hi) & _verified(Am, Gn, -lo)
    return s * lo, s * hi


def _nu(lo, hi):
    scale = jnp.maximum(hi, -lo)
    return jnp.where(scale > 0, lo / jnp.where(scale > 0, scale, 1.0), 0.0)


def block_extremes(A, G):
    """``(λ_min, λ_max)`` of ``H' = [[A, C], [Cᴴ, 0]]`` from ``A`` and ``G = C Cᴴ``
    (n <= 5; for n = 4, 5 ``G`` must have rank <= 6 - n, as ``C Cᴴ`` has)."""
    return _extremes(_herm(A), _herm(G))


def block_extremes_checked(A, G):
    """``(λ_min, λ_max, verified)``: :func:`block_extremes` and whether both are within
    ``VERIFY_TOL ||H||_F`` of the true extremes (inertia tests). A (near-)double extreme
    eigenvalue can defeat the coefficient phase; callers fall back to ``eigvalsh`` where
    ``verified`` is False (see :class:`kdm_sweep.engine.batching.GridKernel`)."""
    return _extremes(_herm(A), _herm(G), check=True)


def block_nu(A, G):
    """``ν = λ_min / max|λ|`` of ``H'`` (0 where ``H = 0``); ``λ_min <= 0 <= λ_max``."""
    return _nu(*block_extremes(A, G))


def block_form(J, Y):
    """``(A, G)`` of ``H = Y + Yᴴ`` for ``Y = J X`` (direct form, used by the tests)."""
    n = J.shape[1]
    Qf, _ = jnp.linalg.qr(J, mode="complete")
    Q, Qp = Qf[:, :n], Qf[:, n:]
    H = Y + jnp.conj(Y.T)
    C = Q.T @ Y @ Qp
    return Q.T @ H @ Q, C @ jnp.conj(C.T)


def force_block_factors(modal, J):
    """Per-point constants of ``Y_w`` (32) in a basis ``[Q, Q⊥]`` of ``range(J)``.

    From the modal factors ``(λ, U, P0, P1)`` of :func:`kdm_sweep.controllers.force.force_modal_factors`,
    ``Y_w(jω) = U diag(d) (P0 + P1/(jω))``, ``d_k = 1/(1 + jωλ_k)``, ``U = J V``. With
    ``Q`` from the QR factorisation of ``U`` (same range as J), ``Ut = Qᵀ U`` is upper
    triangular, and

    - ``Qᵀ Y Q = Σ_k d_k (T0_k - j T1_k/ω)``, ``T_k = Ut[:, k] (P Q)[k, :]``;
    - ``C = Qᵀ Y Q⊥ = Ut (D R0 + E R1)``, ``R = P Q⊥``, ``D = diag(d)``, ``E = -j D/ω``,
      so ``G = C Cᴴ = Ut D Γ(ω) D̄ Utᵀ`` with the n × n Hermitian
      ``Γ = R0 R0ᵀ + R1 R1ᵀ/ω² + j (R0 R1ᵀ - R1 R0ᵀ)/ω`` (Gram matrices, no 6 - n loop).

    Returns ``(λ, T0 + T0ᵀ, T0 - T0ᵀ, T1 + T1ᵀ, T1 - T1ᵀ, R0 R0ᵀ, R1 R1ᵀ, R0 R1ᵀ - R1 R0ᵀ, Ut)``
    for n <= 3. For n = 4, 5 (``R`` has ``6 - n < n`` columns) ``C`` itself is cheaper
    per ω than the Gram form, and the power sums of :func:`_charpoly6` want it: the
    factors are ``(λ, T0 + T0ᵀ, T0 - T0ᵀ, T1 + T1ᵀ, T1 - T1ᵀ, R0, R1, Ut)``.
    """
    lam, U, P0, P1 = modal
    n = J.shape[1]
    Qf = smallmat.householder_q(U)  # no LAPACK in the kernel
    Q, Qp = Qf[:, :n], Qf[:, n:]
    Ut = jnp.triu(Q.T @ U)  # R of U = Q R (below the diagonal: rounding)

    def outer(P):
        return jnp.einsum("ik,kj->kij", Ut, P)

    T0, T1 = outer(P0 @ Q), outer(P1 @ Q)
    tr = (0, 2, 1)
    R0, R1 = P0 @ Qp, P1 @ Qp
    if n > 3:
        return (lam, T0 + jnp.transpose(T0, tr), T0 - jnp.transpose(T0, tr), T1 + jnp.transpose(T1, tr),
                T1 - jnp.transpose(T1, tr), R0, R1, Ut)
    return (lam, T0 + jnp.transpose(T0, tr), T0 - jnp.transpose(T0, tr), T1 + jnp.transpose(T1, tr),
            T1 - jnp.transpose(T1, tr), R0 @ R0.T, R1 @ R1.T, R0 @ R1.T - R1 @ R0.T, Ut)


def _force_block(factors, omega):
    """``(A, G)`` as ``(d, o)`` pairs; n >= 4: ``(A, G, C)``."""
    lam, S0, K0, S1, K1 = factors[:5]
    n = lam.shape[0]
    a = [1.0 / (1.0 + (omega * lam[k]) ** 2) for k in range(n)]  # d_k = a_k + j b_k, |d_k|² = a_k
    b = [-omega * lam[k] * a[k] for k in range(n)]
    u = [-lam[k] * a[k] for k in range(n)]  # Re(-j d_k / ω)
    iw = 1.0 / omega
    v = [-a[k] * iw for k in range(n)]  # Im(-j d_k / ω)

    def comb(P0, P1, w0, w1, i, j):
        return sum(w0[k] * P0[k, i, j] + w1[k] * P1[k, i, j] for k in range(n))

    dA = [comb(S0, S1, a, u, i, i) for i in range(n)]
    oA = {(i, j): (comb(S0, S1, a, u, i, j), comb(K0, K1, b, v, i, j)) for i in range(n) for j in range(i + 1, n)}
    if n > 3:
        R0, R1, Ut = factors[5:]
        m = 6 - n
        # Z = D R0 + E R1 (n × m), C = Ut Z (Ut upper triangular), G = C Cᴴ
        Z = {(k, l): (a[k] * R0[k, l] + u[k] * R1[k, l], b[k] * R0[k, l] + v[k] * R1[k, l])
             for k in range(n) for l in range(m)}
        C = {(i, l): (sum(Ut[i, k] * Z[k, l][0] for k in range(i, n)), sum(Ut[i, k] * Z[k, l][1] for k in range(i, n)))
             for i in range(n) for l in range(m)}
        dG = [sum(C[i, l][0] * C[i, l][0] + C[i, l][1] * C[i, l][1] for l in range(m)) for i in range(n)]
        oG = {(i, j): (sum(C[i, l][0] * C[j, l][0] + C[i, l][1] * C[j, l][1] for l in range(m)),
                       sum(C[i, l][1] * C[j, l][0] - C[i, l][0] * C[j, l][1] for l in range(m)))
              for i in range(n) for j in range(i + 1, n)}
        return (dA, oA), (dG, oG), C
    g00, g11, h, Ut = factors[5:]
    # N = D Γ D̄ (Hermitian), then G = Ut N Utᵀ with Ut upper triangular
    iw2 = iw * iw
    N = {}
    for k in range(n):
        N[k, k] = (a[k] * (g00[k, k] + g11[k, k] * iw2), 0.0)
        for l in range(k + 1, n):
            pr, pi = a[k] * a[l] + b[k] * b[l], b[k] * a[l] - a[k] * b[l]  # d_k conj(d_l)
            gr, gi = g00[k, l] + g11[k, l] * iw2, h[k, l] * iw
            N[k, l] = (pr * gr - pi * gi, pr * gi + pi * gr)
            N[l, k] = (N[k, l][0], -N[k, l][1])
    # T = N Utᵀ: T[k, j] = Σ_{l >= j} N[k, l] Ut[j, l]
    T = {(k, j): (sum(N[k, l][0] * Ut[j, l] for l in range(j, n)), sum(N[k, l][1] * Ut[j, l] for l in range(j, n)))
         for k in range(n) for j in range(n)}
    # G[i, j] = Σ_{k >= i} Ut[i, k] T[k, j], i <= j
    dG = [sum(Ut[i, k] * T[k, i][0] for k in range(i, n)) for i in range(n)]
    oG = {(i, j): (sum(Ut[i, k] * T[k, j][0] for k in range(i, n)), sum(Ut[i, k] * T[k, j][1] for k in range(i, n)))
          for i in range(n) for j in range(i + 1, n)}
    return (dA, oA), (dG, oG)


def force_block(factors, omega):
    """``(A, G)`` of ``Y_w(jω) + Y_w(jω)ᴴ`` at one ``ω`` from :func:`force_block_factors`."""
    A, G = _force_block(factors, omega)[:2]
    return _herm_array(A), _herm_array(G)


def _force_extremes(factors, omega, check=False):
    A, G, *C = _force_block(factors, omega)
    return _extremes(A, G, check=check, C=C[0] if C else None)


def force_nu(factors, omega):
    """``ν(ω)`` of ``Y_w`` on the grid ``omega`` (or one ω) of one point
    (:func:`block_nu` of :func:`force_block`, elementwise over ω)."""
    return _nu(*_force_extremes(factors, omega))


def force_extremes_checked(factors, omega):
    """``(λ_min, λ_max, verified)`` of ``Y_w(jω) + Y_w(jω)ᴴ`` on ``omega`` (elementwise)."""
    return _force_extremes(factors, omega, check=True)


def force_nu_checked(factors, omega):
    """``(ν(ω), verified)``: :func:`force_nu` and the inertia check of every ω."""
    lo, hi, ok = _force_extremes(factors, omega, check=True)
    return _nu(lo, hi), ok

"""Dense linear algebra on the small matrices of one point (n <= 6), unrolled, no LAPACK.

``jit(vmap(...))`` of these is a set of fused elementwise loops over the batch, so the
sweep's kernels can be sharded over several host XLA devices: jaxlib 0.10's batched
LAPACK kernels can deadlock when several run side by side (docs/notes.md). Every
routine is a textbook backward-stable method; tests/test_smallmat.py compares them with
NumPy/LAPACK.

- :func:`cholesky`: ``A = L Lᵀ`` (A symmetric positive definite).
- :func:`lower_inverse`: ``L⁻¹`` by forward substitution.
- :func:`eigh`: ``A = W diag(λ) Wᵀ`` by cyclic Jacobi rotations (Golub & Van Loan,
  *Matrix Computations*, 4th ed., Alg. 8.5.2-8.5.3), λ unsorted.
- :func:`householder_q`: the complete orthogonal ``Q`` of ``A = Q [R; 0]`` (m × n,
  n <= m), its first n columns a basis of ``range(A)`` (Alg. 5.1.1-5.2.1).
- :func:`svdvals`: singular values of an m × n matrix (n <= m) by one-sided (Hestenes)
  Jacobi, accurate to a small multiple of ε relative to each σ for well-scaled columns.
- :func:`positive_definite`: the sign test ``H + shift I ≻ 0`` by the pivots of
  ``LDLᴴ`` (Sylvester's law of inertia), no eigenvalues.

Norms are sums of squares without rescaling: :func:`householder_q` and :func:`svdvals`
need entries within about 1e±150 (the kernels' J, M, B are O(1) in SI units).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["cholesky", "lower_inverse", "eigh", "householder_q", "svdvals", "positive_definite",
           "JACOBI_SWEEPS"]

JACOBI_SWEEPS = 10  # quadratic convergence: rounding level in 3-4 sweeps for n = 3, 6 for n = 6


def _entries(A):
    m, n = A.shape
    return [[A[i, j] for j in range(n)] for i in range(m)]


def _array(a):
    return jnp.stack([jnp.stack(row) for row in a])


def cholesky(A):
    """Lower-triangular ``L`` with ``A = L Lᵀ`` (A symmetric positive definite; NaN where
    a pivot is <= 0, like ``jnp.linalg.cholesky``)."""
    n = A.shape[0]
    a = _entries(A)
    zero = jnp.zeros_like(a[0][0])
    L = [[zero] * n for _ in range(n)]
    for j in range(n):
        d = a[j][j] - sum(L[j][k] * L[j][k] for k in range(j))
        L[j][j] = jnp.sqrt(jnp.where(d > 0, d, jnp.nan))
        for i in range(j + 1, n):
            L[i][j] = (a[i][j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    return _array(L)


def lower_inverse(L):
    """``L⁻¹`` of a lower-triangular ``L`` (forward substitution on the columns of I)."""
    n = L.shape[0]
    l = _entries(L)
    zero = jnp.zeros_like(l[0][0])
    X = [[zero] * n for _ in range(n)]
    for j in range(n):
        X[j][j] = 1.0 / l[j][j]
        for i in range(j + 1, n):
            X[i][j] = -sum(l[i][k] * X[k][j] for k in range(j, i)) / l[i][i]
    return _array(X)


def _rotation(app, aqq, apq):
    """``(c, s)`` of the Jacobi rotation zeroing ``apq`` (G&VL Alg. 8.5.2, sym.schur2)."""
    nz = apq != 0
    tau = (aqq - app) / (2.0 * jnp.where(nz, apq, 1.0))
    t = jnp.where(tau >= 0, 1.0, -1.0) / (jnp.abs(tau) + jnp.sqrt(1.0 + tau * tau))  # |t| <= 1
    t = jnp.where(nz, t, 0.0)
    c = 1.0 / jnp.sqrt(1.0 + t * t)
    return c, t * c


def _pairs(n):
    p, q = zip(*[(p, q) for p in range(n - 1) for q in range(p + 1, n)])
    return jnp.array(p), jnp.array(q)


def _givens(n, p, q, c, s):
    """The rotation ``G = I + (c - 1)(e_p e_pᵀ + e_q e_qᵀ) + s (e_p e_qᵀ - e_q e_pᵀ)``."""
    e = jnp.arange(n)
    ep, eq = (e == p).astype(c.dtype), (e == q).astype(c.dtype)
    return (jnp.eye(n, dtype=c.dtype) + (c - 1.0) * (jnp.outer(ep, ep) + jnp.outer(eq, eq))
            + s * (jnp.outer(ep, eq) - jnp.outer(eq, ep)))


def _sweeps(step, carry, npairs, sweeps, converged):
    """At most ``sweeps`` cyclic sweeps of ``step`` (one rotation per pair), stopping once
    ``converged(carry)`` holds after a sweep (under ``vmap``: for the whole batch)."""
    def one(st):
        k, c = st
        return k + 1, jax.lax.fori_loop(0, npairs, step, c)

    return jax.lax.while_loop(lambda st: (st[0] < sweeps) & ~converged(st[1]), one, (0, carry))[1]


def eigh(A, sweeps=JACOBI_SWEEPS):
    """``(λ, W)``, ``A = W diag(λ) Wᵀ`` for a real symmetric ``A`` (cyclic Jacobi, one
    rotation ``A <- Gᵀ A G`` per loop step, until the off-diagonal part is below
    ``ε ||A||_F`` or after ``sweeps`` sweeps; λ in no particular order)."""
    n = A.shape[0]
    A = 0.5 * (A + A.T)
    if n == 1:
        return A[:, 0], jnp.ones_like(A)
    P, Q = _pairs(n)

    def step(k, carry):
        A, W = carry
        p, q = P[k], Q[k]
        c, s = _rotation(A[p, p], A[q, q], A[p, q])
        G = _givens(n, p, q, c, s)
        A = G.T @ A @ G
        return 0.5 * (A + A.T), W @ G

    def converged(carry):
        A = carry[0]
        off = jnp.where(jnp.eye(n, dtype=bool), 0.0, A)
        return jnp.sum(off * off) <= (2.2e-16 * 2.2e-16) * jnp.sum(A * A)

    A, W = _sweeps(step, (A, jnp.eye(n, dtype=A.dtype)), len(P), sweeps, converged)
    return jnp.diagonal(A), W


def householder_q(A):
    """The complete ``Q`` (m × m, orthogonal) of ``A = Q [R; 0]`` by Householder
    reflections ``P_k = I - 2 v vᵀ``, ``Q = P_1 ⋯ P_n``. A zero column gets no
    reflection (``Q`` stays orthogonal; its leading columns then do not span ``range A``)."""
    m, n = A.shape
    a = _entries(A)
    vs = []
    for k in range(n):
        x = [a[i][k] for i in range(k, m)]
        norm = jnp.sqrt(sum(xi * xi for xi in x))
        alpha = jnp.where(x[0] >= 0, -norm, norm)  # v = x - alpha e1 without cancellation
        v = [x[0] - alpha] + x[1:]
        vn = jnp.sqrt(sum(vi * vi for vi in v))
        ok = vn > 0
        inv = jnp.where(ok, 1.0 / jnp.where(ok, vn, 1.0), 0.0)
        v = [vi * inv for vi in v]
        vs.append(v)
        for j in range(k, n):  # A <- P_k A
            dot = sum(v[i - k] * a[i][j] for i in range(k, m))
            for i in range(k, m):
                a[i][j] = a[i][j] - 2.0 * v[i - k] * dot
    one, zero = jnp.ones_like(a[0][0]), jnp.zeros_like(a[0][0])
    q = [[one if i == j else zero for j in range(m)] for i in range(m)]
    for k in reversed(range(n)):  # Q <- P_k Q, from the last reflection to the first
        v = vs[k]
        for j in range(m):
            dot = sum(v[i - k] * q[i][j] for i in range(k, m))
            for i in range(k, m):
                q[i][j] = q[i][j] - 2.0 * v[i - k] * dot
    return _array(q)


def svdvals(A, sweeps=JACOBI_SWEEPS):
    """Singular values of ``A`` (m × n, n <= m), unsorted: one-sided Jacobi rotations
    ``A <- A G`` of column pairs until every pair is orthogonal to ``ε`` (relative) or
    after ``sweeps`` sweeps; ``σ_k = ||a_k||``."""
    m, n = A.shape
    if n > 1:
        P, Q = _pairs(n)

        def step(k, carry):
            A, worst = carry
            p, q = P[k], Q[k]
            ap, aq = A[:, p], A[:, q]
            alpha, beta, gamma = ap @ ap, aq @ aq, ap @ aq
            c, s = _rotation(alpha, beta, gamma)
            worst = jnp.maximum(worst, jnp.abs(gamma) / jnp.maximum(jnp.sqrt(alpha) * jnp.sqrt(beta), 1e-300))
            return A @ _givens(n, p, q, c, s), worst

        def sweep_from_zero(k, carry):  # the worst pair of this sweep only
            return step(k, (carry[0], jnp.where(k == 0, 0.0, carry[1])))

        A, _ = _sweeps(sweep_from_zero, (A, jnp.asarray(1.0, A.dtype)), len(P), sweeps,
                       lambda carry: carry[1] <= 2.2e-16)
    return jnp.sqrt(jnp.sum(A * A, axis=0))


def positive_definite(H, shift=0.0):
    """True where the Hermitian ``H + shift I`` is positive definite: every pivot of its
    ``LDLᴴ`` factorisation (unrolled, no pivoting) is > 0 (Sylvester's law of inertia).
    Only a sign is needed, so no eigenvalues are computed. ``H``: (..., k, k); ``shift``
    broadcasts against the leading axes."""
    k = H.shape[-1]
    a = [[H[..., i, j] for j in range(k)] for i in range(k)]
    d, L, ok = [], {}, True
    for j in range(k):
        dj = jnp.real(a[j][j]) + shift - sum(jnp.real(L[j, m] * jnp.conj(L[j, m])) * d[m] for m in range(j))
        d.append(dj)
        ok = ok & (dj > 0)
        for i in range(j + 1, k):
            L[i, j] = (a[i][j] - sum(L[i, m] * jnp.conj(L[j, m]) * d[m] for m in range(j))) / dj
    return ok

"""Oracle tests for kdm_sweep/smallmat.py (unrolled small-matrix linear algebra).

Oracles: NumPy/LAPACK per matrix (``cholesky``, ``inv``, ``eigvalsh``, ``svd``,
``qr``) and the backward-error identities of each factorisation. Every routine is
run as the sweep runs it, ``jax.jit(jax.vmap(f))`` over a batch, in float64.

Tolerances are ``C · ε`` relative to ``||A||``, ``C = 64 n`` (the worst case seen
here reaches 9 n ε, the eigh reconstruction; a wrong rotation, a missed sweep or a
sign error gives O(1) errors). Forward errors against NumPy are scaled by the
condition number where that is what the perturbation theory allows.

Every batch of one routine is compiled in one ``jax.jit`` (class ``Batched``): XLA
compilation, not the arithmetic, is what these tests spend their time on.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kdm_sweep.numerics import smallmat as sm
SEED = 20240
EPS = np.finfo(np.float64).eps
SIZES = range(1, 7)
TALL = [(6, 1), (6, 2), (6, 3), (6, 5)]


def c_eps(n):
    return 64 * max(n, 1) * EPS


def norm2(A):
    return np.linalg.norm(A, 2, axis=(-2, -1))


def orthogonal(rng, n):
    Q, R = np.linalg.qr(rng.standard_normal((n, n)))
    return Q * np.sign(np.diag(R))


def unitary(rng, n):
    Q, R = np.linalg.qr(rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n)))
    return Q * (np.diag(R) / np.abs(np.diag(R)))


def with_spectrum(rng, lam):
    Q = orthogonal(rng, len(lam))
    A = Q @ np.diag(lam) @ Q.T
    return 0.5 * (A + A.T)


# ------------------------------------------------------------------ case families
def symmetric_cases(n, rng):
    """(name, A): symmetric n × n matrices, well and ill conditioned, structured."""
    X = rng.standard_normal((n, n))
    cases = [
        ("random", X + X.T),
        ("spd", with_spectrum(rng, np.logspace(0, 1, n))),
        ("cond1e8", with_spectrum(rng, np.logspace(0, -8, n))),
        ("cond1e12 indefinite", with_spectrum(rng, np.logspace(0, -12, n) * (-1.0) ** np.arange(n))),
        ("diagonal", np.diag(rng.standard_normal(n))),
        ("scaled 1e100", 1e100 * (X + X.T)),
        ("scaled 1e-100", 1e-100 * (X + X.T)),
        ("dynamic range 1e+-100", with_spectrum(rng, np.logspace(100, -100, n))),
        ("tiny off-diagonal", np.diag(np.arange(1.0, n + 1)) + 1e-170 * (X + X.T)),
        ("multiple of I", with_spectrum(rng, np.full(n, 2.5))),
        ("zero", np.zeros((n, n))),
    ]
    if n >= 2:
        cases.append(("double eigenvalue", with_spectrum(rng, np.r_[2.0, 2.0, np.linspace(-1, 1, n - 2)])))
        T = np.diag(rng.standard_normal(n)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
        cases.append(("tridiagonal (zero off-diagonals)", T))
    if n >= 3:
        cases.append(("triple eigenvalue", with_spectrum(rng, np.r_[-1.0, -1.0, -1.0, np.linspace(3, 4, n - 3)])))
        Bd = np.zeros((n, n))
        Bd[:2, :2] = [[2.0, 1.0], [1.0, 3.0]]
        Bd[2:, 2:] = X[2:, 2:] + X[2:, 2:].T  # block diagonal: exact zeros between the blocks
        cases.append(("block diagonal", Bd))
    return cases


def spd_cases(n, rng):
    """(name, A, κ(A)): symmetric positive definite n × n matrices."""
    X = rng.standard_normal((n, n))
    spectra = [
        ("spd", np.logspace(0, 1, n)),
        ("cond1e8", np.logspace(0, -8, n)),
        ("cond1e12", np.logspace(0, -12, n)),
        ("scaled 1e100", 1e100 * np.logspace(0, 1, n)),
        ("scaled 1e-100", 1e-100 * np.logspace(0, 1, n)),
    ]
    cases = [(name, with_spectrum(rng, lam)) for name, lam in spectra]
    cases.append(("gram", X @ X.T + 0.1 * np.eye(n)))
    cases.append(("diagonal", np.diag(rng.uniform(0.5, 3.0, n))))
    if n >= 2:
        cases.append(("double eigenvalue", with_spectrum(rng, np.r_[2.0, 2.0, np.linspace(0.5, 1, n - 2)])))
    if n >= 3:
        Bd = np.eye(n)
        Bd[:2, :2] = [[2.0, 1.0], [1.0, 3.0]]
        cases.append(("block diagonal", Bd))
    return [(name, A, np.linalg.cond(A)) for name, A in cases]


def rect_cases(m, n, rng):
    """(name, A, full_column_rank): m × n matrices (n <= m)."""
    X = rng.standard_normal((m, n))
    U = orthogonal(rng, m)[:, :n]
    V = orthogonal(rng, n)
    cases = [
        ("random", X, True),
        ("cond1e8", U @ np.diag(np.logspace(0, -8, n)) @ V.T, True),
        ("cond1e12", U @ np.diag(np.logspace(0, -12, n)) @ V.T, True),
        ("scaled 1e100", 1e100 * X, True),
        ("scaled 1e-100", 1e-100 * X, True),
        ("orthonormal columns", U, True),
        ("graded columns", X * np.logspace(0, -6, n), True),
        ("upper triangular", np.triu(X), True),
        ("identity columns", np.eye(m)[:, :n], True),
        ("negated identity columns", -np.eye(m)[:, :n], True),
        ("zero", np.zeros((m, n)), False),
    ]
    if n >= 2:
        Z = X.copy()
        Z[:, n // 2] = 0.0
        cases.append(("zero column", Z, False))
        D = X.copy()
        D[:, -1] = D[:, 0]
        cases.append(("duplicated column", D, False))
        E = X.copy()
        E[:, 1] = 1e-3 * X[:, 0]
        cases.append(("parallel columns, different scale", E, False))
    return cases


def batch(cases, k=1):
    return np.stack([c[k] for c in cases])


class Batched:
    """One routine's test inputs through ``jax.vmap(f)`` inside a single ``jax.jit`` call:
    the inputs of one shape are concatenated into one batch, so there is one XLA
    compilation per routine and one vmapped copy of it per shape."""

    def __init__(self, f):
        self.f, self.groups, self._out = f, {}, None

    def add(self, shape_key, name, *arrays):
        self.groups.setdefault(shape_key, {})[name] = [np.asarray(a) for a in arrays]

    def __call__(self, shape_key, name):
        if self._out is None:
            keys = list(self.groups)
            ins = [[jnp.asarray(np.concatenate(parts)) for parts in zip(*self.groups[k].values())] for k in keys]
            outs = jax.tree.map(np.asarray, jax.jit(lambda bs: [jax.vmap(self.f)(*b) for b in bs])(ins))
            self._out = {}
            for k, out in zip(keys, outs):
                start = 0
                for nm, arrays in self.groups[k].items():
                    stop = start + len(arrays[0])
                    self._out[k, nm] = jax.tree.map(lambda x: x[start:stop], out)
                    start = stop
        return self._out[shape_key, name]


def rng_for(*key):
    return np.random.default_rng([SEED, *key])


# ------------------------------------------------------------------ eigh
EIGH = Batched(sm.eigh)
SYM_CASES = {n: symmetric_cases(n, rng_for(1, n)) for n in SIZES}
for _n, _cases in SYM_CASES.items():
    EIGH.add(_n, "cases", batch(_cases))
DIAG = rng_for(2).standard_normal((8, 5))
EIGH.add(5, "diagonal", np.einsum("bi,ij->bij", DIAG, np.eye(5)))
NONSYM = rng_for(3).standard_normal((6, 4, 4))
EIGH.add(4, "nonsymmetric", NONSYM)


@pytest.mark.parametrize("n", SIZES)
def test_eigh_against_numpy(n):
    cases = SYM_CASES[n]
    A = batch(cases)
    lam, W = EIGH(n, "cases")
    assert lam.shape == (len(cases), n) and W.shape == (len(cases), n, n)
    assert lam.dtype == W.dtype == np.float64  # x64 (kdm_sweep.configure in tests/conftest.py)
    scale = norm2(A)
    tol = c_eps(n)
    rec = norm2(A - np.einsum("bij,bj,bkj->bik", W, lam, W))
    orth = norm2(np.einsum("bji,bjk->bik", W, W) - np.eye(n))
    err = np.max(np.abs(np.sort(lam, -1) - np.linalg.eigvalsh(A)), -1)
    for (name, _), r, o, e, s in zip(cases, rec, orth, err, scale):
        assert r <= tol * s, (name, r / (EPS * s))
        assert o <= tol, (name, o / EPS)
        assert e <= tol * s, (name, e / (EPS * s))


def test_eigh_of_a_diagonal_matrix_is_its_diagonal():
    """No rotation is needed: λ is the diagonal as is and W the identity."""
    lam, W = EIGH(5, "diagonal")
    np.testing.assert_array_equal(lam, DIAG)
    np.testing.assert_array_equal(W, np.broadcast_to(np.eye(5), W.shape))


def test_eigh_uses_the_symmetric_part():
    """eigh symmetrises its input: A and (A + Aᵀ)/2 give the same decomposition."""
    lam, W = EIGH(4, "nonsymmetric")
    S = 0.5 * (NONSYM + np.swapaxes(NONSYM, 1, 2))
    np.testing.assert_allclose(np.sort(lam, -1), np.linalg.eigvalsh(S), rtol=0, atol=c_eps(4) * norm2(S).max())
    rec = norm2(S - np.einsum("bij,bj,bkj->bik", W, lam, W))
    assert np.all(rec <= c_eps(4) * norm2(S))


# ------------------------------------------------------------------ svdvals
# the conditions' shapes (6 × n) and two square ones by default; the other square ones
# (one more compilation) are marked slow
SVD_FAST = TALL + [(3, 3), (6, 6)]
SVD_SLOW = [(n, n) for n in (1, 2, 4, 5)]
SVDVALS, SVDVALS_SLOW = Batched(sm.svdvals), Batched(sm.svdvals)
RECT_CASES = {(m, n): rect_cases(m, n, rng_for(4, m, n)) for m, n in SVD_FAST + SVD_SLOW}
for _k, _cases in RECT_CASES.items():
    (SVDVALS if _k in SVD_FAST else SVDVALS_SLOW).add(_k, "cases", batch(_cases))
SYM_SPECTRUM = np.array([3.0, -2.0, 1e-3, -7.0, 0.5, -0.5])  # |λ| = 0.5 twice
SVD_SYM = np.stack([with_spectrum(rng_for(5, k), SYM_SPECTRUM) for k in range(5)])
SVDVALS.add((6, 6), "symmetric", SVD_SYM)


@pytest.mark.parametrize("m,n", SVD_FAST + [pytest.param(*k, marks=pytest.mark.slow) for k in SVD_SLOW])
def test_svdvals_against_numpy(m, n):
    cases = RECT_CASES[m, n]
    A = batch(cases)
    s = (SVDVALS if (m, n) in SVD_FAST else SVDVALS_SLOW)((m, n), "cases")
    assert s.shape == (len(cases), n) and s.dtype == np.float64
    assert np.all(s >= 0)
    ref = np.linalg.svd(A, compute_uv=False)  # descending
    err = np.max(np.abs(np.sort(s, -1)[:, ::-1] - ref), -1)
    for (name, _, _), e, smax in zip(cases, err, ref[:, 0]):
        assert e <= c_eps(m) * smax, (name, e / (EPS * smax) if smax else e)
    # rank-deficient cases: the smallest value is at rounding level, relative to σ_max
    for (name, _, full), sv, smax in zip(cases, s, ref[:, 0]):
        if not full:
            assert sv.min() <= c_eps(m) * smax, name


def test_svdvals_of_a_symmetric_matrix_are_its_absolute_eigenvalues():
    s = np.sort(SVDVALS((6, 6), "symmetric"), -1)
    expected = np.broadcast_to(np.sort(np.abs(SYM_SPECTRUM)), s.shape)
    np.testing.assert_allclose(s, expected, rtol=0, atol=c_eps(6) * 7.0)


# ------------------------------------------------------------------ householder_q
# the unrolled reflections take 1-4 s to compile per shape: 6 × 3 (J of the paper sweep)
# and 6 × 1 run by default, the others are marked slow
QR_SHAPES = [(6, 1), (6, 3)] + [pytest.param(m, n, marks=pytest.mark.slow)
                                for m, n in [(6, 2), (6, 4), (6, 5)] + [(n, n) for n in SIZES]]


@pytest.mark.parametrize("m,n", QR_SHAPES)
def test_householder_q_against_numpy(m, n):
    cases = rect_cases(m, n, rng_for(6, m, n))
    A = batch(cases)
    Q = np.asarray(jax.jit(jax.vmap(sm.householder_q))(jnp.asarray(A)))
    assert Q.shape == (len(cases), m, m)
    tol = c_eps(m)
    scale = norm2(A)
    orth = norm2(np.einsum("bji,bjk->bik", Q, Q) - np.eye(m))
    R = np.einsum("bji,bjk->bik", Q, A)  # Qᵀ A
    below = np.max(np.abs(np.tril(R, -1)), axis=(-2, -1))  # upper trapezoidal: zero below the diagonal
    Q1 = Q[:, :, :n]
    proj = norm2(A - np.einsum("bij,bkj,bkl->bil", Q1, Q1, A))  # range A ⊆ span Q[:, :n]
    for (name, a, full), o, b, p, s, q1, r in zip(cases, orth, below, proj, scale, Q1, R):
        assert o <= tol, (name, o / EPS)
        assert b <= tol * s, (name, b / (EPS * s) if s else b)
        assert p <= tol * s, (name, p / (EPS * s) if s else p)
        if full:  # span Q[:, :n] = range A: the same orthogonal projector as LAPACK's QR
            Qn, Rn = np.linalg.qr(a)
            kappa = np.linalg.cond(a)
            dP = norm2(q1 @ q1.T - Qn @ Qn.T)
            assert dP <= tol * kappa, (name, dP / (EPS * kappa))
            # R is unique up to the signs of its rows
            np.testing.assert_allclose(np.abs(r[:n]), np.abs(Rn), rtol=0, atol=tol * kappa * s, err_msg=name)


# ------------------------------------------------------------------ cholesky, lower_inverse
CHOLESKY = Batched(sm.cholesky)
SPD_CASES = {n: spd_cases(n, rng_for(7, n)) for n in SIZES}


def not_spd(n, rng):
    lam = np.linspace(1.0, 2.0, n)
    bad = []
    for k in range(n):  # one eigenvalue negative, in every position of the spectrum
        mu = lam.copy()
        mu[k] = -0.5 if k % 2 == 0 else -1e-3
        bad.append(with_spectrum(rng, mu))
    return np.stack(bad + [-np.eye(n), np.zeros((n, n))])


for _n in SIZES:
    CHOLESKY.add(_n, "spd", batch(SPD_CASES[_n]))
    CHOLESKY.add(_n, "not spd", not_spd(_n, rng_for(8, _n)))


@pytest.mark.parametrize("n", SIZES)
def test_cholesky_against_numpy(n):
    cases = SPD_CASES[n]
    A = batch(cases)
    L = CHOLESKY(n, "spd")
    Lnp = np.linalg.cholesky(A)
    tol = c_eps(n)
    for (name, a, kappa), l, lnp in zip(cases, L, Lnp):
        assert np.all(np.triu(l, 1) == 0), name
        assert np.all(np.diag(l) > 0), name
        s = norm2(a)
        assert norm2(a - l @ l.T) <= tol * s, (name, norm2(a - l @ l.T) / (EPS * s))
        assert norm2(l - lnp) <= tol * kappa * norm2(lnp), name


@pytest.mark.parametrize("n", SIZES)
def test_cholesky_is_nan_where_not_positive_definite(n):
    L = CHOLESKY(n, "not spd")
    assert np.all(np.isnan(L).any(axis=(-2, -1)))


def lower_cases(n, rng):
    """(name, L): lower-triangular matrices, from Cholesky factors and random."""
    out = [(f"chol {name}", np.linalg.cholesky(A)) for name, A, _ in spd_cases(n, rng)]
    X = np.tril(rng.standard_normal((n, n)), -1)
    out.append(("unit lower", X + np.eye(n)))
    out.append(("random diagonal", X + np.diag(rng.uniform(0.5, 2.0, n) * rng.choice([-1.0, 1.0], n))))
    out.append(("small diagonal", X + np.diag(np.logspace(0, -4, n))))
    out.append(("diagonal", np.diag(rng.uniform(0.5, 2.0, n))))
    out.append(("scaled 1e100", 1e100 * (X + np.eye(n))))
    out.append(("scaled 1e-100", 1e-100 * (X + np.eye(n))))
    return out


LOWER_INVERSE = Batched(sm.lower_inverse)
LOWER_CASES = {n: lower_cases(n, rng_for(9, n)) for n in SIZES}
for _n in SIZES:
    LOWER_INVERSE.add(_n, "cases", batch(LOWER_CASES[_n]))
B_SPD = np.stack([with_spectrum(rng_for(10, k), rng_for(11, k).uniform(0.5, 5.0, 4)) for k in range(16)])
LOWER_INVERSE.add(4, "B", np.linalg.cholesky(B_SPD))


@pytest.mark.parametrize("n", SIZES)
def test_lower_inverse_against_numpy(n):
    cases = LOWER_CASES[n]
    X = LOWER_INVERSE(n, "cases")
    tol = c_eps(n)
    for (name, l), x in zip(cases, X):
        assert np.all(np.triu(x, 1) == 0), name
        ref = np.linalg.inv(l)
        kappa = np.linalg.cond(l)
        res = norm2(l @ x - np.eye(n))
        assert res <= tol * norm2(l) * norm2(x), (name, res)
        assert norm2(x - ref) <= tol * kappa * norm2(ref), name


def test_cholesky_then_lower_inverse_gives_the_inverse():
    """The composition force_modal_factors uses: B⁻¹ = L⁻ᵀ L⁻¹ (L from smallmat.cholesky)."""
    f = jax.jit(jax.vmap(lambda b: sm.lower_inverse(sm.cholesky(b))))
    Li = np.asarray(f(jnp.asarray(B_SPD)))
    Binv = np.linalg.inv(B_SPD)
    np.testing.assert_allclose(np.einsum("bji,bjk->bik", Li, Li), Binv, rtol=0,
                               atol=c_eps(4) * 10 * norm2(Binv).max())
    np.testing.assert_allclose(Li, LOWER_INVERSE(4, "B"), rtol=0, atol=c_eps(4) * 10 * norm2(Li).max())


# ------------------------------------------------------------------ positive_definite
def hermitian_cases(n, rng, complex_=True):
    """(name, H): Hermitian (complex) or symmetric (real) n × n matrices."""
    make = unitary if complex_ else orthogonal
    dtype = complex if complex_ else float

    def spec(lam):
        U = make(rng, n)
        H = U @ np.diag(lam) @ U.conj().T
        return 0.5 * (H + H.conj().T)

    cases = [
        ("indefinite", spec(np.linspace(-2.0, 3.0, n))),
        ("positive definite", spec(np.logspace(0, 1, n))),
        ("cond1e8", spec(np.logspace(0, -8, n))),
        ("cond1e12", spec(np.logspace(0, -12, n))),
        ("negative definite", spec(-np.logspace(0, 1, n))),
        ("scaled 1e100", 1e100 * spec(np.linspace(-2.0, 3.0, n))),
        ("scaled 1e-100", 1e-100 * spec(np.linspace(-2.0, 3.0, n))),
        ("diagonal", np.diag(rng.standard_normal(n)).astype(dtype)),
    ]
    if n >= 2:
        cases.append(("double lowest eigenvalue", spec(np.r_[-1.0, -1.0, np.linspace(0.5, 2.0, n - 2)])))
        T = np.diag(rng.standard_normal(n)).astype(dtype)
        T += np.diag(np.full(n - 1, 0.7 + (0.4j if complex_ else 0.0)), 1)
        cases.append(("tridiagonal (zero off-diagonals)", T + np.triu(T, 1).conj().T))
    if n >= 3:
        cases.append(("triple lowest eigenvalue", spec(np.r_[0.3, 0.3, 0.3, np.linspace(1.0, 2.0, n - 3)])))
    return cases


POSITIVE_DEFINITE = Batched(sm.positive_definite)
REAL_SIZES = (3, 6)  # the real dtype path (conditions.py, hermitian_psd); complex for every n
HERM_KEYS = [(n, 1) for n in SIZES] + [(n, 0) for n in REAL_SIZES]
HERM_CASES = {(n, c): hermitian_cases(n, rng_for(12, n, c), bool(c)) for n, c in HERM_KEYS}
for _k, _cases in HERM_CASES.items():
    _H = batch(_cases)
    _lam_min = np.linalg.eigvalsh(_H)[:, 0]
    _delta = 1e-6 * norm2(_H)
    # shift = -λ_min - δ, -λ_min + δ, 0
    POSITIVE_DEFINITE.add(_k, "cases", np.concatenate([_H] * 3),
                          np.concatenate([-_lam_min - _delta, -_lam_min + _delta, np.zeros(len(_H))]))
_G = rng_for(13).standard_normal((400, 5, 5)) + 1j * rng_for(14).standard_normal((400, 5, 5))
H_RANDOM = _G + np.conj(np.swapaxes(_G, 1, 2))
SHIFT_RANDOM = rng_for(15).uniform(-8.0, 8.0, 400)
POSITIVE_DEFINITE.add((5, 1), "random", H_RANDOM, SHIFT_RANDOM)


@pytest.mark.parametrize("n,complex_", HERM_KEYS, ids=[f"{n}-{'complex' if c else 'real'}" for n, c in HERM_KEYS])
def test_positive_definite_threshold_from_both_sides(n, complex_):
    """shift = -λ_min ∓ δ, δ = 1e-6 ||H||: H + shift I is indefinite / positive definite."""
    cases = HERM_CASES[n, complex_]
    H = batch(cases)
    assert np.iscomplexobj(H) == bool(complex_)
    below, above, plain = np.split(POSITIVE_DEFINITE((n, complex_), "cases"), 3)
    for (name, _), b, a in zip(cases, below, above):
        assert not b, name
        assert a, name
    # no shift: the sign of λ_min
    np.testing.assert_array_equal(plain, np.linalg.eigvalsh(H)[:, 0] > 0)
    assert plain.any() and not plain.all()


def test_positive_definite_against_eigvalsh_on_random_shifts():
    margin = np.linalg.eigvalsh(H_RANDOM)[:, 0] + SHIFT_RANDOM
    keep = np.abs(margin) > 1e-6 * norm2(H_RANDOM)  # away from the threshold (nearly all of them)
    assert keep.sum() > 0.95 * len(keep)
    got = POSITIVE_DEFINITE((5, 1), "random")
    np.testing.assert_array_equal(got[keep], margin[keep] > 0)
    assert got[keep].any() and not got[keep].all()


def test_positive_definite_batched_shapes_and_broadcast_shift():
    """H: (2, 3, k, k); shift: scalar, (3,), (2, 1), (2, 3) (all in one jit)."""
    rng = rng_for(16)
    k = 3
    mu = np.array([[-2.0, 0.5, 1.75], [1.0, -0.25, 3.0]])  # λ_min of each H[i, j]
    H = np.empty((2, 3, k, k), complex)
    for i in range(2):
        for j in range(3):
            U = unitary(rng, k)
            Hij = U @ np.diag(mu[i, j] + np.r_[0.0, rng.uniform(0.5, 2.0, k - 1)]) @ U.conj().T
            H[i, j] = 0.5 * (Hij + Hij.conj().T)
    shifts = [0.0, 1.0, np.array([2.5, 0.0, -1.5]), np.array([[0.75], [-0.5]]),
              np.array([[1.5, -1.0, -2.0], [-1.5, 0.5, -2.5]])]
    results = jax.jit(lambda H: [sm.positive_definite(H, shift) for shift in shifts])(jnp.asarray(H))
    for shift, got in zip(shifts, results):
        expected = mu + shift > 0
        assert np.min(np.abs(mu + shift)) >= 0.25  # far from the threshold
        assert got.shape == (2, 3)
        np.testing.assert_array_equal(np.asarray(got), expected)
    # a leading axis of length 1 and an empty batch, outside jit
    one = np.asarray(sm.positive_definite(jnp.asarray(H[:1, :1]), 2.1))
    np.testing.assert_array_equal(one, [[True]])  # λ_min = -2 -> 0.1
    assert np.asarray(sm.positive_definite(jnp.zeros((0, k, k)), 1.0)).shape == (0,)


# ------------------------------------------------------------------ no LAPACK in the kernels
def _lowered(f, *args):
    return jax.jit(jax.vmap(f)).lower(*args).as_text().lower()


ROUTINES = [
    ("cholesky", sm.cholesky, (jnp.zeros((8, 4, 4)),)),
    ("lower_inverse", sm.lower_inverse, (jnp.zeros((8, 4, 4)),)),
    ("eigh", sm.eigh, (jnp.zeros((8, 4, 4)),)),
    ("eigh n=6", sm.eigh, (jnp.zeros((8, 6, 6)),)),
    ("householder_q", sm.householder_q, (jnp.zeros((8, 6, 4)),)),
    ("svdvals", sm.svdvals, (jnp.zeros((8, 6, 3)),)),
    ("positive_definite", sm.positive_definite, (jnp.zeros((8, 4, 4), complex), jnp.zeros(8))),
    ("positive_definite real", sm.positive_definite, (jnp.zeros((8, 6, 6)), jnp.zeros(8))),
]


@pytest.mark.parametrize("name,f,args", ROUTINES, ids=[r[0] for r in ROUTINES])
def test_no_lapack_custom_call(name, f, args):
    text = _lowered(f, *args)
    assert "lapack" not in text, name
    assert "custom_call" not in text, name


def test_lapack_grep_detects_lapack():
    """The check above is not vacuous: jnp.linalg's routines lower to LAPACK calls here."""
    x = jnp.zeros((8, 4, 4))
    assert "lapack" in _lowered(jnp.linalg.eigh, x)
    assert "lapack" in _lowered(jnp.linalg.cholesky, x)

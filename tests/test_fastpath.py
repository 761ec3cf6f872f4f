"""Batched Jacobi extremes (kdm_sweep.fastpath) against NumPy's eigvalsh (LAPACK).

Every family is checked with |Δν| <= 1e-12 and |Δλ| <= 1e-13 max|λ|; fixed seeds.
Batches share a few shapes so the ~3 s compilations are reused.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kdm_sweep import fastpath as fp
from kdm_sweep.passivity import normalized_min_eig

N = 4096  # one compiled batch shape for the k = 6 families
K = 6

_ext = jax.jit(fp.hermitian_extremes, static_argnames=("sweeps", "symmetrize", "layout"))
_sym = jax.jit(fp.symmetric_extremes, static_argnames=("sweeps", "symmetrize"))


def _herm(rng, n, k, real=False):
    A = rng.normal(size=(n, k, k))
    if not real:
        A = A + 1j * rng.normal(size=(n, k, k))
    return A + np.conj(np.swapaxes(A, -1, -2))


def _unitary(rng, n, k):
    Q, _ = np.linalg.qr(rng.normal(size=(n, k, k)) + 1j * rng.normal(size=(n, k, k)))
    return Q


def _with_spectrum(rng, lam):
    Q = _unitary(rng, lam.shape[0], lam.shape[1])
    H = (Q * lam[:, None, :]) @ np.conj(np.swapaxes(Q, -1, -2))
    return 0.5 * (H + np.conj(np.swapaxes(H, -1, -2)))


def _pad(H, n=N):
    """Pad a stack to ``n`` matrices with copies of its first one (one shape)."""
    reps = -(-n // H.shape[0])
    return np.concatenate([H] * reps)[:n]


def _ref(H):
    lam = np.linalg.eigvalsh(H)
    scale = np.abs(lam).max(-1)
    nu = np.where(scale > 0, lam[..., 0] / np.where(scale > 0, scale, 1.0), 0.0)
    return lam[..., 0], lam[..., -1], scale, nu


def _check(H, lo, hi, tol_lam=1e-13, tol_nu=1e-12):
    rlo, rhi, scale, rnu = _ref(H)
    lo, hi = np.asarray(lo), np.asarray(hi)
    s = np.where(scale > 0, scale, 1.0)
    assert np.max(np.abs(lo - rlo) / s) <= tol_lam
    assert np.max(np.abs(hi - rhi) / s) <= tol_lam
    nu = np.asarray(fp._nu(jnp.asarray(lo), jnp.asarray(hi)))
    assert np.max(np.abs(nu - rnu)) <= tol_nu
    return nu, rnu


def _families(seed=0):
    """Named (n, 6, 6) complex Hermitian families, each padded to N/8."""
    rng = np.random.default_rng(seed)
    n = N // 8
    fam = {}
    fam["gauss"] = _herm(rng, n, K)
    fam["scales"] = _herm(rng, n, K) * 10.0 ** rng.uniform(-8, 8, size=(n, 1, 1))
    J = rng.normal(size=(n, K, 3))
    X = rng.normal(size=(n, 3, K)) + 1j * rng.normal(size=(n, 3, K))
    JX = J @ X
    fam["JX+XJ"] = JX + np.conj(np.swapaxes(JX, -1, -2))
    # J A J^H with A = B B^H (PSD, 3x3): three exact zero eigenvalues, lam_min = 0
    Jc = rng.normal(size=(n, K, 3)) + 1j * rng.normal(size=(n, K, 3))
    B = rng.normal(size=(n, 3, 3)) + 1j * rng.normal(size=(n, 3, 3))
    JAJ = Jc @ (B @ np.conj(np.swapaxes(B, -1, -2))) @ np.conj(np.swapaxes(Jc, -1, -2))
    fam["JAJ_psd"] = 0.5 * (JAJ + np.conj(np.swapaxes(JAJ, -1, -2)))
    # clustered / repeated spectra
    fam["clusters"] = _with_spectrum(
        rng, np.round(rng.normal(size=(n, K))) + 10.0 ** rng.uniform(-12, -3, (n, 1))
        * rng.normal(size=(n, K)))
    lam = np.repeat(rng.normal(size=(n, 1)), K, axis=1)
    lam[:, 0] = rng.normal(size=n)
    fam["repeated"] = _with_spectrum(rng, lam)
    fam["int_spectrum"] = _with_spectrum(rng, rng.integers(-2, 3, size=(n, K)).astype(float))
    D = np.zeros((n, K, K), complex)
    idx = np.arange(K)
    D[:, idx, idx] = rng.normal(size=(n, K)) * 10.0 ** rng.uniform(-5, 5, size=(n, 1))
    D[: n // 8] = 0.0  # zero matrices
    fam["diagonal"] = D
    return fam


@pytest.fixture(scope="module")
def families():
    fam = _families()
    H = np.concatenate(list(fam.values()))
    assert H.shape == (N, K, K)
    lo, hi = _ext(jnp.asarray(H))
    return fam, H, np.asarray(lo), np.asarray(hi)


def _slices(fam):
    start = 0
    for name, H in fam.items():
        yield name, slice(start, start + H.shape[0])
        start += H.shape[0]


def test_all_families_match_eigvalsh(families):
    fam, H, lo, hi = families
    for name, sl in _slices(fam):
        try:
            _check(H[sl], lo[sl], hi[sl])
        except AssertionError as err:  # pragma: no cover (diagnostic)
            raise AssertionError(f"family {name}") from err


def test_rank_deficient_min_is_zero(families):
    fam, H, lo, hi = families
    sl = dict(_slices(fam))["JAJ_psd"]
    nu, rnu = _check(H[sl], lo[sl], hi[sl])
    assert np.max(np.abs(nu)) <= 1e-15  # true lam_min = 0 (three zero eigenvalues)
    assert np.max(np.abs(rnu)) <= 1e-15


def test_zero_offdiagonals_exact(families):
    fam, H, lo, hi = families
    sl = dict(_slices(fam))["diagonal"]
    d = np.real(np.diagonal(H[sl], axis1=-2, axis2=-1))
    np.testing.assert_array_equal(lo[sl], d.min(-1))
    np.testing.assert_array_equal(hi[sl], d.max(-1))
    zero = np.all(H[sl] == 0, axis=(-2, -1))
    assert zero.sum() > 0
    assert np.all(lo[sl][zero] == 0) and np.all(hi[sl][zero] == 0)
    nu = np.asarray(fp._nu(jnp.asarray(lo[sl]), jnp.asarray(hi[sl])))
    assert np.all(nu[zero] == 0.0)


def test_normalized_min_eig_fast_convention(families):
    """Same ν as passivity.normalized_min_eig (jnp eigvalsh), incl. H = 0 -> 0."""
    fam, H, lo, hi = families
    nu = fp.normalized_min_eig_fast_chunked(H, chunk=N)  # one chunk: jitted fast ν
    np.testing.assert_allclose(nu, np.asarray(fp._nu(jnp.asarray(lo), jnp.asarray(hi))),
                               rtol=0, atol=0)
    sub = H[:: N // 256]  # one small jnp/LAPACK reference batch
    ref = np.asarray(jax.jit(normalized_min_eig)(jnp.asarray(sub)))
    assert np.max(np.abs(nu[:: N // 256] - ref)) <= 1e-12
    zero = np.all(H == 0, axis=(-2, -1))
    assert np.all(nu[zero] == 0.0)


def test_chunked_matches_single_call(families):
    fam, H, lo, hi = families
    nu = fp.normalized_min_eig_fast_chunked(H, chunk=N)
    # chunk = N reuses the compiled shape; n not a multiple of the chunk -> padding
    out = fp.normalized_min_eig_fast_chunked(np.concatenate([H, H[:100]]), chunk=N)
    np.testing.assert_array_equal(out[:N], nu)
    np.testing.assert_array_equal(out[N:], nu[:100])
    assert fp.normalized_min_eig_fast_chunked(H[:0], chunk=N).shape == (0,)


def test_nonhermitian_input_is_symmetrized():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(N, K, K)) + 1j * rng.normal(size=(N, K, K))
    X[:, np.arange(K), np.arange(K)] += 1j * rng.normal(size=(N, K))  # imaginary diagonal
    lo, hi = _ext(jnp.asarray(X))
    _check(0.5 * (X + np.conj(np.swapaxes(X, -1, -2))), lo, hi)


def test_nan_propagates(families):
    fam, H, lo, hi = families
    Hn = H.copy()
    Hn[5, 1, 2] = np.nan
    Hn[7, 0, 0] = np.inf
    lo2, hi2 = (np.asarray(a) for a in _ext(jnp.asarray(Hn)))
    assert np.isnan(lo2[5]) and np.isnan(hi2[5]) and np.isnan(lo2[7])
    keep = np.ones(N, bool)
    keep[[5, 7]] = False
    np.testing.assert_array_equal(lo2[keep], lo[keep])
    nu = fp.normalized_min_eig_fast_chunked(Hn, chunk=N)
    assert np.isnan(nu[5]) and np.isnan(nu[7]) and not np.isnan(nu[keep]).any()


def test_real_symmetric_variant():
    rng = np.random.default_rng(4)
    n = N // 4
    S = np.concatenate([
        _herm(rng, n, K, real=True),
        _herm(rng, n, K, real=True) * 10.0 ** rng.uniform(-8, 8, size=(n, 1, 1)),
        (lambda J: J @ J.swapaxes(-1, -2))(rng.normal(size=(n, K, 3))),  # PSD rank 3
        np.zeros((n, K, K)),
    ])
    lo, hi = _sym(jnp.asarray(S))
    nu, _ = _check(S, lo, hi)
    assert np.max(np.abs(nu[2 * n: 3 * n])) <= 1e-15
    assert np.all(nu[3 * n:] == 0)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
def test_small_k(k):
    rng = np.random.default_rng(10 + k)
    n = 512
    H = np.concatenate([_herm(rng, n, k),
                        _herm(rng, n, k) * 10.0 ** rng.uniform(-8, 8, size=(n, 1, 1)),
                        _with_spectrum(rng, np.round(rng.normal(size=(n, k)))
                                       + 1e-9 * rng.normal(size=(n, k)))])
    lo, hi = _ext(jnp.asarray(H))
    _check(H, lo, hi)


def test_split_layout_matches():
    rng = np.random.default_rng(6)
    k = 3
    H = np.concatenate([_herm(rng, 512, k),
                        _with_spectrum(rng, np.repeat(rng.normal(size=(512, 1)), k, 1))])
    a = _ext(jnp.asarray(H), layout="split")
    b = _ext(jnp.asarray(H))
    _check(H, *a)
    np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), rtol=0, atol=1e-14)


def test_batch_shapes():
    rng = np.random.default_rng(7)
    H = _herm(rng, 6, 3).reshape(2, 3, 3, 3)
    lo, hi = _ext(jnp.asarray(H))
    assert lo.shape == hi.shape == (2, 3)
    rlo, rhi, _, _ = _ref(H)
    np.testing.assert_allclose(np.asarray(lo), rlo, atol=1e-13)
    lo1, hi1 = _ext(jnp.asarray(H[0, 0]))  # a single matrix
    assert lo1.shape == ()
    np.testing.assert_allclose(float(hi1), rhi[0, 0], atol=1e-13)
    with pytest.raises(ValueError):
        fp.hermitian_extremes(jnp.zeros((3, 2), complex))
    with pytest.raises(TypeError):
        fp.symmetric_extremes(jnp.zeros((3, 3), complex))


def test_elementwise_only_no_lapack_no_scatter():
    """The traced program has no eigh/LAPACK custom call, gather or scatter."""
    jaxpr = jax.make_jaxpr(fp.hermitian_extremes)(jnp.zeros((8, K, K), complex))
    seen = set()

    def walk(jx):
        for eqn in jx.eqns:
            seen.add(eqn.primitive.name)
            for p in eqn.params.values():
                for sub in (p if isinstance(p, (list, tuple)) else [p]):
                    if hasattr(sub, "jaxpr"):
                        walk(sub.jaxpr if hasattr(sub.jaxpr, "eqns") else sub.jaxpr.jaxpr)
                    elif hasattr(sub, "eqns"):
                        walk(sub)

    walk(jaxpr.jaxpr)
    # (custom_jvp_call here is jnp.frexp, elementwise)
    bad = {name for name in seen if "eig" in name or "scatter" in name or "gather" in name
           or name in ("custom_call", "pure_callback", "io_callback")}
    assert not bad, bad
    assert "cond" in seen and ("while" in seen or "scan" in seen)


def test_sweep_count_matters():
    """Too few sweeps is measurably inaccurate (the default is not trivially exact)."""
    rng = np.random.default_rng(8)
    H = _herm(rng, 256, 4)
    lo, _ = _ext(jnp.asarray(H), sweeps=1)
    rlo, _, scale, _ = _ref(H)
    assert np.max(np.abs(np.asarray(lo) - rlo) / scale) > 1e-6
    assert fp.default_sweeps(6) == fp.DEFAULT_SWEEPS == 7


def test_symmetrize_false_reads_upper_triangle():
    rng = np.random.default_rng(9)
    X = rng.normal(size=(512, 3, 3)) + 1j * rng.normal(size=(512, 3, 3))
    lo, hi = _ext(jnp.asarray(X), symmetrize=False)
    lam = np.linalg.eigvalsh(X, UPLO="U")  # upper triangle, real part of the diagonal
    np.testing.assert_allclose(np.asarray(lo), lam[:, 0], rtol=0, atol=1e-13 * np.abs(lam).max())
    np.testing.assert_allclose(np.asarray(hi), lam[:, -1], rtol=0, atol=1e-13 * np.abs(lam).max())

"""Oracle tests for kdm_sweep/hurwitz.py (eig-free α / class of the force loop).

Oracles: the straightforward path ``cl.spectral_abscissa(fc.force_state_matrix(...))``
+ ``cl.stability_class`` (batched LAPACK geev through JAX), and
``numpy.linalg.eigvals`` of the same state matrices, independently; ``np.poly(A)``
for the characteristic polynomial; closed-form roots for the constructed systems.

Asserted bounds (measured values in brackets, see kdm_sweep/hurwitz.py):
- characteristic polynomial, coefficients scaled by the root scale ρ = max|λ|:
  ``max_k |c_k - np.poly(A)_k| ρ^-k <= 1e-10``  [~1e-15];
- W2 (SPEC §10, reduced here, full size marked slow): classes identical to both
  oracles, ``|Δα| <= 1e-10`` absolute  [3.9e-12 at max|λ| ≈ 46..73],
  ``|Δ max|λ|| <= 1e-6`` relative  [1.5e-8];
- random systems (n = 1..4): classes identical, ``|Δα| <= 1e-10 · max(1, max|λ|)``
  [4e-12], ``|Δ max|λ|| <= 1e-4`` relative (the Graeffe bound when several roots
  share the largest modulus is 4.4e-5 for n = 3)  [4e-6];
- constructed systems with α placed at ±0.95 ε, ±1.05 ε, exactly 0, with and without
  structural zero roots: the class from the placement, and ``|Δα| <= 1e-12 ρ``;
- the fulcrum contact (multiple zero roots, Jordan blocks): marginal, like eig.

One jitted, fully batched function per n, always called on 512-point chunks, so each
n compiles once (~8 s for n = 3); n = 1 and 3 run by default, n = 2 and 4 (~15 s of
compilation) and the full W2 are marked slow.
"""

import numpy as np
import pytest

import jax
import jax.numpy as jnp

from kdm_sweep.apps import bench
from kdm_sweep.physics import environment as cl
from kdm_sweep.io.config import selection_matrix
from kdm_sweep.controllers import force as fc

CHUNK = 512
SEED = 2010

_fast = jax.jit(jax.vmap(fc.force_abscissa_class, in_axes=(0,) * 9 + (None,)))
_charpoly = jax.jit(jax.vmap(fc.force_charpoly))
_state = jax.jit(jax.vmap(fc.force_state_matrix))


@jax.jit
@jax.vmap
def _eig_path(A):
    alpha, lam = cl.spectral_abscissa(A)
    return alpha, lam, cl.stability_class(alpha, lam)


def _chunked(f, args, *extra):
    """``f`` on 512-point chunks (the last padded with its final point)."""
    K = len(args[0])
    outs = []
    for s in range(0, K, CHUNK):
        part = [a[s:s + CHUNK] for a in args]
        pad = CHUNK - len(part[0])
        if pad:
            part = [np.concatenate([a, np.repeat(a[-1:], pad, 0)]) for a in part]
        outs.append([np.asarray(o)[:CHUNK - pad] for o in f(*part, *extra)])
    return [np.concatenate(col) for col in zip(*outs)]


def fast(args, eps_rel=cl.EPS_REL):
    """``(α, max|λ|, class)`` by the eig-free path (one compilation per n)."""
    return _chunked(_fast, [np.asarray(a, np.float64) for a in args], jnp.float64(eps_rel))


def oracle(args):
    """``(α, max|λ|, class)`` by the JAX eig path, and the same by NumPy eigvals."""
    A = _chunked(lambda *a: (_state(*a),), [np.asarray(x, np.float64) for x in args])[0]
    a_j, l_j, c_j = _chunked(_eig_path, [A])
    lam = np.linalg.eigvals(A)
    a_n, l_n = lam.real.max(-1), np.abs(lam).max(-1)
    eps = cl.EPS_REL * np.maximum(1.0, l_n)
    c_n = np.where(a_n > eps, 2, np.where(a_n < -eps, 0, 1))
    return (a_j, l_j, c_j), (a_n, l_n, c_n), lam


def check_against_oracles(args, alpha_tol, lam_rtol, alpha_scaled=True):
    a, l, c = fast(args)
    (a_j, l_j, c_j), (a_n, l_n, c_n), lam = oracle(args)
    assert c.dtype == np.int8
    np.testing.assert_array_equal(c_j, c_n)  # the oracles agree with each other
    bad = np.nonzero(c != c_j)[0]
    assert bad.size == 0, f"{bad.size} class mismatches, e.g. ours {c[bad[:5]]} eig {c_j[bad[:5]]} " \
                          f"α {a[bad[:5]]} vs {a_j[bad[:5]]}"
    scale = np.maximum(1.0, l_n) if alpha_scaled else 1.0
    assert np.max(np.abs(a - a_n) / scale) <= alpha_tol
    assert np.max(np.abs(a - a_j) / scale) <= alpha_tol
    np.testing.assert_allclose(l, l_n, rtol=lam_rtol, atol=0)
    return c, lam


# --------------------------------------------------------------------------- random systems
def _spd(rng, K, n, lo, hi):
    X = rng.standard_normal((K, n, n))
    s = 10 ** rng.uniform(np.log10(lo), np.log10(hi), (K, 1, 1))
    return s * (X @ np.swapaxes(X, 1, 2) / n + 0.2 * np.eye(n))


def _env(t, r):
    E = np.zeros((len(t), 6, 6))
    E[:, [0, 1, 2], [0, 1, 2]] = t[:, None]
    E[:, [3, 4, 5], [3, 4, 5]] = r[:, None]
    return E


def random_cases(n, K, seed, damping):
    """SPD M, B, Kp, Ki; random J; 0/1 diagonal S (any, including empty); contact
    offsets r ~ 0.3 m; stiffness log-uniform in [1e2, 1e5], rotational stiffness 0 for
    half the cases (n <= 3: for n = 4 a point clamp leaves a free joint direction, a
    Jordan block at 0 that eig resolves only to ~sqrt(u)); damping uniform or 0."""
    rng = np.random.default_rng(seed)
    J = rng.standard_normal((K, 6, n)) * 10 ** rng.uniform(-1, 0, (K, 1, 1))
    M, B = _spd(rng, K, n, 0.3, 3), _spd(rng, K, n, 1, 100)
    Kp, Ki = _spd(rng, K, n, 0.1, 3), _spd(rng, K, n, 0.1, 10)
    S = np.zeros((K, 6, 6))
    S[:, range(6), range(6)] = rng.integers(0, 2, (K, 6))
    r = 0.3 * rng.standard_normal((K, 3))
    clamp = (rng.random(K) < 0.5) if n < 4 else np.zeros(K, bool)
    Ke = _env(10 ** rng.uniform(2, 5, K), np.where(clamp, 0.0, 10 ** rng.uniform(0, 3, K)))
    De = _env(rng.uniform(0, 20, K), rng.uniform(0, 2, K)) if damping else np.zeros((K, 6, 6))
    return J, M, B, Kp, Ki, S, r, Ke, De


def test_pencil_determinant_is_the_characteristic_polynomial():
    """det(λI - A) = det P(λ) / det M at random complex λ (the derivation), and the
    eigenvalues of A are roots of det P."""
    rng = np.random.default_rng(SEED)
    for n in (2, 3):
        args = [x[0] for x in random_cases(n, 1, SEED + n, damping=True)]
        A = np.asarray(fc.force_state_matrix(*args))
        C = [np.asarray(x) for x in fc.force_pencil(*args)]
        np.testing.assert_array_equal(C[3], args[1])
        lam = np.linalg.eigvals(A)
        for z in rng.standard_normal(3) + 1j * rng.standard_normal(3):
            P = sum(Ck * z**k for k, Ck in enumerate(C))
            lhs = np.linalg.det(z * np.eye(3 * n) - A)
            np.testing.assert_allclose(np.linalg.det(P) / np.linalg.det(args[1]), lhs, rtol=1e-9)
        for z in lam:
            P = sum(Ck * z**k for k, Ck in enumerate(C))
            size = sum(np.linalg.norm(Ck, 2) * abs(z) ** k for k, Ck in enumerate(C))
            assert np.linalg.svd(P, compute_uv=False)[-1] <= 1e-10 * size


@pytest.mark.parametrize("n", [1] + [pytest.param(n, marks=pytest.mark.slow) for n in (2, 3, 4)])
def test_charpoly_matches_np_poly(n):
    for damping in (False, True):
        args = random_cases(n, 64, SEED + 10 * n + damping, damping)
        c = np.asarray(_charpoly(*args))
        A = np.asarray(_state(*args))
        ref = np.stack([np.poly(a) for a in A])
        rho = np.abs(np.linalg.eigvals(A)).max(-1)
        scaled = np.abs(c - ref) * rho[:, None] ** -np.arange(3 * n + 1)
        assert c.shape == (64, 3 * n + 1)
        assert np.all(c[:, 0] == 1.0)
        assert scaled.max() <= 1e-10


@pytest.mark.parametrize("n", [1, pytest.param(2, marks=pytest.mark.slow), 3,
                               pytest.param(4, marks=pytest.mark.slow)])
@pytest.mark.parametrize("damping", [False, True])
def test_random_systems(n, damping):
    args = random_cases(n, 1024, SEED + 100 * n + damping, damping)
    c, _ = check_against_oracles(args, alpha_tol=1e-10, lam_rtol=1e-4)
    assert np.all(np.bincount(c, minlength=3) > 0)  # all three classes occur


# --------------------------------------------------------------------------- W2 (SPEC §10)
def _w2_args(w, J, r, grid):
    K = len(grid)
    rep = lambda x: np.broadcast_to(np.asarray(x, np.float64), (K,) + np.shape(x))  # noqa: E731
    k = w["K"][grid[:, 3]]
    Ke = np.zeros((K, 6, 6))
    Ke[:, [0, 1, 2], [0, 1, 2]] = k[:, None]
    return (J[grid[:, 0]], rep(w["M"]), rep(w["B"]), rep(w["Kp"]), rep(w["Ki"]), w["S"][grid[:, 1]],
            r[grid[:, 0], grid[:, 2]], Ke, np.zeros((K, 6, 6)))


@pytest.fixture(scope="module")
def w2_reduced():
    w = bench.workload(reduced=True)
    J, r = bench._kinematics(w, w["Q2"])
    return w, J, r


def _check_w2(w, J, r):
    """W2 as SPEC §10 / bench.kdm_w2 build it: every (configuration, selection, contact,
    stiffness); against the JAX eig path and NumPy eigvals (``oracle``)."""
    Nc, Ns, Nct, Nk = len(J), len(w["S"]), len(w["contacts"]), len(w["K"])
    grid = np.stack([g.ravel() for g in np.meshgrid(np.arange(Nc), np.arange(Ns), np.arange(Nct), np.arange(Nk),
                                                    indexing="ij")], -1)
    args = _w2_args(w, J, r, grid)
    a, lam, c = fast(args)
    (a_j, l_j, c_j), (a_n, l_n, c_n), _ = oracle(args)
    np.testing.assert_array_equal(c, c_j)
    np.testing.assert_array_equal(c, c_n)
    assert np.abs(a - a_j).max() <= 1e-10
    assert np.abs(a - a_n).max() <= 1e-10
    np.testing.assert_allclose(lam, l_n, rtol=1e-6)
    counts = np.bincount(c, minlength=3)
    assert np.all(counts > 0)
    return counts


def test_w2_reduced(w2_reduced):
    assert sum(_check_w2(*w2_reduced)) == 2688


@pytest.mark.slow
def test_w2_full():
    w = bench.workload()
    assert sum(_check_w2(w, *bench._kinematics(w, w["Q2"]))) == 172_032


# --------------------------------------------------------------------------- structural zeros
def test_fulcrum_contact_is_marginal(w2_reduced):
    """mc2e with the contact at the fulcrum (c = d4): a point clamp there leaves θ1, θ2
    free, so det P has a multiple root at 0, for most selections with Jordan blocks.
    The fulcrum offset is not exact in floating point: besides exact (deflated)
    zeros, both paths see the split blocks as roots of ~1e-10..1e-8 (±pairs, |α|/ε
    up to ~0.3), alike to within a few % of ε. Always marginal; with S = I the zeros
    are at ~1e-16."""
    w, J, r = w2_reduced
    # r(c) = -c u from the tip, and the fulcrum is at c = d4
    r_f = (w["Q2"][:, 2] / w["contacts"][1])[:, None] * r[:, 1]
    cases, labels = [], ("fx,fy,fz,mx,my,mz", "fx,fy,fz", "mx,my,mz", "fx,fy,mx", "fz")
    for i in range(len(J)):
        for label in labels:
            for k in (1e3, 1e4):
                cases.append((J[i], w["M"], w["B"], w["Kp"], w["Ki"], selection_matrix(label), r_f[i],
                              np.asarray(cl.environment_matrix(k, 0.0)), np.zeros((6, 6))))
    args = [np.stack(x) for x in zip(*cases)]
    a, lam, c = fast(args)
    (a_j, l_j, c_j), _, ev = oracle(args)
    identity = np.array([label == labels[0] for _ in range(len(J)) for label in labels for _ in range(2)])
    np.testing.assert_array_equal(c, np.ones_like(c))
    np.testing.assert_array_equal(c_j, c)
    assert np.all(np.sort(np.abs(ev), -1)[:, 1] < 1e-7)  # at least a double zero root
    eps = cl.EPS_REL * np.maximum(1.0, l_j)
    assert np.all(np.abs(a) < 0.5 * eps)
    assert np.all(np.abs(a - a_j) < 0.1 * eps)
    assert np.all(np.abs(a[identity]) < 1e-6 * eps[identity])
    assert np.all(np.abs(a_j[identity]) < 1e-6 * eps[identity])


def test_singular_gm_structural_zeros():
    """Selections of rank < n (and the empty one): G_m singular, roots at exactly 0;
    random J, gains, stiffness, with and without damping. Includes eig-robust
    marginal and unstable (the other roots) cases."""
    cases = []
    for n in (3,):
        for damping in (False, True):
            args = random_cases(n, 256, SEED + 7 * n + damping, damping)
            rng = np.random.default_rng(SEED + 7 * n + damping)
            S = np.zeros((256, 6, 6))
            for i in range(256):  # rank 0..n-1 selections
                picked = rng.choice(6, size=rng.integers(0, n), replace=False)
                S[i, picked, picked] = 1.0
            args = (*args[:5], S, *args[6:])
            a, lam, c = fast(args)
            (a_j, l_j, c_j), _, ev = oracle(args)
            np.testing.assert_array_equal(c, c_j)
            assert np.all(c != 0)  # a zero root: never stable
            cases.append(c)
    counts = np.bincount(np.concatenate(cases), minlength=3)
    assert counts[1] > 0 and counts[2] > 0


# --------------------------------------------------------------------------- α placed at ±ε
def _rot(rng, n):
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return Q


def placed_system(channels, k=1e3, seed=0, zero_channel=None):
    """n = len(channels) decoupled cubics ``λ³ + b λ² + k(1 + kp) λ + k ki`` with the
    given roots, then coupled by a random joint-space rotation Q (P -> Qᵀ P Q).
    ``channels``: per channel ``("pair", σ, ω, γ)`` (roots σ ± iω, -γ) or
    ``("real", σ, γ1, γ2)``. ``zero_channel``: that channel's force is not selected,
    so its cubic is ``λ(λ² + bλ + k)``: an exact structural zero root."""
    rng = np.random.default_rng(seed)
    n = len(channels)
    m, b, kp, ki = np.ones(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for i, ch in enumerate(channels):
        if ch[0] == "pair":
            _, s, om, g = ch
            e1, e2, e3 = g - 2 * s, s * s + om * om - 2 * s * g, g * (s * s + om * om)
        else:
            _, s, g1, g2 = ch
            roots = np.array([s, -g1, -g2])
            _, e1, e2, e3 = np.poly(roots)
        # λ³ + e1 λ² + e2 λ + e3 = λ³ + b λ² + k(1 + kp) λ + k ki
        b[i], kp[i], ki[i] = e1, e2 / k - 1.0, e3 / k
    S = np.diag([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    if zero_channel is not None:
        S[zero_channel, zero_channel] = 0.0
        kp[zero_channel], ki[zero_channel] = 0.0, 1.0
    Q = _rot(rng, n)
    J = np.zeros((6, n))
    J[:n, :n] = np.eye(n)
    J = J @ Q
    Mq, Bq, Kpq, Kiq = (Q.T @ np.diag(x) @ Q for x in (m, b, kp, ki))
    return (J, Mq, Bq, Kpq, Kiq, S, np.zeros(3), np.asarray(cl.environment_matrix(k, 0.0)), np.zeros((6, 6)))


def _rightmost_cases():
    """(system, expected class, exact α, exact max|λ|) around the ±ε thresholds."""
    out = []
    k = 1e3
    for j, f in enumerate((-1.05, -0.95, 0.95, 1.05, 0.0)):
        # the others: a pair -0.5 ± 8i and real roots -3, -40 (max|λ| = 40 + margin)
        lam_max = 60.0
        eps = cl.EPS_REL * lam_max
        s = f * eps
        cls = 0 if f < -1 else (2 if f > 1 else 1)
        pair = ("pair", s, 2.0, lam_max)           # rightmost is a complex pair
        real = ("real", s, 3.0, lam_max)           # rightmost is a real root
        for rightmost in (pair, real):
            chans = [rightmost, ("pair", -0.5, 8.0, 40.0), ("real", -1.0, 3.0, 20.0)]
            out.append((placed_system(chans, k, seed=j), cls, s, lam_max))
        # plus an exact structural zero root in another channel: never stable
        chans = [pair, ("pair", -0.5, 8.0, 40.0), ("real", -1.0, 3.0, 20.0)]
        out.append((placed_system(chans, k, seed=10 + j, zero_channel=2), max(cls, 1), max(s, 0.0), lam_max))
    return out


def test_alpha_placed_at_the_thresholds():
    cases = _rightmost_cases()
    args = [np.stack(x) for x in zip(*(c[0] for c in cases))]
    expected = np.array([c[1] for c in cases])
    alpha_exact = np.array([c[2] for c in cases])
    a, lam, c = fast(args)
    (a_j, l_j, c_j), (a_n, l_n, c_n), _ = oracle(args)
    np.testing.assert_array_equal(c_j, expected)  # the construction is right
    np.testing.assert_array_equal(c, expected)
    np.testing.assert_allclose(lam, l_n, rtol=1e-9)
    assert np.abs(a - alpha_exact).max() <= 1e-12 * 60.0


def test_eps_rel_argument():
    """A looser ε moves near-zero roots into the marginal class, as in cl.stability_class."""
    args = random_cases(3, 512, SEED + 5, damping=False)
    _, _, c_default = fast(args)
    (a_j, l_j, _), _, _ = oracle(args)
    _, _, c = fast(args, eps_rel=0.1)
    expected = np.asarray(cl.stability_class(jnp.asarray(a_j), jnp.asarray(l_j), 0.1))
    np.testing.assert_array_equal(c, expected)
    assert np.sum(c != c_default) > 0


def test_single_point_and_no_lapack():
    """Works on one point under plain jit, and the batched program calls no LAPACK."""
    args = [x[0] for x in random_cases(1, 1, SEED, damping=True)]
    a, lam, c = jax.jit(fc.force_abscissa_class)(*args)
    A = fc.force_state_matrix(*args)
    a_e, l_e = cl.spectral_abscissa(A)
    assert int(c) == int(cl.stability_class(a_e, l_e))
    assert abs(float(a) - float(a_e)) <= 1e-9 * max(1.0, float(l_e))
    batch = [np.repeat(np.asarray(x)[None], 4, 0) for x in args]
    hlo = _fast.lower(*batch, cl.EPS_REL).as_text().lower()
    assert "lapack" not in hlo and "custom_call" not in hlo


# --------------------------------------------------------------------------- the certificate
_certified = jax.jit(jax.vmap(lambda c, m: fc.hurwitz.poly_abscissa_class(list(c), list(m), certify=True)))


def _poly_cases(roots_list):
    """Ascending coefficients (exactly representable roots: the coefficients round only
    in ``np.poly``) and their term magnitudes (``np.poly`` of ``|roots|``) as the bound."""
    c = np.stack([np.poly(r)[::-1].real for r in roots_list])
    m = np.stack([np.poly(-np.abs(r))[::-1].real for r in roots_list])
    return c, m


def test_certificate_flags_clusters_and_passes_separated_roots():
    """A 5-fold cluster (the integral modes of a stiff, lightly damped loop) moves by
    ~u^(1/5) under coefficient rounding: not verified. Well separated roots, real or a
    pair, are verified and then within VERIFY_REL of the truth (both sides of the
    threshold: a cluster spread that the certificate accepts is accurate)."""
    base = [-3.0, -7.0 + 2.0j, -7.0 - 2.0j, -20.0]
    cluster = [np.r_[[-0.25 - 1e-9 * k for k in range(5)], base] for _ in range(1)]
    spread = [np.r_[[-0.25 - 0.02 * k for k in range(5)], base]]
    pair = [np.r_[[-0.3 + 4.0j, -0.3 - 4.0j, -5.0, -6.0, -8.0], base]]
    c, m = _poly_cases(cluster + spread + pair)
    a, lam, cls, ok = (np.asarray(x) for x in _certified(jnp.asarray(c), jnp.asarray(m)))
    truth = np.array([-0.25, -0.25, -0.3])
    assert not ok[0] and ok[1] and ok[2]
    assert np.all(cls == 0)
    scale = np.maximum(1.0, lam)
    assert np.all(np.abs(a - truth)[ok] <= fc.hurwitz.VERIFY_REL * scale[ok])
    assert np.abs(a[0] - truth[0]) > 1e-9 * scale[0]  # the reason for the flag: the cluster really moved


def test_certificate_near_the_class_threshold():
    """α within VERIFY_REL max(1, max|λ|) of ±ε is not verified (the class could be
    the other one); a little farther it is, with the class of the placement."""
    lam_max = 20.0
    eps = 1e-9 * lam_max
    tol = fc.hurwitz.VERIFY_REL * lam_max
    rest = [-3.0, -lam_max, -7.0 + 2.0j, -7.0 - 2.0j]
    cases = [np.r_[s, rest] for s in (-eps + 0.5 * tol, -eps - 3 * tol, eps + 3 * tol, eps - 0.5 * tol)]
    c, m = _poly_cases(cases)
    a, lam, cls, ok = (np.asarray(x) for x in _certified(jnp.asarray(c), jnp.asarray(m)))
    assert list(ok) == [False, True, True, False]
    assert list(cls[ok]) == [0, 2]


_fast_certified = jax.jit(jax.vmap(lambda *x: fc.force_abscissa_class(*x, certify=True)))


def test_closed_loop_certificate_on_random_systems():
    """Random systems (n = 3, with damping): the certificate accepts most of them and
    every accepted α is within VERIFY_REL max(1, max|λ|) of NumPy's eig, class equal."""
    args = random_cases(3, 1024, SEED + 11, damping=True)
    a, lam, cls, ok = _chunked(_fast_certified, [np.asarray(x, np.float64) for x in args])
    _, (a_n, l_n, c_n), _ = oracle(args)
    assert ok.mean() >= 0.9
    scale = np.maximum(1.0, l_n)
    assert np.all(np.abs(a - a_n)[ok] <= fc.hurwitz.VERIFY_REL * scale[ok])
    np.testing.assert_array_equal(cls[ok], c_n[ok])

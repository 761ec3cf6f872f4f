"""Oracle tests for kdm_sweep/conditions.py (SPEC §6).

Oracles: NumPy SVD ranks on constructed Jacobians (rank-deficient J, selections of
rows where J is zero, singular-value ratios either side of 1e-9), constructed
zero rows for C1 either side of the 1e-12 tolerance, an independent NumPy
implementation of Prop. 2's conditions (21 a-d) with (21c) read as its symmetric
part (57), on random SPD matrices with each condition broken one at a time, and
the closed form (24).
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kdm_sweep.physics import conditions as cond

from helpers import COMPONENTS, sel, spd

SEED = 1234

assumption1 = jax.jit(cond.assumption1)
c1_holds = jax.jit(cond.c1_holds)
prop2_conditions = jax.jit(cond.prop2_conditions)
prop2_analytic = jax.jit(cond.prop2_analytic)


def all_selections(n):
    return [sel(",".join(c)) for c in itertools.combinations(COMPONENTS, n)] + [np.eye(6)]


def np_full_rank(A, tol=1e-9):
    s = np.linalg.svd(A, compute_uv=False)
    return s[-1] > tol * s[0]


def with_singular_values(rng, svals, m=6):
    n = len(svals)
    U, _ = np.linalg.qr(rng.standard_normal((m, n)))
    V, _ = np.linalg.qr(rng.standard_normal((n, n)))
    return U @ np.diag(svals) @ V.T


# ------------------------------------------------------------------ assumption 1
def test_assumption1_full_rank_and_rank_deficient():
    rng = np.random.default_rng(SEED)
    for n in (2, 3, 4):
        J = rng.standard_normal((6, n))
        assert bool(assumption1(J, np.eye(6)))
        # a generic J: every selection keeps rank n
        for S in all_selections(n):
            expected = bool(np_full_rank(J) and np_full_rank(S @ J))
            assert expected
            assert bool(assumption1(J, S)) == expected
        # rank deficient: last column a combination of the others
        Jd = J.copy()
        Jd[:, -1] = Jd[:, :-1] @ rng.standard_normal(n - 1)
        assert not np_full_rank(Jd)
        for S in all_selections(n)[:5] + [np.eye(6)]:
            assert not bool(assumption1(Jd, S))


def test_assumption1_selection_of_zero_rows():
    """MC2E-like structure: rows vx, vy of J are zero (fulcrum, tool axes)."""
    rng = np.random.default_rng(SEED + 1)
    J = rng.standard_normal((6, 4))
    J[:2] = 0.0
    for S in all_selections(4)[:-1]:  # the C(6, 4) rank-4 selections
        expected = bool(np_full_rank(J) and np_full_rank(S @ J))
        assert bool(assumption1(J, S)) == expected
        picks_zero_row = S[0, 0] == 1 or S[1, 1] == 1
        assert expected == (not picks_zero_row)  # all 4 non-zero rows are needed
    assert bool(assumption1(J, np.eye(6)))
    # n = 3, J with only linear rows: any selection containing a moment is rank deficient
    J3 = np.vstack([rng.standard_normal((3, 3)), np.zeros((3, 3))])
    assert bool(assumption1(J3, sel("fx,fy,fz")))
    assert not bool(assumption1(J3, sel("mx,my,mz")))
    assert not bool(assumption1(J3, sel("fx,fy,mz")))


@pytest.mark.parametrize("ratio,expected", [(1e-8, True), (2e-9, True), (5e-10, False), (1e-11, False)])
def test_assumption1_both_sides_of_rank_tolerance(ratio, expected):
    rng = np.random.default_rng(SEED + 2)
    J = with_singular_values(rng, [2.0, 1.0, 2.0 * ratio])
    assert np_full_rank(J) == expected
    assert bool(assumption1(J, np.eye(6))) == expected


# ------------------------------------------------------------------ C1
@pytest.mark.parametrize("delta,expected", [(0.0, True), (1e-13, True), (9e-13, True), (1.1e-12, False), (1e-11, False), (1e-3, False)])
def test_c1_holds_both_sides_of_tolerance(delta, expected):
    rng = np.random.default_rng(SEED + 3)
    J = rng.standard_normal((6, 4))
    J[:2] = 0.0
    S = sel("fz,mx,my,mz")
    Jp = J.copy()
    Jp[1, 2] = delta * np.max(np.abs(J))  # a tiny entry in an unselected row
    scale = np.max(np.abs(Jp))
    residual = np.max(np.abs(S @ Jp - Jp)) / scale
    assert (residual <= 1e-12) == expected
    assert bool(c1_holds(Jp, S)) == expected
    np.testing.assert_allclose(float(cond.c1_residual(Jp, S)), residual, rtol=1e-12, atol=1e-300)


def test_c1_over_all_selections():
    rng = np.random.default_rng(SEED + 4)
    J = rng.standard_normal((6, 3))
    J[[1, 3, 5]] = 0.0  # nonzero rows: fx, fz, my
    for S in all_selections(3):
        expected = np.max(np.abs(S @ J - J)) <= 1e-12 * np.max(np.abs(J))
        assert bool(c1_holds(J, S)) == expected
        covers = all(S[i, i] == 1 for i in (0, 2, 4))
        assert expected == covers
    assert bool(c1_holds(rng.standard_normal((6, 3)), np.eye(6)))


# ------------------------------------------------------------------ Prop. 2 (21 a-d)
def np_prop2(M, B, Kp, Ki, tol=1e-9):
    """Independent (21 a-d): a) B^-1 Ki symmetric PSD; b) Kp M = M Kp;
    c) K'B + BK' - (Ki M + M Ki) PSD (symmetric part, (57)); d) B Ki = Ki B."""
    n = M.shape[0]
    X = np.linalg.inv(B) @ Ki
    sx = np.abs(X).max()
    a = np.abs(X - X.T).max() <= tol * sx and np.linalg.eigvalsh(0.5 * (X + X.T))[0] >= -tol * sx
    b = np.abs(Kp @ M - M @ Kp).max() <= tol * np.abs(M).max() * np.abs(Kp).max()
    Kq = np.eye(n) + Kp
    H = Kq @ B + B @ Kq - (Ki @ M + M @ Ki)
    c = np.linalg.eigvalsh(0.5 * (H + H.T))[0] >= -tol * (np.abs(Kq @ B).max() + np.abs(Ki @ M).max())
    d = np.abs(B @ Ki - Ki @ B).max() <= tol * np.abs(B).max() * np.abs(Ki).max()
    return bool(a), bool(b), bool(c), bool(d)


def orth(rng, n):
    return np.linalg.qr(rng.standard_normal((n, n)))[0]


def prop2_case(rng, n, broken):
    """Random SPD M and gains satisfying (21 a-d), except the ``broken`` ones.

    Kp = 0.5 I + 0.1 M commutes with M although not scalar; B and Ki share their
    eigenvectors (so they commute and B^-1 Ki is SPD); Ki small so (21c) holds.
    For symmetric B, Ki, a symmetric B^-1 Ki forces B Ki = Ki B, so (21d) cannot
    break alone: "d" breaks (a) too.
    """
    M = spd(rng, n)
    Q = orth(rng, n)
    B = Q @ np.diag(rng.uniform(20.0, 50.0, n)) @ Q.T
    Kp = 0.5 * np.eye(n) + 0.1 * M
    Ki = Q @ np.diag(rng.uniform(0.2, 1.0, n)) @ Q.T
    if broken == "a":  # B^-1 Ki symmetric but indefinite (Ki not PSD), still commuting
        Ki = Q @ np.diag(np.r_[rng.uniform(0.2, 1.0, n - 1), -0.3]) @ Q.T
    elif broken == "b":  # Kp diagonal, M non-diagonal; B scalar so K'B + BK' = 2bK' ≻ 0
        Kp = np.diag(np.linspace(0.2, 3.0, n))
        B = 30.0 * np.eye(n)
        Ki = 0.5 * np.eye(n)
    elif broken == "c":  # Ki too large: (1 + kp) B - Ki M indefinite
        sig = np.linalg.norm(M, 2)
        Ki = Q @ np.diag(rng.uniform(3.0, 4.0, n) * 60.0 / max(sig, 1e-3)) @ Q.T
    elif broken == "d":  # B and Ki with different eigenvectors
        Ki = orth(rng, n) @ np.diag(rng.uniform(0.2, 1.0, n)) @ orth(rng, n).T
        Ki = 0.5 * (Ki + Ki.T) + 0.5 * np.eye(n)
    return M, B, Kp, Ki


EXPECTED = {None: (True, True, True, True), "a": (False, True, True, True), "b": (True, False, True, True),
            "c": (True, True, False, True), "d": (False, True, True, False)}


@pytest.mark.parametrize("n", [2, 3, 4])
@pytest.mark.parametrize("broken", [None, "a", "b", "c", "d"])
def test_prop2_conditions_against_numpy(n, broken):
    rng = np.random.default_rng(SEED + 10 * n + (ord(broken) if broken else 0))
    for _ in range(4):
        M, B, Kp, Ki = prop2_case(rng, n, broken)
        oracle = np_prop2(M, B, Kp, Ki)
        assert oracle == EXPECTED[broken]  # the construction does what it says
        got = tuple(bool(x) for x in prop2_conditions(M, B, Kp, Ki))
        assert got == oracle
        assert bool(prop2_analytic(M, B, Kp, Ki)) == all(oracle)


def test_prop2_analytic_random_matrices_against_numpy():
    """Generic random SPD gains (mostly violating b and d): the verdicts agree."""
    rng = np.random.default_rng(SEED + 99)
    for _ in range(30):
        n = int(rng.integers(1, 5))
        M, B, Kp, Ki = spd(rng, n), spd(rng, n), spd(rng, n), spd(rng, n)
        assert tuple(bool(x) for x in prop2_conditions(M, B, Kp, Ki)) == np_prop2(M, B, Kp, Ki)


# ------------------------------------------------------------------ (24)
def test_prop2_margin_closed_form_and_sign():
    rng = np.random.default_rng(SEED + 5)
    for n in (1, 2, 3, 4):
        for _ in range(3):
            M = spd(rng, n)
            sig = np.linalg.svd(M, compute_uv=False)[0]
            b, kp = rng.uniform(10, 60), rng.uniform(0.1, 2.0)
            for side in (1.01, 0.99):
                ki = b * (kp + 1) / (side * sig)
                m = float(cond.prop2_margin(jnp.asarray(M), b, kp, ki))
                np.testing.assert_allclose(m, b * (kp + 1) / ki - sig, rtol=1e-12, atol=1e-12 * sig)
                assert (m >= 0) == (side > 1)
                # with scalar gains, (24) is (21 a-d) exactly
                I = np.eye(n)
                assert bool(prop2_analytic(M, b * I, kp * I, ki * I)) == (side > 1)


# ------------------------------------------------------------------ Prop. 5's exact condition
def _H5_min_eig_np(M, B, Kp, Ki, a, omega):
    """Oracle: λ_min of ω² H5(ω) = ω²C0 − jωN + C2 on a dense grid, C0, C2, N written out
    here from the corrected (76) (README "Prop. 5")."""
    Bp, Kpi = B + Kp, np.linalg.inv(Kp)
    C0 = 2 * (1 + a) * Bp - a * (M @ Kpi @ Ki + Ki @ Kpi @ M)
    C0 = 0.5 * (C0 + C0.T)
    C2 = 2 * a * Ki @ Kpi @ Ki
    N = a * (Ki @ Kpi @ Bp - Bp @ Kpi @ Ki)
    return min(np.linalg.eigvalsh(w * w * C0 - 1j * w * N + C2)[0] / np.abs(w * w * C0 - 1j * w * N + C2).max()
               for w in omega)


prop5_exact = jax.jit(cond.prop5_exact)


def test_prop5_exact_against_a_dense_grid_on_non_commuting_gains():
    rng = np.random.default_rng(SEED + 5)
    dense = np.logspace(-4, 4, 3000)
    seen = set()
    for _ in range(40):
        M, B, Ki = spd(rng, 3) * rng.uniform(0.5, 3), spd(rng, 3) * rng.uniform(1, 30), spd(rng, 3) * rng.uniform(1, 40)
        Kp, a = spd(rng, 3) + 0.3 * np.eye(3), rng.uniform(0.02, 0.5)
        m = _H5_min_eig_np(M, B, Kp, Ki, a, dense)
        if abs(m) < 1e-6:  # too close to the boundary for a grid to decide
            continue
        got = bool(prop5_exact(*(jnp.asarray(x) for x in (M, B, Kp, Ki)), a))
        assert got == (m > 0), m
        seen.add(got)
    assert seen == {True, False}


@pytest.mark.parametrize("side", [-1, 1])
def test_prop5_margin_is_the_scalar_threshold_from_both_sides(side):
    M = np.diag([1.0, 2.0, 0.5])
    a, b, kp = 0.1, 20.0, 0.8
    ki = (1 + a) * (b + kp) * kp / (a * 2.0) * (1 + side * 1e-4)  # just below (-1) or above (+1) the bound
    I = np.eye(3)
    margin = float(cond.prop5_margin(jnp.asarray(M), b, kp, ki, a))
    assert np.sign(margin) == -side
    assert bool(prop5_exact(jnp.asarray(M), b * jnp.eye(3), kp * jnp.eye(3), ki * jnp.eye(3), a)) == (side < 0)
    assert (_H5_min_eig_np(M, b * I, kp * I, ki * I, a, np.logspace(-3, 5, 4000)) >= -1e-12) == (side < 0)


def test_prop5_variables_of_a_sweep_agree_with_the_exact_verdict():
    """Stored for damping_velocity with (50): prop5_exact = passive (the grid-free Property 1
    of (47)), and prop5_margin >= 0 exactly there (scalar gains)."""
    import kdm_sweep
    from helpers import PAPER, shrink

    text = PAPER.replace('kind = "force"', 'kind = "damping_velocity"\na = 0.05').split("[atlas]")[0]
    text = shrink(text, theta1="[-0.3, 0.2]", theta2="[0.1]", ki="{ start = 50.0, stop = 1000.0, num = 9 }",
                  components='[["fx", "fy", "fz", "mx", "my", "mz"]]',
                  omega='{ start = 1e-3, stop = 1.0, num = 16, spacing = "log" }')
    text = "\n".join(line for line in text.splitlines() if not line.startswith(("contact", "stiffness")))
    res = kdm_sweep.run(text)
    ex = res["prop5_exact"].values.astype(bool)
    passive = res["passive"].isel(selection=0).values.astype(bool)
    np.testing.assert_array_equal(ex, passive)
    np.testing.assert_array_equal(ex, res["prop5_margin"].values >= 0)
    assert ex.any() and not ex.all()
    assert res["passive_grid"].values.min() == 1  # the grid stops at 1 rad/s: below every band

"""Oracle tests for kdm_sweep/passivity.py (SPEC §4, Property 1, Props. 2-3).

Oracles: NumPy ``eigvalsh`` of ``Y + Y^H`` per frequency (Y evaluated in NumPy),
python-control's LMI test ``control.ispassive`` on state-space realizations
built here, and the closed form (24) of Prop. 2, approached from both sides.

About ``ispassive`` and the PI pole at s = 0: the realizations below have n
integrator states (eigenvalue 0 of A). The KYP LMI (P ⪰ 0, non-strict) still
characterises positive realness of a system with a simple pole at 0 and a PSD
residue, and cvxopt solves it for most cases used here. When cvxopt reports the
problem as ill-conditioned (python-control raises ValueError; seen for the
n = 4 fulcrum case, for diagonal M and for n = 1), we retry once with every pole
moved left by 1e-9 (A - 1e-9 I): that moves the passivity boundary by O(1e-9),
far below the >= 0.1 % margins the cases are built with. For n = 1 even that
fails, so the Y_tau oracle there is the NumPy ν curve only.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import control

from kdm_sweep.physics import passivity as pas
from kdm_sweep.controllers import force as fc
from kdm_sweep.controllers import joint_torque as jt

from helpers import mc2e_J, scalar_gains, sel, spd

SEED = 31337
OMEGA = np.logspace(-3, 4, 256)

force_passivity = jax.jit(fc.force_passivity)
joint_torque_passivity = jax.jit(jt.joint_torque_passivity)

def mc2e_J_tip(t1, t2, d4, with_theta3=False):
    """Closed-form MC2E Jacobian at the tip, base axes (SPEC §2)."""
    active = ("theta1", "theta2", "theta3", "d4") if with_theta3 else ("theta1", "theta2", "d4")
    return mc2e_J((t1, t2, 0.0, d4), active=active)


def mc2e_J_fulcrum_tool(t1, t2, t3):
    """n = 4 at the fulcrum in tool axes: rows vx, vy are zero (independent of d4)."""
    return mc2e_J((t1, t2, t3, 0.1), "fulcrum", "tool")


# ------------------------------------------------------------------ NumPy oracles
def np_Yw(s, J, M, B, Kp, Ki, S):
    return J @ np.linalg.solve(s * M + B, J.T + (Kp + Ki / s) @ J.T @ S)


def np_Ytau(s, M, B, Kp, Ki):
    n = M.shape[0]
    return np.linalg.solve(s * M + B, np.eye(n) + Kp + Ki / s)


def np_nu(Y):
    lam = np.linalg.eigvalsh(Y + Y.conj().T)
    scale = np.max(np.abs(lam))
    return 0.0 if scale == 0 else lam[0] / scale


def np_nu_curve(Yfun, omega):
    return np.array([np_nu(Yfun(1j * w)) for w in omega])


def ss_Yw(J, M, B, Kp, Ki, S):
    """Plant (6) + PI (19)/(26): states q̇ and z = ∫ J^T S u; u = -w_e, y = J q̇."""
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[-Mi @ B, Mi @ Ki], [np.zeros((n, n)), np.zeros((n, n))]])
    Bm = np.vstack([Mi @ (J.T + Kp @ J.T @ S), J.T @ S])
    C = np.hstack([J, np.zeros((J.shape[0], n))])
    return control.ss(A, Bm, C, np.zeros((J.shape[0], J.shape[0])))


def ss_Ytau(M, B, Kp, Ki):
    n = M.shape[0]
    return ss_Yw(np.eye(n), M, B, Kp, Ki, np.eye(n))


def ispassive(sys):
    try:
        return control.ispassive(sys)
    except ValueError:  # cvxopt: ill-conditioned; see the module docstring
        return control.ispassive(control.ss(sys.A - 1e-9 * np.eye(sys.nstates), sys.B, sys.C, sys.D))


# ------------------------------------------------------------------ building blocks
def test_hermitian_part_and_normalized_min_eig_against_numpy():
    rng = np.random.default_rng(SEED)
    Ys = rng.standard_normal((20, 6, 6)) + 1j * rng.standard_normal((20, 6, 6))
    H = np.asarray(pas.hermitian_part(jnp.asarray(Ys)))
    np.testing.assert_allclose(H, Ys + np.conj(np.swapaxes(Ys, 1, 2)), atol=0)
    nu = np.asarray(pas.normalized_min_eig(jnp.asarray(H)))
    np.testing.assert_allclose(nu, [np_nu(Y) for Y in Ys], rtol=1e-12, atol=1e-14)
    assert np.all((nu >= -1) & (nu <= 1))
    # PSD matrices give ν >= 0, scale-free: ν(cH) = ν(H)
    P = np.einsum("kij,klj->kil", Ys, np.conj(Ys))
    nuP = np.asarray(pas.normalized_min_eig(jnp.asarray(P)))
    assert np.all(nuP >= -1e-15)
    np.testing.assert_allclose(np.asarray(pas.normalized_min_eig(jnp.asarray(1e-7 * H))), nu, rtol=1e-10, atol=1e-14)
    # H = 0 -> 0 by definition
    assert float(pas.normalized_min_eig(jnp.zeros((6, 6), complex))) == 0.0


def test_hermitian_psd_both_sides_of_tolerance():
    rng = np.random.default_rng(SEED + 1)
    Q, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    for eps, expected in [(0.0, True), (-1e-12, True), (-1e-7, False), (-0.5, False)]:
        K = Q @ np.diag([3.0, 1.0, 0.2, eps * 3.0]) @ Q.T  # max|K| ~ 3
        lam_min = np.linalg.eigvalsh(K)[0]
        oracle = lam_min >= -1e-9 * np.max(np.abs(K))
        assert oracle == expected
        assert bool(pas.hermitian_psd(jnp.asarray(K))) == expected
    # PSD symmetric part but not Hermitian: rejected
    K = np.diag([1.0, 1.0, 1.0]) + np.array([[0, 0.3, 0], [-0.3, 0, 0], [0, 0, 0]])
    assert np.all(np.linalg.eigvalsh(0.5 * (K + K.T)) > 0)
    assert not bool(pas.hermitian_psd(jnp.asarray(K)))


def test_property1_rejects_unstable_poles_and_negative_index():
    K = jnp.eye(3)
    assert bool(pas.property1(jnp.asarray([-1.0 + 0j, -2.0 + 1j]), K, K, 0.1))
    assert not bool(pas.property1(jnp.asarray([-1.0 + 0j, 0.5 + 1j]), K, K, 0.1))
    assert not bool(pas.property1(jnp.asarray([-1.0 + 0j]), K, K, -1e-6))
    assert bool(pas.property1(jnp.asarray([-1.0 + 0j]), K, K, -1e-10))  # within tol = 1e-9
    assert not bool(pas.property1(jnp.asarray([-1.0 + 0j]), K, -K, 0.1))  # Markov not PSD
    assert not bool(pas.property1(jnp.asarray([-1.0 + 0j]), -K, K, 0.1))  # residue not PSD


def test_property1_does_not_accept_an_unchecked_imaginary_axis_pole():
    """Property 1 (2): a pole on jR other than the PI pole needs its residue checked;
    property1 only receives the residue at s = 0, so a finite pole at s = ±j must be
    rejected (its docstring: "none on the axis but s = 0"). Unreachable with SPD B
    (then Re λ(-M^-1 B) < 0), hence constructed directly."""
    K = jnp.eye(3)
    poles = jnp.asarray([-1.0 + 0j, 0.0 + 1j, 0.0 - 1j])
    assert not bool(pas.property1(poles, K, K, 0.1))


# ------------------------------------------------------------------ ν(ω) and the index
NU_CASES = [
    ("fx,fy,fz", (0.3, -0.2, 0.08)),
    ("fz,mx,my", (0.1, 0.5, 0.05)),
    ("fx,fy,fz,mx,my,mz", (0.3, -0.2, 0.08)),
    ("fx,my,mz", (-0.6, 0.6, 0.12)),
]


@pytest.mark.parametrize("label,q", NU_CASES)
def test_nu_curve_and_index_against_numpy(label, q):
    rng = np.random.default_rng(SEED + 2)
    J = mc2e_J_tip(*q)
    M = spd(rng, 3) + np.diag([1.0, 1.0, 3.0])
    B, Kp, Ki = scalar_gains(3, 0.6, 1.0, 50.0)
    S = sel(label)
    nu_ref = np_nu_curve(lambda s: np_Yw(s, J, M, B, Kp, Ki, S), OMEGA)
    nu = np.asarray(pas.nu_curve(lambda s: fc.force_admittance(s, J, M, B, Kp, Ki, S), jnp.asarray(OMEGA)))
    np.testing.assert_allclose(nu, nu_ref, rtol=1e-8, atol=1e-12)
    idx, w_at, ok = force_passivity(J, M, B, Kp, Ki, S, jnp.asarray(OMEGA))
    k = int(np.argmin(nu_ref))
    assert abs(float(idx) - nu_ref[k]) <= 1e-10
    if label == "fx,fy,fz,mx,my,mz":
        # S = I: H has 6 - n zero eigenvalues, the index sits on the boundary
        assert abs(float(idx)) < 1e-12
        assert bool(ok)
    else:
        assert nu_ref[k] < -1e-3
        assert float(w_at) == OMEGA[k]
        assert not bool(ok)


def test_selection_residue_makes_lambda_min_grow_like_one_over_omega():
    """SPEC §4: for S ≠ I, λ_min(H) ~ -c/ω as ω -> 0, c from the residue K0."""
    J = mc2e_J_tip(0.3, -0.2, 0.08)
    M = np.diag([1.0, 1.0, 3.0])
    B, Kp, Ki = scalar_gains(3, 0.6, 1.0, 50.0)
    S = sel("fx,fy,fz")
    K0 = J @ np.linalg.solve(B, Ki @ J.T @ S)
    # K0/(jω) + (K0/(jω))^H = (K0 - K0^T)/(jω): eigenvalues ± σ/ω
    c = -np.linalg.eigvalsh((K0 - K0.T) / 1j)[0]
    assert c > 0
    for w in (1e-5, 1e-6):
        lam_min = np.linalg.eigvalsh(np_Yw(1j * w, J, M, B, Kp, Ki, S) + np_Yw(1j * w, J, M, B, Kp, Ki, S).conj().T)[0]
        assert abs(lam_min * w / -c - 1) < 1e-3
    idx, _, _ = force_passivity(J, M, B, Kp, Ki, S, jnp.asarray(np.logspace(-6, -4, 8)))
    # scale free: H ≈ (K0 - K0^T)/(jω) has eigenvalues ±σ/ω, so ν -> -1 (not -∞)
    assert -1.0 <= float(idx) < -0.5


# ------------------------------------------------------------------ verdict vs python-control
def _verdict_cases():
    rng = np.random.default_rng(SEED + 3)
    M3 = spd(rng, 3) + np.diag([1.0, 1.0, 3.0])
    M4 = spd(rng, 4) + np.diag([0.9, 0.9, 0.05, 2.5])
    sig3, sig4 = np.linalg.norm(M3, 2), np.linalg.norm(M4, 2)
    kp, b = 0.6, 50.0
    ok_ki3 = b * (kp + 1) / (1.2 * sig3)  # margin (24) = +0.2 σ_max
    bad_ki3 = b * (kp + 1) / (0.8 * sig3)  # margin (24) = -0.2 σ_max
    ok_ki4 = b * (kp + 1) / (1.2 * sig4)
    J3 = mc2e_J_tip(0.3, -0.2, 0.08)
    J4f = mc2e_J_fulcrum_tool(0.2, -0.4, 0.7)
    cases = []
    for label in ("fx,fy,fz", "fz,mx,my", "fx,my,mz", "mx,my,mz"):
        cases.append((f"S={label}", J3, M3, kp, ok_ki3, b, label, False))
    cases.append(("S=I ok gains", J3, M3, kp, ok_ki3, b, "fx,fy,fz,mx,my,mz", True))
    cases.append(("S=I bad gains", J3, M3, kp, bad_ki3, b, "fx,fy,fz,mx,my,mz", False))
    # Prop. 3 C1 holds although S ≠ I: n = 4 at the fulcrum in tool axes
    cases.append(("fulcrum C1", J4f, M4, kp, ok_ki4, b, "fz,mx,my,mz", True))
    cases.append(("fulcrum other S", J4f, M4, kp, ok_ki4, b, "fx,fy,fz,mz", False))
    return cases


@pytest.mark.parametrize("case", _verdict_cases(), ids=lambda c: c[0])
def test_passive_verdict_against_python_control_ispassive(case):
    _, J, M, kp, ki, b, label, expected = case
    n = M.shape[0]
    B, Kp, Ki = scalar_gains(n, kp, ki, b)
    S = sel(label)
    oracle = ispassive(ss_Yw(J, M, B, Kp, Ki, S))
    assert oracle == expected  # the case is built to be on this side (closed form + Prop. 3)
    _, _, ok = force_passivity(J, M, B, Kp, Ki, S, jnp.asarray(OMEGA))
    assert bool(ok) == oracle


# ------------------------------------------------------------------ Prop. 2, both sides of (24)
def _prop2_masses():
    rng = np.random.default_rng(SEED + 4)
    return [spd(rng, 3), spd(rng, 3) + np.diag([1.0, 1.0, 3.0]), spd(rng, 4, floor=0.05), spd(rng, 1)]


@pytest.mark.parametrize("k", range(4))
@pytest.mark.parametrize("side", [1.001, 0.99])
def test_prop2_closed_form_both_sides(k, side):
    """b(kp+1)/ki = side · σ_max(M): passive for side > 1, not for 1 % below."""
    M = _prop2_masses()[k]
    n = M.shape[0]
    sig = np.linalg.svd(M, compute_uv=False)[0]
    kp, b = 0.6, 20.0
    ki = b * (kp + 1) / (side * sig)
    B, Kp, Ki = scalar_gains(n, kp, ki, b)
    idx, _, ok = joint_torque_passivity(M, B, Kp, Ki, jnp.asarray(OMEGA))
    nu_ref = np_nu_curve(lambda s: np_Ytau(s, M, B, Kp, Ki), OMEGA)
    assert abs(float(idx) - nu_ref.min()) < 1e-10
    expected = side > 1
    assert (nu_ref.min() >= -1e-9) == expected
    assert bool(ok) == expected
    if n > 1:  # cvxopt fails on the n = 1 LMI (see the module docstring)
        assert ispassive(ss_Ytau(M, B, Kp, Ki)) == expected
    # the same through Y_w with S = I (Prop. 3, C1 trivially true)
    J = np.random.default_rng(SEED + 5).standard_normal((6, n))
    _, _, ok_w = force_passivity(J, M, B, Kp, Ki, np.eye(6), jnp.asarray(OMEGA))
    assert bool(ok_w) == expected


def test_noncommuting_kp_breaks_passivity_only_at_high_frequency():
    """(21b) broken: Kp diagonal, M non-diagonal. H2 = H2r + jω H2ia, H2r ≻ 0 by a
    wide margin, so ν ≥ 0 at low ω; the jω(MK' - K'M) term wins at high ω."""
    rng = np.random.default_rng(SEED + 6)
    M = spd(rng, 3) + np.eye(3)
    assert np.max(np.abs(M - np.diag(np.diag(M)))) > 0.1
    Kp = np.diag([0.2, 3.0, 1.0])
    B = 50.0 * np.eye(3)
    Ki = 0.5 * np.eye(3)
    Kq = np.eye(3) + Kp
    assert np.max(np.abs(Kp @ M - M @ Kp)) > 0.1
    H2r = Kq @ B + B @ Kq - 2 * Ki @ M
    assert np.linalg.eigvalsh(H2r)[0] > 0

    low, high = np.logspace(-3, -1, 32), np.logspace(2, 5, 32)
    nu_low = np_nu_curve(lambda s: np_Ytau(s, M, B, Kp, Ki), low)
    nu_high = np_nu_curve(lambda s: np_Ytau(s, M, B, Kp, Ki), high)
    assert nu_low.min() > 0
    assert nu_high.min() < -1e-3
    assert not ispassive(ss_Ytau(M, B, Kp, Ki))

    idx, _, ok = joint_torque_passivity(M, B, Kp, Ki, jnp.asarray(OMEGA))
    assert not bool(ok)
    assert abs(float(idx) - np_nu_curve(lambda s: np_Ytau(s, M, B, Kp, Ki), OMEGA).min()) < 1e-10
    # on a low-frequency grid only, the grid is clean, yet Property 1 must still fail
    # (the ω -> ∞ condition, i.e. the first Markov parameter M^-1 (I + Kp) not symmetric)
    idx_low, _, ok_low = joint_torque_passivity(M, B, Kp, Ki, jnp.asarray(low))
    assert float(idx_low) > 0
    assert not bool(ok_low)
    # and through Y_w with S = I
    J = mc2e_J_tip(0.3, -0.2, 0.08)
    _, _, ok_w = force_passivity(J, M, B, Kp, Ki, np.eye(6), jnp.asarray(low))
    assert not bool(ok_w)


# ------------------------------------------------------------------ the LAPACK-free Y_tau verdict
# joint_torque_passivity_fast(M, B, Kp, Ki, ω, tol) -> (passive, verified): wherever
# verified, passive must be joint_torque_passivity's verdict. Oracles: that reference, the
# closed form (24) (scalar gains) or its channel-wise form (gains, B and M diagonal in one
# orthogonal basis: Y_tau decouples into 1 × 1 admittances), and the NumPy ν curve for the
# bound on where verified may be False. Every case runs through jit(vmap(...)) as in the
# sweep; all cases of one n are one batch and all n one compiled call.
FAST_TOL = 1e-9


def np_nu_min(M, B, Kp, Ki, omega):
    """min over the grid of the NumPy ν curve of Y_tau (vectorised over ω)."""
    n = M.shape[0]
    s = 1j * omega[:, None, None]
    Y = np.linalg.solve(s * M + B, np.eye(n) + Kp + Ki / s)
    lam = np.linalg.eigvalsh(Y + np.conj(np.swapaxes(Y, 1, 2)))
    return np.min(lam[:, 0] / np.max(np.abs(lam), axis=-1))


def _threshold_cases(rng, n):
    """Scalar gains, b = f · b*, b* = ki σ_max(M) / (kp + 1): passive iff f >= 1 (24)."""
    out = []
    for f in (0.5, 1 - 1e-3, 1 + 1e-3, 2.0):
        M = spd(rng, n)
        kp, ki = rng.uniform(0.2, 2.0), rng.uniform(5.0, 50.0)
        b = f * ki * np.linalg.norm(M, 2) / (kp + 1)
        out.append((f"scalar b = {f} b*", M, *scalar_gains(n, kp, ki, b), FAST_TOL, f > 1))
    return out


def _channel_cases(rng, n):
    """M, B, Kp, Ki = Q diag(·) Qᵀ (non-scalar, commuting): channel i passive iff
    (1 + kp_i) b_i >= ki_i m_i; one channel is put 0.1 % on either side."""
    out = []
    for r in (1 - 1e-3, 1 + 1e-3):
        m, Q = np.linalg.eigh(spd(rng, n))
        b, kp = rng.uniform(5.0, 50.0, n), rng.uniform(0.2, 2.0, n)
        g = rng.uniform(0.3, 0.9, n)
        g[rng.integers(n)] = r
        ki = g * (1 + kp) * b / m
        mat = lambda d: Q @ np.diag(d) @ Q.T  # noqa: E731
        out.append((f"channels, ratio {r}", mat(m), mat(b), mat(kp), mat(ki), FAST_TOL, r < 1))
    return out


def _generic_cases(rng, n):
    """No closed form: SPD non-scalar B, non-commuting gains, and Prop. 2's boundary at the
    default tolerance (f = 1 ± 1e-9 .. 1e-6, where ν_min is of the order of tol)."""
    out = []
    for scale in (0.3, 1.0, 3.0):
        M, B = spd(rng, n), 20.0 * spd(rng, n)
        ki = scale * np.linalg.eigvalsh(B)[0] / np.linalg.norm(M, 2)
        out.append((f"SPD B, scalar Kp Ki x{scale}", M, B, 0.5 * np.eye(n), ki * np.eye(n), FAST_TOL, None))
    M = spd(rng, n)
    out.append(("SPD B, diagonal Kp Ki", M, 20.0 * spd(rng, n), np.diag(rng.uniform(0.2, 2.0, n)),
                np.diag(rng.uniform(1.0, 5.0, n)), FAST_TOL, None))
    out.append(("b I, diagonal Kp, scalar Ki", M, 30.0 * np.eye(n), np.diag(rng.uniform(0.2, 2.0, n)),
                2.0 * np.eye(n), FAST_TOL, None))
    for f in (1 - 1e-6, 1 - 1e-8, 1 - 3e-9, 1 - 1e-9, 1 + 1e-9, 1 + 1e-6):
        M = spd(rng, n)
        kp, ki = 0.6, 20.0
        b = f * ki * np.linalg.norm(M, 2) / (kp + 1)
        out.append((f"scalar b = 1{f - 1:+.0e} b*", M, *scalar_gains(n, kp, ki, b), FAST_TOL, None))
    return out


def _zone_cases(rng, n):
    """ν_min ≈ -1e-7 (scalar gains 1e-7 below (24)) judged with tol from 0.2 to 5 |ν_min|:
    every position of ν_min relative to the band in which verified may be False."""
    M = spd(rng, n)
    kp, ki = 0.6, 20.0
    b = (1 - 1e-7) * ki * np.linalg.norm(M, 2) / (kp + 1)
    B, Kp, Ki = scalar_gains(n, kp, ki, b)
    nu = -np_nu_min(M, B, Kp, Ki, OMEGA)
    # (no t = 1: ν_min = -tol is a tie that rounding decides either way)
    return [(f"tol = {t:.3g} |ν_min|", M, B, Kp, Ki, t * nu, None) for t in np.geomspace(0.2, 5.0, 14)]


FAST_SIZES = (1, 2, 3, 4)


def _fast_cases():
    cases = {}
    for n in FAST_SIZES:
        rng = np.random.default_rng(SEED + 100 + n)
        cases[n] = _threshold_cases(rng, n) + _channel_cases(rng, n) + _generic_cases(rng, n)
        if n > 1:  # n = 1: ν = ±1, no band to probe
            cases[n] += _zone_cases(rng, n)
    return cases


FAST_CASES = _fast_cases()
_FAST_OUT = {}


def _batched(f):
    """``vmap`` of ``f(M, B, Kp, Ki, omega, tol)`` over all but ω; called as (M, B, Kp, Ki, tol, ω)."""
    return lambda *x: jax.vmap(f, in_axes=(0, 0, 0, 0, None, 0))(*x[:4], x[5], x[4])


def fast_results():
    """{n: (passive, verified, reference verdict, ν_min by NumPy)} for FAST_CASES[n]."""
    if not _FAST_OUT:
        stacks = [tuple(jnp.asarray(np.stack([c[k] for c in FAST_CASES[n]])) for k in range(1, 6))
                  for n in FAST_SIZES]
        om = jnp.asarray(OMEGA)
        fast, ref = jax.jit(lambda st: ([_batched(jt.joint_torque_passivity_fast)(*x[:4], x[4], om) for x in st],
                                        [_batched(jt.joint_torque_passivity)(*x[:4], x[4], om)[2] for x in st])
                            )(stacks)
        for n, (ok, ver), r in zip(FAST_SIZES, fast, ref):
            nu = np.array([np_nu_min(c[1], c[2], c[3], c[4], OMEGA) for c in FAST_CASES[n]])
            _FAST_OUT[n] = (np.asarray(ok), np.asarray(ver), np.asarray(r), nu)
    return _FAST_OUT


@pytest.mark.parametrize("n", FAST_SIZES)
def test_joint_torque_fast_matches_the_reference_where_verified(n):
    ok, ver, ref, nu = fast_results()[n]
    cases = FAST_CASES[n]
    assert ok.shape == ver.shape == (len(cases),)
    for c, o, v, r in zip(cases, ok, ver, ref):
        if v:
            assert o == r, c[0]
    # both verdicts occur among the verified cases (the comparison is not vacuous)
    assert ok[ver].any() and not ok[ver].all()


@pytest.mark.parametrize("n", FAST_SIZES)
def test_joint_torque_fast_closed_form_cases(n):
    """Prop. 2 (24) with scalar gains, and its channel-wise form, 0.1 % on either side:
    verified, and the verdict is the closed form's (the reference agrees too)."""
    ok, ver, ref, _ = fast_results()[n]
    checked = 0
    for c, o, v, r in zip(FAST_CASES[n], ok, ver, ref):
        expected = c[6]
        if expected is None:
            continue
        checked += 1
        assert v, c[0]
        assert o == expected, c[0]
        assert r == expected, c[0]
    assert checked == 6


@pytest.mark.parametrize("n", FAST_SIZES)
def test_joint_torque_fast_unverified_only_near_the_tolerance(n):
    """||H||_F/√n <= max|λ(H)| <= ||H||_F, so the two inertia tests of the fast verdict
    decide every grid point except where ν(ω) is within a factor √n of -tol: verified
    may be False only for ν_min in (-tol √n, -tol/√n] (here with a 1e-6 relative slack for
    the rounding of ν). For n = 1, max|λ| = ||H||_F: always verified."""
    ok, ver, ref, nu = fast_results()[n]
    tol = np.array([c[5] for c in FAST_CASES[n]])
    slack = 1e-6
    outside = (nu > -tol / np.sqrt(n) * (1 - slack)) | (nu <= -tol * np.sqrt(n) * (1 + slack))
    for c, v, out in zip(FAST_CASES[n], ver, outside):
        if out:
            assert v, (c[0], c[5])
    if n == 1:
        assert ver.all()
        return
    # the tol scan straddles the reference's threshold ν_min = -tol
    zone = [k for k, c in enumerate(FAST_CASES[n]) if c[0].startswith("tol =")]
    assert (nu[zone] >= -tol[zone]).any() and (nu[zone] < -tol[zone]).any()
    assert ref[zone].any() and not ref[zone].all()


@pytest.mark.parametrize("n", FAST_SIZES)
def test_joint_torque_fast_verified_away_from_the_tolerance(n):
    """|ν_min| >= 10 tol √n: verified, whatever the gains."""
    ok, ver, ref, nu = fast_results()[n]
    tol = np.array([c[5] for c in FAST_CASES[n]])
    far = np.abs(nu) >= 10 * tol * np.sqrt(n)
    assert far.sum() >= 10
    assert ver[far].all()
    np.testing.assert_array_equal(ok[far], ref[far])


def test_joint_torque_fast_has_no_lapack_call():
    n = 3
    x = jnp.zeros((4, n, n))
    f = jax.vmap(jt.joint_torque_passivity_fast, in_axes=(0, 0, 0, 0, None))
    text = jax.jit(f).lower(x, x, x, x, jnp.asarray(OMEGA)).as_text().lower()
    assert "lapack" not in text
    g = jax.vmap(jt.joint_torque_passivity, in_axes=(0, 0, 0, 0, None))
    ref = jax.jit(g).lower(x, x, x, x, jnp.asarray(OMEGA)).as_text().lower()
    assert "lapack" in ref  # the reference does call LAPACK: the grep sees it


# ------------------------------------------------------------------ modal closed forms
def test_modal_closed_forms_against_numpy():
    """poles = eig(-M⁻¹B), K0 = J B⁻¹ Ki JᵀS, lim s Y_w = J M⁻¹ (Jᵀ + Kp JᵀS), for random
    J (6 × n), S diagonal 0/1, SPD M and B, general (non-symmetric) Kp and Ki."""
    rng = np.random.default_rng(SEED + 200)
    k = 6
    data, f = {}, jax.vmap(lambda *a: fc.modal_closed_forms(fc.force_modal_factors(*a)))
    for n in (1, 3, 4):  # n = 3: the paper's MC2E, n = 4: the fulcrum sweep
        J = rng.standard_normal((k, 6, n))
        M = np.stack([spd(rng, n) for _ in range(k)])
        B = np.stack([10.0 * spd(rng, n) for _ in range(k)])
        Kp = rng.standard_normal((k, n, n))
        Ki = rng.standard_normal((k, n, n))
        S = np.stack([np.diag(rng.integers(0, 2, 6).astype(float)) for _ in range(k)])
        S[0] = np.eye(6)
        S[1] = np.zeros((6, 6))
        data[n] = (J, M, B, Kp, Ki, S)
    out = jax.jit(lambda d: {n: f(*x) for n, x in d.items()})(jax.tree.map(jnp.asarray, data))
    for n, (J, M, B, Kp, Ki, S) in data.items():
        poles, K0, Kinf = map(np.asarray, out[n])
        JtS = np.swapaxes(J, 1, 2) @ S
        K0_ref = J @ np.linalg.solve(B, Ki @ JtS)
        Kinf_ref = J @ np.linalg.solve(M, np.swapaxes(J, 1, 2) + Kp @ JtS)
        poles_ref = np.linalg.eigvals(-np.linalg.solve(M, B))
        assert poles.shape == (k, n) and K0.shape == Kinf.shape == (k, 6, 6)
        for i in range(k):
            kappa = np.linalg.cond(M[i]) * np.linalg.cond(B[i])
            atol = 1e-13 * kappa
            np.testing.assert_allclose(K0[i], K0_ref[i], rtol=0, atol=atol * np.max(np.abs(K0_ref[i])) + 1e-300)
            np.testing.assert_allclose(Kinf[i], Kinf_ref[i], rtol=0, atol=atol * np.max(np.abs(Kinf_ref[i])))
            assert np.max(np.abs(poles_ref[i].imag)) <= 1e-10 * np.max(np.abs(poles_ref[i]))  # real, M B SPD
            np.testing.assert_allclose(np.sort(poles[i].real), np.sort(poles_ref[i].real), rtol=atol)
            np.testing.assert_array_equal(poles[i].imag, 0.0)
        assert np.all(np.asarray(K0[1]) == 0)  # S = 0: no integral action seen at the port


def test_closed_form_conditions_against_numpy():
    """(1)-(2) and the ω -> ∞ part of Property 1, with a NumPy oracle: poles in Re s < 0
    (beyond POLE_RTOL x the largest |pole|), residue and Markov parameter Hermitian PSD (to
    tol relative to their largest entry)."""
    rng = np.random.default_rng(SEED + 201)
    tol = 1e-9

    def herm_psd(K):
        top = np.max(np.abs(K))
        if top == 0:
            return True
        S_ = 0.5 * (K + K.conj().T) / top
        return np.max(np.abs(K - K.conj().T)) <= tol * top and np.linalg.eigvalsh(S_)[0] >= -tol

    cases = []
    for k in range(8):  # Kp scalar or not (Markov symmetric or not), Ki scalar or SPD (residue B⁻¹Ki)
        n = 3
        M, B = spd(rng, n), 10.0 * spd(rng, n)
        Kp = 0.7 * np.eye(n) if k % 2 == 0 else np.diag(rng.uniform(0.1, 2.0, n))
        Ki = 2.0 * np.eye(n) if k % 4 < 2 else spd(rng, n)
        cases.append((M, B, Kp, Ki))
    eye = np.eye(3)
    forms = jax.jit(jax.vmap(lambda *a: fc.modal_closed_forms(fc.force_modal_factors(jnp.eye(3), *a, jnp.eye(3)))))
    poles, K0, Kinf = map(np.asarray, forms(*(jnp.asarray(np.stack(x)) for x in zip(*cases))))
    extra = [  # constructed closed forms: unstable pole, pole on jR, indefinite residue, Markov not symmetric
        (np.array([-1.0, 0.5 + 1j, 0.5 - 1j]), eye, eye, False),
        (np.array([-1.0, 1j, -1j]), eye, eye, False),
        (np.array([-1.0, -2.0, -3.0]), np.diag([1.0, 1.0, -1e-3]), eye, False),
        (np.array([-1.0, -2.0, -3.0]), np.diag([1.0, 1.0, -1e-12]), eye, True),  # within tol
        (np.array([-1.0, -2.0, -3.0]), eye, eye + np.triu(np.full((3, 3), 1e-6), 1), False),
        (np.array([-1.0, -2.0, -3.0]), np.zeros((3, 3)), eye, True),
        # a slow stable pole beside a fast one, either side of POLE_RTOL x 2e4 = 2e-8
        (np.array([-2e4, -2.0, -7.7e-6]), eye, eye, True),
        (np.array([-2e4, -2.0, -2.1e-8]), eye, eye, True),
        (np.array([-2e4, -2.0, -1.9e-8]), eye, eye, False),
    ]
    P = np.concatenate([poles, np.stack([e[0] for e in extra])]).astype(complex)
    R = np.concatenate([K0, np.stack([e[1] for e in extra])]).astype(complex)
    K = np.concatenate([Kinf, np.stack([e[2] for e in extra])]).astype(complex)
    got = np.asarray(jax.jit(jax.vmap(lambda p, r, k: pas.closed_form_conditions(p, r, k, tol)))(P, R, K))
    for i in range(len(P)):
        scale = max(1.0, np.max(np.abs(P[i])))
        oracle = bool(np.all(P[i].real < -pas.POLE_RTOL * scale) and herm_psd(R[i]) and herm_psd(K[i]))
        assert got[i] == oracle, i
    for i, e in enumerate(extra):
        assert got[len(cases) + i] == e[3], i
    assert got[: len(cases)].any() and not got[: len(cases)].all()

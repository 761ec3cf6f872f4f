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

import kdm_sweep  # noqa: F401  (x64)
from kdm_sweep import passivity as pas

SEED = 31337
OMEGA = np.logspace(-3, 4, 256)

force_passivity = jax.jit(pas.force_passivity)
joint_torque_passivity = jax.jit(pas.joint_torque_passivity)

COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")


def sel(label):
    names = label.split(",")
    return np.diag([1.0 if c in names else 0.0 for c in COMPONENTS])


def spd(rng, n, floor=0.3):
    X = rng.standard_normal((n, n))
    return X @ X.T + floor * np.eye(n)


def Rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def mc2e_J_tip(t1, t2, d4, with_theta3=False):
    """Closed-form MC2E Jacobian at the tip, base axes (SPEC §2)."""
    ex = np.array([1.0, 0, 0])
    a2 = Rx(t1) @ np.array([0, 1.0, 0])
    u = Rx(t1) @ Ry(t2) @ np.array([0, 0, -1.0])
    cols = [np.r_[d4 * np.cross(ex, u), ex], np.r_[d4 * np.cross(a2, u), a2]]
    if with_theta3:
        cols.append(np.r_[np.zeros(3), u])
    cols.append(np.r_[u, np.zeros(3)])
    return np.stack(cols, 1)


def mc2e_J_fulcrum_tool(t1, t2, t3):
    """n = 4 at the fulcrum in tool axes: rows vx, vy are zero."""
    ex = np.array([1.0, 0, 0])
    a2 = Rx(t1) @ np.array([0, 1.0, 0])
    u = Rx(t1) @ Ry(t2) @ np.array([0, 0, -1.0])
    c3, s3 = np.cos(t3), np.sin(t3)
    R = Rx(t1) @ Ry(t2) @ Rx(np.pi) @ np.array([[c3, -s3, 0], [s3, c3, 0], [0, 0, 1.0]])
    J0 = np.stack([np.r_[np.zeros(3), ex], np.r_[np.zeros(3), a2], np.r_[np.zeros(3), u],
                   np.r_[u, np.zeros(3)]], 1)
    Z = np.zeros((3, 3))
    return np.block([[R.T, Z], [Z, R.T]]) @ J0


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


def scalar_gains(n, kp, ki, b):
    return b * np.eye(n), kp * np.eye(n), ki * np.eye(n)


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
    nu = np.asarray(pas.nu_curve(lambda s: pas.adm.force_admittance(s, J, M, B, Kp, Ki, S), jnp.asarray(OMEGA)))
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

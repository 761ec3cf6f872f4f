"""Oracle tests for the velocity and damping controllers (SPEC §3-5; paper §IV, §VI).

Kernels under test: ``admittance.velocity_admittance`` (16)/(18),
``damping_force_admittance`` (38) with ``P`` from (40)/(41) and (43)/(44),
``damping_velocity_admittance`` (47) with ``W`` from (48)/(50) and the naive
selection; their poles and Markov parameters; ``passivity.*_passivity``;
``closed_loop.*_state_matrix``; the sweep integration (``Plan._extra``, the
``[controller]`` keys).

Oracles, all written here:
- the paper's formulas evaluated literally in NumPy, with an explicit reduction
  ``R`` (n x 6, rows of I6), ``J̃ = R J`` and the paper's gain matrices
  ``𝒟 = D J J̃⁻¹`` (40), ``𝒟 = Rᵀ D̃`` (43), ``𝒟₋₁ = J̃ A Jᵀ`` (48), ``𝒟₋₁ = a R``;
- python-control state-space realizations built from the block diagrams
  (Figs. 2, 6, 8): plant (6) ``M q̈ + B q̇ = τ_c + Jᵀ u`` with ``u = -w_e``, output
  ``v = J q̇``, states ``q̇`` and the PI integrator ``z``;
- for the closed loops, the poles of ``control.feedback(Y, Z_e, sign=-1)`` with
  ``Z_e(s) = T(r)ᵀ (K_e/s + D_e) T(r)`` (state ξ ∈ R⁶, ξ' = T v). Structural zero
  eigenvalues of the interconnection (2n + 6 states):
    * velocity (A is 2n x 2n): ``ξ + J_c z`` is conserved (ż = -q̇, ξ' = J_c q̇),
      6 exact zeros, so char_cl(s) = s⁶ det(sI - A);
    * damping_force / damping_velocity (A is 3n x 3n): ξ' ∈ range(J_c), the 6 - n
      components of ξ off that range are conserved, char_cl(s) = s^(6-n) det(sI - A);
- closed forms derived here (docstrings) for the passivity boundaries of (38) and
  (47) with scalar gains, approached from both sides, and ``control.ispassive``.
"""

import functools

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import linear_sum_assignment

import control
import jax
import jax.numpy as jnp

import kdm_sweep
from kdm_sweep.physics import environment as cl
from kdm_sweep.io.config import ConfigError
from kdm_sweep.robots import MC2E
from kdm_sweep.controllers import Point
from kdm_sweep.engine.plan import Plan
from kdm_sweep.controllers import damping_force as dfc
from kdm_sweep.controllers import damping_velocity as dvc
from kdm_sweep.controllers import velocity as vc

from helpers import COMPONENTS, ROOT, T_np, env, reduction, rel_err, scalar_gains, sel, shrink, spd

SEED = 4652
IDENTITY = ",".join(COMPONENTS)
JOINTS3 = ("theta1", "theta2", "d4")
ROBOT3 = MC2E(active=JOINTS3, frozen=(("theta3", 0.0),))
L = 0.35
Q_PAPER = (0.2, -0.1, 0.08)
CONFIGS = [Q_PAPER, (-0.5, 0.4, 0.12), (0.6, 0.3, 0.03)]
LABELS = ["fx,fy,fz", "fz,mx,my", "fx,mx,mz", "fy,fz,my"]
OMEGA = np.logspace(-3, 4, 256)
# the kernels, jitted once (fixed shapes: n = 3, 256 frequencies), as the sweep runs them
velocity_admittance = jax.jit(vc.velocity_admittance)
damping_force_admittance = jax.jit(dfc.damping_force_admittance)
damping_velocity_admittance = jax.jit(dvc.damping_velocity_admittance)
velocity_state_matrix = jax.jit(vc.velocity_state_matrix)
damping_force_state_matrix = jax.jit(dfc.damping_force_state_matrix)
damping_velocity_state_matrix = jax.jit(dvc.damping_velocity_state_matrix)
velocity_passivity = jax.jit(vc.velocity_passivity)
damping_force_passivity = jax.jit(dfc.damping_force_passivity)
damping_velocity_passivity = jax.jit(dvc.damping_velocity_passivity)
S_POINTS = np.r_[1j * np.array([1e-2, 0.3, 7.0, 150.0, 3e3]), 0.4 + 2.0j, -0.05 + 11.0j]


# ------------------------------------------------------------------ setup helpers
@functools.lru_cache(maxsize=None)
def _mc2e_cached(q, point, frame):
    qj = jnp.asarray(q, dtype=float)
    J = np.asarray(ROBOT3.jacobian(qj, point, frame))
    M = np.asarray(ROBOT3.inertia(qj))
    u = np.asarray(ROBOT3.line_direction(qj))
    Rt = np.asarray(ROBOT3.tool_pose(qj)[1])
    return J, 0.5 * (M + M.T), u, Rt


def mc2e(q, point="tip", frame="base"):
    """J (6 x n), M (n x n) from kdm_sweep.robots.MC2E, θ3 frozen; u, tool axes R."""
    return tuple(x.copy() for x in _mc2e_cached(tuple(float(v) for v in q), point, frame))


def assumption1_ok(J, R):
    """Oracle check that the case is meaningful: J and R J well conditioned."""
    for X in (J, R @ J):
        sv = np.linalg.svd(X, compute_uv=False)
        assert sv[-1] / sv[0] > 1e-4


# ------------------------------------------------------------------ the paper's formulas, literally
def Yr(s, M, B):  # (11)
    return np.linalg.inv(s * M + B)


def Cq(s, Kp, Ki):  # (17), (19)
    return Kp + Ki / s


def Yqdot(s, M, B, Kp, Ki):  # (18)
    n = M.shape[0]
    Y = Yr(s, M, B)
    return np.linalg.inv(np.eye(n) + Y @ Cq(s, Kp, Ki)) @ Y


def Ytau(s, M, B, Kp, Ki):  # (20)
    return Yr(s, M, B) @ (np.eye(M.shape[0]) + Cq(s, Kp, Ki))


def Yv_paper(s, J, M, B, Kp, Ki):  # (16)
    return J @ Yqdot(s, M, B, Kp, Ki) @ J.T


def YD_paper(s, J, M, B, Kp, Ki, Dcal, R):  # (38)
    n = M.shape[0]
    Jt = R @ J
    Yt = Ytau(s, M, B, Kp, Ki)
    return J @ np.linalg.inv(np.eye(n) + Yt @ J.T @ Dcal @ Jt) @ Yt @ J.T


def YDm1_paper(s, J, M, B, Kp, Ki, Dm1, R):  # (47)
    Jt = R @ J
    return J @ Yqdot(s, M, B, Kp, Ki) @ (J.T + Cq(s, Kp, Ki) @ np.linalg.inv(Jt) @ Dm1)


def dcal_eq40(D, J, R):  # 𝒟 = D J J̃⁻¹
    return D @ J @ np.linalg.inv(R @ J)


def dcal_eq43(Dt, R):  # 𝒟 = Rᵀ D̃
    return R.T @ Dt


def dm1_eq48(A, J, R):  # 𝒟₋₁ = J̃ A Jᵀ
    return (R @ J) @ A @ J.T


def dm1_naive(a, R):  # 𝒟₋₁ = a R
    return a * R


# ------------------------------------------------------------------ realizations from Figs. 2, 6, 8
def _ss(M, Bq, Kdz, Bu, Bz, Cz, J):
    """M q̈ = -Bq q̇ + Kdz z + Bu u;  ż = -Cz q̇ + Bz u;  v = J q̇."""
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[-Mi @ Bq, Mi @ Kdz], [-Cz, np.zeros((n, n))]])
    Bm = np.vstack([Mi @ Bu, Bz])
    C = np.hstack([J, np.zeros((6, n))])
    return control.ss(A, Bm, C, np.zeros((6, 6)))


def ss_velocity(J, M, B, Kp, Ki, R):
    """Fig. 2, ṽ_d = 0: ε = J̃⁻¹(0 - R J q̇); τ_c = Kp ε + Ki z, ż = ε."""
    E = np.linalg.inv(R @ J) @ R @ J  # = I under Assumption 1, kept literal
    return _ss(M, B + Kp @ E, Ki, J.T, np.zeros((M.shape[0], 6)), E, J)


def ss_damping_force(J, M, B, Kp, Ki, Dcal, R):
    """Fig. 6, ṽ_r = 0: w_d = 𝒟(0 - R J q̇), τ_d = Jᵀ w_d, τ_e = Jᵀ w_e = -Jᵀ u;
    inner loop (19): τ_c = τ_d + Kp (τ_d - τ_e) + Ki z, ż = τ_d - τ_e."""
    n = M.shape[0]
    Pq = J.T @ Dcal @ R @ J  # τ_d = -Pq q̇
    Kq = np.eye(n) + Kp
    return _ss(M, B + Kq @ Pq, Ki, Kq @ J.T, J.T, Pq, J)


def ss_damping_velocity_W(J, M, B, Kp, Ki, W, E=None):
    """Fig. 8 with the joint-space gain W = J̃⁻¹ 𝒟₋₁: ε = W u - E q̇, τ_c = Kp ε + Ki z, ż = ε."""
    E = np.eye(M.shape[0]) if E is None else E
    return _ss(M, B + Kp @ E, Ki, J.T + Kp @ W, W, E, J)


def ss_damping_velocity(J, M, B, Kp, Ki, Dm1, R):
    """Fig. 8, ṽ_r = 0: ṽ_d = 𝒟₋₁ u, ε = J̃⁻¹(ṽ_d - R J q̇)."""
    Jt_inv = np.linalg.inv(R @ J)
    return ss_damping_velocity_W(J, M, B, Kp, Ki, Jt_inv @ Dm1, Jt_inv @ R @ J)


def ss_Ze(r, Ke, De):
    """ξ' = T v, w_e = Tᵀ K_e ξ + Tᵀ D_e T v."""
    T = T_np(r)
    return control.ss(np.zeros((6, 6)), T, T.T @ Ke, T.T @ De @ T)


def ispassive(sys):
    """control.ispassive; on a cvxopt ill-conditioning error retry with poles moved
    left by 1e-9 (as tests/test_passivity.py; margins here are >= 20 %)."""
    try:
        return control.ispassive(sys)
    except ValueError:
        return control.ispassive(control.ss(sys.A - 1e-9 * np.eye(sys.nstates), sys.B, sys.C, sys.D))


def match_spectra(a, b):
    assert a.size == b.size, (a.size, b.size)
    D = np.abs(a[:, None] - b[None, :])
    i, j = linear_sum_assignment(D)
    return D[i, j].max()


def nu_min(Yfun, omega):
    out = []
    for w in omega:
        lam = np.linalg.eigvalsh(Yfun(1j * w) + Yfun(1j * w).conj().T)
        out.append(lam[0] / np.max(np.abs(lam)))
    return min(out)


# ------------------------------------------------------------------ 1. admittances vs the paper's formulas
def _random_gains(rng, n):
    return spd(rng, n) + 5 * np.eye(n), spd(rng, n), spd(rng, n)  # B, Kp, Ki


@pytest.mark.parametrize("q", CONFIGS)
def test_velocity_admittance_against_eqs_16_18(q):
    rng = np.random.default_rng(SEED)
    J, M, _, _ = mc2e(q)
    for B, Kp, Ki in (_random_gains(rng, 3), scalar_gains(3)):
        for s in S_POINTS:
            got = np.asarray(velocity_admittance(s, J, M, B, Kp, Ki))
            assert rel_err(got, Yv_paper(s, J, M, B, Kp, Ki)) < 1e-11, s


@pytest.mark.parametrize("q", CONFIGS)
def test_velocity_hermitian_part_is_y_plus_yh_without_its_cancellation(q):
    """H = Y_v + Y_vᴴ of the paper's (16) where both are accurate (1e-2 … 1e3 rad/s), and
    PSD to rounding (of |H|, not of |Y|) far below the PI corner, where Y + Yᴴ is
    dominated by the rounding of the O(ω) imaginary part: ki = 2808, b = 7.98, kp = 0.772
    gave ν ~ -1e-9 at 1e-6 rad/s by Y + Yᴴ (issue 23)."""
    rng = np.random.default_rng(SEED + 3)
    J, M, _, _ = mc2e(q)
    for B, Kp, Ki in (_random_gains(rng, 3), (7.98 * np.eye(3), 0.772 * np.eye(3), 2808.0 * np.eye(3))):
        for w in (1e-2, 0.7, 31.0, 1e3):
            Y = Yv_paper(1j * w, J, M, B, Kp, Ki)
            ref = Y + Y.conj().T
            got = np.asarray(vc.velocity_hermitian(w, J, M, B, Kp, Ki))
            assert np.abs(got - ref).max() <= 1e-10 * np.abs(Y).max(), w
        for w in (1e-8, 1e-6, 1e-4):
            H = np.asarray(vc.velocity_hermitian(w, J, M, B, Kp, Ki))
            lam = np.linalg.eigvalsh(H)
            assert lam[0] >= -1e-13 * lam[-1] and lam[-1] > 0, w
            # the exact value to leading order: H ≈ 2 ω² J Ki⁻¹ (B + Kp) Ki⁻¹ Jᵀ
            lead = 2 * w**2 * J @ np.linalg.solve(Ki, (B + Kp) @ np.linalg.solve(Ki, J.T).real)
            assert np.abs(H - lead).max() <= 1e-3 * np.abs(lead).max(), w


@pytest.mark.parametrize("q", CONFIGS)
def test_damping_force_admittance_against_eq38(q):
    """(38) with 𝒟 = D J J̃⁻¹ (40) for several R (P = JᵀDJ does not depend on R), and
    𝒟 = Rᵀ D̃ (43) with D̃ = d̃ I."""
    rng = np.random.default_rng(SEED + 1)
    J, M, _, _ = mc2e(q)
    B, Kp, Ki = _random_gains(rng, 3)
    D = spd(rng, 6) * 30.0
    P40 = np.asarray(dfc.damping_matrix_eq40(J, D))
    np.testing.assert_allclose(P40, J.T @ D @ J, rtol=1e-13)
    for label in LABELS:
        R = reduction(label)
        assumption1_ok(J, R)
        Dc40 = dcal_eq40(D, J, R)
        # (41): Jᵀ 𝒟 J̃ = Jᵀ D J
        assert rel_err(P40, J.T @ Dc40 @ R @ J) < 1e-11
        dt = 70.0
        Dc43 = dcal_eq43(dt * np.eye(3), R)
        P43 = np.asarray(dfc.damping_matrix_eq43(J, sel(label), dt))
        assert rel_err(P43, J.T @ Dc43 @ R @ J) < 1e-12
        for s in S_POINTS:
            got = np.asarray(damping_force_admittance(s, J, M, B, Kp, Ki, P40))
            assert rel_err(got, YD_paper(s, J, M, B, Kp, Ki, Dc40, R)) < 1e-10, (label, s)
            got = np.asarray(damping_force_admittance(s, J, M, B, Kp, Ki, P43))
            assert rel_err(got, YD_paper(s, J, M, B, Kp, Ki, Dc43, R)) < 1e-10, (label, s)


def _sweep_text(kind, extra="", **axes):
    """sweeps/paper_mc2e.toml with another controller (and [controller] keys)."""
    text = (ROOT / "sweeps" / "paper_mc2e.toml").read_text()
    assert 'kind = "force"' in text
    text = text.replace('kind = "force"', f'kind = "{kind}"' + (f"\n{extra}" if extra else ""))
    return shrink(text, **axes)


@pytest.mark.parametrize("q", CONFIGS)
def test_damping_velocity_admittance_against_eq47(q):
    """(47) with 𝒟₋₁ = J̃ A Jᵀ (48) for A = a Kp⁻¹ (50) and a random rank-n A, and the
    naive 𝒟₋₁ = a R, whose W = J̃⁻¹ a R must equal the sweep's a·pinv(S J)."""
    rng = np.random.default_rng(SEED + 2)
    J, M, _, _ = mc2e(q)
    B, Kp, Ki = _random_gains(rng, 3)
    a = 0.3
    A_rand = rng.standard_normal((3, 3)) + 2 * np.eye(3)
    plan = Plan.from_text(_sweep_text("damping_velocity", f'inverse_damping = "selection"\na = {a}'))
    for label in LABELS:
        R = reduction(label)
        assumption1_ok(J, R)
        for A in (a * np.linalg.inv(Kp), A_rand):
            W = np.asarray(dvc.inverse_damping_eq48(J, A))
            Dm1 = dm1_eq48(A, J, R)
            assert rel_err(W, np.linalg.inv(R @ J) @ Dm1) < 1e-11
            for s in S_POINTS:
                got = np.asarray(damping_velocity_admittance(s, J, M, B, Kp, Ki, W))
                assert rel_err(got, YDm1_paper(s, J, M, B, Kp, Ki, Dm1, R)) < 1e-10, (label, s)
        Dm1 = dm1_naive(a, R)
        W_naive = a * np.linalg.pinv(sel(label) @ J)
        assert rel_err(W_naive, np.linalg.inv(R @ J) @ Dm1) < 1e-10
        W_plan = np.asarray(_derived(plan.cfg.controller, J, sel(label), Kp))
        assert rel_err(W_plan, W_naive) < 1e-10
        for s in S_POINTS:
            got = np.asarray(damping_velocity_admittance(s, J, M, B, Kp, Ki, W_plan))
            assert rel_err(got, YDm1_paper(s, J, M, B, Kp, Ki, Dm1, R)) < 1e-10, (label, s)


def _derived(ctrl, J, S, Kp):
    """The controller's P = Jᵀ𝒟J̃ (damping_force) or W = J̃⁻¹𝒟₋₁ (damping_velocity) at a point."""
    n = J.shape[1]
    p = Point(jnp.asarray(J), jnp.eye(n), jnp.asarray(Kp), jnp.eye(n), jnp.eye(n), jnp.asarray(S))
    if isinstance(ctrl, dfc.DampingForce):
        return ctrl.damping_matrix(p)
    return ctrl.inverse_damping_matrix(p)


def test_controller_derived_matrices_match_the_paper_choices():
    """(40) with D = diag(damper), (43) with d̃, (50) A = a Kp⁻¹, explicit A, from the sweep file."""
    J, _, _, _ = mc2e(Q_PAPER)
    Kp = np.diag([0.6, 0.6, 0.6])
    d = [10.0, 20.0, 30.0, 1.0, 2.0, 3.0]
    S = sel("fz,mx,my")
    cases = [
        (_sweep_text("damping_force", f"damper = {d}"), J.T @ np.diag(d) @ J),
        (_sweep_text("damping_force", 'dissipation = "eq43"\ndamper_reduced = 40.0'),
         J.T @ dcal_eq43(40.0 * np.eye(3), reduction("fz,mx,my")) @ reduction("fz,mx,my") @ J),
        (_sweep_text("damping_velocity", "a = 0.05"), 0.05 * np.linalg.inv(Kp) @ J.T),
        (_sweep_text("damping_velocity", "A = [[1.0, 0.2, 0.0], [0.0, 2.0, 0.0], [0.1, 0.0, 3.0]]"),
         np.array([[1.0, 0.2, 0.0], [0.0, 2.0, 0.0], [0.1, 0.0, 3.0]]) @ J.T),
    ]
    for text, ref in cases:
        got = np.asarray(_derived(kdm_sweep.parse_sweep(text).controller, J, S, Kp))
        assert rel_err(got, ref) < 1e-12


def test_realizations_reproduce_the_formulas():
    """The state-space oracles (used below) have the frequency response of (16), (38), (47)."""
    rng = np.random.default_rng(SEED + 3)
    J, M, _, _ = mc2e(CONFIGS[1])
    B, Kp, Ki = _random_gains(rng, 3)
    R = reduction("fz,mx,my")
    D, A = spd(rng, 6) * 30, rng.standard_normal((3, 3)) + 2 * np.eye(3)
    pairs = [
        (ss_velocity(J, M, B, Kp, Ki, R), lambda s: Yv_paper(s, J, M, B, Kp, Ki)),
        (ss_damping_force(J, M, B, Kp, Ki, dcal_eq40(D, J, R), R),
         lambda s: YD_paper(s, J, M, B, Kp, Ki, dcal_eq40(D, J, R), R)),
        (ss_damping_force(J, M, B, Kp, Ki, dcal_eq43(50 * np.eye(3), R), R),
         lambda s: YD_paper(s, J, M, B, Kp, Ki, dcal_eq43(50 * np.eye(3), R), R)),
        (ss_damping_velocity(J, M, B, Kp, Ki, dm1_eq48(A, J, R), R),
         lambda s: YDm1_paper(s, J, M, B, Kp, Ki, dm1_eq48(A, J, R), R)),
        (ss_damping_velocity(J, M, B, Kp, Ki, dm1_naive(0.1, R), R),
         lambda s: YDm1_paper(s, J, M, B, Kp, Ki, dm1_naive(0.1, R), R)),
    ]
    for sys, f in pairs:
        for s in S_POINTS:
            assert rel_err(sys(s), f(s)) < 1e-9


# ------------------------------------------------------------------ 2. poles, Markov parameters, residue at 0
def _pole_cases():
    rng = np.random.default_rng(SEED + 4)
    out = []
    for q in CONFIGS[:2]:
        J, M, _, _ = mc2e(q)
        for B, Kp, Ki in (_random_gains(rng, 3), scalar_gains(3)):
            out.append((J, M, B, Kp, Ki, spd(rng, 6) * 30, rng.standard_normal((3, 3)) + 2 * np.eye(3)))
    return out


@pytest.mark.parametrize("k", range(4))
def test_poles_against_realizations_and_characteristic_polynomials(k):
    J, M, B, Kp, Ki, D, A = _pole_cases()[k]
    R = reduction("fx,fy,fz")
    P40 = J.T @ D @ J
    P43 = 60.0 * J.T @ sel("fx,fy,fz") @ J
    W = A @ J.T
    checks = [
        (vc.velocity_poles(M, B, Kp, Ki), ss_velocity(J, M, B, Kp, Ki, R), B + Kp, Ki),
        (dfc.damping_force_poles(M, B, Kp, Ki, P40), ss_damping_force(J, M, B, Kp, Ki, dcal_eq40(D, J, R), R),
         B + (np.eye(3) + Kp) @ P40, Ki @ P40),
        (dfc.damping_force_poles(M, B, Kp, Ki, P43),
         ss_damping_force(J, M, B, Kp, Ki, dcal_eq43(60.0 * np.eye(3), R), R),
         B + (np.eye(3) + Kp) @ P43, Ki @ P43),
        (vc.velocity_poles(M, B, Kp, Ki), ss_damping_velocity_W(J, M, B, Kp, Ki, W), B + Kp, Ki),
    ]
    for poles, sys, C1, C0 in checks:
        p = np.asarray(poles)
        ref = np.linalg.eigvals(sys.A)
        assert p.size == ref.size == 6
        assert match_spectra(p, ref) < 1e-9 * max(1, np.max(np.abs(ref)))
        # none at s = 0, and each is a root of det(M s² + C1 s + C0) (the realization's
        # A is invertible iff C0 is, so this is the same polynomial, checked pointwise)
        assert np.min(np.abs(p)) > 1e-6
        for pk in p:
            sv = np.linalg.svd(M * pk**2 + C1 * pk + C0, compute_uv=False)
            assert sv[-1] / sv[0] < 1e-9
        # and the transfer function does blow up there: |Y(p + ε)| ~ |K|/ε
        f = lambda s: sys(s)  # noqa: E731
        # (the two best-separated poles: a diagonal M gives near-double poles)
        gaps = np.array([min(abs(pk), np.min(np.abs(np.delete(p, i) - pk))) for i, pk in enumerate(p)])
        for i in np.argsort(-gaps / np.abs(p))[:2]:
            pk, gap = p[i], gaps[i]
            e1, e2 = 1e-6 * gap, 1e-7 * gap
            n1, n2 = np.linalg.norm(f(pk + e1)) * e1, np.linalg.norm(f(pk + e2)) * e2
            assert abs(n2 / n1 - 1) < 1e-2


@pytest.mark.parametrize("k", range(4))
def test_markov_parameters_and_zero_residue_against_limits(k):
    """lim s Y(s) at s -> ∞ = the kernel's Markov parameter = C·B of the realization;
    lim s Y(s) at s -> 0 = 0 (no PI pole: the kernels pass a zero residue to Property 1)."""
    J, M, B, Kp, Ki, D, A = _pole_cases()[k]
    R = reduction("fz,mx,my")
    P = J.T @ D @ J
    Wr = A @ J.T
    Wn = 0.2 * np.linalg.inv(R @ J) @ R
    cases = [
        (vc.velocity_markov(J, M), ss_velocity(J, M, B, Kp, Ki, R), lambda s: Yv_paper(s, J, M, B, Kp, Ki)),
        (dfc.damping_force_markov(J, M, Kp), ss_damping_force(J, M, B, Kp, Ki, dcal_eq40(D, J, R), R),
         lambda s: YD_paper(s, J, M, B, Kp, Ki, dcal_eq40(D, J, R), R)),
        (dvc.damping_velocity_markov(J, M, Kp, Wr), ss_damping_velocity_W(J, M, B, Kp, Ki, Wr),
         lambda s: YDm1_paper(s, J, M, B, Kp, Ki, dm1_eq48(A, J, R), R)),
        (dvc.damping_velocity_markov(J, M, Kp, Wn), ss_damping_velocity_W(J, M, B, Kp, Ki, Wn),
         lambda s: YDm1_paper(s, J, M, B, Kp, Ki, dm1_naive(0.2, R), R)),
    ]
    assert np.all(np.linalg.eigvalsh(P) > 0)
    for markov, sys, f in cases:
        Kinf = np.asarray(markov)
        assert rel_err(Kinf, sys.C @ sys.B) < 1e-12
        for s in (1e10, 1j * 1e10):
            assert rel_err(Kinf, s * f(s)) < 1e-6
        scale = np.max(np.abs(f(1.0)))
        for s in (1e-8, 1j * 1e-8):
            assert np.max(np.abs(s * f(s))) < 1e-6 * scale
    # the damping_force Markov parameter does not depend on P
    assert rel_err(np.asarray(dfc.damping_force_markov(J, M, Kp)), J @ np.linalg.solve(M, (np.eye(3) + Kp) @ J.T)) < 1e-12


# ------------------------------------------------------------------ 3. closed loops vs feedback interconnection
CL_CASES = [
    # (q, label, contact (distance from tip), kt, kr, dt, dr)
    (Q_PAPER, "fx,fy,fz", 0.0, 1e3, 0.0, 0.0, 0.0),
    (Q_PAPER, "fx,fy,fz", L, 1e3, 0.0, 0.0, 0.0),
    (Q_PAPER, "fx,fy,fz", "fulcrum", 1e3, 0.5, 0.0, 0.0),
    (Q_PAPER, "fz,mx,my", 0.2, 1e4, 2.0, 20.0, 0.1),
    ((-0.5, 0.4, 0.12), "fx,mx,mz", 0.05, 2e3, 0.0, 5.0, 0.0),
    ((-0.5, 0.4, 0.12), "fy,fz,my", L, 1e3, 1.0, 3.0, 0.05),
    ((0.6, 0.3, 0.03), "fx,fy,fz", "fulcrum", 5e3, 0.0, 10.0, 0.0),
    ((0.6, 0.3, 0.03), "fz,mx,my", 0.3, 1e3, 0.3, 0.0, 0.2),
]
CONTROLLERS = ["velocity", "damping_force_eq40", "damping_force_eq43", "damping_velocity_eq50",
               "damping_velocity_eq48", "damping_velocity_naive"]


def controller_setup(ctrl, J, M, B, Kp, Ki, label):
    """(kernel state matrix as a function of (r, Ke, De), oracle realization, extra zeros)."""
    R, S = reduction(label), sel(label)
    n = M.shape[0]
    if ctrl == "velocity":
        A_of = lambda r, Ke, De: velocity_state_matrix(J, M, B, Kp, Ki, r, Ke, De)  # noqa: E731
        return A_of, ss_velocity(J, M, B, Kp, Ki, R), 6
    if ctrl.startswith("damping_force"):
        if ctrl.endswith("eq40"):
            D = np.diag([100.0, 80.0, 120.0, 2.0, 3.0, 1.0])
            P, Dcal = dfc.damping_matrix_eq40(J, D), dcal_eq40(D, J, R)
        else:
            P, Dcal = dfc.damping_matrix_eq43(J, S, 100.0), dcal_eq43(100.0 * np.eye(n), R)
        A_of = lambda r, Ke, De: damping_force_state_matrix(J, M, B, Kp, Ki, P, r, Ke, De)  # noqa: E731
        return A_of, ss_damping_force(J, M, B, Kp, Ki, Dcal, R), 6 - n
    if ctrl == "damping_velocity_eq50":
        Am = 0.01 * np.linalg.inv(Kp)
        W, Dm1 = dvc.inverse_damping_eq48(J, Am), dm1_eq48(Am, J, R)
    elif ctrl == "damping_velocity_eq48":
        Am = np.array([[0.02, 0.005, 0.0], [0.0, 0.01, 0.003], [0.001, 0.0, 0.04]])
        W, Dm1 = dvc.inverse_damping_eq48(J, Am), dm1_eq48(Am, J, R)
    else:
        W, Dm1 = 0.01 * np.linalg.pinv(S @ J), dm1_naive(0.01, R)
    A_of = lambda r, Ke, De: damping_velocity_state_matrix(J, M, B, Kp, Ki, W, r, Ke, De)  # noqa: E731
    return A_of, ss_damping_velocity(J, M, B, Kp, Ki, Dm1, R), 6 - n


def interconnection(Y, r, Ke, De):
    """u = -w_e = -Z_e v: negative feedback of Y with Z_e."""
    loop = control.feedback(Y, ss_Ze(r, Ke, De), sign=-1)
    return np.linalg.eigvals(loop.A)


def check_closed_loop(ctrl, J, M, B, Kp, Ki, label, r, Ke, De):
    A_of, Y, extra = controller_setup(ctrl, J, M, B, Kp, Ki, label)
    n = M.shape[0]
    A = np.asarray(A_of(r, Ke, De))
    assert A.shape == ((2 * n, 2 * n) if ctrl == "velocity" else (3 * n, 3 * n))
    lam = np.linalg.eigvals(A)
    lam_cl = interconnection(Y, r, Ke, De)
    assert lam_cl.size == lam.size + extra
    scale = max(1.0, np.max(np.abs(lam_cl)))
    err = match_spectra(np.r_[lam, np.zeros(extra)], lam_cl)
    # zero eigenvalues may be defective (Jordan blocks): allow O(sqrt(eps)) splitting
    assert err <= 1e-6 * scale, (ctrl, err, np.sort_complex(lam), np.sort_complex(lam_cl))
    # oracle abscissa: the interconnection without its structural zeros
    keep = np.argsort(np.abs(lam_cl))[extra:]
    return lam, lam_cl, lam_cl[keep].real.max()


@pytest.mark.parametrize("ctrl", CONTROLLERS)
@pytest.mark.parametrize("case", CL_CASES, ids=lambda c: f"{c[1]}-c{c[2]}-k{c[3]:g}-kr{c[4]:g}-d{c[5]:g}")
def test_state_matrix_eigs_match_feedback_interconnection(ctrl, case):
    q, label, c, kt, kr, dt, dr = case
    rng = np.random.default_rng(SEED + 5)
    J, M, u, _ = mc2e(q)
    if c == "fulcrum":
        c = q[2]
    B, Kp, Ki = (scalar_gains(3) if kr == 0.0 else _random_gains(rng, 3))
    r = -c * u  # contact p(c) = P - c u, expression point P (tip), base axes
    check_closed_loop(ctrl, J, M, B, Kp, Ki, label, r, env(kt, kr), env(dt, dr))


@pytest.mark.parametrize("ctrl", CONTROLLERS)
def test_state_matrix_eigs_match_interconnection_at_fulcrum_in_tool_axes(ctrl):
    """Another expression point and frame: J at the fulcrum in tool axes, r in tool axes."""
    q = (0.4, -0.3, 0.1)
    J, M, u, Rt = mc2e(q, "fulcrum", "tool")
    B, Kp, Ki = scalar_gains(3, kp=0.8, ki=2.0, b=40.0)
    for c in (0.0, 0.25):  # contact: distance from the tip; the fulcrum is at O = P - d4 u
        r = Rt.T @ ((q[2] - c) * u)
        check_closed_loop(ctrl, J, M, B, Kp, Ki, "fz,mx,my", r, env(2e3, 0.5), env(4.0, 0.0))


# ------------------------------------------------------------------ 4. passivity verdicts
def _verdict(ctrl, J, M, B, Kp, Ki, extra):
    om = jnp.asarray(OMEGA)
    if ctrl == "velocity":
        return velocity_passivity(J, M, B, Kp, Ki, om)
    if ctrl == "damping_force":
        return damping_force_passivity(J, M, B, Kp, Ki, extra, om)
    return damping_velocity_passivity(J, M, B, Kp, Ki, extra, om)


@pytest.mark.parametrize("q", CONFIGS)
def test_velocity_control_is_passive_for_any_spd_gains(q):
    """Prop. 1: Y_v passive for any SPD Kp, Ki (and SPD B, M), full matrices included."""
    rng = np.random.default_rng(SEED + 6)
    J, M, _, _ = mc2e(q)
    for k in range(3):
        B, Kp, Ki = (spd(rng, 3, 0.05), spd(rng, 3, 0.05), 50 * spd(rng, 3, 0.05)) if k else scalar_gains(3)
        Mk = M if k < 2 else spd(rng, 3)
        idx, _, ok = _verdict("velocity", J, Mk, B, Kp, Ki, None)
        assert bool(ok) and float(idx) >= -1e-9
        ref = nu_min(lambda s: Yv_paper(s, J, Mk, B, Kp, Ki), OMEGA)
        assert abs(float(idx) - ref) < 1e-10
        if k == 1:
            assert ispassive(ss_velocity(J, Mk, B, Kp, Ki, reduction("fx,fy,fz")))


def _ki_boundary_df(M, P, kp, b):
    """Passivity boundary of (38) with B = b I, Kp = kp I, Ki = ki I (derived here).

    Y_D = J (Z + P)⁻¹ Jᵀ with Z = Y_τ⁻¹ = s(Ms + B)/(k's + ki), k' = 1 + kp. At s = jω
    the Hermitian part of Z + P is P + ω²/(ki² + ω²k'²) · (k'B - ki M) (the rest is j×real
    symmetric), increasing to P + (k'B - ki M)/k'² as ω -> ∞. With P ≻ 0 it is PSD for
    all ω iff k'²P + k'b I - ki M ⪰ 0, i.e. ki <= λ_min(k'²P + k'b I, M) (generalized).
    (24) (b k'/ki >= σ_max(M)) is the special case P = 0: Prop. 4 is sufficient only.
    """
    kq = 1 + kp
    return sla.eigh(kq**2 * P + kq * b * np.eye(M.shape[0]), M, eigvals_only=True)[0]


@pytest.mark.parametrize("q", CONFIGS)
def test_damping_force_passive_under_prop4(q):
    """(40) with D SPD and (43) with d̃ > 0 (all selections with J̃ regular), with (24)."""
    rng = np.random.default_rng(SEED + 7)
    J, M, _, _ = mc2e(q)
    B, Kp, Ki = scalar_gains(3)
    sig = np.linalg.svd(M, compute_uv=False)[0]
    assert 50 * 1.6 / 1.0 - sig > 0  # (24)
    R3 = reduction("fx,fy,fz")
    D_spd = 20 * spd(rng, 6)
    Ps = [("eq40 diag", dfc.damping_matrix_eq40(J, np.diag([100.0] * 6)), dcal_eq40(np.diag([100.0] * 6), J, R3), R3),
          ("eq40 SPD", dfc.damping_matrix_eq40(J, D_spd), dcal_eq40(D_spd, J, R3), R3)]
    Ps += [(f"eq43 {lab}", dfc.damping_matrix_eq43(J, sel(lab), 100.0), dcal_eq43(100.0 * np.eye(3), reduction(lab)),
            reduction(lab)) for lab in LABELS]
    for name, P, Dcal, R in Ps:
        P = np.asarray(P)
        assert np.linalg.eigvalsh(0.5 * (P + P.T))[0] > 0  # Prop. 4, 2)
        idx, _, ok = _verdict("damping_force", J, M, B, Kp, Ki, P)
        assert bool(ok), name
        ref = nu_min(lambda s: YD_paper(s, J, M, B, Kp, Ki, Dcal, R), OMEGA)
        assert ref >= -1e-9 and abs(float(idx) - ref) < 1e-8, name
    # a sample against python-control, with the literal 𝒟
    R = reduction("fz,mx,my")
    assert ispassive(ss_damping_force(J, M, B, Kp, Ki, dcal_eq40(np.diag([100.0] * 6), J, R), R))
    assert ispassive(ss_damping_force(J, M, B, Kp, Ki, dcal_eq43(100.0 * np.eye(3), R), R))


@pytest.mark.parametrize("dissipation", ["eq40", "eq43"])
@pytest.mark.parametrize("side", [1.25, 0.8])
def test_damping_force_passivity_boundary_both_sides(dissipation, side):
    """ki = (boundary of _ki_boundary_df) / side: passive for side > 1, not for side < 1.
    The boundary is above (24)'s b k'/σ_max(M): side = 1.25 also shows passivity where (24)
    fails (Prop. 4 is sufficient, not necessary)."""
    J, M, _, _ = mc2e(CONFIGS[1])
    kp, b = 0.6, 50.0
    label = "fx,fy,fz"
    R = reduction(label)
    if dissipation == "eq40":
        D = np.diag([200.0, 200.0, 200.0, 5.0, 5.0, 5.0])
        P, Dcal = np.asarray(dfc.damping_matrix_eq40(J, D)), dcal_eq40(D, J, R)
    else:
        P, Dcal = np.asarray(dfc.damping_matrix_eq43(J, sel(label), 300.0)), dcal_eq43(300.0 * np.eye(3), R)
    ki_star = _ki_boundary_df(M, P, kp, b)
    ki = ki_star / side
    ki_24 = b * (1 + kp) / np.linalg.svd(M, compute_uv=False)[0]
    assert ki > 1.05 * ki_24  # (24) fails in both cases
    B, Kp, Ki = scalar_gains(3, kp, ki, b)
    expected = side > 1
    ref = nu_min(lambda s: YD_paper(s, J, M, B, Kp, Ki, Dcal, R), OMEGA)
    assert (ref >= -1e-9) == expected
    idx, _, ok = _verdict("damping_force", J, M, B, Kp, Ki, P)
    assert abs(float(idx) - ref) < 1e-8
    assert bool(ok) == expected
    assert ispassive(ss_damping_force(J, M, B, Kp, Ki, Dcal, R)) == expected


def test_damping_force_with_a_non_dissipative_damper_is_not_passive():
    """D = -d I: P ≺ 0, Ki P ≺ 0 puts a pole in the right half plane."""
    J, M, _, _ = mc2e(Q_PAPER)
    B, Kp, Ki = scalar_gains(3)
    D = -50.0 * np.eye(6)
    P = np.asarray(dfc.damping_matrix_eq40(J, D))
    poles = np.asarray(dfc.damping_force_poles(M, B, Kp, Ki, P))
    assert poles.real.max() > 1e-6
    _, _, ok = _verdict("damping_force", J, M, B, Kp, Ki, P)
    assert not bool(ok)
    R = reduction("fx,fy,fz")
    assert not ispassive(ss_damping_force(J, M, B, Kp, Ki, dcal_eq40(D, J, R), R))


def _ki_boundary_dv(M, a, kp, b):
    """Passivity boundary of (47) with (50) and scalar gains (derived here).

    W = a Kp⁻¹ Jᵀ gives Y = J G(s) Jᵀ, G = (αs + β)(Ms² + b's + ki)⁻¹, α = 1 + a,
    β = a ki/kp, b' = b + kp. At s = jω the Hermitian part of G⁻¹ is
    [β ki + ω²(α b' - β M)] / |β + jαω|², PSD for all ω iff α b' >= β λ_max(M), i.e.
    ki <= (1 + a)(b + kp) kp / (a λ_max(M)). (The paper's text after (50) says any
    positive diagonal gains; this bound says otherwise for large ki·a.)
    """
    return (1 + a) * (b + kp) * kp / (a * np.linalg.eigvalsh(M)[-1])


@pytest.mark.parametrize("side", [1.25, 0.8])
@pytest.mark.parametrize("general_A", [False, True])
def test_damping_velocity_eq48_passivity(side, general_A):
    """(48)/(50) passive on the safe side of the boundary, not passive on the other."""
    rng = np.random.default_rng(SEED + 8)
    J, M, _, _ = mc2e(Q_PAPER)
    if general_A:  # a non-diagonal M and a = 1
        M = M + 0.3 * spd(rng, 3)
    a, kp, b = (1.0 if general_A else 0.01), 0.6, 50.0
    ki = _ki_boundary_dv(M, a, kp, b) / side
    B, Kp, Ki = scalar_gains(3, kp, ki, b)
    Am = a * np.linalg.inv(Kp)  # (50): Kp A = a I
    W = np.asarray(dvc.inverse_damping_eq48(J, Am))
    R = reduction("fz,mx,my")
    expected = side > 1
    ref = nu_min(lambda s: YDm1_paper(s, J, M, B, Kp, Ki, dm1_eq48(Am, J, R), R), OMEGA)
    assert (ref >= -1e-9) == expected
    idx, _, ok = _verdict("damping_velocity", J, M, B, Kp, Ki, W)
    assert abs(float(idx) - ref) < 1e-8
    assert bool(ok) == expected
    assert ispassive(ss_damping_velocity(J, M, B, Kp, Ki, dm1_eq48(Am, J, R), R)) == expected


@pytest.mark.parametrize("q", CONFIGS)
def test_damping_velocity_paper_gains_passive_and_naive_selection_not(q):
    """Prop. 5: paper gains with (50) (a = 0.01, the sweep default) passive; the naive
    𝒟₋₁ = a R (S ≠ I, C1 false) not passive."""
    J, M, _, _ = mc2e(q)
    B, Kp, Ki = scalar_gains(3)
    W = np.asarray(dvc.inverse_damping_eq48(J, 0.01 * np.linalg.inv(Kp)))
    _, _, ok = _verdict("damping_velocity", J, M, B, Kp, Ki, W)
    assert bool(ok)
    for i, label in enumerate(LABELS):
        R, S = reduction(label), sel(label)
        assert np.max(np.abs(S @ J - J)) > 1e-3  # C1 fails
        Wn = 0.01 * np.linalg.pinv(S @ J)
        _, _, ok = _verdict("damping_velocity", J, M, B, Kp, Ki, Wn)
        assert not bool(ok), label
        # oracle: the first Markov parameter J M⁻¹ (Jᵀ + Kp W) is not symmetric (ω -> ∞ of
        # Property 1 (3)), independently of the grid
        K = J @ np.linalg.solve(M, J.T + Kp @ np.linalg.inv(R @ J) @ dm1_naive(0.01, R))
        assert np.max(np.abs(K - K.T)) > 1e-6 * np.max(np.abs(K))
        if i < 2 and q == Q_PAPER:
            assert not ispassive(ss_damping_velocity(J, M, B, Kp, Ki, dm1_naive(0.01, R), R))


# ------------------------------------------------------------------ 5. the expected physics (§VII setting)
def _alpha(ctrl, label, contact):
    J, M, u, _ = mc2e(Q_PAPER)
    B, Kp, Ki = scalar_gains(3)
    A_of, _, _ = controller_setup(ctrl, J, M, B, Kp, Ki, label)
    r, Ke, De = -contact * u, env(1e3, 0.0), env(0.0, 0.0)
    lam, _, alpha_ref = check_closed_loop(ctrl, J, M, B, Kp, Ki, label, r, Ke, De)
    alpha, lmax = cl.spectral_abscissa(jnp.asarray(A_of(r, Ke, De)))
    assert abs(float(alpha) - alpha_ref) < 1e-8 * max(1, abs(alpha_ref))
    return alpha_ref, int(cl.stability_class(alpha, lmax))


@pytest.mark.parametrize("ctrl", ["velocity", "damping_force_eq40"])
@pytest.mark.parametrize("contact", [0.0, L])
def test_passive_controllers_stable_with_point_clamp_at_tip_and_handle(ctrl, contact):
    for label in ("fx,fy,fz", "fz,mx,my"):
        alpha, k = _alpha(ctrl, label, contact)
        assert alpha < -1e-3 and k == cl.STABLE, (ctrl, label, contact, alpha)


def test_damping_velocity_eq50_stable_and_naive_unstable_at_handle():
    alpha, k = _alpha("damping_velocity_eq50", "fx,fy,fz", L)
    assert alpha < -1e-3 and k == cl.STABLE
    alpha, k = _alpha("damping_velocity_naive", "fx,fy,fz", L)
    assert alpha > 1e-3 and k == cl.UNSTABLE, alpha


# ------------------------------------------------------------------ 6. end to end, and config errors
SWEEP_AXES = dict(theta1="[0.2, -0.3]", theta2="[-0.1]", d4="[0.08]", contact="[0.0, 0.35]",
                  omega='{ start = 1e-3, stop = 1e4, num = 32, spacing = "log" }')


def _oracle_for_point(ctrl, q, label, contact):
    """(passive, stability class) from the oracles above, for the sweep's point."""
    J, M, u, _ = mc2e(q)
    B, Kp, Ki = scalar_gains(3)
    R, S = reduction(label), sel(label)
    identity = label == IDENTITY
    if ctrl == "velocity":
        Y = ss_velocity(J, M, B, Kp, Ki, reduction("fx,fy,fz"))  # the selection cancels (15)
    elif ctrl == "damping_force_eq40":
        Y = ss_damping_force(J, M, B, Kp, Ki, 100.0 * J @ np.linalg.pinv(J), np.eye(6)) if identity else \
            ss_damping_force(J, M, B, Kp, Ki, dcal_eq40(100.0 * np.eye(6), J, R), R)
    elif ctrl == "damping_force_eq43":
        Y = ss_damping_force(J, M, B, Kp, Ki, 100.0 * np.eye(6), np.eye(6)) if identity else \
            ss_damping_force(J, M, B, Kp, Ki, dcal_eq43(100.0 * np.eye(3), R), R)
    elif ctrl == "damping_velocity_eq50":
        Y = ss_damping_velocity_W(J, M, B, Kp, Ki, 0.01 / 0.6 * J.T)
    else:
        Y = ss_damping_velocity_W(J, M, B, Kp, Ki, 0.01 * np.linalg.pinv(S @ J))
    passive = ispassive(Y)
    lam = interconnection(Y, -contact * u, env(1e3, 0.0), env(0.0, 0.0))
    extra = 6 if ctrl == "velocity" else 3
    alpha = lam[np.argsort(np.abs(lam))[extra:]].real.max()
    assert abs(alpha) > 1e-6  # no marginal point in this tiny sweep
    return passive, (cl.STABLE if alpha < 0 else cl.UNSTABLE)


SWEEP_KINDS = [
    ("velocity", "velocity", ""),
    ("damping_force_eq40", "damping_force", ""),
    ("damping_velocity_naive", "damping_velocity", 'inverse_damping = "selection"'),
    pytest.param("damping_force_eq43", "damping_force", 'dissipation = "eq43"', marks=pytest.mark.slow),
    pytest.param("damping_velocity_eq50", "damping_velocity", "", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("ctrl,kind,extra", SWEEP_KINDS)
def test_run_sweep_end_to_end(ctrl, kind, extra):
    text = _sweep_text(kind, extra, **SWEEP_AXES)
    res = kdm_sweep.run_sweep(kdm_sweep.parse_sweep(text), progress=False)
    assert res.attrs["controller"] == kind
    labels = list(res.coords["selection"][0])
    assert labels == ["fx,fy,fz", IDENTITY]
    th1 = list(res.coords["theta1"][0])
    contacts = list(res.coords["contact"][0])
    pv, sv = res.variables["passive"], res.variables["stability_class"]
    assert pv.dims == ("theta1", "theta2", "d4", "kp", "ki", "b", "selection")
    assert sv.dims == pv.dims + ("contact", "stiffness")
    P = pv.data[:, 0, 0, 0, 0, 0, :]  # (theta1, selection)
    C = sv.data[:, 0, 0, 0, 0, 0, :, :, 0]  # (theta1, selection, contact)
    for i, t1 in enumerate(th1):
        q = (t1, -0.1, 0.08)
        for j, label in enumerate(labels):
            for k, c in enumerate(contacts):
                passive, cls = _oracle_for_point(ctrl, q, label, c)
                assert int(P[i, j]) == int(passive), (ctrl, q, label)
                assert int(C[i, j, k]) == cls, (ctrl, q, label, c)
    # items 4-5: the expected physics
    fx = labels.index("fx,fy,fz")
    h = contacts.index(0.35)
    if ctrl == "damping_velocity_naive":
        assert np.all(P[:, fx] == 0)
        assert C[th1.index(0.2), fx, h] == cl.UNSTABLE  # item 5's configuration
        assert np.all(C[:, fx, h] == cl.UNSTABLE) and np.all(C[:, :, contacts.index(0.0)] == cl.STABLE)
    else:
        assert np.all(P == 1)
        assert np.all(C == cl.STABLE)


def _config_error(text):
    with pytest.raises(ConfigError) as e:
        kdm_sweep.parse_sweep(text)
    return e.value


@pytest.mark.parametrize("kind,extra,path", [
    ("damping_force", "damper = -1.0", "controller.damper"),
    ("damping_force", "damper = [1.0, 2.0, 3.0]", "controller.damper"),
    ("damping_force", 'dissipation = "eq41"', "controller.dissipation"),
    ("damping_force", "damper_reduced = 0.0", "controller.damper_reduced"),
    ("damping_force", "a = 0.1", "controller.a"),
    ("damping_velocity", 'inverse_damping = "eq47"', "controller.inverse_damping"),
    ("damping_velocity", "a = -0.1", "controller.a"),
    ("damping_velocity", "damper = 10.0", "controller.damper"),
    ("damping_velocity", 'inverse_damping = "selection"\nA = [[1.0,0,0],[0,1.0,0],[0,0,1.0]]', "controller.A"),
    ("damping_velocity", "A = [[1.0,0,0],[0,1.0,0],[0,0,0.0]]", "controller.A"),
    ("force", "a = 0.1", "controller.a"),
    ("velocity", 'dissipation = "eq40"', "controller.dissipation"),
])
def test_controller_config_errors_name_the_key(kind, extra, path):
    e = _config_error(_sweep_text(kind, extra))
    assert e.path == path, str(e)
    assert str(e).startswith(path), str(e)


def test_controller_defaults_parse():
    cfg = kdm_sweep.parse_sweep(_sweep_text("damping_force"))
    c = cfg.controller
    assert c.dissipation == "eq40"
    np.testing.assert_array_equal(c.damper, np.full(6, 100.0))
    cfg = kdm_sweep.parse_sweep(_sweep_text("damping_velocity"))
    c = cfg.controller
    assert c.inverse_damping == "eq48" and c.a == 0.01 and c.A is None
    assert kdm_sweep.parse_sweep(_sweep_text("velocity")).controller == vc.Velocity()

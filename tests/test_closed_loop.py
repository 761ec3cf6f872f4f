"""Oracle tests for kdm_sweep/closed_loop.py (SPEC §5).

Oracles:
- the poles of the feedback interconnection, built here with python-control, of
  the force-controlled robot's admittance Y_w(s) (state space from the plant (6)
  and the PI law; input -w_e, output the twist v at the expression point) with
  the environment impedance at the expression point Z_e(s) = T(r)^T (K_e/s + D_e) T(r)
  (state space: ξ' = T(r) v, w_e = T(r)^T K_e ξ + T(r)^T D_e T(r) v).
  The interconnection has 2n + 6 states against the 3n of A: the spring state ξ
  lives in R^6 while only its n-dimensional part ξ = J_c Δq is excited; the
  6 - n others have ξ' = 0. So char_cl(s) = s^(6-n) · det(sI - A).
- the one_dof robot with selection fx, in closed form (derived below from SPEC §5).
"""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

import control
import jax
import jax.numpy as jnp

from kdm_sweep.physics import environment as cl
from kdm_sweep.controllers import force as fc

from helpers import T_np, env, mc2e_J, mc2e_tool_R, mc2e_u, scalar_gains, sel, spd

SEED = 2010

state_matrix = jax.jit(fc.force_state_matrix)


def mc2e(t1, t2, t3, d4, joints=("theta1", "theta2", "d4")):
    """Closed-form MC2E tip Jacobian (base axes), instrument axis u, tool rotation."""
    return mc2e_J((t1, t2, t3, d4), active=joints), mc2e_u(t1, t2), mc2e_tool_R(t1, t2, t3)


def ss_Yw(J, M, B, Kp, Ki, S):
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[-Mi @ B, Mi @ Ki], [np.zeros((n, n)), np.zeros((n, n))]])
    Bm = np.vstack([Mi @ (J.T + Kp @ J.T @ S), J.T @ S])
    C = np.hstack([J, np.zeros((6, n))])
    return control.ss(A, Bm, C, np.zeros((6, 6)))


def ss_Ze(r, Ke, De):
    T = T_np(r)
    return control.ss(np.zeros((6, 6)), T, T.T @ Ke, T.T @ De @ T)


def interconnection_poles(J, M, B, Kp, Ki, S, r, Ke, De):
    # u = -w_e = -Z_e(s) v: negative feedback of Y_w with Z_e
    loop = control.feedback(ss_Yw(J, M, B, Kp, Ki, S), ss_Ze(r, Ke, De), sign=-1)
    return np.linalg.eigvals(loop.A)


def match_spectra(a, b):
    """Max distance of the best one-to-one matching of two eigenvalue multisets."""
    assert a.size == b.size
    D = np.abs(a[:, None] - b[None, :])
    i, j = linear_sum_assignment(D)
    return D[i, j].max()


def check_against_interconnection(J, M, B, Kp, Ki, S, r, Ke, De):
    n = M.shape[0]
    A = np.asarray(state_matrix(J, M, B, Kp, Ki, S, r, Ke, De))
    assert A.shape == (3 * n, 3 * n)
    lam = np.linalg.eigvals(A)
    lam_cl = interconnection_poles(J, M, B, Kp, Ki, S, r, Ke, De)
    scale = max(1.0, np.max(np.abs(lam_cl)))
    err = match_spectra(np.r_[lam, np.zeros(6 - n)], lam_cl)
    # zero eigenvalues may be defective (Jordan blocks): allow O(sqrt(eps)) splitting
    assert err <= 1e-6 * scale, (err, np.sort_complex(lam), np.sort_complex(lam_cl))
    return lam, lam_cl


# ------------------------------------------------------------------ vs python-control
MC2E_CASES = [
    # (label, q, joints, contact, kt, kr, dt, dr)
    ("fx,fy,fz", (0.3, -0.2, 0.0, 0.08), ("theta1", "theta2", "d4"), 0.0, 1e3, 0.0, 0.0, 0.0),
    ("fx,fy,fz", (0.3, -0.2, 0.0, 0.08), ("theta1", "theta2", "d4"), 0.35, 1e3, 0.0, 0.0, 0.0),
    ("fx,fy,fz", (0.3, -0.2, 0.0, 0.08), ("theta1", "theta2", "d4"), 0.08, 1e4, 0.0, 0.0, 0.0),
    ("fz,mx,my", (-0.5, 0.4, 0.0, 0.12), ("theta1", "theta2", "d4"), 0.2, 1e4, 2.0, 5.0, 0.1),
    ("fx,fy,fz,mx,my,mz", (0.3, -0.2, 0.0, 0.08), ("theta1", "theta2", "d4"), 0.35, 1e3, 0.0, 0.0, 0.0),
    ("fx,fy,fz,mx,my,mz", (0.6, 0.6, 0.0, 0.03), ("theta1", "theta2", "d4"), 0.1, 1e4, 1.0, 20.0, 0.5),
    ("fz,mx,my,mz", (0.2, -0.4, 0.7, 0.1), ("theta1", "theta2", "theta3", "d4"), 0.3, 1e3, 0.5, 0.0, 0.0),
    ("fx,fy,fz,mx,my,mz", (0.2, -0.4, 0.7, 0.1), ("theta1", "theta2", "theta3", "d4"), 0.05, 1e3, 3.0, 10.0, 0.2),
]


@pytest.mark.parametrize("case", MC2E_CASES, ids=lambda c: f"{c[0]}-n{len(c[2])}-c{c[3]}-k{c[4]:g}")
def test_state_matrix_eigs_match_feedback_interconnection(case):
    label, q, joints, c, kt, kr, dt, dr = case
    rng = np.random.default_rng(SEED)
    n = len(joints)
    J, u, _ = mc2e(*q, joints=joints)
    M = spd(rng, n) + np.eye(n)
    B, Kp, Ki = scalar_gains(n)
    r = -c * u  # contact p(c) = P - c u, expression point P
    check_against_interconnection(J, M, B, Kp, Ki, sel(label), r, env(kt, kr), env(dt, dr))


def test_state_matrix_eigs_match_interconnection_with_matrix_gains_and_tool_axes():
    rng = np.random.default_rng(SEED + 1)
    q = (0.4, 0.1, -0.3, 0.09)
    J, u, R = mc2e(*q)
    Z = np.zeros((3, 3))
    J_tool = np.block([[R.T, Z], [Z, R.T]]) @ J
    r_tool = R.T @ (-0.25 * u)  # the offset in the Jacobian's axes
    M, B, Kp, Ki = spd(rng, 3) + np.eye(3), 40 * np.eye(3) + spd(rng, 3), spd(rng, 3), spd(rng, 3)
    for label in ("fx,fy,fz", "fx,fy,fz,mx,my,mz", "fy,mx,mz"):
        lam, _ = check_against_interconnection(J_tool, M, B, Kp, Ki, sel(label), r_tool, env(2e3, 1.0), env(3.0, 0.0))
        # the eigenvalues are frame independent: same spectrum from base-axes J and r
        lam_base = np.linalg.eigvals(np.asarray(state_matrix(J, M, B, Kp, Ki, sel(label), -0.25 * u, env(2e3, 1.0), env(3.0, 0.0))))
        if label == "fx,fy,fz,mx,my,mz":  # S = I is frame invariant; a selection is not
            assert match_spectra(lam, lam_base) <= 1e-8 * max(1, np.max(np.abs(lam)))


def test_spectral_abscissa_against_numpy():
    rng = np.random.default_rng(SEED + 2)
    for _ in range(5):
        A = rng.standard_normal((9, 9))
        alpha, lam_max = cl.spectral_abscissa(jnp.asarray(A))
        lam = np.linalg.eigvals(A)
        assert abs(float(alpha) - lam.real.max()) < 1e-12
        assert abs(float(lam_max) - np.abs(lam).max()) < 1e-12


def test_environment_matrix():
    np.testing.assert_array_equal(np.asarray(cl.environment_matrix(1e3, 2.0)), env(1e3, 2.0))


# ------------------------------------------------------------------ paper's experiments (§VII)
def _exp_class(label, contact):
    """Class from python-control's interconnection poles (structural zeros removed)."""
    J, u, _ = mc2e(0.3, -0.2, 0.0, 0.08)
    M = np.diag([1.0, 1.0, 3.0])
    B, Kp, Ki = scalar_gains(3)
    S, r, Ke, De = sel(label), -contact * u, env(1e3, 0.0), env(0.0, 0.0)
    lam, lam_cl = check_against_interconnection(J, M, B, Kp, Ki, S, r, Ke, De)
    # oracle abscissa: drop the 6 - n eigenvalues closest to 0 of the interconnection
    keep = np.argsort(np.abs(lam_cl))[6 - 3:]
    alpha_ref = lam_cl[keep].real.max()
    A = state_matrix(J, M, B, Kp, Ki, S, r, Ke, De)
    alpha, lmax = cl.spectral_abscissa(A)
    return alpha_ref, float(alpha), int(cl.stability_class(alpha, lmax))


def test_paper_experiments_stability():
    L = 0.35
    a1, k1, c1 = _exp_class("fx,fy,fz", 0.0)  # Exp. 1: clamp at the tip P
    a2, k2, c2 = _exp_class("fx,fy,fz", L)  # Exp. 2: clamp at the handle H
    a3p, _, c3p = _exp_class("fx,fy,fz,mx,my,mz", 0.0)  # Exp. 3: S = I
    a3h, _, c3h = _exp_class("fx,fy,fz,mx,my,mz", L)
    assert a1 < -1e-3 and c1 == cl.STABLE
    assert a2 > 1e-3 and c2 == cl.UNSTABLE
    assert a3p < -1e-3 and c3p == cl.STABLE
    assert a3h < -1e-3 and c3h == cl.STABLE
    assert abs(k1 - a1) < 1e-8 * max(1, abs(a1)) and abs(k2 - a2) < 1e-8 * max(1, abs(a2))


# ------------------------------------------------------------------ one_dof, closed form
def one_dof_char_poly(M, B, Kp, Ki, k, ls, c, th):
    """SPEC §5 for Fig. 1's robot with S = fx, derived by hand:

    J at O_s = [l_s d'; e_z], d' = (-cos θ, -sin θ, 0); r = (c - l_s) d, so
    J_c = T(r) J = [c d'; e_z] and G_a = k c². The sensor force is w_e[:3] = k c d' Δθ,
    so with S = fx, G_m = (J^T S)(T^T K_e J_c) = (-l_s cos θ)(-k c cos θ) = g,
    g = k l_s c cos²θ. With x = [Δθ, θ̇, z]: det(sI - A)·M =
    M s³ + B s² + (k c² + Kp g) s + Ki g.
    """
    g = k * ls * c * np.cos(th) ** 2
    return np.array([M, B, k * c**2 + Kp * g, Ki * g]) / M, g


def one_dof_setup(c, th, ls=0.3):
    d = np.array([-np.sin(th), np.cos(th), 0.0])
    J = np.array([[-ls * np.cos(th)], [-ls * np.sin(th)], [0.0], [0.0], [0.0], [1.0]])
    r = (c - ls) * d
    return J, r


@pytest.mark.parametrize("th", [0.0, 0.4, -1.0])
@pytest.mark.parametrize("c", [-0.3, -0.01, 0.01, 0.15, 0.5])
def test_one_dof_fx_characteristic_polynomial(c, th):
    M, B, Kp, Ki, k, ls = 2.0, 50.0, 0.6, 1.0, 1e3, 0.3
    J, r = one_dof_setup(c, th, ls)
    A = np.asarray(state_matrix(J, np.array([[M]]), np.array([[B]]), np.array([[Kp]]), np.array([[Ki]]),
                                sel("fx"), r, env(k, 0.0), env(0.0, 0.0)))
    coeffs, g = one_dof_char_poly(M, B, Kp, Ki, k, ls, c, th)
    np.testing.assert_allclose(np.poly(A), coeffs, rtol=1e-9, atol=1e-9 * np.max(np.abs(coeffs)))
    # Routh-Hurwitz for a s³ + b s² + c1 s + c0: stable iff all > 0 and b c1 > a c0
    a3, a2, a1, a0 = coeffs
    routh_stable = (a2 > 0) and (a1 > 0) and (a0 > 0) and (a2 * a1 > a3 * a0)
    alpha, lmax = cl.spectral_abscissa(jnp.asarray(A))
    cls = int(cl.stability_class(alpha, lmax))
    # c < 0 (contact the other side of the pivot from O_s = l_s d): Ki g < 0 -> unstable
    assert (c < 0) == (g < 0)
    assert routh_stable == (c > 0)
    assert cls == (cl.STABLE if routh_stable else cl.UNSTABLE)
    # and the eigenvalues are the polynomial's roots
    assert match_spectra(np.linalg.eigvals(A), np.roots(coeffs)) < 1e-8 * max(1.0, lmax)


def test_one_dof_contact_at_pivot_is_marginal():
    """c = 0: g = 0, char poly M s³ + B s²: a double root at 0 (the boundary)."""
    J, r = one_dof_setup(0.0, 0.4)
    A = state_matrix(J, np.array([[2.0]]), np.array([[50.0]]), np.array([[0.6]]), np.array([[1.0]]),
                     sel("fx"), r, env(1e3, 0.0), env(0.0, 0.0))
    np.testing.assert_allclose(np.poly(np.asarray(A)), [1.0, 25.0, 0.0, 0.0], atol=1e-12)
    alpha, lmax = cl.spectral_abscissa(A)
    assert int(cl.stability_class(alpha, lmax)) == cl.MARGINAL


def test_one_dof_fx_with_sensor_selection_other_components():
    """Same robot against the interconnection, S = fy and S = I, damping on."""
    for label in ("fy", "fx,fy,fz,mx,my,mz"):
        for c in (-0.2, 0.25):
            J, r = one_dof_setup(c, 0.7)
            check_against_interconnection(J, np.array([[2.0]]), np.array([[50.0]]), np.array([[0.6]]),
                                          np.array([[1.0]]), sel(label), r, env(1e3, 0.0), env(4.0, 0.0))


# ------------------------------------------------------------------ marginal free direction
def test_theta3_spin_under_point_clamp_is_marginal():
    """n = 4, point clamp (k_r = 0) on the instrument axis: θ3 spins freely.

    Oracle: the θ3 column of J_c = T(-c u) [0; u] is [0; u] (no contact velocity), and
    the θ3 row of G_m is u·(r × f) = 0 for r ∥ u; so the chain Δθ3' = θ̇3, z3' = 0
    decouples and A has exact zero eigenvalues (SPEC §5: class 1, marginal), for a
    coupled M as well."""
    rng = np.random.default_rng(SEED + 3)
    joints = ("theta1", "theta2", "theta3", "d4")
    for q in [(0.2, -0.4, 0.7, 0.1), (-0.6, 0.5, -2.0, 0.03)]:
        J, u, _ = mc2e(*q, joints=joints)
        M = spd(rng, 4) + np.diag([1.0, 1.0, 0.05, 3.0])
        B, Kp, Ki = scalar_gains(4)
        for label in ("fx,fy,fz,mx,my,mz", "fz,mx,my,mz"):
            for c in (0.0, 0.35):
                S, r = sel(label), -c * u
                lam, lam_cl = check_against_interconnection(J, M, B, Kp, Ki, S, r, env(1e3, 0.0), env(0.0, 0.0))
                assert np.sum(np.abs(lam) < 1e-6) >= 2
                rest = lam_cl[np.abs(lam_cl) > 1e-6]
                assert np.all(rest.real < -1e-6)  # oracle: nothing unstable besides the free spin
                A = state_matrix(J, M, B, Kp, Ki, S, r, env(1e3, 0.0), env(0.0, 0.0))
                alpha, lmax = cl.spectral_abscissa(A)
                assert int(cl.stability_class(alpha, lmax)) == cl.MARGINAL, (q, label, c, float(alpha))


# ------------------------------------------------------------------ thresholds
@pytest.mark.parametrize("lam_max", [0.5, 1.0, 40.0, 1e4])
def test_stability_class_thresholds_both_sides(lam_max):
    eps = 1e-9 * max(1.0, lam_max)
    cases = [(1.01 * eps, cl.UNSTABLE), (0.99 * eps, cl.MARGINAL), (0.0, cl.MARGINAL),
             (-0.99 * eps, cl.MARGINAL), (-1.01 * eps, cl.STABLE), (-1.0, cl.STABLE), (3.0, cl.UNSTABLE)]
    for alpha, expected in cases:
        assert int(cl.stability_class(jnp.asarray(alpha), jnp.asarray(lam_max))) == expected, (alpha, lam_max)
    # eps_rel is honoured
    e2 = 1e-6 * max(1.0, lam_max)
    assert int(cl.stability_class(jnp.asarray(0.5 * e2), jnp.asarray(lam_max), 1e-6)) == cl.MARGINAL
    assert int(cl.stability_class(jnp.asarray(2.0 * e2), jnp.asarray(lam_max), 1e-6)) == cl.UNSTABLE

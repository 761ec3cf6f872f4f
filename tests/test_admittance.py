"""Oracle tests for kdm_sweep/admittance.py (SPEC §3, eqs. (11), (17), (20), (32)).

Oracles: plain NumPy evaluation of the formulas per point, python-control
state-space realizations built here from the plant (6) and the PI law
(states q̇ and the PI integrator z, input -w_e, output the twist v), and
numerical limits for the residue at s = 0 and the first Markov parameter.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg as sla

import control

from kdm_sweep.physics import admittance as adm
from kdm_sweep.controllers import force as fc
from kdm_sweep.controllers import joint_torque as jt

from helpers import rel_err, spd

SEED = 777
OMEGA = np.logspace(-3, 4, 29)


def selection(mask):
    return np.diag(np.asarray(mask, float))


def rand_case(rng, n, mask):
    J = rng.standard_normal((6, n))
    return dict(J=J, M=spd(rng, n), B=spd(rng, n), Kp=spd(rng, n), Ki=spd(rng, n), S=selection(mask))


CASES = [(3, [1, 1, 1, 0, 0, 0]), (3, [0, 0, 1, 1, 1, 0]), (4, [0, 0, 1, 1, 1, 1]),
         (3, [1] * 6), (4, [1] * 6), (2, [0, 1, 0, 0, 0, 1])]


# ------------------------------------------------------------------ NumPy oracles
def np_Ytau(s, M, B, Kp, Ki):
    n = M.shape[0]
    return np.linalg.inv(s * M + B) @ (np.eye(n) + Kp + Ki / s)


def np_Yw(s, J, M, B, Kp, Ki, S):
    return J @ np.linalg.inv(s * M + B) @ (J.T + (Kp + Ki / s) @ J.T @ S)


def ss_Yw(J, M, B, Kp, Ki, S):
    """State space of the force-controlled robot, built from the plant and the law.

    Plant (6): M q̈ + B q̇ = τ_c + J^T u, u = -w_e.  PI on the selected measured
    wrench mapped to the joints: τ_c = Kp J^T S u + Ki z, ż = J^T S u.  v = J q̇.
    """
    n = M.shape[0]
    Mi = np.linalg.inv(M)
    A = np.block([[-Mi @ B, Mi @ Ki], [np.zeros((n, n)), np.zeros((n, n))]])
    Bm = np.vstack([Mi @ (J.T + Kp @ J.T @ S), J.T @ S])
    C = np.hstack([J, np.zeros((J.shape[0], n))])
    return control.ss(A, Bm, C, np.zeros((J.shape[0], J.shape[0])))


def ss_Ytau(M, B, Kp, Ki):
    n = M.shape[0]
    return ss_Yw(np.eye(n), M, B, Kp, Ki, np.eye(n))


# ------------------------------------------------------------------ pointwise
def test_robot_admittance_and_pi():
    rng = np.random.default_rng(SEED)
    for n in (1, 3, 4):
        M, B, Kp, Ki = spd(rng, n), spd(rng, n), spd(rng, n), spd(rng, n)
        for s in (1j * 0.01, 1j * 7.0, 0.4 - 3j, 25.0 + 0j):
            Yr = np.asarray(adm.robot_admittance(s, jnp.asarray(M), jnp.asarray(B)))
            np.testing.assert_allclose(Yr @ (s * M + B), np.eye(n), atol=1e-12)
            C = np.asarray(adm.pi_compensator(s, jnp.asarray(Kp), jnp.asarray(Ki)))
            np.testing.assert_allclose(C, Kp + Ki / s, rtol=1e-14)


def test_joint_torque_admittance_against_numpy():
    rng = np.random.default_rng(SEED + 1)
    for n in (1, 3, 4):
        M, B, Kp, Ki = spd(rng, n), spd(rng, n), spd(rng, n), spd(rng, n)
        f = jax.jit(jax.vmap(lambda s: jt.joint_torque_admittance(s, M, B, Kp, Ki)))
        ss_ = np.r_[1j * OMEGA, 0.3 + 2j, -0.1 + 0.5j]
        got = np.asarray(f(jnp.asarray(ss_)))
        for k, s in enumerate(ss_):
            assert rel_err(got[k], np_Ytau(s, M, B, Kp, Ki)) < 1e-11


@pytest.mark.parametrize("n,mask", CASES)
def test_force_admittance_against_numpy(n, mask):
    rng = np.random.default_rng(SEED + 2 + n)
    c = rand_case(rng, n, mask)
    f = jax.jit(jax.vmap(lambda s: fc.force_admittance(s, c["J"], c["M"], c["B"], c["Kp"], c["Ki"], c["S"])))
    ss_ = np.r_[1j * OMEGA, 0.3 + 2j]
    got = np.asarray(f(jnp.asarray(ss_)))
    for k, s in enumerate(ss_):
        assert rel_err(got[k], np_Yw(s, **c)) < 1e-11


# ------------------------------------------------------------------ python-control
@pytest.mark.parametrize("n,mask", CASES)
def test_force_admittance_against_python_control(n, mask):
    rng = np.random.default_rng(SEED + 3 + n)
    c = rand_case(rng, n, mask)
    sys = ss_Yw(**c)
    ref = sys.frequency_response(OMEGA).complex  # (6, 6, nω)
    ref_call = sys(1j * OMEGA)
    f = jax.jit(jax.vmap(lambda w: fc.force_admittance(1j * w, c["J"], c["M"], c["B"], c["Kp"], c["Ki"], c["S"])))
    got = np.moveaxis(np.asarray(f(jnp.asarray(OMEGA))), 0, -1)
    for k in range(OMEGA.size):
        assert rel_err(got[..., k], ref[..., k]) < 1e-9
        assert rel_err(got[..., k], ref_call[..., k]) < 1e-9


def test_joint_torque_admittance_against_python_control():
    rng = np.random.default_rng(SEED + 4)
    M, B, Kp, Ki = spd(rng, 3), spd(rng, 3), spd(rng, 3), spd(rng, 3)
    ref = ss_Ytau(M, B, Kp, Ki).frequency_response(OMEGA).complex
    f = jax.jit(jax.vmap(lambda w: jt.joint_torque_admittance(1j * w, M, B, Kp, Ki)))
    got = np.moveaxis(np.asarray(f(jnp.asarray(OMEGA))), 0, -1)
    for k in range(OMEGA.size):
        assert rel_err(got[..., k], ref[..., k]) < 1e-9


# ------------------------------------------------------------------ closed forms
def test_finite_poles_against_state_space():
    rng = np.random.default_rng(SEED + 5)
    for n in (1, 3, 4):
        M, B, Kp, Ki = spd(rng, n), spd(rng, n), spd(rng, n), spd(rng, n)
        got = np.sort_complex(np.asarray(jt.finite_poles(jnp.asarray(M), jnp.asarray(B))))
        # roots of det(M s + B) = generalized eigenvalues of (-B, M)
        ref = np.sort_complex(sla.eigvals(-B, M))
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)
        # the realization's poles = these n poles plus n integrator poles at 0
        p = np.sort_complex(ss_Ytau(M, B, Kp, Ki).poles())
        nz = np.abs(p) < 1e-9 * max(1.0, np.max(np.abs(p)))
        assert nz.sum() == n
        np.testing.assert_allclose(np.sort_complex(p[~nz]), ref, rtol=1e-9, atol=1e-12)


def test_joint_torque_residue_and_markov_against_limits():
    rng = np.random.default_rng(SEED + 6)
    for n in (1, 3, 4):
        M, B, Kp, Ki = spd(rng, n), spd(rng, n), spd(rng, n), spd(rng, n)
        K0 = np.asarray(jt.joint_torque_residue0(jnp.asarray(B), jnp.asarray(Ki)))
        Kinf = np.asarray(jt.joint_torque_markov(jnp.asarray(M), jnp.asarray(Kp)))
        # numerical limits: s Y(s) at small and large s (errors O(s), O(1/s))
        for s in (1e-7, 1j * 1e-7):
            assert rel_err(K0, s * np_Ytau(s, M, B, Kp, Ki)) < 1e-5
        for s in (1e8, 1j * 1e8):
            assert rel_err(Kinf, s * np_Ytau(s, M, B, Kp, Ki)) < 1e-5
        # exact: first Markov parameter C B of the realization
        sys = ss_Ytau(M, B, Kp, Ki)
        assert rel_err(Kinf, sys.C @ sys.B) < 1e-12


@pytest.mark.parametrize("n,mask", CASES)
def test_force_residue_and_markov_against_limits(n, mask):
    rng = np.random.default_rng(SEED + 7 + n)
    c = rand_case(rng, n, mask)
    K0 = np.asarray(fc.force_residue0(c["J"], c["B"], c["Ki"], c["S"]))
    Kinf = np.asarray(fc.force_markov(c["J"], c["M"], c["Kp"], c["S"]))
    for s in (1e-7, 1j * 1e-7):
        assert rel_err(K0, s * np_Yw(s, **c)) < 1e-5
    for s in (1e8, 1j * 1e8):
        assert rel_err(Kinf, s * np_Yw(s, **c)) < 1e-5
    sys = ss_Yw(**c)
    assert rel_err(Kinf, sys.C @ sys.B) < 1e-12
    # and the realization's own s G(s) at a tiny s
    assert rel_err(K0, 1e-9 * sys(1e-9)) < 1e-6


def test_force_admittance_reduces_to_joint_torque_when_S_is_identity():
    """S = I: Y_w = J Y_tau J^T (the C1/Prop. 3 structure), checked per point."""
    rng = np.random.default_rng(SEED + 8)
    n = 3
    J, M, B, Kp, Ki = rng.standard_normal((6, n)), spd(rng, n), spd(rng, n), spd(rng, n), spd(rng, n)
    for w in (0.01, 1.0, 300.0):
        Yw = np.asarray(fc.force_admittance(1j * w, J, M, B, Kp, Ki, np.eye(6)))
        np.testing.assert_allclose(Yw, J @ np_Ytau(1j * w, M, B, Kp, Ki) @ J.T, rtol=1e-11, atol=1e-13)

"""Oracle tests for kdm_sweep/kinematics.py (SPEC §1).

Every expected value is computed independently, here or in tests/helpers.py, with NumPy/SciPy
(``np.cross``, ``scipy.spatial.transform.Rotation``, central finite differences),
never taken from the kernel's own output.
"""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kdm_sweep.physics import kinematics as kin

from helpers import T_np, blockdiag2

RNG_SEED = 20100301


@pytest.fixture
def rng():
    return np.random.default_rng(RNG_SEED)


# ----------------------------------------------------------------- skew / vee
def test_skew_is_cross_product(rng):
    for _ in range(10):
        r, a = rng.standard_normal(3), rng.standard_normal(3)
        S = np.asarray(kin.skew(jnp.asarray(r)))
        np.testing.assert_allclose(S @ a, np.cross(r, a), rtol=0, atol=1e-14)
        np.testing.assert_allclose(S, -S.T, rtol=0, atol=0)


def test_vee_inverts_skew_and_takes_skew_part(rng):
    for _ in range(10):
        r = rng.standard_normal(3)
        np.testing.assert_allclose(np.asarray(kin.vee(kin.skew(jnp.asarray(r)))), r, atol=1e-15)
        W = rng.standard_normal((3, 3))
        A = 0.5 * (W - W.T)
        expected = np.array([A[2, 1], A[0, 2], A[1, 0]])
        np.testing.assert_allclose(np.asarray(kin.vee(jnp.asarray(W))), expected, atol=1e-15)


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_elementary_rotations_match_scipy(axis):
    fn = {"x": kin.rot_x, "y": kin.rot_y, "z": kin.rot_z}[axis]
    for a in np.linspace(-3.0, 3.0, 7):
        expected = Rotation.from_euler(axis, a).as_matrix()
        np.testing.assert_allclose(np.asarray(fn(jnp.asarray(a))), expected, atol=1e-15)


# ----------------------------------------------------------------- T(r)
def test_twist_transform_matches_rigid_velocity_field(rng):
    for _ in range(10):
        r = rng.standard_normal(3)
        T = np.asarray(kin.twist_transform(jnp.asarray(r)))
        np.testing.assert_allclose(T, T_np(r), atol=1e-15)
        v, w = rng.standard_normal(3), rng.standard_normal(3)
        out = T @ np.r_[v, w]
        np.testing.assert_allclose(out[:3], v + np.cross(w, r), atol=1e-14)
        np.testing.assert_allclose(out[3:], w, atol=0)


def test_twist_transform_round_trip_and_composition(rng):
    for _ in range(10):
        r1, r2 = rng.standard_normal(3), rng.standard_normal(3)
        T1 = np.asarray(kin.twist_transform(jnp.asarray(r1)))
        T1m = np.asarray(kin.twist_transform(jnp.asarray(-r1)))
        T2 = np.asarray(kin.twist_transform(jnp.asarray(r2)))
        T12 = np.asarray(kin.twist_transform(jnp.asarray(r1 + r2)))
        np.testing.assert_allclose(T1 @ T1m, np.eye(6), atol=1e-14)
        np.testing.assert_allclose(T1m @ T1, np.eye(6), atol=1e-14)
        np.testing.assert_allclose(T1 @ T2, T12, atol=1e-14)


def test_change_point_round_trip(rng):
    for n in (1, 3, 4):
        J = rng.standard_normal((6, n))
        r = rng.standard_normal(3)
        J1 = kin.change_point(jnp.asarray(J), jnp.asarray(r))
        np.testing.assert_allclose(np.asarray(J1), T_np(r) @ J, atol=1e-14)
        back = kin.change_point(J1, jnp.asarray(-r))
        np.testing.assert_allclose(np.asarray(back), J, atol=1e-14)


def test_wrench_transform_preserves_power(rng):
    """w_old = T(r)^T w_new with v_new = T(r) v_old: w_old·v_old = w_new·v_new, and
    w_old is the physical equivalent wrench: same force, m_old = m_new + r × f."""
    for _ in range(20):
        r = rng.standard_normal(3)
        T = np.asarray(kin.twist_transform(jnp.asarray(r)))
        v_old = rng.standard_normal(6)
        w_new = rng.standard_normal(6)
        v_new = T @ v_old
        w_old = T.T @ w_new
        np.testing.assert_allclose(w_old @ v_old, w_new @ v_new, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(w_old[:3], w_new[:3], atol=0)
        np.testing.assert_allclose(w_old[3:], w_new[3:] + np.cross(r, w_new[:3]), atol=1e-14)


# ----------------------------------------------------------------- frames
def test_change_frame_round_trip_and_definition(rng):
    Rs = Rotation.random(8, random_state=RNG_SEED).as_matrix()
    for R in Rs:
        J = rng.standard_normal((6, 3))
        J1 = np.asarray(kin.change_frame(jnp.asarray(J), jnp.asarray(R)))
        np.testing.assert_allclose(J1, blockdiag2(R.T) @ J, atol=1e-14)
        back = np.asarray(kin.change_frame(jnp.asarray(J1), jnp.asarray(R.T)))
        np.testing.assert_allclose(back, J, atol=1e-14)
        # power invariance: wrenches re-expressed in the same axes
        qd, w = rng.standard_normal(3), rng.standard_normal(6)
        np.testing.assert_allclose((blockdiag2(R.T) @ w) @ (J1 @ qd), w @ (J @ qd), rtol=1e-12, atol=1e-13)


def test_change_frame_is_composition_of_rotations(rng):
    R1, R2 = Rotation.random(2, random_state=RNG_SEED + 1).as_matrix()
    J = jnp.asarray(rng.standard_normal((6, 4)))
    a = kin.change_frame(kin.change_frame(J, jnp.asarray(R1)), jnp.asarray(R1.T @ R2))
    b = kin.change_frame(J, jnp.asarray(R2))
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-14)


# ----------------------------------------------------------------- geometric_jacobian
def _pose_np(q):
    """An arbitrary smooth pose map R^3 -> (p, R), written with SciPy."""
    R = Rotation.from_euler("ZYX", [q[0] + 0.3 * q[2], np.sin(q[1]), q[0] * q[1]]).as_matrix()
    p = np.array([np.cos(q[0]) * q[2], q[1] ** 2 + q[0], np.sin(q[2] + q[1])])
    return p, R


def _pose_jnp(q):
    a, b, c = q[0] + 0.3 * q[2], jnp.sin(q[1]), q[0] * q[1]
    # SciPy "ZYX" (intrinsic) = Rz(a) Ry(b) Rx(c)
    R = kin.rot_z(a) @ kin.rot_y(b) @ kin.rot_x(c)
    p = jnp.stack([jnp.cos(q[0]) * q[2], q[1] ** 2 + q[0], jnp.sin(q[2] + q[1])])
    return p, R


def test_geometric_jacobian_against_finite_differences(rng):
    h = 1e-6
    for _ in range(5):
        q = rng.uniform(-1, 1, 3)
        J = np.asarray(kin.geometric_jacobian(_pose_jnp, jnp.asarray(q)))
        p0, R0 = _pose_np(q)
        np.testing.assert_allclose(np.asarray(_pose_jnp(jnp.asarray(q))[1]), R0, atol=1e-14)
        Jfd = np.zeros((6, 3))
        for i in range(3):
            dq = np.zeros(3)
            dq[i] = h
            pp, Rp = _pose_np(q + dq)
            pm, Rm = _pose_np(q - dq)
            Jfd[:3, i] = (pp - pm) / (2 * h)
            W = ((Rp - Rm) / (2 * h)) @ R0.T
            Jfd[3:, i] = [W[2, 1], W[0, 2], W[1, 0]]
        np.testing.assert_allclose(J, Jfd, atol=1e-8)

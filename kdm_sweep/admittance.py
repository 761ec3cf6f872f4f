"""Output admittances of the controlled robot (SPEC §3), evaluated at complex ``s``.

All are pure functions of one point; ``tau_d = 0`` and ``v_r = 0``.

- ``Y_r(s) = (M s + B)^-1``                                  (11)
- ``C(s) = Kp + Ki / s``                                     (17), (19)
- ``Y_tau(s) = Y_r(s) (I + C(s))``                           (20), joint level
- ``Y_w(s) = J Y_r(s) [J^T + C(s) J^T S]``                   (32), S = selection or I

Sign convention: ``v = Y(s) (-w_e)``, ``w_e`` the wrench applied by the robot.
Each admittance also has its closed forms: the finite poles, the residue at the
PI pole ``s = 0`` (eq. (9)) and the first Markov parameter ``lim s->inf s Y(s)``,
used by :func:`kdm_sweep.passivity.property1`.
"""

from __future__ import annotations

import jax.numpy as jnp


def robot_admittance(s, M, B):
    """``Y_r(s) = (M s + B)^-1`` (11)."""
    return jnp.linalg.inv(s * M + B)


def pi_compensator(s, Kp, Ki):
    """``C(s) = Kp + Ki / s`` (17), (19)."""
    return Kp + Ki / s


def joint_torque_admittance(s, M, B, Kp, Ki):
    """``Y_tau(s) = (M s + B)^-1 (I + Kp + Ki / s)`` (20), n x n."""
    n = M.shape[0]
    return jnp.linalg.solve(s * M + B, jnp.eye(n) + pi_compensator(s, Kp, Ki))


def force_admittance(s, J, M, B, Kp, Ki, S):
    """``Y_w(s) = J (M s + B)^-1 [J^T + (Kp + Ki/s) J^T S]`` (32), 6 x 6."""
    rhs = J.T + pi_compensator(s, Kp, Ki) @ (J.T @ S)
    return J @ jnp.linalg.solve(s * M + B, rhs)


def finite_poles(M, B):
    """Poles other than ``s = 0``: roots of ``det(M s + B) = 0``, i.e. ``eig(-M^-1 B)``."""
    return jnp.linalg.eigvals(-jnp.linalg.solve(M, B))


def joint_torque_residue0(B, Ki):
    """Residue of ``Y_tau`` at ``s = 0``: ``K0 = B^-1 Ki`` (proof of Prop. 2)."""
    return jnp.linalg.solve(B, Ki)


def force_residue0(J, B, Ki, S):
    """Residue of ``Y_w`` at ``s = 0``: ``K0 = J B^-1 Ki J^T S`` (SPEC §4)."""
    return J @ jnp.linalg.solve(B, Ki @ (J.T @ S))


def joint_torque_markov(M, Kp):
    """``lim_{s->inf} s Y_tau(s) = M^-1 (I + Kp)``; ``Y_tau`` is strictly proper."""
    return jnp.linalg.solve(M, jnp.eye(M.shape[0]) + Kp)


def force_markov(J, M, Kp, S):
    """``lim_{s->inf} s Y_w(s) = J M^-1 (J^T + Kp J^T S)``; ``Y_w`` is strictly proper."""
    return J @ jnp.linalg.solve(M, J.T + Kp @ (J.T @ S))


# --------------------------------------------------------------------------- §IV, §VI
def velocity_admittance(s, J, M, B, Kp, Ki):
    """``Y_v(s) = J [I + Y_r C]^-1 Y_r J^T = J (M s + B + Kp + Ki/s)^-1 J^T`` (16), (18)."""
    return J @ jnp.linalg.solve(s * M + B + Kp + Ki / s, J.T)


def damping_force_admittance(s, J, M, B, Kp, Ki, P):
    """``Y_D(s) = J [I + Y_tau J^T 𝒟 J̃]^-1 Y_tau J^T`` (38), with ``P = J^T 𝒟 J̃`` given."""
    Yt = joint_torque_admittance(s, M, B, Kp, Ki)
    return J @ jnp.linalg.solve(jnp.eye(M.shape[0]) + Yt @ P, Yt @ J.T)


def damping_velocity_admittance(s, J, M, B, Kp, Ki, W):
    """``Y(s) = J Y_q̇ [J^T + C J̃^-1 𝒟_-1]`` (47), with ``W = J̃^-1 𝒟_-1`` (n x 6) given;
    (48) is ``W = A J^T``."""
    return J @ jnp.linalg.solve(s * M + B + Kp + Ki / s, J.T + pi_compensator(s, Kp, Ki) @ W)


def _quadratic_poles(M, C1, C0):
    """Roots of ``det(M s^2 + C1 s + C0) = 0``: eigenvalues of the companion matrix."""
    n = M.shape[0]
    comp = jnp.block([[jnp.zeros((n, n)), jnp.eye(n)],
                      [-jnp.linalg.solve(M, C0), -jnp.linalg.solve(M, C1)]])
    return jnp.linalg.eigvals(comp)


def velocity_poles(M, B, Kp, Ki):
    """Poles of (16), (18) and (47): ``det(M s^2 + (B + Kp) s + Ki) = 0``; none at s = 0."""
    return _quadratic_poles(M, B + Kp, Ki)


def damping_force_poles(M, B, Kp, Ki, P):
    """Poles of (38): ``det(M s^2 + (B + (I + Kp) P) s + Ki P) = 0``; none at s = 0 if P is regular."""
    n = M.shape[0]
    return _quadratic_poles(M, B + (jnp.eye(n) + Kp) @ P, Ki @ P)


def velocity_markov(J, M):
    """``lim s Y_v(s) = J M^-1 J^T``."""
    return J @ jnp.linalg.solve(M, J.T)


def damping_force_markov(J, M, Kp):
    """``lim s Y_D(s) = J M^-1 (I + Kp) J^T``."""
    return J @ jnp.linalg.solve(M, (jnp.eye(M.shape[0]) + Kp) @ J.T)


def damping_velocity_markov(J, M, Kp, W):
    """``lim s Y(s) = J M^-1 (J^T + Kp W)`` for (47)."""
    return J @ jnp.linalg.solve(M, J.T + Kp @ W)


def damping_matrix_eq40(J, D):
    """``P = J^T 𝒟 J̃`` with ``𝒟 = D J J̃^-1`` (40): ``P = J^T D J`` (41)."""
    return J.T @ D @ J


def damping_matrix_eq43(J, S, d_tilde):
    """``P = J^T 𝒟 J̃`` with ``𝒟 = R^T D̃`` (43), ``D̃ = d̃ I``: ``P = d̃ J̃^T J̃ = d̃ J^T S J`` (44)."""
    return d_tilde * (J.T @ S @ J)


def inverse_damping_eq48(J, A):
    """``W = J̃^-1 𝒟_-1`` with ``𝒟_-1 = J̃ A J^T`` (48): ``W = A J^T``."""
    return A @ J.T

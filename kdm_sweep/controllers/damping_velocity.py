"""``damping_velocity``: damping control with an inner velocity loop (paper (45)–(52)).

Outer loop (46): ``ṽ_d = 𝒟₋₁(-w_e)``; inner velocity loop (15): ``ε_q̇ = J̃⁻¹(ṽ_d - J̃ q̇)
= -W w_e - q̇`` with ``W = J̃⁻¹ 𝒟₋₁`` (n x 6). (48): ``𝒟₋₁ = J̃ A Jᵀ`` gives ``W = A Jᵀ``;
(50) the practical ``A = a Kp⁻¹``. The naive reduced choice ``𝒟₋₁ = a R`` gives
``W = a J̃⁻¹ R = a (SJ)⁺`` (``inverse_damping = "selection"``). Admittance (47)::

    Y_D⁻¹(s) = J Y_q̇ [Jᵀ + C J̃⁻¹ 𝒟₋₁] = J (Ms² + (B+Kp)s + Ki)⁻¹ [s Jᵀ + (Kp s + Ki) W]

Poles ``det(Ms² + (B+Kp)s + Ki) = 0``, none at 0, Markov parameter ``J M⁻¹ (Jᵀ + Kp W)``.

Closed loop, ``τ_c = Kp ε_q̇ + Ki z``, ``ż = ε_q̇``, ``G_x = W Tᵀ K_e J_c``,
``G_x^D = W Tᵀ D_e J_c``, ``x = [Δq; q̇; z]``::

    A = [[ 0,                   I,                               0      ],
         [ -M⁻¹(Kp G_x + G_a),  -M⁻¹(B + Kp + Kp G_x^D + G_a^D), M⁻¹ Ki ],
         [ -G_x,                -(I + G_x^D),                     0      ]]
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..io import keys as K
from ..numerics import hurwitz, smallmat
from ..physics import conditions as cond
from ..physics import environment as env
from ..physics import passivity as pas
from ..physics.admittance import pi_compensator, pi_realisation
from .base import Condition, Controller, Point
from .velocity import velocity_poles

__all__ = ["DampingVelocity", "damping_velocity_admittance", "damping_velocity_markov", "inverse_damping_eq48",
           "damping_velocity_state_matrix", "damping_velocity_pencil_lists",
           "damping_velocity_closed_forms", "damping_velocity_passivity"]


def damping_velocity_admittance(s, J, M, B, Kp, Ki, W):
    """``Y(s) = J Y_q̇ [J^T + C J̃^-1 𝒟_-1]`` (47), with ``W = J̃^-1 𝒟_-1`` (n x 6) given;
    (48) is ``W = A J^T``."""
    return J @ jnp.linalg.solve(s * M + B + Kp + Ki / s, J.T + pi_compensator(s, Kp, Ki) @ W)


def damping_velocity_markov(J, M, Kp, W):
    """``lim s Y(s) = J M^-1 (J^T + Kp W)`` for (47)."""
    return J @ jnp.linalg.solve(M, J.T + Kp @ W)


def damping_velocity_closed_forms(J, M, B, Kp, Ki, W):
    """``(poles, K0 = 0, lim s Y)`` of (47)."""
    return velocity_poles(M, B, Kp, Ki), jnp.zeros((6, 6)), damping_velocity_markov(J, M, Kp, W)


def damping_velocity_passivity(J, M, B, Kp, Ki, W, omega, tol=pas.DEFAULT_TOL):
    """``(index, ω, passive)`` of (47) for a given ``W = J̃⁻¹ 𝒟₋₁``."""
    return pas.reference_verdict(lambda s: damping_velocity_admittance(s, J, M, B, Kp, Ki, W),
                                 damping_velocity_closed_forms(J, M, B, Kp, Ki, W), omega, tol)


def inverse_damping_eq48(J, A):
    """``W = J̃^-1 𝒟_-1`` with ``𝒟_-1 = J̃ A J^T`` (48): ``W = A J^T``."""
    return A @ J.T


def damping_velocity_state_matrix(J, M, B, Kp, Ki, W, r, K_e, D_e):
    """Damping control with an inner velocity loop (46), (47); ``x = [Δq; q̇; z]`` (module docstring)."""
    n = J.shape[1]
    T, Jc, Ga, GaD = env.contact_terms(J, r, K_e, D_e)
    Gx, GxD = W @ T.T @ K_e @ Jc, W @ T.T @ D_e @ Jc
    Minv = jnp.linalg.inv(M)
    Z, I = jnp.zeros((n, n)), jnp.eye(n)
    return jnp.block([
        [Z, I, Z],
        [-Minv @ (Kp @ Gx + Ga), -Minv @ (B + Kp + Kp @ GxD + GaD), Minv @ Ki],
        [-Gx, -(I + GxD), Z],
    ])


def damping_velocity_pencil_lists(J, M, B, Kp, Ki, W, r, K_e, D_e, one=None):
    """The cubic pencil of :func:`damping_velocity_state_matrix` (nested lists):
    ``X0 = Kp G_x + G_a``, ``X1 = B + Kp + Kp G_x^D + G_a^D``, ``K = Ki``, ``U0 = G_x``,
    ``U1 = I + G_x^D`` (:func:`~kdm_sweep.physics.environment.pi_pencil_lists`)."""
    keep = (lambda t: t) if one is None else (lambda t: hurwitz.materialise(t, one))
    n = M.shape[0]
    J, M, B, Kp, Ki, W, K_e, D_e, I = map(hurwitz.as_lists, (J, M, B, Kp, Ki, W, K_e, D_e, jnp.eye(n)))
    mm, add = hurwitz.lists_matmul, hurwitz.lists_add

    def left(Z):
        return keep(mm(W, Z))

    Ga, Gx = env.contact_gain_lists(J, r, K_e, left, keep)
    GaD, GxD = env.contact_gain_lists(J, r, D_e, left, keep)
    return env.pi_pencil_lists(M, add(mm(Kp, Gx), Ga), add(add(add(B, Kp), mm(Kp, GxD)), GaD), Ki, Gx,
                               add(I, GxD), keep)


def _spd_inverse(A):
    """``A⁻¹`` of a symmetric positive definite ``A`` by Cholesky (no LAPACK)."""
    Li = smallmat.lower_inverse(smallmat.cholesky(A))
    return Li.T @ Li


class DampingVelocity(Controller):
    """Damping control with an inner velocity loop (47).

    ``inverse_damping``: ``"eq48"`` (𝒟₋₁ = J̃ A Jᵀ with ``A`` an explicit n x n matrix,
    or (50) ``A = a Kp⁻¹``) or ``"selection"`` (the naive 𝒟₋₁ = a R).
    """

    inverse_damping: str = dataclasses.field(default="eq48", metadata={"static": True})
    a: float = 0.01
    A: tuple[tuple[float, ...], ...] | None = None

    name = "damping_velocity"
    equation = "(47)"
    keys = ("inverse_damping", "a", "A")

    @classmethod
    def from_table(cls, table, n):
        inv = K.string(table.get("inverse_damping", "eq48"), "controller.inverse_damping", ("eq48", "selection"))
        a = K.number(table.get("a", 0.01), "controller.a", positive=True)
        A = None
        if "A" in table:
            if inv != "eq48":
                raise K.ConfigError("controller.A", "goes with inverse_damping = \"eq48\"")
            A = K.matrix(table["A"], "controller.A", n)
            if abs(np.linalg.det(A)) <= 1e-12 * max(1.0, np.abs(A).max()) ** n:
                raise K.ConfigError("controller.A", "must have rank n (48)")
            A = tuple(tuple(float(x) for x in row) for row in A)
        return cls(inverse_damping=inv, a=a, A=A)

    @classmethod
    def example(cls, n):
        return cls(a=0.05)

    def inverse_damping_matrix(self, p: Point):
        """``W = J̃⁻¹ 𝒟₋₁`` (n x 6): ``A Jᵀ`` (48), (50), or ``a (SJ)⁺`` (the naive choice)."""
        if self.inverse_damping == "selection":  # 𝒟_-1 = a R: W = a J̃^-1 R = a pinv(S J)
            return self.a * jnp.linalg.pinv(p.S @ p.J)
        A = jnp.asarray(self.A) if self.A is not None else self.a * jnp.linalg.inv(p.Kp)  # (48), (50)
        return inverse_damping_eq48(p.J, A)

    def gain_conditions(self):
        """With (50) (``A = a Kp⁻¹``): ``prop5_exact`` (the exact condition) and
        ``prop5_margin`` (its scalar-gain form, the analogue of (24))."""
        if self.inverse_damping != "eq48" or self.A is not None:
            return ()
        a = self.a

        def exact(M, g):
            n = M.shape[0]
            return cond.prop5_exact(M, g[2] * jnp.eye(n), g[0] * jnp.eye(n), g[1] * jnp.eye(n), a)

        return (Condition("prop5_exact", "i1", "omega^2 C0 - j omega N + C2 >= 0 for all omega (Prop. 5, exact)", exact),
                Condition("prop5_margin", "f8", "(1+a)(b+kp)kp/(a sigma_max(M)) - ki (Prop. 5, scalar gains)",
                          lambda M, g: cond.prop5_margin(M, g[2], g[0], g[1], a)))

    def admittance(self, s, p: Point):
        return damping_velocity_admittance(s, p.J, p.M, p.B, p.Kp, p.Ki, self.inverse_damping_matrix(p))

    def closed_forms(self, p: Point):
        return damping_velocity_closed_forms(p.J, p.M, p.B, p.Kp, p.Ki, self.inverse_damping_matrix(p))

    def realisation(self, p: Point):
        """``ε = W u - q̇``: ``M q̈ = -(B + Kp) q̇ + Ki z + (Jᵀ + Kp W) u``, ``ż = W u - q̇``,
        ``v = J q̇`` (47)."""
        W = self.inverse_damping_matrix(p)
        return pi_realisation(p.M, p.B + p.Kp, p.Ki, jnp.eye(p.M.shape[0]), p.J.T + p.Kp @ W, W, p.J)

    def state_matrix(self, p: Point, r, K_e, D_e):
        return damping_velocity_state_matrix(p.J, p.M, p.B, p.Kp, p.Ki, self.inverse_damping_matrix(p),
                                             r, K_e, D_e)

    def pencil(self, p: Point, r, K_e, D_e, one=None):
        """The cubic pencil, with ``W`` formed without LAPACK (Cholesky instead of ``inv``
        and, for ``"selection"``, the normal equations ``(SJ)⁺ = ((SJ)ᵀSJ)⁻¹(SJ)ᵀ``,
        ``SJ`` having full column rank where Assumption 1 holds)."""
        if self.inverse_damping == "selection":
            SJ = p.S @ p.J
            W = self.a * (_spd_inverse(SJ.T @ SJ) @ SJ.T)
        else:
            A = jnp.asarray(self.A) if self.A is not None else self.a * _spd_inverse(p.Kp)
            W = inverse_damping_eq48(p.J, A)
        return damping_velocity_pencil_lists(p.J, p.M, p.B, p.Kp, p.Ki, W, r, K_e, D_e, one)

"""Passivity (Property 1 of the paper, SPEC §4), for any admittance.

- ``H(ω) = Y(jω) + Y(jω)^H``
- ``ν(ω) = λ_min(H) / max|λ(H)|`` in [-1, 1], 0 where ``H = 0`` (scale free: for
  S ≠ I the residue term makes ``λ_min(H) ~ -c/ω`` as ω -> 0).
- ``passivity_index = min_ω ν(ω)`` over the grid.
- :func:`property1`: (1) poles ``Re <= 0``; (2) imaginary-axis poles simple with
  Hermitian PSD residues: in closed form at the PI pole ``s = 0`` (eq. (9)); every
  admittance here is strictly proper, so there is no pole at infinity (eq. (10)
  gives ``K_inf = 0``) and (3) at ω -> ∞ reduces, exactly, to the first Markov
  parameter ``lim s Y(s)`` being symmetric PSD (the ``1/ω`` term of ``H``);
  (3) ``ν >= -tol`` on the grid.

Each controller (:class:`kdm_sweep.controllers.Controller`) supplies ``Y(s)`` and the
closed forms (finite poles, residue at 0, Markov parameter); :func:`reference_verdict`
is the straightforward ``eigvalsh`` route every kind has.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..numerics import ties
from ..numerics.smallmat import positive_definite

__all__ = ["DEFAULT_TOL", "POLE_RTOL", "hermitian_part", "normalized_min_eig", "nu_curve", "hermitian_psd",
           "closed_form_conditions", "property1", "grid_index", "reference_verdict", "positive_definite"]

DEFAULT_TOL = 1e-9
POLE_RTOL = 1e-12  # a pole with |Re λ| <= this max(1, |λ|max) is on the imaginary axis (rounding)


def hermitian_part(Y):
    """``H = Y + Y^H``."""
    return Y + jnp.conj(jnp.swapaxes(Y, -1, -2))


def normalized_min_eig(H):
    """``ν = λ_min(H) / max|λ(H)|`` (0 where ``H = 0``; NaN where ``H`` is not finite, never
    a passive-looking 0)."""
    lam = jnp.linalg.eigvalsh(H)
    scale = jnp.max(jnp.abs(lam), axis=-1)
    safe = jnp.where(scale > 0, scale, 1.0)
    return jnp.where(scale > 0, lam[..., 0] / safe, jnp.where(scale == 0, 0.0, jnp.nan))


def nu_curve(Y_of_s, omega):
    """``ν(ω)`` of ``Y_of_s`` on the grid ``omega`` (vectorised over ω)."""
    Ys = jax.vmap(lambda w: Y_of_s(1j * w))(omega)
    return normalized_min_eig(hermitian_part(Ys))


def hermitian_psd(K, tol=DEFAULT_TOL):
    """True where ``K`` is Hermitian and PSD, both to ``tol`` relative to ``max|K|``:
    ``λ_min(sym K) >= -tol max|K|``, tested as ``sym K + tol max|K| I ≻ 0``."""
    top = jnp.max(jnp.abs(K))
    scale = jnp.where(top > 0, top, 1.0)
    herm = jnp.max(jnp.abs(K - jnp.conj(K.T))) <= tol * top
    return herm & (positive_definite(0.5 * (K + jnp.conj(K.T)) / scale, tol) | (top == 0))


def closed_form_conditions(poles, residue0, markov, tol=DEFAULT_TOL):
    """Conditions (1)-(2) of Property 1 and its ω -> ∞ part (SPEC §4): every finite pole
    other than ``s = 0`` in ``Re s < 0``; the residue at ``s = 0`` and the first Markov
    parameter Hermitian PSD (to ``tol``).

    A pole is on the axis where ``|Re λ| <= POLE_RTOL · max(1, |λ|max)``: the rounding of a
    computed eigenvalue is absolute, ``~ eps ‖A‖ κ(λ)``, so the bound allows κ up to ~1e4.
    A slow stable pole (``-7.7e-6`` next to ``-2.4e4``: (43) with ``SJ`` nearly singular)
    is not on the axis; ``tol · |λ|max`` (1e-9 relative) called it so."""
    scale = jnp.maximum(1.0, jnp.max(jnp.abs(poles)))
    poles_ok = jnp.all(jnp.real(poles) < -POLE_RTOL * scale)  # none on the axis but s = 0
    return poles_ok & hermitian_psd(residue0, tol) & hermitian_psd(markov, tol)


def property1(poles, residue0, markov, index, tol=DEFAULT_TOL):
    """Property 1 in full, from closed forms and the grid index (SPEC §4).

    ``poles``: the finite poles other than the PI pole ``s = 0``.
    """
    return closed_form_conditions(poles, residue0, markov, tol) & (index >= -tol)


def grid_index(nu, omega):
    """``(min ν, ω at the min)``; ω of the first grid point that ties with the min to
    rounding (:mod:`kdm_sweep.numerics.ties`)."""
    lo = jnp.min(nu)
    k = jnp.argmax(nu <= lo + ties.tolerance(nu, xp=jnp))
    return lo, omega[k]


def reference_verdict(Y_of_s, closed_forms, omega, tol=DEFAULT_TOL):
    """``(passivity_index, passivity_omega, passive)`` of ``Y_of_s`` by ``eigvalsh`` of
    ``H(ω)`` on the grid and the closed forms ``(poles, K0, lim s Y)``."""
    nu = nu_curve(Y_of_s, omega)
    idx, w = grid_index(nu, omega)
    return idx, w, property1(*closed_forms, idx, tol)

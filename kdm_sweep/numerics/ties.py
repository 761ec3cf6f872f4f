"""Ties decided on purpose, so that a choice is the same on every CPU.

Where a result picks one of several computed numbers (the finder's limiting component,
the ω of the least ν on a grid, the worst point of a map), two candidates that tie to
rounding may order either way on another CPU (AVX2 against AVX-512 reductions). The rule:
among the candidates within ``rtol · scale`` of the extreme, the **first** in the stated
order wins (C order for arrays; ``fx, fy, fz, mx, my, mz`` for wrench components).
``scale`` is the largest finite magnitude among the candidates (1 where all are 0).
NumPy only (the atlas imports it without JAX).
"""

from __future__ import annotations

import numpy as np

TIE_RTOL = 1e-9


def tolerance(v, rtol: float = TIE_RTOL, xp=np):
    """``rtol · scale`` for candidates ``v`` (``xp``: numpy or jax.numpy)."""
    finite = xp.isfinite(v)
    scale = xp.max(xp.where(finite, xp.abs(v), 0.0)) if v.size else 0.0
    return rtol * xp.where(scale > 0, scale, 1.0)


def first_min(values, rtol: float = TIE_RTOL) -> int:
    """Flat index (C order) of the first value within the tie tolerance of the least
    (NumPy; NaN never wins; -1 where every value is NaN)."""
    v = np.asarray(values, float).ravel()
    ok = ~np.isnan(v)
    if not ok.any():
        return -1
    lo = np.min(v[ok])
    hit = ok & (v <= lo + tolerance(v[ok], rtol))
    return int(np.argmax(hit))


def first_max(values, rtol: float = TIE_RTOL) -> int:
    """Flat index of the first value within the tie tolerance of the largest (NumPy)."""
    v = np.asarray(values, float).ravel()
    return first_min(-v, rtol)

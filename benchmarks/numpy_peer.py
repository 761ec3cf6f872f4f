"""The NumPy peer process of ``kdm-sweep bench --end-to-end`` (SPEC §10): the work of
``kdm-sweep run`` on a force-control sweep with ``[frequency] exact = false``, done with
NumPy on stacked arrays, in its own process (its start-up is part of its wall time).

    python benchmarks/numpy_peer.py INPUTS.npz OUTPUT.npz

INPUTS (written by the bench, outside the timing): the kinematics of every configuration
(``J`` (C, 6, n) at the expression point in the sweep's axes, ``M`` (C, n, n), the contact
offsets ``r`` (C, Nc, 3) in the same axes), the selection matrices ``S`` (Ns, 6, 6), the
gain grid ``G`` (Ng, 3: kp, ki, b), ``omega`` (empty: no passivity), the stiffnesses ``K``
(empty: no closed loop), ``kr`` (rotational stiffness), ``dt`` / ``dr`` (translational /
rotational damping). The kinematics are the one thing the peer does not compute.

What it computes, as the sweep does (SPEC §4-6), only where Assumption 1 holds:

- Assumption 1 (rank J = n and rank R J = n, σ_min/σ_max > 1e-9) by ``np.linalg.svd``
  stacks;
- ``passivity_index`` = min over the ω grid of ν = λ_min(H)/max|λ(H)|,
  ``H = Y + Yᴴ``, ``Y = J (jωM + B)⁻¹ [Jᵀ + (Kp + Ki/jω) Jᵀ S]``: ``np.linalg.solve`` and
  ``np.linalg.eigvalsh`` on (..., 6, 6) stacks, a few configurations per call;
- ``spectral_abscissa`` and ``stability_class`` of the 3n x 3n state matrix of SPEC §5:
  the stack of state matrices built, then ``np.linalg.eigvals`` on it, ~32k systems per
  call; ε = 1e-9 max(1, max|λ|).

OUTPUT: ``passivity_index`` (C, Ng, Ns; NaN where undefined), ``spectral_abscissa``
(C, Ng, Ns, Nc, Nk; NaN) and ``stability_class`` (int8; -1 where undefined), and
``seconds`` (compute only). NumPy only: no JAX, no kdm_sweep.
"""

from __future__ import annotations

import sys
import time

import numpy as np

EPS_REL = 1e-9
RANK_TOL = 1e-9
SYSTEMS_PER_CALL = 32768  # state matrices per eigvals call
MATRICES_PER_CALL = 65536  # Hermitian 6x6 per eigvalsh call


def assumption1(J, S):
    """(C, Ns) bool: rank J = n and rank R J = n (σ_min/σ_max > 1e-9), R J = the selected rows."""
    n = J.shape[-1]

    def full_rank(X):
        s = np.linalg.svd(X, compute_uv=False)
        return (s[..., -1] > RANK_TOL * s[..., 0]) & (s[..., 0] > 0)

    ok_j = full_rank(J)
    out = np.zeros((len(J), len(S)), bool)
    for k, Sk in enumerate(S):
        rows = np.flatnonzero(np.diag(Sk) > 0)
        if len(rows) >= n:
            out[:, k] = ok_j & full_rank(J[:, rows, :])
    return out


def passivity_index(J, M, S, g, omega, defined):
    """(C, Ns) min over ω of ν, NaN where not defined."""
    C, _, n = J.shape
    kp, ki, b = g
    s = 1j * omega
    W, Ns = len(omega), len(S)
    out = np.full((C, Ns), np.nan)
    per = max(1, MATRICES_PER_CALL // (Ns * W))
    eye = np.eye(n)
    for c0 in range(0, C, per):
        cs = np.arange(c0, min(C, c0 + per))
        Jc = J[cs]  # (c, 6, n)
        A = s[None, :, None, None] * M[cs][:, None] + b * eye  # (c, W, n, n)
        Jt = np.swapaxes(Jc, 1, 2)  # (c, n, 6)
        JtS = Jt[:, None] @ S[None]  # (c, Ns, n, 6)
        pi = kp + ki / s  # (W,)
        rhs = Jt[:, None, None] + pi[None, None, :, None, None] * JtS[:, :, None]  # (c, Ns, W, n, 6)
        X = np.linalg.solve(np.broadcast_to(A[:, None], rhs.shape[:3] + (n, n)), rhs)
        Y = Jc[:, None, None] @ X
        H = Y + np.conj(np.swapaxes(Y, -1, -2))
        lam = np.linalg.eigvalsh(H)
        scale = np.abs(lam).max(-1)
        nu = np.where(scale > 0, lam[..., 0] / np.where(scale > 0, scale, 1.0), 0.0)
        out[cs] = nu.min(-1)
    return np.where(defined, out, np.nan)


def state_matrices(J, M, r, S, g, k, kr, dt, dr):
    """(m, 3n, 3n) state matrices of SPEC §5 for m points given per point (J, M, r, S, k)."""
    m, _, n = J.shape
    kp, ki, b = g
    T = np.tile(np.eye(6), (m, 1, 1))
    T[:, 0, 4], T[:, 0, 5] = r[:, 2], -r[:, 1]
    T[:, 1, 3], T[:, 1, 5] = -r[:, 2], r[:, 0]
    T[:, 2, 3], T[:, 2, 4] = r[:, 1], -r[:, 0]
    Ke = np.zeros((m, 6, 6))
    Ke[:, [0, 1, 2], [0, 1, 2]] = k[:, None]
    Ke[:, [3, 4, 5], [3, 4, 5]] = kr
    De = np.diag([dt] * 3 + [dr] * 3)
    Jc = T @ J
    Jct = np.swapaxes(Jc, 1, 2)
    JtSTt = np.swapaxes(J, 1, 2) @ S @ np.swapaxes(T, 1, 2)
    Ga, Gm = Jct @ Ke @ Jc, JtSTt @ Ke @ Jc
    GaD, GmD = Jct @ De @ Jc, JtSTt @ De @ Jc
    Minv = np.linalg.inv(M)
    A = np.zeros((m, 3 * n, 3 * n))
    A[:, :n, n:2 * n] = np.eye(n)
    A[:, n:2 * n, :n] = -Minv @ (Ga + kp * Gm)
    A[:, n:2 * n, n:2 * n] = -Minv @ (b * np.eye(n) + GaD + kp * GmD)
    A[:, n:2 * n, 2 * n:] = Minv * ki
    A[:, 2 * n:, :n] = -Gm
    A[:, 2 * n:, n:2 * n] = -GmD
    return A


def abscissa_class(A):
    """(α, class) of a stack of state matrices by ``np.linalg.eigvals``."""
    lam = np.linalg.eigvals(A)
    alpha = lam.real.max(-1)
    eps = EPS_REL * np.maximum(1.0, np.abs(lam).max(-1))
    return alpha, np.where(alpha > eps, 2, np.where(alpha < -eps, 0, 1)).astype(np.int8)


def closed_loop(J, M, r, S, g, K, kr, dt, dr, defined):
    """(C, Ns, Nc, Nk) α and class over the defined (configuration, selection) points."""
    C, Ns, Nc, Nk = len(J), len(S), r.shape[1], len(K)
    alpha = np.full((C, Ns, Nc, Nk), np.nan)
    cls = np.full((C, Ns, Nc, Nk), -1, np.int8)
    ci, si = np.nonzero(defined)
    pts = np.stack([m.ravel() for m in np.meshgrid(np.arange(len(ci)), np.arange(Nc), np.arange(Nk),
                                                    indexing="ij")], -1)
    for s0 in range(0, len(pts), SYSTEMS_PER_CALL):
        p = pts[s0:s0 + SYSTEMS_PER_CALL]
        c, s = ci[p[:, 0]], si[p[:, 0]]
        A = state_matrices(J[c], M[c], r[c, p[:, 1]], S[s], g, K[p[:, 2]], kr, dt, dr)
        a, k = abscissa_class(A)
        alpha[c, s, p[:, 1], p[:, 2]] = a
        cls[c, s, p[:, 1], p[:, 2]] = k
    return alpha, cls


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        print("usage: python numpy_peer.py INPUTS.npz OUTPUT.npz", file=sys.stderr)
        return 2
    d = np.load(argv[0])
    J, M, r, S, G, omega, K = (d[k] for k in ("J", "M", "r", "S", "G", "omega", "K"))
    kr, dt, dr = (float(d[k]) for k in ("kr", "dt", "dr"))
    t0 = time.perf_counter()
    defined = assumption1(J, S)
    out = {}
    if omega.size:
        out["passivity_index"] = np.stack([passivity_index(J, M, S, g, omega, defined) for g in G], 1)
    if K.size:
        parts = [closed_loop(J, M, r, S, g, K, kr, dt, dr, defined) for g in G]
        out["spectral_abscissa"] = np.stack([p[0] for p in parts], 1)
        out["stability_class"] = np.stack([p[1] for p in parts], 1)
    seconds = time.perf_counter() - t0
    np.savez(argv[1], seconds=seconds, defined=defined, **out)
    print(f"numpy peer: {seconds:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``passive``, ``passivity_index`` and ``passivity_omega`` of every controller kind against an
independent plain-NumPy oracle of Property 1 (SPEC §4; the exact-passivity and
exact-everywhere issues).

The oracle (below, in this file) knows nothing of the kernels under test: it writes each
kind's output admittance from the paper / docs/derivations.md as ``Y(s) = J Q(s)⁻¹ P(s)``
with the matrix polynomials

    force            (32)  Q = s(Ms + B),                P = s(Jᵀ + Kp JᵀS) + Ki JᵀS
    joint_torque     (20)  Q = s(Ms + B),                Y = Q⁻¹ (K's + Ki)         (n × n, no J)
    velocity         (16)  Q = Ms² + (B + Kp)s + Ki,     P = s Jᵀ
    damping_force    (38)  Q = s(Ms + B) + (K's + Ki)𝒫,  P = (K's + Ki) Jᵀ,  𝒫 = Jᵀ𝒟J̃
                           (40) 𝒫 = Jᵀ D J,  (43) 𝒫 = d̃ JᵀSJ
    damping_velocity (47)  Q = Ms² + (B + Kp)s + Ki,     P = s Jᵀ + (Kp s + Ki) W,  W = J̃⁻¹𝒟₋₁
                           (48) + (50) W = a Kp⁻¹ Jᵀ,  "selection" W = a (SJ)⁺

(K' = I + Kp), evaluates ``H(ω) = Y(jω) + Y(jω)ᴴ`` in the orthonormal basis [range J, its
complement] (same eigenvalues), where it is ``[[R Hx Rᵀ, R Q⁻¹Σ], [(R Q⁻¹Σ)ᴴ, 0]]`` with
``J = U R``, ``P = Π Jᵀ + Σ Nᵀ`` and ``Hx = Q⁻¹Π + ΠᴴQ⁻ᴴ = Q⁻¹ (ΠQᴴ + QΠᴴ) Q⁻ᴴ``; the middle
factor is a matrix polynomial in ω whose coefficients are formed once, so the exact
cancellations of the Hermitian part (at ω → 0 next to the PI pole, at ω → ∞ next to the
first Markov parameter) happen in the coefficients and not between large numbers: ν stays
accurate to rounding over 1e-8 … 1e10 rad/s. ν is sampled on a dense log grid over that
range and, for the index, over the sweep's band [ω_1, ω_W]; every local minimum of the
samples that could matter is polished with ``scipy.optimize.minimize_scalar`` (bounded, in
log10 ω). Poles (Re < 0 except s = 0) and the residue at s = 0 (Hermitian PSD) are checked
in closed form. J is the closed form of tests/helpers.py, M the robot model's
(``kdm_sweep.robots.MC2E``, tested against Pinocchio elsewhere).

Where P = Π Jᵀ (every kind but force and the naive "selection" inverse damping with S ≠ I)
H = diag(R Hx Rᵀ, 0) has 6 − n structural zero eigenvalues, so ν = min(μ, 0) with
μ = λ_min/max|λ| of R Hx Rᵀ: ν is exactly 0 where μ > 0. "Rounding-ambiguous" (verdict not
compared) is then judged on μ, i.e. on the part of H that is not structurally zero: a point
is ambiguous when its inf over (0, ∞) of μ (elsewhere ν) lies within 1e-8 of −1e-9.

The oracle is also checked against the paper's closed forms (Prop. 1, Prop. 2 (24),
Prop. 3, the exact scalar form of Prop. 5 for (50), Prop. 4's sufficient condition), so a
disagreement with kdm_sweep points at kdm_sweep.

CI subset (unmarked): one coarse-grid sweep per kind/variant (8 ω points, so most of the
evidence lies off the grid), the reproducers and the basin case embedded in their axes,
and the reproducers on a moved grid (8 points 1e-4 … 1). ``slow``: >= 2,000 defined
points per kind/variant, 22,001 oracle frequencies, and the reproducers on 16 points
1e-2 … 1e4.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import minimize_scalar

import kdm_sweep
from kdm_sweep.robots import MC2E

from helpers import mc2e_J, reduction

JOINTS = ("theta1", "theta2", "d4")
N = len(JOINTS)
IDENTITY = "fx,fy,fz,mx,my,mz"
THETA3 = 0.0

TOL = 1e-9  # Property 1 tolerance on the normalised ν (SPEC §4)
INDEX_ATOL = 1e-8  # passivity_index: the infimum over the band to 1e-8
AMBIGUOUS = 1e-8  # verdicts with |inf ν + TOL| <= this are rounding-ambiguous and not compared (ν of
# the part of H that is not structurally zero: see OracleResult.ambiguous)
MAX_AMBIGUOUS_FRACTION = 0.01
RANK_TOL = 1e-9  # Assumption 1: σ_min/σ_max > 1e-9 (SPEC §6)

OMEGA_LO, OMEGA_HI = 1e-8, 1e10  # the oracle's whole-axis grid (rad/s)
REFINE_MARGIN = 1e-3  # local minima of the samples within this of the best one are polished
MAX_REFINE = 4  # ... at most this many (the lowest) per point and interval

REPRO_POINT = dict(theta1=-0.5, theta2=-0.4, d4=0.08, kp=0.6, b=50.0)
REPRO_DV_KI = 1157.1285523018867  # damping_velocity, (48) + (50), a = 0.01: ν < 0 above ~6.6e3 rad/s
REPRO_DF_KI = 126.79372075471699  # damping_force, (40), D = 100 I: ν < 0 above ~2.2e4 rad/s
BASIN_POINT = dict(theta1=0.2, theta2=-0.4, d4=0.08, kp=0.6, ki=56.603716981132074, b=50.0)
BASIN_SELECTION = "fx,fz,mz"


# =============================================================== variants and sweep files
@dataclass(frozen=True)
class Variant:
    """A controller kind and its [controller] options (README, "Sweep files")."""

    id: str
    kind: str
    options: tuple = ()  # ((key, value), ...) for the [controller] table

    @property
    def opt(self) -> dict:
        return dict(self.options)


VARIANTS = {
    "force": Variant("force", "force"),
    "joint_torque": Variant("joint_torque", "joint_torque"),
    "velocity": Variant("velocity", "velocity"),
    "damping_force_eq40": Variant("damping_force_eq40", "damping_force",
                                  (("dissipation", "eq40"), ("damper", 100.0))),
    "damping_force_eq43": Variant("damping_force_eq43", "damping_force",
                                  (("dissipation", "eq43"), ("damper_reduced", 60.0))),
    "damping_velocity_eq48": Variant("damping_velocity_eq48", "damping_velocity",
                                     (("inverse_damping", "eq48"), ("a", 0.01))),
    "damping_velocity_selection": Variant("damping_velocity_selection", "damping_velocity",
                                          (("inverse_damping", "selection"), ("a", 0.02))),
}
# the slow sweeps use a non-scalar D for (40)
SLOW_VARIANTS = dict(VARIANTS, damping_force_eq40=Variant(
    "damping_force_eq40", "damping_force", (("dissipation", "eq40"), ("damper", (100.0, 80.0, 120.0, 5.0, 4.0, 6.0)))))


def _toml_value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v))


def sweep_text(variant: Variant, axes: dict, omega: tuple, selection="all", name="exact-oracle") -> str:
    """A sweep file (SPEC §7) of the mc2e robot, θ3 frozen, tip / base, no closed loop."""
    lines = ["schema = 1", f'name = "{name}"', "", "[robot]", 'model = "mc2e"',
             'joints = ["theta1", "theta2", "d4"]', f"frozen = {{ theta3 = {THETA3!r} }}", "",
             "[expression]", 'point = "tip"', 'frame = "base"', "", "[controller]", f'kind = "{variant.kind}"']
    lines += [f"{k} = {_toml_value(v)}" for k, v in variant.options]
    lines += ["", "[axes]"]
    lines += [f"{k} = {_toml_value(list(axes[k]))}" for k in (*JOINTS, "kp", "ki", "b")]
    sel = '"all"' if selection == "all" else "[" + ", ".join(
        "[" + ", ".join(f'"{c}"' for c in lab.split(",")) + "]" for lab in selection) + "]"
    start, stop, num = omega
    lines += ["", "[selection]", f"components = {sel}", "", "[frequency]",
              f'omega = {{ start = {start!r}, stop = {stop!r}, num = {int(num)}, spacing = "log" }}', ""]
    return "\n".join(lines)


@functools.lru_cache(maxsize=None)
def run_sweep(text: str):
    """kdm_sweep.run once per sweep text in this test session (each compiles its kernels)."""
    return kdm_sweep.run(text)


# =============================================================== the oracle
@functools.lru_cache(maxsize=None)
def _inertia_fn():
    robot = MC2E(active=JOINTS, frozen=(("theta3", THETA3),))
    return jax.jit(jax.vmap(robot.inertia))


def inertia(qs: np.ndarray) -> np.ndarray:
    """M(q) (n × n) of the robot model for each row q = (θ1, θ2, d4), exactly symmetric."""
    M = np.asarray(_inertia_fn()(jnp.asarray(qs, dtype=jnp.float64)), dtype=float)
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def jacobian(q) -> np.ndarray:
    """J (6 × 3) at the tip, base axes, θ3 frozen: the closed form of tests/helpers.py."""
    t1, t2, d4 = q
    return mc2e_J((t1, t2, THETA3, d4), "tip", "base", JOINTS)


@dataclass
class Coeffs:
    """One point's polynomial data (see the module docstring)."""

    Q: tuple  # Q0, Q1, Q2 (n × n)
    Pi: tuple  # Π0, Π1 (n × n)
    Sig: tuple | None  # Σ0, Σ1 (n × (6 − n)), None where P = Π Jᵀ (structured)
    R: np.ndarray  # J = U R (n × n); the identity for joint_torque
    null: bool  # H has the zero (6 − n) block (every kind but joint_torque)
    pole_at_zero: bool
    residue: np.ndarray | None  # the residue of Y at s = 0, in the basis [U, N]
    D: tuple = field(default=())  # D_m of C(ω) = Σ_m D_m (jω)^m, m = 0..3

    def key(self) -> bytes:
        parts = [*self.Q, *self.Pi, *(self.Sig or ()), self.R]
        if self.residue is not None:
            parts.append(self.residue)
        return b"|".join(np.ascontiguousarray(x).tobytes() for x in parts) + bytes([self.null, self.pole_at_zero])


COEFF_RTOL = 1e-13  # a D_m this small against its terms is rounding of an exact 0


def _hermitian_coeffs(Pi, Q):
    """D_m with ΠQᴴ + QΠᴴ = Σ_m D_m (jω)^m at s = jω: D_m = Σ_{k+l=m} (−1)^l (Π_k Q_lᵀ + Q_k Π_lᵀ),
    symmetric for even m, antisymmetric for odd m (the exact parity is imposed). A D_m at the
    rounding level of its terms (|D_m| <= COEFF_RTOL Σ|Π_k||Q_l|) is set to 0: it is an exact
    cancellation (e.g. D_3 = Π_1 M − M Π_1ᵀ where Π_1 commutes with M, D_1 = B Ki − Ki B), and
    its rounding, multiplied by ω³ or ω, would otherwise fake a sign change at ω ~ 1e19 (or
    ω ~ 1e-19) rad/s that the admittance does not have."""
    n = Q[0].shape[0]
    Pik = list(Pi) + [np.zeros((n, n))] * (3 - len(Pi))
    Qk = list(Q) + [np.zeros((n, n))] * (4 - len(Q))
    out = []
    for m in range(4):
        Dm = np.zeros((n, n))
        scale = 0.0
        for k in range(m + 1):
            l = m - k
            if k < len(Pik) and l < len(Qk):
                Dm = Dm + (-1) ** l * (Pik[k] @ Qk[l].T)
                scale += np.linalg.norm(Pik[k]) * np.linalg.norm(Qk[l])
            if l < len(Pik) and k < len(Qk):
                Dm = Dm + (-1) ** l * (Qk[k] @ Pik[l].T)
                scale += np.linalg.norm(Qk[k]) * np.linalg.norm(Pik[l])
        Dm = 0.5 * (Dm + Dm.T) if m % 2 == 0 else 0.5 * (Dm - Dm.T)
        if np.linalg.norm(Dm) <= COEFF_RTOL * scale:
            Dm = np.zeros((n, n))
        out.append(Dm)
    return tuple(out)


def coefficients(variant: Variant, J, M, kp, ki, b, label) -> Coeffs:
    """The paper's admittance of one point as Y = J Q⁻¹ P, projected on [range J, complement]."""
    n = M.shape[0]
    I = np.eye(n)
    Kp, Ki, B = kp * I, ki * I, b * I
    Kq = I + Kp  # K' = I + Kp
    Rsel = reduction(label)
    S = Rsel.T @ Rsel
    identity = label == IDENTITY
    Uf, Rf = np.linalg.qr(J, mode="complete")
    U, Nn, R = Uf[:, :n], Uf[:, n:], Rf[:n]
    Rinv_T = np.linalg.inv(R).T

    def proj(X, exact=None):
        """(Π-part, Σ-part) of an n × 6 matrix X = Π Jᵀ + Σ Nᵀ; ``exact`` gives the Π-part
        of X = (exact) Jᵀ in closed form (then the Σ-part is exactly 0)."""
        if exact is not None:
            return exact, np.zeros((n, 6 - n))
        return X @ U @ Rinv_T, X @ Nn

    zero = np.zeros((n, n))
    kind, opt = variant.kind, variant.opt
    Sig = None
    if kind == "joint_torque":  # (20): Y_τ = (Ms + B)⁻¹ (K' + Ki/s)
        Q = (zero, B, M)
        Pi = (Ki, Kq)
        coeffs = Coeffs(Q, Pi, None, I, null=False, pole_at_zero=True, residue=np.linalg.solve(B, Ki))
        coeffs.D = _hermitian_coeffs(Pi, Q)
        return coeffs
    if kind == "force":  # (32): Y_w = J (Ms + B)⁻¹ [Jᵀ + (Kp + Ki/s) Jᵀ S]
        piS, sigS = proj(J.T @ S, exact=I if identity else None)
        Q = (zero, B, M)
        Pi = (Ki @ piS, I + Kp @ piS)
        Sig = None if identity else (Ki @ sigS, Kp @ sigS)
    elif kind == "velocity":  # (16), (18): Y_v = J (Ms + B + Kp + Ki/s)⁻¹ Jᵀ
        Q = (Ki, B + Kp, M)
        Pi = (zero, I)
    elif kind == "damping_force":  # (38): Y_D = J [I + Y_τ Jᵀ𝒟J̃]⁻¹ Y_τ Jᵀ
        if opt["dissipation"] == "eq40":  # 𝒟 = D J J̃⁻¹: Jᵀ𝒟J̃ = Jᵀ D J (41)
            D = np.diag(np.broadcast_to(np.asarray(opt["damper"], dtype=float), (6,)))
            Pd = J.T @ D @ J
        else:  # (43) 𝒟 = Rᵀ D̃, D̃ = d̃ I: Jᵀ𝒟J̃ = d̃ Jᵀ S J (44)
            Pd = opt["damper_reduced"] * (J.T @ S @ J)
        Pd = 0.5 * (Pd + Pd.T)
        Q = (Ki @ Pd, B + Kq @ Pd, M)
        Pi = (Ki, Kq)
    elif kind == "damping_velocity":  # (47): Y = J Y_q̇ [Jᵀ + C J̃⁻¹ 𝒟₋₁]
        a = opt["a"]
        if opt["inverse_damping"] == "eq48":  # 𝒟₋₁ = J̃ A Jᵀ, A = a Kp⁻¹ (50): W = A Jᵀ
            piW, sigW = proj(None, exact=a * np.linalg.inv(Kp))
        elif identity:  # "selection", S = I: W = a J⁺ = a (JᵀJ)⁻¹ Jᵀ
            piW, sigW = proj(None, exact=a * np.linalg.inv(R.T @ R))
        else:  # "selection": 𝒟₋₁ = a R, W = a J̃⁻¹ R = a (SJ)⁺
            piW, sigW = proj(a * np.linalg.solve(Rsel @ J, Rsel))
        Q = (Ki, B + Kp, M)
        Pi = (Ki @ piW, I + Kp @ piW)
        if not (opt["inverse_damping"] == "eq48" or identity):
            Sig = (Ki @ sigW, Kp @ sigW)
    else:  # pragma: no cover
        raise ValueError(kind)
    residue = None
    if kind == "force":  # Res_{s=0} Y = J B⁻¹ Ki Jᵀ S, in the basis [U, N]
        K0 = np.zeros((6, 6))
        K0[:n, :n] = R @ np.linalg.solve(B, Pi[0]) @ R.T
        if Sig is not None:
            K0[:n, n:] = R @ np.linalg.solve(B, Sig[0])
        residue = K0
    coeffs = Coeffs(Q, Pi, Sig, R, null=True, pole_at_zero=kind == "force", residue=residue)
    coeffs.D = _hermitian_coeffs(Pi, Q)
    return coeffs


def poles(c: Coeffs) -> np.ndarray:
    """The finite poles of Y other than s = 0: the roots of det Q (s = 0 removed)."""
    Q0, Q1, Q2 = c.Q
    n = Q0.shape[0]
    if c.pole_at_zero:  # Q = s (Q2 s + Q1)
        return np.linalg.eigvals(-np.linalg.solve(Q2, Q1))
    comp = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(Q2, Q0), -np.linalg.solve(Q2, Q1)]])
    return np.linalg.eigvals(comp)


def poles_ok(c: Coeffs) -> bool:
    """Every finite pole of Y other than s = 0 has Re < 0."""
    return bool(np.all(poles(c).real < 0))


def residue_ok(c: Coeffs) -> bool:
    """The residue at s = 0 (where there is a pole) is Hermitian PSD, to TOL relative."""
    K = c.residue
    if K is None:
        return True
    scale = np.linalg.norm(K, 2)
    if np.linalg.norm(K - K.T, 2) > TOL * scale:
        return False
    return bool(np.linalg.eigvalsh(0.5 * (K + K.T))[0] >= -TOL * scale)


class Oracle:
    """The points of a sweep with their polynomial data, stacked for batched evaluation."""

    def __init__(self, coeffs: list[Coeffs]):
        self.coeffs = coeffs
        self.P = len(coeffs)
        stack = lambda f: np.stack([f(c) for c in coeffs]) if coeffs else None  # noqa: E731
        self.Q = [stack(lambda c, k=k: c.Q[k]) for k in range(3)]
        self.D = [stack(lambda c, m=m: c.D[m]) for m in range(4)]
        self.R = stack(lambda c: c.R)
        self.null = np.array([c.null for c in coeffs])
        self.structured = np.array([c.Sig is None for c in coeffs])
        n = coeffs[0].Q[0].shape[0]
        z = np.zeros((n, 6 - n))
        self.Sig = [stack(lambda c, k=k: c.Sig[k] if c.Sig is not None else z) for k in range(2)]

    def objective(self, idx, w):
        """f(ω) for the points idx (P') at frequencies w (P', W): ν where H has off-diagonal
        blocks; μ = λ_min/max|λ| of R Hx Rᵀ where H = diag(R Hx Rᵀ, 0) (then ν = min(μ, 0))."""
        idx = np.asarray(idx)
        w = np.asarray(w, dtype=float)
        out = np.empty(w.shape)
        chunk = max(1, 200_000 // max(1, w.shape[1]))
        for lo in range(0, len(idx), chunk):
            sl = slice(lo, lo + chunk)
            out[sl] = self._objective(idx[sl], w[sl])
        return out

    def _objective(self, idx, w):
        mm = functools.partial(np.einsum, "...ij,...jk->...ik")  # batched small matmul
        g = lambda X: X[idx][:, None]  # noqa: E731  (P', 1, ., .) against w (P', W, 1, 1)
        om = w[..., None, None]
        om2 = om * om
        shape = w.shape + self.Q[0].shape[-2:]
        Qs = np.empty(shape, dtype=complex)  # Q(jω) = Q0 − ω² Q2 + jω Q1
        Qs.real = g(self.Q[0]) - om2 * g(self.Q[2])
        Qs.imag = om * g(self.Q[1])
        C = np.empty(shape, dtype=complex)  # C(ω) = Σ D_m (jω)^m = D0 − ω² D2 + j(ω D1 − ω³ D3)
        C.real = g(self.D[0]) - om2 * g(self.D[2])
        C.imag = om * (g(self.D[1]) - om2 * g(self.D[3]))
        G = mm(g(self.R), np.linalg.inv(Qs))  # R Q⁻¹
        A = mm(mm(G, C), np.conj(np.swapaxes(G, -1, -2)))  # R Hx Rᵀ = R Q⁻¹ C Q⁻ᴴ Rᵀ
        A = 0.5 * (A + np.conj(np.swapaxes(A, -1, -2)))
        res = np.empty(w.shape)
        st = self.structured[idx]
        if st.any():
            lam = np.linalg.eigvalsh(A[st])
            scale = np.maximum(np.abs(lam[..., 0]), np.abs(lam[..., -1]))
            res[st] = np.where(scale > 0, lam[..., 0] / np.where(scale > 0, scale, 1.0), 0.0)
        if (~st).any():
            u = ~st
            n = A.shape[-1]
            Sig = np.empty(w[u].shape + self.Sig[0].shape[-2:], dtype=complex)  # Σ0 + jω Σ1
            Sig.real = g(self.Sig[0])[u]
            Sig.imag = om[u] * g(self.Sig[1])[u]
            Bm = mm(G[u], Sig)  # R Q⁻¹ Σ
            H = np.zeros(A[u].shape[:-2] + (6, 6), dtype=complex)
            H[..., :n, :n] = A[u]
            H[..., :n, n:] = Bm
            H[..., n:, :n] = np.conj(np.swapaxes(Bm, -1, -2))
            lam = np.linalg.eigvalsh(H)
            scale = np.maximum(np.abs(lam[..., 0]), np.abs(lam[..., -1]))
            res[u] = np.where(scale > 0, lam[..., 0] / np.where(scale > 0, scale, 1.0), 0.0)
        return res

    def nu(self, idx, w):
        """ν(ω) = λ_min(H)/max|λ(H)| (SPEC §4)."""
        f = self.objective(idx, w)
        return np.where(self.null[np.asarray(idx)][:, None], np.minimum(f, 0.0), f)

    def _nu_scalar(self, i):
        return lambda x: float(self.objective([i], np.array([[10.0 ** x]]))[0, 0])

    def infimum(self, idx, grid, lo, hi, skip_below=None):
        """inf of f over [lo, hi] per point: samples on ``grid`` (sorted, inside [lo, hi]),
        then minimize_scalar (bounded, in log10 ω) around the local minima of the samples
        that lie within REFINE_MARGIN of the best. Returns (inf f, argmin ω).
        ``skip_below``: no polishing where the best sample is already below it (the verdict
        is decided), nor where it is above REFINE_MARGIN (it cannot reach −TOL) — for the
        sign of the infimum only."""
        idx = np.asarray(idx)
        grid = np.asarray(grid, dtype=float)
        f = self.objective(idx, np.broadcast_to(grid, (len(idx), len(grid))))
        x = np.log10(grid)
        best = f.min(axis=1)
        where = grid[f.argmin(axis=1)]
        for p, i in enumerate(idx):
            fp = f[p]
            if best[p] <= -1.0 + 1e-15 or (skip_below is not None and best[p] < skip_below):
                continue  # ν >= −1: nothing lower to find; or the verdict is already decided
            if (self.null[i] or skip_below is not None) and best[p] > REFINE_MARGIN:
                continue  # well above 0 at every sample: ν = min(μ, 0) = 0, or far from −TOL
            left = np.r_[np.inf, fp[:-1]]
            right = np.r_[fp[1:], np.inf]
            flat = (np.abs(left - fp) <= 1e-12) & (np.abs(right - fp) <= 1e-12)  # asymptotes, plateaus
            cand = np.flatnonzero((fp <= left) & (fp <= right) & (fp <= best[p] + REFINE_MARGIN) & ~flat)
            cand = cand[np.argsort(fp[cand], kind="stable")][:MAX_REFINE]
            fun = self._nu_scalar(i)
            for k in cand:
                a, b = x[max(k - 1, 0)], x[min(k + 1, len(x) - 1)]
                if b <= a:
                    continue
                r = minimize_scalar(fun, bounds=(a, b), method="bounded", options={"xatol": 1e-10, "maxiter": 200})
                if r.fun < best[p]:
                    best[p], where[p] = r.fun, 10.0 ** r.x
        return best, where


def log_grid(lo, hi, per_decade):
    num = max(int(round(per_decade * math.log10(hi / lo))) + 1, 3)
    g = np.logspace(math.log10(lo), math.log10(hi), num)
    g[0], g[-1] = lo, hi
    return g


@dataclass
class OracleResult:
    defined: np.ndarray  # Assumption 1 holds (ν defined)
    passive: np.ndarray  # Property 1 verdict (float, NaN where undefined)
    inf_all: np.ndarray  # inf ν over (0, ∞) (an upper bound where the verdict was already clear)
    index: np.ndarray  # inf ν over [ω_1, ω_W]
    where: np.ndarray  # its argmin
    poles: np.ndarray
    residue: np.ndarray
    oracle: Oracle
    flat: np.ndarray  # position of each defined point in the flattened sweep arrays
    which: np.ndarray  # the oracle's (deduplicated) point of each of them
    ambiguous: np.ndarray  # |inf f + TOL| <= AMBIGUOUS (poles and residue fine): verdict not compared
    uidx: np.ndarray  # the oracle's point of each sweep point (−1 where undefined)


def assumption1(J, label):
    def ok(X):
        sv = np.linalg.svd(X, compute_uv=False)
        return sv[-1] > RANK_TOL * sv[0]
    Rsel = reduction(label)
    return ok(J) and ok(Rsel @ J)


DIMS = (*JOINTS, "kp", "ki", "b", "selection")
ALL_LABELS = tuple(",".join(c) for c in itertools.combinations(("fx", "fy", "fz", "mx", "my", "mz"), N)) + (IDENTITY,)


@dataclass(frozen=True)
class Sweep:
    """A sweep file and what the oracle needs of it."""

    variant: Variant
    axes: tuple  # ((name, (values...)), ...) for JOINTS, kp, ki, b
    omega: tuple  # (start, stop, num), log spacing
    labels: tuple  # the selections (ALL_LABELS for "all")
    per_decade: float  # the oracle's sampling density

    @property
    def text(self) -> str:
        sel = "all" if self.labels == ALL_LABELS else list(self.labels)
        return sweep_text(self.variant, dict(self.axes), self.omega, sel)

    @property
    def coords(self) -> list:
        ax = dict(self.axes)
        labels = (IDENTITY,) if self.variant.kind == "joint_torque" else self.labels
        return [np.asarray(ax[d], dtype=float) for d in DIMS[:-1]] + [np.asarray(labels)]

    @property
    def omega_grid(self) -> np.ndarray:
        start, stop, num = self.omega
        return np.logspace(math.log10(start), math.log10(stop), int(num))


def make_sweep(variant, rng, counts, fixed=None, omega=(1e-2, 10.0, 8), labels=ALL_LABELS, per_decade=None):
    """Random axes: counts[name] values per axis (joint values uniform over the typical ranges
    of SPEC §2, kp and ki log-uniform over 0.1 … 3000, b log-uniform over 5 … 200), the values
    of ``fixed`` included."""
    fixed = fixed or {}
    draw = {"theta1": lambda k: rng.uniform(-0.7, 0.7, k), "theta2": lambda k: rng.uniform(-0.7, 0.7, k),
            "d4": lambda k: rng.uniform(0.02, 0.15, k), "kp": lambda k: 10 ** rng.uniform(-1, math.log10(3000), k),
            "ki": lambda k: 10 ** rng.uniform(-1, math.log10(3000), k), "b": lambda k: 10 ** rng.uniform(0.7, 2.3, k)}
    axes = []
    for name in (*JOINTS, "kp", "ki", "b"):
        vals = list(np.atleast_1d(fixed.get(name, [])).astype(float))
        k = counts[name] - len(vals)
        vals += [float(np.float64(v)) for v in draw[name](max(k, 0))]
        axes.append((name, tuple(sorted(set(vals)))))
    return Sweep(variant, tuple(axes), omega, labels, per_decade or CI_PER_DECADE)


def evaluate(sweep: Sweep) -> OracleResult:
    """The oracle on every point of the sweep's (joints, kp, ki, b, selection) grid."""
    return _evaluate(sweep)


@functools.lru_cache(maxsize=None)
def _evaluate(sweep: Sweep) -> OracleResult:
    variant, per_decade = sweep.variant, sweep.per_decade
    coords = sweep.coords
    pts, shape = list(itertools.product(*coords)), tuple(len(c) for c in coords)
    omega = sweep.omega_grid
    w1, wW = float(omega[0]), float(omega[-1])
    configs = sorted({tuple(float(x) for x in p[:3]) for p in pts})
    Ms = dict(zip(configs, inertia(np.array(configs, dtype=float))))
    Js = {q: jacobian(q) for q in configs}
    total = len(pts)
    defined = np.zeros(total, bool)
    coeffs, flat, which, seen = [], [], [], {}
    for k, (t1, t2, d4, kp, ki, b, label) in enumerate(pts):
        q = (float(t1), float(t2), float(d4))
        if not assumption1(Js[q], str(label)):
            continue
        defined[k] = True
        c = coefficients(variant, Js[q], Ms[q], float(kp), float(ki), float(b), str(label))
        key = c.key()  # points with the same admittance (e.g. selections that only enter the mask)
        if key not in seen:
            seen[key] = len(coeffs)
            coeffs.append(c)
        which.append(seen[key])
        flat.append(k)
    orc = Oracle(coeffs)
    flat = np.array(flat, dtype=int)
    which = np.array(which, dtype=int)
    idx = np.arange(orc.P)
    pole_sets = [poles(c) for c in coeffs]
    poles_ = np.array([bool(np.all(p.real < 0)) for p in pole_sets])
    # the whole-axis grid: [OMEGA_LO, OMEGA_HI], widened to 3 decades beyond every pole, plus
    # far points (the asymptotes; the evaluation has no cancellation there)
    mags = np.abs(np.concatenate(pole_sets))
    mags = mags[mags > 0]
    lo = min(OMEGA_LO, 1e-3 * mags.min()) if mags.size else OMEGA_LO
    hi = max(OMEGA_HI, 1e3 * mags.max()) if mags.size else OMEGA_HI
    far = np.array([1e-30, 1e-20, 1e20, 1e30])
    resid = np.array([residue_ok(c) for c in coeffs])
    # the band [ω_1, ω_W]: dense samples, the sweep's own grid, polished minima
    band = np.unique(np.r_[log_grid(w1, wW, per_decade), omega])
    band = band[(band >= w1) & (band <= wW)]
    f_band, where = orc.infimum(idx, band, w1, wW)
    # the whole axis (0, ∞): a coarse screen first (inf ν <= any sample: where a sample is
    # already clearly below −TOL the verdict is decided), then dense samples over
    # [OMEGA_LO, OMEGA_HI] and the band, polished, where it is not
    decided = -TOL - 2 * AMBIGUOUS
    coarse = np.r_[far[:2], log_grid(lo, hi, 10), far[2:]]
    f_all = np.minimum(orc.objective(idx, np.broadcast_to(coarse, (len(idx), len(coarse)))).min(axis=1), f_band)
    open_ = np.flatnonzero(f_all >= decided)
    if len(open_):
        full = log_grid(lo, hi, per_decade)
        full = np.unique(np.r_[far, full[(full < w1) | (full > wW)], w1, wW])  # the band's inf is f_band
        f_open, _ = orc.infimum(open_, full, full[0], full[-1], skip_below=decided)
        f_all[open_] = np.minimum(f_all[open_], f_open)
    nullb = orc.null
    index = np.where(nullb, np.minimum(f_band, 0.0), f_band)
    inf_all = np.where(nullb, np.minimum(f_all, 0.0), f_all)
    verdict = poles_ & resid & (inf_all >= -TOL)

    def full_array(v, fill=np.nan):
        out = np.full(total, fill, dtype=float)
        out[flat] = np.asarray(v)[which]
        return out.reshape(shape)

    # ambiguity is judged on the part of H that is not structurally zero: where H = diag(R Hx Rᵀ, 0)
    # ν = min(μ, 0) is exactly 0 wherever μ > 0, and only μ near −TOL is a rounding question
    ambiguous = poles_ & resid & (np.abs(f_all + TOL) <= AMBIGUOUS)
    uidx = np.full(total, -1, dtype=int)
    uidx[flat] = which
    return OracleResult(defined.reshape(shape), full_array(verdict.astype(float)), full_array(inf_all),
                        full_array(index), full_array(where), full_array(poles_.astype(float)),
                        full_array(resid.astype(float)), orc, flat, which,
                        full_array(ambiguous.astype(float), 0.0).astype(bool), uidx.reshape(shape))


def dataset_array(ds, name, sweep: Sweep):
    """A variable of kdm_sweep's result on the sweep's grid, dims in the order of DIMS
    (without selection for the variables that have none)."""
    da = ds[name]
    if "selection" in da.dims:
        da = da.sel(selection=list(sweep.coords[-1]))
    dims = [d for d in DIMS if d in da.dims]
    return np.asarray(da.transpose(*dims).values, dtype=float)


def describe(sweep: Sweep, pos, **columns) -> str:
    """One line per point: its coordinates and the given arrays' values there."""
    lines = []
    for p in pos[:12]:
        p = tuple(int(i) for i in p)
        where = ", ".join(f"{d}={sweep.coords[k][p[k]]!s}" if d == "selection" else f"{d}={sweep.coords[k][p[k]]:.17g}"
                          for k, d in enumerate(DIMS))
        vals = ", ".join(f"{name}={np.asarray(arr)[p]:.10g}" for name, arr in columns.items())
        lines.append(f"  {where}: {vals}")
    more = f"\n  ... and {len(pos) - 12} more" if len(pos) > 12 else ""
    return "\n".join(lines) + more


# =============================================================== the sweeps
CI_PER_DECADE = 2000 / math.log10(OMEGA_HI / OMEGA_LO)  # 2,001 oracle frequencies over the whole axis
SLOW_PER_DECADE = 22000 / math.log10(OMEGA_HI / OMEGA_LO)  # 22,001
CI_COUNTS = dict(theta1=2, theta2=2, d4=1, kp=2, ki=4, b=1)  # 32 x 21 selections
JT_CI_COUNTS = dict(theta1=3, theta2=3, d4=2, kp=3, ki=6, b=1)  # joint_torque has no selection axis: 324
SLOW_COUNTS = dict(theta1=4, theta2=3, d4=2, kp=2, ki=6, b=1)  # 288 x 21
JT_SLOW_COUNTS = dict(theta1=6, theta2=5, d4=3, kp=4, ki=6, b=1)  # 2,160
MIN_DEFINED = {"ci": 150, "slow": 2000}
EMBEDDED_REPRODUCER = {"damping_velocity_eq48": REPRO_DV_KI, "damping_force_eq40": REPRO_DF_KI}
SEEDS = {vid: 20_100 + k for k, vid in enumerate(VARIANTS)}


@functools.lru_cache(maxsize=None)
def ci_sweep(vid: str) -> Sweep:
    """The CI sweep of a variant: 8 ω points; the force sweep holds the basin point (and its
    ω grid 1e-3 … 1e4), the damping sweeps (48) and (40) their reproducer."""
    v = VARIANTS[vid]
    rng = np.random.default_rng(SEEDS[vid])
    counts = JT_CI_COUNTS if v.kind == "joint_torque" else CI_COUNTS
    if vid == "force":
        return make_sweep(v, rng, counts, fixed={k: [x] for k, x in BASIN_POINT.items()}, omega=(1e-3, 1e4, 8))
    if vid in EMBEDDED_REPRODUCER:
        fixed = dict({k: [x] for k, x in REPRO_POINT.items()}, ki=[EMBEDDED_REPRODUCER[vid]])
        return make_sweep(v, rng, counts, fixed=fixed)
    return make_sweep(v, rng, counts)


@functools.lru_cache(maxsize=None)
def slow_sweep(vid: str) -> Sweep:
    v = SLOW_VARIANTS[vid]
    rng = np.random.default_rng(SEEDS[vid] + 500)
    counts = JT_SLOW_COUNTS if v.kind == "joint_torque" else SLOW_COUNTS
    return make_sweep(v, rng, counts, per_decade=SLOW_PER_DECADE)


def case(vid: str, size: str):
    """(sweep, kdm_sweep's Dataset, the oracle's result) of a variant's CI or slow sweep."""
    sweep = ci_sweep(vid) if size == "ci" else slow_sweep(vid)
    ds = run_sweep(sweep.text)
    for k, d in enumerate(DIMS[:-1]):
        np.testing.assert_array_equal(np.asarray(ds[d].values, dtype=float), sweep.coords[k], err_msg=d)
    np.testing.assert_allclose(np.asarray(ds["omega"].values), sweep.omega_grid, rtol=1e-13)
    return sweep, ds, evaluate(sweep)


SIZES = ["ci", pytest.param("slow", marks=pytest.mark.slow)]
VIDS = list(VARIANTS)


# =============================================================== case 1: random points
def check_mask(sweep, ds, o, size):
    """``passive`` is NaN exactly where Assumption 1 fails (rank J = rank RJ = n), and the sweep
    has enough defined points for the other checks."""
    P = dataset_array(ds, "passive", sweep)
    bad = np.argwhere(np.isnan(P) == o.defined)
    if bad.size:
        return [f"{len(bad)} points with (passive is NaN) != (Assumption 1 fails):\n"
                + describe(sweep, bad, passive=P, oracle_defined=o.defined)]
    if o.defined.sum() < MIN_DEFINED[size]:
        return [f"only {int(o.defined.sum())} defined points"]
    return []


def check_verdict(sweep, ds, o):
    """Property 1 over the whole axis: ``passive`` = poles, residue at 0 and ν(ω) >= −1e-9 for
    every ω > 0, on every defined point but the rounding-ambiguous ones (< 1 %)."""
    out = []
    P = dataset_array(ds, "passive", sweep)
    I = dataset_array(ds, "passivity_index", sweep)
    n_amb, n_def = int(o.ambiguous.sum()), int(o.defined.sum())
    if not n_amb < MAX_AMBIGUOUS_FRACTION * n_def:
        out.append(f"{n_amb} of {n_def} points rounding-ambiguous")
    check = o.defined & ~o.ambiguous
    bad = np.argwhere(check & (P != o.passive))
    if bad.size:
        out.append(f"passive: {len(bad)} of {int(check.sum())} verdicts differ from the oracle "
                   f"(oracle_inf_nu: its inf of ν over (0, ∞), an upper bound where it is clearly < −1e-9):\n"
                   + describe(sweep, bad, passive=P, oracle=o.passive, oracle_inf_nu=o.inf_all, poles_ok=o.poles,
                              residue_ok=o.residue, index=I, oracle_index=o.index))
    return out


def check_index(sweep, ds, o):
    """``passivity_index`` = inf of ν over the closed band [ω_1, ω_W], to 1e-8, everywhere defined."""
    I = dataset_array(ds, "passivity_index", sweep)
    W = dataset_array(ds, "passivity_omega", sweep)
    bad = np.argwhere(o.defined & ~(np.abs(I - o.index) <= INDEX_ATOL))
    if bad.size:
        return [f"passivity_index: {len(bad)} of {int(o.defined.sum())} off by > {INDEX_ATOL}:\n"
                + describe(sweep, bad, index=I, oracle_index=o.index, diff=I - o.index, omega=W,
                           oracle_omega=o.where)]
    return []


def check_omega(sweep, ds, o):
    """``passivity_omega`` lies in the band and the oracle's ν there is ``passivity_index`` (1e-8)."""
    I = dataset_array(ds, "passivity_index", sweep)
    W = dataset_array(ds, "passivity_omega", sweep)
    w1, wW = sweep.omega_grid[0], sweep.omega_grid[-1]
    d = o.defined
    outside = np.argwhere(d & ~((W >= w1 * (1 - 1e-12)) & (W <= wW * (1 + 1e-12))))
    if outside.size:
        return [f"passivity_omega outside [{w1}, {wW}] on {len(outside)} points:\n"
                + describe(sweep, outside, omega=W, index=I)]
    nu_at = np.full(I.shape, np.nan)
    nu_at[d] = o.oracle.nu(o.uidx[d], W[d][:, None])[:, 0]
    bad = np.argwhere(d & ~(np.abs(nu_at - I) <= INDEX_ATOL))
    if bad.size:
        return [f"passivity_omega: {len(bad)} points where the oracle's ν(passivity_omega) != passivity_index:\n"
                + describe(sweep, bad, index=I, oracle_nu_at_omega=nu_at, omega=W, oracle_index=o.index,
                           oracle_omega=o.where)]
    return []


# Known faults: none (issue 23: damping_force (43) was called non-passive at slow stable poles,
# -7.7e-6 beside -2.4e4, that a pole tolerance of 1e-9 x |λ|max put on the axis).
_KNOWN: dict = {}


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("vid", [pytest.param(v, marks=pytest.mark.xfail(reason=_KNOWN[v], strict=False))
                                 if v in _KNOWN else v for v in VIDS])
def test_random_sweep_against_oracle(vid, size):
    """Case 1, one kdm_sweep run per kind/variant (CI: 8 ω points, so that most of the evidence
    lies off the grid): Assumption 1 mask, ``passive`` (whole axis), ``passivity_index`` (band,
    1e-8), ``passivity_omega`` (attains it). All four are checked before failing."""
    sweep, ds, o = case(vid, size)
    failures = check_mask(sweep, ds, o, size)
    if not failures:
        failures += check_verdict(sweep, ds, o) + check_index(sweep, ds, o) + check_omega(sweep, ds, o)
    assert not failures, f"{vid} ({size}, {int(o.defined.sum())} defined points):\n" + "\n".join(failures)


# =============================================================== case 2: the reproducers
REPRO_CROSSING = {"damping_velocity_eq48": 6.6e3, "damping_force_eq40": 2.2e4}  # rad/s, ν < 0 above


def _single_point(vid, ki, omega):
    axes = tuple((k, (float(REPRO_POINT[k]),)) for k in JOINTS) + (
        ("kp", (REPRO_POINT["kp"],)), ("ki", (float(ki),)), ("b", (REPRO_POINT["b"],)))
    return Sweep(VARIANTS[vid], axes, omega, (IDENTITY,), CI_PER_DECADE)


@pytest.mark.parametrize("vid", list(EMBEDDED_REPRODUCER))
def test_reproducer_is_not_passive(vid):
    """mc2e, θ3 = 0, tip / base, θ1 = −0.5, θ2 = −0.4, d4 = 0.08, Kp = 0.6 I, B = 50 I, S = I,
    ω grid 8 points 1e-2 … 10: ν >= 0 on the band, ν < 0 only above ~6.6e3 rad/s ((48), a = 0.01,
    ki = 1157.13) or ~2.2e4 rad/s ((40), D = 100 I, ki = 126.79): ``passive`` = 0 (and
    ``prop5_exact`` = 0 for (48))."""
    sweep, ds, o = case(vid, "ci")
    ki = EMBEDDED_REPRODUCER[vid]
    at = dict(REPRO_POINT, ki=ki)
    # the oracle: the crossing is where it is said to be, far above the band
    sw1 = _single_point(vid, ki, (1e-2, 10.0, 8))
    r1 = evaluate(sw1)
    i = int(r1.uidx.ravel()[0])
    w = np.logspace(-8, 10, 18001)
    nu = r1.oracle.nu([i], w[None])[0]
    neg = w[nu < -TOL]
    assert neg.size and r1.passive.ravel()[0] == 0.0
    assert abs(neg[0] / REPRO_CROSSING[vid] - 1) < 0.1, neg[0]
    assert nu[w < neg[0]].min() >= -TOL and nu[w > 1.2 * neg[0]].max() < -TOL  # one crossing, then < 0
    assert r1.index.ravel()[0] >= -TOL  # the band [1e-2, 10] alone says passive
    p = float(ds["passive"].sel(selection=IDENTITY, **at))
    assert p == 0.0, f"passive = {p} at the reproducer (oracle: ν < −1e-9 above {neg[0]:.4g} rad/s, ν(1e6) = " \
                     f"{r1.oracle.nu([i], np.array([[1e6]]))[0, 0]:.3g})"
    if vid == "damping_velocity_eq48":
        e = float(ds["prop5_exact"].sel(**at))
        assert e == 0.0, f"prop5_exact = {e} at the reproducer"


MOVED_GRIDS = [(vid, g) for vid in EMBEDDED_REPRODUCER for g in ((1e-4, 1.0, 8), (1e-2, 1e4, 16))]


@pytest.mark.parametrize("vid,omega", [pytest.param(v, g, marks=[pytest.mark.slow] if g[2] == 16 else [],
                                                    id=f"{v}-{g[0]:g}-{g[1]:g}-{g[2]}") for v, g in MOVED_GRIDS])
def test_reproducer_verdict_does_not_depend_on_the_grid(vid, omega):
    """The reproducers with the ω grid moved (8 points 1e-4 … 1; 16 points 1e-2 … 1e4): still
    ``passive`` = 0 (``prop5_exact`` = 0); index and its ω as the oracle's on the new band."""
    ki = EMBEDDED_REPRODUCER[vid]
    sweep = _single_point(vid, ki, omega)
    ds = run_sweep(sweep.text)
    o = evaluate(sweep)
    P = dataset_array(ds, "passive", sweep).ravel()[0]
    I = dataset_array(ds, "passivity_index", sweep).ravel()[0]
    W = dataset_array(ds, "passivity_omega", sweep).ravel()[0]
    assert o.passive.ravel()[0] == 0.0
    assert P == 0.0, f"passive = {P} on the grid {omega} (index {I:.6g} at {W:.6g} rad/s)"
    if vid == "damping_velocity_eq48":
        assert float(ds["prop5_exact"].values.ravel()[0]) == 0.0
    assert abs(I - o.index.ravel()[0]) <= INDEX_ATOL, (I, o.index.ravel()[0])
    nu_w = o.oracle.nu([int(o.uidx.ravel()[0])], np.array([[W]]))[0, 0]
    assert abs(nu_w - I) <= INDEX_ATOL, (W, nu_w, I)


# =============================================================== case 3: the basin
def test_basin_index_is_minus_one():
    """force, θ1 = 0.2, θ2 = −0.4, d4 = 0.08, Kp = 0.6 I, ki = 56.60, B = 50 I, S = fx,fz,mz, ω grid
    8 points 1e-3 … 1e4: ν = −1 on 4.7 … 7 rad/s, between grid points: ``passivity_index`` = −1."""
    sweep, ds, o = case("force", "ci")
    at = dict(BASIN_POINT, selection=BASIN_SELECTION)
    pos = tuple(int(np.flatnonzero(sweep.coords[k] == (at[d] if d != "selection" else BASIN_SELECTION))[0])
                for k, d in enumerate(DIMS))
    i = int(o.uidx[pos])
    w = np.linspace(4.8, 7.0, 45)
    assert np.all(o.oracle.nu(np.full(len(w), i), w[:, None])[:, 0] <= -1 + 1e-12)
    assert abs(o.index[pos] + 1) <= 1e-12
    grid = sweep.omega_grid
    assert o.oracle.nu(np.full(len(grid), i), grid[:, None])[:, 0].min() > -1 + 1e-5  # off the grid
    I = float(ds["passivity_index"].sel(**at))
    W = float(ds["passivity_omega"].sel(**at))
    assert abs(I + 1) <= INDEX_ATOL, f"passivity_index = {I!r} at {W:.6g} rad/s, expected −1"


# =============================================================== case 4: Prop. 5, exactly
@pytest.mark.parametrize("size", SIZES)
def test_prop5_exact_equals_passive(size):
    """damping_velocity with (48) and (50), A = a Kp⁻¹: ``passive`` (S = I) = ``prop5_exact`` on
    every defined point."""
    sweep, ds, o = case("damping_velocity_eq48", size)
    P = dataset_array(ds, "passive", sweep)[..., -1]
    assert sweep.coords[-1][-1] == IDENTITY
    E = dataset_array(ds, "prop5_exact", sweep)
    d = ~np.isnan(P)
    assert d.sum() > 0
    bad = np.argwhere(d & (P != E))
    pos = [tuple(b) + (len(sweep.coords[-1]) - 1,) for b in bad]
    assert not bad.size, f"{len(bad)} of {int(d.sum())} points with passive != prop5_exact:\n" + describe(
        sweep, pos, passive=dataset_array(ds, "passive", sweep), oracle=o.passive,
        prop5_exact=np.broadcast_to(E[..., None], o.passive.shape))


# =============================================================== the oracle against the paper
def _closed_form(vid, sweep, o):
    """The verdict the paper's propositions give in closed form (NaN: no closed form), and a
    relative margin to the threshold (points within 1e-6 of it are not compared)."""
    coords = sweep.coords
    shape = o.passive.shape
    expected = np.full(shape, np.nan)
    margin = np.full(shape, np.inf)
    configs = {}
    for pos in itertools.product(*(range(s) for s in shape)):
        if not o.defined[pos]:
            continue
        t1, t2, d4, kp, ki, b = (float(coords[k][pos[k]]) for k in range(6))
        label = str(coords[6][pos[6]])
        q = (t1, t2, d4)
        if q not in configs:
            configs[q] = (np.linalg.eigvalsh(inertia(np.array([q]))[0])[-1], jacobian(q))
        smax, J = configs[q]
        S = reduction(label).T @ reduction(label)
        c1 = np.linalg.norm(S @ J - J) <= 1e-12 * np.linalg.norm(J)
        prop2 = b * (kp + 1) / ki - smax  # (24)
        if vid == "joint_torque" or (vid == "force" and c1):  # Prop. 2; Prop. 3 with C1
            expected[pos], margin[pos] = float(prop2 >= 0), abs(prop2) / smax
        elif vid == "force":  # Prop. 3: C1 fails
            expected[pos] = 0.0
        elif vid == "velocity":  # Prop. 1
            expected[pos] = 1.0
        elif vid == "damping_velocity_eq48":  # (50), scalar gains: ki <= (1+a)(b+kp)kp / (a σ_max(M))
            a = sweep.variant.opt["a"]
            lim = (1 + a) * (b + kp) * kp / (a * smax)
            expected[pos], margin[pos] = float(ki <= lim), abs(ki - lim) / lim
        elif vid.startswith("damping_force") and prop2 >= 0:  # Prop. 4 (sufficient): Y_τ passive, Jᵀ𝒟J̃ ≻ 0
            expected[pos], margin[pos] = 1.0, prop2 / smax
    return expected, margin


@pytest.mark.parametrize("size", SIZES)
@pytest.mark.parametrize("vid", ["force", "joint_torque", "velocity", "damping_force_eq40", "damping_force_eq43",
                                 "damping_velocity_eq48"])
def test_oracle_agrees_with_the_propositions(vid, size):
    """The oracle itself (no kdm_sweep run): its verdict is Prop. 1 (velocity), Prop. 2 (24)
    (joint_torque), Prop. 3 (force), the exact scalar form of Prop. 5 for (50), and Prop. 4's
    sufficient condition (damping_force), away from the thresholds."""
    sweep = ci_sweep(vid) if size == "ci" else slow_sweep(vid)
    o = evaluate(sweep)
    expected, margin = _closed_form(vid, sweep, o)
    check = ~np.isnan(expected) & (margin > 1e-6) & ~o.ambiguous
    assert check.sum() > 0
    bad = np.argwhere(check & (o.passive != expected))
    assert not bad.size, f"oracle != closed form on {len(bad)} points:\n" + describe(
        sweep, bad, oracle=o.passive, expected=expected, inf_nu_all=o.inf_all, margin=margin)

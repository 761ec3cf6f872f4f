"""``kdm-sweep validate``: the paper's Propositions checked against the numbers.

Every check compares an analytic verdict with the numeric Property 1 verdict
(:mod:`kdm_sweep.physics.passivity`: poles, residue at s = 0, the exact ω -> ∞ Markov test and
ν on a wide ω grid) over generated cases with a fixed seed, and prints confusion
matrices. A disagreement is accepted only inside a band around the analytic boundary
(``BAND``, relative), where the verdict is a matter of rounding; anything else is a
counter-example and is reported, never hidden.

- prop2: (21 a-d) and (24) vs Property 1 on ``Y_tau`` (20): scalar gains over decades
  against random SPD inertias and mc2e's M(q) over its workspace, boundary probes at
  relative distance ±δ from (24), and non-scalar gains that break (21b) alone and
  (21a)/(21d) (for symmetric B and Ki, B^-1 Ki is symmetric iff B Ki = Ki B, so (21d)
  cannot fail without (21a)).
- prop3: C1 ∧ C2 vs Property 1 on ``Y_w`` (32), every selection, random full-rank
  Jacobians (some built with zero rows so that C1 holds) and mc2e (tip/base, and
  fulcrum/tool where fz,mx,my,mz satisfies C1).
- prop4: the sufficient condition (Y_tau PR and ``J^T 𝒟 J̃ ≻ 0``) must imply numeric
  passivity of ``Y_D`` (38), for 𝒟 from (40), (43) and arbitrary.
- prop5: (48) ∧ (49 a-e) vs Property 1 on (47).
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.damping_force import damping_force_passivity
from ..controllers.damping_velocity import damping_velocity_passivity
from ..controllers.force import force_passivity
from ..controllers.joint_torque import joint_torque_admittance, joint_torque_passivity
from ..engine.batching import SAFE_CHUNK, evaluate
from ..io.config import COMPONENTS, IDENTITY_LABEL, all_selections, selection_matrix
from ..physics import conditions as cond
from ..physics import passivity as pas
from ..robots import MC2E

BAND = 1e-6
OMEGA = np.logspace(-4, 5, 361)
SIZES = {"reduced": dict(n_inertias=8, n_gain=6, n_cases=64), "full": dict(n_inertias=32, n_gain=12, n_cases=512)}


def random_spd(rng, n, count, cond_max=50.0):
    """``count`` random SPD n x n matrices with condition numbers up to ``cond_max``."""
    out = []
    for _ in range(count):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        lam = np.exp(rng.uniform(0.0, np.log(cond_max), n)) * 10 ** rng.uniform(-1, 1)
        out.append((Q * lam) @ Q.T)
    return np.stack(out)


@dataclass
class Report:
    name: str
    cases: int
    confusion: dict
    tables: dict
    disagreements: int
    max_disagreement_distance: float
    band: float = BAND
    notes: list = field(default_factory=list)
    counterexamples: list = field(default_factory=list)
    extra: dict = field(default_factory=dict)
    must_hold: bool = True  # False: the reference is only sufficient (prop4)
    confusion_exact: dict | None = None  # prop5: numeric verdict vs the exact condition

    @property
    def ok(self) -> bool:
        return self.max_disagreement_distance <= self.band

    def as_dict(self):
        d = dict(self.__dict__)
        d["ok"] = self.ok
        return d


Prop2Report = Report  # name kept for callers of the first version


def _confusion(numeric, reference):
    numeric, reference = np.asarray(numeric, bool), np.asarray(reference, bool)
    return {
        "numeric_passive__analytic_passive": int(np.sum(numeric & reference)),
        "numeric_passive__analytic_not": int(np.sum(numeric & ~reference)),
        "numeric_not__analytic_passive": int(np.sum(~numeric & reference)),
        "numeric_not__analytic_not": int(np.sum(~numeric & ~reference)),
    }


def _vmap(fn, *args):
    """``fn`` at each case (the rows of ``args``), through the batching engine."""
    return evaluate(lambda case: fn(*case), [tuple(np.asarray(a) for a in args)], SAFE_CHUNK)


def _rel_sym_dist(A):
    """How far ``A`` is from symmetric: ``max|A - A^T| / max|A|``."""
    return float(np.max(np.abs(A - A.T)) / max(np.max(np.abs(A)), 1e-300))


# --------------------------------------------------------------------------- prop2
def mc2e_inertias(count_per_axis=3, n=4):
    """mc2e's M(q) (body model) over a coarse grid of its workspace."""
    joints = ("theta1", "theta2", "theta3", "d4") if n == 4 else ("theta1", "theta2", "d4")
    r = MC2E(active=joints, frozen=() if n == 4 else (("theta3", 0.0),))
    axes = {"theta1": np.linspace(-0.7, 0.7, count_per_axis), "theta2": np.linspace(-0.7, 0.7, count_per_axis),
            "theta3": np.linspace(-np.pi, np.pi, count_per_axis), "d4": np.linspace(0.02, 0.15, count_per_axis)}
    Q = np.stack([m.ravel() for m in np.meshgrid(*[axes[j] for j in joints], indexing="ij")], -1)
    M = _vmap(r.inertia, jnp.asarray(Q))
    return 0.5 * (M + np.swapaxes(M, -1, -2))


def _prop2_numeric(Ms, Kp, Ki, B, omega=OMEGA):
    om = jnp.asarray(omega)
    low = jnp.asarray(omega[omega <= 1e2])

    def k(M, kp, ki, b):
        _, _, ok = joint_torque_passivity(M, b, kp, ki, om)
        nu = lambda w: pas.nu_curve(lambda s: joint_torque_admittance(s, M, b, kp, ki), w).min()  # noqa: E731
        return ok, cond.prop2_analytic(M, b, kp, ki), (nu(om) >= -pas.DEFAULT_TOL, nu(low) >= -pas.DEFAULT_TOL)

    return _vmap(k, Ms, Kp, Ki, B)


def validate_prop2(n_inertias=8, n_gain=6, n=3, seed=0, probe_deltas=(1e-2, 1e-4, 1e-8),
                   return_cases=False) -> Report:
    """Prop. 2 numeric vs analytic; see the module docstring."""
    rng = np.random.default_rng(seed)
    Ms = np.concatenate([random_spd(rng, n, n_inertias), mc2e_inertias(3, n=n)[:: max(1, 27 // n_inertias)]])
    kp = np.logspace(-2, 2, n_gain)
    ki = np.logspace(-2, 3, n_gain)
    b = np.logspace(-1, 3, n_gain)
    G = np.stack([g.ravel() for g in np.meshgrid(kp, ki, b, indexing="ij")], axis=-1)
    om = jnp.asarray(OMEGA)
    eye = jnp.eye(n)

    def kernel(M, g):
        Kp, Ki, B = g[0] * eye, g[1] * eye, g[2] * eye
        _, _, num = joint_torque_passivity(M, B, Kp, Ki, om)
        return (num, cond.prop2_analytic(M, B, Kp, Ki), cond.prop2_margin(M, g[2], g[0], g[1]),
                jnp.linalg.svd(M, compute_uv=False)[0])

    num, ana, margin, smax = (x.reshape(-1) for x in evaluate(kernel, [Ms, G]))
    # probes: ki chosen so that the relative margin of (24) is exactly ±δ
    sig = np.linalg.svd(Ms, compute_uv=False)[:, 0]
    probes = [(m, 0.6, 50.0 * 1.6 / (s * (1 + sign * d)), 50.0)
              for m, s in enumerate(sig) for d in probe_deltas for sign in (+1, -1)]
    P = np.array([p[1:] for p in probes])
    pnum, pana, pmargin, psmax = _vmap(kernel, Ms[[p[0] for p in probes]], P)
    num = np.concatenate([num, pnum]).astype(bool)
    ana = np.concatenate([ana, pana]).astype(bool)
    margin = np.concatenate([margin, pmargin])
    smax = np.concatenate([smax, psmax])
    closed = margin >= 0
    dist = np.abs(margin) / smax
    dis = (num != ana) | (num != closed)
    probe_rows = {}
    for k in range(len(probes)):
        i = len(num) - len(probes) + k
        key = f"{dist[i]:.0e}{'+' if margin[i] >= 0 else '-'}"
        row = probe_rows.setdefault(key, {"numeric_passive": 0, "analytic_passive": 0, "count": 0})
        row["numeric_passive"] += int(num[i])
        row["analytic_passive"] += int(ana[i])
        row["count"] += 1

    # non-scalar cases, one condition broken at a time
    ns = max(4, n_inertias)
    Mn = random_spd(rng, n, ns)
    Kp_bad = random_spd(rng, n, ns, cond_max=20.0) * 0.5  # does not commute with M: breaks (21b)
    b_big = np.array([20.0 * np.linalg.norm(M, 2) * np.linalg.norm(K, 2) + 10 for M, K in zip(Mn, Kp_bad)])
    I = np.broadcast_to(np.eye(n), (ns, n, n))
    n_b, a_b, g_b = _prop2_numeric(Mn, Kp_bad, I * 1.0, I * b_big[:, None, None])
    conds = _vmap(lambda M, kp, ki, b: jnp.stack(cond.prop2_conditions(M, b, kp, ki)), Mn, Kp_bad, I * 1.0,
                  I * b_big[:, None, None])
    Ki_bad = random_spd(rng, n, ns, cond_max=20.0)  # with a non-scalar B: breaks (21a) and (21d)
    B_bad = random_spd(rng, n, ns, cond_max=20.0) * 50
    n_d, a_d, g_d = _prop2_numeric(Mn * 1e-3, I * 0.6, Ki_bad, B_bad)
    conds_d = _vmap(lambda M, kp, ki, b: jnp.stack(cond.prop2_conditions(M, b, kp, ki)), Mn * 1e-3, I * 0.6,
                    Ki_bad, B_bad)
    notes = [
        f"(21b) broken alone (non-scalar Kp, {ns} cases; conditions a,c,d hold in "
        f"{int(np.sum(conds[:, 0] & conds[:, 2] & conds[:, 3] & ~conds[:, 1]))}): full verdict passive in "
        f"{int(n_b.sum())}; ν alone on ω ≤ 1e2 passive in {int(g_b[1].sum())}, on ω ≤ {OMEGA[-1]:g} in "
        f"{int(g_b[0].sum())}: the failure shows only at high frequency; the exact ω -> ∞ Markov test "
        "detects it whatever the grid",
        f"(21a)+(21d) broken (non-commuting SPD B, Ki, {ns} cases; (a) fails in {int(np.sum(~conds_d[:, 0]))}, "
        f"(d) fails in {int(np.sum(~conds_d[:, 3]))}): numeric passive in {int(n_d.sum())}",
    ]
    num_all = np.concatenate([num, n_b, n_d]).astype(bool)
    ana_all = np.concatenate([ana, a_b, a_d]).astype(bool)
    nonscalar_dis = np.concatenate([n_b != a_b, n_d != a_d])
    counter = []
    if nonscalar_dis.any():
        counter.append(f"{int(nonscalar_dis.sum())} non-scalar cases where numeric and (21) disagree")
    maxd = float(dist[dis].max()) if dis.any() else 0.0
    if nonscalar_dis.any():
        maxd = float("inf")
    extra = {"probes": probe_rows}
    if return_cases:  # the scalar cases, for the atlas's gain plane
        extra["cases"] = {"sigma_max": smax, "ratio": margin + smax, "numeric": num, "analytic": ana}
    return Report(
        name="prop2", cases=int(num_all.size), confusion=_confusion(num_all, ana_all),
        tables={"numeric Property 1 on Y_tau vs (21 a-d)": _confusion(num_all, ana_all),
                "numeric vs closed form (24), scalar gains": _confusion(num, closed)},
        disagreements=int(dis.sum() + nonscalar_dis.sum()), max_disagreement_distance=maxd,
        notes=notes, counterexamples=counter, extra=extra)


# --------------------------------------------------------------------------- prop3
def _random_jacobians(rng, n, count, zero_rows_fraction=0.5):
    """Random 6 x n Jacobians; a fraction has 6 - n zero rows (so one selection satisfies C1)."""
    Js = []
    for i in range(count):
        J = rng.standard_normal((6, n))
        if i < zero_rows_fraction * count:
            keep = np.sort(rng.choice(6, n, replace=False))
            J[[k for k in range(6) if k not in keep]] = 0.0
        Js.append(J)
    return np.stack(Js)


def _force_cases(Js, Ms, gains, selections):
    """Numeric Property 1 of Y_w and C1, C2, Assumption 1 over (case, selection)."""
    om = jnp.asarray(OMEGA)
    Ss = np.stack([selection_matrix(s) for s in selections])

    def k(J, M, g, S):
        n = M.shape[0]
        Kp, Ki, B = g[0] * jnp.eye(n), g[1] * jnp.eye(n), g[2] * jnp.eye(n)
        _, _, ok = force_passivity(J, M, B, Kp, Ki, S, om)
        return ok, cond.c1_holds(J, S), cond.prop2_analytic(M, B, Kp, Ki), cond.assumption1(J, S)

    return evaluate(lambda case, S: k(case[0], case[1], case[2], S), [(Js, Ms, gains), Ss])


def validate_prop3(n_cases=64, seed=0, ns=(1, 2, 3, 4, 5), **_) -> Report:
    """Prop. 3: Y_w passive iff C1 (S J = J) and C2 ((21)), every selection; random
    Jacobians for each n of ``ns``, then mc2e."""
    rng = np.random.default_rng(seed)
    num_all, ana_all, counter = [], [], []
    per_n = {}
    for n in ns:
        Js = _random_jacobians(rng, n, n_cases)
        Ms = random_spd(rng, n, n_cases)
        smax = np.linalg.svd(Ms, compute_uv=False)[:, 0]
        # gains on both sides of (24): b (kp + 1) / ki = (1 ± 0.5) σ_max
        side = np.where(rng.random(n_cases) < 0.7, 1.5, 0.5)
        gains = np.stack([np.full(n_cases, 0.6), 1.6 * 50.0 / (side * smax), np.full(n_cases, 50.0)], -1)
        sel = all_selections(n)
        ok, c1, c2, a1 = (x.astype(bool) for x in _force_cases(Js, Ms, gains, sel))
        valid = a1
        num, ana = ok[valid], (c1 & c2)[valid]
        num_all.append(num)
        ana_all.append(ana)
        per_n[n] = {"cases": int(valid.sum()), "C1 holds (S != I)": int((c1[:, :-1] & a1[:, :-1]).sum()),
                    "disagreements": int((num != ana).sum())}
    # mc2e: tip/base (n = 3) and fulcrum/tool (n = 4)
    for joints, point, frame in ((("theta1", "theta2", "d4"), "tip", "base"),
                                 (("theta1", "theta2", "theta3", "d4"), "fulcrum", "tool")):
        r = MC2E(active=joints, frozen=(("theta3", 0.0),) if len(joints) == 3 else ())
        grid = [np.linspace(-0.6, 0.6, 3)] * (len(joints) - 1) + [np.array([0.05, 0.1])]
        Q = np.stack([m.ravel() for m in np.meshgrid(*grid, indexing="ij")], -1)
        Js = _vmap(lambda q: r.jacobian(q, point, frame), jnp.asarray(Q))
        Ms = _vmap(r.inertia, jnp.asarray(Q))
        Ms = 0.5 * (Ms + np.swapaxes(Ms, -1, -2))
        gains = np.tile([0.6, 1.0, 50.0], (len(Q), 1))
        sel = all_selections(len(joints))
        ok, c1, c2, a1 = (x.astype(bool) for x in _force_cases(Js, Ms, gains, sel))
        num, ana = ok[a1], (c1 & c2)[a1]
        num_all.append(num)
        ana_all.append(ana)
        passing = sorted({sel[j] for i, j in zip(*np.nonzero(ok & a1)) if sel[j] != IDENTITY_LABEL})
        per_n[f"mc2e {point}/{frame} n={len(joints)}"] = {
            "cases": int(a1.sum()), "passive selections S != I": passing, "disagreements": int((num != ana).sum())}
    num, ana = np.concatenate(num_all), np.concatenate(ana_all)
    dis = num != ana
    if dis.any():
        counter.append(f"{int(dis.sum())} cases where Property 1 and C1 ∧ C2 disagree")
    return Report(name="prop3", cases=int(num.size), confusion=_confusion(num, ana),
                  tables={"numeric Property 1 on Y_w vs C1 ∧ C2": _confusion(num, ana)},
                  disagreements=int(dis.sum()), max_disagreement_distance=float("inf") if dis.any() else 0.0,
                  counterexamples=counter, extra={"by_case": per_n})


# --------------------------------------------------------------------------- prop4
def validate_prop4(n_cases=64, seed=0, **_) -> Report:
    """Prop. 4 (sufficient): Y_tau PR and J^T 𝒟 J̃ ≻ 0 imply Y_D (38) passive."""
    rng = np.random.default_rng(seed)
    om = jnp.asarray(OMEGA)
    rows = {}
    num_all, ana_all = [], []
    for n in (2, 3, 4):
        J = _random_jacobians(rng, n, n_cases, zero_rows_fraction=0.0)
        M = random_spd(rng, n, n_cases)
        smax = np.linalg.svd(M, compute_uv=False)[:, 0]
        side = np.where(rng.random(n_cases) < 0.7, 1.5, 0.5)
        ki = 1.6 * 50.0 / (side * smax)
        sel = [IDENTITY_LABEL] + [",".join(c) for c in itertools.combinations(COMPONENTS, n)]
        S = np.stack([selection_matrix(sel[rng.integers(1, len(sel))]) for _ in range(n_cases)])
        Rrows = [np.nonzero(np.diag(s))[0] for s in S]
        choices = {
            "(40) D SPD": np.stack([J[i].T @ random_spd(rng, 6, 1)[0] @ J[i] for i in range(n_cases)]),
            "(43) D̃ SPD": np.stack([(J[i][Rrows[i]]).T @ random_spd(rng, n, 1)[0] @ J[i][Rrows[i]]
                                    for i in range(n_cases)]),
            "arbitrary 𝒟": np.stack([J[i].T @ (10 * rng.standard_normal((6, n))) @ J[i][Rrows[i]]
                                     for i in range(n_cases)]),
        }
        for label, P in choices.items():
            def k(J_, M_, ki_, P_):
                Kp, Ki, B = 0.6 * jnp.eye(n), ki_ * jnp.eye(n), 50.0 * jnp.eye(n)
                _, _, ok = damping_force_passivity(J_, M_, B, Kp, Ki, P_, om)
                Ps = 0.5 * (P_ + P_.T)
                pd = jnp.linalg.eigvalsh(Ps)[0] > 1e-9 * jnp.max(jnp.abs(Ps))
                return ok, cond.prop2_analytic(M_, B, Kp, Ki) & pd
            ok, ana = (x.astype(bool) for x in _vmap(k, J, M, ki, P))
            num_all.append(ok)
            ana_all.append(ana)
            rows[f"n={n} {label}"] = _confusion(ok, ana)
    num, ana = np.concatenate(num_all), np.concatenate(ana_all)
    bad = ana & ~num  # sufficiency violated
    return Report(name="prop4", cases=int(num.size), confusion=_confusion(num, ana),
                  tables={"numeric Property 1 on Y_D vs (Y_tau PR ∧ J^T𝒟J̃ ≻ 0)": _confusion(num, ana)},
                  disagreements=int(bad.sum()), max_disagreement_distance=float("inf") if bad.any() else 0.0,
                  counterexamples=[f"{int(bad.sum())} cases analytic-passive but numerically not"] if bad.any() else [],
                  notes=["the condition is only sufficient: numeric-passive, analytic-not cases are expected "
                         f"({int((num & ~ana).sum())} here)"], extra={"by_case": rows}, must_hold=False)


# --------------------------------------------------------------------------- prop5
def prop5_conditions(J, M, B, Kp, Ki, W, tol=1e-9):
    """(48) and (49 a-e) for ``W = J̃^-1 𝒟_-1`` (NumPy, per case). Returns a dict of booleans."""
    n = J.shape[1]
    U, s, Vt = np.linalg.svd(J)
    X2 = U[:, n:]  # basis of ker J^T
    scale = max(np.abs(W).max(), 1e-300)
    c48 = np.abs(W @ X2).max() <= tol * scale if X2.size else True
    A = W @ J @ np.linalg.inv(J.T @ J)
    Bp = B + Kp
    I = np.eye(n)
    sym = lambda X: 0.5 * (X + X.T)  # noqa: E731
    rel = lambda X, Y: np.abs(X - Y).max() <= tol * max(np.abs(X).max(), np.abs(Y).max(), 1e-300)  # noqa: E731
    try:
        poles = np.linalg.eigvals(-np.linalg.solve(I + Kp @ A, Ki @ A))
        a = bool(np.all(poles.real <= tol * max(1.0, np.abs(poles).max())))
    except np.linalg.LinAlgError:
        a = False
    b = rel(M @ A.T @ Kp, Kp @ A @ M)
    c = rel((Bp @ A.T + Kp @ A) @ Ki, Ki @ (A @ Bp + A.T @ Kp))
    Dm = Bp @ (I + A.T @ Kp) + (I + Kp @ A) @ Bp
    d = np.linalg.eigvalsh(sym(Dm))[0] >= -tol * np.abs(Dm).max()
    # the constant term of H5 re-derived: (76) omits the cross term jωM · (-Ki/(jω)) A^T
    Dc = Dm - (M @ A.T @ Ki + Ki @ A @ M)
    d_corr = np.linalg.eigvalsh(sym(Dc))[0] >= -tol * np.abs(Dm).max()
    e = np.linalg.eigvalsh(sym(A))[0] >= -tol * max(np.abs(A).max(), 1e-300)
    return {"48": bool(c48), "a": a, "b": bool(b), "c": bool(c), "d": bool(d), "e": bool(e),
            "d_corrected": bool(d_corr)}


def prop5_H5_terms(M, B, Kp, Ki, a):
    """``(C0, C2, N)`` of ``H5(ω) = C0 + C2/ω² + N/(jω)`` for (48) with (50), as NumPy arrays
    (:func:`kdm_sweep.physics.conditions.prop5_terms`, the corrected (76))."""
    return tuple(np.asarray(x) for x in cond.prop5_terms(*(jnp.asarray(x) for x in (M, B, Kp, Ki)), a))


_prop5_exact = jax.jit(cond.prop5_exact)


def prop5_exact(M, B, Kp, Ki, a, tol=cond.PROP2_TOL) -> bool:
    """Exact Prop. 5 for (50), grid-free (:func:`kdm_sweep.physics.conditions.prop5_exact`,
    the variable ``prop5_exact`` of a sweep)."""
    return bool(_prop5_exact(*(jnp.asarray(x) for x in (M, B, Kp, Ki)), a, tol))


def prop5_margin(M, b, kp, ki, a) -> float:
    """Scalar gains with (50): ``(1+a)(b+kp)kp / (a σ_max(M)) − ki`` (≥ 0 ⇔ passive), the
    analogue of (24) (:func:`kdm_sweep.physics.conditions.prop5_margin`)."""
    return float(cond.prop5_margin(jnp.asarray(M), b, kp, ki, a))


def validate_prop5(n_cases=64, seed=0, **_) -> Report:
    """Prop. 5: (47) passive iff (48) and (49 a-e)."""
    rng = np.random.default_rng(seed)
    om = jnp.asarray(OMEGA)
    num_all, ana_all, kinds, detail = [], [], [], []
    exact_num, exact_ref, exact_kinds = [], [], {}
    for n in (2, 3):
        for label in ("(50) A = a Kp^-1", "A random SPD", "A random", "W random (breaks 48)", "B, Ki non-commuting"):
            J = _random_jacobians(rng, n, n_cases, zero_rows_fraction=0.0)
            M = random_spd(rng, n, n_cases)
            Kp = np.stack([np.diag(rng.uniform(0.2, 2.0, n)) for _ in range(n_cases)])
            Ki = np.stack([np.diag(rng.uniform(0.2, 2.0, n)) for _ in range(n_cases)])
            B = np.stack([np.diag(rng.uniform(10, 60, n)) for _ in range(n_cases)])
            if label.startswith("(50)"):
                A = np.stack([rng.uniform(0.01, 1.0) * np.linalg.inv(k) for k in Kp])
            elif label == "A random SPD":
                A = random_spd(rng, n, n_cases, cond_max=10.0) * 0.1
            elif label == "A random":
                A = 0.1 * rng.standard_normal((n_cases, n, n))
            elif label.startswith("B, Ki"):
                A = np.stack([rng.uniform(0.01, 1.0) * np.linalg.inv(k) for k in Kp])
                B = random_spd(rng, n, n_cases, cond_max=5.0) * 30
                Ki = random_spd(rng, n, n_cases, cond_max=5.0)
            else:
                A = None
            W = (np.einsum("kij,klj->kil", A, J) if A is not None
                 else 0.1 * rng.standard_normal((n_cases, n, 6)))

            def k(J_, M_, B_, Kp_, Ki_, W_):
                return damping_velocity_passivity(J_, M_, B_, Kp_, Ki_, W_, om)[2]
            ok = _vmap(k, J, M, B, Kp, Ki, W).astype(bool)
            cs = [prop5_conditions(J[i], M[i], B[i], Kp[i], Ki[i], W[i]) for i in range(n_cases)]
            if A is not None and (label.startswith("(50)") or label.startswith("B, Ki")):
                a_s = [float(np.trace(A[i] @ Kp[i])) / n for i in range(n_cases)]  # A = a Kp^-1
                ex = np.array([prop5_exact(M[i], B[i], Kp[i], Ki[i], a_s[i]) for i in range(n_cases)])
                exact_num.append(ok)
                exact_ref.append(ex)
                exact_kinds[f"n={n} {label}"] = _confusion(ok, ex)
            paper = np.array([all(c[k] for k in ("48", "a", "b", "c", "d", "e")) for c in cs])
            corrected = np.array([all(c[k] for k in ("48", "a", "b", "c", "d_corrected", "e")) for c in cs])
            num_all.append(ok)
            ana_all.append((paper, corrected, np.array([c["48"] for c in cs])))
            for i in range(n_cases):
                if ok[i] != paper[i]:
                    failed = [key for key in ("48", "a", "b", "c", "d", "e", "d_corrected") if not cs[i][key]]
                    detail.append({"n": n, "family": label, "numeric_passive": bool(ok[i]),
                                   "failed_conditions": failed})
            kinds.append((f"n={n} {label}", _confusion(ok, paper)))
    num = np.concatenate(num_all)
    paper = np.concatenate([a[0] for a in ana_all])
    corrected = np.concatenate([a[1] for a in ana_all])
    c48 = np.concatenate([a[2] for a in ana_all])
    dis = num != paper
    bug_48 = num & ~c48  # (48) is necessary by the proof
    bug_suff = corrected & ~num  # the corrected conditions are sufficient
    nec = [d for d in detail if d["numeric_passive"]]
    suf = [d for d in detail if not d["numeric_passive"]]
    counter = []
    if nec:
        fails = {}
        for d in nec:
            key = ",".join(k for k in d["failed_conditions"] if k != "d_corrected") or "none"
            fails[key] = fails.get(key, 0) + 1
        counter.append(f"{len(nec)} numerically passive cases violate (49): failed "
                       + "; ".join(f"({k}) in {v}" for k, v in sorted(fails.items()))
                       + ". (49c) is not necessary: in H5 the 1/ω² term Ki(A + A^T)Ki and the constant term "
                       "can dominate the 1/(jω) term that (49c) sets to zero")
    if suf:
        counter.append(f"{len(suf)} cases satisfy the paper's (48), (49 a-e) but are not passive: re-deriving "
                       "H5 (76), its constant term is B'(I + A^T Kp) + (I + Kp A)B' - (M A^T Ki + Ki A M); "
                       "(49d) omits -(M A^T Ki + Ki A M). In all of them the corrected (49d) fails: "
                       f"{sum('d_corrected' in d['failed_conditions'] for d in suf)} of {len(suf)}. So (50) is not "
                       "passive for every positive diagonal Kp, Ki, B: it needs 2(1+a)B' ⪰ a(M Kp^-1 Ki + Ki Kp^-1 M)")
    explained = not bug_48.any() and not bug_suff.any() and all("d_corrected" in d["failed_conditions"] for d in suf)
    conf_exact = _confusion(np.concatenate(exact_num), np.concatenate(exact_ref))
    exact_off = conf_exact["numeric_passive__analytic_not"] + conf_exact["numeric_not__analytic_passive"]
    return Report(name="prop5", cases=int(num.size), confusion=_confusion(num, paper),
                  tables={"numeric Property 1 on (47) vs the paper's (48) ∧ (49 a-e)": _confusion(num, paper),
                          "numeric vs (48) ∧ (49 a-c, e) ∧ corrected (49d)": _confusion(num, corrected),
                          "numeric vs the exact condition P(ω) = ω²C0 − jωN + C2 ⪰ 0 (A = a Kp^-1)": conf_exact},
                  confusion_exact=conf_exact,
                  disagreements=int(dis.sum()), max_disagreement_distance=0.0 if explained else float("inf"),
                  counterexamples=counter, extra={"by_family": dict(kinds)},
                  notes=[f"(48) is necessary by the proof: passive cases failing (48): {int(bug_48.sum())}",
                         f"the exact condition (A = a Kp^-1 families, {sum(map(len, exact_ref))} cases) disagrees "
                         f"with the numeric verdict in {exact_off}; by family: {exact_kinds}",
                         f"the corrected conditions are sufficient: cases satisfying them but not passive: "
                         f"{int(bug_suff.sum())}",
                         "PASS means every disagreement with the paper is one of the two documented corrections"])


# --------------------------------------------------------------------------- output
def format_confusion(title, c):
    w = 22
    return "\n".join([
        title,
        f"{'':>{w}}{'analytic passive':>20}{'analytic not':>16}",
        f"{'numeric passive':>{w}}{c['numeric_passive__analytic_passive']:>20}{c['numeric_passive__analytic_not']:>16}",
        f"{'numeric not passive':>{w}}{c['numeric_not__analytic_passive']:>20}{c['numeric_not__analytic_not']:>16}"])


def format_report(rep: Report) -> str:
    out = [f"{rep.name}: {rep.cases} cases"]
    for title, c in rep.tables.items():
        out.append(format_confusion(title, c))
    out.append(f"disagreements: {rep.disagreements}; largest relative distance from the analytic boundary: "
               f"{rep.max_disagreement_distance:.3g} (band {rep.band:g})")
    for k, v in rep.extra.items():
        if isinstance(v, dict):
            out.append(f"{k}:")
            for kk, vv in v.items():
                out.append(f"  {kk}: {vv}")
    out += [f"note: {x}" for x in rep.notes]
    out += [f"COUNTER-EXAMPLE: {x}" for x in rep.counterexamples]
    out.append("PASS" if rep.ok else "FAIL: a disagreement lies outside the band")
    return "\n".join(out)


format_prop2 = format_report


def to_json(rep) -> str:
    return json.dumps(rep.as_dict(), indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


VALIDATORS = {"prop2": validate_prop2, "prop3": validate_prop3, "prop4": validate_prop4, "prop5": validate_prop5}


def run(prop: str, full: bool = False) -> Report:
    """``kdm-sweep validate PROP``: the reduced (CI) or the full size."""
    from .. import runtime

    runtime.ensure()
    size = SIZES["full" if full else "reduced"]
    if prop == "prop2":
        return validate_prop2(n_inertias=size["n_inertias"], n_gain=size["n_gain"])
    return VALIDATORS[prop](n_cases=size["n_cases"])

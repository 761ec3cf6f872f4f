"""``kdm-sweep validate``: the paper's Propositions checked against the numbers.

prop2 (first version): scalar gains kp, ki, b swept over several decades against
random SPD inertias (fixed seed), plus probes placed at a relative distance
``±δ`` from the analytic boundary (24). The numeric verdict (Property 1 on
``Y_tau``, :func:`kdm_sweep.passivity.joint_torque_passivity`) is compared with
(21 a-d) and with (24). A disagreement is accepted only inside the band
``|b(kp+1)/ki - σ_max(M)| <= BAND · σ_max(M)``: there ``ν`` is below the
verdict tolerance (1e-9) and the verdict is a matter of rounding.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from . import conditions as cond
from . import passivity as pas
from .sweep import map_grid

BAND = 1e-6
OMEGA = np.logspace(-3, 4, 256)


def random_spd(rng, n, count, cond_max=50.0):
    """``count`` random SPD n x n matrices with condition numbers up to ``cond_max``."""
    out = []
    for _ in range(count):
        Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
        lam = np.exp(rng.uniform(0.0, np.log(cond_max), n)) * 10 ** rng.uniform(-1, 1)
        out.append((Q * lam) @ Q.T)
    return np.stack(out)


@dataclass
class Prop2Report:
    cases: int
    confusion: dict
    confusion_closed_form: dict
    disagreements: int
    max_disagreement_distance: float
    band: float
    probes: dict

    @property
    def ok(self) -> bool:
        return self.max_disagreement_distance <= self.band

    def as_dict(self):
        d = dict(self.__dict__)
        d["ok"] = self.ok
        return d


def _confusion(numeric, reference):
    return {
        "numeric_passive__analytic_passive": int(np.sum(numeric & reference)),
        "numeric_passive__analytic_not": int(np.sum(numeric & ~reference)),
        "numeric_not__analytic_passive": int(np.sum(~numeric & reference)),
        "numeric_not__analytic_not": int(np.sum(~numeric & ~reference)),
    }


def validate_prop2(n_inertias=8, n_gain=6, n=3, seed=0, probe_deltas=(1e-2, 1e-4, 1e-8)) -> Prop2Report:
    """Run the prop2 validation; ``n_gain`` values per gain decade sweep."""
    rng = np.random.default_rng(seed)
    Ms = random_spd(rng, n, n_inertias)
    kp = np.logspace(-2, 2, n_gain)
    ki = np.logspace(-2, 3, n_gain)
    b = np.logspace(-1, 3, n_gain)
    G = np.stack([g.ravel() for g in np.meshgrid(kp, ki, b, indexing="ij")], axis=-1)
    # probes: ki chosen so that the relative margin of (24) is exactly ±δ
    sig = np.linalg.svd(Ms, compute_uv=False)[:, 0]
    probes = []
    for m, s in enumerate(sig):
        for d in probe_deltas:
            for sign in (+1, -1):
                kp_, b_ = 0.6, 50.0
                ki_ = b_ * (kp_ + 1) / (s * (1 + sign * d))
                probes.append((m, kp_, ki_, b_))
    om = jnp.asarray(OMEGA)
    eye = jnp.eye(n)

    def kernel(M, g):
        Kp, Ki, B = g[0] * eye, g[1] * eye, g[2] * eye
        _, _, num = pas.joint_torque_passivity(M, B, Kp, Ki, om)
        return (num, cond.prop2_analytic(M, B, Kp, Ki), cond.prop2_margin(M, g[2], g[0], g[1]),
                jnp.linalg.svd(M, compute_uv=False)[0])

    num, ana, margin, smax = (x.reshape(-1) for x in map_grid(kernel, [Ms, G], 4096))
    P = np.array([[p[1], p[2], p[3]] for p in probes])
    pm = np.array([p[0] for p in probes])
    pnum, pana, pmargin, psmax = jax.tree_util.tree_map(
        np.asarray, jax.jit(jax.vmap(kernel))(Ms[pm], P))
    num = np.concatenate([num, pnum]).astype(bool)
    ana = np.concatenate([ana, pana]).astype(bool)
    margin = np.concatenate([margin, pmargin])
    smax = np.concatenate([smax, psmax])
    closed = margin >= 0
    dist = np.abs(margin) / smax
    dis = (num != ana) | (num != closed)
    probe_rows = {}
    for k, (m, kp_, ki_, b_) in enumerate(probes):
        i = len(G) * len(Ms) + k
        key = f"{dist[i]:.0e}{'+' if margin[i] >= 0 else '-'}"
        probe_rows.setdefault(key, {"numeric_passive": 0, "analytic_passive": 0, "count": 0})
        probe_rows[key]["numeric_passive"] += int(num[i])
        probe_rows[key]["analytic_passive"] += int(ana[i])
        probe_rows[key]["count"] += 1
    return Prop2Report(
        cases=int(num.size), confusion=_confusion(num, ana), confusion_closed_form=_confusion(num, closed),
        disagreements=int(dis.sum()),
        max_disagreement_distance=float(dist[dis].max()) if dis.any() else 0.0,
        band=BAND, probes=probe_rows)


def format_confusion(title, c):
    w = 22
    lines = [title,
             f"{'':>{w}}{'reference passive':>20}{'reference not':>16}",
             f"{'numeric passive':>{w}}{c['numeric_passive__analytic_passive']:>20}{c['numeric_passive__analytic_not']:>16}",
             f"{'numeric not passive':>{w}}{c['numeric_not__analytic_passive']:>20}{c['numeric_not__analytic_not']:>16}"]
    return "\n".join(lines)


def format_prop2(rep: Prop2Report) -> str:
    out = [f"Proposition 2: {rep.cases} cases (random SPD M, scalar kp, ki, b over decades, boundary probes)",
           format_confusion("numeric Property 1 on Y_tau vs (21 a-d):", rep.confusion),
           format_confusion("numeric Property 1 on Y_tau vs closed form (24):", rep.confusion_closed_form),
           f"disagreements: {rep.disagreements}; largest relative distance from the boundary: "
           f"{rep.max_disagreement_distance:.3g} (band {rep.band:g})",
           "boundary probes (relative distance, side): numeric/analytic passive of count"]
    for k, v in sorted(rep.probes.items()):
        out.append(f"  {k:>8}: {v['numeric_passive']}/{v['analytic_passive']} of {v['count']}")
    out.append("PASS" if rep.ok else "FAIL: a disagreement lies outside the band")
    return "\n".join(out)


def to_json(rep) -> str:
    return json.dumps(rep.as_dict(), indent=2)

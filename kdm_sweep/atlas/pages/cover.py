"""Page 1, the cover: what was swept, the counts of the verdicts over all points,
the extras in the file, the list of pages and the provenance."""

from __future__ import annotations

import textwrap

import numpy as np

from ..layout import Doc, decorate, fmt_num, spacing, unit_suffix
from ..reader import AtlasData, counts, sweep_hash


def _extras_present(res: AtlasData) -> list[str]:
    """One line per extra of the file (kdm_sweep.apps.extras), with its size."""
    out = []
    if res.has("nu_worst"):
        out.append(f"frequency curves at the worst points ({res.size('selection')} selections × "
                   f"{res.size('omega')} ω)")
    if res.has("p2_sigma_max", "p2_ratio", "p2_numeric"):
        out.append(f"Prop. 2 gain plane ({res.size('p2_case'):,} cases)")
    if res.has("finder_selection"):
        out.append(f"selection finder ({res.size('finder_row')} rows)")
    if res.has("sim_tau_meas") or res.has("sim_w_e"):
        t = res.coords.get("time")
        span = f", 0–{fmt_num(t[-1])} s, {len(t):,} samples" if t is not None and len(t) else ""
        out.append(f"Experiments 1–3 simulated ({res.size('scenario')} scenarios × {res.size('model')} models{span})")
    return out


def plan(doc: Doc):
    """The cover, always; its list of pages is read from ``doc`` when it is drawn."""
    res = doc.res
    a = res.attrs
    title = f"Stability atlas: {res.name}"

    def draw(fig, page, n_pages):
        decorate(fig, res, title, f"{a.get('controller', '?')} control of {a.get('robot', '?')} · "
                 "passivity (Property 1) and closed-loop stability with a spring contact "
                 "(Zemiti et al., IEEE TCST 18(2), 2010)", page, n_pages)
        lines = [("Robot", f"{a.get('robot', '?')}, active joints {', '.join(res.joints)} (n = {a.get('n', len(res.joints))})")]
        frozen = (res.toml.get("robot", {}) or {}).get("frozen")
        if frozen:
            lines.append(("Frozen joints", ", ".join(f"{k} = {fmt_num(v)}" for k, v in frozen.items())))
        lines.append(("Expression", f"point {a.get('expression_point', '?')}, axes of the "
                                    f"{a.get('expression_frame', '?')} frame"))
        lines.append(("Controller", str(a.get("controller", "?"))))
        gains = [g for g in ("kp", "ki", "b") if g in res.coords]
        if gains:
            sets = int(np.prod([res.size(g) for g in gains]))
            vals = ", ".join(f"{g} ∈ {{{', '.join(fmt_num(v) for v in res.coords[g][:4])}"
                             f"{', …' if res.size(g) > 4 else ''}}}{unit_suffix(res, g)}" for g in gains)
            lines.append(("Gain sets", f"{sets:,} (scalar: kp·I, ki·I, b·I): {vals}"))
        env = []
        if "stiffness" in res.coords:
            k = res.coords["stiffness"]
            env.append(f"k_t ∈ {{{', '.join(fmt_num(v) for v in k[:4])}{', …' if len(k) > 4 else ''}}} N/m")
        env += [f"{k.replace('_', ' ').replace('rotational', 'rot.')} = {fmt_num(a[k])}"
                for k in ("rotational_stiffness", "damping", "rotational_damping") if k in a]
        if env:
            lines.append(("Environment", ", ".join(env)))
        lm = [f"{k[9:]} = {v if isinstance(v, str) else fmt_num(v)}" for k, v in a.items() if k.startswith("landmark_")]
        if lm:
            lines.append(("Landmarks (contact)", ", ".join(lm)))
        if "selection" in res.coords:
            sels = res.selections()
            lines.append(("Selections", f"{len(sels)}: " + "; ".join(sels[:4]) + (" …" if len(sels) > 4 else "")))
        y = 0.87
        fig.text(0.04, y, "What was swept", fontsize=11, weight="bold")
        y -= 0.032
        for k, v in lines:
            fig.text(0.04, y, k, fontsize=8.5, weight="bold")
            for part in textwrap.wrap(v, 68) or [""]:
                fig.text(0.175, y, part, fontsize=8.5)
                y -= 0.022
            y -= 0.004
        y -= 0.01
        fig.text(0.04, y, "Axes", fontsize=9.5, weight="bold")
        y -= 0.026
        cols = (0.04, 0.13, 0.18, 0.34, 0.43)
        for i, h in enumerate(("axis", "size", "range", "unit", "spacing")):
            fig.text(cols[i], y, h, fontsize=8, color="0.4")
        y -= 0.024
        for name in res.sweep_axes():
            v = res.coords[name]
            if name == "selection":
                rng = ", ".join(str(s) for s in v[:2]) + (f", … ({len(v)} labels)" if len(v) > 2 else "")
                unit, sp = "", ""
            else:
                vv = np.asarray(v, float)
                rng = f"{fmt_num(vv.min())} … {fmt_num(vv.max())}" if len(vv) > 1 else fmt_num(vv[0])
                unit, sp = res.units.get(name, ""), spacing(vv)
            for i, t in enumerate((name, str(len(v)), rng, unit, sp)):
                fig.text(cols[i], y, t, fontsize=8, family="monospace" if i == 0 else None)
            y -= 0.022
            if y < 0.2:
                break
        ex = _extras_present(res)
        if ex:
            y -= 0.01
            fig.text(0.04, y, "Extras in the file", fontsize=9.5, weight="bold")
            y -= 0.024
            for e in ex:
                fig.text(0.04, y, "· " + e, fontsize=8)
                y -= 0.021

        # counts
        x0, y = 0.52, 0.87
        fig.text(x0, y, "Counts (all points of the file)", fontsize=11, weight="bold")
        y -= 0.034
        c = counts(res)
        blocks = []
        if "passive" in c:
            blocks.append(("Passivity (Property 1)", "configuration × gains × selection", c["passive"]))
        if "stability" in c:
            blocks.append(("Closed loop (spring contact)", "… × contact × stiffness", c["stability"]))
        for head, over, d in blocks:
            fig.text(x0, y, head, fontsize=9, weight="bold")
            fig.text(x0 + 0.2, y, f"{d['total']:,} points", fontsize=8.5, color="0.2")
            fig.text(x0 + 0.28, y, f"({over})", fontsize=7.5, color="0.35")
            y -= 0.024
            for k, v in d.items():
                if k == "total":
                    continue
                fig.text(x0 + 0.015, y, k, fontsize=8.5)
                fig.text(x0 + 0.3, y, f"{v:,}", fontsize=8.5, ha="right", family="monospace")
                fig.text(x0 + 0.31, y, f"{100.0 * v / max(d['total'], 1):.1f} %", fontsize=8, color="0.3")
                y -= 0.022
            y -= 0.008
        if "passive" not in c:
            fig.text(x0, y, "Passivity: not computed (no [frequency] in the sweep)", fontsize=8.5)
            y -= 0.026
        if "stability" not in c:
            fig.text(x0, y, "Closed loop: not computed (no contact / stiffness axes)", fontsize=8.5)
            y -= 0.026
        for name, h, what, over in (
                ("assumption1", "Assumption 1", "rank J = rank RJ = n", "config. × selection"),
                ("c1_holds", "C1", "S J = J", "config. × selection"),
                ("prop2_analytic", "Prop. 2 analytic", "(21 a–d)", "config. × gains"),
                ("prop2_numeric", "Prop. 2 numeric", "Y_τ passive", "config. × gains")):
            if res.has(name):
                d, m, _ = res.vars[name]
                fig.text(x0, y, h, fontsize=8.5, weight="bold")
                fig.text(x0 + 0.115, y, f"{what} at {int(np.sum((d == 1) & ~m)):,} of {d.size:,}", fontsize=8.5)
                fig.text(x0 + 0.335, y, f"({over})", fontsize=7.5, color="0.35")
                y -= 0.024

        # contents
        y -= 0.012
        fig.text(x0, y, "Pages", fontsize=9.5, weight="bold")
        y -= 0.022
        for i, (t, _) in enumerate(doc.plans):
            if y < 0.16:
                fig.text(x0, y, f"… and {len(doc.plans) - i} more", fontsize=7.5)
                break
            fig.text(x0, y, f"{i + 1:>3}  {t}", fontsize=7.5)
            y -= 0.018

        # provenance
        h, note = sweep_hash(res)
        prov1 = " · ".join(f"{lab} {a[k]}" for lab, k in (("kdm_sweep", "kdm_sweep_version"), ("created", "created"),
                                                          ("jax", "jax_version"), ("device", "device")) if k in a)
        fig.text(0.04, 0.105, "Provenance", fontsize=9, weight="bold")
        fig.text(0.04, 0.083, prov1 or "(no provenance attributes)", fontsize=7.5, color="0.2")
        fig.text(0.04, 0.064, f"sweep TOML SHA-256: {h or '–'} ({note})", fontsize=7.5, color="0.2",
                 family="monospace")
        if res.notes:
            fig.text(0.04, 0.046, "notes: " + "; ".join(res.notes), fontsize=7, color="0.35")

    doc.add(title, draw)

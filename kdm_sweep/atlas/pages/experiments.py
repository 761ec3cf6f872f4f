"""Page 7, Experiments 1–3 simulated (the paper's Figs. 12–16): joint torques and
the wrench at P, desired against measured, one row per scenario."""

from __future__ import annotations

import numpy as np

from ..layout import Doc, chunked, decorate, fmt_num, fmt_signed, paged, pretty
from ..reader import AtlasData, model_index
from ..style import COMPONENT_COLORS, MAX_EXP_ROWS, OI, RASTER_POINTS


_CTRL = {"A": "controller A (S = I, passive)", "B": "controller B (S = {fx,fy,fz}, not passive)",
         "AB": "controller A, then B (live switch, z carried over)"}


def _scenario_text(res: AtlasData, name: str):
    """``(row title, controller, clamp)`` of a scenario label ``exp<k>_<controller>_<clamp>``."""
    parts = str(name).split("_")
    if len(parts) != 3:
        return str(name), None, None
    exp, ctrl, where = parts
    num = exp[3:] if exp.startswith("exp") else exp
    L = res.attrs.get("landmark_handle")
    wtxt = {"P": "clamp at the tip P (contact 0)",
            "H": f"clamp at the handle H (contact {fmt_num(L)} m)" if L is not None else "clamp at the handle H"}
    return f"Experiment {num} · {_CTRL.get(ctrl, 'controller ' + ctrl)} · {wtxt.get(where, 'clamp at ' + where)}", ctrl, where


def plan(doc: Doc):
    """A page per ``MAX_EXP_ROWS`` scenarios; none without ``sim_tau_meas`` or ``sim_w_e`` over
    time."""
    res = doc.res
    have_tau = res.has("sim_tau_meas")
    have_w = res.has("sim_w_e")
    if not (have_tau or have_w) or "time" not in res.coords or "scenario" not in res.coords:
        return
    scen = list(enumerate(str(s) for s in res.coords["scenario"]))
    chunks = chunked(scen, MAX_EXP_ROWS)
    a = res.attrs
    p = [f"{lab} = {fmt_num(a[k])}{u}" for lab, k, u in (("k_t", "sim_stiffness", " N/m"), ("τ_max", "sim_tau_max", ""),
                                                         ("dt", "sim_dt", " s"), ("w_d period", "sim_period", " s"),
                                                         ("Exp. 2 Δq(0)", "sim_perturbation", ""))
         if k in a]
    if "sim_q0" in a:
        p.insert(0, "q0 = (" + ", ".join(fmt_num(v) for v in np.ravel(a["sim_q0"])) + ")")
    sub = ("paper Figs. 12–16 · Kp = 0.6 I, Ki = I, B = 50 I, J at P (base axes) · " + ", ".join(p))
    base = "Experiments 1–3 simulated"
    for ci, chunk in enumerate(chunks):
        title = paged(base, ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            decorate(fig, res, title, sub, page, n_pages)
            _experiments_page(fig, res, chunk, len(chunks[0]))

        doc.add(title, draw)


def _effort_label(res: AtlasData, joints) -> str:
    """'joint torques τ [N·m; N for d₄]': N·m for a revolute joint, N for a prismatic
    one, told apart by the unit of the joint's coordinate (m; rad or none: revolute)."""
    prismatic = [pretty(j) for j in joints if res.units.get(j) == "m"]
    if not prismatic:
        return "joint torques τ [N·m]"
    if len(prismatic) == len(joints):
        return "joint forces τ [N]"
    return f"joint torques τ [N·m; N for {', '.join(prismatic)}]"


def _lims(*arrays):
    """y limits around the finite values of ``arrays`` (8 % margins)."""
    vals = np.concatenate([np.ravel(a) for a in arrays if a is not None and np.size(a)]) if arrays else np.zeros(1)
    vals = vals[np.isfinite(vals)]
    if not vals.size:
        return -1.0, 1.0
    lo, hi = float(vals.min()), float(vals.max())
    span = hi - lo
    if span <= 1e-12 * max(1.0, abs(hi)):
        pad = max(abs(hi) * 0.1, 1e-3)
        return lo - pad, hi + pad
    return lo - 0.08 * span, hi + 0.08 * span


def _experiments_page(fig, res, chunk, slots):
    """A row per scenario of ``chunk``: joint torques, forces and moments at P."""
    from matplotlib.lines import Line2D

    t = np.asarray(res.coords["time"], float)
    nl, li = model_index(res, "nonlinear"), model_index(res, "linear")
    main = nl if nl is not None else 0
    raster = len(t) > RASTER_POINTS
    jn = [str(j) for j in res.coords.get("sim_joint", ["q1", "q2", "q3"])]
    panels = []
    if res.has("sim_tau_meas"):
        panels.append(("tau", _effort_label(res, jn)))
    if res.has("sim_w_e"):
        panels += [("forces", "forces at P, f [N]"), ("moments", "moments at P, m [N·m]")]
    rows = max(len(chunk), slots)
    top, bottom = 0.845, 0.12
    gs = fig.add_gridspec(rows, len(panels), left=0.065, right=0.985, top=top, bottom=bottom, wspace=0.27,
                          hspace=0.72)
    comp = [str(c) for c in res.coords.get("component", ["fx", "fy", "fz", "mx", "my", "mz"])]
    gr = res.vars.get("sim_growth_rate")
    al = res.vars.get("sim_alpha")
    sat = res.vars.get("sim_saturation_time")
    tmax = res.attrs.get("sim_tau_max")
    for r, (si, name) in enumerate(chunk):
        head, ctrl, where = _scenario_text(res, name)
        facts = []
        if gr is not None and gr[2] == ("scenario", "model"):
            for mi, lab in ((nl, "nonlinear"), (li, "linear")):
                if mi is not None and not gr[1][si, mi]:
                    facts.append(f"growth rate {fmt_signed(gr[0][si, mi])} /s ({lab})")
        alpha = None
        if al is not None and al[2] == ("scenario",) and not al[1][si]:
            alpha = float(al[0][si])
            facts.append(f"α = {fmt_signed(alpha)} /s")
        g_main = float(gr[0][si, main]) if gr is not None and not gr[1][si, main] else None
        diverges = (alpha is not None and alpha > 0) or (alpha is None and g_main is not None and g_main > 1e-2)
        verdict = "DIVERGES (unstable)" if diverges else "stable"
        if diverges and ctrl == "B" and where == "H":
            verdict = "DIVERGES: B at H, not passive, unstable"
        if sat is not None and not sat[1][si, main]:
            facts.append(f"command reaches ±{fmt_num(tmax) if tmax is not None else 'τ_max'} at "
                         f"t = {float(sat[0][si, main]):.1f} s (nonlinear)")
        axes = [fig.add_subplot(gs[r, c]) for c in range(len(panels))]
        for ax, (what, ylabel) in zip(axes, panels):
            if what == "tau":
                des = res.vars["sim_tau_d"][0][si] if res.has("sim_tau_d") else None
                meas = res.vars["sim_tau_meas"][0][si]
                idx = list(range(meas.shape[-1]))
            else:
                des = res.vars["sim_w_d"][0][si] if res.has("sim_w_d") else None
                meas = res.vars["sim_w_e"][0][si]
                idx = [0, 1, 2] if what == "forces" else [3, 4, 5]
            shown = []
            for k, i in enumerate(idx):
                col = COMPONENT_COLORS[k % 3]
                if des is not None:
                    ax.plot(t, des[main, :, i], color=col, lw=2.6, alpha=0.35, solid_capstyle="butt",
                            rasterized=raster, zorder=1)
                    shown.append(des[main, :, i])
                ax.plot(t, meas[main, :, i], color=col, lw=0.9, rasterized=raster, zorder=3)
                shown.append(meas[main, :, i])
                if li is not None and li != main:
                    ax.plot(t, meas[li, :, i], color=col, lw=0.8, ls=(0, (4, 2)), rasterized=raster, zorder=2)
            lo, hi = _lims(*shown)
            ax.set_ylim(lo, hi)
            ax.set_xlim(t[0], t[-1])
            if li is not None and li != main:
                lin = meas[li][:, idx]
                peak = float(np.nanmax(np.abs(lin))) if lin.size else 0.0
                if lin.size and (np.nanmax(lin) > hi or np.nanmin(lin) < lo):
                    ax.annotate(f"linear model off-scale: max |·| = {peak:.3g}", xy=(0.01, 0.97),
                                xycoords="axes fraction", ha="left", va="top", fontsize=6.5, color="0.2",
                                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8), zorder=6)
            ax.set_ylabel(ylabel, fontsize=7.5)
            ax.grid(True, lw=0.3, color="0.88")
            ax.set_xlabel("time t [s]", fontsize=7.5, labelpad=1)
        # row title over the whole row
        bb = axes[0].get_position()
        bb_last = axes[-1].get_position()
        fig.text(bb.x0, bb.y1 + 0.03, head, fontsize=9, weight="bold", va="bottom")
        fig.text(bb.x0, bb.y1 + 0.008, " · ".join(facts), fontsize=7.5, va="bottom", color="0.2")
        fig.text(bb_last.x1, bb.y1 + 0.008, verdict, fontsize=9, weight="bold", va="bottom", ha="right",
                 color=OI["vermillion"] if diverges else OI["blue"])
    handles = [Line2D([], [], color=COMPONENT_COLORS[k], lw=1.2) for k in range(3)]
    labels = [f"{pretty(jn[k]) if k < len(jn) else ''} / {comp[k]} / {comp[k + 3]}" for k in range(3)]
    handles += [Line2D([], [], color="0.4", lw=2.6, alpha=0.35), Line2D([], [], color="0.2", lw=0.9)]
    labels += ["desired (τ_d = Jᵀ S w_d, w_d)", "measured, nonlinear model"]
    if li is not None and nl is not None:
        handles.append(Line2D([], [], color="0.2", lw=0.8, ls=(0, (4, 2))))
        labels.append("measured, linear model")
    fig.legend(handles=handles, labels=labels, loc="lower center", bbox_to_anchor=(0.5, 0.045),
               ncol=len(handles), frameon=False)

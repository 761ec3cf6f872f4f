"""Page 8 (after the Experiments), the time from the switch A → B to saturation in the
paper's Experiment 2 protocol (clamp at H, controller A for ``sim_sat_switch_time``,
then B; footnote 4: the paper's force saturates ≈ 150 ms after the switch), over the
PI-output scale c (or k_i) × the clamp stiffness k_t, one heat map per controller
sampling (``sat_sampling``).

Colour: the time after the switch [s] on a log scale, one colour bar for the page;
each cell states it (ms below 1 s). Cells where the command does not reach τ_max
within the simulated horizon are left uncoloured over grey hatching, with B's growth
rate instead; cells where controller A is unstable (at P or at H: ``sat_map_a_stable``
= 0) are crossed and washed out (their "time" is that of a loop that diverges under
A too); the cells that saturate within ``sim_sat_fast`` (0.2 s) with A stable are
outlined together (thick black edge). Read from ``sat_map_time``,
``sat_map_a_stable``, ``sat_map_rate_b`` (and ``sat_map_fast``) and the ``sim_sat_*``
attributes; none of it → no page."""

from __future__ import annotations

import textwrap

import numpy as np

from ..layout import Doc, cell_edges, decorate, fmt_num, fmt_pow10, hatch_background, panel_title
from ..reader import AtlasData
from ..style import MASK_GREY, OI

TITLE = "Time to saturation after the switch A → B (Experiment 2)"
NAMES = ("sat_map_time", "sat_map_a_stable", "sat_map_rate_b", "sat_map_rate_a", "sat_map_fast")
REQUIRED = ("sat_map_time", "sat_map_a_stable")


def _variables(res: AtlasData) -> dict:
    """The page's variables, from ``res.vars`` or, where :class:`AtlasData` does not read
    them, straight from the file (``(data, mask, dims)``, as AtlasData stores them)."""
    out = {k: res.vars[k] for k in NAMES if k in res.vars}
    missing = [k for k in NAMES if k not in out]
    if missing:
        from ...io.store import open_result, read_variable

        try:
            with open_result(res.path) as f:
                for k in missing:
                    if k in f:
                        data, mask, dims = read_variable(f, k)
                        if all(d in res.coords for d in dims):
                            out[k] = (data, mask, dims)
        except Exception as e:  # noqa: BLE001 - report, don't crash
            res.notes.append(f"saturation map unreadable ({type(e).__name__})")
    return out


def plan(doc: Doc):
    """One page; none without ``sat_map_time`` and ``sat_map_a_stable`` over (sampling, c or
    k_i, stiffness) and the protocol's ``sim_sat_switch_time``."""
    res = doc.res
    if "sim_sat_switch_time" not in res.attrs:
        return
    v = _variables(res)
    if not all(k in v for k in REQUIRED):
        return
    dims = v["sat_map_time"][2]
    if len(dims) != 3 or dims[0] != "sat_sampling" or dims[2] != "sat_stiffness" or \
            dims[1] not in ("sat_scale", "sat_ki") or v["sat_map_a_stable"][2] != dims:
        return
    a = res.attrs
    ki = fmt_num(a.get("sim_sat_ki", 1.0)) if dims[1] == "sat_scale" else "k_i"
    scale = "c Kp, c Ki" if dims[1] == "sat_scale" else f"c = {fmt_num(a.get('sim_sat_scale', 1.0))}"
    sub = (f"Exp. 2 protocol: clamp at H, w_d = 0, controller A for t < {fmt_num(a['sim_sat_switch_time'])} s, then B "
           f"(z carried over); a {fmt_num(a.get('sim_sat_perturbation_force', float('nan')))} N kick at the switch · "
           f"Kp = {fmt_num(a.get('sim_sat_kp', 0.6))} I, Ki = {ki} I, B = {fmt_num(a.get('sim_sat_b', 50.0))} I "
           f"({scale}), τ_max = {fmt_num(a.get('sim_sat_tau_max', 5.0))}")
    sub2 = (f"{a.get('sim_sat_model', 'linear')} model (until the first saturation the command is unclipped), "
            f"RK4 dt = {fmt_num(1e3 * float(a.get('sim_sat_dt', 0)))} ms, "
            f"{fmt_num(a.get('sim_sat_horizon', float('nan')))} s simulated after the switch")

    def draw(fig, page, n_pages):
        decorate(fig, res, TITLE, sub, page, n_pages)
        fig.text(0.04, 0.905, sub2, fontsize=8.5, va="baseline", color="0.25")
        _saturation_page(fig, res, v)

    doc.add(TITLE, draw)


def _fmt_time(t) -> str:
    return f"{1e3 * t:.0f} ms" if t < 0.9995 else f"{t:.2f} s"


def _outline(ax, inside, xe, ye, **kw):
    """The boundary of the union of the cells where ``inside`` (rows: y, columns: x)."""
    ny, nx = inside.shape
    pad = np.zeros((ny + 2, nx + 2), bool)
    pad[1:-1, 1:-1] = inside
    segs = []
    for i in range(ny):
        for j in range(nx):
            if not inside[i, j]:
                continue
            if not pad[i + 1, j]:  # left
                segs.append([(xe[j], ye[i]), (xe[j], ye[i + 1])])
            if not pad[i + 1, j + 2]:  # right
                segs.append([(xe[j + 1], ye[i]), (xe[j + 1], ye[i + 1])])
            if not pad[i, j + 1]:  # below
                segs.append([(xe[j], ye[i]), (xe[j + 1], ye[i])])
            if not pad[i + 2, j + 1]:  # above
                segs.append([(xe[j], ye[i + 1]), (xe[j + 1], ye[i + 1])])
    if segs:
        from matplotlib.collections import LineCollection

        ax.add_collection(LineCollection(segs, **kw))
    return len(segs)


def _saturation_page(fig, res, v):
    """One heat map per sampling setting, the colour bar, the legend and the notes."""
    import matplotlib as mpl
    from matplotlib.colors import LogNorm
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    a = res.attrs
    t, tmask, dims = v["sat_map_time"]
    stable = np.asarray(v["sat_map_a_stable"][0]) == 1
    rate_b = v.get("sat_map_rate_b")
    fast_flag = v.get("sat_map_fast")
    fast_s = float(a.get("sim_sat_fast", 0.2))
    horizon = float(a.get("sim_sat_horizon", np.nan))
    labels = [str(s) for s in res.coords["sat_sampling"]]
    g = np.asarray(res.coords[dims[1]], float)
    k = np.asarray(res.coords["sat_stiffness"], float)
    ge, ke = cell_edges(g), cell_edges(k, log=bool(np.all(k > 0)) and len(k) > 1)
    tv = np.ma.masked_array(np.asarray(t, float), np.asarray(tmask, bool) | ~np.isfinite(t))
    tmin = float(tv.min()) if tv.count() else 0.01
    vmax = horizon if np.isfinite(horizon) and horizon > 0 else (float(tv.max()) if tv.count() else 1.0)
    norm = LogNorm(vmin=max(min(tmin, 0.01), 1e-4), vmax=max(vmax, 2 * max(tmin, 1e-4)))
    cmap = mpl.colormaps["viridis"]
    n = len(labels)
    gs = fig.add_gridspec(1, n, left=0.065, right=0.87, top=0.83, bottom=0.27, wspace=0.16)
    any_never = any_unstable = any_fast = False
    for si, lab in enumerate(labels):
        ax = fig.add_subplot(gs[0, si])
        T = tv[si].T  # rows: stiffness (y), columns: c (x)
        st = stable[si].T
        fast = (np.asarray(fast_flag[0][si]).T == 1) if fast_flag is not None else \
            (~np.ma.getmaskarray(T) & (T.filled(np.inf) <= fast_s) & st)
        never = np.ma.getmaskarray(T)
        if never.any():
            hatch_background(ax)
            any_never = True
        mesh = ax.pcolormesh(ge, ke, T, cmap=cmap, norm=norm, shading="flat", edgecolors="white", linewidth=0.6,
                             rasterized=True, zorder=1)
        mesh.set_antialiased(False)
        # washed out where A is unstable
        un = np.ma.masked_array(np.ones(st.shape), st)
        if (~st).any():
            any_unstable = True
            ax.pcolormesh(ge, ke, un, cmap=mpl.colors.ListedColormap(["white"]), alpha=0.55, shading="flat",
                          rasterized=True, zorder=2)
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(mpl.ticker.FuncFormatter(fmt_pow10))
        ax.set_xticks(g)
        ax.set_xticklabels([fmt_num(x) for x in g])
        ax.set_xlim(ge[[0, -1]])
        ax.set_ylim(ke[[0, -1]])
        ax.yaxis.set_minor_formatter(mpl.ticker.NullFormatter())
        ax.tick_params(axis="y", which="minor", left=False)
        xc = g
        yc = np.sqrt(ke[:-1] * ke[1:]) if np.all(ke > 0) else 0.5 * (ke[:-1] + ke[1:])
        for i in range(len(k)):
            for j in range(len(g)):
                val = T[i, j]
                if np.ma.is_masked(val):
                    txt = f"> {fmt_num(horizon)} s" if np.isfinite(horizon) else "—"
                    if rate_b is not None:
                        txt += f"\nα_B {float(rate_b[0][si].T[i, j]):.2g}/s"
                    color = "0.25"
                else:
                    txt = _fmt_time(float(val))
                    color = "white" if norm(float(val)) < 0.55 else "black"
                if not st[i, j]:
                    color = "0.15"
                ax.text(xc[j], yc[i], txt, ha="center", va="center", fontsize=6.2, color=color, zorder=4)
                if not st[i, j]:
                    ax.plot([xc[j]], [yc[i] * (ke[i + 1] / ke[i]) ** 0.3 if np.all(ke > 0) else yc[i]],
                            marker="x", ms=4.5, mew=0.8, color=OI["vermillion"], zorder=5)
        if _outline(ax, fast, ge, ke, colors="k", linewidths=2.4, zorder=6):
            any_fast = True
        ax.set_xlabel("PI-output scale c  (c Kp, c Ki)" if dims[1] == "sat_scale" else "integral gain k_i")
        if si == 0:
            ax.set_ylabel("clamp stiffness k_t [N/m]")
        n_fast, n_un = int(fast.sum()), int((~st).sum())
        panel_title(ax, lab, f"saturates ≤ {_fmt_time(fast_s)} with A stable: {n_fast} of {fast.size} cells · "
                    f"A unstable: {n_un}")
    cax = fig.add_axes([0.89, 0.27, 0.014, 0.56])
    cb = fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), cax=cax)
    cb.set_label("time from the switch to the first |τ_cmd| ≥ τ_max  [s]  (log)")
    handles, hl = [], []
    if any_fast:
        handles.append(Line2D([], [], color="k", lw=2.4))
        hl.append(f"saturates ≤ {_fmt_time(fast_s)} after the switch, A stable (the paper: ≈ 150 ms, footnote 4)")
    if any_unstable:
        handles.append(Line2D([], [], ls="none", marker="x", ms=5, mew=0.8, color=OI["vermillion"]))
        hl.append("controller A unstable at P or at H (washed out)")
    if any_never:
        handles.append(Patch(facecolor="white", edgecolor=MASK_GREY, hatch="////", linewidth=0.5))
        hl.append("no saturation within the horizon (B's growth rate α_B given)")
    if handles:
        fig.legend(handles=handles, labels=hl, loc="lower center", bbox_to_anchor=(0.47, 0.15), ncol=2,
                   frameon=False)
    text = ("c multiplies the PI output only: τ_c = sat(τ_d + c Kp (τ_d − τ_meas) + c Ki z), ż = τ_d − τ_meas; "
            "c = 1 is the literal SI reading of the paper's gains. Across the instrument B measures g = −d4/(L − d4) "
            "times A's torque: for c Kp |g| < 1 it diverges at about c Ki |g| / (1 − c Kp |g|) (0.36 /s at c = 1, "
            "rigid clamp); beyond, the divergence is set by the clamp's mechanics and grows with k_t. A's stability: "
            "the continuous spectral abscissa, or the spectral radius of the ZOH-discretised loop when sampled (the "
            "axial d4 force loop, lightly damped, is what sampling and delay destabilise at stiff clamps). "
            + _literal(res))
    y = 0.115
    for line in textwrap.wrap(text, 190):
        fig.text(0.065, y, line, fontsize=7.2, color="0.25")
        y -= 0.018


def _literal(res) -> str:
    """The literal reading's saturation time from the Experiments pages (exp2_B_H: B from the
    start with the same perturbation), where the file has it."""
    sat = res.vars.get("sim_saturation_time")
    if sat is None or "scenario" not in res.coords or sat[2] != ("scenario", "model"):
        return ""
    scen = [str(s) for s in res.coords["scenario"]]
    if "exp2_B_H" not in scen:
        return ""
    models = [str(m) for m in res.coords.get("model", [])]
    mi = models.index("nonlinear") if "nonlinear" in models else 0
    si = scen.index("exp2_B_H")
    if sat[1][si, mi]:
        return ""
    kt = res.attrs.get("sim_stiffness")
    return (f"Experiments pages (c = 1, k_t = {fmt_num(kt)} N/m, continuous): B at H reaches τ_max "
            f"{float(sat[0][si, mi]):.1f} s after it starts (exp2_B_H).")

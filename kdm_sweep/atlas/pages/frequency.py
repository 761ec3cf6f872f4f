"""Page 4, the frequency curves at the worst point of each selection (in the manner
of MATLAB's ``passiveplot``): ν(ω) above, λ_min and λ_max of H(ω) below."""

from __future__ import annotations

import numpy as np

from ..layout import (Doc, chunked, decorate, fmt_num, fmt_pow10, grid_shape, paged, panel_title, pretty,
                      sel_title, unit_suffix, where_text)
from ...numerics import ties
from ..reader import worst_points
from ..style import MAX_FREQ, OI


def plan(doc: Doc):
    """A page per ``MAX_FREQ`` selections; none without ``nu_worst`` over (selection, omega)."""
    res = doc.res
    if not res.has("nu_worst") or "omega" not in res.coords:
        return
    if res.vars["nu_worst"][2] != ("selection", "omega"):
        res.notes.append("nu_worst: unexpected dimensions, frequency page skipped")
        return
    sels = list(enumerate(res.selections()))
    chunks = chunked(sels, MAX_FREQ)
    base = "Frequency curves at the worst point of each selection"
    sub = ("ν(ω) = λmin(H)/max|λ(H)| and the extreme eigenvalues of H(ω) = Y(jω) + Y(jω)ᴴ at the point of "
           "smallest passivity index (like MATLAB's passiveplot)")
    worst = worst_points(res)
    for ci, chunk in enumerate(chunks):
        title = paged(base, ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            decorate(fig, res, title, sub, page, n_pages)
            _frequency_page(fig, res, chunk, len(chunks[0]), worst)

        doc.add(title, draw)


def _symlog_ticks(ax, linthresh, vmax):
    """Ticks ±10ᵏ (at most 3 decades a side) and 0 on a symlog y axis."""
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    lo, hi = int(np.ceil(np.log10(linthresh))), int(np.floor(np.log10(vmax)))
    step = max(1, int(np.ceil((hi - lo + 1) / 3)))
    ks = list(range(hi, lo - 1, -step))
    ticks = sorted([10.0 ** k for k in ks] + [-(10.0 ** k) for k in ks] + [0.0])
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(fmt_pow10))


def _frequency_page(fig, res, chunk, slots, worst):
    """Per selection of ``chunk``: ν(ω) above, λmin and λmax of H(ω) below, the minimising ω marked."""
    from matplotlib.lines import Line2D

    om = np.asarray(res.coords["omega"], float)
    nu_d, nu_m, _ = res.vars["nu_worst"]
    lmin = res.vars.get("lambda_min_worst")
    lmax = res.vars.get("lambda_max_worst")
    conf = res.vars.get("worst_config")
    gains = res.vars.get("worst_gains")
    rows, cols = grid_shape(max(len(chunk), slots))
    gs = fig.add_gridspec(rows, cols, left=0.07, right=0.97, top=0.83 if rows == 1 else 0.84, bottom=0.14,
                          wspace=0.3, hspace=0.62)
    for k, (si, label) in enumerate(chunk):
        sub = gs[k // cols, k % cols].subgridspec(2, 1, hspace=0.08, height_ratios=[1, 1.25])
        ax1 = fig.add_subplot(sub[0])
        ax2 = fig.add_subplot(sub[1], sharex=ax1)
        if nu_m[si].all():
            ax1.text(0.5, 0.5, "no defined point", transform=ax1.transAxes, ha="center", va="center")
            ax1.set_xscale("log")
            panel_title(ax1, sel_title(label), "")
            ax2.set_xlabel("ω [rad/s]")
            continue
        nu = nu_d[si]
        i_min = ties.first_min(nu)
        w_min, nu_min, src = float(om[i_min]), float(np.min(nu)), "grid argmin of ν"
        if worst is not None and worst[si] is not None and worst[si][2] is not None:
            w_min, nu_min, src = worst[si][2], worst[si][0], "passivity_omega"
        ax1.axhline(0.0, color="0.5", lw=0.7, zorder=1)
        ax1.semilogx(om, nu, color="k", lw=1.1, zorder=2)
        ax1.axvline(w_min, color="0.3", lw=0.8, ls=(0, (2, 2)), zorder=1)
        ax1.plot([w_min], [nu_min], "o", ms=5, mfc="white", mec=OI["vermillion"], mew=1.3, zorder=4, clip_on=False)
        ax1.set_ylim(-1.08, 1.08)
        ax1.set_ylabel("ν(ω) [–]")
        ax1.tick_params(labelbottom=False)
        ax1.grid(True, which="major", lw=0.3, color="0.85")
        vmax = 0.0
        for v, color, name in ((lmin, OI["vermillion"], "λmin"), (lmax, OI["blue"], "λmax")):
            if v is None or v[1][si].all():
                continue
            ax2.plot(om, v[0][si], color=color, lw=1.1, label=name)
            vmax = max(vmax, float(np.max(np.abs(v[0][si]))))
        ax2.axhline(0.0, color="0.5", lw=0.7, zorder=1)
        ax2.axvline(w_min, color="0.3", lw=0.8, ls=(0, (2, 2)), zorder=1)
        if vmax > 0:
            lt = 10.0 ** np.floor(np.log10(vmax * 1e-5))
            ax2.set_yscale("symlog", linthresh=lt, linscale=0.5)
            ax2.set_ylim(-1.6 * vmax, 1.6 * vmax)
            _symlog_ticks(ax2, lt, vmax)
            ax2.annotate(f"linear within ±{fmt_pow10(lt)}", xy=(0.99, 0.03), xycoords="axes fraction",
                         ha="right", va="bottom", fontsize=6, color="0.4")
        ax2.set_ylabel("λmin, λmax of H(ω) [SI]")
        ax2.set_xscale("log")
        ax2.set_xlim(om[0], om[-1])
        ax2.set_xlabel("ω [rad/s]")
        ax2.grid(True, which="major", lw=0.3, color="0.85")
        where = ""
        if conf is not None and not conf[1][si].all() and "joint" in res.coords:
            where = ", ".join(f"{pretty(str(j))} = {fmt_num(conf[0][si][i])}{unit_suffix(res, str(j))}"
                              for i, j in enumerate(res.coords["joint"]))
        elif worst is not None and worst[si] is not None:
            where = where_text(res, worst[si][1])
        if gains is not None and not gains[1][si].all() and "gain" in res.coords:
            g = [f"{n} = {fmt_num(gains[0][si][i])}" for i, n in enumerate(res.coords["gain"]) if res.size(str(n)) > 1]
            where += (" · " if where and g else "") + ", ".join(g)
        panel_title(ax1, sel_title(label) + (f" at {where}" if where else ""),
                    f"min ν = {nu_min:.3g} at ω = {w_min:.3g} rad/s ({src})".replace("-", "−"), size=8)
    handles = [Line2D([], [], color="k", lw=1.1, label="ν(ω)"),
               Line2D([], [], color=OI["vermillion"], lw=1.1, label="λmin(H(ω))"),
               Line2D([], [], color=OI["blue"], lw=1.1, label="λmax(H(ω))"),
               Line2D([], [], color="0.3", lw=0.8, ls=(0, (2, 2)), marker="o", mfc="white", mec=OI["vermillion"],
                      label="minimising ω (ν at the worst point)")]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.045), ncol=4, frameon=False)

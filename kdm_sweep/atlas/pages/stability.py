"""Page 5, the closed-loop stability over contact × a joint axis (and × stiffness
where it varies), one panel per selection, with the robot's landmarks as lines."""

from __future__ import annotations

import numpy as np

from ..layout import (Doc, axis_label, cell_edges, chunked, decorate, fixed_text, fmt_num, hatch_background,
                      is_dense, paged, panel_axes, panel_title, sel_title, tidy_grid, use_log)
from ..reader import landmarks, take
from ..style import LANDMARK_STYLES, MASK_GREY, MAX_PANELS, STAB_COLORS, STAB_NAMES


def plan(doc: Doc):
    """A set of pages over contact × the landmark joint (else the first joint that varies), another
    over contact × stiffness where it varies; none without ``stability_class`` over contact."""
    res = doc.res
    if not res.has("stability_class"):
        return
    dims = res.vars["stability_class"][2]
    conf = [d for d in res.joints if d in dims]
    if not conf or "contact" not in dims:
        return
    varying = [d for d in conf if res.size(d) > 1]
    lm_axes = [v for k, v in res.attrs.items() if k.startswith("landmark_") and isinstance(v, str)]
    pick = [d for d in varying if d in lm_axes]
    xdim = pick[0] if pick else (varying[0] if varying else conf[0])
    xdims = [xdim]
    if "stiffness" in dims and res.size("stiffness") > 1:
        xdims.append("stiffness")
    sels = list(enumerate(res.selections()))
    chunks = chunked(sels, MAX_PANELS)
    for xd in xdims:
        keep = ["contact", xd, "selection"]
        cls, cmask = take(res, "stability_class", keep)
        alpha = take(res, "spectral_abscissa", keep) if res.has("spectral_abscissa") else None
        others = [d for d in dims if d not in keep]
        sub = fixed_text(res, others)
        base = f"Closed-loop stability over contact × {xd}"
        for ci, chunk in enumerate(chunks):
            title = paged(base, ci, len(chunks))

            def draw(fig, page, n_pages, chunk=chunk, title=title, xd=xd, cls=cls, cmask=cmask, alpha=alpha,
                     sub=sub):
                decorate(fig, res, title, sub, page, n_pages)
                _stability_page(fig, res, xd, cls, cmask, alpha, chunk, len(chunks[0]))

            doc.add(title, draw)


def _stability_page(fig, res, xdim, cls, cmask, alpha, chunk, slots):
    """The panels of ``chunk`` over contact × ``xdim`` and the legend (classes, α = 0, landmarks)."""
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    cmap = ListedColormap([STAB_COLORS[k] for k in (-1, 0, 1, 2)])
    norm = BoundaryNorm([-1.5, -0.5, 0.5, 1.5, 2.5], 4)
    axes = panel_axes(fig, len(chunk), slots, right=0.96)
    dense = is_dense(len(chunk), slots)
    x = np.asarray(res.coords[xdim], float)
    y = np.asarray(res.coords["contact"], float)
    logx = xdim == "stiffness" and use_log(x)
    xe, ye = cell_edges(x, log=logx), cell_edges(y)
    marks = landmarks(res, xdim)
    present, any_contour, any_undef = set(), False, False
    for ax, (si, label) in zip(axes, chunk):
        c = np.where(cmask[..., si], -1, cls[..., si])
        present |= set(np.unique(c).tolist())
        if (c == -1).any():
            any_undef = True
            hatch_background(ax)
        cm = np.ma.masked_array(c, c == -1)  # undefined: the hatched background shows
        mesh = ax.pcolormesh(xe, ye, cm, cmap=cmap, norm=norm, shading="flat", edgecolors="face",
                             linewidth=0.4, rasterized=True, zorder=1)
        mesh.set_antialiased(False)
        if logx:
            ax.set_xscale("log")
        iy, ix = np.nonzero(c == 1)
        if iy.size:  # marginal: a ring per cell, distinct from stable without colour
            ax.scatter(x[ix], y[iy], s=7, marker="o", facecolors="none", edgecolors="k", linewidths=0.5,
                       rasterized=iy.size > 2000, zorder=2)
        if alpha is not None and len(x) > 1 and len(y) > 1:
            a = np.where(c == 1, 0.0, alpha[0][..., si])  # marginal: exactly on α = 0
            a = np.ma.masked_array(a, alpha[1][..., si] | (c == -1))
            if a.count() and a.max() > 0 and a.min() <= 0:
                ax.contour(x, y, a, levels=[0.0], colors="k", linewidths=1.5, zorder=3)
                any_contour = True
        for j, (name, kind, v) in enumerate(marks):
            st = dict(color="k", lw=1.0, ls=LANDMARK_STYLES[j % len(LANDMARK_STYLES)], zorder=4)
            if kind == "diag":
                ax.plot(xe[[0, -1]], xe[[0, -1]], **st)
            elif ye[0] - 1e-12 <= v <= ye[-1] + 1e-12:
                ax.axhline(v, **st)
        ax.set_xlim(xe[[0, -1]])
        ax.set_ylim(ye[[0, -1]])
        ax.set_xlabel(axis_label(res, xdim))
        ax.set_ylabel(axis_label(res, "contact"))
        n = {k: int(np.sum(c == k)) for k in (0, 1, 2, -1)}
        if dense:
            detail = (f"undefined {n[-1]} of {c.size}" if n[-1] == c.size
                      else f"unstable {n[2]} · marginal {n[1]} of {c.size}")
        else:
            detail = (f"stable {n[0]} · marginal {n[1]} · unstable {n[2]}"
                      + (f" · undefined {n[-1]}" if n[-1] else ""))
        panel_title(ax, sel_title(label), detail)
    tidy_grid(axes, slots)
    handles = [Patch(facecolor=STAB_COLORS[k], edgecolor="0.3", linewidth=0.5, label=STAB_NAMES[k])
               for k in (0, 2)]
    if 1 in present:
        handles.insert(1, (Patch(facecolor=STAB_COLORS[1], edgecolor="0.3", linewidth=0.5),
                           Line2D([], [], ls="none", marker="o", ms=3, mfc="none", mec="k", mew=0.5)))
    labels = [STAB_NAMES[0]] + ([STAB_NAMES[1]] if 1 in present else []) + [STAB_NAMES[2]]
    if any_undef:
        handles.append(Patch(facecolor="white", edgecolor=MASK_GREY, hatch="////", linewidth=0.5))
        labels.append(STAB_NAMES[-1])
    if any_contour:
        handles.append(Line2D([], [], color="k", lw=1.5))
        labels.append("spectral abscissa α = 0")
    for j, (name, kind, v) in enumerate(marks):
        handles.append(Line2D([], [], color="k", lw=1.0, ls=LANDMARK_STYLES[j % len(LANDMARK_STYLES)]))
        labels.append(f"{name}: contact = {v}" if kind == "diag" else f"{name}: contact = {fmt_num(v)} m")
    fig.legend(handles=handles, labels=labels, loc="lower center", bbox_to_anchor=(0.5, 0.055),
               ncol=min(len(handles), 5), frameon=False)

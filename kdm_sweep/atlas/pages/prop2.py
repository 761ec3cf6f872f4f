"""Page 6, the Prop. 2 gain plane of ``validate prop2`` and its confusion matrix."""

from __future__ import annotations

import textwrap

from ..layout import Doc, decorate, draw_table
from ..panels import plot_prop2_plane
from ..reader import confusion_from_attr


def plan(doc: Doc):
    """One page; none without ``p2_sigma_max``, ``p2_ratio`` and ``p2_numeric``."""
    res = doc.res
    if not res.has("p2_sigma_max", "p2_ratio", "p2_numeric"):
        return
    title = "Prop. 2 gain plane"
    sub = ("joint-torque control Y_τ = Y_r (I + C) (20): passive iff b(kp+1)/ki ≥ σ_max(M) for scalar gains (24); "
           "cases of validate prop2 (random and MC2E inertias × gain grid)")

    def draw(fig, page, n_pages):
        decorate(fig, res, title, sub, page, n_pages)
        ax = fig.add_axes([0.07, 0.12, 0.5, 0.74])
        num = res.vars["p2_numeric"]
        ana = res.vars.get("p2_analytic")
        conf = plot_prop2_plane(ax, res.vars["p2_sigma_max"][0], res.vars["p2_ratio"][0], num[0],
                                None if ana is None else ana[0])
        x0 = 0.63
        fig.text(x0, 0.84, "Confusion matrix (the plotted cases)", fontsize=10, weight="bold")
        n_tot = sum(conf.values())
        rows = [["numeric: passive", f"{conf[(True, True)]:,}", f"{conf[(True, False)]:,}"],
                ["numeric: not passive", f"{conf[(False, True)]:,}", f"{conf[(False, False)]:,}"]]
        tax = fig.add_axes([x0, 0.72, 0.33, 0.1])
        bad = "#F9DCC4"
        draw_table(tax, ["", "(21 a–d) holds", "(21 a–d) fails"], rows, [0.4, 0.3, 0.3], fontsize=8.5,
                   align=["left", "right", "right"], row_h=1 / 3)
        for (r, c), cell in tax.tables[0].get_celld().items():
            if (r, c) in ((1, 2), (2, 1)) and int(rows[r - 1][c].replace(",", "")) > 0:
                cell.set_facecolor(bad)
        y = 0.68
        agree = conf[(True, True)] + conf[(False, False)]
        fig.text(x0, y, f"{n_tot:,} scalar-gain cases; numeric and analytic agree in {agree:,}"
                 f" ({100.0 * agree / max(n_tot, 1):.2f} %)", fontsize=8)
        y -= 0.04
        stored = confusion_from_attr(res.attrs.get("p2_confusion")) if "p2_confusion" in res.attrs else None
        if stored is not None:
            fig.text(x0, y, "As stored by validate prop2 (p2_confusion)", fontsize=9, weight="bold")
            y -= 0.015
            srows = [["numeric: passive", f"{stored[(True, True)]:,}", f"{stored[(True, False)]:,}"],
                     ["numeric: not passive", f"{stored[(False, True)]:,}", f"{stored[(False, False)]:,}"]]
            sax = fig.add_axes([x0, y - 0.1, 0.33, 0.1])
            draw_table(sax, ["", "(21 a–d) holds", "(21 a–d) fails"], srows, [0.4, 0.3, 0.3], fontsize=8.5,
                       align=["left", "right", "right"], row_h=1 / 3)
            y -= 0.13
            extra = sum(stored.values()) - n_tot
            if extra:
                for line in textwrap.wrap(f"{sum(stored.values()):,} cases, {extra:,} more than on the plane: "
                                          "validate prop2 also counts its non-scalar gain cases, which have no "
                                          "single b(kp+1)/ki to plot.", 75):
                    fig.text(x0, y, line, fontsize=7.5, color="0.25")
                    y -= 0.02
                y -= 0.01
        if "p2_max_disagreement_distance" in res.attrs:
            d = float(res.attrs["p2_max_disagreement_distance"])
            fig.text(x0, y, f"largest relative distance |margin| / σ_max(M) of a disagreement: {d:.3g}",
                     fontsize=8)
            y -= 0.035
        text = ("numeric: Property 1 applied to Y_τ (poles, residues at s = 0 and at ∞, ν ≥ −1e-9 on the ω grid). "
                "analytic: conditions (21 a–d), (21c) read as its symmetric part (57); for scalar gains they "
                "reduce to (24): b(kp+1)/ki − σ_max(M) ≥ 0. Points on the diagonal are on the boundary; "
                "validate prop2 probes it at relative distances 1e-2, 1e-4 and 1e-8 on both sides.")
        for line in textwrap.wrap(text, 75):
            fig.text(x0, y, line, fontsize=7.5, color="0.25")
            y -= 0.02

    doc.add(title, draw)

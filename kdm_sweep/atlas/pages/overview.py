"""Page 2, the selection overview: a table, one row per selection, of the passive
and closed-loop stable fractions, the Assumption-1 failures, condition C1 and the
worst passivity index and where it occurs."""

from __future__ import annotations

import textwrap

import numpy as np

from ..layout import Doc, chunked, decorate, draw_table, fmt_percent, paged, where_text
from ..reader import along, worst_points
from ..style import A4_LANDSCAPE, MAX_TABLE_ROWS


def plan(doc: Doc):
    """A page per ``MAX_TABLE_ROWS`` selections; none without a selection axis or a per-selection
    verdict."""
    res = doc.res
    if "selection" not in res.coords or not any(
            res.has(n) for n in ("passive", "passivity_index", "stability_class", "c1_holds")):
        return
    sels = res.selections()
    S = len(sels)

    def per_sel(name, test):
        if not res.has(name):
            return None, 0
        d, m = along(res, name, "selection")
        hit = test(d, m).reshape(S, -1) if d.shape[0] == S else None
        return (None, 0) if hit is None else (hit.sum(axis=1), hit.shape[1])

    pas, n_pas = per_sel("passive", lambda d, m: (d == 1) & ~m)
    stab, n_cl = per_sel("stability_class", lambda d, m: (d == 0) & ~m)
    unst, _ = per_sel("stability_class", lambda d, m: (d == 2) & ~m)
    a1_fail, n_conf = per_sel("assumption1", lambda d, m: (d != 1) | m)
    c1, n_c1 = per_sel("c1_holds", lambda d, m: (d == 1) & ~m)
    worst = worst_points(res)
    header = ["selection S", "n"]
    align = ["left", "right"]
    if pas is not None:
        header.append("passive")
        align.append("right")
    if stab is not None:
        header += ["stable (closed loop)", "unstable"]
        align += ["right", "right"]
    if a1_fail is not None:
        header.append("Assumption 1 fails")
        align.append("right")
    if c1 is not None:
        header.append("C1: S J = J everywhere")
        align.append("left")
    if worst is not None:
        header += ["worst ν", "where (configuration)", "ω at the worst [rad/s]"]
        align += ["right", "left", "right"]
    rows = []
    for i, s in enumerate(sels):
        r = [s, str(len(s.split(",")))]
        if pas is not None:
            r.append(f"{fmt_percent(pas[i], n_pas)} ({int(pas[i]):,})")
        if stab is not None:
            r += [f"{fmt_percent(stab[i], n_cl)} ({int(stab[i]):,})", fmt_percent(unst[i], n_cl)]
        if a1_fail is not None:
            r.append(f"{int(a1_fail[i]):,} of {n_conf:,}")
        if c1 is not None:
            r.append("yes" if c1[i] == n_c1 else f"no (holds at {int(c1[i]):,} of {n_c1:,})")
        if worst is not None:
            w = worst[i]
            if w is None:
                r += ["–", "no defined point", "–"]
            else:
                r += [f"{w[0]:.3g}".replace("-", "−"), where_text(res, w[1]),
                      "–" if w[2] is None else f"{w[2]:.4g}"]
        rows.append(r)
    cap = []
    if pas is not None:
        cap.append(f"passive: fraction of the {n_pas:,} points (configuration × gains) of each selection")
    if stab is not None:
        cap.append(f"stable / unstable: of the {n_cl:,} closed-loop points (× contact × stiffness)")
    notes = ["Fractions: " + "; ".join(cap) + ". Undefined points (Assumption 1 fails) count as neither."]
    if worst is not None:
        notes.append("worst ν: the smallest passivity index over the selection's defined points (ν ∈ [−1, 1]; "
                     "|ν| ≲ 1e-12 is round-off on the passivity boundary, e.g. S = I); ω: where the minimum over "
                     "ω is reached (passivity_omega)")
    chunks = chunked(list(range(S)), MAX_TABLE_ROWS)
    widths_raw = [max(4, 1.15 * len(h), max([len(str(r[c])) for r in rows] or [0])) + 3 for c, h in enumerate(header)]
    tot = float(sum(widths_raw))
    widths = [w / tot for w in widths_raw]
    fs = float(np.clip(0.92 * A4_LANDSCAPE[0] * 72 / (0.55 * tot), 5.5, 8.5))
    for ci, chunk in enumerate(chunks):
        title = paged("Selection overview", ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            decorate(fig, res, title, "per selection: passivity (Property 1), closed-loop stability, "
                     "Assumption 1, condition C1 of Prop. 3 and the worst passivity index", page, n_pages)
            n_rows = len(chunks[0]) + 1
            row_h = min(0.034, 0.64 / n_rows)
            height = row_h * n_rows
            ax = fig.add_axes([0.04, 0.88 - height, 0.92, height])
            shade = [None] * len(chunk)
            if pas is not None:
                shade = ["#DCEBF5" if pas[i] == n_pas and n_pas else None for i in chunk]
            draw_table(ax, header, [rows[i] for i in chunk], widths, fontsize=fs, align=align,
                       row_h=1.0 / n_rows, shade=shade)
            y = 0.88 - height - 0.03
            if pas is not None and any(shade):
                fig.text(0.04, y, "Rows shaded blue: passive at every point.", fontsize=7.5, color="0.25")
                y -= 0.022
            for n in notes:
                for line in textwrap.wrap(n, 190):
                    fig.text(0.04, y, line, fontsize=7.5, color="0.25")
                    y -= 0.02

        doc.add(title, draw)

"""Page 8, the passive selections found by the finder: the rows that satisfy
``S J = J`` at every grid configuration first, then the near misses."""

from __future__ import annotations

import numpy as np

from ..layout import Doc, chunked, decorate, draw_table, paged
from ..style import MAX_TABLE_ROWS, OI


def plan(doc: Doc):
    """A page per ``MAX_TABLE_ROWS`` rows; none without the finder's variables."""
    res = doc.res
    need = ("finder_point", "finder_frame", "finder_selection", "finder_residual")
    if not res.has(*need):
        return
    point, frame, sel = (res.vars[n][0] for n in need[:3])
    resid = np.asarray(res.vars["finder_residual"][0], float)
    found = (np.asarray(res.vars["finder_found"][0]).astype(int) == 1 if res.has("finder_found")
             else resid <= 1e-12)
    order = sorted(range(len(resid)), key=lambda i: (not found[i], float(f"{resid[i]:.6e}"), i))
    header = ["#", "result", "expression point", "frame", "selection S", "worst residual max|S J − J| / max|J|"]
    rows = [[str(k + 1), "found: S J = J" if found[i] else "near miss", str(point[i]), str(frame[i]),
             str(sel[i]), f"{resid[i]:.3e}"] for k, i in enumerate(order)]
    shade = ["#DCEBF5" if found[i] else None for i in order]
    n_found = int(found.sum())
    sub = (f"{n_found} of {len(rows)} rows satisfy C1 (S J = J) at every configuration of the sweep grid (Prop. 3); "
           "near miss: the selection with the smallest worst C1 residual at that expression point and frame")
    chunks = chunked(list(range(len(rows))), MAX_TABLE_ROWS)
    for ci, chunk in enumerate(chunks):
        title = paged("Passive selections found", ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            decorate(fig, res, title, sub, page, n_pages)
            n_rows = len(chunks[0]) + 1
            height = min(0.74, 0.03 * n_rows)
            ax = fig.add_axes([0.04, 0.88 - height, 0.92, height])
            draw_table(ax, header, [rows[i] for i in chunk], [0.04, 0.13, 0.25, 0.08, 0.2, 0.3], fontsize=8,
                       align=["right", "left", "left", "left", "left", "right"], row_h=1.0 / n_rows,
                       shade=[shade[i] for i in chunk])
            y = 0.88 - height - 0.035
            if n_found == 0:
                fig.text(0.04, y, f"No selection S ≠ I satisfies S J = J over the whole grid: all {len(rows)} rows are "
                         "near misses (force control with such an S is not passive for every contact; S = I is).",
                         fontsize=8.5, weight="bold", color=OI["vermillion"])
            else:
                fig.text(0.04, y, "Rows shaded blue: S J = J at every grid configuration (C1); with Assumption 1, "
                         "force control with that S at that point and frame is passive (Prop. 3).", fontsize=8)
            fig.text(0.04, y - 0.025, "Residual: max over the grid of max|S J − J| / max|J| (0 for a passive "
                     "selection); frame: the axes J is expressed in (base or tool).", fontsize=7.5, color="0.3")

        doc.add(title, draw)

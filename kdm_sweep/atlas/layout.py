"""Page furniture shared by the atlas pages: the page plan (:class:`Doc`), figures
and their title, subtitle and footer, panel grids, panel titles, tables, the
hatching of undefined points, and the formatting of labels and numbers. Matplotlib
is imported inside the functions that draw."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from .style import A4_LANDSCAPE, MASK_GREY

if TYPE_CHECKING:
    from .reader import AtlasData

# ------------------------------------------------------------------------ formatting
_GREEK = {"theta": "θ", "alpha": "α", "phi": "φ", "psi": "ψ"}
_SUB = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")
_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def pretty(dim: str) -> str:
    """Axis name for labels, e.g. theta1 -> θ₁, d4 -> d₄ (plain Unicode: no mathtext fonts)."""
    if dim == "contact":
        return "contact δ"
    if dim == "stiffness":
        return "stiffness k_t"
    base = dim.rstrip("0123456789")
    return _GREEK.get(base, base) + dim[len(base):].translate(_SUB)


def axis_label(res: AtlasData, dim: str) -> str:
    """'θ₁ [rad]'; the contact axis says what it measures where the file's ``contact``
    coordinate has a ``long_name``: 'contact δ (distance from the tip) [m]'."""
    u = res.units.get(dim, "")
    long_name = res.long_names.get(dim, "") if dim == "contact" else ""
    extra = f" ({long_name})" if long_name else ""
    return f"{pretty(dim)}{extra} [{u}]" if u and u != "1" else f"{pretty(dim)}{extra} [–]"


def unit_suffix(res: AtlasData, dim: str) -> str:
    """' rad' after a value of ``dim`` ('' for a dimensionless one)."""
    u = res.units.get(dim, "")
    return f" {u}" if u and u != "1" else ""


def fmt_num(v) -> str:
    """Four significant digits."""
    return f"{float(v):.4g}"


def fmt_signed(v, digits=3) -> str:
    """'+0.123', '−1.2e-05' (Unicode minus; '–' for a non-finite value)."""
    v = float(v)
    if not np.isfinite(v):
        return "–"
    if v != 0 and (abs(v) < 10 ** -(digits) or abs(v) >= 1e5):
        s = f"{v:+.{digits - 1}e}"
    else:
        s = f"{v:+.{digits}g}"
    return s.replace("-", "−")


def fmt_pow10(v, _pos=None) -> str:
    """A power of ten as '10⁻³' (a tick formatter)."""
    if v == 0:
        return "0"
    k = int(round(np.log10(abs(v))))
    s = "1" if k == 0 else ("10" if k == 1 else "10" + str(k).translate(_SUP))
    return ("−" if v < 0 else "") + s


def fixed_text(res: AtlasData, dims: list[str], fixed: dict | None = None) -> str:
    """'theta2 = -0.6 rad (1 of 33) · kp = 0.6 · …' for the axes held fixed."""
    fixed = fixed or {}
    parts = []
    for d in dims:
        if d not in res.coords or d in ("selection", "omega"):
            continue
        i = fixed.get(d, 0)
        s = f"{d} = {fmt_num(res.coords[d][i])}{unit_suffix(res, d)}"
        if res.size(d) > 1:
            s += f" ({i + 1} of {res.size(d)})"
        parts.append(s)
    return "fixed: " + " · ".join(parts) if parts else ""


def sel_title(label: str) -> str:
    """Panel title of a selection: 'S = {fx,fy,fz}', 'S = I  (…)' for all six components."""
    if label == "fx,fy,fz,mx,my,mz":
        return "S = I  (fx,fy,fz,mx,my,mz)"
    return f"S = {{{label}}}"


def where_text(res: AtlasData, where: dict) -> str:
    """'θ₁ = 0.1, θ₂ = −0.3, kp = 2' for a point ``{dim: value}``: the joints, and the
    gains that vary."""
    parts = [f"{pretty(d)} = {fmt_num(v)}" for d, v in where.items() if d in res.joints]
    parts += [f"{d} = {fmt_num(v)}" for d, v in where.items() if d in ("kp", "ki", "b") and res.size(d) > 1]
    return ", ".join(parts)


def spacing(v: np.ndarray) -> str:
    """'linear', 'log' or 'list' for a coordinate of three values or more, else ''."""
    v = np.asarray(v, float)
    if len(v) < 3:
        return ""
    d = np.diff(v)
    if np.allclose(d, d[0], rtol=1e-6, atol=1e-15):
        return "linear"
    if np.all(v > 0):
        r = v[1:] / v[:-1]
        if np.allclose(r, r[0], rtol=1e-6):
            return "log"
    return "list"


def cell_edges(v, log=False) -> np.ndarray:
    """Cell edges around centres ``v`` (any spacing; one value gets a unit-ish cell);
    geometric midpoints where ``log``."""
    v = np.asarray(v, float)
    if log:
        return np.exp(cell_edges(np.log(v)))
    if len(v) == 1:
        h = 0.05 * abs(v[0]) if v[0] != 0 else 0.5
        return np.array([v[0] - h, v[0] + h])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def use_log(v) -> bool:
    """A log axis for a positive, log-spaced or wide (max/min ≥ 5) coordinate."""
    v = np.asarray(v, float)
    return len(v) > 1 and bool(np.all(v > 0)) and (spacing(v) == "log" or v.max() / v.min() >= 5)


def fmt_percent(n, total) -> str:
    """'12.5 %' of ``total`` ('–' for none)."""
    if not total:
        return "–"
    return f"{100.0 * n / total:.1f} %"


def chunked(items, k):
    """``items`` in pages of ``k`` (one empty page for none)."""
    return [items[i:i + k] for i in range(0, len(items), k)] or [[]]


def paged(base: str, i: int, n: int) -> str:
    """Title of page ``i`` of a set of ``n``: 'base (2/3)'."""
    return base + (f" ({i + 1}/{n})" if n > 1 else "")


# ------------------------------------------------------------------------ pages
class Doc:
    """The atlas being planned: the data ``res`` and the pages, in order, as
    ``(title, draw(fig, page_no, n_pages))``; a page's ``plan(doc)`` adds its own."""

    def __init__(self, res: AtlasData):
        self.res = res
        self.plans: list[tuple[str, Callable]] = []

    def add(self, title, draw):
        self.plans.append((title, draw))


def new_figure(size=A4_LANDSCAPE):
    """A figure outside pyplot (no global state), an A4 landscape page by default."""
    from matplotlib.figure import Figure

    return Figure(figsize=size)


def decorate(fig, res: AtlasData, title: str, subtitle: str, page: int, n_pages: int):
    """Title, subtitle (what is held fixed), footer and 'page k of N'."""
    fig.text(0.04, 0.955, title, fontsize=15, weight="bold", va="baseline")
    if subtitle:
        fig.text(0.04, 0.925, subtitle, fontsize=8.5, va="baseline", color="0.25")
    fig.text(0.04, 0.025, f"kdm_sweep stability atlas · {res.name} · {res.path.name}", fontsize=7,
             color="0.35")
    fig.text(0.96, 0.025, f"page {page} of {n_pages}", fontsize=8, ha="right")


def grid_shape(n: int) -> tuple[int, int]:
    """(rows, columns) of a page of ``n`` panels (at most 4 × 6)."""
    for limit, shape in ((1, (1, 1)), (2, (1, 2)), (3, (1, 3)), (4, (2, 2)), (6, (2, 3)), (8, (2, 4)),
                         (9, (3, 3)), (12, (3, 4)), (15, (3, 5)), (16, (4, 4)), (20, (4, 5))):
        if n <= limit:
            return shape
    return 4, 6


def panel_axes(fig, n: int, slots: int, right: float = 0.885):
    """``n`` panel axes on the grid for ``slots`` panels (the same grid on every page of a set)."""
    rows, cols = grid_shape(max(n, slots))
    gs = fig.add_gridspec(rows, cols, left=0.065, right=right, top=0.86, bottom=0.17,
                          wspace=0.32 if 1 < cols < 4 else (0.22 if cols >= 4 else 0.2),
                          hspace={1: 0.2, 2: 0.55, 3: 0.62, 4: 0.72}[rows])
    return [fig.add_subplot(gs[i // cols, i % cols]) for i in range(n)]


def is_dense(n: int, slots: int) -> bool:
    """Whether the grid has 4 columns or more (shorter panel details)."""
    return grid_shape(max(n, slots))[1] >= 4


def tidy_grid(axes, slots: int):
    """On dense grids (4+ columns), label y on the first column and x on the lowest
    panel of each column only (all panels of a page share their axes)."""
    n = len(axes)
    rows, cols = grid_shape(max(n, slots))
    if cols < 4:
        return
    for i, ax in enumerate(axes):
        if i % cols:
            ax.set_ylabel("")
        if i + cols < n:
            ax.set_xlabel("")


def panel_title(ax, title: str, detail: str, size=8.5):
    """A panel's title, with a line of ``detail`` in small grey between it and the axes."""
    ax.set_title(title, fontsize=size, pad=13 if detail else 6)
    if detail:
        ax.annotate(detail, xy=(0.5, 1.0), xycoords="axes fraction", xytext=(0, 3),
                    textcoords="offset points", ha="center", va="bottom", fontsize=6.5, color="0.25")


def hatch_background(ax):
    """Grey hatching behind the panel: shows through where the data are undefined."""
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, facecolor="white",
                           edgecolor=MASK_GREY, hatch="////", linewidth=0, zorder=0))


def draw_table(ax, header, rows, widths, fontsize=7.5, align=None, row_h=None, shade=None):
    """A plain table filling the top of ``ax`` (axes off): header row shaded,
    alternate body rows tinted; ``align`` per column ('left'/'right'/'center');
    ``shade[i]`` an optional face colour for body row i."""
    ax.set_axis_off()
    n = len(rows) + 1
    row_h = row_h or min(0.06, 1.0 / max(n, 1))
    tab = ax.table(cellText=rows or [[""] * len(header)], colLabels=header, colWidths=widths,
                   bbox=[0, 1 - row_h * n, 1, row_h * n], cellLoc="left")
    tab.auto_set_font_size(False)
    tab.set_fontsize(fontsize)
    align = align or ["left"] * len(header)
    for (r, c), cell in tab.get_celld().items():
        cell.set_height(row_h)
        cell.set_linewidth(0.4)
        cell.set_edgecolor("0.6")
        cell.get_text().set_horizontalalignment(align[c] if r > 0 else ("left" if align[c] == "left" else "center"))
        if r == 0:
            cell.set_facecolor("#E8E8E8")
            cell.get_text().set_weight("bold")
        elif shade is not None and shade[r - 1]:
            cell.set_facecolor(shade[r - 1])
        elif r % 2 == 0:
            cell.set_facecolor("#F6F6F6")
    return tab

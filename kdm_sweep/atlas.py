"""The stability atlas (SPEC §9, ``kdm-sweep atlas OUT.h5 -o ATLAS.pdf``): a PDF drawn
from a result file (SPEC §8) alone.

Pages, A4 landscape, vector (the colour meshes of the maps rasterized at 200 dpi,
which also avoids the seams viewers draw between vector cells, and time traces
longer than ``RASTER_POINTS`` samples; contours, lines and text stay vector),
each with a title, a subtitle stating what is held fixed, and
"page k of N"; in this order, a page whose quantities are absent from the file is
left out (never an error):

1. **Cover**: what was swept (robot, joints, expression point and frame,
   controller, gain sets, environment, every sweep axis with its size, range, unit
   and spacing), the counts of passive / not passive / undefined points and of
   stable / marginal / unstable / undefined closed-loop points (undefined = the
   Assumption-1 failures), the extras in the file, the list of pages and the
   provenance (kdm_sweep version, SHA-256 of the stored sweep TOML checked against
   the stored ``sweep_sha256``, creation date, JAX version, device).
2. **Selection overview**: a table, one row per selection: the fraction of points
   passive and closed-loop stable (and unstable), the Assumption-1 failures, whether
   C1 (``S J = J``) holds at every configuration, the worst passivity index and the
   configuration (and gains, where they vary) and ω where it occurs.
3. **Passivity index** ``ν = min_ω λ_min(H)/max|λ(H)|`` over the first two joint
   axes that have more than one value, one panel per selection (small multiples,
   at most 24 a page). Diverging colours (``RdBu``: red = not passive) with a
   norm centred on 0 and shared by all panels, half-range ``max|ν|`` clipped to
   [0.05, 1] so that round-off (``|ν| ~ 1e-16`` for S = I) stays white. The
   ``ν = 0`` contour is drawn at ``ν = −1e-9`` (the default passivity tolerance
   of SPEC §4), so points on the boundary to round-off count as passive; where
   the full Property-1 verdict ``passive`` changes inside a panel its boundary is
   drawn dashed. Undefined points (Assumption 1 fails) are grey hatched. With a
   single varying joint axis (e.g. ``one_dof``), each panel is a line of ν.
   :func:`plot_passivity_panel` draws one panel from arrays.
4. **Frequency curves** (``nu_worst``, ``lambda_min_worst``, ``lambda_max_worst``),
   in the manner of MATLAB's ``passiveplot``: per selection, ν(ω) above and
   λ_min(H(ω)), λ_max(H(ω)) below (symlog axis: λ_min ~ −c/ω spans decades) at
   the selection's worst point, log ω axis, the minimising ω marked (the stored
   ``passivity_omega`` at that point, which a refinement may have moved off the
   grid; else the grid argmin of ν). At most 6 selections a page.
5. **Closed-loop stability** over contact × one joint axis, one panel per
   selection: categorical colours (Okabe–Ito: sky blue stable, yellow
   marginal with a ring on each marginal cell, vermillion unstable, grey hatched
   undefined), the contour ``α = 0`` of the spectral abscissa (marginal points
   are put at α = 0 exactly, so the contour encloses the unstable points
   ``α > ε``), and the robot's landmarks as lines: a number is a contact
   coordinate (mc2e tip 0 and handle L; one_dof pivot 0 and sensor l_s); a string
   names a joint (mc2e fulcrum = ``d4``): the diagonal ``contact = d4`` when that
   joint is the plotted axis, else a line at its fixed value. The joint axis
   plotted is the landmark joint (d4) when it has more than one value, else the
   first joint axis with more than one value. When the stiffness axis has more
   than one value, the same maps over contact × stiffness follow (log axis for a
   log-spaced or wide stiffness range).
6. **Prop. 2 gain plane** (``p2_*``): x = σ_max(M), y = b(kp+1)/ki, log–log, the
   numeric verdict (Property 1 on Y_τ) as Okabe–Ito blue circles (passive) and
   vermillion crosses (not), the analytic boundary y = x of (24), cases where
   (21 a–d) disagrees with the numeric verdict ringed, and the confusion matrix
   of the plotted cases as a table (beside the one stored by ``validate prop2``,
   which also counts the non-scalar gain cases that have no place on the plane).
   :func:`plot_prop2_plane` draws the plane from arrays.
7. **Experiments 1–3 simulated** (``sim_*``), after the paper's Figs. 12–16: one
   row per scenario (at most 3 a page): joint torques, end-effector forces and
   moments at P, desired (wide pale line) against measured (nonlinear model
   solid, linear model dashed; the axis limits follow the nonlinear model and the
   desired signal, a linear trace leaving them is stated in the panel). The row
   title gives the growth rate of each model, the linear spectral abscissa α and
   the verdict (B at H diverges), and the saturation time where the command
   reaches ±τ_max.
8. **Passive selections found** (``finder_*``): the finder's table, the rows that
   satisfy ``S J = J`` at every grid configuration first, then the best near
   misses, by residual.

Every axis not plotted is held at its index 0; the fixed values are given in the
subtitle under each page title.
"""

from __future__ import annotations

import ast
import hashlib
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np

from .store import open_result, read_coord, read_variable

__all__ = ["render_atlas", "plot_passivity_panel", "passivity_panel_figure", "plot_prop2_plane",
           "prop2_plane_figure"]

A4_LANDSCAPE = (11.69, 8.27)
PASSIVITY_TOL = 1e-9  # SPEC §4 default tolerance on ν
MAX_PANELS = 24  # map panels per page (4 × 6)
MAX_FREQ = 6  # frequency-curve selections per page
MAX_EXP_ROWS = 3  # experiment scenarios per page
MAX_TABLE_ROWS = 24  # table rows per page
RASTER_POINTS = 50_000  # rasterize a time trace above this many samples (vector is smaller below)
RASTER_DPI = 200

# Okabe & Ito (2008) colour-blind-safe palette
OI = {"black": "#000000", "orange": "#E69F00", "sky": "#56B4E9", "green": "#009E73",
      "yellow": "#F0E442", "blue": "#0072B2", "vermillion": "#D55E00", "purple": "#CC79A7"}
STAB_COLORS = {-1: "#BBBBBB", 0: OI["sky"], 1: OI["yellow"], 2: OI["vermillion"]}
STAB_NAMES = {-1: "undefined (Assumption 1 fails)", 0: "stable (α < −ε)", 1: "marginal (|α| ≤ ε)",
              2: "unstable (α > ε)"}
COMPONENT_COLORS = (OI["blue"], OI["orange"], OI["green"])
MASK_GREY = "#999999"
LANDMARK_STYLES = [(0, (1, 1.5)), (0, (6, 2)), (0, (6, 2, 1.5, 2)), (0, (3, 1, 1, 1, 1, 1))]

_RC = {
    "pdf.fonttype": 42,  # TrueType: text stays searchable / extractable
    "font.size": 8,
    "axes.titlesize": 8.5,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7.5,
    "hatch.linewidth": 0.6,
    "pdf.compression": 9,
    "axes.unicode_minus": True,
}

# the extras' coordinates (kdm_sweep.extras): not sweep axes
_EXTRA_COORDS = ("joint", "gain", "p2_case", "finder_row", "scenario", "model", "time", "sim_joint",
                 "component")
_SWEEP_KINDS = ("joint", "gain", "selection", "contact", "stiffness", "frequency")


# ----------------------------------------------------------------------------- data
class _Result:
    """Everything the atlas needs, read once from the HDF5 file."""

    VARIABLES = ("passivity_index", "passive", "passivity_omega", "spectral_abscissa", "stability_class",
                 "assumption1", "c1_holds", "prop2_analytic", "prop2_numeric",
                 "nu_worst", "lambda_min_worst", "lambda_max_worst", "worst_config", "worst_gains",
                 "p2_sigma_max", "p2_ratio", "p2_numeric", "p2_analytic",
                 "finder_point", "finder_frame", "finder_selection", "finder_residual", "finder_found",
                 "sim_tau_d", "sim_tau_meas", "sim_q", "sim_w_d", "sim_w_e", "sim_growth_rate",
                 "sim_saturation_time", "sim_max_force", "sim_alpha")

    def __init__(self, path):
        self.path = Path(path)
        self.notes: list[str] = []
        with open_result(path) as f:
            self.attrs = {k: _py(v) for k, v in f.attrs.items()}
            self.coords: dict[str, np.ndarray] = {}
            self.units: dict[str, str] = {}
            self.kinds: dict[str, str] = {}
            for name, d in f.items():
                if _py(d.attrs.get("CLASS", b"")) == "DIMENSION_SCALE":
                    try:
                        self.coords[name] = read_coord(f, name)
                        self.units[name] = str(_py(d.attrs.get("units", "")))
                        self.kinds[name] = str(_py(d.attrs.get("kind", "")))
                    except Exception as e:  # noqa: BLE001 - report, don't crash
                        self.notes.append(f"coordinate {name} unreadable ({type(e).__name__})")
            self.vars: dict[str, tuple[np.ndarray, np.ndarray, tuple[str, ...]]] = {}
            for name in self.VARIABLES:
                if name not in f:
                    continue
                try:
                    data, mask, dims = read_variable(f, name)
                except Exception as e:  # noqa: BLE001
                    self.notes.append(f"variable {name} unreadable ({type(e).__name__})")
                    continue
                if data.dtype.kind in "OS":
                    data = np.array([x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x)
                                     for x in data.ravel()], dtype=object).reshape(data.shape)
                if name == "stability_class":
                    mask = mask | (data == -1)
                if any(d not in self.coords for d in dims):
                    self.notes.append(f"variable {name}: a dimension has no coordinate")
                    continue
                self.vars[name] = (data, mask, dims)
        joints = [j for j in str(self.attrs.get("joints", "")).split(",") if j]
        if not joints:  # fall back on the coordinates' kind
            joints = [n for n in self.coords if self.kinds.get(n) == "joint"] or [
                n for n in self.coords if n not in ("kp", "ki", "b", "selection", "contact", "stiffness", "omega")
                and n not in _EXTRA_COORDS]
        self.joints = [j for j in joints if j in self.coords]
        try:
            self.toml = tomllib.loads(str(self.attrs.get("sweep", "")))
        except Exception:  # noqa: BLE001
            self.toml = {}

    def size(self, dim):
        return len(self.coords[dim]) if dim in self.coords else 1

    def selections(self):
        if "selection" not in self.coords:
            return ["(no selection axis)"]
        return [str(s) for s in self.coords["selection"]]

    def has(self, *names):
        return all(n in self.vars for n in names)

    def sweep_axes(self):
        """The sweep's own axes (not the extras' coordinates), in file order."""
        out = []
        for n in self.coords:
            k = self.kinds.get(n, "")
            if k in _SWEEP_KINDS or (not k and n not in _EXTRA_COORDS):
                out.append(n)
        return out

    def frozen(self, joint):
        try:
            return float(self.toml["robot"]["frozen"][joint])
        except Exception:  # noqa: BLE001
            return None


def _py(v):
    if isinstance(v, bytes):
        return v.decode("utf-8", "replace")
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v[()]
    if isinstance(v, np.generic):
        return v.item()
    return v


def _take(res: _Result, name: str, keep: list[str], fixed: dict | None = None):
    """``(data, mask)`` of variable ``name`` with axes ``keep`` in that order; every
    other axis at ``fixed.get(dim, 0)``. Axes of ``keep`` absent from it get size 1."""
    data, mask, dims = res.vars[name]
    fixed = fixed or {}
    idx = tuple(slice(None) if d in keep else fixed.get(d, 0) for d in dims)
    sub, m = data[idx], mask[idx]
    kept = [d for d in dims if d in keep]
    for d in keep:
        if d not in kept:
            sub, m, kept = sub[..., None], m[..., None], kept + [d]
    perm = [kept.index(d) for d in keep]
    return np.transpose(sub, perm), np.transpose(m, perm)


def _along(res: _Result, name: str, dim: str):
    """``(data, mask)`` of ``name`` with axis ``dim`` first (added with size 1 if absent)."""
    data, mask, dims = res.vars[name]
    if dim in dims:
        i = dims.index(dim)
        return np.moveaxis(data, i, 0), np.moveaxis(mask, i, 0)
    return data[None], mask[None]


# ------------------------------------------------------------------------ formatting
_GREEK = {"theta": "θ", "alpha": "α", "phi": "φ", "psi": "ψ"}
_SUB = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")
_SUP = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _pretty(dim: str) -> str:
    """Axis name for labels, e.g. theta1 -> θ₁, d4 -> d₄ (plain Unicode: no mathtext fonts)."""
    if dim == "contact":
        return "contact δ"
    if dim == "stiffness":
        return "stiffness k_t"
    base = dim.rstrip("0123456789")
    return _GREEK.get(base, base) + dim[len(base):].translate(_SUB)


def _label(res: _Result, dim: str) -> str:
    u = res.units.get(dim, "")
    extra = " (from the tip)" if dim == "contact" and res.attrs.get("robot") == "mc2e" else ""
    return f"{_pretty(dim)}{extra} [{u}]" if u and u != "1" else f"{_pretty(dim)}{extra} [–]"


def _unit(res: _Result, dim: str) -> str:
    u = res.units.get(dim, "")
    return f" {u}" if u and u != "1" else ""


def _num(v) -> str:
    return f"{float(v):.4g}"


def _signed(v, digits=3) -> str:
    v = float(v)
    if not np.isfinite(v):
        return "–"
    if v != 0 and (abs(v) < 10 ** -(digits) or abs(v) >= 1e5):
        s = f"{v:+.{digits - 1}e}"
    else:
        s = f"{v:+.{digits}g}"
    return s.replace("-", "−")


def _pow10(v, _pos=None) -> str:
    if v == 0:
        return "0"
    k = int(round(np.log10(abs(v))))
    s = "1" if k == 0 else ("10" if k == 1 else "10" + str(k).translate(_SUP))
    return ("−" if v < 0 else "") + s


def _fixed_text(res: _Result, dims: list[str], fixed: dict | None = None) -> str:
    """'theta2 = -0.6 rad (1 of 33) · kp = 0.6 · …' for the axes held fixed."""
    fixed = fixed or {}
    parts = []
    for d in dims:
        if d not in res.coords or d in ("selection", "omega"):
            continue
        i = fixed.get(d, 0)
        s = f"{d} = {_num(res.coords[d][i])}{_unit(res, d)}"
        if res.size(d) > 1:
            s += f" ({i + 1} of {res.size(d)})"
        parts.append(s)
    return "fixed: " + " · ".join(parts) if parts else ""


def _sel_title(label: str) -> str:
    if label == "fx,fy,fz,mx,my,mz":
        return "S = I  (fx,fy,fz,mx,my,mz)"
    return f"S = {{{label}}}"


def _spacing(v: np.ndarray) -> str:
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


def _edges(v, log=False) -> np.ndarray:
    """Cell edges around centres ``v`` (any spacing; one value gets a unit-ish cell);
    geometric midpoints where ``log``."""
    v = np.asarray(v, float)
    if log:
        return np.exp(_edges(np.log(v)))
    if len(v) == 1:
        h = 0.05 * abs(v[0]) if v[0] != 0 else 0.5
        return np.array([v[0] - h, v[0] + h])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


def _use_log(v) -> bool:
    v = np.asarray(v, float)
    return len(v) > 1 and bool(np.all(v > 0)) and (_spacing(v) == "log" or v.max() / v.min() >= 5)


def _cl_fraction(n, total) -> str:
    if not total:
        return "–"
    return f"{100.0 * n / total:.1f} %"


# ------------------------------------------------------------------------------ pages
class _Doc:
    def __init__(self, res: _Result):
        self.res = res
        self.plans: list[tuple[str, callable]] = []  # (title, draw(fig, page_no, n_pages))

    def add(self, title, draw):
        self.plans.append((title, draw))


def _new_figure(size=A4_LANDSCAPE):
    from matplotlib.figure import Figure

    return Figure(figsize=size)


def _decorate(fig, res: _Result, title: str, subtitle: str, page: int, n_pages: int):
    fig.text(0.04, 0.955, title, fontsize=15, weight="bold", va="baseline")
    if subtitle:
        fig.text(0.04, 0.925, subtitle, fontsize=8.5, va="baseline", color="0.25")
    name = res.attrs.get("name", res.path.stem)
    fig.text(0.04, 0.025, f"kdm_sweep stability atlas · {name} · {res.path.name}", fontsize=7,
             color="0.35")
    fig.text(0.96, 0.025, f"page {page} of {n_pages}", fontsize=8, ha="right")


def _grid_shape(n: int) -> tuple[int, int]:
    for limit, shape in ((1, (1, 1)), (2, (1, 2)), (3, (1, 3)), (4, (2, 2)), (6, (2, 3)), (8, (2, 4)),
                         (9, (3, 3)), (12, (3, 4)), (15, (3, 5)), (16, (4, 4)), (20, (4, 5))):
        if n <= limit:
            return shape
    return 4, 6


def _panel_axes(fig, n: int, slots: int, right: float = 0.885):
    """``n`` panel axes on the grid for ``slots`` panels (the same grid on every page of a set)."""
    rows, cols = _grid_shape(max(n, slots))
    gs = fig.add_gridspec(rows, cols, left=0.065, right=right, top=0.86, bottom=0.17,
                          wspace=0.32 if 1 < cols < 4 else (0.22 if cols >= 4 else 0.2),
                          hspace={1: 0.2, 2: 0.55, 3: 0.62, 4: 0.72}[rows])
    return [fig.add_subplot(gs[i // cols, i % cols]) for i in range(n)]


def _dense(n: int, slots: int) -> bool:
    return _grid_shape(max(n, slots))[1] >= 4


def _tidy_grid(axes, slots: int):
    """On dense grids (4+ columns), label y on the first column and x on the lowest
    panel of each column only (all panels of a page share their axes)."""
    n = len(axes)
    rows, cols = _grid_shape(max(n, slots))
    if cols < 4:
        return
    for i, ax in enumerate(axes):
        if i % cols:
            ax.set_ylabel("")
        if i + cols < n:
            ax.set_xlabel("")


def _panel_title(ax, title: str, detail: str, size=8.5):
    ax.set_title(title, fontsize=size, pad=13 if detail else 6)
    if detail:
        ax.annotate(detail, xy=(0.5, 1.0), xycoords="axes fraction", xytext=(0, 3),
                    textcoords="offset points", ha="center", va="bottom", fontsize=6.5, color="0.25")


def _chunks(items, k):
    return [items[i:i + k] for i in range(0, len(items), k)] or [[]]


def _paged(base: str, i: int, n: int) -> str:
    return base + (f" ({i + 1}/{n})" if n > 1 else "")


def _hatch_background(ax):
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, facecolor="white",
                           edgecolor=MASK_GREY, hatch="////", linewidth=0, zorder=0))


def _table(ax, header, rows, widths, fontsize=7.5, align=None, row_h=None, shade=None):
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


# --- cover ----------------------------------------------------------------------------
def _counts(res: _Result):
    out = {}
    if res.has("passive"):
        d, m, _ = res.vars["passive"]
        out["passive"] = {"passive": int(np.sum((d == 1) & ~m)), "not passive": int(np.sum((d == 0) & ~m)),
                          "undefined (Assumption 1 fails)": int(np.sum(m)), "total": int(d.size)}
    elif res.has("passivity_index"):
        d, m, _ = res.vars["passivity_index"]
        out["passive"] = {"ν ≥ −tol": int(np.sum((d >= -PASSIVITY_TOL) & ~m)),
                          "ν < −tol": int(np.sum((d < -PASSIVITY_TOL) & ~m)),
                          "undefined (Assumption 1 fails)": int(np.sum(m)), "total": int(d.size)}
    if res.has("stability_class"):
        d, m, _ = res.vars["stability_class"]
        out["stability"] = {"stable": int(np.sum((d == 0) & ~m)), "marginal": int(np.sum((d == 1) & ~m)),
                            "unstable": int(np.sum((d == 2) & ~m)),
                            "undefined (Assumption 1 fails)": int(np.sum(m)), "total": int(d.size)}
    return out


def _sweep_hash(res: _Result):
    """``(sha256 of the stored sweep TOML, note)``; the note compares it with ``sweep_sha256``."""
    text = res.attrs.get("sweep")
    stored = res.attrs.get("sweep_sha256")
    if not isinstance(text, str):
        return (str(stored) if stored else None), "no sweep TOML stored" + ("; stored hash shown" if stored else "")
    h = hashlib.sha256(text.encode("utf-8")).hexdigest()
    if stored is None:
        return h, "of the stored TOML text"
    return h, ("matches the stored sweep_sha256" if str(stored) == h
               else f"DIFFERS from the stored sweep_sha256 {stored}")


def _extras_present(res: _Result) -> list[str]:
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
        span = f", 0–{_num(t[-1])} s, {len(t):,} samples" if t is not None and len(t) else ""
        out.append(f"Experiments 1–3 simulated ({res.size('scenario')} scenarios × {res.size('model')} models{span})")
    return out


def _plan_cover(doc: _Doc, title: str):
    res = doc.res
    a = res.attrs

    def draw(fig, page, n_pages):
        _decorate(fig, res, title, f"{a.get('controller', '?')} control of {a.get('robot', '?')} · "
                  "passivity (Property 1) and closed-loop stability with a spring contact "
                  "(Zemiti et al., IEEE TCST 18(2), 2010)", page, n_pages)
        lines = [("Robot", f"{a.get('robot', '?')}, active joints {', '.join(res.joints)} (n = {a.get('n', len(res.joints))})")]
        frozen = (res.toml.get("robot", {}) or {}).get("frozen")
        if frozen:
            lines.append(("Frozen joints", ", ".join(f"{k} = {_num(v)}" for k, v in frozen.items())))
        lines.append(("Expression", f"point {a.get('expression_point', '?')}, axes of the "
                                    f"{a.get('expression_frame', '?')} frame"))
        lines.append(("Controller", str(a.get("controller", "?"))))
        gains = [g for g in ("kp", "ki", "b") if g in res.coords]
        if gains:
            sets = int(np.prod([res.size(g) for g in gains]))
            vals = ", ".join(f"{g} ∈ {{{', '.join(_num(v) for v in res.coords[g][:4])}"
                             f"{', …' if res.size(g) > 4 else ''}}}{_unit(res, g)}" for g in gains)
            lines.append(("Gain sets", f"{sets:,} (scalar: kp·I, ki·I, b·I): {vals}"))
        env = []
        if "stiffness" in res.coords:
            k = res.coords["stiffness"]
            env.append(f"k_t ∈ {{{', '.join(_num(v) for v in k[:4])}{', …' if len(k) > 4 else ''}}} N/m")
        env += [f"{k.replace('_', ' ').replace('rotational', 'rot.')} = {_num(a[k])}" for k in ("rotational_stiffness", "damping", "rotational_damping")
                if k in a]
        if env:
            lines.append(("Environment", ", ".join(env)))
        lm = [f"{k[9:]} = {v if isinstance(v, str) else _num(v)}" for k, v in a.items() if k.startswith("landmark_")]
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
                rng = f"{_num(vv.min())} … {_num(vv.max())}" if len(vv) > 1 else _num(vv[0])
                unit, sp = res.units.get(name, ""), _spacing(vv)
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
        c = _counts(res)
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
        h, note = _sweep_hash(res)
        prov1 = " · ".join(f"{lab} {a[k]}" for lab, k in (("kdm_sweep", "kdm_sweep_version"), ("created", "created"),
                                                           ("jax", "jax_version"), ("device", "device")) if k in a)
        fig.text(0.04, 0.105, "Provenance", fontsize=9, weight="bold")
        fig.text(0.04, 0.083, prov1 or "(no provenance attributes)", fontsize=7.5, color="0.2")
        fig.text(0.04, 0.064, f"sweep TOML SHA-256: {h or '–'} ({note})", fontsize=7.5, color="0.2",
                 family="monospace")
        if res.notes:
            fig.text(0.04, 0.046, "notes: " + "; ".join(res.notes), fontsize=7, color="0.35")

    doc.add(title, draw)


# --- selection overview --------------------------------------------------------------
def _worst_points(res: _Result):
    """Per selection: ``(ν_min, {dim: value}, ω or None, flat index)`` of the smallest
    defined passivity index, or None where the selection has no defined point."""
    if not res.has("passivity_index"):
        return None
    data, mask = _along(res, "passivity_index", "selection")
    dims = [d for d in res.vars["passivity_index"][2] if d != "selection"]
    om = _along(res, "passivity_omega", "selection") if res.has("passivity_omega") else None
    out = []
    for s in range(data.shape[0]):
        v = np.where(mask[s], np.inf, data[s])
        if not np.isfinite(v).any():
            out.append(None)
            continue
        k = np.unravel_index(int(np.argmin(v)), v.shape)
        where = {d: float(res.coords[d][k[i]]) for i, d in enumerate(dims)}
        w = float(om[0][s][k]) if om is not None and not om[1][s][k] else None
        out.append((float(v[k]), where, w, k))
    return out


def _where_text(res: _Result, where: dict) -> str:
    parts = [f"{_pretty(d)} = {_num(v)}" for d, v in where.items() if d in res.joints]
    parts += [f"{d} = {_num(v)}" for d, v in where.items() if d in ("kp", "ki", "b") and res.size(d) > 1]
    return ", ".join(parts)


def _plan_overview(doc: _Doc):
    res = doc.res
    if "selection" not in res.coords or not any(res.has(n) for n in ("passive", "passivity_index",
                                                                       "stability_class", "c1_holds")):
        return
    sels = res.selections()
    S = len(sels)

    def per_sel(name, test):
        if not res.has(name):
            return None, 0
        d, m = _along(res, name, "selection")
        hit = test(d, m).reshape(S, -1) if d.shape[0] == S else None
        return (None, 0) if hit is None else (hit.sum(axis=1), hit.shape[1])

    pas, n_pas = per_sel("passive", lambda d, m: (d == 1) & ~m)
    stab, n_cl = per_sel("stability_class", lambda d, m: (d == 0) & ~m)
    unst, _ = per_sel("stability_class", lambda d, m: (d == 2) & ~m)
    a1_fail, n_conf = per_sel("assumption1", lambda d, m: (d != 1) | m)
    c1, n_c1 = per_sel("c1_holds", lambda d, m: (d == 1) & ~m)
    worst = _worst_points(res)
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
            r.append(f"{_cl_fraction(pas[i], n_pas)} ({int(pas[i]):,})")
        if stab is not None:
            r += [f"{_cl_fraction(stab[i], n_cl)} ({int(stab[i]):,})", _cl_fraction(unst[i], n_cl)]
        if a1_fail is not None:
            r.append(f"{int(a1_fail[i]):,} of {n_conf:,}")
        if c1 is not None:
            r.append("yes" if c1[i] == n_c1 else f"no (holds at {int(c1[i]):,} of {n_c1:,})")
        if worst is not None:
            w = worst[i]
            if w is None:
                r += ["–", "no defined point", "–"]
            else:
                r += [f"{w[0]:.3g}".replace("-", "−"), _where_text(res, w[1]),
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
    chunks = _chunks(list(range(S)), MAX_TABLE_ROWS)
    widths_raw = [max(4, 1.15 * len(h), max([len(str(r[c])) for r in rows] or [0])) + 3 for c, h in enumerate(header)]
    tot = float(sum(widths_raw))
    widths = [w / tot for w in widths_raw]
    fs = float(np.clip(0.92 * A4_LANDSCAPE[0] * 72 / (0.55 * tot), 5.5, 8.5))
    for ci, chunk in enumerate(chunks):
        title = _paged("Selection overview", ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, "per selection: passivity (Property 1), closed-loop stability, "
                      "Assumption 1, condition C1 of Prop. 3 and the worst passivity index", page, n_pages)
            n_rows = len(chunks[0]) + 1
            row_h = min(0.034, 0.64 / n_rows)
            height = row_h * n_rows
            ax = fig.add_axes([0.04, 0.88 - height, 0.92, height])
            shade = [None] * len(chunk)
            if pas is not None:
                shade = ["#DCEBF5" if pas[i] == n_pas and n_pas else None for i in chunk]
            _table(ax, header, [rows[i] for i in chunk], widths, fontsize=fs, align=align,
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


# --- passivity -------------------------------------------------------------------------
def _plan_passivity(doc: _Doc):
    res = doc.res
    if not res.has("passivity_index"):
        return
    dims = res.vars["passivity_index"][2]
    conf = [d for d in res.joints if d in dims]
    if not conf:
        return
    varying = [d for d in conf if res.size(d) > 1]
    two_d = len(varying) >= 2
    keep = varying[:2] if two_d else [varying[0] if varying else conf[0]]
    data, mask = _take(res, "passivity_index", keep[::-1] + ["selection"])  # (y, x, sel) or (x, sel)
    good = data[~mask]
    h = _halfrange(good)
    verdict = _take(res, "passive", keep[::-1] + ["selection"]) if res.has("passive") else None
    others = [d for d in dims if d not in keep and d != "selection"]
    sub = _fixed_text(res, others)
    sels = list(enumerate(res.selections()))
    chunks = _chunks(sels, MAX_PANELS)
    base = (f"Passivity index ν over {keep[0]} × {keep[1]}" if two_d
            else f"Passivity index ν along {keep[0]}")
    for ci, chunk in enumerate(chunks):
        title = _paged(base, ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, sub, page, n_pages)
            _passivity_page(fig, res, keep, data, mask, verdict, h, chunk, two_d, len(chunks[0]))

        doc.add(title, draw)


def _halfrange(values) -> float:
    values = np.asarray(values, float)
    h = float(np.max(np.abs(values))) if values.size else 1.0
    return min(max(h if np.isfinite(h) else 1.0, 0.05), 1.0)


def _nu_cmap():
    import matplotlib as mpl

    return mpl.colormaps["RdBu"].with_extremes(bad=(0, 0, 0, 0))


def _nu_norm(halfrange):
    from matplotlib.colors import CenteredNorm

    return CenteredNorm(vcenter=0.0, halfrange=halfrange)


def plot_passivity_panel(ax, x, y, nu, mask=None, *, verdict=None, verdict_mask=None, halfrange=None,
                         xlabel="", ylabel="", title="", detail="", rasterized=False):
    """Draw one passivity map ``nu[y, x]`` (``ν`` of SPEC §4) on ``ax``: diverging
    ``RdBu`` colours centred on 0 (half-range ``halfrange``, default ``max|ν|``
    clipped to [0.05, 1]), the contour ``ν = −tol``, the boundary of the Property-1
    ``verdict`` (0/1, optional) dashed, and the points of ``mask`` (Assumption 1
    fails) grey hatched. Returns ``(mappable, flags)``, ``flags`` a dict of what was
    drawn (``mask``, ``contour``, ``verdict``). Usable on its own, from arrays."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    nu = np.asarray(nu, float)
    mask = np.zeros(nu.shape, bool) if mask is None else np.asarray(mask, bool)
    if halfrange is None:
        halfrange = _halfrange(nu[~mask])
    cmap, norm = _nu_cmap(), _nu_norm(halfrange)
    flags = {"mask": bool(mask.any()), "contour": False, "verdict": False}
    val = np.ma.masked_array(nu, mask)
    _hatch_background(ax)
    mesh = ax.pcolormesh(_edges(x), _edges(y), val, cmap=cmap, norm=norm, shading="flat",
                         edgecolors="face", linewidth=0.4, rasterized=rasterized, zorder=1)
    mesh.set_antialiased(False)
    f = val + PASSIVITY_TOL
    if len(x) > 1 and len(y) > 1 and f.count() and f.min() < 0 < f.max():
        ax.contour(x, y, f, levels=[0.0], colors="k", linewidths=1.2, zorder=3)
        flags["contour"] = True
    if verdict is not None and len(x) > 1 and len(y) > 1:
        vm = mask if verdict_mask is None else np.asarray(verdict_mask, bool)
        okv = np.ma.masked_array(np.asarray(verdict, float), vm)
        if okv.count() and okv.min() < 0.5 < okv.max():
            ax.contour(x, y, okv, levels=[0.5], colors="k", linewidths=0.9, linestyles=[(0, (3, 2))], zorder=3)
            flags["verdict"] = True
    ax.set_xlim(_edges(x)[[0, -1]])
    ax.set_ylim(_edges(y)[[0, -1]])
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title or detail:
        _panel_title(ax, title, detail)
    return mesh, flags


def passivity_panel_figure(x, y, nu, mask=None, *, verdict=None, xlabel="θ₁ [rad]", ylabel="θ₂ [rad]",
                           title="", size=(4.2, 3.4)):
    """A small figure: one :func:`plot_passivity_panel` and its colour bar (for tests, previews)."""
    import matplotlib as mpl

    with mpl.rc_context(_RC):
        fig = _new_figure(size)
        ax = fig.add_axes([0.16, 0.14, 0.62, 0.74])
        mesh, _ = plot_passivity_panel(ax, x, y, nu, mask, verdict=verdict, xlabel=xlabel, ylabel=ylabel,
                                       title=title)
        cax = fig.add_axes([0.82, 0.14, 0.035, 0.74])
        fig.colorbar(mesh, cax=cax).set_label("passivity index ν [–]")
    return fig


def _passivity_page(fig, res, keep, data, mask, verdict, h, chunk, two_d, slots):
    import matplotlib as mpl
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    cmap, norm = _nu_cmap(), _nu_norm(h)
    axes = _panel_axes(fig, len(chunk), slots)
    dense = _dense(len(chunk), slots)
    x = np.asarray(res.coords[keep[0]], float)
    any_mask = any_contour = any_verdict = False
    for ax, (si, label) in zip(axes, chunk):
        ok = verdict[0][..., si] if verdict is not None else None
        okm = verdict[1][..., si] if verdict is not None else None
        detail = ""
        if ok is not None:
            n_ok, n_def = int(np.sum((ok == 1) & ~okm)), int(np.sum(~okm))
            detail = (f"passive at {n_ok} of {n_def} defined" if dense
                      else f"passive (Property 1) at {n_ok} of {n_def} defined points")
        if two_d:
            y = np.asarray(res.coords[keep[1]], float)
            _, fl = plot_passivity_panel(ax, x, y, data[..., si], mask[..., si], verdict=ok, verdict_mask=okm,
                                         halfrange=h, xlabel=_label(res, keep[0]), ylabel=_label(res, keep[1]),
                                         title=_sel_title(label), detail=detail, rasterized=True)
            any_mask |= fl["mask"]
            any_contour |= fl["contour"]
            any_verdict |= fl["verdict"]
        else:
            nu = np.ma.masked_array(data[..., si], mask[..., si])
            any_mask |= bool(mask[..., si].any())
            ax.axhline(0.0, color="k", linewidth=0.8, zorder=1)
            ax.plot(x, nu, color="0.35", linewidth=1.0, zorder=2)
            good = ~np.ma.getmaskarray(nu)
            ax.scatter(x[good], nu.data[good], c=nu.data[good], cmap=cmap, norm=norm, s=16,
                       edgecolors="k", linewidths=0.4, zorder=3)
            e = _edges(x)
            bad = np.concatenate([[False], ~good, [False]]).astype(np.int8)
            starts, stops = np.flatnonzero(np.diff(bad) == 1), np.flatnonzero(np.diff(bad) == -1)
            for i0, i1 in zip(starts, stops):  # one hatched span per run of undefined points
                ax.axvspan(e[i0], e[i1], facecolor="white", edgecolor=MASK_GREY, hatch="////",
                           linewidth=0, zorder=0)
            ax.set_xlim(e[[0, -1]])
            ax.set_ylim(-1.08 * h, 1.08 * h)
            ax.set_ylabel("passivity index ν [–]")
            ax.set_xlabel(_label(res, keep[0]))
            _panel_title(ax, _sel_title(label), detail)
    _tidy_grid(axes, slots)
    cax = fig.add_axes([0.905, 0.17, 0.014, 0.69])
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    cb = fig.colorbar(sm, cax=cax)
    cb.set_label("passivity index ν = min over ω of λmin(H) / max|λ(H)|  [–]   (red: not passive)")
    handles = []
    if two_d:
        if any_contour:
            handles.append(Line2D([], [], color="k", lw=1.2, label=f"ν = 0 (tolerance {PASSIVITY_TOL:g})"))
        if any_verdict:
            handles.append(Line2D([], [], color="k", lw=0.9, ls=(0, (3, 2)), label="boundary of the Property-1 verdict"))
    else:
        handles.append(Line2D([], [], color="k", lw=0.8, label="ν = 0"))
    if any_mask:
        handles.append(Patch(facecolor="white", edgecolor=MASK_GREY, hatch="////",
                             label="undefined (Assumption 1 fails)"))
    if handles:
        fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.47, 0.06), ncol=len(handles),
                   frameon=False)


# --- frequency curves -------------------------------------------------------------------
def _plan_frequency(doc: _Doc):
    res = doc.res
    if not res.has("nu_worst") or "omega" not in res.coords:
        return
    if res.vars["nu_worst"][2] != ("selection", "omega"):
        res.notes.append("nu_worst: unexpected dimensions, frequency page skipped")
        return
    sels = list(enumerate(res.selections()))
    chunks = _chunks(sels, MAX_FREQ)
    base = "Frequency curves at the worst point of each selection"
    sub = ("ν(ω) = λmin(H)/max|λ(H)| and the extreme eigenvalues of H(ω) = Y(jω) + Y(jω)ᴴ at the point of "
           "smallest passivity index (like MATLAB's passiveplot)")
    worst = _worst_points(res)
    for ci, chunk in enumerate(chunks):
        title = _paged(base, ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, sub, page, n_pages)
            _frequency_page(fig, res, chunk, len(chunks[0]), worst)

        doc.add(title, draw)


def _symlog_ticks(ax, linthresh, vmax):
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

    lo, hi = int(np.ceil(np.log10(linthresh))), int(np.floor(np.log10(vmax)))
    step = max(1, int(np.ceil((hi - lo + 1) / 3)))
    ks = list(range(hi, lo - 1, -step))
    ticks = sorted([10.0 ** k for k in ks] + [-(10.0 ** k) for k in ks] + [0.0])
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(_pow10))


def _frequency_page(fig, res, chunk, slots, worst):
    from matplotlib.lines import Line2D

    om = np.asarray(res.coords["omega"], float)
    nu_d, nu_m, _ = res.vars["nu_worst"]
    lmin = res.vars.get("lambda_min_worst")
    lmax = res.vars.get("lambda_max_worst")
    conf = res.vars.get("worst_config")
    gains = res.vars.get("worst_gains")
    rows, cols = _grid_shape(max(len(chunk), slots))
    gs = fig.add_gridspec(rows, cols, left=0.07, right=0.97, top=0.83 if rows == 1 else 0.84, bottom=0.14,
                          wspace=0.3, hspace=0.62)
    for k, (si, label) in enumerate(chunk):
        sub = gs[k // cols, k % cols].subgridspec(2, 1, hspace=0.08, height_ratios=[1, 1.25])
        ax1 = fig.add_subplot(sub[0])
        ax2 = fig.add_subplot(sub[1], sharex=ax1)
        if nu_m[si].all():
            ax1.text(0.5, 0.5, "no defined point", transform=ax1.transAxes, ha="center", va="center")
            ax1.set_xscale("log")
            _panel_title(ax1, _sel_title(label), "")
            ax2.set_xlabel("ω [rad/s]")
            continue
        nu = nu_d[si]
        i_min = int(np.argmin(nu))
        w_min, nu_min, src = float(om[i_min]), float(nu[i_min]), "grid argmin of ν"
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
            ax2.annotate(f"linear within ±{_pow10(lt)}", xy=(0.99, 0.03), xycoords="axes fraction",
                         ha="right", va="bottom", fontsize=6, color="0.4")
        ax2.set_ylabel("λmin, λmax of H(ω) [SI]")
        ax2.set_xscale("log")
        ax2.set_xlim(om[0], om[-1])
        ax2.set_xlabel("ω [rad/s]")
        ax2.grid(True, which="major", lw=0.3, color="0.85")
        where = ""
        if conf is not None and not conf[1][si].all() and "joint" in res.coords:
            where = ", ".join(f"{_pretty(str(j))} = {_num(conf[0][si][i])}{_unit(res, str(j))}"
                              for i, j in enumerate(res.coords["joint"]))
        elif worst is not None and worst[si] is not None:
            where = _where_text(res, worst[si][1])
        if gains is not None and not gains[1][si].all() and "gain" in res.coords:
            g = [f"{n} = {_num(gains[0][si][i])}" for i, n in enumerate(res.coords["gain"]) if res.size(str(n)) > 1]
            where += (" · " if where and g else "") + ", ".join(g)
        _panel_title(ax1, _sel_title(label) + (f" at {where}" if where else ""),
                     f"min ν = {nu_min:.3g} at ω = {w_min:.3g} rad/s ({src})".replace("-", "−"), size=8)
    handles = [Line2D([], [], color="k", lw=1.1, label="ν(ω)"),
               Line2D([], [], color=OI["vermillion"], lw=1.1, label="λmin(H(ω))"),
               Line2D([], [], color=OI["blue"], lw=1.1, label="λmax(H(ω))"),
               Line2D([], [], color="0.3", lw=0.8, ls=(0, (2, 2)), marker="o", mfc="white", mec=OI["vermillion"],
                      label="minimising ω (ν at the worst point)")]
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.045), ncol=4, frameon=False)


# --- closed-loop stability ---------------------------------------------------------------
def _plan_stability(doc: _Doc):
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
    chunks = _chunks(sels, MAX_PANELS)
    for xd in xdims:
        keep = ["contact", xd, "selection"]
        cls, cmask = _take(res, "stability_class", keep)
        alpha = _take(res, "spectral_abscissa", keep) if res.has("spectral_abscissa") else None
        others = [d for d in dims if d not in keep]
        sub = _fixed_text(res, others)
        base = f"Closed-loop stability over contact × {xd}"
        for ci, chunk in enumerate(chunks):
            title = _paged(base, ci, len(chunks))

            def draw(fig, page, n_pages, chunk=chunk, title=title, xd=xd, cls=cls, cmask=cmask, alpha=alpha,
                     sub=sub):
                _decorate(fig, res, title, sub, page, n_pages)
                _stability_page(fig, res, xd, cls, cmask, alpha, chunk, len(chunks[0]))

            doc.add(title, draw)


def _landmarks(res: _Result, xdim: str):
    """``[(name, kind, value)]``: kind 'h' (contact = value) or 'diag' (contact = x)."""
    out = []
    for k, v in res.attrs.items():
        if not k.startswith("landmark_"):
            continue
        name = k[len("landmark_"):]
        if isinstance(v, str):
            if v == xdim:
                out.append((name, "diag", v))
            elif v in res.coords:
                out.append((name, "h", float(res.coords[v][0])))
            elif res.frozen(v) is not None:
                out.append((name, "h", res.frozen(v)))
        else:
            try:
                out.append((name, "h", float(v)))
            except (TypeError, ValueError):
                pass
    return out


def _stability_page(fig, res, xdim, cls, cmask, alpha, chunk, slots):
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    cmap = ListedColormap([STAB_COLORS[k] for k in (-1, 0, 1, 2)])
    norm = BoundaryNorm([-1.5, -0.5, 0.5, 1.5, 2.5], 4)
    axes = _panel_axes(fig, len(chunk), slots, right=0.96)
    dense = _dense(len(chunk), slots)
    x = np.asarray(res.coords[xdim], float)
    y = np.asarray(res.coords["contact"], float)
    logx = xdim == "stiffness" and _use_log(x)
    xe, ye = _edges(x, log=logx), _edges(y)
    marks = _landmarks(res, xdim)
    present, any_contour, any_undef = set(), False, False
    for ax, (si, label) in zip(axes, chunk):
        c = np.where(cmask[..., si], -1, cls[..., si])
        present |= set(np.unique(c).tolist())
        if (c == -1).any():
            any_undef = True
            _hatch_background(ax)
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
        ax.set_xlabel(_label(res, xdim))
        ax.set_ylabel(_label(res, "contact"))
        n = {k: int(np.sum(c == k)) for k in (0, 1, 2, -1)}
        if dense:
            detail = (f"undefined {n[-1]} of {c.size}" if n[-1] == c.size
                      else f"unstable {n[2]} · marginal {n[1]} of {c.size}")
        else:
            detail = (f"stable {n[0]} · marginal {n[1]} · unstable {n[2]}"
                      + (f" · undefined {n[-1]}" if n[-1] else ""))
        _panel_title(ax, _sel_title(label), detail)
    _tidy_grid(axes, slots)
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
        labels.append(f"{name}: contact = {v}" if kind == "diag" else f"{name}: contact = {_num(v)} m")
    fig.legend(handles=handles, labels=labels, loc="lower center", bbox_to_anchor=(0.5, 0.055),
               ncol=min(len(handles), 5), frameon=False)


# --- Prop. 2 gain plane --------------------------------------------------------------------
def plot_prop2_plane(ax, sigma_max, ratio, numeric, analytic=None, *, rasterized=None, legend=True):
    """The Prop. 2 gain plane on ``ax``: x = σ_max(M), y = b(kp+1)/ki (log–log), the
    numeric verdict (1 = passive) as Okabe–Ito blue circles / vermillion crosses,
    the analytic boundary y = x of (24), and cases where ``analytic`` (21 a–d)
    disagrees with ``numeric`` ringed in black. Returns the confusion counts
    ``{(numeric, analytic): count}`` (analytic = numeric where not given)."""
    from matplotlib.lines import Line2D

    x = np.asarray(sigma_max, float)
    y = np.asarray(ratio, float)
    num = np.asarray(numeric).astype(int) == 1
    ana = num if analytic is None else (np.asarray(analytic).astype(int) == 1)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if rasterized is None:
        rasterized = int(ok.sum()) > 20_000
    ax.scatter(x[ok & num], y[ok & num], s=14, marker="o", facecolors=OI["blue"], edgecolors="none", alpha=0.75,
               rasterized=rasterized, zorder=3)
    ax.scatter(x[ok & ~num], y[ok & ~num], s=16, marker="x", color=OI["vermillion"], linewidths=0.9, alpha=0.85,
               rasterized=rasterized, zorder=3)
    dis = ok & (num != ana)
    if dis.any():
        ax.scatter(x[dis], y[dis], s=60, marker="s", facecolors="none", edgecolors="k", linewidths=1.0, zorder=4)
    ax.set_xscale("log")
    ax.set_yscale("log")
    if ok.any():
        lo = min(x[ok].min(), y[ok].min())
        hi = max(x[ok].max(), y[ok].max())
        xl = (x[ok].min() / 1.6, x[ok].max() * 1.6)
        yl = (y[ok].min() / 3, y[ok].max() * 3)
    else:
        lo, hi, xl, yl = 1e-1, 1e1, (1e-1, 1e1), (1e-1, 1e1)
    line = np.geomspace(lo / 10, hi * 10, 2)
    ax.plot(line, line, color="k", lw=1.3, zorder=5)
    ax.set_xlim(*xl)
    ax.set_ylim(*yl)
    # label both sides of the boundary where the points leave the widest gap in x
    xr = np.sqrt(xl[0] * xl[1])
    if ok.sum() > 1:
        u = np.unique(np.log(x[ok]))
        if len(u) > 1:
            g = int(np.argmax(np.diff(u)))
            xr = float(np.exp(0.5 * (u[g] + u[g + 1])))
    if yl[0] < xr < yl[1]:
        px, py = ax.transAxes.inverted().transform(ax.transData.transform((xr, xr)))
        box = dict(boxstyle="round,pad=0.2", fc="white", ec="0.6", lw=0.4, alpha=0.9)
        ax.text(px, py + 0.05, "(24) holds:\nb(kp+1)/ki ≥ σ_max(M)", transform=ax.transAxes, ha="center",
                va="bottom", fontsize=7, bbox=box, zorder=6)
        ax.text(px, py - 0.05, "(24) fails", transform=ax.transAxes, ha="center", va="top", fontsize=7,
                bbox=box, zorder=6)
    ax.set_xlabel("σ_max(M), largest singular value of the inertia [kg·m²]")
    ax.set_ylabel("b (kp + 1) / ki [kg·m²]")
    ax.grid(True, which="major", lw=0.3, color="0.85")
    if legend:
        h = [Line2D([], [], ls="none", marker="o", mfc=OI["blue"], mec="none", ms=5,
                    label=f"numeric: passive ({int((ok & num).sum()):,})"),
             Line2D([], [], ls="none", marker="x", color=OI["vermillion"], mew=1.0, ms=5,
                    label=f"numeric: not passive ({int((ok & ~num).sum()):,})"),
             Line2D([], [], color="k", lw=1.3, label="analytic boundary y = x (24)")]
        if dis.any():
            h.append(Line2D([], [], ls="none", marker="s", mfc="none", mec="k", ms=7,
                            label=f"(21) disagrees with numeric ({int(dis.sum())})"))
        ax.legend(handles=h, loc="upper left", frameon=True, framealpha=0.9, fontsize=7)
    return {(a, b): int(np.sum(ok & (num == a) & (ana == b))) for a in (True, False) for b in (True, False)}


def prop2_plane_figure(sigma_max, ratio, numeric, analytic=None, size=(5.0, 4.0)):
    """A small figure with :func:`plot_prop2_plane` alone (for tests, previews)."""
    import matplotlib as mpl

    with mpl.rc_context(_RC):
        fig = _new_figure(size)
        ax = fig.add_axes([0.14, 0.13, 0.82, 0.82])
        plot_prop2_plane(ax, sigma_max, ratio, numeric, analytic)
    return fig


def _confusion_from_attr(s):
    try:
        d = ast.literal_eval(str(s))
        return {(True, True): int(d["numeric_passive__analytic_passive"]),
                (True, False): int(d["numeric_passive__analytic_not"]),
                (False, True): int(d["numeric_not__analytic_passive"]),
                (False, False): int(d["numeric_not__analytic_not"])}
    except Exception:  # noqa: BLE001
        return None


def _plan_prop2(doc: _Doc):
    res = doc.res
    if not res.has("p2_sigma_max", "p2_ratio", "p2_numeric"):
        return
    title = "Prop. 2 gain plane"
    sub = ("joint-torque control Y_τ = Y_r (I + C) (20): passive iff b(kp+1)/ki ≥ σ_max(M) for scalar gains (24); "
           "cases of validate prop2 (random and MC2E inertias × gain grid)")

    def draw(fig, page, n_pages):
        _decorate(fig, res, title, sub, page, n_pages)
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
        _table(tax, ["", "(21 a–d) holds", "(21 a–d) fails"], rows, [0.4, 0.3, 0.3], fontsize=8.5,
               align=["left", "right", "right"], row_h=1 / 3)
        for (r, c), cell in tax.tables[0].get_celld().items():
            if (r, c) in ((1, 2), (2, 1)) and int(rows[r - 1][c].replace(",", "")) > 0:
                cell.set_facecolor(bad)
        y = 0.68
        agree = conf[(True, True)] + conf[(False, False)]
        fig.text(x0, y, f"{n_tot:,} scalar-gain cases; numeric and analytic agree in {agree:,}"
                 f" ({100.0 * agree / max(n_tot, 1):.2f} %)", fontsize=8)
        y -= 0.04
        stored = _confusion_from_attr(res.attrs.get("p2_confusion")) if "p2_confusion" in res.attrs else None
        if stored is not None:
            fig.text(x0, y, "As stored by validate prop2 (p2_confusion)", fontsize=9, weight="bold")
            y -= 0.015
            srows = [["numeric: passive", f"{stored[(True, True)]:,}", f"{stored[(True, False)]:,}"],
                     ["numeric: not passive", f"{stored[(False, True)]:,}", f"{stored[(False, False)]:,}"]]
            sax = fig.add_axes([x0, y - 0.1, 0.33, 0.1])
            _table(sax, ["", "(21 a–d) holds", "(21 a–d) fails"], srows, [0.4, 0.3, 0.3], fontsize=8.5,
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


# --- experiments -----------------------------------------------------------------------
_CTRL = {"A": "controller A (S = I, passive)", "B": "controller B (S = {fx,fy,fz}, not passive)"}


def _scenario_text(res: _Result, name: str):
    parts = str(name).split("_")
    if len(parts) != 3:
        return str(name), None, None
    exp, ctrl, where = parts
    num = exp[3:] if exp.startswith("exp") else exp
    L = res.attrs.get("landmark_handle")
    wtxt = {"P": "clamp at the tip P (contact 0)",
            "H": f"clamp at the handle H (contact {_num(L)} m)" if L is not None else "clamp at the handle H"}
    return f"Experiment {num} · {_CTRL.get(ctrl, 'controller ' + ctrl)} · {wtxt.get(where, 'clamp at ' + where)}", ctrl, where


def _plan_experiments(doc: _Doc):
    res = doc.res
    have_tau = res.has("sim_tau_meas")
    have_w = res.has("sim_w_e")
    if not (have_tau or have_w) or "time" not in res.coords or "scenario" not in res.coords:
        return
    scen = list(enumerate(str(s) for s in res.coords["scenario"]))
    chunks = _chunks(scen, MAX_EXP_ROWS)
    a = res.attrs
    p = [f"{lab} = {_num(a[k])}{u}" for lab, k, u in (("k_t", "sim_stiffness", " N/m"), ("τ_max", "sim_tau_max", ""),
                                                      ("dt", "sim_dt", " s"), ("w_d period", "sim_period", " s"),
                                                      ("Exp. 2 Δq(0)", "sim_perturbation", ""))
         if k in a]
    if "sim_q0" in a:
        p.insert(0, "q0 = (" + ", ".join(_num(v) for v in np.ravel(a["sim_q0"])) + ")")
    sub = ("paper Figs. 12–16 · Kp = 0.6 I, Ki = I, B = 50 I, J at P (base axes) · " + ", ".join(p))
    base = "Experiments 1–3 simulated"
    for ci, chunk in enumerate(chunks):
        title = _paged(base, ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, sub, page, n_pages)
            _experiments_page(fig, res, chunk, len(chunks[0]))

        doc.add(title, draw)


def _model_index(res: _Result, name: str):
    if "model" not in res.coords:
        return None
    m = [str(x) for x in res.coords["model"]]
    return m.index(name) if name in m else None


def _lims(*arrays):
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
    from matplotlib.lines import Line2D

    t = np.asarray(res.coords["time"], float)
    nl, li = _model_index(res, "nonlinear"), _model_index(res, "linear")
    main = nl if nl is not None else 0
    raster = len(t) > RASTER_POINTS
    panels = []
    if res.has("sim_tau_meas"):
        panels.append(("tau", "joint torques τ [N·m; N for d₄]"))
    if res.has("sim_w_e"):
        panels += [("force", "forces at P, f [N]"), ("moment", "moments at P, m [N·m]")]
    rows = max(len(chunk), slots)
    top, bottom = 0.845, 0.12
    gs = fig.add_gridspec(rows, len(panels), left=0.065, right=0.985, top=top, bottom=bottom, wspace=0.27,
                          hspace=0.72)
    jn = [str(j) for j in res.coords.get("sim_joint", ["q1", "q2", "q3"])]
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
                    facts.append(f"growth rate {_signed(gr[0][si, mi])} /s ({lab})")
        alpha = None
        if al is not None and al[2] == ("scenario",) and not al[1][si]:
            alpha = float(al[0][si])
            facts.append(f"α = {_signed(alpha)} /s")
        g_main = float(gr[0][si, main]) if gr is not None and not gr[1][si, main] else None
        diverges = (alpha is not None and alpha > 0) or (alpha is None and g_main is not None and g_main > 1e-2)
        verdict = "DIVERGES (unstable)" if diverges else "stable"
        if diverges and ctrl == "B" and where == "H":
            verdict = "DIVERGES: B at H, not passive, unstable"
        if sat is not None and not sat[1][si, main]:
            facts.append(f"command reaches ±{_num(tmax) if tmax is not None else 'τ_max'} at "
                         f"t = {float(sat[0][si, main]):.1f} s (nonlinear)")
        axes = [fig.add_subplot(gs[r, c]) for c in range(len(panels))]
        for ax, (kind, ylabel) in zip(axes, panels):
            if kind == "tau":
                des = res.vars["sim_tau_d"][0][si] if res.has("sim_tau_d") else None
                meas = res.vars["sim_tau_meas"][0][si]
                idx = list(range(meas.shape[-1]))
            else:
                des = res.vars["sim_w_d"][0][si] if res.has("sim_w_d") else None
                meas = res.vars["sim_w_e"][0][si]
                idx = [0, 1, 2] if kind == "force" else [3, 4, 5]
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
    labels = [f"{_pretty(jn[k]) if k < len(jn) else ''} / {comp[k]} / {comp[k + 3]}" for k in range(3)]
    handles += [Line2D([], [], color="0.4", lw=2.6, alpha=0.35), Line2D([], [], color="0.2", lw=0.9)]
    labels += ["desired (τ_d = Jᵀ S w_d, w_d)", "measured, nonlinear model"]
    if li is not None and nl is not None:
        handles.append(Line2D([], [], color="0.2", lw=0.8, ls=(0, (4, 2))))
        labels.append("measured, linear model")
    fig.legend(handles=handles, labels=labels, loc="lower center", bbox_to_anchor=(0.5, 0.045),
               ncol=len(handles), frameon=False)


# --- finder table ------------------------------------------------------------------------
def _plan_finder(doc: _Doc):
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
    chunks = _chunks(list(range(len(rows))), MAX_TABLE_ROWS)
    for ci, chunk in enumerate(chunks):
        title = _paged("Passive selections found", ci, len(chunks))

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, sub, page, n_pages)
            n_rows = len(chunks[0]) + 1
            height = min(0.74, 0.03 * n_rows)
            ax = fig.add_axes([0.04, 0.88 - height, 0.92, height])
            _table(ax, header, [rows[i] for i in chunk], [0.04, 0.13, 0.25, 0.08, 0.2, 0.3], fontsize=8,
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


# ------------------------------------------------------------------------------- entry
def render_atlas(h5_path, pdf_path) -> dict:
    """Render the stability atlas of result file ``h5_path`` to the PDF ``pdf_path``.

    Returns ``{"pages": int, "seconds": float, "titles": [str, ...]}`` (one title a
    page, in order). Raises :class:`kdm_sweep.store.ResultFileError` if ``h5_path``
    is not a result file. The PDF is written under a temporary name and renamed
    into place when complete.
    """
    import matplotlib as mpl
    from matplotlib.backends.backend_pdf import PdfPages

    from . import __version__

    t0 = time.perf_counter()
    res = _Result(h5_path)
    doc = _Doc(res)
    name = res.attrs.get("name", res.path.stem)
    _plan_cover(doc, f"Stability atlas: {name}")
    _plan_overview(doc)
    _plan_passivity(doc)
    _plan_frequency(doc)
    _plan_stability(doc)
    _plan_prop2(doc)
    _plan_experiments(doc)
    _plan_finder(doc)

    a = res.attrs
    meta = {
        "Title": f"kdm_sweep stability atlas: {name}",
        "Author": f"kdm_sweep {__version__}",
        "Subject": (f"Passivity index and closed-loop stability maps of {a.get('controller', '?')} control "
                    f"of the {a.get('robot', '?')} robot, from {res.path.name} (written by kdm_sweep "
                    f"{a.get('kdm_sweep_version', '?')})"),
        "Keywords": "passivity, stability, force control, kinematically defective manipulator",
        "Creator": "kdm_sweep.atlas.render_atlas",
    }
    pdf_path = Path(pdf_path)
    tmp = pdf_path.with_name(pdf_path.name + ".tmp")
    titles = []
    try:
        with mpl.rc_context(_RC), PdfPages(tmp, metadata=meta) as pdf:
            n_pages = len(doc.plans)
            for i, (title, draw) in enumerate(doc.plans):
                fig = _new_figure()
                draw(fig, i + 1, n_pages)
                pdf.savefig(fig, dpi=RASTER_DPI)
                titles.append(title)
        tmp.replace(pdf_path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return {"pages": len(titles), "seconds": time.perf_counter() - t0, "titles": titles}

"""The stability atlas (SPEC §9, ``kdm-sweep atlas OUT.h5 -o ATLAS.pdf``): a PDF of
maps drawn from a result file (SPEC §8) alone.

Pages, A4 landscape, vector:

1. **Cover**: what was swept (robot, joints, expression point and frame,
   controller, environment, every axis with its size and range), the counts of
   passive / not passive / undefined points and of stable / marginal / unstable /
   undefined closed-loop points (in total and per selection), the provenance
   and the list of pages.
2. **Passivity index** ``ν = min_ω λ_min(H)/max|λ(H)|`` over the first two joint
   axes that have more than one value, one panel per selection (small multiples,
   at most 12 a page). Diverging colours (``RdBu``: red = not passive) with a
   norm centred on 0 and shared by all panels, half-range ``max|ν|`` clipped to
   [0.05, 1] so that round-off (``|ν| ~ 1e-16`` for S = I) stays white. The
   ``ν = 0`` contour is drawn at ``ν = −1e-9`` (the default passivity tolerance
   of SPEC §4), so points on the boundary to round-off count as passive; where
   the full Property-1 verdict ``passive`` changes inside a panel its boundary is
   drawn dashed. Undefined points (Assumption 1 fails) are grey hatched. With a
   single varying joint axis (e.g. ``one_dof``), each panel is a line of ν.
3. **Closed-loop stability** over contact × one joint axis, one panel per
   selection: categorical colours (Okabe–Ito: sky blue stable, yellow
   marginal, vermillion unstable, grey undefined), the contour ``α = 0`` of the
   spectral abscissa (marginal points are put at α = 0 exactly, so the contour
   encloses the unstable points ``α > ε``), and the robot's landmarks as lines:
   a number is a contact coordinate (mc2e tip 0 and handle L; one_dof pivot 0 and
   sensor l_s); a string names a joint (mc2e fulcrum = ``d4``): the diagonal
   ``contact = d4`` when that joint is the plotted axis, else a line at its fixed
   value. The joint axis plotted is the landmark joint (d4) when it has more than
   one value, else the first joint axis with more than one value.

Every axis not plotted is held at its index 0; the fixed values are given in the
subtitle under each page title. A variable absent from the file (no closed loop,
no passivity) skips its pages.
"""

from __future__ import annotations

import time
import tomllib
from pathlib import Path

import numpy as np

from .store import open_result, read_coord, read_variable

__all__ = ["render_atlas"]

A4_LANDSCAPE = (11.69, 8.27)
PASSIVITY_TOL = 1e-9  # SPEC §4 default tolerance on ν
MAX_PANELS = 12  # per page (3 × 4)
RASTER_CELLS = 40_000  # rasterize a page's meshes above this many cells
RASTER_DPI = 200

# Okabe & Ito (2008) colour-blind-safe palette
STAB_COLORS = {-1: "#BBBBBB", 0: "#56B4E9", 1: "#F0E442", 2: "#D55E00"}
STAB_NAMES = {-1: "undefined (Assumption 1 fails)", 0: "stable (α < −ε)", 1: "marginal (|α| ≤ ε)",
              2: "unstable (α > ε)"}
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
}


# ----------------------------------------------------------------------------- data
class _Result:
    """Everything the atlas needs, read once from the HDF5 file."""

    VARIABLES = ("passivity_index", "passive", "spectral_abscissa", "stability_class",
                 "assumption1", "c1_holds", "prop2_analytic", "prop2_numeric")

    def __init__(self, path):
        self.path = Path(path)
        self.notes: list[str] = []
        with open_result(path) as f:
            self.attrs = {k: _py(v) for k, v in f.attrs.items()}
            self.coords: dict[str, np.ndarray] = {}
            self.units: dict[str, str] = {}
            for name, d in f.items():
                if _py(d.attrs.get("CLASS", b"")) == "DIMENSION_SCALE":
                    try:
                        self.coords[name] = read_coord(f, name)
                        self.units[name] = str(_py(d.attrs.get("units", "")))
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
                if name == "stability_class":
                    mask = mask | (data == -1)
                if any(d not in self.coords for d in dims):
                    self.notes.append(f"variable {name}: a dimension has no coordinate")
                    continue
                self.vars[name] = (data, mask, dims)
        joints = [j for j in str(self.attrs.get("joints", "")).split(",") if j]
        if not joints:  # fall back on the coordinates' kind
            joints = [n for n in self.coords if n not in ("kp", "ki", "b", "selection", "contact",
                                                           "stiffness", "omega")]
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


# ------------------------------------------------------------------------ formatting
_GREEK = {"theta": "θ", "alpha": "α", "phi": "φ", "psi": "ψ"}
_SUB = str.maketrans("0123456789", "₀₁₂₃₄₅₆₇₈₉")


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


def _num(v) -> str:
    return f"{float(v):.4g}"


def _fixed_text(res: _Result, dims: list[str], fixed: dict | None = None) -> str:
    """'theta2 = -0.6 rad (1 of 33) · kp = 0.6 · …' for the axes held fixed."""
    fixed = fixed or {}
    parts = []
    for d in dims:
        if d not in res.coords or d in ("selection", "omega"):
            continue
        i = fixed.get(d, 0)
        u = res.units.get(d, "")
        s = f"{d} = {_num(res.coords[d][i])}{' ' + u if u and u != '1' else ''}"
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


def _edges(v) -> np.ndarray:
    """Cell edges around centres ``v`` (any spacing; one value gets a unit-ish cell)."""
    v = np.asarray(v, float)
    if len(v) == 1:
        h = 0.05 * abs(v[0]) if v[0] != 0 else 0.5
        return np.array([v[0] - h, v[0] + h])
    mid = 0.5 * (v[1:] + v[:-1])
    return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])


# ------------------------------------------------------------------------------ pages
class _Doc:
    def __init__(self, res: _Result):
        self.res = res
        self.plans: list[tuple[str, callable]] = []  # (title, draw(fig, page_no, n_pages))

    def add(self, title, draw):
        self.plans.append((title, draw))


def _new_figure():
    from matplotlib.figure import Figure

    return Figure(figsize=A4_LANDSCAPE)


def _decorate(fig, res: _Result, title: str, subtitle: str, page: int, n_pages: int):
    fig.text(0.04, 0.955, title, fontsize=15, weight="bold", va="baseline")
    if subtitle:
        fig.text(0.04, 0.925, subtitle, fontsize=8.5, va="baseline", color="0.25")
    name = res.attrs.get("name", res.path.stem)
    fig.text(0.04, 0.025, f"kdm_sweep stability atlas · {name} · {res.path.name}", fontsize=7,
             color="0.35")
    fig.text(0.96, 0.025, f"page {page} of {n_pages}", fontsize=8, ha="right")


def _grid_shape(n: int) -> tuple[int, int]:
    if n <= 3:
        return 1, max(n, 1)
    if n == 4:
        return 2, 2
    if n <= 6:
        return 2, 3
    if n <= 8:
        return 2, 4
    if n <= 9:
        return 3, 3
    return 3, 4


def _panel_axes(fig, n: int, slots: int, right: float = 0.885):
    """``n`` panel axes on the grid for ``slots`` panels (the same grid on every page of a set)."""
    rows, cols = _grid_shape(max(n, slots))
    gs = fig.add_gridspec(rows, cols, left=0.065, right=right, top=0.86, bottom=0.17,
                          wspace=0.32 if cols > 1 else 0.2, hspace=0.55 if rows > 1 else 0.2)
    return [fig.add_subplot(gs[i // cols, i % cols]) for i in range(n)]


def _panel_title(ax, title: str, detail: str):
    ax.set_title(title, fontsize=8.5, pad=13 if detail else 6)
    if detail:
        ax.annotate(detail, xy=(0.5, 1.0), xycoords="axes fraction", xytext=(0, 3),
                    textcoords="offset points", ha="center", va="bottom", fontsize=6.5, color="0.25")


def _chunks(items, k):
    return [items[i:i + k] for i in range(0, len(items), k)] or [[]]


def _hatch_background(ax):
    from matplotlib.patches import Rectangle

    ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, facecolor="white",
                           edgecolor=MASK_GREY, hatch="////", linewidth=0, zorder=0))


# --- cover ----------------------------------------------------------------------------
def _counts(res: _Result):
    out = {}
    if res.has("passive"):
        d, m, _ = res.vars["passive"]
        out["passive"] = {"passive": int(np.sum((d == 1) & ~m)), "not passive": int(np.sum((d == 0) & ~m)),
                          "undefined": int(np.sum(m)), "total": int(d.size)}
    elif res.has("passivity_index"):
        d, m, _ = res.vars["passivity_index"]
        out["passive"] = {"ν ≥ −tol": int(np.sum((d >= -PASSIVITY_TOL) & ~m)),
                          "ν < −tol": int(np.sum((d < -PASSIVITY_TOL) & ~m)),
                          "undefined": int(np.sum(m)), "total": int(d.size)}
    if res.has("stability_class"):
        d, m, _ = res.vars["stability_class"]
        out["stability"] = {"stable": int(np.sum((d == 0) & ~m)), "marginal": int(np.sum((d == 1) & ~m)),
                            "unstable": int(np.sum((d == 2) & ~m)), "undefined": int(np.sum(m)),
                            "total": int(d.size)}
    return out


def _per_selection(res: _Result):
    """``(header, rows, caption)`` of the per-selection count table of the cover."""
    sels = res.selections()
    if "selection" not in res.coords:
        return [], [], ""

    def per_sel(name, test):
        data, mask, dims = res.vars[name]
        if "selection" not in dims:
            return None
        hit = np.moveaxis(test(data, mask), dims.index("selection"), 0)
        return [int(np.sum(hit[i])) for i in range(len(sels))]

    def each(name):
        data, _, dims = res.vars[name]
        return data.size // (data.shape[dims.index("selection")] if "selection" in dims else 1)

    head, cols, cap = ["selection"], [], []
    if res.has("passive"):
        head += ["passive", "not", "undef"]
        cols += [per_sel("passive", lambda d, m: (d == 1) & ~m), per_sel("passive", lambda d, m: (d == 0) & ~m),
                 per_sel("passive", lambda d, m: m)]
        cap.append(f"passivity: {each('passive'):,} points each")
    if res.has("stability_class"):
        head += ["stable", "marg.", "unst.", "undef"]
        cols += [per_sel("stability_class", lambda d, m, k=k: (d == k) & ~m) for k in (0, 1, 2)]
        cols += [per_sel("stability_class", lambda d, m: m)]
        cap.append(f"closed loop: {each('stability_class'):,}")
    extra = []
    for name, h in (("assumption1", "Ass.1"), ("c1_holds", "C1")):
        if res.has(name):
            head.append(h)
            cols.append(per_sel(name, lambda d, m: (d == 1) & ~m))
            extra.append(h)
    if extra:
        first = "assumption1" if res.has("assumption1") else "c1_holds"
        cap.append(f"{' / '.join(extra)}: holds at, of {each(first):,} configurations")
    rows = [[s] + [("–" if c is None else f"{c[i]:,}") for c in cols] for i, s in enumerate(sels)]
    return head, rows, " · ".join(cap)


def _draw_cover(doc: _Doc, title: str):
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
        lines.append(("Expression", f"point {a.get('expression_point', '?')}, axes of the {a.get('expression_frame', '?')} frame"))
        lines.append(("Controller", str(a.get("controller", "?"))))
        env = [f"{k.replace('_', ' ')} = {_num(a[k])}" for k in ("rotational_stiffness", "damping", "rotational_damping")
               if k in a]
        if env:
            lines.append(("Environment", ", ".join(env)))
        lm = [f"{k[9:]} = {v if isinstance(v, str) else _num(v)}" for k, v in a.items() if k.startswith("landmark_")]
        if lm:
            lines.append(("Landmarks (contact)", ", ".join(lm)))
        y = 0.87
        fig.text(0.04, y, "What was swept", fontsize=11, weight="bold")
        y -= 0.032
        for k, v in lines:
            fig.text(0.04, y, k, fontsize=8.5, weight="bold")
            fig.text(0.17, y, v, fontsize=8.5)
            y -= 0.026
        y -= 0.01
        fig.text(0.04, y, "Axes", fontsize=9.5, weight="bold")
        y -= 0.026
        for i, h in enumerate(("axis", "size", "range", "unit", "spacing")):
            fig.text((0.04, 0.13, 0.18, 0.36, 0.43)[i], y, h, fontsize=8, color="0.4")
        y -= 0.024
        for name, v in res.coords.items():
            if name == "selection":
                rng = ", ".join(str(s) for s in v[:3]) + (f", … ({len(v)} labels)" if len(v) > 3 else "")
                unit, sp = "", ""
            else:
                vv = np.asarray(v, float)
                rng = f"{_num(vv.min())} … {_num(vv.max())}" if len(vv) > 1 else _num(vv[0])
                unit, sp = res.units.get(name, ""), _spacing(vv)
            for i, t in enumerate((name, str(len(v)), rng, unit, sp)):
                fig.text((0.04, 0.13, 0.18, 0.36, 0.43)[i], y, t, fontsize=8,
                         family="monospace" if i == 0 else None)
            y -= 0.022
            if y < 0.12:
                break

        # counts
        x0, y = 0.52, 0.87
        fig.text(x0, y, "Counts (all points of the file)", fontsize=11, weight="bold")
        y -= 0.032
        c = _counts(res)
        if "passive" in c:
            p = c["passive"]
            body = ", ".join(f"{k} {v:,}" for k, v in p.items() if k != "total")
            fig.text(x0, y, "Passivity", fontsize=8.5, weight="bold")
            fig.text(x0 + 0.1, y, f"{p['total']:,} points: {body}", fontsize=8.5)
        else:
            fig.text(x0, y, "Passivity: not computed (no [frequency] in the sweep)", fontsize=8.5)
        y -= 0.026
        if "stability" in c:
            s = c["stability"]
            body = ", ".join(f"{k} {v:,}" for k, v in s.items() if k != "total")
            fig.text(x0, y, "Closed loop", fontsize=8.5, weight="bold")
            fig.text(x0 + 0.1, y, f"{s['total']:,} points: {body}", fontsize=8.5)
        else:
            fig.text(x0, y, "Closed loop: not computed (no contact / stiffness axes)", fontsize=8.5)
        y -= 0.026
        for name, h in (("prop2_analytic", "Prop. 2 (21a–d)"), ("prop2_numeric", "Prop. 2 numeric")):
            if res.has(name):
                d, m, _ = res.vars[name]
                fig.text(x0, y, h, fontsize=8.5, weight="bold")
                fig.text(x0 + 0.1, y, f"holds at {int(np.sum((d == 1) & ~m)):,} of {d.size:,} (configuration × gains)",
                         fontsize=8.5)
                y -= 0.026
        head, rows, cap = _per_selection(res)
        if rows:
            y -= 0.01
            fig.text(x0, y, "Per selection", fontsize=9.5, weight="bold")
            y -= 0.022
            fig.text(x0, y, cap, fontsize=7, color="0.3")
            y -= 0.022
            widths = [max(len(r[i]) for r in rows + [head]) + (1 if i == 0 else 2) for i in range(len(head))]
            fmt = lambda r: "".join(t.ljust(widths[0]) if i == 0 else t.rjust(widths[i]) for i, t in enumerate(r))  # noqa: E731
            # monospace glyphs are 0.6 em wide; fit the table into the right column
            fs = min(7.5, (0.96 - x0) * A4_LANDSCAPE[0] * 72 / (0.61 * sum(widths)))
            step = min(0.021, max(0.0155, 0.3 / max(len(rows), 1)))
            fig.text(x0, y, fmt(head), fontsize=fs, family="monospace", color="0.3")
            y -= step
            for k, r in enumerate(rows):
                if y < 0.2:
                    fig.text(x0, y, f"… and {len(rows) - k} more", fontsize=fs)
                    y -= step
                    break
                fig.text(x0, y, fmt(r), fontsize=fs, family="monospace")
                y -= step

        # contents and provenance
        y -= 0.015
        fig.text(x0, y, "Pages", fontsize=9.5, weight="bold")
        y -= 0.022
        for i, (t, _) in enumerate(doc.plans):
            if y < 0.085:
                fig.text(x0, y, "…", fontsize=7.5)
                break
            fig.text(x0, y, f"{i + 1:>3}  {t}", fontsize=7.5)
            y -= 0.018
        prov = [f"{k} {a[k]}" for k in ("kdm_sweep_version", "created", "jax_version", "device") if k in a]
        if res.notes:
            prov.append("notes: " + "; ".join(res.notes))
        fig.text(0.04, 0.06, "Provenance: " + " · ".join(prov), fontsize=7, color="0.35")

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
    h = float(np.max(np.abs(good))) if good.size else 1.0
    h = min(max(h if np.isfinite(h) else 1.0, 0.05), 1.0)
    verdict = _take(res, "passive", keep[::-1] + ["selection"]) if res.has("passive") else None
    others = [d for d in dims if d not in keep and d != "selection"]
    sub = _fixed_text(res, others)
    sels = list(enumerate(res.selections()))
    chunks = _chunks(sels, MAX_PANELS)
    base = (f"Passivity index ν over {keep[0]} × {keep[1]}" if two_d
            else f"Passivity index ν along {keep[0]}")
    for ci, chunk in enumerate(chunks):
        title = base + (f" ({ci + 1}/{len(chunks)})" if len(chunks) > 1 else "")

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, sub, page, n_pages)
            _passivity_page(fig, res, keep, data, mask, verdict, h, chunk, two_d, len(chunks[0]))

        doc.add(title, draw)


def _passivity_page(fig, res, keep, data, mask, verdict, h, chunk, two_d, slots):
    import matplotlib as mpl
    from matplotlib.colors import CenteredNorm
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    cmap = mpl.colormaps["RdBu"].with_extremes(bad=(0, 0, 0, 0))
    norm = CenteredNorm(vcenter=0.0, halfrange=h)
    axes = _panel_axes(fig, len(chunk), slots)
    x = np.asarray(res.coords[keep[0]], float)
    ncell = data[..., 0].size * len(chunk)
    raster = ncell > RASTER_CELLS
    any_mask = any_contour = any_verdict = False
    for ax, (si, label) in zip(axes, chunk):
        nu = np.ma.masked_array(data[..., si], mask[..., si])
        ok = verdict[0][..., si] if verdict is not None else None
        okm = verdict[1][..., si] if verdict is not None else None
        if mask[..., si].any():
            any_mask = True
        if two_d:
            y = np.asarray(res.coords[keep[1]], float)
            _hatch_background(ax)
            ax.pcolormesh(_edges(x), _edges(y), nu, cmap=cmap, norm=norm, shading="flat",
                          edgecolors="face", linewidth=0.4, rasterized=raster, zorder=1)
            f = nu + PASSIVITY_TOL
            if len(x) > 1 and len(y) > 1 and f.count() and f.min() < 0 < f.max():
                ax.contour(x, y, f, levels=[0.0], colors="k", linewidths=1.2, zorder=3)
                any_contour = True
            if ok is not None and len(x) > 1 and len(y) > 1:
                okv = np.ma.masked_array(ok.astype(float), okm)
                if okv.count() and okv.min() < 0.5 < okv.max():
                    ax.contour(x, y, okv, levels=[0.5], colors="k", linewidths=0.9,
                               linestyles=[(0, (3, 2))], zorder=3)
                    any_verdict = True
            ax.set_xlim(_edges(x)[[0, -1]])
            ax.set_ylim(_edges(y)[[0, -1]])
            ax.set_ylabel(_label(res, keep[1]))
        else:
            ax.axhline(0.0, color="k", linewidth=0.8, zorder=1)
            ax.plot(x, nu, color="0.35", linewidth=1.0, zorder=2)
            good = ~nu.mask if np.ndim(nu.mask) else np.ones(len(x), bool)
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
        if ok is not None:
            n_ok, n_def = int(np.sum((ok == 1) & ~okm)), int(np.sum(~okm))
            _panel_title(ax, _sel_title(label), f"passive (Property 1) at {n_ok} of {n_def} defined points")
        else:
            _panel_title(ax, _sel_title(label), "")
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
    keep = ["contact", xdim, "selection"]
    cls, cmask = _take(res, "stability_class", keep)
    alpha = _take(res, "spectral_abscissa", keep) if res.has("spectral_abscissa") else None
    others = [d for d in dims if d not in keep]
    sub = _fixed_text(res, others)
    sels = list(enumerate(res.selections()))
    chunks = _chunks(sels, MAX_PANELS)
    base = f"Closed-loop stability over contact × {xdim}"
    for ci, chunk in enumerate(chunks):
        title = base + (f" ({ci + 1}/{len(chunks)})" if len(chunks) > 1 else "")

        def draw(fig, page, n_pages, chunk=chunk, title=title):
            _decorate(fig, res, title, sub, page, n_pages)
            _stability_page(fig, res, xdim, cls, cmask, alpha, chunk, len(chunks[0]))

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
    x = np.asarray(res.coords[xdim], float)
    y = np.asarray(res.coords["contact"], float)
    xe, ye = _edges(x), _edges(y)
    raster = cls[..., 0].size * len(chunk) > RASTER_CELLS
    marks = _landmarks(res, xdim)
    present, any_contour = set(), False
    for ax, (si, label) in zip(axes, chunk):
        c = np.where(cmask[..., si], -1, cls[..., si])
        present |= set(np.unique(c).tolist())
        ax.pcolormesh(xe, ye, c, cmap=cmap, norm=norm, shading="flat", edgecolors="face",
                      linewidth=0.4, rasterized=raster, zorder=1)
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
        _panel_title(ax, _sel_title(label), f"stable {n[0]} · marginal {n[1]} · unstable {n[2]}"
                     + (f" · undefined {n[-1]}" if n[-1] else ""))
    handles = [Patch(facecolor=STAB_COLORS[k], edgecolor="0.3", linewidth=0.5, label=STAB_NAMES[k])
               for k in (0, 1, 2, -1) if k in present or k in (0, 2)]
    if any_contour:
        handles.append(Line2D([], [], color="k", lw=1.5, label="spectral abscissa α = 0"))
    for j, (name, kind, v) in enumerate(marks):
        txt = f"{name}: contact = {v}" if kind == "diag" else f"{name}: contact = {_num(v)} m"
        handles.append(Line2D([], [], color="k", lw=1.0, ls=LANDMARK_STYLES[j % len(LANDMARK_STYLES)], label=txt))
    fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.055),
               ncol=min(len(handles), 5), frameon=False)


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

    t0 = time.perf_counter()
    res = _Result(h5_path)
    doc = _Doc(res)
    name = res.attrs.get("name", res.path.stem)
    _draw_cover(doc, f"Stability atlas: {name}")
    _plan_passivity(doc)
    _plan_stability(doc)

    a = res.attrs
    meta = {
        "Title": f"kdm_sweep stability atlas: {name}",
        "Author": f"kdm_sweep {a.get('kdm_sweep_version', '')}".strip(),
        "Subject": (f"Passivity index and closed-loop stability maps of {a.get('controller', '?')} control "
                    f"of the {a.get('robot', '?')} robot, from {res.path.name}"),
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

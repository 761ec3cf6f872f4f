"""The atlas's look: page size, per-page limits, rasterization, the Okabe–Ito
colours, the matplotlib rc parameters and the colour scale of the passivity index."""

from __future__ import annotations

import numpy as np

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

RC = {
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


def nu_halfrange(values) -> float:
    """Half-range of the ν colour scale: ``max|ν|`` clipped to [0.05, 1]."""
    values = np.asarray(values, float)
    h = float(np.max(np.abs(values))) if values.size else 1.0
    return min(max(h if np.isfinite(h) else 1.0, 0.05), 1.0)


def nu_cmap():
    """Diverging ``RdBu`` (red = not passive); masked cells transparent."""
    import matplotlib as mpl

    return mpl.colormaps["RdBu"].with_extremes(bad=(0, 0, 0, 0))


def nu_norm(halfrange):
    """A norm centred on ν = 0 with half-range ``halfrange``."""
    from matplotlib.colors import CenteredNorm

    return CenteredNorm(vcenter=0.0, halfrange=halfrange)

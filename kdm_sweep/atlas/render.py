"""The atlas's entry point: :func:`render_atlas` reads the result file, lets every
page of :data:`~kdm_sweep.atlas.pages.PAGES` plan itself, then draws the pages into
one PDF."""

from __future__ import annotations

import time
from pathlib import Path

from .layout import Doc, new_figure
from .pages import PAGES
from .reader import AtlasData
from .style import RASTER_DPI, RC

__all__ = ["render_atlas"]


def render_atlas(h5_path, pdf_path) -> dict:
    """Render the stability atlas of result file ``h5_path`` to the PDF ``pdf_path``.

    Returns ``{"pages": int, "seconds": float, "titles": [str, ...]}`` (one title a
    page, in order). Raises :class:`kdm_sweep.io.store.ResultFileError` if ``h5_path``
    is not a result file. The PDF is written under a temporary name and renamed
    into place when complete.
    """
    import matplotlib as mpl
    from matplotlib.backends.backend_pdf import PdfPages

    from .. import __version__

    t0 = time.perf_counter()
    res = AtlasData(h5_path)
    doc = Doc(res)
    for plan in PAGES:
        plan(doc)

    a = res.attrs
    meta = {
        "Title": f"kdm_sweep stability atlas: {res.name}",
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
        with mpl.rc_context(RC), PdfPages(tmp, metadata=meta) as pdf:
            n_pages = len(doc.plans)
            for i, (title, draw) in enumerate(doc.plans):
                fig = new_figure()
                draw(fig, i + 1, n_pages)
                pdf.savefig(fig, dpi=RASTER_DPI)
                titles.append(title)
        tmp.replace(pdf_path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return {"pages": len(titles), "seconds": time.perf_counter() - t0, "titles": titles}

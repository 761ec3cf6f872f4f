"""The atlas's pages, in their order in the PDF (see :mod:`kdm_sweep.atlas` for what
each draws). A page module's ``plan(doc)`` adds its page(s) to the
:class:`~kdm_sweep.atlas.layout.Doc` as ``(title, draw)``, or nothing where the file
lacks its quantities; the drawing happens later, once every page is planned."""

from . import cover, experiments, finder, frequency, overview, passivity, prop2, saturation, stability

PAGES = [cover.plan, overview.plan, passivity.plan, frequency.plan, stability.plan, prop2.plan,
         experiments.plan, saturation.plan, finder.plan]

__all__ = ["PAGES"]

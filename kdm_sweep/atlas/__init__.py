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
   at most 24 a page). Diverging colours (``RdBu``: red = not passive) on one
   fixed scale for every panel and atlas (:func:`~.style.nu_norm`): ν is drawn
   at ``t = sign(ν) g(|ν|)``, logarithmic in |ν| near 0 and in 1 − |ν| near ±1
   (linear within 1e-3 of each), so that −0.975, −0.999 and −1 get clearly
   different colours while round-off (``|ν| ~ 1e-16`` for S = I) stays white;
   the colour bar is ticked at true ν values. A panel whose ν spans less than
   1e-9 states its value in its detail line. The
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
   selection: the spectral abscissa α [1/s] in diverging colours (``RdBu_r``:
   blue stable, white α = 0, red unstable) on a symmetric log scale
   (``SymLogNorm`` on [−A, A], A = max|α| over the maps drawn, linear threshold
   the smallest |α| of a stable or unstable point clipped to
   [max(1e-9, 1e-4 A), 1e-2 A]: :func:`~.style.alpha_scale`), one colour bar for
   all panels; the classes as contours of ``stability_class`` at 0.5 (thin: edge
   of the stable region) and 1.5 (thick: edge of the unstable region), a ring on
   each marginal cell, undefined cells (class −1) left uncoloured over grey
   hatching (categorical class colours where the file has no
   ``spectral_abscissa``), and the robot's landmarks as lines: a number is a contact
   coordinate (mc2e tip 0 and handle L; one_dof pivot 0 and sensor l_s); a string
   names a joint (mc2e fulcrum = ``d4``): the diagonal ``contact = d4`` when that
   joint is the plotted axis, else a line at its fixed value. The joint axis
   plotted is the landmark joint (d4) when it has more than one value, else the
   first joint axis with more than one value. When the stiffness axis has more
   than one value, the same maps over contact × stiffness follow (log axis for a
   log-spaced or wide stiffness range).
   The contact axis says what it measures where the file's ``contact`` coordinate
   has a ``long_name`` ("contact δ (distance from the tip) [m]"), else
   "contact δ [m]".
6. **Prop. 2 gain plane** (``p2_*``): x = σ_max(M), y = b(kp+1)/ki, log–log, the
   numeric verdict (Property 1 on Y_τ) as Okabe–Ito blue circles (passive) and
   vermillion crosses (not), the analytic boundary y = x of (24), cases where
   (21 a–d) disagrees with the numeric verdict ringed, and the confusion matrix
   of the plotted cases as a table (beside the one stored by ``validate prop2``,
   which also counts the non-scalar gain cases that have no place on the plane).
   :func:`plot_prop2_plane` draws the plane from arrays.
7. **Experiments 1–3 simulated** (``sim_*``), after the paper's Figs. 12–16: one
   row per scenario (at most 3 a page): joint torques (N·m; N for a joint whose
   coordinate is in m), end-effector forces and moments at P, desired (wide pale
   line) against measured (nonlinear model solid, linear model dashed; the axis
   limits follow the nonlinear model and the
   desired signal, a linear trace leaving them is stated in the panel). The row
   title gives the growth rate of each model, the linear spectral abscissa α and
   the verdict (B at H diverges), and the saturation time where the command
   reaches ±τ_max.
8. **Time to saturation after the switch A → B** (``sat_map_*``, Experiment 2's
   protocol): one heat map per sampling setting over the PI-output scale c × the
   clamp stiffness k_t, the time written in each cell; cells that do not saturate
   within the horizon hatched (with B's growth rate), cells where A is unstable
   crossed, and the region that saturates within 0.2 s with A stable outlined.
9. **Passive selections found** (``finder_*``): the finder's table, the rows that
   satisfy ``S J = J`` at every grid configuration first, then the best near
   misses, by residual (each distinct near miss once, as stored). Where no row is
   found, one sentence says so for the robot's n: either no S ≠ I of n components
   satisfies C1 at any point searched (smallest residual > 1e-12), or those that do
   fail Assumption 1.

Every axis not plotted is held at its index 0; the fixed values are given in the
subtitle under each page title.

The package: :mod:`.reader` reads the file (:class:`~.reader.AtlasData`),
:mod:`.style` holds the colours and the rc parameters, :mod:`.layout` the page
furniture and the formatting, :mod:`.panels` the plotting primitives that draw from
arrays alone, :mod:`.pages` one module per page, each with a ``plan(doc)`` that adds
its page(s) or none, in the order of :data:`~.pages.PAGES`, and :mod:`.render`
:func:`render_atlas`. Nothing here imports JAX; matplotlib is imported only when
something is drawn.
"""

from .pages import PAGES
from .panels import passivity_panel_figure, plot_passivity_panel, plot_prop2_plane, prop2_plane_figure
from .render import render_atlas

__all__ = ["render_atlas", "plot_passivity_panel", "passivity_panel_figure", "plot_prop2_plane",
           "prop2_plane_figure", "PAGES"]

"""The PDF stability atlas (kdm_sweep.atlas), rendered from small real result files.

One small mc2e sweep with every extra (kdm_sweep.extras: frequency curves, Prop. 2
plane, finder, Experiments 1-3) is run once per module; the files without extras,
without the closed loop or without passivity are copies of it with those datasets
deleted. Two plots are compared with baseline images (tests/baseline/) by
``matplotlib.testing.compare.compare_images`` (no pytest plugin: the suite runs with
``--strict-markers``). To regenerate a baseline, save the test's figure as its
``_compare`` does, into tests/baseline/.
"""

import hashlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import jax
import matplotlib.style
import numpy as np
import pytest

import kdm_sweep
from kdm_sweep.atlas import passivity_panel_figure, prop2_plane_figure, render_atlas
from kdm_sweep.apps.extras import add_extras
from kdm_sweep.io.store import write_result

pypdf = pytest.importorskip("pypdf")

PAPER = Path(__file__).resolve().parents[1] / "sweeps" / "paper_mc2e.toml"
BASELINE = Path(__file__).resolve().parent / "baseline"
EXTRAS = {"frequency_plots": True, "prop2_plane": True, "finder": True, "experiments": True}
EXTRA_VARS = ("nu_worst", "lambda_min_worst", "lambda_max_worst", "worst_config", "worst_gains",
              "p2_sigma_max", "p2_ratio", "p2_numeric", "p2_analytic",
              "finder_point", "finder_frame", "finder_selection", "finder_residual", "finder_found",
              "sim_tau_d", "sim_tau_meas", "sim_q", "sim_w_d", "sim_w_e", "sim_growth_rate",
              "sim_saturation_time", "sim_max_force", "sim_alpha",
              "sat_map_time", "sat_map_a_stable", "sat_map_fast", "sat_map_rate_b", "sat_map_rate_a")
EXTRA_COORDS = ("joint", "gain", "p2_case", "finder_row", "scenario", "model", "time", "sim_joint", "component",
                "sat_sampling", "sat_scale", "sat_stiffness")

FULL_TITLES = [
    "Stability atlas: paper-mc2e",
    "Selection overview",
    "Passivity index ν over theta1 × theta2",
    "Frequency curves at the worst point of each selection",
    "Closed-loop stability over contact × theta1",
    "Closed-loop stability over contact × stiffness",
    "Prop. 2 gain plane",
    "Experiments 1–3 simulated (1/2)",
    "Experiments 1–3 simulated (2/2)",
    "Time to saturation after the switch A → B (Experiment 2)",
    "Passive selections found",
]


def _tiny_mc2e():
    """The shipped paper sweep, shrunk: theta 5 x 5, contact 8, omega 32; two stiffnesses."""
    text = PAPER.read_text(encoding="utf-8")
    text = re.sub(r"(theta[12] = \{[^}]*num = )\d+", r"\g<1>5", text)
    text = re.sub(r"(contact = \{[^}]*num = )\d+", r"\g<1>8", text)
    text = re.sub(r"(omega = \{[^}]*num = )\d+", r"\g<1>32", text)
    text = re.sub(r"(?m)^stiffness = .*$", "stiffness = [1000.0, 10000.0]", text)
    return text


ONE_DOF = """
schema = 1
name = "one-dof-test"
[robot]
model = "one_dof"
joints = ["theta"]
sensor_offset = 0.3
[controller]
kind = "force"
[axes]
theta = { start = -1.5, stop = 1.5, num = 7 }
kp = [0.6]
ki = [1.0]
b = [50.0]
contact = { start = -0.2, stop = 0.4, num = 7 }
stiffness = [1000.0]
[selection]
components = [["fx"], ["fy"], ["fx", "fy", "fz", "mx", "my", "mz"]]
[frequency]
omega = { start = 1e-3, stop = 1e4, num = 32, spacing = "log" }
"""


def _result_file(toml_text, path, extras=None):
    cfg = kdm_sweep.parse_sweep(toml_text)
    res = kdm_sweep.run_sweep(cfg, progress=False)
    if extras:
        add_extras(cfg, res, extras)
    write_result(res, path, provenance={"kdm_sweep_version": "test", "sweep": toml_text,
                                        "jax_version": jax.__version__, "device": "cpu"})
    return path


def _copy_without(src, dst, names, attrs=()):
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as f:
        for name in names:
            if name in f:
                del f[name]
        for a in attrs:
            if a in f.attrs:
                del f.attrs[a]
    return dst


def _pages_text(pdf):
    reader = pypdf.PdfReader(str(pdf))
    return reader, [" ".join(p.extract_text().split()) for p in reader.pages]


def _check(pdf, out):
    reader, texts = _pages_text(pdf)
    assert out["pages"] == len(reader.pages) == len(out["titles"])
    assert out["seconds"] > 0
    for i, (title, text) in enumerate(zip(out["titles"], texts)):
        assert " ".join(title.split()) in text, (i, title)
        assert f"page {i + 1} of {len(texts)}" in text
    meta = reader.metadata
    assert meta.title and meta.subject
    assert meta.author == f"kdm_sweep {kdm_sweep.__version__}"
    for page in reader.pages:
        box = page.mediabox
        assert abs(float(box.width) / 72 - 11.69) < 0.02 and abs(float(box.height) / 72 - 8.27) < 0.02
    return texts


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("atlas")
    full = _result_file(_tiny_mc2e(), d / "mc2e.h5", EXTRAS)
    with h5py.File(full, "r") as f:
        extra_attrs = [a for a in f.attrs if a.startswith(("p2_", "sim_"))]
    plain = _copy_without(full, d / "plain.h5", EXTRA_VARS + EXTRA_COORDS, extra_attrs)
    return {
        "full": full,
        "plain": plain,
        "open": _copy_without(plain, d / "open.h5", ("spectral_abscissa", "stability_class", "contact", "stiffness")),
        "nopass": _copy_without(plain, d / "nopass.h5", ("passivity_index", "passive", "passivity_omega", "omega")),
        "one_dof": _result_file(ONE_DOF, d / "one_dof.h5"),
        "dir": d,
    }


@pytest.fixture(scope="module")
def full_atlas(files):
    pdf = files["dir"] / "mc2e.pdf"
    out = render_atlas(files["full"], pdf)
    return pdf, out, _check(pdf, out)


def test_full_atlas_pages_in_order(full_atlas):
    pdf, out, texts = full_atlas
    assert out["titles"] == FULL_TITLES
    assert out["pages"] == len(FULL_TITLES)
    assert pdf.stat().st_size < 2_000_000


def test_cover(files, full_atlas):
    cover = full_atlas[2][0]
    for word in ("mc2e", "theta1", "tip", "base", "force", "Gain sets", "kp", "passive", "not passive", "stable",
                 "marginal", "unstable", "undefined (Assumption 1 fails)", "stiffness", "omega"):
        assert word in cover, word
    with h5py.File(files["full"], "r") as f:
        sha = hashlib.sha256(f.attrs["sweep"].encode()).hexdigest()
        created = f.attrs["created"]
    assert sha in cover and "matches the stored sweep_sha256" in cover
    assert created in cover and "device cpu" in cover and "kdm_sweep test" in cover
    # the extras' coordinates are not listed as sweep axes; the extras are named
    assert "p2_case" not in cover and "Experiments 1–3 simulated" in cover


def test_content_pages(full_atlas):
    texts = dict(zip(FULL_TITLES, full_atlas[2]))
    ov = texts["Selection overview"]
    assert "fx,fy,fz" in ov and "worst ν" in ov and "C1" in ov and "Assumption 1 fails" in ov
    assert "100.0 %" in ov  # S = I: passive everywhere
    for t in FULL_TITLES[2:6]:
        assert "S = {fx,fy,fz}" in texts[t] and "S = I" in texts[t]
    assert "fixed:" in texts[FULL_TITLES[2]] and "d4 = 0.08" in texts[FULL_TITLES[2]]
    fr = texts[FULL_TITLES[3]]
    assert "ω [rad/s]" in fr and "min ν" in fr and "λmax" in fr
    for t in FULL_TITLES[4:6]:
        assert "tip" in texts[t] and "handle" in texts[t] and "fulcrum" in texts[t] and "α = 0" in texts[t]
    p2 = texts["Prop. 2 gain plane"]
    assert "Confusion matrix" in p2 and "σ_max(M)" in p2 and "b (kp + 1) / ki" in p2
    exp = texts[FULL_TITLES[7]] + texts[FULL_TITLES[8]]
    for word in ("Experiment 1", "Experiment 2", "Experiment 3", "growth rate", "α =", "DIVERGES", "B at H",
                 "time t [s]", "desired", "nonlinear"):
        assert word in exp, word
    sat = texts[FULL_TITLES[9]]
    for word in ("continuous", "ZOH 1 ms", "A unstable", "PI-output scale c", "clamp stiffness"):
        assert word in sat, word
    assert "near miss" in texts["Passive selections found"] or "found: S J = J" in texts["Passive selections found"]


def test_without_extras(files):
    pdf = files["dir"] / "plain.pdf"
    out = render_atlas(files["plain"], pdf)
    _check(pdf, out)
    assert out["titles"] == [FULL_TITLES[i] for i in (0, 1, 2, 4, 5)]


def test_partial_extras_do_not_crash(files):
    src = _copy_without(files["full"], files["dir"] / "partial.h5",
                        ("lambda_min_worst", "worst_config", "worst_gains", "sim_w_e", "sim_w_d", "sim_alpha",
                         "p2_analytic", "finder_found", "finder_frame"), ["p2_confusion"])
    pdf = files["dir"] / "partial.pdf"
    out = render_atlas(src, pdf)
    _check(pdf, out)
    # finder_frame gone: no finder page; the others draw what is left
    assert out["titles"] == FULL_TITLES[:-1]


def test_without_closed_loop(files):
    pdf = files["dir"] / "open.pdf"
    out = render_atlas(files["open"], pdf)
    _check(pdf, out)
    assert out["titles"] == FULL_TITLES[:3]


def test_without_passivity(files):
    pdf = files["dir"] / "nopass.pdf"
    out = render_atlas(files["nopass"], pdf)
    _check(pdf, out)
    assert out["titles"] == [FULL_TITLES[i] for i in (0, 1, 4, 5)]


def test_one_dof(files):
    pdf = files["dir"] / "one_dof.pdf"
    out = render_atlas(files["one_dof"], pdf)
    texts = _check(pdf, out)
    assert [t.split(" ")[0] for t in out["titles"]] == ["Stability", "Selection", "Passivity", "Closed-loop"]
    assert "along theta" in out["titles"][2]
    assert "contact × theta" in out["titles"][3]
    assert "pivot" in texts[3] and "sensor" in texts[3]


def test_not_a_result_file(tmp_path):
    from kdm_sweep.io.store import ResultFileError

    bad = tmp_path / "x.h5"
    with h5py.File(bad, "w") as f:
        f["a"] = [1]
    with pytest.raises(ResultFileError):
        render_atlas(bad, tmp_path / "x.pdf")
    assert not (tmp_path / "x.pdf").exists()


def _contact_file(path, long_name=None):
    """A result file with nothing but a contact coordinate (no engine needed)."""
    with h5py.File(path, "w") as f:
        f.attrs["schema_version"] = 1
        f.attrs["kdm_sweep_version"] = "test"
        f.attrs["robot"] = "mc2e"  # the label must not depend on the robot's name
        d = f.create_dataset("contact", data=np.linspace(0.0, 0.3, 4))
        d.attrs["units"] = "m"
        d.attrs["kind"] = "contact"
        if long_name is not None:
            d.attrs["long_name"] = long_name
        d.make_scale("contact")
    return path


@pytest.mark.parametrize("long_name, label", [("distance from the tip", "contact δ (distance from the tip) [m]"),
                                              (None, "contact δ [m]")])
def test_contact_label_from_long_name(tmp_path, long_name, label):
    from kdm_sweep.atlas.layout import axis_label
    from kdm_sweep.atlas.reader import AtlasData

    res = AtlasData(_contact_file(tmp_path / "contact.h5", long_name))
    assert axis_label(res, "contact") == label


def test_atlas_imports_neither_jax_nor_matplotlib():
    code = "import sys, kdm_sweep.atlas; print([m for m in ('jax', 'matplotlib') if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------ image comparison
IMAGE_TOL = 2.0  # RMS, on 0-255 grey levels
SAVEFIG = {"dpi": 80}

def _compare(request, tmp_path, fig, name):
    """The figure against ``tests/baseline/NAME`` by matplotlib's own image comparison
    (ticks and titles removed, RMS of grey levels <= IMAGE_TOL)."""
    from matplotlib.testing.compare import compare_images
    from matplotlib.testing.decorators import remove_ticks_and_titles

    remove_ticks_and_titles(fig)
    out = tmp_path / name
    fig.savefig(out, metadata={"Software": None}, **SAVEFIG)
    baseline = BASELINE / name
    assert baseline.exists(), f"missing baseline {baseline}"
    err = compare_images(str(baseline), str(out), tol=IMAGE_TOL)
    assert err is None, err


def _panel_data():
    x = np.linspace(-0.6, 0.6, 13)
    y = np.linspace(-0.6, 0.6, 11)
    X, Y = np.meshgrid(x, y)
    nu = 0.6 * np.tanh(3.0 * (X + 0.5 * Y - 0.1))
    mask = (X > 0.35) & (Y > 0.3)  # Assumption 1 fails in a corner: hatched
    verdict = (nu >= -1e-9).astype(np.int8)
    verdict[(X > 0.3) & (Y < -0.25)] = 0  # a region the full verdict rejects despite ν ≥ 0: dashed
    return x, y, nu, mask, verdict


def _prop2_data():
    rng = np.random.default_rng(0)
    sigma = np.repeat(10 ** rng.uniform(0.3, 2.5, 12), 30)
    ratio = 10 ** rng.uniform(-1.0, 4.0, sigma.size)
    numeric = (ratio >= sigma).astype(np.int8)
    analytic = numeric.copy()
    near = np.argsort(np.abs(np.log(ratio / sigma)))[:3]
    analytic[near] = 1 - analytic[near]  # three disagreements near the boundary: ringed
    return sigma, ratio, numeric, analytic


def test_passivity_panel_image(request, tmp_path):
    x, y, nu, mask, verdict = _panel_data()
    with matplotlib.style.context("default", after_reset=True):
        fig = passivity_panel_figure(x, y, nu, mask, verdict=verdict, title="S = {fx,fy,fz}")
    _compare(request, tmp_path, fig, "passivity_panel.png")


def test_prop2_plane_image(request, tmp_path):
    with matplotlib.style.context("default", after_reset=True):
        fig = prop2_plane_figure(*_prop2_data())
    _compare(request, tmp_path, fig, "prop2_plane.png")


# ------------------------------------------------------------------ colour scales
def _page_figures(path, page):
    """The figures of one page module's pages (``page.plan``), drawn as render_atlas draws them."""
    import matplotlib as mpl

    from kdm_sweep.atlas.layout import Doc, new_figure
    from kdm_sweep.atlas.reader import AtlasData
    from kdm_sweep.atlas.style import RC

    doc = Doc(AtlasData(path))
    page.plan(doc)
    figs = []
    with mpl.rc_context(RC):
        for i, (title, draw) in enumerate(doc.plans):
            fig = new_figure()
            draw(fig, i + 1, len(doc.plans))
            figs.append((title, fig))
    return doc.res, figs


def _meshes(fig):
    from matplotlib.collections import QuadMesh

    return [c for ax in fig.axes if not hasattr(ax, "_colorbar") for c in ax.collections if isinstance(c, QuadMesh)]


def _contour_levels(fig):
    from matplotlib.contour import ContourSet

    return sorted({float(lv) for ax in fig.axes for c in ax.collections if isinstance(c, ContourSet)
                   for lv in c.levels})


def test_nu_scale_separates_values_near_minus_one():
    from matplotlib.colors import CenteredNorm

    from kdm_sweep.atlas.style import nu_cmap, nu_forward, nu_inverse, nu_norm

    v = np.array([-1.0, -0.999, -0.975])
    new, linear = nu_norm()(v), CenteredNorm(vcenter=0.0, halfrange=1.0)(v)
    pairs = ((0, 1), (1, 2), (0, 2))
    assert min(abs(new[i] - new[j]) for i, j in pairs) > 0.05
    assert max(abs(linear[i] - linear[j]) for i, j in pairs) < 0.015  # what the linear scale gave
    rgb = nu_cmap()(new)[:, :3]
    assert min(np.linalg.norm(rgb[i] - rgb[j]) for i, j in pairs) > 0.15
    # centred, odd, increasing, invertible; round-off stays white; ν = 0.5 halfway; masks kept
    x = np.linspace(-1.0, 1.0, 40001)
    t = nu_forward(x)
    assert np.all(np.diff(t) > 0) and t[0] == -1.0 and t[-1] == 1.0
    np.testing.assert_allclose(nu_forward(-x), -t, atol=1e-15)
    np.testing.assert_allclose(nu_inverse(t), x, atol=1e-12)
    assert nu_norm()(0.0) == 0.5 and abs(nu_norm()(1e-16) - 0.5) < 1e-10
    assert abs(nu_forward(0.5) - 0.5) < 1e-12
    m = nu_norm()(np.ma.masked_array([-0.5, 0.2], [True, False]))
    assert np.ma.getmaskarray(m).tolist() == [True, False]
    # small values still show: ν = −0.01 is a tenth of the colour range from white
    assert nu_norm()(-0.01) < 0.4


def test_passivity_page_uses_nu_scale(files):
    from kdm_sweep.atlas.layout import fmt_signed
    from kdm_sweep.atlas.pages import passivity
    from kdm_sweep.atlas.style import nu_norm

    res, figs = _page_figures(files["full"], passivity)
    fig = figs[0][1]
    probe = np.array([-1.0, -0.999, -0.975, -0.3, 0.0, 0.4])
    meshes = _meshes(fig)
    assert len(meshes) == len(res.selections())
    for mesh in meshes:
        np.testing.assert_allclose(mesh.norm(probe), nu_norm()(probe))
    cbar = fig.axes[-1]
    labels = {t.get_text() for t in cbar.get_yticklabels()}
    assert {"−1", "−0.999", "−0.99", "0", "1"} <= labels
    # a map of one value says which: the text gives the value the colour stands for
    data, mask, _ = res.vars["passivity_index"]
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    for si in range(data.shape[-1]):
        v = data[..., si][~mask[..., si]]
        if v.size and v.max() - v.min() < 1e-9 and abs(v.mean()) > 1e-9:
            assert any(f"ν = {fmt_signed(v.mean(), 4)}" in t for t in texts)


def test_stability_norm_symlog_centred(files):
    from matplotlib.colors import SymLogNorm

    from kdm_sweep.atlas.pages import stability

    res, figs = _page_figures(files["full"], stability)
    a, am, _ = res.vars["spectral_abscissa"]
    c, cm, _ = res.vars["stability_class"]
    drawn = []
    for title, fig in figs:
        meshes = _meshes(fig)
        assert meshes
        norms = [m.norm for m in meshes]
        assert all(isinstance(n, SymLogNorm) for n in norms)
        assert len({(n.vmin, n.vmax, n.linthresh) for n in norms}) == 1  # one scale for every panel
        n = norms[0]
        assert n.vmin == -n.vmax and n(0.0) == 0.5
        assert 1e-9 <= n.linthresh < n.vmax
        assert 1e-4 * n.vmax * (1 - 1e-12) <= n.linthresh <= 1e-2 * n.vmax * (1 + 1e-12)
        # the drawn values: stable blue side, unstable red side, every definite point on the log part
        for mesh in meshes:
            val = mesh.get_array()
            assert np.ma.count(val) and np.nanmax(np.abs(val)) <= n.vmax
        drawn += [np.ma.abs(m.get_array().ravel()) for m in meshes]
        # contours of the class at 0.5 / 1.5 where the class changes; the colour bar gives α in 1/s
        assert set(_contour_levels(fig)) <= {0.5, 1.5} and _contour_levels(fig)
        cbar_label = fig.axes[-1].get_ylabel()
        assert "spectral abscissa" in cbar_label and "[1/s]" in cbar_label
    # A = max|α| over the maps drawn (all pages share it)
    assert len({(m.norm.vmin, m.norm.vmax) for _, f in figs for m in _meshes(f)}) == 1
    assert _meshes(figs[0][1])[0].norm.vmax == pytest.approx(float(np.ma.concatenate(drawn).max()), rel=1e-12)
    good = ~(am | cm)
    stable, unstable, marginal = good & (c == 0), good & (c == 2), good & (c == 1)
    n = _meshes(figs[0][1])[0].norm
    assert np.all(n(a[stable]) < 0.5) and np.all(n(a[unstable]) > 0.5)
    # the linear band holds the marginal points only (within the clip)
    definite = np.abs(a[stable | unstable])
    assert n.linthresh <= max(definite.min(), 1e-4 * n.vmax) * (1 + 1e-12)
    if marginal.any():
        assert np.all(np.abs(a[marginal]) < n.linthresh)


def test_stability_undefined_points_are_not_coloured(files):
    from kdm_sweep.atlas.pages import stability
    from kdm_sweep.atlas.reader import take

    res, figs = _page_figures(files["one_dof"], stability)
    c, cm = take(res, "stability_class", ["contact", "theta", "selection"])
    undef = cm | (c == -1)
    assert undef.any()  # the one_dof sensor on the pivot: Assumption 1 fails
    meshes = _meshes(figs[0][1])
    assert len(meshes) == c.shape[-1]
    for si, mesh in enumerate(meshes):
        got = np.ma.getmaskarray(mesh.get_array()).reshape(c.shape[:2])
        np.testing.assert_array_equal(got, undef[..., si])


def test_stability_without_abscissa_keeps_classes(files):
    from matplotlib.colors import BoundaryNorm

    from kdm_sweep.atlas.pages import stability

    src = _copy_without(files["plain"], files["dir"] / "noalpha.h5", ("spectral_abscissa",))
    _, figs = _page_figures(src, stability)
    assert figs and all(isinstance(m.norm, BoundaryNorm) for _, f in figs for m in _meshes(f))


def _finder_text(path):
    from kdm_sweep.atlas.pages import finder

    res, figs = _page_figures(path, finder)
    return res, " ".join(" ".join(t.get_text().split()) for _, f in figs for t in f.texts)


def test_finder_says_when_no_selection_satisfies_c1(files):
    res, text = _finder_text(files["full"])
    resid = np.asarray(res.vars["finder_residual"][0], float)
    found = np.asarray(res.vars["finder_found"][0]).astype(int)
    n = len(res.joints)
    # the paper sweep: J at the tip in base or tool axes has no zero row for any S ≠ I of 3 components
    assert not found.any() and resid.min() > 1e-12
    assert f"No selection other than the identity satisfies C1 for n = {n}" in text
    assert f"smallest worst residual {resid.min():.4g}" in text


def test_finder_sentence_only_when_true(files):
    claim = "No selection other than the identity satisfies C1"
    one_found = _copy_without(files["full"], files["dir"] / "found.h5", ())
    with h5py.File(one_found, "a") as f:
        f["finder_found"][0] = 1
        f["finder_residual"][0] = 0.0
    assert claim not in _finder_text(one_found)[1]
    a1_fails = _copy_without(files["full"], files["dir"] / "a1fails.h5", ())
    with h5py.File(a1_fails, "a") as f:
        f["finder_residual"][0] = 0.0  # C1 holds for a row that is not found: Assumption 1 failed
    text = _finder_text(a1_fails)[1]
    assert claim not in text and "fail Assumption 1" in text


def test_finder_none_found_text_counts():
    from math import comb

    from kdm_sweep.atlas.pages.finder import none_found_text

    for n in range(1, 6):
        s = none_found_text(n, [0.3, 0.5], [0, 0], 4)
        assert f"each of the {comb(6, n)} selections" in s and "0.3" in s and "4 expression points" in s
    assert "S = I is the only one" in none_found_text(6, [], [], 0)

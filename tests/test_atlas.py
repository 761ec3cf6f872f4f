"""The PDF stability atlas (kdm_sweep.atlas), rendered from small real result files."""

import re
import shutil
from pathlib import Path

import h5py
import jax
import pytest

import kdm_sweep
from kdm_sweep.atlas import render_atlas
from kdm_sweep.store import write_result

pypdf = pytest.importorskip("pypdf")

PAPER = Path(__file__).resolve().parents[1] / "sweeps" / "paper_mc2e.toml"


def _tiny_mc2e(closed_loop=True):
    """The shipped paper sweep, shrunk: theta 5 x 5, contact 8, omega 32."""
    text = PAPER.read_text(encoding="utf-8")
    text = re.sub(r"(theta[12] = \{[^}]*num = )\d+", r"\g<1>5", text)
    text = re.sub(r"(contact = \{[^}]*num = )\d+", r"\g<1>8", text)
    text = re.sub(r"(omega = \{[^}]*num = )\d+", r"\g<1>32", text)
    if not closed_loop:
        text = re.sub(r"(?m)^(contact|stiffness) = .*\n", "", text)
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


def _result_file(toml_text, path):
    cfg = kdm_sweep.parse_sweep(toml_text)
    res = kdm_sweep.run_sweep(cfg, progress=False)
    write_result(res, path, provenance={"kdm_sweep_version": "test", "sweep": toml_text,
                                        "jax_version": jax.__version__, "device": "cpu"})
    return path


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
    assert meta.title and meta.author and meta.subject
    page = reader.pages[0].mediabox
    assert abs(float(page.width) / 72 - 11.69) < 0.02 and abs(float(page.height) / 72 - 8.27) < 0.02
    return texts


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("atlas")
    return {
        "mc2e": _result_file(_tiny_mc2e(), d / "mc2e.h5"),
        "open": _result_file(_tiny_mc2e(closed_loop=False), d / "open.h5"),
        "one_dof": _result_file(ONE_DOF, d / "one_dof.h5"),
        "dir": d,
    }


def test_full_atlas(files):
    pdf = files["dir"] / "mc2e.pdf"
    out = render_atlas(files["mc2e"], pdf)
    texts = _check(pdf, out)
    assert out["pages"] == 3
    t = out["titles"]
    assert t[0].startswith("Stability atlas")
    assert t[1].startswith("Passivity index") and "theta1 × theta2" in t[1]
    assert t[2].startswith("Closed-loop stability") and "contact" in t[2]
    # cover: what was swept and the counts
    for word in ("mc2e", "theta1", "tip", "base", "force", "passive", "stable", "marginal", "unstable",
                 "undefined"):
        assert word in texts[0], word
    # one panel per selection, fixed axes stated in the subtitle
    for page in texts[1:]:
        assert "S = {fx,fy,fz}" in page and "S = I" in page
        assert "fixed:" in page and "d4 = 0.08" in page
    assert "tip" in texts[2] and "handle" in texts[2] and "fulcrum" in texts[2]
    assert pdf.stat().st_size < 1_000_000


def test_without_closed_loop(files):
    pdf = files["dir"] / "open.pdf"
    out = render_atlas(files["open"], pdf)
    _check(pdf, out)
    assert out["pages"] == 2
    assert not any(t.startswith("Closed-loop") for t in out["titles"])
    assert out["titles"][1].startswith("Passivity index")


def test_without_passivity(files):
    src = files["dir"] / "nopass.h5"
    shutil.copy(files["mc2e"], src)
    with h5py.File(src, "a") as f:
        for name in ("passivity_index", "passive", "passivity_omega", "omega"):
            del f[name]
    pdf = files["dir"] / "nopass.pdf"
    out = render_atlas(src, pdf)
    _check(pdf, out)
    assert [t.split()[0] for t in out["titles"]] == ["Stability", "Closed-loop"]


def test_one_dof(files):
    pdf = files["dir"] / "one_dof.pdf"
    out = render_atlas(files["one_dof"], pdf)
    texts = _check(pdf, out)
    assert out["pages"] == 3
    assert "along theta" in out["titles"][1]
    assert "contact × theta" in out["titles"][2]
    assert "pivot" in texts[2] and "sensor" in texts[2]


def test_not_a_result_file(tmp_path):
    from kdm_sweep.store import ResultFileError

    bad = tmp_path / "x.h5"
    with h5py.File(bad, "w") as f:
        f["a"] = [1]
    with pytest.raises(ResultFileError):
        render_atlas(bad, tmp_path / "x.pdf")
    assert not (tmp_path / "x.pdf").exists()

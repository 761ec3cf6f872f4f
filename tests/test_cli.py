"""The command line (SPEC §9): exit codes, one-line errors, nothing written on bad input."""

import json
import subprocess
import sys

import pytest

from kdm_sweep.apps.cli import main

from helpers import small_paper


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("cli") / "s.toml"
    p.write_text(small_paper(theta1="[0.1, 0.2]", theta2="[0.3]", prop2_plane="false", finder="false",
                             experiments="false"))  # the extras: tests/test_atlas.py
    return p


def test_run_then_info(tmp_path, sweep_file, capsys):
    out = tmp_path / "r.h5"
    assert main(["run", str(sweep_file), "-o", str(out), "--quiet"]) == 0
    assert out.exists()
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("theta1", "selection", "contact", "passivity_index", "stability_class", "kdm_sweep_version"):
        assert word in text
    # never overwrite without --force
    before = out.stat().st_mtime_ns
    assert main(["run", str(sweep_file), "-o", str(out), "--quiet"]) == 2
    assert "--force" in capsys.readouterr().err
    assert out.stat().st_mtime_ns == before


@pytest.mark.parametrize("mutate, message", [
    (lambda t: t.replace("ki = [1.0]", "ki = [1.0, -2.0]"), "axes.ki[1]: must be > 0"),
    (lambda t: t.replace("[axes]", "[axes\n"), "malformed TOML"),
    (lambda t: t.replace("schema = 1", "schema = 99"), "schema: version 99 is from the future"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, mutate, message):
    src = tmp_path / "bad.toml"
    src.write_text(mutate(small_paper()))
    out = tmp_path / "o.h5"
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "run", str(src), "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2
    assert message in p.stderr and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1
    assert sorted(x.name for x in tmp_path.iterdir()) == ["bad.toml"]


def test_info_refuses_non_result(tmp_path, capsys):
    bad = tmp_path / "x.h5"
    bad.write_text("hello")
    assert main(["info", str(bad)]) == 2
    assert "not an HDF5 file" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "missing.h5")]) == 2


def test_validate_prop2_json(capsys):
    assert main(["validate", "prop2", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    c = rep["confusion"]
    assert rep["ok"] and rep["cases"] == sum(c.values())
    assert c["numeric_passive__analytic_passive"] > 0 and c["numeric_not__analytic_not"] > 0
    assert rep["max_disagreement_distance"] <= rep["band"]


def test_find_selections_command(capsys):
    from helpers import ROOT

    assert main(["find-selections", str(ROOT / "sweeps" / "mc2e_n4_fulcrum.toml"), "--points", "3"]) == 0
    out = capsys.readouterr().out
    line = next(l for l in out.splitlines() if "fz,mx,my,mz" in l)
    assert line.split()[:3] == ["fulcrum", "tool", "fz,mx,my,mz"]


def test_resume_on_a_complete_output_is_idempotent(tmp_path, sweep_file, capsys):
    """Job arrays and requeued cluster jobs re-run the same command: ``--resume`` on a
    finished output of the same sweep exits 0 and recomputes nothing; on the finished
    output of another sweep it still refuses (exit 2)."""
    out = tmp_path / "r.h5"
    assert main(["run", str(sweep_file), "-o", str(out), "--quiet"]) == 0
    before = out.stat().st_mtime_ns
    capsys.readouterr()
    assert main(["run", str(sweep_file), "-o", str(out), "--quiet", "--resume"]) == 0
    msg = capsys.readouterr().out.strip()
    assert msg.endswith("already complete for this sweep; nothing recomputed") and len(msg.splitlines()) == 1
    assert out.stat().st_mtime_ns == before
    other = tmp_path / "other.toml"
    other.write_text(sweep_file.read_text().replace("kp = [0.6]", "kp = [0.7]"))
    assert main(["run", str(other), "-o", str(out), "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "another sweep" in err and len(err.strip().splitlines()) == 1
    assert out.stat().st_mtime_ns == before


HEAVY = ("jax", "jaxlib", "numpy", "scipy", "h5py", "xarray", "matplotlib", "tqdm", "yourdfpy", "lxml")


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["bench", "--help"], ["info", "--help"],
                                  ["atlas", "--help"]])
def test_help_imports_neither_jax_nor_numpy(args):
    """SPEC §9: ``kdm-sweep --help`` imports no JAX; the command line imports its
    subcommands' modules inside the commands, so help needs argparse only (checked on
    the imports ``-X importtime`` reports for ``python -m kdm_sweep``, what the console
    script runs)."""
    p = subprocess.run([sys.executable, "-X", "importtime", "-m", "kdm_sweep", *args], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0 and "usage: kdm-sweep" in p.stdout
    imported = {line.split("|")[-1].strip().split(".")[0] for line in p.stderr.splitlines()
                if line.startswith("import time:") and "|" in line}
    assert "argparse" in imported and "kdm_sweep" in imported
    assert not imported & set(HEAVY), sorted(imported & set(HEAVY))


def test_help_lists_the_bench_options():
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "bench", "--help"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0
    for opt in ("--end-to-end", "--only", "--reps", "--e2e-reps", "--parallel-peers", "--bench-dir", "--reduced"):
        assert opt in p.stdout

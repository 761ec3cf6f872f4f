"""The bad-input catalogue: each case gets one line naming the problem, exit 2, no
traceback and nothing written."""

import h5py
import numpy as np
import pytest

from kdm_sweep.apps.cli import main

from helpers import small_paper

BASE = small_paper(theta1="[0.1]", theta2="[0.2]")

CASES = {
    "malformed TOML": (BASE + "\n[axes\n", "malformed TOML"),
    "unknown key": (BASE.replace("instrument_length", "instrument_lenght"),
                    "robot.instrument_lenght: unknown key (did you mean 'instrument_length'?)"),
    "unknown table": (BASE + "\n[controler]\nkind = 'force'\n", "controler: unknown key (did you mean 'controller'?)"),
    "wrong type": (BASE.replace('frame = "base"', "frame = 3"), "expression.frame: must be a string, got int"),
    "wrong axis type": (BASE.replace("b = [50.0]", 'b = "50"'), "axes.b: must be a list or a {start, stop, num} table"),
    "empty axis": (BASE.replace("kp = [0.6]", "kp = []"), "axes.kp: empty axis"),
    "nan value": (BASE.replace("d4 = [0.08]", "d4 = [nan]"), "axes.d4[0]: must be finite"),
    "inf value": (BASE.replace("rotational_stiffness = 0.0", "rotational_stiffness = inf"),
                  "environment.rotational_stiffness: must be finite"),
    "non-positive gain": (BASE.replace("ki = [1.0]", "ki = [1.0, 0.0]"), "axes.ki[1]: must be > 0"),
    "negative damping": (BASE.replace("damping = 0.0", "damping = -1.0"), "environment.damping: must be >= 0"),
    "inertia not SPD": (BASE.replace("[expression]", "[robot.inertia]\nconstant = [[1,0,0],[0,1,0],[0,0,-3]]\n\n[expression]"),
                        "robot.inertia.constant: must be positive definite"),
    "unknown robot": (BASE.replace('model = "mc2e"', 'model = "puma"'), "robot.model: unknown value 'puma'"),
    "unknown joint": (BASE.replace('joints = ["theta1", "theta2", "d4"]', 'joints = ["theta1", "theta2", "d5"]'),
                      "robot.joints[2]: unknown value 'd5'; choose from theta1, theta2, theta3, d4"),
    "unknown controller": (BASE.replace('kind = "force"', 'kind = "impedance"'), "controller.kind: unknown value 'impedance'"),
    "unknown component": (BASE.replace('["fx", "fy", "fz"],', '["fx", "fy", "fw"],'),
                          "selection.components[0][2]: unknown value 'fw'"),
    "future schema": (BASE.replace("schema = 1", "schema = 2"), "schema: version 2 is from the future"),
    "duplicate axis value": (BASE.replace("kp = [0.6]", "kp = [0.6, 0.6]"), "axes.kp[1]: duplicate value 0.6 (already at [0])"),
    "collapsed range": (BASE.replace("d4 = [0.08]", "d4 = { start = 0.08, stop = 0.08, num = 4 }"),
                        "axes.d4: duplicate value 0.08: start == stop with num = 4"),
    "absurd num": (BASE.replace("d4 = [0.08]", "d4 = { start = 0.0, stop = 0.1, num = 1000000000000 }"),
                   "axes.d4.num: 1000000000000 values, over the limit of 1000000 per axis"),
    "value out of range": (BASE.replace("d4 = [0.08]", "d4 = [1e300]"), "axes.d4[0]: out of range: |value| must be <= 1e6"),
    "integer past float64": (BASE.replace("d4 = [0.08]", "d4 = [1" + "0" * 400 + "]"), "axes.d4[0]: out of range"),
    "gain too small": (BASE.replace("kp = [0.6]", "kp = [1e-300]"), "axes.kp[0]: out of range: must be >= 1e-12"),
    "name too long": (BASE.replace('name = "paper-mc2e"', 'name = "' + "n" * 10_000 + '"'),
                      "name: too long: 10000 characters, at most 200"),
    "sweep file too large": (BASE + "#" * 1_000_000 + "\n", "sweep file too large"),
    "nested too deeply": (BASE + "x = " + "[" * 5000 + "]" * 5000 + "\n", "malformed TOML: arrays or tables nested too deeply"),
    "too many joints": (BASE.replace('joints = ["theta1", "theta2", "d4"]', 'joints = ["theta1", "theta2", "theta3", "d4", "theta1", "d4"]'),
                        "robot.joints"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_catalogue(tmp_path, capsys, name):
    text, message = CASES[name]
    src = tmp_path / "bad.toml"
    src.write_text(text)
    out = tmp_path / "out.h5"
    assert main(["run", str(src), "-o", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_grid_over_the_size_limit_is_refused_with_the_estimate(tmp_path, capsys, monkeypatch):
    src = tmp_path / "big.toml"
    src.write_text(small_paper(theta1="{ start = -0.6, stop = 0.6, num = 500 }",
                               theta2="{ start = -0.6, stop = 0.6, num = 500 }"))
    monkeypatch.setenv("KDM_SWEEP_MAX_BYTES", "1e6")
    assert main(["run", str(src), "-o", str(tmp_path / "o.h5")]) == 2
    err = capsys.readouterr().err
    assert "the result would take about" in err and "GB" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["big.toml"]


def test_missing_sweep_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "o.h5")]) == 2
    assert "no such file" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", ["info", "atlas"])
def test_non_hdf5_and_foreign_hdf5_refused(tmp_path, capsys, cmd):
    txt = tmp_path / "a.h5"
    txt.write_text("plain text")
    foreign = tmp_path / "b.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(4)
    extra = ["-o", str(tmp_path / "atlas.pdf")] if cmd == "atlas" else []
    assert main([cmd, str(txt), *extra]) == 2
    assert "not an HDF5 file" in capsys.readouterr().err
    assert main([cmd, str(foreign), *extra]) == 2
    assert "not a kdm_sweep result" in capsys.readouterr().err
    assert not (tmp_path / "atlas.pdf").exists()

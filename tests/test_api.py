"""The Python API (SPEC §9): ``kdm_sweep.run`` returns the xarray Dataset of the file the
command line writes; ``kdm_sweep.open`` reads one."""

import numpy as np
import pytest
import xarray as xr

import kdm_sweep
from kdm_sweep.apps.cli import main

from helpers import small_paper

TEXT = small_paper(theta1="[-0.3, 0.4]", theta2="[0.2]", contact="[0.0, 0.35]",
                   omega='{ start = 1e-2, stop = 1e3, num = 16, spacing = "log" }',
                   prop2_plane="false", finder="false", experiments="false")  # keep the frequency curves


@pytest.fixture(scope="module")
def cli_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("api")
    (d / "s.toml").write_text(TEXT)
    assert main(["run", str(d / "s.toml"), "-o", str(d / "cli.h5"), "--quiet"]) == 0
    return d


def _same(a: xr.Dataset, b: xr.Dataset):
    xr.testing.assert_equal(a, b)  # values, dims, coordinates; NaN where the file holds _FillValue
    assert set(a.data_vars) == set(b.data_vars)
    skip = {"created"}
    assert {k: str(v) for k, v in a.attrs.items() if k not in skip} == \
        {k: str(v) for k, v in b.attrs.items() if k not in skip}
    for k in a.variables:
        assert {x: str(y) for x, y in a[k].attrs.items()} == {x: str(y) for x, y in b[k].attrs.items()}, k


def test_run_returns_the_dataset_the_cli_writes(cli_file):
    ds = kdm_sweep.run(TEXT)
    _same(ds, kdm_sweep.open(cli_file / "cli.h5"))
    assert ds["passivity_index"].dims == ("theta1", "theta2", "d4", "kp", "ki", "b", "selection")
    assert ds["stability_class"].attrs["flag_meanings"] == "undefined stable marginal unstable"


def test_run_from_a_path_with_out_writes_the_file(cli_file, tmp_path):
    ds = kdm_sweep.run(cli_file / "s.toml", out=tmp_path / "api.h5")
    assert (tmp_path / "api.h5").exists()
    _same(ds, kdm_sweep.open(cli_file / "cli.h5"))
    _same(kdm_sweep.open(tmp_path / "api.h5"), ds)


def test_masks_are_nan_in_the_dataset():
    ds = kdm_sweep.run(TEXT.replace("d4 = [0.08]", "d4 = [0.0]"))
    pi = ds["passivity_index"].sel(selection="fx,fy,fz")
    assert bool(np.isnan(pi).all())  # Assumption 1 fails with the tip on the fulcrum
    assert not bool(np.isnan(ds["passivity_index"].sel(selection="fx,fy,fz,mx,my,mz")).any())


def test_bad_input_raises_the_key_path_error(tmp_path):
    with pytest.raises(kdm_sweep.ConfigError, match=r"^axes\.ki\[0\]: must be > 0"):
        kdm_sweep.run(TEXT.replace("ki = [1.0]", "ki = [-1.0]"), out=tmp_path / "x.h5")
    assert not (tmp_path / "x.h5").exists()

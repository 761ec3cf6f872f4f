"""Result files (SPEC §8): xarray-readable, named dimensions, fill values, atomic writes."""

import h5py
import jax
import numpy as np
import pytest
import xarray as xr

import kdm_sweep
from kdm_sweep.io.store import FILL_FLOAT, ResultFileError, open_result, read_variable, write_result

from helpers import small_paper


@pytest.fixture(scope="module")
def result_file(tmp_path_factory):
    # d4 = 0 puts the tip on the fulcrum: the force selection violates Assumption 1 there
    text = small_paper(d4="[0.0, 0.08]", theta1="[-0.2, 0.3]", theta2="[0.1, 0.4, -0.5]")
    res = kdm_sweep.run_sweep(kdm_sweep.parse_sweep(text), progress=False)
    path = tmp_path_factory.mktemp("store") / "r.h5"
    write_result(res, path, {"kdm_sweep_version": "test", "sweep": text, "jax_version": jax.__version__,
                             "device": "cpu"})
    return path, res


def test_xarray_opens_with_named_dimensions(result_file):
    path, res = result_file
    ds = xr.open_dataset(path, engine="h5netcdf")
    assert ds["passivity_index"].dims == ("theta1", "theta2", "d4", "kp", "ki", "b", "selection")
    assert ds["stability_class"].dims == ("theta1", "theta2", "d4", "kp", "ki", "b", "selection", "contact", "stiffness")
    assert ds["assumption1"].dims == ("theta1", "theta2", "d4", "selection")
    assert ds["prop2_numeric"].dims == ("theta1", "theta2", "d4", "kp", "ki", "b")
    assert list(ds["selection"].values) == ["fx,fy,fz", "fx,fy,fz,mx,my,mz"]
    np.testing.assert_allclose(ds["d4"].values, [0.0, 0.08])
    assert ds.omega.size == 64
    for k in ("schema_version", "kdm_sweep_version", "sweep", "created", "jax_version", "device"):
        assert k in ds.attrs
    # masked where Assumption 1 fails (d4 = 0, force selection), values elsewhere
    pi = ds["passivity_index"].isel(kp=0, ki=0, b=0)
    assert bool(pi.sel(d4=0.0, selection="fx,fy,fz").isnull().all())
    assert not bool(pi.sel(d4=0.08).isnull().any())
    np.testing.assert_allclose(pi.sel(d4=0.08).values,
                               res.variables["passivity_index"].data[:, :, 1, 0, 0, 0, :], rtol=0, atol=0)
    sc = ds["stability_class"]
    assert sc.attrs["flag_meanings"] == "undefined stable marginal unstable"
    assert int(sc.sel(d4=0.0, selection="fx,fy,fz").max()) == -1
    ds.close()


def test_no_nan_stored_fill_value_instead(result_file):
    path, _ = result_file
    with h5py.File(path, "r") as f:
        for name in ("passivity_index", "passivity_omega", "spectral_abscissa"):
            raw = f[name][()]
            assert np.all(np.isfinite(raw)), name
            assert f[name].attrs["_FillValue"] == FILL_FLOAT
            assert np.any(raw == FILL_FLOAT)
        data, mask, dims = read_variable(f, "passivity_index")
        assert dims[-1] == "selection" and mask.sum() == np.sum(data == FILL_FLOAT)


def test_foreign_and_non_hdf5_files_are_refused(tmp_path):
    txt = tmp_path / "x.h5"
    txt.write_text("not hdf5")
    with pytest.raises(ResultFileError, match="not an HDF5 file"):
        open_result(txt)
    foreign = tmp_path / "f.h5"
    with h5py.File(foreign, "w") as f:
        f["a"] = np.arange(3)
    with pytest.raises(ResultFileError, match="not a kdm_sweep result"):
        open_result(foreign)


def test_write_is_atomic_on_failure(tmp_path, result_file):
    _, res = result_file
    bad = kdm_sweep.Result(dict(res.coords), dict(res.variables), dict(res.attrs))
    v = bad.variables["passivity_index"]
    data = v.data.copy()
    data[~v.mask] = np.nan  # a NaN at a defined point must never be stored
    bad.variables["passivity_index"] = type(v)(v.dims, data, v.attrs, v.mask)
    out = tmp_path / "out.h5"
    with pytest.raises(FloatingPointError):
        write_result(bad, out, {"kdm_sweep_version": "t"})
    assert list(tmp_path.iterdir()) == []


def test_non_finite_is_refused_before_anything_touches_the_disk(tmp_path, result_file):
    """The check runs before the file is built: not even a temporary appears, and the
    message names the variable, the count and the first point."""
    from kdm_sweep.io.store import NonFiniteError

    _, res = result_file
    v = res.variables["spectral_abscissa"]
    data = v.data.copy()
    first = tuple(i[0] for i in np.nonzero(~v.mask))
    data[first] = np.inf
    bad = kdm_sweep.Result(dict(res.coords), {**res.variables, "spectral_abscissa": type(v)(v.dims, data, v.attrs, v.mask)},
                           dict(res.attrs))
    with pytest.raises(NonFiniteError, match=r"spectral_abscissa: not finite at 1 of \d+ points .*first at theta1=-0.2"):
        write_result(bad, tmp_path / "out.h5", {"kdm_sweep_version": "t"})
    assert list(tmp_path.iterdir()) == []


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, result_file, monkeypatch):
    """A full disk while the result is written (here: at its fsync) raises the OSError with
    the temporary's path; the temporary is gone and a previous result is untouched, so
    h5py never opens a file that failed to write."""
    import errno
    import os

    path, res = result_file
    out = tmp_path / "out.h5"
    out.write_bytes(path.read_bytes())
    before = out.read_bytes()
    real = os.fsync

    def fsync(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(OSError, match="No space left on device") as e:
        write_result(res, out, {"kdm_sweep_version": "t"})
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(out)
    monkeypatch.setattr(os, "fsync", real)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.h5"] and out.read_bytes() == before


def test_hdf5_signature_is_found_where_hdf5_puts_it(tmp_path):
    from kdm_sweep.io.store import is_hdf5_file

    for ub in (0, 512, 4096):
        p = tmp_path / f"u{ub}.bin"
        kw = {"userblock_size": ub} if ub else {}
        with h5py.File(p, "w", **kw) as f:
            f["x"] = np.arange(2)
        assert is_hdf5_file(p) and h5py.is_hdf5(p)
    text = tmp_path / "t.pdf"
    text.write_bytes(b"%PDF-1.4\n" + b"\x89HDF" * 10)
    assert not is_hdf5_file(text) and not is_hdf5_file(tmp_path / "missing") and not is_hdf5_file(tmp_path)

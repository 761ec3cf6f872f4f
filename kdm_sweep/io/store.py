"""Result files (SPEC §8): HDF5 with dimension scales, readable by
``xarray.open_dataset(path, engine="h5netcdf")``.

Undefined values (Assumption 1 fails) are written as the CF ``_FillValue``, never
as NaN. The file is written under a temporary name and renamed into place only
when complete, so the output name never holds a half-written file.
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path

import h5py
import numpy as np

from .result import Result

SCHEMA_VERSION = 1
FILL_FLOAT = 9.969209968386869e36  # netCDF default fill for double
FILL_INT8 = np.int8(-127)
STR = h5py.string_dtype("utf-8")


class ResultFileError(ValueError):
    """The file is not a kdm_sweep result file."""


def _fill_for(dtype):
    return np.float64(FILL_FLOAT) if np.issubdtype(dtype, np.floating) else FILL_INT8


def write_result(result: Result, path, provenance: dict) -> Path:
    """Write ``result`` atomically to ``path`` (``path.tmp`` then rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            for k, v in {**result.attrs, **provenance}.items():
                f.attrs[k] = v
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["created"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
            scales = {}
            for name, (values, attrs) in result.coords.items():
                if values.dtype == object:
                    d = f.create_dataset(name, data=np.array(values, dtype=STR), dtype=STR)
                else:
                    d = f.create_dataset(name, data=values)
                for k, v in attrs.items():
                    d.attrs[k] = v
                d.make_scale(name)
                scales[name] = d
            for name, var in result.variables.items():
                data = np.asarray(var.data)
                if np.issubdtype(data.dtype, np.floating) and not np.all(np.isfinite(data[~var.mask] if var.mask is not None else data)):
                    raise FloatingPointError(f"{name}: non-finite value at a defined point")
                kw = {}
                if var.mask is not None:
                    fill = _fill_for(data.dtype)
                    data = np.where(var.mask, fill, data).astype(data.dtype)
                    kw["fillvalue"] = fill
                d = f.create_dataset(name, data=data, compression="gzip", compression_opts=4, **kw)
                if var.mask is not None:
                    d.attrs["_FillValue"] = np.array(kw["fillvalue"], dtype=data.dtype)
                for k, v in var.attrs.items():
                    d.attrs[k] = v
                for i, dim in enumerate(var.dims):
                    d.dims[i].attach_scale(scales[dim])
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def open_result(path) -> h5py.File:
    """Open a result file read-only; raise :class:`ResultFileError` if it is not one."""
    path = Path(path)
    if not path.exists():
        raise ResultFileError(f"{path}: no such file")
    if not h5py.is_hdf5(path):
        raise ResultFileError(f"{path}: not an HDF5 file")
    f = h5py.File(path, "r")
    if "schema_version" not in f.attrs or "kdm_sweep_version" not in f.attrs:
        f.close()
        raise ResultFileError(f"{path}: an HDF5 file, but not a kdm_sweep result (no schema_version)")
    return f


def read_variable(f: h5py.File, name: str):
    """``(data, mask, dims)``: data as numpy, mask True where the fill value stands."""
    d = f[name]
    data = d[()]
    fill = d.attrs.get("_FillValue")
    mask = np.zeros(data.shape, bool) if fill is None else (data == fill)
    dims = tuple(d.dims[i][0].name.lstrip("/") for i in range(d.ndim))
    return data, mask, dims


def read_coord(f: h5py.File, name: str):
    d = f[name][()]
    if d.dtype.kind in "OS":
        return np.array([x.decode() if isinstance(x, bytes) else x for x in d], dtype=object)
    return d

"""Result files (SPEC §8): HDF5 with dimension scales, readable by
``xarray.open_dataset(path, engine="h5netcdf")``.

Undefined values (Assumption 1 fails) are written as the CF ``_FillValue``, never
as NaN. The file is built in memory, written under a temporary name in the same
folder, fsynced and renamed into place only when complete, so the output name never
holds a half-written file and HDF5 never sees a failed write.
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


class NonFiniteError(FloatingPointError):
    """A stored variable is NaN or infinite at a point where it is defined: nothing is
    written (:func:`check_finite`)."""


HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


def is_hdf5_file(path) -> bool:
    """Whether ``path`` is an HDF5 file: its signature at offset 0, 512, 1024, 2048, …
    (a user block shifts it; HDF5 spec, "Format Signature"). False for what cannot be read."""
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            off = 0
            while off + len(HDF5_SIGNATURE) <= size:
                fh.seek(off)
                if fh.read(len(HDF5_SIGNATURE)) == HDF5_SIGNATURE:
                    return True
                off = 512 if off == 0 else 2 * off
    except OSError:
        return False
    return False


def check_finite(result: Result):
    """Raise :class:`NonFiniteError` (one line: the variable, how many points, the first
    point's coordinates) if a floating variable is not finite where it is defined."""
    for name, var in result.variables.items():
        data = np.asarray(var.data)
        if not np.issubdtype(data.dtype, np.floating):
            continue
        bad = ~np.isfinite(data)
        if var.mask is not None:
            bad &= ~np.asarray(var.mask, bool)
        if not bad.any():
            continue
        first = np.unravel_index(int(np.flatnonzero(bad)[0]), data.shape)
        where = []
        for dim, i in zip(var.dims, first):
            values = result.coords.get(dim, (None,))[0]
            where.append(f"{dim}={values[i]:.6g}" if values is not None and values.dtype != object
                         else f"{dim}={values[i] if values is not None else i}")
        raise NonFiniteError(f"{name}: not finite at {int(bad.sum())} of {bad.size} points where it is defined "
                             f"(first at {', '.join(where)})")


def result_image(result: Result, provenance: dict) -> bytes:
    """The bytes of the result file, built in memory (HDF5's ``core`` driver, no backing
    store): HDF5 itself never writes to the disk, so a disk fault while the file is being
    written is a plain :class:`OSError` of Python's own I/O, never an HDF5 error."""
    check_finite(result)
    f = h5py.File(f"kdm_sweep-result-{os.getpid()}.h5", "w", driver="core", backing_store=False,
                  track_order=True)
    try:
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
        f.flush()
        return f.id.get_file_image()
    finally:
        f.close()


def write_bytes_atomic(path, data) -> Path:
    """``data`` to ``path``: written to ``path.tmpPID`` in the same folder, flushed,
    fsynced and closed, then renamed over ``path``. On any failure (``ENOSPC``, an
    interrupt) the temporary is removed and the error raised; ``path`` is untouched."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            view = memoryview(data)
            for s in range(0, len(view), 1 << 24):
                fh.write(view[s:s + (1 << 24)])
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and e.filename is None and e.errno:  # a write(): name the file
            raise OSError(e.errno, e.strerror or os.strerror(e.errno), str(path)) from e
        raise
    try:  # the rename itself, durably (best effort: not every file system allows it)
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass
    return path


def write_result(result: Result, path, provenance: dict) -> Path:
    """Write ``result`` atomically to ``path``: the file is built in memory
    (:func:`result_image`), written under ``path.tmpPID`` and renamed
    (:func:`write_bytes_atomic`). A variable that is not finite where it is defined
    raises :class:`NonFiniteError` before anything is written; a disk fault raises the
    :class:`OSError` with the temporary removed."""
    return write_bytes_atomic(path, result_image(result, provenance))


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

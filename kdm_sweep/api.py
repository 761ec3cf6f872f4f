"""The Python entry points (SPEC §9): ``kdm_sweep.run`` and ``kdm_sweep.open``.

``run`` computes a sweep exactly as ``kdm-sweep run`` does (the same stages, the same
atlas extras, the same file format) and returns it as an :class:`xarray.Dataset`:
the result is written as a result file (``out``, or a temporary one) and opened with
xarray's ``h5netcdf`` engine, so the Dataset has the file's variables, coordinates,
attributes and masks (the ``_FillValue`` points read as NaN) — the same Dataset as
``kdm_sweep.open(out)`` of the file the command line writes.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

__all__ = ["run", "open", "compute", "provenance"]


def provenance(cfg) -> dict:
    """Root attributes that say what computed a result (SPEC §8)."""
    import jax

    from . import __version__

    dev = jax.devices()[0]
    return {"kdm_sweep_version": __version__, "sweep": cfg.text, "jax_version": jax.__version__,
            "device": f"{dev.platform}:{getattr(dev, 'device_kind', dev.platform)}"}


def compute(cfg, *, progress=None, store=None, executor=None):
    """The :class:`~kdm_sweep.io.result.Result` of a validated sweep, with the atlas extras
    its ``[atlas]`` table asks for (what ``kdm-sweep run`` writes)."""
    from .engine.sweep import run_sweep

    res = run_sweep(cfg, progress=progress, store=store, executor=executor)
    if any(v for _, v in cfg.atlas):
        from .apps.extras import add_extras

        add_extras(cfg, res, dict(cfg.atlas))
    return res


def _config(sweep):
    from .io.config import load_sweep, parse_sweep

    if isinstance(sweep, Path) or (isinstance(sweep, str) and "\n" not in sweep and sweep.endswith(".toml")):
        return load_sweep(sweep)
    return parse_sweep(str(sweep))


def run(sweep, out=None, *, progress: bool = False):
    """Run a sweep and return its result as an :class:`xarray.Dataset`.

    ``sweep``: a path to a sweep file (``.toml``) or the TOML text itself. ``out``: also
    write the result file there (as ``kdm-sweep run -o OUT --force``). Bad input raises
    :class:`kdm_sweep.ConfigError` naming the key path; nothing is written then.
    """
    from . import runtime
    from .io.store import write_result

    cfg = _config(sweep)
    runtime.ensure()
    res = compute(cfg, progress=progress)
    if out is not None:
        path = write_result(res, out, provenance(cfg))
        return open(path)
    with tempfile.TemporaryDirectory(prefix="kdm_sweep_") as d:
        return open(write_result(res, Path(d) / "result.h5", provenance(cfg)))


def open(path):  # noqa: A001 - the public name of SPEC §9
    """A result file (SPEC §8) as an :class:`xarray.Dataset`, loaded into memory."""
    import xarray as xr

    from .io.store import open_result

    open_result(path).close()  # ResultFileError for a file that is not a result
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        return ds.load()

"""Process-wide set-up of JAX for kdm_sweep, done explicitly (SPEC §9).

``import kdm_sweep`` changes nothing in the process. :func:`configure` does, once:

- ``jax_enable_x64`` (SPEC §1: the identity selection sits on the passivity boundary,
  index ≈ −1e-16, which float32 misjudges);
- one XLA host device per core (``jax_num_cpu_devices``): XLA:CPU runs a fused loop or
  a while-loop body of a small batch on one thread, so the engine shards the point axis
  of its LAPACK-free stages over the devices (docs/notes.md, "Performance choices");
- the XLA:CPU work-around ``--xla_cpu_enable_concurrency_optimized_scheduler=false``
  appended to ``XLA_FLAGS`` (jaxlib 0.10 can deadlock when several batched LAPACK
  calls run side by side; docs/notes.md, "XLA CPU work-around");
- JAX's persistent compilation cache, so that a second run skips XLA compilation.

The device count and the XLA flag are read when JAX initialises its backends (the first
computation), so they can be set only before that. An explicit :func:`configure` call
that cannot take effect raises :class:`RuntimeConfigError` with one line saying what to
do. The library's entry points (:func:`kdm_sweep.run`, :func:`kdm_sweep.run_sweep`, the
command line, ``validate``, ``bench``, the Dask worker set-up) call :func:`ensure`,
which configures with the defaults unless that was done already; if JAX is already
running it keeps the devices it has (results do not depend on the device count) and
turns float64 on.
"""

from __future__ import annotations

import os
import re
import sys
from dataclasses import dataclass

__all__ = ["configure", "ensure", "settings", "RuntimeConfigError", "XLA_WORKAROUND", "cache_location"]

XLA_WORKAROUND = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
_FLAG_NAME = "xla_cpu_enable_concurrency_optimized_scheduler"


class RuntimeConfigError(RuntimeError):
    """:func:`configure` asked for what an already initialised JAX cannot give."""


@dataclass(frozen=True)
class Settings:
    """What :func:`configure` set (``cpu_devices``: the local device count JAX runs with)."""

    x64: bool
    cpu_devices: int
    xla_workaround: bool
    cache: str | None


_SETTINGS: Settings | None = None


def settings() -> Settings | None:
    """The settings of the last :func:`configure` call (None before one)."""
    return _SETTINGS


def _ncpu() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def _backends_initialized() -> bool:
    if "jax" not in sys.modules:
        return False
    from jax._src import xla_bridge

    return xla_bridge.backends_are_initialized()


def cache_location(cache="default") -> str | None:
    """Where the compilation cache lives: ``cache`` if a path, else ``$KDM_SWEEP_CACHE``,
    else ``$XDG_CACHE_HOME/kdm_sweep/jax`` (``~/.cache``); None (``"off"``/``None``) disables it."""
    if cache is None or cache is False:
        return None
    if cache == "default":
        cache = os.environ.get("KDM_SWEEP_CACHE") or ""
        if cache == "off":
            return None
        if not cache:
            base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
            cache = os.path.join(base, "kdm_sweep", "jax")
    return str(cache) if cache != "off" else None


def configure(*, x64: bool = True, cpu_devices: int | str = "auto", xla_workaround: bool = True,
              cache: str | None = "default", strict: bool = True) -> Settings:
    """Set up JAX for kdm_sweep (see the module docstring); returns the :class:`Settings`.

    ``cpu_devices``: the number of XLA host devices, or ``"auto"``: ``$KDM_SWEEP_CPU_DEVICES``,
    else one per core (an explicit ``--xla_force_host_platform_device_count`` in
    ``XLA_FLAGS`` wins). ``cache``: a directory, ``"default"`` or None (no cache).
    ``strict``: raise :class:`RuntimeConfigError` if JAX's backends are already
    initialised with another device count or without the XLA flag; with False, keep
    what is there (what :func:`ensure` does).
    """
    global _SETTINGS
    flags = os.environ.get("XLA_FLAGS", "")
    forced = "xla_force_host_platform_device_count" in flags
    explicit_devices = cpu_devices != "auto"
    if cpu_devices == "auto":
        env = os.environ.get("KDM_SWEEP_CPU_DEVICES", "").strip()
        if env:
            try:
                cpu_devices = int(env)
            except ValueError:
                cpu_devices = 0
            if cpu_devices < 1:
                raise RuntimeConfigError(f"KDM_SWEEP_CPU_DEVICES: must be a positive integer, got {env!r}")
        else:
            cpu_devices = _ncpu()
    if isinstance(cpu_devices, bool) or not isinstance(cpu_devices, int) or cpu_devices < 1:
        raise RuntimeConfigError(f"kdm_sweep.configure: cpu_devices must be a positive integer or 'auto', "
                                 f"got {cpu_devices!r}")
    if not _backends_initialized():
        if xla_workaround and _FLAG_NAME not in flags:
            os.environ["XLA_FLAGS"] = (flags + " " + XLA_WORKAROUND).strip()
        import jax

        if not forced:
            jax.config.update("jax_num_cpu_devices", cpu_devices)
    else:
        import jax

        have = jax.local_device_count()
        cpu = jax.default_backend() == "cpu"
        if strict and cpu and explicit_devices and have != cpu_devices:
            raise RuntimeConfigError(
                f"kdm_sweep.configure: JAX is already running with {have} CPU device(s), not {cpu_devices}; "
                "call kdm_sweep.configure() before the first JAX computation, or pass cpu_devices='auto'")
        if strict and xla_workaround and _FLAG_NAME not in flags:
            raise RuntimeConfigError(
                "kdm_sweep.configure: JAX is already running without the XLA:CPU work-around flag; call "
                "kdm_sweep.configure() before the first JAX computation, or pass xla_workaround=False")
        xla_workaround = _FLAG_NAME in flags
    jax.config.update("jax_enable_x64", bool(x64))
    loc = cache_location(cache)
    if loc is not None:
        try:
            os.makedirs(loc, exist_ok=True)
        except OSError:
            loc = None
    if loc is not None:
        jax.config.update("jax_compilation_cache_dir", loc)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    if _backends_initialized():
        cpu_devices = jax.local_device_count()
    elif forced:
        cpu_devices = int(re.search(r"xla_force_host_platform_device_count=(\d+)", flags).group(1))
    _SETTINGS = Settings(bool(x64), cpu_devices, bool(xla_workaround), loc)
    return _SETTINGS


def ensure() -> Settings:
    """:func:`configure` with the defaults unless it was called already (entry points).
    An earlier ``configure(x64=False)`` is respected."""
    if _SETTINGS is not None:
        return _SETTINGS
    return configure(strict=False)

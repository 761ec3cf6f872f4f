"""kdm_sweep: passivity and stability maps of force-controlled kinematically
defective manipulators (Zemiti et al., IEEE TCST 18(2), 2010).

Importing the package enables float64 in JAX (SPEC §1): the identity selection
sits exactly on the passivity boundary and float32 misjudges it.
"""

import os as _os

# XLA:CPU in jaxlib 0.10 sporadically never completes a jitted vmap that runs several
# batched LAPACK calls side by side (all pool workers idle, the caller waiting forever);
# the concurrency-optimised scheduler is what exposes it. See docs/notes.md.
_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
if "xla_cpu_enable_concurrency_optimized_scheduler" not in _os.environ.get("XLA_FLAGS", ""):
    _os.environ["XLA_FLAGS"] = (_os.environ.get("XLA_FLAGS", "") + " " + _FLAG).strip()

# XLA:CPU runs a fused loop or a while-loop body (the Laguerre/Newton iterations of
# kdm_sweep.spectral) on one thread per device, so the host is split into one XLA device
# per core and the sweep shards the point axis of its LAPACK-free stages over them
# (kdm_sweep.sweep.Plan.lapack_free; stages with LAPACK calls run on one device: jaxlib
# 0.10's batched LAPACK kernels deadlocked when several ran side by side, docs/notes.md).
# KDM_SWEEP_CPU_DEVICES=N overrides the count; an explicit
# --xla_force_host_platform_device_count in XLA_FLAGS wins over both.
if "xla_force_host_platform_device_count" not in _os.environ.get("XLA_FLAGS", ""):
    try:
        _ncpu = len(_os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        _ncpu = _os.cpu_count() or 1
    _ndev = int(_os.environ.get("KDM_SWEEP_CPU_DEVICES", _ncpu))
    if _ndev > 1:
        _os.environ["XLA_FLAGS"] = (_os.environ["XLA_FLAGS"] + f" --xla_force_host_platform_device_count={_ndev}").strip()

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from . import admittance, closed_loop, conditions, kinematics, passivity, robots  # noqa: E402
from .config import ConfigError, SweepConfig, load_sweep, parse_sweep  # noqa: E402
from .robots import MC2E, OneDof, Serial  # noqa: E402
from .sweep import Result, run_sweep  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "ConfigError", "MC2E", "OneDof", "Result", "Serial", "SweepConfig", "admittance",
    "closed_loop", "conditions", "kinematics", "load_sweep", "parse_sweep", "passivity",
    "robots", "run_sweep", "__version__",
]

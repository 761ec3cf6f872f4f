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

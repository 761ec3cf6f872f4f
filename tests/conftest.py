import os
import tempfile

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_enable_concurrency_optimized_scheduler=false")
# One fresh persistent compilation cache per test session, shared by the CLI subprocesses
# and Dask workers the tests start (a clean CI machine starts with an empty one too).
os.environ.setdefault("KDM_SWEEP_CACHE", tempfile.mkdtemp(prefix="kdm_sweep_test_cache_"))

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import kdm_sweep  # noqa: E402,F401  (same runtime settings as the package)

from kdm_sweep.cli import enable_compilation_cache  # noqa: E402

enable_compilation_cache()  # in-process sweeps share it too

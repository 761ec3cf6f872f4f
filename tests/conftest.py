import os
import sys
import tempfile
from pathlib import Path

# One fresh persistent compilation cache per test session, shared by the CLI subprocesses
# and Dask workers the tests start (a clean CI machine starts with an empty one too).
os.environ.setdefault("KDM_SWEEP_CACHE", tempfile.mkdtemp(prefix="kdm_sweep_test_cache_"))
sys.path.insert(0, str(Path(__file__).parent))  # tests/helpers.py

import kdm_sweep  # noqa: E402

kdm_sweep.configure()  # x64, one host device per core, the XLA work-around, the cache: as the CLI does

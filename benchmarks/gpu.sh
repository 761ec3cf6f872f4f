#!/usr/bin/env bash
# W1/W2 (SPEC §10) on a CUDA machine, in under 10 minutes.
#   bash benchmarks/gpu.sh            # creates .gpu-venv with `pip install ".[cuda]"`
#   KDM_VENV=/path/to/venv bash benchmarks/gpu.sh   # an environment prepared beforehand
# Writes bench_gpu.json and bench_gpu.txt to $OUT (default reports/).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-reports}"
mkdir -p "$out"
if [[ -n "${KDM_VENV:-}" ]]; then
    . "$KDM_VENV/bin/activate"
else
    python3 -m venv .gpu-venv
    . .gpu-venv/bin/activate
    pip install -q ".[cuda]"
fi
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$out/gpu.txt"
python -c "import jax; print(jax.devices())" | tee -a "$out/gpu.txt"
# The full-size bench: ~1-2 min of kernels; python-control and NumPy peers run on the host.
timeout 480 kdm-sweep bench --json > "$out/bench_gpu.json"
python - "$out/bench_gpu.json" > "$out/bench_gpu.txt" <<'PY'
import json, sys
from kdm_sweep.bench import format_bench
print(format_bench(json.load(open(sys.argv[1]))))
PY
cat "$out/bench_gpu.txt"

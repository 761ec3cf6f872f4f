#!/usr/bin/env bash
# SPEC §10 on a CUDA machine, each part in under 10 minutes (one device call each):
#   bash benchmarks/gpu.sh bench   # W1, W1 exact, W2, W3 (n = 4), n = 5 youBot, start-up: ~3-5 min
#   bash benchmarks/gpu.sh e2e     # end to end: kdm-sweep run on w1_x16, w2_x16, w3_x8, youbot_n5
#                                  # against the NumPy peer processes, run side by side (--parallel-peers,
#                                  # one thread each, on the host's cores): ~5-8 min
#   bash benchmarks/gpu.sh all     # both (over 10 minutes: not for one device call)
# Environment: KDM_VENV=/path/to/venv (prepared beforehand; the device machines reach no
# network), else .gpu-venv is created with `pip install ".[cuda]"` (needs the network).
# Writes bench_gpu.{json,txt} and e2e_gpu.{json,txt} to $OUT (default reports/).
set -euo pipefail
cd "$(dirname "$0")/.."
part="${1:-bench}"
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
fmt() {  # JSON -> the bench's text
    python - "$1" <<'PY'
import json, sys
from kdm_sweep.apps.bench import format_bench
print(format_bench(json.load(open(sys.argv[1]))))
PY
}
if [[ "$part" == bench || "$part" == all ]]; then
    # Kernels on the GPU; the NumPy and python-control peers on the host, in the same process.
    timeout 540 kdm-sweep bench --json > "$out/bench_gpu.json"
    fmt "$out/bench_gpu.json" > "$out/bench_gpu.txt"
    cat "$out/bench_gpu.txt"
fi
if [[ "$part" == e2e || "$part" == all ]]; then
    # kdm-sweep run twice per sweep (the first compiles), then the four NumPy peers side by side.
    timeout 560 kdm-sweep bench --only e2e --parallel-peers --e2e-reps 2 --json > "$out/e2e_gpu.json"
    fmt "$out/e2e_gpu.json" > "$out/e2e_gpu.txt"
    cat "$out/e2e_gpu.txt"
fi

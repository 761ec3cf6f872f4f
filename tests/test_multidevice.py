"""Several devices in one host: the point axis is sharded with ``shard_map``; two forced
host CPU devices give the one-device numbers."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from helpers import ROOT, small_paper


@pytest.mark.slow  # ~50 s; tests/test_distributed.py compares 1-device workers with a 2-device client in CI
def test_two_host_devices_match_one(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(small_paper(theta1="[-0.3, 0.2, 0.5]", theta2="[0.1, -0.4]").replace(
        "[frequency]", "[run]\nchunk_size = 7\n\n[frequency]"))
    script = textwrap.dedent(f"""
        import sys, numpy as np, jax, kdm_sweep
        cfg = kdm_sweep.load_sweep({str(sweep)!r})
        res = kdm_sweep.run_sweep(cfg, progress=False)
        np.savez(sys.argv[1], ndev=jax.local_device_count(),
                 **{{k: v.data for k, v in res.variables.items()}})
    """)
    outs = {}
    for ndev in (1, 2):
        env = dict(os.environ)
        # one device: KDM_SWEEP_CPU_DEVICES=1 (import kdm_sweep otherwise takes one per core)
        env["XLA_FLAGS"] = "--xla_cpu_enable_concurrency_optimized_scheduler=false"
        env["KDM_SWEEP_CPU_DEVICES"] = str(ndev)
        out = tmp_path / f"r{ndev}.npz"
        subprocess.run([sys.executable, "-c", script, str(out)], check=True, env=env, cwd=ROOT)
        outs[ndev] = dict(np.load(out))
    assert int(outs[1]["ndev"]) == 1 and int(outs[2]["ndev"]) == 2
    for k in outs[1]:
        if k == "ndev":
            continue
        np.testing.assert_allclose(outs[2][k], outs[1][k], rtol=1e-12, atol=1e-14, err_msg=k)
    np.testing.assert_array_equal(outs[2]["stability_class"], outs[1]["stability_class"])

"""Explicit runtime set-up (SPEC §9): ``import kdm_sweep`` changes no process state,
``kdm_sweep.configure`` does, and reading or drawing a result never imports JAX."""

import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from helpers import ROOT


def _python(code, **env_extra):
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "KDM_SWEEP_CPU_DEVICES")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_changes_no_process_state():
    out = _python("""
        import os, sys
        import kdm_sweep, kdm_sweep.controllers, kdm_sweep.robots, kdm_sweep.engine.plan, kdm_sweep.apps.cli
        import kdm_sweep.atlas, kdm_sweep.apps.validate, kdm_sweep.apps.bench
        import jax
        print(os.environ.get("XLA_FLAGS"), jax.config.jax_enable_x64, jax.config.jax_num_cpu_devices,
              jax.config.jax_compilation_cache_dir)
    """)
    assert out == "None False -1 None"


def test_configure_sets_up_jax_and_refuses_what_it_cannot_change():
    out = _python("""
        import os
        import kdm_sweep, jax, jax.numpy as jnp
        s = kdm_sweep.configure(cpu_devices=2, cache=None)
        print(s.cpu_devices, jax.local_device_count(), jax.config.jax_enable_x64, jnp.ones(1).dtype,
              "concurrency_optimized_scheduler=false" in os.environ["XLA_FLAGS"])
        try:
            kdm_sweep.configure(cpu_devices=3, cache=None)
        except kdm_sweep.RuntimeConfigError as e:
            print("refused:", str(e).splitlines()[0][:60])
        print(kdm_sweep.configure(cache=None).cpu_devices)  # auto: keeps what is running
    """, KDM_SWEEP_CPU_DEVICES="1")
    lines = out.splitlines()
    assert lines[0] == "2 2 True float64 True"
    assert lines[1].startswith("refused: kdm_sweep.configure: JAX is already running with 2 CPU")
    assert lines[2] == "2"


def test_entry_points_configure_an_already_running_jax():
    """A notebook that used JAX first (one device, float32) can still run a sweep: the
    entry point keeps the devices and turns float64 on."""
    out = _python("""
        import jax, jax.numpy as jnp
        jnp.ones(3).sum().block_until_ready()  # JAX initialised, float32
        import kdm_sweep
        from helpers import small_paper
        res = kdm_sweep.run_sweep(kdm_sweep.parse_sweep(small_paper(theta1="[0.1]", theta2="[0.2]")), progress=False)
        print(jax.local_device_count(), jax.config.jax_enable_x64, res.variables["passivity_index"].data.dtype)
    """, PYTHONPATH=str(ROOT / "tests"), KDM_SWEEP_CACHE=os.environ.get("KDM_SWEEP_CACHE", "off"))
    assert out.splitlines()[-1] == "1 True float64"


def _tiny_result(path):
    from kdm_sweep.io.result import Result, Variable
    from kdm_sweep.io.store import write_result

    coords = {"theta": (np.array([0.0, 0.5]), {"units": "rad", "kind": "joint"}),
              "selection": (np.array(["fx", "fx,fy,fz,mx,my,mz"], dtype=object), {"kind": "selection"})}
    var = Variable(("theta", "selection"), np.array([[-0.5, 0.0], [-0.4, 1e-16]]), {"long_name": "nu"})
    write_result(Result(coords, {"passivity_index": var}, {"name": "tiny", "joints": "theta"}), path,
                 {"kdm_sweep_version": "0.1.0", "sweep": "", "jax_version": "-", "device": "cpu"})


@pytest.mark.parametrize("argv", [["--help"], ["info", "{h5}"], ["atlas", "{h5}", "-o", "{pdf}"]])
def test_help_info_and_atlas_import_no_jax(tmp_path, argv):
    h5, pdf = tmp_path / "r.h5", tmp_path / "a.pdf"
    _tiny_result(h5)
    argv = [a.format(h5=h5, pdf=pdf) for a in argv]
    out = _python(f"""
        import sys
        from kdm_sweep.apps.cli import main
        try:
            rc = main({argv!r})
        except SystemExit as e:
            rc = e.code
        print("RESULT", rc, "jax" in sys.modules)
    """)
    assert out.splitlines()[-1] == "RESULT 0 False"
    if argv[0] == "atlas":
        assert pdf.exists()

"""Crash safety and resume: SIGKILL at random moments never corrupts the output, and
``--resume`` reproduces the uninterrupted numbers bitwise."""

import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from kdm_sweep.engine.checkpoint import RunLock
from kdm_sweep.apps.cli import main

from helpers import small_paper

KILLS = 10


def _cmd(sweep, out, *extra):
    return [sys.executable, "-m", "kdm_sweep", "run", str(sweep), "-o", str(out), "--quiet", *extra]


def _arrays(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in f if k not in ()}


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    d = tmp_path_factory.mktemp("ckpt")
    sweep = d / "s.toml"
    text = small_paper(theta1="{ start = -0.6, stop = 0.6, num = 12 }", theta2="{ start = -0.6, stop = 0.6, num = 12 }")
    for extra in ("frequency_plots", "prop2_plane", "finder", "experiments"):  # chunks only: no atlas extras
        text = text.replace(f"{extra} = true", f"{extra} = false")
    sweep.write_text(text.replace("[frequency]", "[run]\nchunk_size = 8\n\n[frequency]"))
    env = dict(os.environ, KDM_SWEEP_CACHE=str(d / "cache"))
    ref = d / "ref.h5"
    subprocess.run(_cmd(sweep, ref), check=True, env=env, capture_output=True)  # fills the compile cache
    t0 = time.perf_counter()
    subprocess.run(_cmd(sweep, ref, "--force"), check=True, env=env, capture_output=True)
    return d, sweep, env, ref, time.perf_counter() - t0  # a warm run's wall time


def test_sigkill_at_random_moments_then_resume_is_bitwise_identical(setup):
    d, sweep, env, ref, t_ref = setup
    out = d / "killed.h5"
    expected = _arrays(ref)
    rng = np.random.default_rng(1234)
    kills = completed = 0
    while kills < KILLS:
        p = subprocess.Popen(_cmd(sweep, out, "--resume"), env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        time.sleep(float(rng.uniform(0.2, t_ref)))
        p.send_signal(signal.SIGKILL)
        p.wait()
        kills += 1
        # never a half-written file under the output name: absent, or whole and exact
        if out.exists():
            got = _arrays(out)
            assert got.keys() == expected.keys()
            assert all(np.array_equal(got[k], expected[k]) for k in got)
            completed += 1
            out.unlink()
    r = subprocess.run(_cmd(sweep, out, "--resume"), env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    got = _arrays(out)
    assert got.keys() == expected.keys()
    for k in expected:
        assert got[k].dtype == expected[k].dtype and np.array_equal(got[k], expected[k]), k
    assert not (d / "killed.h5.parts").exists()
    assert kills == KILLS


def test_partial_run_needs_resume_or_force(setup, capsys):
    d, sweep, env, ref, _ = setup
    out = d / "p.h5"
    (d / "p.h5.parts").mkdir()
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 2
    assert "--resume" in capsys.readouterr().err
    assert not out.exists()


def test_resume_refuses_a_different_sweep(setup, capsys):
    d, sweep, env, ref, _ = setup
    out = d / "q.h5"
    parts = d / "q.h5.parts"
    parts.mkdir()
    (parts / "manifest.json").write_text('{"sweep_sha256": "0", "chunk_size": 8}')
    assert main(["run", str(sweep), "-o", str(out), "--quiet", "--resume"]) == 2
    assert "different sweep" in capsys.readouterr().err


def test_second_run_refused_while_locked(setup, capsys):
    d, sweep, env, ref, _ = setup
    out = d / "locked.h5"
    with RunLock(out):
        assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 2
    assert f"another run, pid {os.getpid()}, holds {out}.lock" in capsys.readouterr().err
    assert not out.exists() and not (d / "locked.h5.lock").exists()


def test_second_run_names_the_live_run_not_its_partial_results(setup):
    """Issue 24: while the first run is alive its chunk folder exists; a second run without
    flags is told that run holds the lock (its pid), not to pass --resume."""
    d, sweep, env, ref, _ = setup
    out = d / "live.h5"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys; from pathlib import Path; from kdm_sweep.engine.checkpoint import RunLock\n"
         f"with RunLock(Path({str(out)!r})):\n    print('locked', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        (d / "live.h5.parts").mkdir()
        r = subprocess.run(_cmd(sweep, out), env=env, capture_output=True, text=True, timeout=300)
        assert r.returncode == 2
        err = r.stderr.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        assert f"another run, pid {holder.pid}, holds {out}.lock" in err and "interrupted" not in err
        assert (d / "live.h5.lock").exists() and (d / "live.h5.parts").is_dir() and not out.exists()
    finally:
        holder.communicate("", timeout=60)
    assert not (d / "live.h5.lock").exists()


def test_lock_taken_over_from_a_killed_run(setup):
    """A lock file left by a SIGKILLed run (no live holder) does not block the next one."""
    d, sweep, env, ref, _ = setup
    out = d / "stale.h5"
    (d / "stale.h5.lock").write_text("999999")
    with RunLock(out) as lock:
        assert lock.path.read_text() == str(os.getpid())
    assert not (d / "stale.h5.lock").exists()


def test_ctrl_c_stops_cleanly_with_resume_hint(setup):
    d, sweep, env, ref, t_ref = setup
    out = d / "int.h5"
    parts = d / "int.h5.parts"
    p = subprocess.Popen(_cmd(sweep, out), env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while time.time() < deadline and p.poll() is None and not list(parts.glob("*.npz")):
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=120)
    if p.returncode == 0:  # finished before the signal landed
        pytest.skip("run finished before SIGINT")
    assert p.returncode == 130 and "--resume" in err and "Traceback" not in err
    assert not out.exists() and parts.exists()
    r = subprocess.run(_cmd(sweep, out, "--resume"), env=env, capture_output=True, text=True)
    assert r.returncode == 0 and "resumed from" in r.stdout


def test_size_limit_refused_before_work(tmp_path, capsys):
    sweep = tmp_path / "big.toml"
    sweep.write_text(small_paper(theta1="{ start = -0.6, stop = 0.6, num = 2000 }",
                                 theta2="{ start = -0.6, stop = 0.6, num = 2000 }"))
    out = tmp_path / "big.h5"
    assert main(["run", str(sweep), "-o", str(out), "--max-bytes", "1e8"]) == 2
    err = capsys.readouterr().err
    assert "GB" in err and "--max-bytes" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["big.toml"]

"""Nothing lost, nothing crashes (issue 24): the atlas never overwrites a result or any
HDF5 file; a path that cannot be written, a disk too small or a bad limit is refused in
one line before any work (exit 2); a full disk in the middle of a run is one line
(exit 1) that keeps the finished chunks, and ``--resume`` then finishes the run; a
result that is not finite is one line, not a traceback; the size estimate covers the
result file and the chunk files."""

import errno
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from kdm_sweep.apps import cli
from kdm_sweep.apps.cli import main
from kdm_sweep.engine import checkpoint
from kdm_sweep.engine.checkpoint import ChunkStore, RunLock

from helpers import ROOT, small_paper, shrink

PAPER_SMALL = small_paper(theta1="[0.1, 0.2]", theta2="[0.3]", prop2_plane="false", finder="false",
                          experiments="false").replace("[frequency]", "[run]\nchunk_size = 8\n\n[frequency]")


def _sha(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _one_line(err):
    err = err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _names(folder):
    return sorted(p.name for p in Path(folder).iterdir())


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    """A finished run of PAPER_SMALL: (folder, sweep file, result file)."""
    d = tmp_path_factory.mktemp("faults")
    sweep = d / "s.toml"
    sweep.write_text(PAPER_SMALL)
    out = d / "r.h5"
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 0
    return d, sweep, out


def _arrays(path):
    with h5py.File(path, "r") as f:
        return {k: f[k][()] for k in f}


# ----------------------------------------------------------------------- the atlas
@pytest.mark.parametrize("how", ["same", "relative", "symlink", "hardlink"])
def test_atlas_never_overwrites_its_input(result, capsys, monkeypatch, how):
    d, _, out = result
    before = _sha(out)
    target = {"same": out, "relative": Path(os.path.relpath(out)), "symlink": d / f"link-{how}.pdf",
              "hardlink": d / f"hard-{how}.pdf"}[how]
    if how == "symlink":
        target.symlink_to(out)
    elif how == "hardlink":
        os.link(out, target)
    try:
        for extra in ([], ["--force"]):
            assert main(["atlas", str(out), "-o", str(target), *extra]) == 2
            err = _one_line(capsys.readouterr().err)
            assert "is the input result file" in err
        assert _sha(out) == before
        assert not [p for p in d.iterdir() if ".tmp" in p.name]
    finally:
        if how in ("symlink", "hardlink"):
            target.unlink()


def test_atlas_never_overwrites_an_hdf5_file(result, tmp_path, capsys):
    _, _, out = result
    copy = tmp_path / "copy.pdf"
    copy.write_bytes(out.read_bytes())
    foreign = tmp_path / "data.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    shifted = tmp_path / "userblock.pdf"  # the signature at 512 (a user block)
    with h5py.File(shifted, "w", userblock_size=512) as f:
        f["x"] = np.arange(3)
    for target in (copy, foreign, shifted):
        before = _sha(target)
        assert main(["atlas", str(out), "-o", str(target), "--force"]) == 2
        assert "is an HDF5 file" in _one_line(capsys.readouterr().err)
        assert _sha(target) == before
    assert _names(tmp_path) == ["copy.pdf", "data.h5", "userblock.pdf"]


def test_atlas_needs_force_for_an_existing_file_and_writes_whole_pdfs(result, tmp_path, capsys):
    _, _, out = result
    pdf = tmp_path / "a.pdf"
    pdf.write_text("keep me")
    assert main(["atlas", str(out), "-o", str(pdf)]) == 2
    assert "exists; pass --force" in _one_line(capsys.readouterr().err)
    assert pdf.read_text() == "keep me"
    assert main(["atlas", str(out), "-o", str(pdf), "--force"]) == 0
    assert pdf.read_bytes().startswith(b"%PDF") and _names(tmp_path) == ["a.pdf"]


def test_atlas_into_a_missing_folder(result, tmp_path, capsys):
    _, _, out = result
    target = tmp_path / "nonexistent" / "a.pdf"
    assert main(["atlas", str(out), "-o", str(target)]) == 2
    err = _one_line(capsys.readouterr().err)
    assert f"{tmp_path / 'nonexistent'}: no such directory" in err
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "atlas", str(out), "-o", "/nonexistent/a.pdf"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "/nonexistent: no such directory" in _one_line(p.stderr)


@pytest.mark.parametrize("fault, rc", [(KeyboardInterrupt(), 130), (OSError(errno.ENOSPC, "No space left on device"), 1),
                                       (OSError(errno.EROFS, "Read-only file system"), 1)])
def test_atlas_fault_while_drawing_leaves_nothing(result, tmp_path, capsys, monkeypatch, fault, rc):
    """The PDF is drawn under a temporary name in the output's folder; an interrupt or a
    disk fault removes it and leaves an existing PDF as it was."""
    import kdm_sweep.atlas

    _, _, out = result
    pdf = tmp_path / "a.pdf"
    pdf.write_text("old atlas")

    def render(src, dst):
        Path(str(dst) + ".tmp").write_bytes(b"%PDF-1.4 half")  # what render_atlas writes first
        Path(dst).write_bytes(b"%PDF-1.4 half")
        raise fault
    monkeypatch.setattr(kdm_sweep.atlas, "render_atlas", render)
    assert main(["atlas", str(out), "-o", str(pdf), "--force"]) == rc
    err = _one_line(capsys.readouterr().err)
    if rc == 1:
        assert str(pdf) in err and fault.strerror in err
    assert pdf.read_text() == "old atlas" and _names(tmp_path) == ["a.pdf"]


def test_atlas_into_a_folder_that_refuses_files(result, tmp_path, capsys, monkeypatch):
    """A folder where no file can be created (read-only, no permission: simulated, the
    tests may run as root) is found before any drawing: one line, exit 2."""
    _, _, out = result
    real_open = os.open

    def refuse(path, *a, **k):
        if str(path).startswith(str(tmp_path)):
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        return real_open(path, *a, **k)
    monkeypatch.setattr(cli.os, "open", refuse)
    assert main(["atlas", str(out), "-o", str(tmp_path / "a.pdf")]) == 2
    err = _one_line(capsys.readouterr().err)
    assert "Read-only file system" in err and str(tmp_path) in err
    assert _names(tmp_path) == []


# ------------------------------------------------------------------ before the work
@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "-1", "0", "abc", "1e", ""])
def test_max_bytes_flag_is_validated(tmp_path, capsys, value):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    assert main(["run", str(sweep), "-o", str(tmp_path / "r.h5"), f"--max-bytes={value}"]) == 2
    assert "--max-bytes: must be" in _one_line(capsys.readouterr().err)
    assert _names(tmp_path) == ["s.toml"]


@pytest.mark.parametrize("value", ["abc", "nan", "-5", "0"])
def test_max_bytes_variable_is_validated(tmp_path, capsys, monkeypatch, value):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    monkeypatch.setenv("KDM_SWEEP_MAX_BYTES", value)
    assert main(["run", str(sweep), "-o", str(tmp_path / "r.h5")]) == 2
    assert "KDM_SWEEP_MAX_BYTES: must be" in _one_line(capsys.readouterr().err)
    assert _names(tmp_path) == ["s.toml"]


def test_max_bytes_variable_as_a_new_user_runs_it(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    env = dict(os.environ, KDM_SWEEP_MAX_BYTES="abc")
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "run", str(sweep), "-o", str(tmp_path / "r.h5")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2
    assert _one_line(p.stderr) == "kdm-sweep: error: KDM_SWEEP_MAX_BYTES: must be a number of bytes (e.g. 4e9), got 'abc'"
    assert _names(tmp_path) == ["s.toml"]


def test_bad_cpu_device_count_is_one_line(tmp_path):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    env = dict(os.environ, KDM_SWEEP_CPU_DEVICES="two")
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "run", str(sweep), "-o", str(tmp_path / "r.h5")],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and "KDM_SWEEP_CPU_DEVICES: must be a positive integer" in _one_line(p.stderr)
    assert _names(tmp_path) == ["s.toml"]


def test_too_little_free_space_is_refused_before_work(tmp_path, capsys, monkeypatch):
    import shutil

    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    from kdm_sweep.io.config import load_sweep

    est = cli.disk_estimate(load_sweep(sweep))
    usage = shutil.disk_usage(tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage._replace(free=est["total"] - 1))
    assert main(["run", str(sweep), "-o", str(tmp_path / "r.h5"), "--quiet"]) == 2
    err = _one_line(capsys.readouterr().err)
    assert f"{tmp_path}: about" in err and "needed" in err and "chunk files" in err and "free" in err
    assert _names(tmp_path) == ["s.toml"]


def test_missing_and_unwritable_output_folders(tmp_path, capsys, monkeypatch):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    assert main(["run", str(sweep), "-o", str(tmp_path / "nope" / "r.h5")]) == 2
    assert f"{tmp_path / 'nope'}: no such directory" in _one_line(capsys.readouterr().err)
    assert main(["run", str(sweep), "-o", str(tmp_path)]) == 2
    assert "is a directory" in _one_line(capsys.readouterr().err)

    def read_only(self):  # what open() of the lock raises on a read-only file system
        raise OSError(errno.EROFS, "Read-only file system", str(self.path))
    monkeypatch.setattr(RunLock, "__enter__", read_only)
    assert main(["run", str(sweep), "-o", str(tmp_path / "r.h5"), "--quiet"]) == 2
    err = _one_line(capsys.readouterr().err)
    assert f"{tmp_path / 'r.h5.lock'}: Read-only file system" in err
    assert _names(tmp_path) == ["s.toml"]


def test_unwritable_chunk_folder_is_refused_before_work(tmp_path, capsys, monkeypatch):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)

    def denied(self, *a, **k):
        raise OSError(errno.EACCES, "Permission denied", str(a[0] if a else "?"))
    monkeypatch.setattr(ChunkStore, "__init__", denied)
    computed = []
    monkeypatch.setattr("kdm_sweep.api.compute", lambda *a, **k: computed.append(1))
    assert main(["run", str(sweep), "-o", str(tmp_path / "r.h5"), "--quiet"]) == 2
    assert "Permission denied" in _one_line(capsys.readouterr().err)
    assert not computed and _names(tmp_path) == ["s.toml"]


def test_run_never_overwrites_what_is_not_a_result(tmp_path, capsys):
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    notes = tmp_path / "notes.txt"
    notes.write_text("mine")
    foreign = tmp_path / "data.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    for target, message in ((sweep, "is the sweep file itself"), (notes, "not a kdm_sweep result"),
                            (foreign, "not a kdm_sweep result")):
        before = _sha(target)
        assert main(["run", str(sweep), "-o", str(target), "--force", "--quiet"]) == 2
        assert message in _one_line(capsys.readouterr().err)
        assert _sha(target) == before
    assert _names(tmp_path) == ["data.h5", "notes.txt", "s.toml"]


def test_a_live_run_is_named_before_its_partial_results(tmp_path, capsys):
    """A second run on an output whose first run is alive says that run holds the lock
    (with its pid), whatever the flags; it touches none of its files."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(PAPER_SMALL)
    out = tmp_path / "r.h5"
    (tmp_path / "r.h5.parts").mkdir()
    with RunLock(out):
        for extra in ([], ["--resume"], ["--force"]):
            assert main(["run", str(sweep), "-o", str(out), "--quiet", *extra]) == 2
            err = _one_line(capsys.readouterr().err)
            assert f"another run, pid {os.getpid()}, holds {out}.lock" in err
        assert (tmp_path / "r.h5.lock").exists()
    assert _names(tmp_path) == ["r.h5.parts", "s.toml"]


# ---------------------------------------------------------------------- mid-run
def test_full_disk_mid_run_keeps_the_chunks_and_resume_finishes(result, tmp_path, capsys, monkeypatch):
    """``ENOSPC`` at the 4th chunk file: one line with the path, exit 1, the 3 finished
    chunks kept, no temporary, no lock, no output; once space is back ``--resume``
    finishes with the numbers of an uninterrupted run."""
    _, sweep, ref = result
    out = tmp_path / "r.h5"
    real = np.savez
    calls = []

    def savez(fh, **arrays):
        calls.append(1)
        if len(calls) == 4:
            fh.write(b"x" * 100)  # part of the file is written, then the disk is full
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fh, **arrays)
    monkeypatch.setattr(checkpoint.np, "savez", savez)
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 1
    err = _one_line(capsys.readouterr().err)
    parts = tmp_path / "r.h5.parts"
    assert "No space left on device" in err and str(parts) in err and "--resume" in err
    assert "3 finished chunks kept" in err
    assert _names(tmp_path) == ["r.h5.parts"]
    assert len(list(parts.glob("*.npz"))) == 3 and not list(parts.glob("*.tmp*"))
    monkeypatch.setattr(checkpoint.np, "savez", real)
    capsys.readouterr()
    assert main(["run", str(sweep), "-o", str(out), "--quiet", "--resume"]) == 0
    assert "resumed from 3 chunks" in capsys.readouterr().out
    assert _names(tmp_path) == ["r.h5"]
    got, want = _arrays(out), _arrays(ref)
    assert got.keys() == want.keys()
    for k in want:
        assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k


def test_full_disk_at_the_result_file_keeps_every_chunk(result, tmp_path, capsys, monkeypatch):
    """The result file fails at its fsync (where a full disk shows on delayed allocation
    or NFS): the temporary is removed, HDF5 never opens it, exit 1 with its path; the
    chunks are all kept and ``--resume`` writes the file without recomputing."""
    _, sweep, ref = result
    out = tmp_path / "r.h5"
    real = os.fsync

    def fsync(fd):
        if ".h5.tmp" in os.readlink(f"/proc/self/fd/{fd}"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)
    monkeypatch.setattr(os, "fsync", fsync)
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 1
    err = _one_line(capsys.readouterr().err)
    assert f"{out}: No space left on device" in err and "the result was not written" in err
    assert _names(tmp_path) == ["r.h5.parts"]
    n = len(list((tmp_path / "r.h5.parts").glob("*.npz")))
    monkeypatch.setattr(os, "fsync", real)

    def no_compute(*a, **k):
        raise AssertionError("a chunk was recomputed")
    monkeypatch.setattr("kdm_sweep.engine.plan.Plan.run_chunk", no_compute)
    assert main(["run", str(sweep), "-o", str(out), "--quiet", "--resume"]) == 0
    assert f"resumed from {n} chunks" in capsys.readouterr().out
    assert _names(tmp_path) == ["r.h5"]
    assert np.array_equal(_arrays(out)["spectral_abscissa"], _arrays(ref)["spectral_abscissa"])


def test_a_result_that_is_not_finite_is_one_line(result, tmp_path, capsys, monkeypatch):
    """A stage that gives NaN at a defined point (e.g. inputs far beyond any physical range):
    one line naming the variable and the first point, exit 1, nothing written, the chunk
    files (which would give the same numbers) removed."""
    import kdm_sweep.api

    _, sweep, _ = result
    out = tmp_path / "r.h5"
    real = kdm_sweep.api.compute

    def nan_compute(*a, **k):
        res = real(*a, **k)
        v = res.variables["passivity_index"]
        data = v.data.copy()
        data[tuple(i[0] for i in np.nonzero(~v.mask))] = np.nan
        res.variables["passivity_index"] = type(v)(v.dims, data, v.attrs, v.mask)
        return res
    monkeypatch.setattr(kdm_sweep.api, "compute", nan_compute)
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 1
    err = _one_line(capsys.readouterr().err)
    assert "passivity_index: not finite at 1 of" in err and "first at theta1=0.1" in err and "nothing written" in err
    assert _names(tmp_path) == []


# -------------------------------------------------------------------- the estimate
ESTIMATE_SWEEPS = {
    "paper": PAPER_SMALL,
    "paper_extras": small_paper(theta1="[-0.3, 0.1, 0.2]", theta2="[0.3, -0.2]", experiments="false",
                                prop2_plane="true", finder="false"),
    "one_dof": shrink((ROOT / "sweeps" / "one_dof_fig1.toml").read_text(),
                      theta="{ start = -1.2, stop = 1.2, num = 7 }", contact="{ start = -0.5, stop = 0.5, num = 5 }",
                      omega='{ start = 1e-3, stop = 1e4, num = 64, spacing = "log" }'),
    "n4_no_closed_loop": shrink((ROOT / "sweeps" / "mc2e_n4_fulcrum.toml").read_text(),
                                theta1="[-0.6, 0.6]", theta2="[-0.6, 0.6]", theta3="[0.0, 1.0]", d4="[0.03, 0.12]"),
}


def _check_estimate(sweep, tmp_path, monkeypatch):
    from kdm_sweep.io.config import load_sweep

    out = tmp_path / "r.h5"
    seen = {}
    real_remove = ChunkStore.remove

    def remove(self):
        seen["chunks"] = sum(-(-p.stat().st_size // 4096) * 4096 for p in self.dir.iterdir())
        return real_remove(self)
    monkeypatch.setattr(ChunkStore, "remove", remove)
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 0
    measured = seen["chunks"] + out.stat().st_size
    est = cli.disk_estimate(load_sweep(sweep))
    assert measured / 1.3 <= est["total"] <= 1.3 * measured, (est, seen, out.stat().st_size)
    assert est["total"] == est["final"] + est["chunks"]


@pytest.mark.parametrize("name", sorted(ESTIMATE_SWEEPS))
def test_estimate_covers_the_result_and_the_chunk_files(tmp_path, monkeypatch, name):
    """The free-space estimate (the result file + the chunk files, each file in whole
    4 KiB blocks) is within 1.3x of what a run puts on the disk at its peak, when the
    result is written beside the chunks."""
    sweep = tmp_path / "s.toml"
    sweep.write_text(ESTIMATE_SWEEPS[name])
    _check_estimate(sweep, tmp_path, monkeypatch)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(p.stem for p in (ROOT / "sweeps").glob("*.toml")))
def test_estimate_on_the_shipped_sweeps(tmp_path, monkeypatch, name):
    """The same on every shipped sweep at full size (2-6 min each on 2 cores)."""
    _check_estimate(ROOT / "sweeps" / f"{name}.toml", tmp_path, monkeypatch)

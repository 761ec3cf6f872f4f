"""Crash-safe progress: per-chunk files written atomically beside the output, and a lock.

``OUT.h5.parts/`` holds ``manifest.json`` (the sweep's SHA-256 and chunk size) and one
``STAGE-K.npz`` per finished chunk, each written under a temporary name, flushed and
renamed, so a kill at any moment leaves only complete chunk files. ``OUT.h5.lock`` is
held with ``flock`` for the whole run; the kernel releases it when the process dies.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import shutil
from pathlib import Path

import numpy as np


class CheckpointError(ValueError):
    """A partial run that cannot be continued (user-facing, one line)."""


def parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _atomic_write(path: Path, write):
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        write(fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


class ChunkStore:
    """Finished chunks of one sweep, keyed by (stage, chunk index)."""

    def __init__(self, directory: Path, sweep_sha256: str, chunk_size: int, resume: bool, devices: int = 1):
        self.dir = Path(directory)
        manifest = {"sweep_sha256": sweep_sha256, "chunk_size": int(chunk_size)}
        if devices > 1:  # chunk boundaries depend on the device count
            manifest["devices"] = int(devices)
        mpath = self.dir / "manifest.json"
        if self.dir.exists() and resume:
            try:
                old = json.loads(mpath.read_text())
            except (OSError, ValueError):
                old = None
            if old != manifest:
                raise CheckpointError(f"{self.dir}: partial results belong to a different sweep file; "
                                      "pass --force to start over")
            for stale in self.dir.glob("*.tmp*"):
                stale.unlink()
        else:
            if self.dir.exists():
                shutil.rmtree(self.dir)
            self.dir.mkdir(parents=True)
            _atomic_write(mpath, lambda fh: fh.write(json.dumps(manifest).encode()))

    def _path(self, stage: str, k: int) -> Path:
        return self.dir / f"{stage}-{k:06d}.npz"

    def get(self, stage: str, k: int):
        p = self._path(stage, k)
        if not p.exists():
            return None
        with np.load(p) as z:
            return [z[f"a{i}"] for i in range(len(z.files))]

    def put(self, stage: str, k: int, arrays):
        _atomic_write(self._path(stage, k),
                      lambda fh: np.savez(fh, **{f"a{i}": a for i, a in enumerate(arrays)}))

    def count(self) -> int:
        return len(list(self.dir.glob("*.npz")))

    def remove(self):
        shutil.rmtree(self.dir, ignore_errors=True)


class RunLock:
    """An exclusive, non-blocking ``flock`` on ``OUT.h5.lock``."""

    def __init__(self, out: Path):
        self.path = out.with_name(out.name + ".lock")
        self.fh = None

    def __enter__(self):
        self.fh = open(self.path, "a+")
        try:
            fcntl.flock(self.fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            self.fh.close()
            if e.errno in (errno.EAGAIN, errno.EACCES):
                raise CheckpointError(f"{self.path}: another kdm-sweep run is writing this output") from None
            raise
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(str(os.getpid()))
        self.fh.flush()
        return self

    def __exit__(self, *exc):
        try:
            os.unlink(self.path)
        except OSError:
            pass
        fcntl.flock(self.fh, fcntl.LOCK_UN)
        self.fh.close()
        return False

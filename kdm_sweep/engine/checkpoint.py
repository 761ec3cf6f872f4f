"""Crash-safe progress: per-chunk files written atomically beside the output, and a lock.

``OUT.h5.parts/`` holds ``manifest.json`` (the sweep's SHA-256 and chunk size) and one
``STAGE-K.npz`` per finished chunk, each written under a temporary name, flushed and
renamed, so a kill at any moment leaves only complete chunk files; a write that fails
(e.g. ``ENOSPC``) removes its temporary file and raises the plain :class:`OSError`, so the
finished chunks stay and ``--resume`` continues once space is freed. ``OUT.h5.lock`` is
held with ``flock`` for the whole run; the kernel releases it when the process dies. It
holds the holder's pid, which a second run names when it is refused
(:class:`LockHeldError`).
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


class LockHeldError(CheckpointError):
    """Another live run holds the output's lock."""


def _atomic_write(path: Path, write):
    """``write(fh)`` into ``path.tmpPID``, flushed and fsynced, then renamed to ``path``; on
    any failure (a full disk, an interrupt) the temporary is removed and the error raised."""
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError) and e.filename is None and e.errno:  # a write(): name the file
            raise OSError(e.errno, e.strerror or os.strerror(e.errno), str(path)) from e
        raise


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

    def nbytes(self) -> int:
        """Bytes of the finished chunk files (what a resumed run need not write again)."""
        return sum(p.stat().st_size for p in self.dir.glob("*.npz"))

    def remove(self):
        shutil.rmtree(self.dir, ignore_errors=True)


def lock_path(out: Path) -> Path:
    return out.with_name(out.name + ".lock")


def _holder(path: Path) -> str:
    """The pid written in a lock file, as text ("" if none can be read)."""
    try:
        text = path.read_text()[:32].strip()
    except (OSError, UnicodeDecodeError):
        return ""
    return text if text.isdigit() else ""


def lock_holder(out: Path) -> str | None:
    """The pid (text, possibly "") of the live run that holds ``OUT.h5.lock``, or None if no
    run holds it (no lock file, or a stale one left by a killed run). Creates nothing."""
    path = lock_path(out)
    try:
        fh = open(path, "r")
    except OSError:
        return None
    with fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EACCES):
                return _holder(path)
            return None
        fcntl.flock(fh, fcntl.LOCK_UN)
    return None


def held_message(path: Path, pid: str) -> str:
    who = f"another run, pid {pid}," if pid else "another run"
    return f"{who} holds {path}; wait for it to finish, or stop it and pass --resume"


class RunLock:
    """An exclusive, non-blocking ``flock`` on ``OUT.h5.lock``. :class:`LockHeldError` if a
    live run holds it; an :class:`OSError` (e.g. ``EROFS``, ``EACCES``) if the lock file
    cannot be created or written."""

    def __init__(self, out: Path):
        self.path = lock_path(out)
        self.fh = None

    def __enter__(self):
        for _ in range(100):  # the holder may unlink the file between our open and flock
            fh = open(self.path, "a+")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as e:
                fh.close()
                if e.errno in (errno.EAGAIN, errno.EACCES):
                    raise LockHeldError(held_message(self.path, _holder(self.path))) from None
                raise
            try:
                same = os.fstat(fh.fileno()).st_ino == os.stat(self.path).st_ino
            except OSError:
                same = False
            if same:
                break
            fh.close()  # we locked a file that was unlinked meanwhile: take the new one
        else:  # pragma: no cover - 100 lost races
            raise LockHeldError(held_message(self.path, _holder(self.path)))
        self.fh = fh
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(str(os.getpid()))
            fh.flush()
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc):
        try:
            os.unlink(self.path)
        except OSError:
            pass
        try:
            fcntl.flock(self.fh, fcntl.LOCK_UN)
            self.fh.close()
        except OSError:  # e.g. the pid's flush failing again on a full disk
            pass
        return False

"""Traced stage programs kept on disk, so that a warm run skips tracing and lowering.

A stage's ``jit(vmap(kernel))`` program is a function of the code, of JAX, of the sweep
and of the call's signature. :class:`ProgramCache` keys it by the SHA-256 of

- the package's source (every ``.py`` file of ``kdm_sweep``), JAX's and jaxlib's versions,
  the tracing flags (``jax_enable_x64``, ``jax_default_matmul_precision``,
  ``jax_numpy_dtype_promotion``) and the backend's platform;
- the sweep's identity (its TOML text and the robot's fingerprint, ``SweepConfig.identity``),
  the stage, the grid sizes and the device count it is sharded over;
- the shapes, dtypes and tree structure of the call's arguments,

and stores it as StableHLO with ``jax.export`` (one file per key, written atomically). A
hit deserialises it and calls it under ``jit``; XLA's compilation of that call is what
JAX's persistent compilation cache serves (:mod:`kdm_sweep.runtime`). A file that cannot
be read is a miss and is removed; a program that cannot be exported is run as it is.
Results are bitwise those of the traced program (``tests/test_programs.py``).

The cache lives in ``programs/`` under the compilation cache's directory and is off
with it (``KDM_SWEEP_CACHE=off``) or alone (``KDM_SWEEP_PROGRAM_CACHE=off``); it keeps the :data:`MAX_PROGRAMS` most recently used
files. ``jax.export``'s serialisation needs the ``flatbuffers`` package.
"""

from __future__ import annotations

import functools
import hashlib
import os
import tempfile
from pathlib import Path

import jax

__all__ = ["ProgramCache", "default_cache", "code_version", "MAX_PROGRAMS", "flat_program", "PROGRAM_CACHE_ENV"]

MAX_PROGRAMS = 512
PROGRAM_CACHE_ENV = "KDM_SWEEP_PROGRAM_CACHE"
_SUFFIX = ".jaxexport"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """SHA-256 of the package's Python source, JAX's and jaxlib's versions."""
    import jaxlib

    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(f"jax {jax.__version__} jaxlib {jaxlib.__version__}\n".encode())
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def _tracing_flags() -> str:
    c = jax.config
    return (f"x64={c.jax_enable_x64} precision={c.jax_default_matmul_precision} "
            f"promotion={c.jax_numpy_dtype_promotion} platform={jax.default_backend()}")


def flat_program(f, in_tree):
    """``f(tree, i)`` as a function of the tree's leaves, returning its output's leaves
    (the exported program's arguments and results are then flat lists)."""
    def flat(leaves, i):
        return jax.tree_util.tree_leaves(f(jax.tree_util.tree_unflatten(in_tree, leaves), i))
    return flat


class ProgramCache:
    """Exported programs under ``root`` (module docstring)."""

    def __init__(self, root):
        self.root = Path(root)

    def key(self, tag: str, *parts) -> str:
        """The file key of a program: ``tag`` (sweep identity and stage) and the call's
        ``parts`` (sizes, devices, signature), with the code version and tracing flags."""
        text = "\n".join([code_version(), _tracing_flags(), tag, *map(repr, parts)])
        return hashlib.sha256(text.encode()).hexdigest()

    def _path(self, key: str) -> Path:
        return self.root / (key + _SUFFIX)

    def load(self, key: str):
        """The :class:`jax.export.Exported` stored under ``key``, or None."""
        p = self._path(key)
        try:
            data = p.read_bytes()
        except OSError:
            return None
        try:
            exp = jax.export.deserialize(bytearray(data))
        except Exception:  # truncated, foreign or from another serialisation version
            p.unlink(missing_ok=True)
            return None
        try:
            os.utime(p)  # most recently used
        except OSError:
            pass
        return exp

    def save(self, key: str, exported) -> bool:
        """Store ``exported`` under ``key`` (atomic replace); False if it could not be."""
        tmp = None
        try:
            data = exported.serialize()
            self.root.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.root, prefix=".tmp-")
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
            os.replace(tmp, self._path(key))
        except Exception:  # e.g. host callbacks (not serialisable), a full or read-only disk
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            return False
        self.prune()
        return True

    def prune(self, keep: int = MAX_PROGRAMS):
        """Remove all but the ``keep`` most recently used programs."""
        try:
            files = sorted(self.root.glob("*" + _SUFFIX), key=lambda p: p.stat().st_mtime)
        except OSError:
            return
        for p in files[:max(0, len(files) - keep)]:
            p.unlink(missing_ok=True)

    def compile(self, f, key: str, leaves, i):
        """A callable ``(leaves, i) -> output leaves`` for the flat function ``f``
        (:func:`flat_program`): the stored program if there is one, else ``f`` exported,
        stored and called; None if ``f`` cannot be exported or stored (the caller runs
        its own program)."""
        exp = self.load(key)
        if exp is None:
            try:
                exp = jax.export.export(jax.jit(f))(leaves, i)
            except Exception:
                return None
            if not self.save(key, exp):
                return None
        return jax.jit(exp.call)


def default_cache() -> ProgramCache | None:
    """The cache next to the persistent compilation cache of :func:`kdm_sweep.runtime.configure`
    (None if that is off, or ``jax.export`` cannot serialise here)."""
    from .. import runtime

    s = runtime.settings()
    if s is None or s.cache is None or os.environ.get(PROGRAM_CACHE_ENV) == "off":
        return None
    try:
        import flatbuffers  # noqa: F401  jax.export's serialisation format
    except ImportError:
        return None
    return ProgramCache(Path(s.cache) / "programs")

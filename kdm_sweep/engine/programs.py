"""Traced stage programs kept on disk, so that a warm run skips tracing and lowering.

A stage's ``jit(vmap(kernel))`` program is a function of the code, of JAX, of the sweep
and of the call's signature. :class:`ProgramCache` keys it by the SHA-256 of

- the package's source (every ``.py`` file of ``kdm_sweep``), JAX's, jaxlib's and
  NumPy's versions, the tracing flags (``jax_enable_x64``,
  ``jax_default_matmul_precision``, ``jax_numpy_dtype_promotion``) and the backend;
- the sweep (:func:`sweep_tag`): its identity (TOML text and robot fingerprint), a
  digest of its configuration objects (robot, controller, grids, pickled: a
  configuration built in Python that differs from its text is another key) and the
  source of its controller and robot classes if they live outside the package (a kind
  registered by a user; a class without a source file gets nothing stored);
- the stage, the grid sizes, the device count it is sharded over, and the shapes,
  dtypes and tree structure of the call's arguments,

and stores it as StableHLO with ``jax.export`` (one file per key, written atomically). A
hit deserialises it and calls it under ``jit``; XLA's compilation of that call is what
JAX's persistent compilation cache serves (:mod:`kdm_sweep.runtime`). A file that cannot
be read is a miss and is removed, as is one whose first call fails; a program that
cannot be exported is run as traced. Results are bitwise those of the traced program
(``tests/test_programs.py``).

The cache lives in ``programs/`` under the compilation cache's directory and is off with
it (``KDM_SWEEP_CACHE=off``) or alone (``KDM_SWEEP_PROGRAM_CACHE=off``); it keeps the
:data:`MAX_PROGRAMS` most recently used files. ``jax.export`` serialises with the
``flatbuffers`` package.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import sys
import tempfile
from pathlib import Path

import jax

__all__ = ["ProgramCache", "default_cache", "code_version", "source_key", "sweep_tag", "MAX_PROGRAMS", "flat_program", "PROGRAM_CACHE_ENV"]

MAX_PROGRAMS = 512
PROGRAM_CACHE_ENV = "KDM_SWEEP_PROGRAM_CACHE"
_SUFFIX = ".jaxexport"


def _versions() -> str:
    """JAX's, jaxlib's and NumPy's versions. (What the URDF parser or NumPy's grids give
    is baked into the programs as the configuration's own arrays, which
    :func:`sweep_tag` digests.)"""
    import jaxlib
    import numpy

    return f"jax {jax.__version__} jaxlib {jaxlib.__version__} numpy {numpy.__version__}"


def _tree_digest(h, root: Path):
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")


@functools.lru_cache(maxsize=1)
def _package_digest() -> str:
    h = hashlib.sha256()
    _tree_digest(h, Path(__file__).resolve().parents[1])
    return h.hexdigest()


def code_version() -> str:
    """SHA-256 of the package's Python source and :func:`_versions`."""
    return hashlib.sha256(f"{_package_digest()} {_versions()}".encode()).hexdigest()


def source_key(*objects) -> str | None:
    """SHA-256 of the source of the classes of ``objects`` (their whole MRO) defined
    outside this package, e.g. a controller kind or robot model registered by a user:
    the class's qualified name and its module's file, or its whole top-level package if
    it is in one. None (the programs are then not stored) if a class cannot be traced
    to its source: no source file (defined interactively), not reachable by name in its
    module (defined in a function, or sent by value to a worker), or unreadable."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    seen = set()
    for obj in objects:
        for cls in type(obj).__mro__:
            if cls.__module__ == "builtins":
                continue
            mod = sys.modules.get(cls.__module__)
            path = getattr(mod, "__file__", None) if mod is not None else None
            if path is None:
                return None
            path = Path(path).resolve()
            if root in path.parents:
                continue
            if getattr(mod, cls.__qualname__, None) is not cls:
                return None
            h.update(f"{cls.__module__}.{cls.__qualname__}\0".encode())
            top = sys.modules.get(cls.__module__.split(".")[0])
            base = Path(top.__file__).resolve().parent if getattr(top, "__path__", None) and top.__file__ else None
            src = base if base is not None else path
            if src in seen:
                continue
            seen.add(src)
            try:
                if base is not None:
                    _tree_digest(h, base)
                else:
                    h.update(str(path).encode() + b"\0" + path.read_bytes() + b"\0")
            except OSError:
                return None
    return h.hexdigest()


def sweep_tag(cfg) -> str | None:
    """What a sweep's stage programs depend on besides the code: its identity (TOML text,
    robot fingerprint), a digest of the configuration's objects themselves (a config
    built in Python may differ from its text) and :func:`source_key` of its controller
    and robot. None if any of it cannot be had (nothing is then stored)."""
    import dataclasses
    import pickle

    extern = source_key(cfg.controller, cfg.robot)
    if extern is None:
        return None
    try:
        objects = pickle.dumps(dataclasses.replace(cfg, source=""), protocol=4)
    except Exception:  # e.g. a closure in a user's robot model
        return None
    return f"{cfg.identity} {hashlib.sha256(objects).hexdigest()} {extern}"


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

    def discard(self, key: str):
        """Remove the program stored under ``key`` (one that failed when called)."""
        self._path(key).unlink(missing_ok=True)

    def prune(self, keep: int = MAX_PROGRAMS):
        """Remove all but the ``keep`` most recently used programs, and temporary files
        older than an hour (left by a killed writer)."""
        import time

        try:
            files = sorted(self.root.glob("*" + _SUFFIX), key=lambda p: p.stat().st_mtime)
            stale = [p for p in self.root.glob(".tmp-*") if p.stat().st_mtime < time.time() - 3600]
        except OSError:
            return
        for p in files[:max(0, len(files) - keep)] + stale:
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
    if importlib.util.find_spec("flatbuffers") is None:  # jax.export's serialisation format
        return None
    return ProgramCache(Path(s.cache) / "programs")

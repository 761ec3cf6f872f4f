"""The one batching engine: ``jit(vmap(kernel))`` of a per-point kernel over the product
grid of some axis groups, in fixed-size chunks and calls.

A kernel is a pure function of one point: it takes one slice of each axis group (a
group is a pytree of arrays with a common leading axis) and returns a pytree of
arrays. :class:`GridKernel` compiles it once over *flat grid indices*: the group arrays
stay on the device(s) and each call ships only its indices, which are unravelled and
gathered there. With several local devices the index axis is split over them with
``shard_map`` unless the kernel has LAPACK calls (jaxlib 0.10's batched LAPACK can
deadlock when several run side by side; docs/notes.md). A kernel may return a
per-point "verified" flag last (a certified fast path): the points where it is False
are recomputed by its ``fallback`` on one device, outside the sharded call.

The sweep (:mod:`kdm_sweep.engine.sweep`), ``validate``, the finder and ``bench`` all
run through :func:`evaluate` / :func:`eval_grid`.
"""

from __future__ import annotations

import math
import threading
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["GridKernel", "SAFE_CHUNK", "FALLBACK_CALL", "chunk_bounds", "grid_sizes", "eval_grid", "assemble", "evaluate",
           "padded_batches"]

# Points per jit(vmap) call of a kernel with LAPACK calls: jaxlib's batched LAPACK kernels
# split large batches over the XLA:CPU intra-op pool, and several running side by side
# sporadically never finish (docs/notes.md). At 512 points per call, one call in flight at a
# time, that was never seen; several 64-point calls in flight at once deadlocked the exact
# stage of 16x W1 in-process (so such kernels run ``serial``).
SAFE_CHUNK = 512
# Points per call of a fallback (the reference path at a fast kernel's uncertified
# points: W3 has 72 of 262,144 closed loops and no passivity point): one compiled shape
# per stage. Before, one shape per power of two up to the whole chunk (16,384 points,
# past SAFE_CHUNK) cost a compile or a cache load each (8x W3: 6 programs, 1.3 s).
FALLBACK_CALL = 64


def grid_sizes(groups) -> tuple[int, ...]:
    return tuple(int(jax.tree_util.tree_leaves(g)[0].shape[0]) for g in groups)


def chunk_bounds(total: int, chunk_size: int, align: int | None = None):
    """``(chunk, [(start, stop), ...])`` covering ``range(total)``; the chunk length is
    fixed, a multiple of ``align`` (default: the number of local devices, over which the
    point axis is sharded)."""
    ndev = align or jax.local_device_count()
    chunk = max(1, min(chunk_size, total))
    chunk = -(-chunk // ndev) * ndev
    return chunk, [(s, min(s + chunk, total)) for s in range(0, total, chunk)]


def _put(v, idx, r):
    out = np.array(v)
    out[idx] = np.asarray(r)[: len(idx)]
    return out


class GridKernel:
    """``jit(vmap(kernel))`` over flat grid indices of the product of groups of ``sizes``
    (see the module docstring); groups given after those ``len(sizes)`` are per point
    (leading axis: the flat index), e.g. an earlier stage's outputs. ``shard``: split the index axis over the local devices
    (LAPACK-free kernels only). ``fallback``: recomputes the points whose last output
    (a "verified" flag) is False; it returns the other outputs, without the flag.

    Calls are dispatched (asynchronous) and collected later, so the host prepares the
    next call while the devices compute.

    ``programs``: a :class:`~.programs.ProgramCache` and the tag (sweep identity and
    stage) under which the kernel's traced program is stored, so that a later process
    skips tracing; with it, a call returns the list of the output's leaves.
    """

    def __init__(self, kernel: Callable, sizes, fallback: Callable | None = None, shard: bool = True,
                 programs: tuple | None = None, serial: bool = False):
        self.sizes = tuple(int(n) for n in sizes)
        self.serial = serial  # LAPACK calls: one call in flight at a time (see SAFE_CHUNK)
        ng = len(self.sizes)

        def at(point_kernel):
            def f(groups, i):  # groups past the grid's are indexed by the flat index itself
                multi = jnp.unravel_index(i, self.sizes)
                args = [jax.tree_util.tree_map(lambda a, m=m: a[m], g) for g, m in zip(groups[:ng], multi)]
                args += [jax.tree_util.tree_map(lambda a: a[i], g) for g in groups[ng:]]
                return point_kernel(*args)
            return jax.vmap(f, in_axes=(None, 0))

        devices = jax.local_devices()
        self.one = devices[0]
        self.mesh = None
        f = at(kernel)
        if shard and len(devices) > 1:
            from jax.sharding import Mesh, NamedSharding, PartitionSpec

            self.mesh = Mesh(np.array(devices), ("points",))
            f = jax.shard_map(f, mesh=self.mesh, in_specs=(PartitionSpec(), PartitionSpec("points")),
                              out_specs=PartitionSpec("points"), check_vma=False)  # loop carries start replicated
            self._replicated = NamedSharding(self.mesh, PartitionSpec())
            self._split = NamedSharding(self.mesh, PartitionSpec("points"))
        self.f = jax.jit(f)
        self.programs = programs
        self._calls: dict = {}  # call signature -> [stored program (None: self.f), key, called once]
        self._flat: dict = {}  # "kernel"/"fallback" -> (groups, leaves, treedef, signature)
        self._lock = threading.Lock()
        self.treedef = None  # of the kernel's output, known after the first call
        self.ref = jax.jit(at(fallback)) if fallback is not None else None

    @property
    def devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.size

    def put(self, groups):
        """The groups on the device(s): ``(for the kernel, for the fallback)``."""
        one = jax.device_put(groups, self.one)
        return (jax.device_put(groups, self._replicated) if self.mesh is not None else one), one

    def dispatch(self, placed, idx):
        if self.mesh is not None:
            idx = jax.device_put(idx, self._split)
        return self._call("kernel", self.f, placed[0], idx)

    def _call(self, which, f, groups, idx, compile_only=False):
        """``f(groups, idx)``, through the program cache if there is one. A stored program
        that fails on its first call (e.g. a payload XLA rejects) is removed and ``f`` runs.
        ``compile_only``: load and compile the program for this call, run nothing."""
        if self.programs is None:
            return None if compile_only else f(groups, idx)
        memo = self._flat.get(which)
        if memo is None or memo[0] is not groups:  # the same placed groups for a whole stage
            leaves, tree = jax.tree_util.tree_flatten(groups)
            memo = self._flat[which] = (groups, leaves, tree, (str(tree), tuple((x.shape, str(x.dtype)) for x in leaves)))
        _, leaves, tree, args = memo
        sig = (which, *args, idx.shape, str(idx.dtype))
        cache, tag = self.programs
        entry = self._calls.get(sig)
        if entry is not None and entry[2]:
            return None if compile_only else entry[0](leaves, idx)
        with self._lock:  # a prefetching thread (warm) may be compiling this very program
            if sig not in self._calls:
                from .programs import flat_program

                key = cache.key(tag, self.sizes, self.devices if which == "kernel" else 1, sig)
                self._calls[sig] = [cache.compile(flat_program(f, tree), key, leaves, idx), key, False]
            entry = self._calls[sig]
            if entry[0] is not None and not entry[2]:
                try:
                    out = entry[0].lower(leaves, idx).compile() if compile_only else entry[0](leaves, idx)
                except Exception:
                    cache.discard(entry[1])
                    entry[0] = None
                else:
                    entry[2] = True
                    return None if compile_only else out
        if compile_only:
            return None
        return f(groups, idx) if entry[0] is None else entry[0](leaves, idx)

    def warm(self, placed, n: int):
        """Load (or trace and export) the kernel's program for calls of ``n`` points and
        compile it (from the compilation cache), running nothing: e.g. in a thread while
        earlier stages run. (``jit``'s ahead-of-time compilation fills the cache its
        calls use.)"""
        idx = np.zeros(n, np.int64)
        if self.mesh is not None:
            idx = jax.device_put(idx, self._split)
        self._call("kernel", self.f, placed[0], idx, compile_only=True)

    def collect(self, placed, idx, out):
        """Numpy outputs of a dispatched call, unverified points recomputed (in calls of
        :data:`FALLBACK_CALL` points: one compiled shape)."""
        if self.programs is None:  # a stored program returns the leaves only
            self.treedef = jax.tree_util.tree_structure(out)
        out = [np.asarray(o) for o in jax.tree_util.tree_leaves(out)]
        if self.ref is None:
            return out
        *vals, good = out
        if good.all():
            return vals
        bad = np.flatnonzero(~good)
        size = FALLBACK_CALL
        for s in range(0, len(bad), size):
            part = bad[s:s + size]
            sel = idx[np.concatenate([part, np.full(size - len(part), part[0])])]
            fixed = self._call("fallback", self.ref, placed[1], sel)
            vals = [_put(v, part, r) for v, r in zip(vals, jax.tree_util.tree_leaves(fixed))]
        return vals


def padded_batches(todo, batch):
    """``(indices, count)`` per call: ``batch`` indices, the last call padded with its
    last index (one compiled shape)."""
    for s in range(0, len(todo), batch):
        idx = todo[s:s + batch]
        e = len(idx)
        if e < batch:
            idx = np.concatenate([idx, np.full(batch - e, idx[-1])])
        yield idx, e


def eval_grid(gk: GridKernel, placed, start, stop, batch, keep=None):
    """Outputs of ``gk`` on flat points ``start:stop`` in calls of ``batch`` indices.
    ``keep``: flat indices -> bool; only those points are evaluated, the others get 0
    (points where the quantity is undefined; they are stored masked)."""
    todo = np.arange(start, stop)
    if keep is not None:
        todo = todo[keep(todo)]
        if len(todo) == 0:
            todo = np.arange(start, start + 1)  # one call gives the output shapes
    if gk.serial:  # a kernel with LAPACK calls: never two calls in flight (XLA:CPU's batched LAPACK can deadlock)
        parts = [[o[:e] for o in gk.collect(placed, idx, gk.dispatch(placed, idx))]
                 for idx, e in padded_batches(todo, batch)]
    else:
        calls = [(idx, e, gk.dispatch(placed, idx)) for idx, e in padded_batches(todo, batch)]
        parts = [[o[:e] for o in gk.collect(placed, idx, out)] for idx, e, out in calls]
    cols = [np.concatenate(col, axis=0) for col in zip(*parts)]
    if keep is None:
        return cols
    full = []
    for c in cols:
        out = np.zeros((stop - start,) + c.shape[1:], c.dtype)
        out[todo - start] = c[: len(todo)]
        full.append(out)
    return full


def assemble(parts, sizes):
    """Concatenate per-chunk output lists into arrays of shape ``sizes + out_shape``."""
    out = [np.concatenate(col, axis=0) for col in zip(*parts)]
    return [o.reshape(tuple(sizes) + o.shape[1:]) for o in out]


_KERNELS: dict = {}  # (kernel, fallback, sizes, shard) -> GridKernel: module-level kernels compile once


def evaluate(kernel: Callable, groups, chunk: int = SAFE_CHUNK, *, fallback: Callable | None = None,
             shard: bool = False, batch: int | None = None, progress=None):
    """``kernel(*point_args)`` over the product grid of ``groups`` (see the module
    docstring): the kernel's outputs (its output structure; with a ``fallback``, the
    list of its outputs but the flag), each of shape ``sizes + out_shape``. ``progress``: called with each chunk's size. The
    compiled kernel is kept for the next call with the same kernel function and sizes."""
    sizes = grid_sizes(groups)
    key = (kernel, fallback, sizes, shard)
    gk = _KERNELS.pop(key, None) or GridKernel(kernel, sizes, fallback, shard)
    _KERNELS[key] = gk  # most recent last
    while len(_KERNELS) > 32:
        _KERNELS.pop(next(iter(_KERNELS)))
    placed = gk.put(groups)
    chunk, bounds = chunk_bounds(math.prod(sizes), chunk)
    parts = []
    for start, stop in bounds:
        parts.append(eval_grid(gk, placed, start, stop, batch or chunk))
        if progress is not None:
            progress(stop - start)
    out = assemble(parts, sizes)
    return out if fallback is not None else jax.tree_util.tree_unflatten(gk.treedef, out)

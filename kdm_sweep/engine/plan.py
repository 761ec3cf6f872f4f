"""A sweep's plan: its grids, its stages (:mod:`.stages`) and how they are chunked.

``vmap`` and ``jit`` are applied once per stage (:class:`~.batching.GridKernel`), over
fixed-size chunks of the flattened grid (the last chunk padded), so peak memory
follows the chunk size and each kernel compiles once. Chunks are the unit of
checkpointing (:mod:`.checkpoint`) and of distribution (:mod:`.distributed`). The
result (:func:`build_result`) and the size estimate (:func:`estimate_result_bytes`)
are both read off the stages' variable declarations.
"""

from __future__ import annotations

import functools
import hashlib
import math

import jax
import numpy as np

from ..io.config import SweepConfig, parse_sweep, selection_matrix
from ..io.result import BOOL_ATTRS, Result, Variable
from . import programs
from . import stages as st
from .batching import GridKernel, chunk_bounds, eval_grid

__all__ = ["Plan", "StageInputs", "build_result", "estimate_result_bytes", "DEFAULT_OMEGA", "LANES_PER_DEVICE"]

DEFAULT_OMEGA = np.logspace(-3, 4, 256)
# (point, ω) lanes per device in one call of the passivity kernel (measured best on
# XLA:CPU for W1 with 2 devices: 32k; 2x larger calls were ~1.9x slower: cache).
LANES_PER_DEVICE = 32768


def _grid(arrays):
    mesh = np.meshgrid(*arrays, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


class StageInputs:
    """What a stage's chunks read from earlier stages: the kinematics outputs, Assumption 1
    over (configuration, selection) (None before the conditions stage) and, for a stage
    with a ``prior``, that stage's outputs per point (flat)."""

    def __init__(self, kin, defined=None, prior=None):
        self.kin = st.Kinematics(*kin)
        self.defined = defined
        self.prior = None if prior is None else tuple(np.asarray(o) for o in prior)  # (points, ...) each


class Plan:
    """The grids and stages of one sweep.

    ``align``: chunk lengths are multiples of it (default: the local device count). A
    chunk's bounds must not depend on the process that computes it, so the Dask workers
    get the client's value (:mod:`.distributed`); calls inside a chunk are padded to a
    multiple of the computing process's own device count.
    """

    def __init__(self, cfg: SweepConfig, align: int | None = None):
        self.cfg = cfg
        self.align = int(align or jax.local_device_count())
        self.sha256 = hashlib.sha256(cfg.text.encode()).hexdigest()  # of the stored TOML (atlas cover)
        self.identity = cfg.identity  # + the robot's fingerprint: checkpoints, resume, Dask
        self.S = np.stack([selection_matrix(s) for s in cfg.selections])
        self.omega = cfg.omega if cfg.omega is not None else DEFAULT_OMEGA
        self.contacts = cfg.contact if cfg.contact is not None else np.zeros(1)
        self.K = np.asarray(cfg.stiffness) if cfg.stiffness is not None else np.ones(1)
        self.stages = [st.kinematics(cfg, self.contacts), st.conditions(), st.prop2(self.omega)]
        if (own := st.kind_conditions(cfg)) is not None:
            self.stages.append(own)
        if cfg.has_passivity:
            self.stages.append(st.passivity(cfg, self.omega))
            if cfg.exact_passivity:
                self.stages += [st.passivity_zeros(cfg, self.omega), st.passivity_exact(cfg, self.omega)]
        if cfg.has_closed_loop:
            self.stages.append(st.closed_loop(cfg))
        self._by_name = {s.name: s for s in self.stages}
        self._jit: dict[str, GridKernel] = {}
        self._placed: dict[str, tuple] = {}  # stage -> (key, device groups, inputs kept alive)
        self._program_tag = False  # programs.sweep_tag(cfg), computed on first use

    @functools.cached_property
    def Q(self) -> np.ndarray:
        """The configuration grid (points x n)."""
        return _grid([v for _, v in self.cfg.joint_axes])

    @functools.cached_property
    def G(self) -> np.ndarray:
        """The gain grid (points x 3: kp, ki, b)."""
        return _grid([v for _, v in self.cfg.gains])

    @classmethod
    def from_text(cls, text: str, align: int | None = None) -> "Plan":
        return cls(parse_sweep(text), align)

    def stage(self, name: str) -> st.Stage:
        return self._by_name[name]

    # grids ----------------------------------------------------------------
    def _group(self, axis: str, kin):
        return {"q": lambda: self.Q, "config": lambda: kin, "gains": lambda: self.G, "selection": lambda: self.S,
                "contact": lambda: np.arange(len(self.contacts)), "stiffness": lambda: self.K}[axis]()

    def groups(self, stage: st.Stage, kin=None, prior=None):
        """Host arrays of the axis groups of a stage (``kin``: the kinematics outputs), then
        its ``prior`` stage's outputs per point."""
        kin = st.Kinematics(*kin) if kin is not None else None
        out = [self._group(a, kin) for a in stage.axes]
        if stage.prior is not None:
            if prior is None:
                raise ValueError(f"stage {stage.name} needs the outputs of {', '.join(stage.prior)}")
            out.append(tuple(prior))
        return out

    def sizes(self, stage: st.Stage) -> tuple[int, ...]:
        return tuple(math.prod(self.shape(a)) for a in stage.axes)

    def dims(self, axis: str) -> tuple[str, ...]:
        """The coordinate dimensions of an axis group."""
        return tuple(j for j, _ in self.cfg.joint_axes) if axis in ("q", "config") else st.GROUP_DIMS[axis]

    def shape(self, axis: str) -> tuple[int, ...]:
        if axis in ("q", "config"):
            return tuple(len(v) for _, v in self.cfg.joint_axes)
        if axis == "gains":
            return tuple(len(v) for _, v in self.cfg.gains)
        return (len({"selection": self.S, "contact": self.contacts, "stiffness": self.K}[axis]),)

    # chunks and calls -------------------------------------------------------
    def jitted(self, stage: st.Stage) -> GridKernel:
        """The stage's :class:`GridKernel` (compiled once; sharded if LAPACK-free)."""
        if stage.name not in self._jit:
            cache = programs.default_cache()
            if cache is not None and self._program_tag is False:
                self._program_tag = programs.sweep_tag(self.cfg)
            tag = self._program_tag if cache is not None else None
            self._jit[stage.name] = GridKernel(
                stage.kernel, self.sizes(stage), stage.fallback, shard=stage.lapack_free,
                programs=None if not tag else (cache, f"{tag} {stage.name}"), serial=not stage.lapack_free)
        return self._jit[stage.name]

    def bounds(self, stage: st.Stage):
        """Chunks of a stage: ``run.chunk_size`` points, times the stage's chunk factor if it
        is LAPACK-free (no LAPACK hang to guard against, little memory per point)."""
        return chunk_bounds(math.prod(self.sizes(stage)), self.cfg.chunk_size * stage.chunk_factor, self.align)

    def total_points(self) -> int:
        return sum(math.prod(self.sizes(s)) for s in self.stages)

    def batch(self, stage: st.Stage) -> int | None:
        """Points per jitted call. A kernel over every ω of a point runs while loops to the
        slowest lane of the call: calls of about ``LANES_PER_DEVICE`` (point, ω) lanes per
        device keep them in cache and short. A stage without ω: ``stages.CALL_POINTS``, or
        None (the whole chunk)."""
        ndev = jax.local_device_count()
        if stage.gate is not None:  # few points per chunk: short calls, not padded to the chunk
            return max(ndev, st.GATED_CALL // ndev * ndev)
        if stage.lanes is None:
            b = st.CALL_POINTS.get(stage.name) if stage.lapack_free else None
            if b is None:
                return None
            return max(ndev, min(b, self.bounds(stage)[0]) // ndev * ndev)
        chunk, _ = self.bounds(stage)
        per_dev = max(1, LANES_PER_DEVICE // max(1, stage.lanes))
        b = min(chunk, ndev * per_dev, self.cfg.chunk_size)
        return max(ndev, b // ndev * ndev)  # the sharded point axis: a multiple of the devices

    def call_size(self, stage: st.Stage) -> int:
        """Points per call of a chunk: :meth:`batch` (or the chunk), a multiple of the devices."""
        ndev = jax.local_device_count()
        chunk, _ = self.bounds(stage)
        return -(-(self.batch(stage) or chunk) // ndev) * ndev

    def keep(self, stage: st.Stage, defined, prior=None):
        """Flat indices -> bool: the points of a ``defined_only`` stage where Assumption 1
        holds (``defined``: (configuration, selection)); elsewhere they are undefined and
        stored masked, so they are not computed. A gated stage also needs its ``prior``
        output ``gate`` nonzero there."""
        gate = None if stage.gate is None or prior is None else np.asarray(prior[stage.gate]) != 0
        if (defined is None or not stage.defined_only) and gate is None:
            return None
        sizes = self.sizes(stage)
        if defined is not None and stage.defined_only:
            ic, isel = stage.axes.index("config"), stage.axes.index("selection")
            defined = np.asarray(defined, bool).reshape(sizes[ic], sizes[isel])
        else:
            defined = None

        def keep(idx):
            if defined is None:
                ok = np.ones(len(idx), bool)
            else:
                multi = np.unravel_index(idx, sizes)
                ok = defined[multi[ic], multi[isel]]
            return ok if gate is None else ok & gate[idx]
        return keep

    def run_chunk(self, stage, k: int, inputs: StageInputs | None = None):
        """The outputs of chunk ``k`` of a stage (a list of numpy arrays)."""
        stage = self.stage(stage) if isinstance(stage, str) else stage
        chunk, bounds = self.bounds(stage)
        start, stop = bounds[k]
        defined = inputs.defined if inputs is not None else None
        prior = inputs.prior if inputs is not None else None
        gk = self.jitted(stage)
        keep = self.keep(stage, defined, prior)
        out = eval_grid(gk, self._place(stage, inputs), start, stop, self.call_size(stage), keep)
        if stage.gate is None or prior is None:
            return out
        idx = np.arange(start, stop)
        run = keep(idx)
        fill = stage.skipped(tuple(np.asarray(p)[idx] for p in prior))
        if stage.host is not None:  # the NumPy step, on the computed points only
            done = stage.host([o[run] for o in out]) if run.any() else None
            out = [np.array(f) for f in fill]
            if done is not None:
                for o, d in zip(out, done):
                    o[run] = d
            return out
        return [np.where(run.reshape((-1,) + (1,) * (o.ndim - 1)), o, np.asarray(f, o.dtype).reshape(o.shape))
                for o, f in zip(out, fill)]

    def _place(self, stage, inputs):
        """The stage's groups on the device(s), once per stage and inputs."""
        key = (stage.name, id(inputs))
        if self._placed.get(stage.name, (None,))[0] != key:
            kin, prior = (inputs.kin, inputs.prior) if inputs is not None else (None, None)
            self._placed[stage.name] = (key, self.jitted(stage).put(self.groups(stage, kin, prior)), inputs)
        return self._placed[stage.name][1]

    def prefetch(self, inputs, pool):
        """Submit to ``pool`` (threads) the loading of the stored programs of the later
        LAPACK-free stages that read only ``inputs`` (the kinematics outputs), so that XLA
        loads their executables while the earlier stages run; returns the futures.
        Without a program store nothing is submitted (tracing would hold the GIL)."""
        futures = []
        for stage in self.stages:
            if stage.name == "kinematics" or not stage.lapack_free or stage.prior is not None:
                continue
            gk = self.jitted(stage)
            if gk.programs is None:
                continue
            futures.append(pool.submit(gk.warm, self._place(stage, inputs), self.call_size(stage)))
        return futures

    # the result -------------------------------------------------------------
    def variable_shape(self, stage: st.Stage) -> tuple[int, ...]:
        return tuple(s for a in stage.axes for s in self.shape(a))

    def variable_dims(self, stage: st.Stage) -> tuple[str, ...]:
        return tuple(d for a in stage.axes for d in self.dims(a))


def _undefined(plan: Plan, stage: st.Stage, defined) -> np.ndarray:
    """True where Assumption 1 fails, over the stage's full shape."""
    sizes = plan.sizes(stage)
    ic, isel = stage.axes.index("config"), stage.axes.index("selection")
    shape = [1] * len(sizes)
    shape[ic], shape[isel] = sizes[ic], sizes[isel]
    und = (~np.asarray(defined, bool)).reshape(sizes[ic], sizes[isel])
    if ic > isel:
        und = und.T
    return np.broadcast_to(und.reshape(shape), sizes).reshape(plan.variable_shape(stage))


NONFINITE_PREFIX = "nonfinite_"


def build_result(plan: Plan, out: dict, timings: dict) -> Result:
    """The :class:`Result` from each stage's outputs (``out[stage name]``) and its
    variable declarations. A float output that is not finite at a defined point (a
    floating-point fault inside a kernel, e.g. inputs at the edge of float64) is masked
    there, and ``nonfinite_<stage>`` (int8 flag, the stage's dims; only where it happens)
    stores where: a per-point status, never an exception."""
    cfg, robot = plan.cfg, plan.cfg.robot
    defined = out["conditions"][0]
    variables = {}
    for stage in plan.stages:
        dims, shape = plan.variable_dims(stage), plan.variable_shape(stage)
        undefined = _undefined(plan, stage, defined) if stage.defined_only else None
        fault = None  # points where a masked float output is not finite though defined
        datas = [np.asarray(out[stage.name][spec.output]).reshape(shape).astype(spec.dtype)
                 for spec in stage.variables]
        for spec, data in zip(stage.variables, datas):
            if spec.masked and np.issubdtype(data.dtype, np.floating):
                bad = ~np.isfinite(data) if undefined is None else (~np.isfinite(data) & ~undefined)
                if bad.any():
                    fault = bad if fault is None else (fault | bad)
        for spec, data in zip(stage.variables, datas):
            mask = None
            if undefined is not None and spec.masked:
                mask = undefined
            if fault is not None and spec.masked:  # every output of the stage there: verdicts too
                mask = fault if mask is None else (mask | fault)
            if undefined is not None and spec.undefined_code is not None:
                data = np.where(undefined, spec.undefined_code, data).astype(spec.dtype)
            variables[spec.name] = Variable(dims, data, dict(spec.attrs), mask)
        if fault is not None:
            variables[NONFINITE_PREFIX + stage.name] = Variable(dims, fault.astype("i1"), dict(
                BOOL_ATTRS, long_name=f"1: an output of stage {stage.name} was not finite here (masked)"), None)

    coords: dict[str, tuple[np.ndarray, dict]] = {}
    for (j, v), t in zip(cfg.joint_axes, robot.active_types):
        coords[j] = (v, {"units": "rad" if t == "revolute" else "m", "kind": "joint"})
    units = {"kp": "1", "ki": "1/s", "b": "N m s/rad"}
    for g, v in cfg.gains:
        coords[g] = (v, {"units": units[g], "kind": "gain"})
    coords["selection"] = (np.array(cfg.selections, dtype=object), {"kind": "selection"})
    if cfg.has_closed_loop:
        coords["contact"] = (np.asarray(cfg.contact), {"units": "m", "kind": "contact",
                                                       "long_name": robot.contact_label()})
        coords["stiffness"] = (np.asarray(cfg.stiffness), {"units": "N/m", "kind": "stiffness"})
    if cfg.has_passivity:
        coords["omega"] = (np.asarray(plan.omega), {"units": "rad/s", "kind": "frequency"})
    attrs = {
        "name": cfg.name, "robot": cfg.model, "controller": cfg.kind,
        "expression_point": cfg.point if isinstance(cfg.point, str) else f"distance_from_tip={cfg.point}",
        "expression_frame": cfg.frame, "joints": ",".join(j for j, _ in cfg.joint_axes), "n": cfg.n,
        "rotational_stiffness": cfg.rotational_stiffness, "damping": cfg.damping,
        "rotational_damping": cfg.rotational_damping, "sweep_sha256": plan.sha256,
    }
    if robot.fingerprint():
        attrs["robot_sha256"] = robot.fingerprint()
    for k, v in robot.landmarks().items():
        attrs[f"landmark_{k}"] = v
    return Result(coords, variables, attrs, timings)


def estimate_result_bytes(cfg: SweepConfig) -> int:
    """Bytes of the stored variables (uncompressed), from the stages' declarations alone."""
    plan = Plan(cfg, align=1)
    return int(sum(math.prod(plan.variable_shape(s)) * sum(v.itemsize for v in s.variables) for s in plan.stages))


def estimate_disk_bytes(cfg: SweepConfig, extras: int = 0) -> dict:
    """What a run of ``cfg`` puts on the output's file system at its peak (the moment the
    result file is written beside the finished chunk files), from the stages'
    declarations alone (no grid is built, nothing is traced or computed):

    - ``chunks``: the chunk files of ``OUT.h5.parts/``, exactly as :mod:`.checkpoint`
      writes them (``np.savez``, uncompressed): every output of every stage over its
      whole grid (the kinematics outputs J, M, the contact offsets; the exact test's
      breakpoints, which the result does not keep), each file rounded up to whole
      4 KiB blocks;
    - ``final``: the result file: the variables gzip-compressed (by a typical factor:
      ``f8`` 0.45, one-byte flags 0.05; measured on the shipped sweeps: 0.005-0.9 for f8,
      the spectral abscissa, which dominates, 0.07-0.67; under 0.05 for flags), the
      coordinates raw, 3.9 kB of HDF5 metadata per dataset (measured), the sweep text;
      plus ``extras``, the atlas extras' bytes (the caller's estimate: the apps layer
      computes them);
    - ``total``: their sum, the free space a run needs; ``chunk_files``: how many.

    Within 1.3x of the measured sizes on the shipped sweeps (tests/test_disk_faults.py).
    """
    block = 4096  # file-system allocation unit: a chunk file takes whole blocks
    npz_member, npz_file = 330, 22  # zip64 local + central headers and the .npy header per array; end record
    h5_dataset, h5_file = 3900, 2048  # per dataset: object header, attributes, chunk index, scale references
    squeeze = {1: 0.05, 8: 0.45}  # gzip level 4 on a stored variable, by item size (others: 1.0)
    plan = Plan(cfg, align=1)
    ndev = max(1, int(jax.local_device_count()))

    def out_shapes(stage):
        """(per-point shape, item size) of each output a chunk file of ``stage`` holds."""
        if stage.name == "kinematics":
            n, c = cfg.n, len(plan.contacts)
            return [((6, n), 8), ((n, n), 8), ((c, 3), 8), ((), 8), ((), 1)]
        if stage.skipped is not None and stage.prior is not None:  # its outputs where not computed
            prior = []
            for name in stage.prior:
                prior += [np.zeros((1,) + s, "f8" if k == 8 else "b1") for s, k in shapes[name]]
            return [(np.shape(a)[1:], np.asarray(a).itemsize) for a in stage.skipped(tuple(prior))]
        outs = {v.output: ((), v.itemsize) for v in stage.variables}
        if stage.name == "passivity" and cfg.exact_passivity:  # + the refined index and its omega
            outs.update({3: ((), 8), 4: ((), 8)})
        return [outs.get(i, ((), 8)) for i in range(max(outs, default=-1) + 1)]

    shapes, chunks, files = {}, 0, 1  # the manifest
    for stage in plan.stages:
        shapes[stage.name] = outs = out_shapes(stage)
        total = math.prod(plan.sizes(stage))
        chunk = max(1, min(cfg.chunk_size * stage.chunk_factor, total))
        chunk = -(-chunk // ndev) * ndev
        n_full, last = divmod(total, chunk)
        per_point = sum(math.prod(s) * k for s, k in outs)

        def file_bytes(m):
            raw = m * per_point + len(outs) * npz_member + npz_file
            return -(-raw // block) * block

        chunks += n_full * file_bytes(chunk) + (file_bytes(last) if last else 0)
        files += n_full + (1 if last else 0)
    chunks += block

    final = h5_file + len(cfg.text.encode())
    n_sets = 0
    for stage in plan.stages:
        points = math.prod(plan.variable_shape(stage))
        for v in stage.variables:
            final += int(points * v.itemsize * squeeze.get(v.itemsize, 1.0))
            n_sets += 1
    coords = [len(v) * 8 for _, v in cfg.joint_axes] + [len(v) * 8 for _, v in cfg.gains]
    coords.append(sum(len(s) + 16 for s in cfg.selections))
    if cfg.has_closed_loop:
        coords += [len(plan.contacts) * 8, len(plan.K) * 8]
    if cfg.has_passivity:
        coords.append(len(plan.omega) * 8)
    final += sum(coords) + (n_sets + len(coords)) * h5_dataset + int(extras)
    return {"final": int(final), "chunks": int(chunks), "chunk_files": int(files), "total": int(final + chunks)}

"""The sweep engine: grids, chunked ``jit(vmap(kernel))``, masks, results as data.

Each quantity is computed only over the axes it depends on (SPEC §8):

==========================  ==============================================
configuration               J, M, expression point, contact offsets r, rank J
configuration × selection   assumption1, c1_holds, c1_residual
configuration × gains       prop2_analytic, prop2_numeric, prop2_margin
conf × gains × selection    passivity_index, passivity_omega, passive
 … × contact × stiffness    spectral_abscissa, stability_class
==========================  ==============================================

A :class:`Plan` turns a validated sweep into *stages*; each stage is a per-point
kernel over the product of some axis groups. ``vmap`` and ``jit`` are applied once
per stage, over fixed-size chunks of the flattened grid (the last chunk is
padded), so peak memory follows the chunk size and each kernel compiles once.
Chunks are the unit of checkpointing (:mod:`kdm_sweep.checkpoint`) and of
distribution (:mod:`kdm_sweep.distributed`).
"""

from __future__ import annotations

import hashlib
import math
import sys
import time
from dataclasses import dataclass, field
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import admittance as adm
from . import closed_loop as cl
from . import hurwitz
from . import conditions as cond
from . import passivity as pas
from . import spectral
from .config import SweepConfig, parse_sweep, selection_matrix

DEFAULT_OMEGA = np.logspace(-3, 4, 256)
# Points per jit(vmap) call. jaxlib's batched LAPACK kernels split large batches over the
# XLA:CPU intra-op pool; several of them running side by side sporadically never finish
# (docs/notes.md). At 512 points per call that was never seen; at 4096 it was.
SAFE_CHUNK = 512
# (point, ω) lanes per device in one call of the passivity kernel (measured best on
# XLA:CPU for W1 with 2 devices: 32k; 2x larger calls were ~1.9x slower: cache).
LANES_PER_DEVICE = 32768
# Chunk length of the LAPACK-free stages, in units of run.chunk_size (the SAFE_CHUNK
# limit is about batched LAPACK). Measured on W1/W2 (2 host devices): 16,384 force
# closed-loop systems per call (kdm_sweep.hurwitz), whole chunks for the cheap per-point
# stages; passivity chunks hold several calls, dispatched ahead of the host's work.
STAGE_CHUNK_FACTOR = {"kinematics": 8, "conditions": 32, "prop2": 8, "passivity": 4, "closed_loop": 32}


@dataclass
class Variable:
    dims: tuple[str, ...]
    data: np.ndarray
    attrs: dict = field(default_factory=dict)
    mask: np.ndarray | None = None  # True where undefined (stored as _FillValue)


@dataclass
class Result:
    """Coordinates (ordered), variables and root attributes of a finished sweep."""

    coords: dict[str, tuple[np.ndarray, dict]]
    variables: dict[str, Variable]
    attrs: dict
    timings: dict = field(default_factory=dict)


class Progress:
    """A tqdm bar with ETA on a terminal; silent otherwise. Records stage timings."""

    def __init__(self, total: int, enabled: bool | None = None):
        if enabled is None:
            enabled = sys.stderr.isatty()
        self.bar = None
        self.timings: dict[str, float] = {}
        self._current, self._t = None, time.perf_counter()
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, unit="pt", unit_scale=True, dynamic_ncols=True, leave=False)

    def stage(self, name):
        now = time.perf_counter()
        if self._current is not None:
            self.timings[self._current] = self.timings.get(self._current, 0.0) + now - self._t
        self._current, self._t = name, now
        if self.bar is not None and name:
            self.bar.set_description(name)

    def update(self, k: int):
        if self.bar is not None:
            self.bar.update(k)

    def close(self):
        self.stage(None)
        if self.bar is not None:
            self.bar.close()


# --------------------------------------------------------------------------- chunks
def grid_sizes(groups) -> tuple[int, ...]:
    return tuple(int(jax.tree_util.tree_leaves(g)[0].shape[0]) for g in groups)


def chunk_bounds(total: int, chunk_size: int):
    """``[(start, stop), ...]`` covering ``range(total)``; the chunk length is fixed, a
    multiple of the number of local devices (the point axis is sharded over them)."""
    ndev = jax.local_device_count()
    chunk = max(1, min(chunk_size, total))
    chunk = -(-chunk // ndev) * ndev
    return chunk, [(s, min(s + chunk, total)) for s in range(0, total, chunk)]


def compile_points(kernel: Callable, fallback: Callable | None = None, shard: bool = True) -> Callable:
    """``jit(vmap(kernel))`` over a leading point axis; with several local devices that
    axis is split over them with ``shard_map`` (the length must be a multiple) unless
    ``shard`` is False (kernels with LAPACK calls: they run on the default device).

    ``fallback``: the kernel's last output is a per-point "verified" flag; the points of a
    call where it is False are recomputed by ``jit(vmap(fallback))`` (same outputs, no
    flag) on one device, outside the sharded call: XLA:CPU can deadlock when large
    batched LAPACK calls run on several devices at once (docs/notes.md).
    """
    f = jax.vmap(kernel)
    devices = jax.local_devices()
    if shard and len(devices) > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        spec = PartitionSpec("points")
        mesh = Mesh(np.array(devices), ("points",))
        sharded = jax.jit(jax.shard_map(f, mesh=mesh, in_specs=spec, out_specs=spec,
                                        check_vma=False))  # while-loop carries start replicated
        placement = NamedSharding(mesh, spec)

        def f(*args):  # host data straight to its shards (an array on one device first: ~2x slower)
            return sharded(*jax.device_put(args, placement))
    else:
        f = jax.jit(f)
    if fallback is None:
        return f
    ref = jax.jit(jax.vmap(fallback))

    def checked(*args):
        *vals, good = f(*args)
        good = np.asarray(good)
        if good.all():
            return vals
        bad = np.flatnonzero(~good)
        size = 1 << int(np.ceil(np.log2(len(bad))))  # few compiled shapes
        idx = np.concatenate([bad, np.full(size - len(bad), bad[0])])
        fixed = ref(*jax.tree_util.tree_map(lambda a: np.asarray(a)[idx], args))
        return [_put(v, bad, r) for v, r in zip(vals, fixed)]

    return checked


def _put(v, idx, r):
    out = np.array(v)
    out[idx] = np.asarray(r)[: len(idx)]
    return out


class GridKernel:
    """``jit(vmap(kernel))`` over *flat grid indices*: the axis-group arrays stay on the
    device (replicated) and each point's slices are gathered there, so a call moves only
    its indices. With several local devices the index axis is split over them with
    ``shard_map`` unless ``shard`` is False (kernels with LAPACK calls run on one device).

    ``fallback``: as in :func:`compile_points` (last output a "verified" flag; the points
    where it is False are recomputed on one device outside the sharded call).
    Calls are dispatched (asynchronous) and collected later, so the host prepares the
    next call while the devices compute.
    """

    def __init__(self, kernel: Callable, sizes, fallback: Callable | None = None, shard: bool = True):
        self.sizes = tuple(int(n) for n in sizes)

        def at(point_kernel):
            def f(groups, i):
                multi = jnp.unravel_index(i, self.sizes)
                return point_kernel(*[jax.tree_util.tree_map(lambda a, m=m: a[m], g) for g, m in zip(groups, multi)])
            return jax.vmap(f, in_axes=(None, 0))

        devices = jax.local_devices()
        self.one = devices[0]
        self.mesh = None
        f = at(kernel)
        if shard and len(devices) > 1:
            from jax.sharding import Mesh, NamedSharding, PartitionSpec

            self.mesh = Mesh(np.array(devices), ("points",))
            f = jax.shard_map(f, mesh=self.mesh, in_specs=(PartitionSpec(), PartitionSpec("points")),
                              out_specs=PartitionSpec("points"), check_vma=False)
            self._replicated = NamedSharding(self.mesh, PartitionSpec())
            self._split = NamedSharding(self.mesh, PartitionSpec("points"))
        self.f = jax.jit(f)
        self.ref = jax.jit(at(fallback)) if fallback is not None else None

    def put(self, groups):
        """The groups on the device(s): ``(for the kernel, for the fallback)``."""
        one = jax.device_put(groups, self.one)
        return (jax.device_put(groups, self._replicated) if self.mesh is not None else one), one

    def dispatch(self, placed, idx):
        if self.mesh is not None:
            idx = jax.device_put(idx, self._split)
        return self.f(placed[0], idx)

    def collect(self, placed, idx, out):
        """Numpy outputs of a dispatched call, unverified points recomputed."""
        out = [np.asarray(o) for o in jax.tree_util.tree_leaves(out)]
        if self.ref is None:
            return out
        *vals, good = out
        if good.all():
            return vals
        bad = np.flatnonzero(~good)
        size = 1 << int(np.ceil(np.log2(len(bad))))  # few compiled shapes
        sel = idx[np.concatenate([bad, np.full(size - len(bad), bad[0])])]
        fixed = self.ref(placed[1], sel)
        return [_put(v, bad, r) for v, r in zip(vals, jax.tree_util.tree_leaves(fixed))]


def _padded_batches(todo, batch):
    """``(indices, count)`` per call: ``batch`` indices, the last call padded with its
    last index (one compiled shape)."""
    for s in range(0, len(todo), batch):
        idx = todo[s:s + batch]
        e = len(idx)
        if e < batch:
            idx = np.concatenate([idx, np.full(batch - e, idx[-1])])
        yield idx, e


def eval_grid(gk: GridKernel, placed, start, stop, batch, keep=None):
    """Outputs of :class:`GridKernel` ``gk`` on flat points ``start:stop`` in calls of
    ``batch`` indices. ``keep``: flat indices -> bool; only those points are evaluated,
    the others get 0 (points where the quantity is undefined; they are stored masked)."""
    todo = np.arange(start, stop)
    if keep is not None:
        todo = todo[keep(todo)]
        if len(todo) == 0:
            todo = np.arange(start, start + 1)  # one call gives the output shapes
    calls = [(idx, e, gk.dispatch(placed, idx)) for idx, e in _padded_batches(todo, batch)]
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


def eval_chunk(fn, groups, sizes, start, stop, chunk, batch=None):
    """Outputs of the jitted per-point ``fn`` on flat points ``start:stop`` (host-side
    gather), in calls of ``batch`` points (default ``chunk``), the last one padded."""
    parts = []
    for idx, e in _padded_batches(np.arange(start, stop), batch or chunk):
        multi = np.unravel_index(idx, sizes)
        args = [jax.tree_util.tree_map(lambda a, m=m: a[m], g) for g, m in zip(groups, multi)]
        parts.append([np.asarray(r)[:e] for r in jax.tree_util.tree_leaves(fn(*args))])
    return [np.concatenate(col, axis=0) for col in zip(*parts)]


def assemble(parts, sizes):
    """Concatenate per-chunk output lists into arrays of shape ``sizes + out_shape``."""
    out = [np.concatenate(col, axis=0) for col in zip(*parts)]
    return [o.reshape(tuple(sizes) + o.shape[1:]) for o in out]


def map_grid(kernel: Callable, groups, chunk_size: int, progress: Progress | None = None):
    """Evaluate ``kernel(*point_args)`` over the product grid of ``groups``.

    ``groups[g]`` is a pytree of arrays with a common leading axis (the points of
    axis group g); the kernel takes one slice of each. Returns the outputs (a list,
    in the order of the kernel's flattened outputs) with shape ``sizes + out_shape``.
    """
    sizes = grid_sizes(groups)
    chunk, bounds = chunk_bounds(math.prod(sizes), chunk_size)
    fn = jax.jit(jax.vmap(kernel))
    parts = []
    for start, stop in bounds:
        parts.append(eval_chunk(fn, groups, sizes, start, stop, chunk))
        if progress is not None:
            progress.update(stop - start)
    return assemble(parts, sizes)


def _grid(arrays):
    mesh = np.meshgrid(*arrays, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)


def _gain_matrices(g, n):
    eye = jnp.eye(n)
    return g[0] * eye, g[1] * eye, g[2] * eye  # Kp, Ki, B


# --------------------------------------------------------------------------- the plan
class Plan:
    """The stages of one sweep: per-point kernels and the axis groups they run over."""

    def __init__(self, cfg: SweepConfig):
        self.cfg = cfg
        self.sha256 = hashlib.sha256(cfg.text.encode()).hexdigest()
        self.Q = _grid([v for _, v in cfg.joint_axes])
        self.G = _grid([v for _, v in cfg.gains])
        self.S = np.stack([selection_matrix(s) for s in cfg.selections])
        self.omega = cfg.omega if cfg.omega is not None else DEFAULT_OMEGA
        self.contacts = cfg.contact if cfg.contact is not None else np.zeros(1)
        self.K = np.asarray(cfg.stiffness) if cfg.stiffness is not None else np.ones(1)
        self.stages = ["kinematics", "conditions", "prop2"]
        if cfg.has_passivity:
            self.stages.append("passivity")
        if cfg.has_closed_loop:
            self.stages.append("closed_loop")
        self._jit: dict[str, GridKernel] = {}
        self._placed: dict[str, tuple] = {}  # stage -> (key, device groups, inputs kept alive)

    @classmethod
    def from_text(cls, text: str) -> "Plan":
        return cls(parse_sweep(text))

    # kernels --------------------------------------------------------------
    def kernel(self, stage: str) -> Callable:
        cfg, robot, n = self.cfg, self.cfg.robot, self.cfg.n
        om, ct = jnp.asarray(self.omega), jnp.asarray(self.contacts)
        if stage == "kinematics":
            def kin(q):
                J = robot.jacobian(q, cfg.point, cfg.frame)
                M = robot.inertia(q)
                M = 0.5 * (M + M.T)
                p = robot.expression_point(q, cfg.point)
                r = jax.vmap(lambda c: robot.contact_point(q, c) - p)(ct)
                if cfg.frame == "tool":  # offsets in the Jacobian's axes
                    r = r @ robot.tool_pose(q)[1]
                return J, M, r, cond.sigma_max_sym(M), cond.full_column_rank(J)
            return kin
        if stage == "conditions":
            return lambda kin, S: (cond.assumption1(kin[0], S, j_full=kin[4]), cond.c1_holds(kin[0], S),
                                   cond.c1_residual(kin[0], S))
        if stage == "prop2":
            def prop2(kin, g):  # + verified flag: prop2_reference where False
                M = kin[1]
                Kp, Ki, B = _gain_matrices(g, n)
                num, good = pas.joint_torque_passivity_fast(M, B, Kp, Ki, om)
                return cond.prop2_analytic(M, B, Kp, Ki), num, cond.prop2_margin(M, g[2], g[0], g[1]), good
            return prop2
        if stage == "prop2_reference":  # Property 1 on Y_tau by eigvalsh (compile_points fallback)
            def prop2_reference(kin, g):
                M = kin[1]
                Kp, Ki, B = _gain_matrices(g, n)
                _, _, num = pas.joint_torque_passivity(M, B, Kp, Ki, om)
                return cond.prop2_analytic(M, B, Kp, Ki), num, cond.prop2_margin(M, g[2], g[0], g[1])
            return prop2_reference
        if stage == "passivity":
            def passivity(kin, g, S):
                J, M = kin[0], kin[1]
                Kp, Ki, B = _gain_matrices(g, n)
                kind, extra = cfg.kind, self._extra(J, S, Kp)
                if kind == "joint_torque":
                    return pas.joint_torque_passivity(M, B, Kp, Ki, om)
                if kind == "velocity":
                    return pas.velocity_passivity(J, M, B, Kp, Ki, om)
                if kind == "damping_force":
                    return pas.damping_force_passivity(J, M, B, Kp, Ki, extra, om)
                if kind == "damping_velocity":
                    return pas.damping_velocity_passivity(J, M, B, Kp, Ki, extra, om)
                return pas.force_passivity_fast(J, M, B, Kp, Ki, S, om)  # + verified flag
            return passivity
        if stage == "passivity_reference":  # force control by eigvalsh (compile_points fallback)
            def passivity_reference(kin, g, S):
                Kp, Ki, B = _gain_matrices(g, n)
                return pas.force_passivity_reference(kin[0], kin[1], B, Kp, Ki, S, om)
            return passivity_reference
        if stage == "closed_loop":
            De = cl.environment_matrix(cfg.damping, cfg.rotational_damping)

            def closed(kin, g, S, ci, k):
                J, M, R = kin[0], kin[1], kin[2]
                Kp, Ki, B = _gain_matrices(g, n)
                Ke = cl.environment_matrix(k, cfg.rotational_stiffness)
                kind, extra, r = cfg.kind, self._extra(J, S, Kp), R[ci]
                if kind == "velocity":
                    A = cl.velocity_state_matrix(J, M, B, Kp, Ki, r, Ke, De)
                elif kind == "damping_force":
                    A = cl.damping_force_state_matrix(J, M, B, Kp, Ki, extra, r, Ke, De)
                elif kind == "damping_velocity":
                    A = cl.damping_velocity_state_matrix(J, M, B, Kp, Ki, extra, r, Ke, De)
                else:  # force; joint_torque measures J^T w_e, i.e. S = I
                    S_eff = jnp.eye(6) if kind == "joint_torque" else S
                    # characteristic polynomial + Routh tests, no eig (kdm_sweep.hurwitz)
                    alpha, _, cls = hurwitz.force_abscissa_class(J, M, B, Kp, Ki, S_eff, r, Ke, De)
                    return alpha, cls
                alpha, lam = cl.spectral_abscissa(A)
                return alpha, cl.stability_class(alpha, lam)
            return closed
        raise KeyError(stage)

    def _extra(self, J, S, Kp):
        """``P = J^T 𝒟 J̃`` (damping_force) or ``W = J̃^-1 𝒟_-1`` (damping_velocity)."""
        p = dict(self.cfg.controller)
        if self.cfg.kind == "damping_force":
            if p["dissipation"] == "eq40":
                return adm.damping_matrix_eq40(J, jnp.diag(jnp.asarray(p["damper"])))
            return adm.damping_matrix_eq43(J, S, p["damper_reduced"])
        if self.cfg.kind == "damping_velocity":
            if p["inverse_damping"] == "selection":  # 𝒟_-1 = a R: W = a J̃^-1 R = a pinv(S J)
                return p["a"] * jnp.linalg.pinv(S @ J)
            A = jnp.asarray(p["A"]) if "A" in p else p["a"] * jnp.linalg.inv(Kp)  # (48), (50)
            return adm.inverse_damping_eq48(J, A)
        return None

    def jitted(self, stage: str) -> GridKernel:
        """The stage's :class:`GridKernel` (compiled once; sharded if LAPACK-free)."""
        if stage not in self._jit:
            ref = {"prop2": "prop2_reference"}
            if self.cfg.kind == "force":
                ref["passivity"] = "passivity_reference"
            fallback = self.kernel(ref[stage]) if stage in ref else None
            self._jit[stage] = GridKernel(self.kernel(stage), self.sizes(stage), fallback,
                                          shard=self.lapack_free(stage))
        return self._jit[stage]

    def lapack_free(self, stage: str) -> bool:
        """Whether the stage's compiled kernel has no LAPACK call, so it may be sharded
        over several host devices (tests/test_sweep.py checks this against the HLO)."""
        if stage == "passivity":
            return self.cfg.kind == "force" and self.cfg.n <= spectral.MAX_N
        if stage == "closed_loop":
            return self.cfg.kind in ("force", "joint_torque")
        return True

    def groups(self, stage: str, kin=None):
        """Host arrays of the axis groups of a stage (``kin``: the kinematics outputs)."""
        if stage == "kinematics":
            return [self.Q]
        kin = tuple(kin)
        return {"conditions": lambda: [kin, self.S],
                "prop2": lambda: [kin, self.G],
                "passivity": lambda: [kin, self.G, self.S],
                "closed_loop": lambda: [kin, self.G, self.S, np.arange(len(self.contacts)), self.K]}[stage]()

    def sizes(self, stage: str) -> tuple[int, ...]:
        Nc, Ng, Ns = len(self.Q), len(self.G), len(self.S)
        return {"kinematics": (Nc,), "conditions": (Nc, Ns), "prop2": (Nc, Ng),
                "passivity": (Nc, Ng, Ns), "closed_loop": (Nc, Ng, Ns, len(self.contacts), len(self.K))}[stage]

    def bounds(self, stage: str):
        """Chunks of a stage: ``run.chunk_size`` points, times ``STAGE_CHUNK_FACTOR`` for
        the LAPACK-free stages (no LAPACK hang to guard against, little memory per point)."""
        size = self.cfg.chunk_size
        if self.lapack_free(stage):
            size *= STAGE_CHUNK_FACTOR[stage]
        return chunk_bounds(math.prod(self.sizes(stage)), size)

    def total_points(self) -> int:
        return sum(math.prod(self.sizes(s)) for s in self.stages)

    def batch(self, stage: str) -> int | None:
        """Points per jitted call. The passivity kernel evaluates every ω of a point, in
        while loops that run to the slowest lane of the call: calls of about
        ``LANES_PER_DEVICE`` (point, ω) lanes per device keep them in cache and short."""
        if stage not in ("passivity", "prop2"):
            return None
        ndev = jax.local_device_count()
        chunk, _ = self.bounds(stage)
        per_dev = max(1, LANES_PER_DEVICE // max(1, len(self.omega)))
        b = min(chunk, ndev * per_dev, self.cfg.chunk_size)
        return max(ndev, b // ndev * ndev)  # the sharded point axis: a multiple of the devices

    def keep(self, stage: str, defined):
        """Flat indices -> bool: the points of the passivity and closed-loop stages where
        Assumption 1 holds (``defined``: (configuration, selection)); elsewhere they are
        undefined and stored masked, so they are not computed."""
        if defined is None or stage not in ("passivity", "closed_loop"):
            return None
        sizes = self.sizes(stage)
        defined = np.asarray(defined, bool).reshape(sizes[0], sizes[2])
        def keep(idx):
            multi = np.unravel_index(idx, sizes)
            return defined[multi[0], multi[2]]
        return keep

    def run_chunk(self, stage: str, k: int, inputs: "StageInputs | None" = None):
        """The outputs of chunk ``k`` of a stage (a list of numpy arrays)."""
        chunk, bounds = self.bounds(stage)
        start, stop = bounds[k]
        kin, defined = (inputs.kin, inputs.defined) if inputs is not None else (None, None)
        gk = self.jitted(stage)
        key = (stage, id(inputs))
        if self._placed.get(stage, (None,))[0] != key:  # groups to the device once per stage
            self._placed[stage] = (key, gk.put(self.groups(stage, kin)), inputs)
        return eval_grid(gk, self._placed[stage][1], start, stop, self.batch(stage) or chunk,
                         self.keep(stage, defined))


@dataclass(frozen=True)
class StageInputs:
    """What a stage's chunks read from earlier stages: the kinematics outputs and
    Assumption 1 over (configuration, selection) (None before the conditions stage)."""

    kin: tuple
    defined: np.ndarray | None = None


class LocalExecutor:
    """Runs chunks in this process, in order."""

    def map(self, plan: Plan, stage: str, ks, inputs):
        for k in ks:
            yield k, plan.run_chunk(stage, k, inputs)


def _run_stage(plan, stage, inputs, executor, store, bar):
    chunk, bounds = plan.bounds(stage)
    parts: dict[int, list] = {}
    todo = []
    for k, (start, stop) in enumerate(bounds):
        got = store.get(stage, k) if store is not None else None
        if got is not None:
            parts[k] = got
            bar.update(stop - start)
        else:
            todo.append(k)
    for k, out in executor.map(plan, stage, todo, inputs):
        if store is not None:
            store.put(stage, k, out)
        parts[k] = out
        bar.update(bounds[k][1] - bounds[k][0])
    return assemble([parts[k] for k in range(len(bounds))], plan.sizes(stage))


def run_sweep(cfg: SweepConfig, progress: bool | None = None, store=None, executor=None) -> Result:
    """Compute every quantity of a sweep (SPEC §5-6, §8).

    ``store``: a :class:`kdm_sweep.checkpoint.ChunkStore` (finished chunks are read
    from it and new ones written to it); ``executor``: where chunks run (default:
    this process; :class:`kdm_sweep.distributed.DaskExecutor` for a cluster).
    """
    t0 = time.perf_counter()
    plan = Plan(cfg)
    executor = executor or LocalExecutor()
    bar = Progress(plan.total_points(), progress)
    out = {}
    inputs = None
    for stage in plan.stages:
        bar.stage(stage)
        out[stage] = _run_stage(plan, stage, inputs, executor, store, bar)
        if stage in ("kinematics", "conditions"):
            inputs = StageInputs(tuple(out["kinematics"]), out["conditions"][0] if "conditions" in out else None)
    bar.close()
    return _result(plan, out, {"compute_s": time.perf_counter() - t0, **bar.timings})


def _result(plan: Plan, out: dict, timings: dict) -> Result:
    cfg, robot = plan.cfg, plan.cfg.robot
    joint_names = [j for j, _ in cfg.joint_axes]
    Ns = len(plan.S)
    cshape = tuple(len(v) for _, v in cfg.joint_axes)
    gshape = tuple(len(v) for _, v in cfg.gains)
    cdims, gdims = tuple(joint_names), ("kp", "ki", "b")
    sigM = out["kinematics"][3]
    a1, c1, c1r = out["conditions"]
    p2a, p2n, p2m = out["prop2"]
    bool_attrs = {"flag_values": np.array([0, 1], np.int8), "flag_meanings": "false true"}
    V = Variable
    variables = {
        "assumption1": V(cdims + ("selection",), a1.reshape(cshape + (Ns,)).astype(np.int8),
                         dict(bool_attrs, long_name="rank J = n and rank RJ = n")),
        "c1_holds": V(cdims + ("selection",), c1.reshape(cshape + (Ns,)).astype(np.int8),
                      dict(bool_attrs, long_name="S J = J (Prop. 3, C1)")),
        "c1_residual": V(cdims + ("selection",), c1r.reshape(cshape + (Ns,)), {"long_name": "max|SJ - J| / max|J|"}),
        "sigma_max_M": V(cdims, sigM.reshape(cshape), {"long_name": "largest singular value of M(q)"}),
        "prop2_analytic": V(cdims + gdims, p2a.reshape(cshape + gshape).astype(np.int8),
                            dict(bool_attrs, long_name="conditions (21 a-d)")),
        "prop2_numeric": V(cdims + gdims, p2n.reshape(cshape + gshape).astype(np.int8),
                           dict(bool_attrs, long_name="Property 1 on Y_tau (20)")),
        "prop2_margin": V(cdims + gdims, p2m.reshape(cshape + gshape), {"long_name": "b (kp+1)/ki - sigma_max(M) (24)"}),
    }
    undefined = ~a1.astype(bool)  # (Nc, Ns)
    if "passivity" in out:
        idx, wmin, ok = out["passivity"]
        shp = cshape + gshape + (Ns,)
        mask = np.broadcast_to(undefined[:, None, :], idx.shape).reshape(shp)
        pdims = cdims + gdims + ("selection",)
        variables["passivity_index"] = V(pdims, idx.reshape(shp), {"long_name": "min over omega of nu"}, mask)
        variables["passivity_omega"] = V(pdims, wmin.reshape(shp), {"long_name": "omega at the min", "units": "rad/s"}, mask)
        variables["passive"] = V(pdims, ok.reshape(shp).astype(np.int8), dict(bool_attrs, long_name="Property 1 verdict"), mask)
    if "closed_loop" in out:
        alpha, cls = out["closed_loop"]
        shp = cshape + gshape + (Ns, len(plan.contacts), len(plan.K))
        mask = np.broadcast_to(undefined[:, None, :, None, None], alpha.shape).reshape(shp)
        cls = np.where(mask, cl.UNDEFINED, cls.reshape(shp)).astype(np.int8)
        sdims = cdims + gdims + ("selection", "contact", "stiffness")
        variables["spectral_abscissa"] = V(sdims, alpha.reshape(shp), {"long_name": "max Re eig(A)", "units": "1/s"}, mask)
        variables["stability_class"] = V(sdims, cls, {
            "flag_values": np.array(cl.FLAG_VALUES, np.int8), "flag_meanings": cl.FLAG_MEANINGS,
            "long_name": "closed-loop stability with the environment"})

    coords: dict[str, tuple[np.ndarray, dict]] = {}
    for (j, v), t in zip(cfg.joint_axes, robot.active_types):
        coords[j] = (v, {"units": "rad" if t == "revolute" else "m", "kind": "joint"})
    units = {"kp": "1", "ki": "1/s", "b": "N m s/rad"}
    for g, v in cfg.gains:
        coords[g] = (v, {"units": units[g], "kind": "gain"})
    coords["selection"] = (np.array(cfg.selections, dtype=object), {"kind": "selection"})
    if cfg.has_closed_loop:
        coords["contact"] = (np.asarray(cfg.contact), {"units": "m", "kind": "contact"})
        coords["stiffness"] = (np.asarray(cfg.stiffness), {"units": "N/m", "kind": "stiffness"})
    if cfg.has_passivity:
        coords["omega"] = (np.asarray(plan.omega), {"units": "rad/s", "kind": "frequency"})
    attrs = {
        "name": cfg.name, "robot": cfg.model, "controller": cfg.kind,
        "expression_point": cfg.point if isinstance(cfg.point, str) else f"distance_from_tip={cfg.point}",
        "expression_frame": cfg.frame, "joints": ",".join(joint_names), "n": cfg.n,
        "rotational_stiffness": cfg.rotational_stiffness, "damping": cfg.damping,
        "rotational_damping": cfg.rotational_damping, "sweep_sha256": plan.sha256,
    }
    for k, v in robot.landmarks().items():
        attrs[f"landmark_{k}"] = v
    return Result(coords, variables, attrs, timings)


def estimate_result_bytes(cfg: SweepConfig) -> int:
    """Bytes of the stored variables (uncompressed), from the axis lengths alone."""
    nc = math.prod(len(v) for _, v in cfg.joint_axes)
    ng = math.prod(len(v) for _, v in cfg.gains)
    ns = len(cfg.selections)
    b = nc * ns * (1 + 1 + 8) + nc * 8 + nc * ng * (1 + 1 + 8)
    if cfg.has_passivity:
        b += nc * ng * ns * (8 + 8 + 1)
    if cfg.has_closed_loop:
        b += nc * ng * ns * len(cfg.contact) * len(cfg.stiffness) * (8 + 1)
    return int(b)

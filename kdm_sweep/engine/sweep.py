"""Run a sweep: every stage of its :class:`~.plan.Plan`, chunk by chunk (SPEC §5–6, §8)."""

from __future__ import annotations

import sys
import time

import numpy as np
from concurrent.futures import ThreadPoolExecutor

from .. import runtime
from ..io.config import SweepConfig
from ..io.result import Result
from .batching import assemble
from .plan import Plan, StageInputs, build_result

__all__ = ["run_sweep", "LocalExecutor", "Progress"]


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


class LocalExecutor:
    """Runs chunks in this process, in order."""

    in_process = True  # run_sweep may load later stages' programs in threads meanwhile

    def map(self, plan: Plan, stage: str, ks, inputs):
        for k in ks:
            yield k, plan.run_chunk(stage, k, inputs)


def _run_stage(plan, stage, inputs, executor, store, bar):
    chunk, bounds = plan.bounds(stage)
    parts: dict[int, list] = {}
    todo = []
    for k, (start, stop) in enumerate(bounds):
        got = store.get(stage.name, k) if store is not None else None
        if got is not None:
            parts[k] = got
            bar.update(stop - start)
        else:
            todo.append(k)
    for k, out in executor.map(plan, stage.name, todo, inputs):
        if store is not None:
            store.put(stage.name, k, out)
        parts[k] = out
        bar.update(bounds[k][1] - bounds[k][0])
    return assemble([parts[k] for k in range(len(bounds))], plan.sizes(stage))


def _flat_prior(plan, stage, out):
    """The outputs of ``stage.prior``'s stages, each ``(points, ...)`` over the flat grid."""
    flat = []
    for name in stage.prior:
        k = len(plan.sizes(plan.stage(name)))
        flat += [np.asarray(o).reshape((-1,) + np.shape(o)[k:]) for o in out[name]]
    return tuple(flat)


def run_sweep(cfg: SweepConfig, progress: bool | None = None, store=None, executor=None) -> Result:
    """Compute every quantity of a sweep (SPEC §5-6, §8).

    ``store``: a :class:`kdm_sweep.engine.checkpoint.ChunkStore` (finished chunks are read
    from it and new ones written to it); ``executor``: where chunks run (default: a
    :class:`kdm_sweep.engine.watchdog.WatchdogExecutor`, closed at the end: LAPACK-free
    stages in this process; LAPACK stages, if they have 8 or more chunks in all, in
    worker processes with hang recovery (docs/watchdog.md); ``KDM_SWEEP_WATCHDOG=off``
    or a :class:`LocalExecutor`: all in this process;
    :class:`kdm_sweep.engine.distributed.DaskExecutor` for a cluster).
    """
    runtime.ensure()
    t0 = time.perf_counter()
    plan = Plan(cfg)
    own = executor is None
    if own:
        from .watchdog import default_executor

        executor = default_executor()
    pool, prefetched = None, []
    try:
        if hasattr(executor, "start"):
            executor.start(plan)  # e.g. worker processes, whose start-up overlaps the first stages
        bar = Progress(plan.total_points(), progress)
        out = {}
        inputs = None
        for stage in plan.stages:
            bar.stage(stage.name)
            here = inputs if stage.prior is None else StageInputs(
                out["kinematics"], out["conditions"][0], _flat_prior(plan, stage, out))
            out[stage.name] = _run_stage(plan, stage, here, executor, store, bar)
            if stage.name == "kinematics":
                inputs = StageInputs(out["kinematics"])
                if getattr(executor, "in_process", False):  # the later stages' programs load meanwhile
                    pool = ThreadPoolExecutor(max_workers=2, thread_name_prefix="kdm-prefetch")
                    prefetched = plan.prefetch(inputs, pool)
            elif stage.name == "conditions":
                inputs = StageInputs(out["kinematics"], out["conditions"][0])
        bar.close()
        for f in prefetched:
            f.exception()  # joined; a failure to load is reported by the stage's own call
    finally:
        if pool is not None:
            pool.shutdown(wait=True)
        if own and hasattr(executor, "close"):
            executor.close()
    return build_result(plan, out, {"compute_s": time.perf_counter() - t0, **bar.timings})

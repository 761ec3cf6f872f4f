"""The watchdog executor (docs/watchdog.md): LAPACK stages in worker processes, a stalled
or crashed chunk recomputed in a fresh worker, the numbers bitwise an in-process run's.

The sweep: velocity control on mc2e, passivity only (8 ω), 126 points in chunks of 16.
Its LAPACK stages are ``passivity_exact`` (``eig`` of the Möbius-mapped pencil) and, as
long as the kind's grid test uses ``eigvalsh``, ``passivity``; the faults hit the
last one of 8 chunks (``STAGE``: ``passivity``; the exact stage, gated on the grid
verdict, runs in one longer chunk). Deadlines are tight (2 s floor) so that a forced stall costs
seconds; the first chunk of a stage in a worker has 120 s (it compiles)."""

import dataclasses
import logging
import os

import numpy as np
import pytest

import kdm_sweep
from kdm_sweep.engine.checkpoint import ChunkStore
from kdm_sweep.engine.plan import Plan
from kdm_sweep.engine.sweep import LocalExecutor, run_sweep
from kdm_sweep.engine.watchdog import (FAULT_ENV, FAULT_EXIT, POOL_ENV, WatchdogError, WatchdogExecutor,
                                       default_executor)

TEXT = """schema = 1
name = "watchdog"

[robot]
model = "mc2e"
joints = ["theta1", "theta2", "d4"]
frozen = { theta3 = 0.3 }

[controller]
kind = "velocity"

[axes]
theta1 = [-0.5, 0.1, 0.6]
theta2 = [-0.4, 0.3]
d4 = [0.08]
kp = [0.6]
ki = [1.0]
b = [50.0]

[frequency]
omega = { start = 1e-3, stop = 1e4, num = 8, spacing = "log" }

[run]
chunk_size = CHUNK
"""


def _cfg(chunk=16):
    return kdm_sweep.parse_sweep(TEXT.replace("CHUNK", str(chunk)))


LAPACK = [s.name for s in Plan(_cfg()).stages if not s.lapack_free]
if not LAPACK:  # pragma: no cover - every stage of the sweep became LAPACK-free
    pytest.skip("the test sweep has no LAPACK stage left: pick one that has", allow_module_level=True)
STAGE = [s for s in LAPACK if Plan(_cfg()).stage(s).gate is None][-1]  # 8 chunks (the gated exact stage has 1)


def _fast(workers=2, **kw):
    return WatchdogExecutor(workers=workers, floor=2.0, factor=5.0, first=120.0, **kw)


def _same(a, b):
    assert a.variables.keys() == b.variables.keys()
    for k, v in a.variables.items():
        w = b.variables[k]
        assert v.data.dtype == w.data.dtype and np.array_equal(v.data, w.data), k  # bitwise
        assert (v.mask is None) == (w.mask is None) and (v.mask is None or np.array_equal(v.mask, w.mask)), k


def _chunks(store):
    out = {}
    for p in sorted(store.dir.glob("*.npz")):
        with np.load(p) as z:
            out[p.name] = [z[f] for f in sorted(z.files)]
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    cfg = _cfg()
    store = ChunkStore(tmp_path_factory.mktemp("local") / "parts", Plan(cfg).identity, cfg.chunk_size, resume=False)
    return cfg, run_sweep(cfg, progress=False, store=store, executor=LocalExecutor()), _chunks(store)


def _pool_run(cfg, tmp_path, ex):
    store = ChunkStore(tmp_path / "parts", Plan(cfg).identity, cfg.chunk_size, resume=False)
    with ex:
        res = run_sweep(cfg, progress=False, store=store, executor=ex)
        pids = ex.worker_pids()
    for pid in pids:  # close() leaves no process behind
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    return res, _chunks(store)


def test_which_stages_go_to_the_pool():
    plan = Plan(_cfg())
    assert "passivity_exact" in LAPACK
    # 126 points in chunks of 16; the gated exact stage (only where the grid says passive) in chunks 8x longer
    assert [len(plan.bounds(plan.stage(s))[1]) for s in LAPACK] == [8 if plan.stage(s).gate is None else 1
                                                                    for s in LAPACK]
    ex = WatchdogExecutor(workers=2)
    assert ex.uses_pool(plan)

    def chunks(chunk):
        p = Plan(_cfg(chunk))
        return p, sum(len(p.bounds(s)[1]) for s in p.stages if not s.lapack_free)
    for size in (512, 64, 32, 16):  # 8 or more LAPACK chunks in all: a pool
        p, n = chunks(size)
        assert ex.uses_pool(p) == (n >= 8), (size, n)
    one_point = TEXT.replace("CHUNK", "512").replace("[-0.5, 0.1, 0.6]", "[0.1]").replace("[-0.4, 0.3]", "[0.3]")
    assert not ex.uses_pool(Plan(kdm_sweep.parse_sweep(one_point)))
    assert not WatchdogExecutor(workers=0).uses_pool(plan)
    # a LAPACK-free stage runs here even in a pooled plan
    got = list(ex.map(plan, "kinematics", [0], None))
    assert [k for k, _ in got] == [0] and ex.spawned == 0


def test_pool_setting(monkeypatch):
    monkeypatch.setenv(POOL_ENV, "off")
    assert isinstance(default_executor(), LocalExecutor)
    monkeypatch.setenv(POOL_ENV, "3")
    assert default_executor().size == 3
    monkeypatch.setenv(POOL_ENV, "many")
    with pytest.raises(kdm_sweep.RuntimeConfigError, match=POOL_ENV):
        default_executor()


def test_stalled_chunk_is_recomputed_in_a_fresh_worker(reference, tmp_path, monkeypatch):
    cfg, ref, ref_chunks = reference
    monkeypatch.setenv(FAULT_ENV, f"stall:{STAGE}:5")
    ex = _fast()
    res, chunks = _pool_run(cfg, tmp_path, ex)
    stalls = [e for e in ex.events if e["event"] == "stall" and (e["stage"], e["chunk"]) == (STAGE, 5)]
    assert stalls and stalls[0]["attempt"] == 1 and stalls[0]["returncode"] == -9  # killed
    assert stalls[0]["elapsed"] >= stalls[0]["deadline"] >= 2.0
    assert ex.recomputed >= 1 and ex.spawned >= 3 and ex.max_alive == 2
    _same(res, ref)
    assert chunks.keys() == ref_chunks.keys()  # checkpoint files: the local run's, bitwise
    for name, arrays in ref_chunks.items():
        assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(arrays, chunks[name])), name


@pytest.mark.slow
def test_crashed_worker_is_replaced(reference, tmp_path, monkeypatch):
    cfg, ref, _ = reference
    monkeypatch.setenv(FAULT_ENV, f"crash:{STAGE}:3")
    ex = _fast(workers=1)
    res, _ = _pool_run(cfg, tmp_path, ex)
    crashes = [e for e in ex.events if e["event"] == "crash" and (e["stage"], e["chunk"]) == (STAGE, 3)]
    assert crashes and crashes[0]["attempt"] == 1 and crashes[0]["returncode"] == FAULT_EXIT
    assert ex.recomputed >= 1 and ex.spawned >= 2 and ex.max_alive == 1
    _same(res, ref)


@pytest.mark.slow
def test_gives_up_after_its_attempts(reference, monkeypatch):
    cfg = reference[0]
    monkeypatch.setenv(FAULT_ENV, f"crash:{STAGE}:2:9")  # every attempt
    ex = _fast(workers=1, attempts=2)
    with ex, pytest.raises(WatchdogError, match=rf"chunk 2 of stage {STAGE} got no result in 2 attempts"):
        run_sweep(cfg, progress=False, executor=ex)
    assert [e["attempt"] for e in ex.events if e["chunk"] == 2] == [1, 2]
    assert ex.worker_pids() == []


@pytest.mark.slow
def test_worker_count_and_memory_stay_flat(reference):
    """Two runs through one executor: its 2 workers do all 32 LAPACK chunks (none
    started beyond the pool, never more alive), and the second run, which compiles
    nothing new, leaves each worker's resident memory where the first left it."""
    cfg, ref, _ = reference
    plan = Plan(cfg)
    pooled = sum(len(plan.bounds(plan.stage(s))[1]) for s in LAPACK)
    here = sum(len(plan.bounds(s)[1]) for s in plan.stages if s.name not in LAPACK)  # the in-process chunks
    ex = _fast()
    alive = []
    inner = ex.map

    def spy(*a):
        for item in inner(*a):
            alive.append(len(ex.worker_pids()))
            yield item
    ex.map = spy
    with ex:
        _same(run_sweep(cfg, progress=False, executor=ex), ref)
        after_one = {pid: last for pid, (_, last) in ex.rss.items()}
        _same(run_sweep(cfg, progress=False, executor=ex), ref)
        pids = ex.worker_pids()
    assert ex.events == [] and ex.spawned == 2 and ex.max_alive == 2 and len(pids) == 2
    assert len(alive) == 2 * (here + pooled) and set(alive) == {2}  # the pool starts with the run
    assert ex.rss.keys() == after_one.keys() == set(pids)
    for pid, (_, last) in ex.rss.items():
        assert last - after_one[pid] < 16 * 2**20, (after_one[pid], last)
    assert ex.worker_pids() == []


class _Unloadable:
    """Pickles, but cannot be unpickled (as a class defined in a user's ``__main__``)."""

    def __reduce__(self):
        return (_refuse, ())


def _refuse():
    raise ImportError("no such class here")


@pytest.mark.slow
def test_a_sweep_the_workers_cannot_rebuild_runs_here(reference, caplog):
    cfg, ref, _ = reference
    odd = dataclasses.replace(cfg, extras={**cfg.extras, "odd": _Unloadable()})
    ex = _fast()
    with caplog.at_level(logging.WARNING, "kdm_sweep.watchdog"), ex:
        res = run_sweep(odd, progress=False, executor=ex)
    assert "cannot rebuild this sweep" in caplog.text and "no such class here" in caplog.text
    assert not ex.uses_pool(Plan(odd))
    _same(res, ref)

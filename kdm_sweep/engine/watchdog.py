"""The watchdog executor: LAPACK stages in a small pool of worker processes, with hang recovery.

jaxlib's batched LAPACK kernels can hang XLA:CPU forever when several run side by side
(docs/notes.md, "XLA CPU work-around"), so a stage whose kernel calls LAPACK
(``Stage.lapack_free`` False) runs on one XLA device, in 512-point calls. In one process
that uses one core, and a hang wedges the whole run. :class:`WatchdogExecutor` (the
default executor of :func:`kdm_sweep.engine.sweep.run_sweep`) runs the chunks of such
stages in worker processes instead (docs/watchdog.md):

- **Which chunks.** LAPACK-free stages run in this process exactly as
  :class:`~.sweep.LocalExecutor` runs them. A plan whose LAPACK stages have
  ``min_chunks`` (default 8) or more chunks in all gets a pool, and then every chunk of
  every LAPACK stage runs there. Below that (a one-point sweep, the small ones: fewer
  than 8 × ``run.chunk_size`` LAPACK points) the LAPACK work costs about what starting
  the workers would, and everything runs in this process as before.
- **Workers.** ``workers`` processes (default: one per core; ``$KDM_SWEEP_WATCHDOG``),
  fresh interpreters (spawned, never forked), each with ONE XLA host device, so one
  LAPACK call at a time per process. They are started when the run starts (their
  import overlaps the LAPACK-free stages) and kept for all chunks and stages of the
  run; each keeps one :class:`~.plan.Plan` (the parent's chunk bounds and call sizes:
  the numbers are bitwise those of an in-process run) and the latest stage inputs.
- **Deadlines.** A chunk sent to a worker that has not run its stage yet (it compiles)
  gets ``first`` seconds, or ``max(floor, factor ×`` the longest such first chunk seen so
  far``)``; any other chunk ``max(floor, factor × expected)``, expected = the median time
  per point of the stage's completed chunks × its points (points counted as computed:
  rounded up to whole calls, so the short last chunk is not expected to be quicker).
- **Recovery.** A chunk past its deadline: its worker is killed and replaced, and the
  chunk is sent again (first in the queue). A worker that exits without a result
  (a crash, the OOM killer) is handled the same way. After ``attempts`` failed tries
  of one chunk, :class:`WatchdogError`. A Python exception inside a chunk is not a
  hang: it is raised here, as in-process.

Test hook (fault injection): ``KDM_SWEEP_FAULT="stall:STAGE:K"`` (or ``crash:STAGE:K``;
several comma-separated; an optional fourth field ``:N`` faults the first N attempts,
default 1) makes a worker sleep forever (or ``os._exit(70)``) when it starts chunk K of
STAGE on those attempts. The attempt number travels with the chunk, so the retry runs
normally. Workers read it from the environment they start with; nothing else does.
"""

from __future__ import annotations

import logging
import os
import pickle
import statistics
import sys
import time
import weakref
from collections import deque
from dataclasses import dataclass, field

__all__ = ["WatchdogExecutor", "WatchdogError", "default_executor", "pool_size_setting", "call_size",
           "FAULT_ENV", "FAULT_EXIT", "POOL_ENV"]

FAULT_ENV = "KDM_SWEEP_FAULT"
POOL_ENV = "KDM_SWEEP_WATCHDOG"  # "0"/"off": in-process (no pool); N: pool size; "auto"/unset: one per core
FAULT_EXIT = 70

log = logging.getLogger("kdm_sweep.watchdog")


class WatchdogError(RuntimeError):
    """A chunk got no result from the workers in all its attempts (one line)."""


def pool_size_setting() -> int | None:
    """The pool size ``$KDM_SWEEP_WATCHDOG`` asks for: 0 = off, None = one per core."""
    v = os.environ.get(POOL_ENV, "").strip().lower()
    if v in ("", "auto", "on"):
        return None
    if v in ("0", "off", "false", "no"):
        return 0
    try:
        n = int(v)
    except ValueError:
        n = -1
    if n < 0:
        from ..runtime import RuntimeConfigError

        raise RuntimeConfigError(f"${POOL_ENV}: must be 'off', 'auto' or a number of workers, got {v!r}")
    return n


def default_executor():
    """What :func:`~.sweep.run_sweep` runs chunks with when given none: a
    :class:`WatchdogExecutor`, or a :class:`~.sweep.LocalExecutor` with ``KDM_SWEEP_WATCHDOG=off``."""
    n = pool_size_setting()
    if n == 0:
        from .sweep import LocalExecutor

        return LocalExecutor()
    return WatchdogExecutor(workers=n)


# ----------------------------------------------------------------------------- the parent side
def _ncpu() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def call_size(plan, stage) -> int:
    """Points per jitted call of a chunk of ``stage`` in this process
    (:meth:`~.plan.Plan.call_size`); the workers use it as is."""
    return plan.call_size(stage)


@dataclass
class _Task:
    stage: str
    k: int
    attempt: int
    points: int
    sent: float
    deadline: float
    first: bool


@dataclass
class _Worker:
    proc: object  # subprocess.Popen
    conn: object  # multiprocessing.connection.Connection
    spawned: float
    ready: bool = False
    plan_key: tuple | None = None
    inputs_token: int | None = None
    seen: set = field(default_factory=set)  # (plan key, stage) it has run: compiled
    task: _Task | None = None

    @property
    def pid(self) -> int:
        return self.proc.pid


def _kill(w: _Worker):
    try:
        w.proc.kill()
    except OSError:  # pragma: no cover - already gone
        pass
    try:
        w.proc.wait(timeout=10)
    except Exception:  # pragma: no cover - unkillable (D state): leave it to the OS
        pass
    try:
        w.conn.close()
    except OSError:  # pragma: no cover
        pass


def _shutdown(workers: list):
    """Stop every worker (a finalizer: holds no reference to the executor). Idle workers
    hold nothing worth keeping (results are sent, compilations cached), so they are killed
    rather than asked to exit: a Python exit with JAX loaded takes a second."""
    for w in workers:
        _kill(w)
    workers.clear()


class WatchdogExecutor:
    """Runs LAPACK stages' chunks in a pool of worker processes with per-chunk deadlines,
    the others in this process (the module docstring; docs/watchdog.md). Same ``map``
    protocol as :class:`~.sweep.LocalExecutor`: yields ``(k, outputs)`` as chunks complete.

    ``workers``: pool size (default ``$KDM_SWEEP_WATCHDOG``, else one per core).
    ``min_chunks``: a plan gets a pool if its LAPACK stages have this many chunks in all.
    ``factor``, ``floor``, ``first``: the deadlines (seconds). ``attempts``: tries per chunk.
    ``start_timeout``: seconds a new worker has to import JAX and report ready.

    After a run, ``events`` lists every stall and crash (dicts: ``event``, ``stage``,
    ``chunk``, ``attempt``, ``elapsed``, ``deadline``, ``pid``, ``returncode``),
    ``spawned`` counts the processes started, ``recomputed`` the chunks sent again,
    ``max_alive`` the most workers alive at once and ``rss[pid]`` a worker's resident
    memory (bytes) after its first and its latest chunk. ``close()`` (or ``with``) stops the pool;
    :func:`~.sweep.run_sweep` closes the executor it creates itself.
    """

    in_process = True  # its LAPACK-free stages: run_sweep may prefetch their programs

    def __init__(self, workers: int | None = None, *, min_chunks: int = 8, factor: float = 10.0,
                 floor: float = 60.0, first: float = 300.0, attempts: int = 3, start_timeout: float = 300.0):
        if workers is None:
            workers = pool_size_setting()
        self.size = _ncpu() if workers is None else int(workers)
        self.min_chunks = int(min_chunks)
        self.factor, self.floor, self.first = float(factor), float(floor), float(first)
        self.attempts = int(attempts)
        self.start_timeout = float(start_timeout)
        self.events: list[dict] = []
        self.spawned = 0
        self.recomputed = 0
        self.max_alive = 0
        self.rss: dict[int, list[int]] = {}  # worker pid -> resident bytes after its first, latest chunk
        self._workers: list[_Worker] = []
        self._finalizer = weakref.finalize(self, _shutdown, self._workers)
        self._plan_blob: tuple | None = None  # (plan key, pickled (cfg, align, call sizes))
        self._local_only: set = set()  # plan keys the workers could not rebuild
        self._stats: dict = {}  # (plan key, stage) -> {"first": [s], "steady": [s per point]}
        self._inputs = (None, None, None)  # (inputs object, token, pickled): the current stage inputs
        self._token = 0
        self._start_failures = 0

    # the rule ---------------------------------------------------------------
    def _lapack(self, plan):
        return [s for s in plan.stages if not s.lapack_free]

    def uses_pool(self, plan) -> bool:
        """Whether this plan's LAPACK stages run in the pool (module docstring)."""
        if self.size < 1 or not sys.executable:
            return False
        import jax

        if jax.default_backend() != "cpu":  # the hang is XLA:CPU's
            return False
        if sum(len(plan.bounds(s)[1]) for s in self._lapack(plan)) < self.min_chunks:
            return False
        return self._key(plan) not in self._local_only and self._blob(plan) is not None

    def _key(self, plan) -> tuple:
        return (plan.identity, plan.align, tuple((s.name, call_size(plan, s)) for s in self._lapack(plan)))

    # the pool ---------------------------------------------------------------
    def start(self, plan):
        """Start the workers for ``plan`` now if it uses the pool (``run_sweep`` calls this
        first, so their start-up overlaps the stages that run here)."""
        if self.uses_pool(plan):
            self._fill_pool(plan)

    def _blob(self, plan):
        """``(plan key, the pickled (config, align, call sizes))``, None if it does not pickle."""
        key = self._key(plan)
        if self._plan_blob is None or self._plan_blob[0] != key:
            try:
                blob = pickle.dumps((plan.cfg, plan.align, dict(key[2])), pickle.HIGHEST_PROTOCOL)
            except Exception as e:  # e.g. a robot or controller class defined in a function
                self._no_pool(key, f"{type(e).__name__}: {e}")
                return None
            self._plan_blob = (key, blob)
        return self._plan_blob

    def _no_pool(self, key, why):
        self._local_only.add(key)
        log.warning("watchdog: the worker processes cannot rebuild this sweep (%s); its LAPACK stages run "
                    "in this process", why)

    def _fill_pool(self, plan):
        while len(self._workers) < self.size:
            self._spawn(plan)

    def _spawn(self, plan):
        import subprocess
        from multiprocessing import Pipe

        import jax

        from .. import runtime

        key, blob = self._blob(plan)
        s = runtime.settings()
        here, there = Pipe(duplex=True)
        env = dict(os.environ)
        flags = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                         if "xla_force_host_platform_device_count" not in f)
        env["XLA_FLAGS"] = flags
        env.pop("KDM_SWEEP_CPU_DEVICES", None)
        pkg_root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        env["PYTHONPATH"] = os.pathsep.join([pkg_root] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        proc = subprocess.Popen(
            [sys.executable, "-c", "import sys; from kdm_sweep.engine.watchdog import serve; serve(int(sys.argv[1]))",
             str(there.fileno())],
            pass_fds=(there.fileno(),), env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            close_fds=True)
        there.close()
        boot = {"path": list(sys.path), "parent": os.getpid(),
                "x64": bool(jax.config.jax_enable_x64),
                "xla_workaround": bool(s.xla_workaround) if s is not None else True,
                "cache": s.cache if s is not None else "default",
                "plan": (key, blob)}
        w = _Worker(proc, here, time.monotonic(), plan_key=key)
        try:
            here.send_bytes(pickle.dumps(boot, pickle.HIGHEST_PROTOCOL))
        except OSError:
            pass  # it died at once: seen as a failed start
        self._workers.append(w)
        self.spawned += 1
        self.max_alive = max(self.max_alive, sum(x.proc.poll() is None for x in self._workers))
        return w

    def _replace(self, w: _Worker, plan):
        _kill(w)
        self._workers.remove(w)
        self._spawn(plan)

    def worker_pids(self) -> list[int]:
        """The pids of the live workers."""
        return [w.pid for w in self._workers if w.proc.poll() is None]

    def close(self):
        """Stop the pool (a later ``map`` starts a new one) and drop what it held for it."""
        _shutdown(self._workers)
        self._inputs, self._plan_blob = (None, None, None), None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # map ----------------------------------------------------------------------
    def map(self, plan, stage, ks, inputs):
        ks = list(ks)
        st = plan.stage(stage)
        if st.lapack_free or not ks or not self.uses_pool(plan):
            for k in ks:
                yield k, plan.run_chunk(stage, k, inputs)
            return
        yield from self._pool_map(plan, st, ks, inputs)

    def _inputs_for(self, inputs):
        obj, token, blob = self._inputs
        if obj is not inputs or token is None:  # the object is held here: its identity is not reused
            self._token += 1
            self._inputs = (inputs, self._token, None)
        return self._inputs[1]

    def _inputs_blob(self):
        obj, token, blob = self._inputs
        if blob is None:
            blob = pickle.dumps(obj, pickle.HIGHEST_PROTOCOL)
            self._inputs = (obj, token, blob)
        return blob

    def _deadline(self, key, stage, points, first) -> float:
        stats = self._stats.setdefault((key, stage), {"first": [], "steady": []})
        if first:
            return max(self.floor, self.factor * max(stats["first"])) if stats["first"] else self.first
        if stats["steady"]:
            expected = statistics.median(stats["steady"]) * points
        else:  # only compile-dominated first chunks so far: an over-estimate
            expected = statistics.median(stats["first"]) if stats["first"] else self.first / self.factor
        return max(self.floor, self.factor * expected)

    def _send(self, w: _Worker, plan, key, stage, k, attempt, points, token):
        if w.plan_key != key:
            w.conn.send_bytes(pickle.dumps(("plan", key, self._blob(plan)[1]), pickle.HIGHEST_PROTOCOL))
            w.plan_key, w.inputs_token = key, None
        ship = w.inputs_token != token
        w.conn.send_bytes(pickle.dumps(("chunk", key, stage, k, attempt, token, ship), pickle.HIGHEST_PROTOCOL))
        if ship:
            w.conn.send_bytes(self._inputs_blob())
            w.inputs_token = token
        first = (key, stage) not in w.seen
        now = time.monotonic()
        w.task = _Task(stage, k, attempt, points, now, now + self._deadline(key, stage, points, first), first)

    def _failed(self, w: _Worker, event: str, plan, queue, now):
        t = w.task
        _kill(w)  # a crashed one is reaped: its exit code; a stalled one: SIGKILL
        rc = w.proc.returncode
        ev = {"event": event, "stage": t.stage, "chunk": t.k, "attempt": t.attempt, "elapsed": now - t.sent,
              "deadline": t.deadline - t.sent, "pid": w.pid, "returncode": rc}
        self.events.append(ev)
        w.task = None
        what = (f"no progress in {ev['elapsed']:.0f} s (deadline {ev['deadline']:.0f} s)" if event == "stall"
                else f"its worker exited (code {rc})")
        if t.attempt >= self.attempts:
            tries = [e["event"] for e in self.events if e["stage"] == t.stage and e["chunk"] == t.k][-self.attempts:]
            raise WatchdogError(
                f"watchdog: chunk {t.k} of stage {t.stage} got no result in {t.attempt} attempts "
                f"({', '.join(tries)}); last: {what}. Finished chunks are kept in a checkpointed run "
                "(kdm-sweep run --resume); KDM_SWEEP_WATCHDOG=off runs in-process")
        log.warning("watchdog: chunk %d of stage %s: %s; recomputing it in a fresh worker (attempt %d of %d)",
                    t.k, t.stage, what, t.attempt + 1, self.attempts)
        self.recomputed += 1
        queue.appendleft((t.k, t.attempt + 1))
        self._replace(w, plan)

    def _start_failed(self, w: _Worker, plan, why):
        self._start_failures += 1
        rc = w.proc.poll()
        if self._start_failures >= self.attempts:
            _kill(w)
            self._workers.remove(w)
            raise WatchdogError(f"watchdog: a worker process failed to start {self._start_failures} times "
                                f"({why}, exit code {rc}; its error is on stderr above); "
                                "KDM_SWEEP_WATCHDOG=off runs in-process")
        log.warning("watchdog: a worker process failed to start (%s); starting another", why)
        self._replace(w, plan)

    def _pool_map(self, plan, stage, ks, inputs):
        from multiprocessing.connection import wait

        key = self._key(plan)
        name = stage.name
        _, bounds = plan.bounds(stage)
        call = dict(key[2])[name]
        padded = lambda k: -(-(bounds[k][1] - bounds[k][0]) // call) * call  # noqa: E731 - the points computed
        token = self._inputs_for(inputs)
        queue = deque((k, 1) for k in ks)
        left = len(ks)
        local = None  # chunks to run here after the workers could not build the plan
        self._fill_pool(plan)
        try:
            while left:
                for w in self._workers:  # hand out chunks
                    if queue and w.ready and w.task is None:
                        k, attempt = queue.popleft()
                        try:
                            self._send(w, plan, key, name, k, attempt, padded(k), token)
                        except OSError:  # it died while idle
                            queue.appendleft((k, attempt))
                            self._replace(w, plan)
                            break
                waits = [w.task.deadline for w in self._workers if w.task is not None]
                waits += [w.spawned + self.start_timeout for w in self._workers if not w.ready]
                timeout = max(0.0, min(waits) - time.monotonic()) if waits else None
                conns = {w.conn: w for w in self._workers if w.task is not None or not w.ready}
                for c in wait(list(conns), timeout):
                    w = conns[c]
                    try:
                        msg = pickle.loads(c.recv_bytes())
                    except (EOFError, OSError):
                        if w.task is not None:
                            self._failed(w, "crash", plan, queue, time.monotonic())
                        else:
                            self._start_failed(w, plan, "it exited")
                        continue
                    if msg[0] == "ready":
                        w.ready = True
                        self._start_failures = 0
                    elif msg[0] == "done":
                        _, k, outs, dt, rss = msg
                        t, w.task = w.task, None
                        stats = self._stats[(key, name)]
                        if t.first:
                            stats["first"].append(dt)
                        else:
                            stats["steady"].append(dt / max(1, t.points))
                        w.seen.add((key, name))
                        self.rss[w.pid] = [self.rss.get(w.pid, [rss])[0], rss]
                        left -= 1
                        yield k, outs
                    elif msg[0] == "error":
                        w.task = None
                        exc, tb = msg[2], msg[3]
                        if isinstance(exc, BaseException):
                            raise exc from _RemoteTraceback(tb)
                        raise RuntimeError(f"chunk {msg[1]} of stage {name} failed in a worker:\n{tb}")
                    elif msg[0] == "planerr":  # e.g. a controller defined in __main__: not importable there
                        w.task = None
                        self._no_pool(key, msg[1].strip().splitlines()[-1])
                        local = [k for k, _ in queue] + [w2.task.k for w2 in self._workers if w2.task is not None]
                        local.append(msg[2])
                        queue.clear()
                        self.close()
                        break
                if local is not None:
                    break
                now = time.monotonic()
                for w in list(self._workers):
                    if w.task is not None and now > w.task.deadline and not w.conn.poll():
                        self._failed(w, "stall", plan, queue, now)
                    elif not w.ready and now > w.spawned + self.start_timeout and not w.conn.poll():
                        self._start_failed(w, plan, f"not ready after {self.start_timeout:.0f} s")
            if local is not None:
                for k in sorted(set(local)):
                    yield k, plan.run_chunk(name, k, inputs)
        finally:
            for w in list(self._workers):  # chunks nobody will read: their workers go
                if w.task is not None:
                    _kill(w)
                    self._workers.remove(w)


class _RemoteTraceback(Exception):
    def __init__(self, tb):
        self.tb = tb

    def __str__(self):
        return "\n" + self.tb


# ----------------------------------------------------------------------------- the worker side
def _faults():
    out = {}
    for item in os.environ.get(FAULT_ENV, "").split(","):
        parts = item.strip().split(":")
        if len(parts) in (3, 4) and parts[0] in ("stall", "crash"):
            try:
                out[(parts[1], int(parts[2]))] = (parts[0], int(parts[3]) if len(parts) == 4 else 1)
            except ValueError:
                pass
    return out


def _inject(faults, stage, k, attempt):
    f = faults.get((stage, k))
    if f is None or attempt > f[1]:
        return
    if f[0] == "crash":
        os._exit(FAULT_EXIT)
    while True:  # stall
        time.sleep(3600)


def _rss() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):  # pragma: no cover - not Linux
        return 0


def _die_with_parent(parent: int):
    """Linux: SIGKILL this worker when the parent goes (a stalled worker would outlive it)."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except Exception:  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent:
        os._exit(0)


def _build_plan(blob):
    from .plan import Plan

    cfg, align, calls = pickle.loads(blob)

    class _WorkerPlan(Plan):
        """The parent's chunk bounds (``align``) and call sizes (one device here)."""

        def call_size(self, stage):
            return calls[stage.name]

    return _WorkerPlan(cfg, align)


def serve(fd: int):
    """A worker's main loop (``python -c``; the parent talks over the connection ``fd``)."""
    import signal
    import traceback
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    conn = Connection(fd)
    try:
        boot = pickle.loads(conn.recv_bytes())
    except (EOFError, OSError):  # the parent went before it said anything
        return
    _die_with_parent(boot["parent"])
    for p in boot["path"]:
        if p not in sys.path:
            sys.path.append(p)
    from .. import runtime

    runtime.configure(x64=boot["x64"], cpu_devices=1, xla_workaround=boot["xla_workaround"],
                      cache=boot["cache"], strict=False)
    import jax
    import numpy as np

    jax.devices()
    faults = _faults()
    plan, plan_key, plan_err = None, None, None

    def load(key, blob):
        nonlocal plan, plan_key, plan_err
        plan, plan_key, plan_err = None, key, None
        try:
            plan = _build_plan(blob)
        except Exception:
            plan_err = traceback.format_exc()

    if boot.get("plan") is not None:
        load(*boot["plan"])
    conn.send_bytes(pickle.dumps(("ready", os.getpid())))
    inputs = None
    while True:
        try:
            msg = pickle.loads(conn.recv_bytes())
        except (EOFError, OSError):
            return
        if msg[0] == "stop":
            return
        if msg[0] == "plan":
            load(msg[1], msg[2])
            inputs = None
            continue
        _, key, stage, k, attempt, token, ship = msg
        if ship:  # the parent sends a stage's inputs once per worker
            inputs = None  # the old ones go first: memory stays flat
            inputs = pickle.loads(conn.recv_bytes())
        if plan is None or key != plan_key:
            reply = ("planerr", plan_err or "the worker has no plan for this sweep", k)
        else:
            _inject(faults, stage, k, attempt)
            t0 = time.perf_counter()
            try:
                outs = [np.asarray(o) for o in plan.run_chunk(stage, k, inputs)]
                reply = ("done", k, outs, time.perf_counter() - t0, _rss())
            except Exception as e:
                tb = traceback.format_exc()
                try:
                    pickle.dumps(e)
                except Exception:
                    e = None
                reply = ("error", k, e, tb)
        try:
            conn.send_bytes(pickle.dumps(reply, pickle.HIGHEST_PROTOCOL))
        except (OSError, ValueError):
            return

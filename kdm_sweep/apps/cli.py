"""``kdm-sweep``: thin command line over the library (SPEC §9).

Exit codes: 0 success, 1 a computation or validation failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_FAIL, EXIT_INPUT = 0, 1, 2


class InputError(Exception):
    """A user mistake: one line, exit 2."""


def _parser():
    p = argparse.ArgumentParser(prog="kdm-sweep", description="Passivity and stability atlases of force-controlled KDMs.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a sweep file into an HDF5 result file")
    r.add_argument("sweep")
    r.add_argument("-o", "--output", required=True)
    r.add_argument("--force", action="store_true", help="overwrite an existing result (and discard partial results)")
    r.add_argument("--resume", action="store_true", help="continue from the finished chunks of an interrupted run")
    r.add_argument("--scheduler", help="run the chunks on a Dask cluster at tcp://HOST:PORT")
    r.add_argument("--workers", type=int, help="start a local Dask cluster with N worker processes")
    r.add_argument("--max-bytes", type=float, default=None,
                   help="refuse a result larger than this many bytes (default 4e9, or $KDM_SWEEP_MAX_BYTES)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    i = sub.add_parser("info", help="describe a result file")
    i.add_argument("result")
    a = sub.add_parser("atlas", help="render the PDF stability atlas of a result file")
    a.add_argument("result")
    a.add_argument("-o", "--output", required=True)
    v = sub.add_parser("validate", help="check the paper's Propositions against the numbers")
    v.add_argument("prop", choices=["prop2", "prop3", "prop4", "prop5"])
    v.add_argument("--json", action="store_true")
    v.add_argument("--full", action="store_true", help="full size (default: the reduced CI size)")
    bn = sub.add_parser("bench", help="workloads W1/W2/W3 and n = 5 against NumPy and python-control, "
                        "start-up, end to end (SPEC §10)")
    bn.add_argument("--json", action="store_true")
    bn.add_argument("--reduced", action="store_true", help="a small size (CI): checks agreement, not speed")
    bn.add_argument("--scale", type=int, default=1, help="multiply the W1/W2 configurations (16: the scale test)")
    bn.add_argument("--end-to-end", action="store_true",
                    help="also time `kdm-sweep run` on benchmarks/{w1_x16,w2_x16,w3_x8,youbot_n5}.toml against a "
                    "NumPy peer process (~20 min at full size on 2 cores)")
    bn.add_argument("--only", metavar="LIST",
                    help="comma-separated sections to run: w1 (with W1 exact), w2, w3, n5, startup, e2e "
                    "(default: all but e2e)")
    bn.add_argument("--reps", type=int, help="start-up runs per command (default 5; --reduced: 1)")
    bn.add_argument("--e2e-reps", type=int, help="kdm-sweep runs per end-to-end sweep, the fastest counts "
                    "(default 2: the first may compile; --reduced: 1)")
    bn.add_argument("--cases", metavar="LIST",
                    help="comma-separated end-to-end cases: w1_x16, w2_x16, w3_x8, n5 (default: all)")
    bn.add_argument("--parallel-peers", action="store_true",
                    help="run the end-to-end NumPy peers side by side, one thread each (a host with free cores)")
    bn.add_argument("--bench-dir", help="where the end-to-end sweep files and numpy_peer.py are "
                    "(default: the checkout's benchmarks/)")
    fs = sub.add_parser("find-selections", help="search expression points and frames for selections S != I with S J = J")
    fs.add_argument("sweep")
    fs.add_argument("--points", type=int, default=8, help="distances sampled along the instrument/tool line")
    return p


def cmd_bench(args):
    from . import bench

    if args.scale < 1:
        raise InputError("--scale: must be >= 1")
    for name in ("reps", "e2e_reps"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')}: must be >= 1")
    if args.only:
        sections = tuple(s.strip() for s in args.only.split(",") if s.strip())
        bad = [s for s in sections if s not in bench.SECTIONS]
        if bad or not sections:
            raise InputError(f"--only: unknown section {', '.join(bad) or '(none)'}; choose from "
                             f"{', '.join(bench.SECTIONS)}")
    else:
        sections = bench.DEFAULT_SECTIONS
    if args.end_to_end and "e2e" not in sections:
        sections = tuple(sections) + ("e2e",)
    cases = None
    if args.cases:
        cases = tuple(c.strip() for c in args.cases.split(",") if c.strip())
        known = [c[0] for c in bench.E2E_CASES]
        bad = [c for c in cases if c not in known]
        if bad or not cases:
            raise InputError(f"--cases: unknown case {', '.join(bad) or '(none)'}; choose from {', '.join(known)}")
    if "e2e" in sections:
        peer = Path(args.bench_dir or bench.BENCH_DIR) / "numpy_peer.py"
        if not peer.exists():
            raise InputError(f"{peer}: no such file (the end-to-end bench runs from a checkout; --bench-dir)")
    res = bench.run_bench(reduced=args.reduced, scale=args.scale, sections=sections, startup_reps=args.reps,
                          e2e_reps=args.e2e_reps, parallel_peers=args.parallel_peers, bench_dir=args.bench_dir,
                          e2e_cases=cases)
    print(bench.to_json(res) if args.json else bench.format_bench(res))
    return EXIT_OK if res["agree"] else EXIT_FAIL


def cmd_find(args):
    from . import finder
    from ..io.config import load_sweep

    cfg = load_sweep(args.sweep)
    found, near = finder.scan_selections_for_config(cfg, n_line=args.points)
    print(finder.format_report(found, near))
    return EXIT_OK


def _size_check(cfg, out: Path, limit):
    import os
    import shutil

    from ..engine.plan import estimate_result_bytes

    est = estimate_result_bytes(cfg)
    if limit is None:
        limit = float(os.environ.get("KDM_SWEEP_MAX_BYTES", 4e9))
    if est > limit:
        raise InputError(f"axes: the result would take about {est / 1e9:.3g} GB, over the limit of "
                         f"{limit / 1e9:.3g} GB (--max-bytes); shrink the grid")
    free = shutil.disk_usage(out.parent).free
    if 2 * est > free:  # chunk files + the final file
        raise InputError(f"{out.parent}: about {2 * est / 1e9:.3g} GB needed, only {free / 1e9:.3g} GB free")


def _complete_for(out: Path, cfg) -> bool:
    """Whether ``out`` is a finished result of exactly this sweep (its stored SHA-256s of
    the sweep text and of the robot's other inputs, e.g. its URDF file)."""
    import hashlib

    from ..io.store import ResultFileError, open_result

    try:
        with open_result(out) as f:
            stored = [f.attrs.get(k, b"") for k in ("sweep_sha256", "robot_sha256")]
    except (ResultFileError, OSError):
        return False
    stored = [s.decode() if isinstance(s, bytes) else str(s) for s in stored]
    return stored == [hashlib.sha256(cfg.text.encode()).hexdigest(), cfg.robot.fingerprint()]


def cmd_run(args):
    from ..engine.checkpoint import parts_dir
    from ..io.config import load_sweep

    out = Path(args.output)
    cfg = load_sweep(args.sweep)
    if not out.parent.exists():
        raise InputError(f"{out.parent}: no such directory")
    _size_check(cfg, out, args.max_bytes)
    if out.exists() and not args.force:
        if args.resume and _complete_for(out, cfg):  # job arrays and requeued jobs re-run the same command
            print(f"{out}: already complete for this sweep; nothing recomputed")
            return EXIT_OK
        hint = " (it holds another sweep's result)" if args.resume else ""
        raise InputError(f"{out}: exists{hint}; pass --force to overwrite it")
    parts = parts_dir(out)
    if parts.exists() and not (args.resume or args.force):
        raise InputError(f"{parts}: an interrupted run left partial results; pass --resume to continue "
                         "it or --force to start over")
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers: must be >= 1")
    client = executor = None
    if args.scheduler or args.workers:
        from ..engine.distributed import DaskExecutor, client_for

        try:
            client = client_for(args.scheduler, args.workers)
        except ImportError as e:
            raise InputError(str(e)) from None
        except OSError as e:
            raise InputError(f"--scheduler {args.scheduler}: cannot connect: {e}") from None
        executor = DaskExecutor(client)
    t0 = time.perf_counter()
    try:
        return _run_locked(args, cfg, out, parts, executor, t0)
    finally:
        if client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None and not args.scheduler:
                cluster.close()


def _run_locked(args, cfg, out, parts, executor, t0):
    from ..api import compute, provenance
    from ..engine.checkpoint import ChunkStore, RunLock
    from ..engine.plan import Plan
    from ..io.store import write_result

    with RunLock(out):
        for stale in out.parent.glob(out.name + ".tmp*"):  # a killed writer's leftovers
            stale.unlink()
        import jax

        store = ChunkStore(parts, Plan(cfg).identity, cfg.chunk_size, resume=args.resume,
                           devices=jax.local_device_count())
        resumed = store.count()
        try:
            res = compute(cfg, progress=False if args.quiet else None, store=store, executor=executor)
        except KeyboardInterrupt:
            print(f"kdm-sweep: interrupted; {store.count()} finished chunks kept in {parts}. "
                  f"Resume with: kdm-sweep run {args.sweep} -o {out} --resume", file=sys.stderr)
            return 130
        write_result(res, out, provenance(cfg))
        store.remove()
    note = f" (resumed from {resumed} chunks)" if resumed else ""
    print(f"{out}: {_summary(res)}; {time.perf_counter() - t0:.1f} s{note}")
    return EXIT_OK


def _summary(res):
    import numpy as np

    parts = []
    v = res.variables
    if "passive" in v:
        pv, m = v["passive"].data, v["passive"].mask
        parts.append(f"{int(np.sum((pv == 1) & ~m))}/{pv.size} passive")
    if "stability_class" in v:
        c = v["stability_class"].data
        parts.append(", ".join(f"{int(np.sum(c == k))} {name}" for k, name in
                               ((0, "stable"), (1, "marginal"), (2, "unstable"), (-1, "undefined"))))
    return "; ".join(parts)


def cmd_info(args):
    import numpy as np

    from ..io.store import open_result, read_coord

    with open_result(args.result) as f:
        print(f"{args.result}: kdm_sweep result, schema {f.attrs['schema_version']}")
        for k in ("name", "robot", "joints", "controller", "expression_point", "expression_frame",
                  "kdm_sweep_version", "jax_version", "device", "created"):
            if k in f.attrs:
                print(f"  {k:18} {f.attrs[k]}")
        print("axes:")
        for name, d in f.items():
            if d.is_scale:
                c = read_coord(f, name)
                unit = d.attrs.get("units", "")
                if c.dtype == object:
                    rng = ", ".join(c)
                else:
                    rng = f"[{np.min(c):.6g}, {np.max(c):.6g}] {unit}".rstrip()
                print(f"  {name:18} {len(c):6d}  {rng}")
        print("quantities:")
        for name, d in f.items():
            if not d.is_scale:
                dims = ", ".join(d.dims[i][0].name.lstrip("/") for i in range(d.ndim))
                print(f"  {name:18} {str(d.dtype):8} ({dims})")
    return EXIT_OK


def cmd_atlas(args):
    from ..atlas import render_atlas
    from ..io.store import open_result

    open_result(args.result).close()
    info = render_atlas(args.result, args.output)
    print(f"{args.output}: {info['pages']} pages, {Path(args.output).stat().st_size / 1e6:.2f} MB, "
          f"rendered in {info['seconds']:.1f} s")
    return EXIT_OK


def cmd_validate(args):
    from . import validate as val

    rep = val.run(args.prop, full=args.full)
    print(val.to_json(rep) if args.json else val.format_report(rep))
    return EXIT_OK if rep.ok else EXIT_FAIL


def _quick_exit_ok() -> bool:
    """Whether this process may end without the interpreter's teardown: JAX is loaded (its
    atexit handlers and the finalisation of its modules take ~1 s and change nothing on
    disk), no child process is alive (a worker pool is left to its own finalisers), no
    coverage tool is collecting, and ``KDM_SWEEP_FAST_EXIT`` is not ``0``."""
    import os

    if "jax" not in sys.modules or "coverage" in sys.modules or os.environ.get("KDM_SWEEP_FAST_EXIT") == "0":
        return False
    try:
        os.waitpid(-1, os.WNOHANG)
    except ChildProcessError:
        return True
    return False  # a child is running (or was just reaped): the normal exit


def main(argv=None) -> int:
    """The command line. Called without ``argv`` (the console script, ``python -m
    kdm_sweep``), it ends the process itself once the command is done and its output
    flushed, skipping the teardown of JAX (:func:`_quick_exit_ok`)."""
    rc = _main(argv)
    if argv is None and _quick_exit_ok():
        import os

        try:
            sys.stdout.flush()
            sys.stderr.flush()
        except (OSError, ValueError):  # pragma: no cover - a closed pipe
            pass
        os._exit(rc)
    return rc


def _main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.cmd not in ("info", "atlas"):  # these read a file: no JAX
        from .. import runtime

        runtime.configure(strict=False)
    from ..engine.checkpoint import CheckpointError
    from ..engine.watchdog import WatchdogError
    from ..io.keys import ConfigError
    from ..io.store import ResultFileError
    from ..runtime import RuntimeConfigError

    try:
        return {"run": cmd_run, "info": cmd_info, "atlas": cmd_atlas, "validate": cmd_validate,
                "find-selections": cmd_find, "bench": cmd_bench}[args.cmd](args)
    except (ConfigError, ResultFileError, InputError, CheckpointError) as e:
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except RuntimeConfigError as e:  # e.g. a bad KDM_SWEEP_WATCHDOG
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except WatchdogError as e:  # a chunk failed in every attempt; finished chunks are kept
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("kdm-sweep: interrupted; nothing was written under the output name", file=sys.stderr)
        return 130
    except BrokenPipeError:  # pragma: no cover - e.g. `kdm-sweep info X | head`
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

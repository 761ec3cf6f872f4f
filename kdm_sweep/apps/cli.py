"""``kdm-sweep``: thin command line over the library (SPEC §9).

Exit codes: 0 success, 1 a computation or validation failed or the disk failed in the
middle of a run (the finished chunks are kept), 2 bad input (including an output path
that cannot be written, found before any work), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import errno
import os
import sys
import time
from pathlib import Path

EXIT_OK, EXIT_FAIL, EXIT_INPUT = 0, 1, 2
DEFAULT_MAX_BYTES = 4e9
# A write that fails for one of these is the file system's answer, not a bug: one line.
DISK_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG,
                         errno.EIO})


class InputError(Exception):
    """A user mistake: one line, exit 2."""


class RunFault(Exception):
    """A run that failed part-way (a full disk, a non-finite result): one line, exit 1."""


def _os_line(e: OSError, path) -> str:
    """``PATH: reason`` for a failed file operation (the error's own path if it has one)."""
    where = e.filename if e.filename is not None else path
    return f"{where}: {e.strerror or os.strerror(e.errno or 0) or e}"


def _fmt_bytes(n: float) -> str:
    for unit, f in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{int(n)} B"


def _positive_bytes(text, what: str) -> float:
    """A finite number of bytes > 0 from a flag's or a variable's text, else one line."""
    try:
        v = float(str(text).strip())
    except ValueError:
        raise InputError(f"{what}: must be a number of bytes (e.g. 4e9), got {text!r}") from None
    if not (v > 0 and v < float("inf")):  # also refuses nan
        raise InputError(f"{what}: must be a finite number of bytes > 0, got {text!r}")
    return v


def _max_bytes(flag) -> float:
    """``--max-bytes``, else ``$KDM_SWEEP_MAX_BYTES`` (empty: unset), else 4e9; validated."""
    if flag is not None:
        return _positive_bytes(flag, "--max-bytes")
    env = os.environ.get("KDM_SWEEP_MAX_BYTES", "").strip()
    return _positive_bytes(env, "KDM_SWEEP_MAX_BYTES") if env else DEFAULT_MAX_BYTES


def _output_folder(out: Path):
    """The folder of an output exists, is a folder and may be written (one line, exit 2)."""
    parent = out.parent
    if not parent.exists():
        raise InputError(f"{parent}: no such directory (the folder of -o {out})")
    if not parent.is_dir():
        raise InputError(f"{parent}: not a directory (the folder of -o {out})")
    if out.is_dir():
        raise InputError(f"{out}: is a directory; -o names a file")
    if not os.access(parent, os.W_OK | os.X_OK):
        reason = "read-only file system" if _read_only(parent) else "permission denied"
        raise InputError(f"{parent}: cannot write there ({reason})")


def _read_only(folder: Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:  # pragma: no cover
        return False


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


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
    r.add_argument("--max-bytes", default=None, metavar="BYTES",
                   help="refuse a result larger than this many bytes (default 4e9, or $KDM_SWEEP_MAX_BYTES)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--dry-run", action="store_true",
                   help="every check of a run (the sweep file, the robot, -o, the size, the disk, the lock), then "
                   "stop: print the estimate, compute and write nothing")
    i = sub.add_parser("info", help="describe a result file")
    i.add_argument("result")
    a = sub.add_parser("atlas", help="render the PDF stability atlas of a result file")
    a.add_argument("result")
    a.add_argument("-o", "--output", required=True)
    a.add_argument("--force", action="store_true",
                   help="overwrite an existing PDF (never the result file, nor any HDF5 file)")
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


# Bytes of the atlas extras in the result file (kdm_sweep.apps.extras), for the estimate.
# prop2_plane: validate prop2's reduced cases, 17 inertias x 6^3 gains + 102 probes (an
# int64 case number stored raw, two doubles and two flags compressed); finder: a few rows.
PROP2_CASES = 3774
EXTRA_DATASET = 3900  # HDF5 metadata per dataset (as in estimate_disk_bytes)


def _extras_bytes(cfg) -> int:
    """The atlas extras' share of the result file (compressed as measured on the paper
    sweeps: the curves 0.12-0.97, the simulated traces 0.48)."""
    flags = dict(cfg.atlas)
    total = 0
    if flags.get("frequency_plots") and cfg.has_passivity and cfg.omega is not None:
        ns = len(cfg.selections)
        total += int(3 * ns * len(cfg.omega) * 8 * 0.7) + ns * (cfg.n + 3) * 8 + 7 * EXTRA_DATASET
    if flags.get("prop2_plane"):
        total += PROP2_CASES * (8 + 16 * 0.15 + 2 * 0.1) + 5 * EXTRA_DATASET
    if flags.get("finder"):
        total += 2000 + 6 * EXTRA_DATASET
    if flags.get("experiments") and cfg.robot.paper_experiments() is not None:
        from . import simulate as sim

        steps = int(round(sim.DEFAULT_DURATION / sim.DEFAULT_DT)) + 1
        joints = 3  # the paper's robot (theta1, theta2, d4)
        traces = len(sim.SCENARIOS) * len(sim.MODELS) * steps * (3 * joints + 2 * 6) * 8
        maps = 2 * len(sim.MAP_SCALES) * len(sim.MAP_STIFFNESSES) * 8 * 5
        total += int(0.5 * traces) + steps * 8 + maps + 22 * EXTRA_DATASET
    return int(total)


def disk_estimate(cfg) -> dict:
    """:func:`kdm_sweep.engine.plan.estimate_disk_bytes` with the atlas extras: the result
    file (``final``), the chunk files (``chunks``) and their sum (``total``), in bytes."""
    from ..engine.plan import estimate_disk_bytes

    return estimate_disk_bytes(cfg, extras=_extras_bytes(cfg))


def _size_check(cfg, out: Path, limit: float, resume: bool):
    """Refuse, before any work, a result over ``limit`` or a run that the free space of
    the output's file system cannot hold (the result file and the chunk files together;
    with ``--resume``, less the chunk files already there)."""
    import shutil

    from ..engine.checkpoint import parts_dir

    est = disk_estimate(cfg)
    if est["final"] > limit:
        raise InputError(f"axes: the result would take about {est['final'] / 1e9:.3g} GB, over the limit of "
                         f"{limit / 1e9:.3g} GB (--max-bytes); shrink the grid")
    have = 0
    parts = parts_dir(out)
    if resume and parts.is_dir():
        have = sum(p.stat().st_size for p in parts.glob("*.npz"))
    need = max(est["final"], est["total"] - have)
    try:
        free = shutil.disk_usage(out.parent).free
    except OSError as e:
        raise InputError(_os_line(e, out.parent)) from None
    if need > free:
        raise InputError(f"{out.parent}: about {_fmt_bytes(need)} needed (the result file ~{_fmt_bytes(est['final'])} "
                         f"and its chunk files ~{_fmt_bytes(est['chunks'])}), only {_fmt_bytes(free)} free")
    return est


def _refuse_foreign_output(out: Path, sweep: Path):
    """An existing ``-o`` that is not a kdm_sweep result (the sweep file, a URDF, a PDF, another
    program's HDF5 file) is never overwritten, even with ``--force``."""
    from ..io.store import ResultFileError, is_hdf5_file, open_result

    if not (out.exists() or out.is_symlink()):
        return
    if _same_file(out, sweep):
        raise InputError(f"{out}: is the sweep file itself; choose another -o")
    if not out.exists():  # a dangling link: replaced by the result
        return
    if out.stat().st_size == 0:  # e.g. made by mktemp
        return
    if not is_hdf5_file(out):
        raise InputError(f"{out}: exists and is not a kdm_sweep result file; it is never overwritten, even "
                         "with --force (remove it, or choose another -o)")
    try:
        open_result(out).close()
    except (ResultFileError, OSError):
        raise InputError(f"{out}: an HDF5 file, but not a kdm_sweep result; it is never overwritten, even "
                         "with --force (remove it, or choose another -o)") from None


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
    from ..engine.checkpoint import RunLock, parts_dir
    from ..io.config import load_sweep

    out = Path(args.output)
    limit = _max_bytes(args.max_bytes)
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers: must be >= 1")
    cfg = load_sweep(args.sweep)
    _output_folder(out)
    _refuse_foreign_output(out, Path(args.sweep))
    _size_check(cfg, out, limit, args.resume)
    lock = RunLock(out)
    try:  # before anything else is looked at: a live run's files are its own
        lock.__enter__()
    except OSError as e:
        raise InputError(f"{_os_line(e, lock.path)} (cannot create the lock file of -o {out})") from None
    try:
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
        if args.dry_run:
            est = disk_estimate(cfg)
            print(f"{args.sweep}: valid; -o {out} would take about {_fmt_bytes(est['total'])} on disk "
                  f"(result ~{_fmt_bytes(est['final'])}, chunk files ~{_fmt_bytes(est['chunks'])}); "
                  "nothing computed (--dry-run)")
            return EXIT_OK
        return _run_with_executor(args, cfg, out, parts)
    finally:
        lock.__exit__(None, None, None)


def _run_with_executor(args, cfg, out, parts):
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
    from ..engine.checkpoint import ChunkStore
    from ..engine.plan import Plan
    from ..io.store import NonFiniteError, write_result

    for stale in out.parent.glob(out.name + ".tmp*"):  # a killed writer's leftovers
        try:
            stale.unlink()
        except OSError:
            pass
    import jax

    try:  # the chunk folder and its manifest: the first writes, still before any work
        store = ChunkStore(parts, Plan(cfg).identity, cfg.chunk_size, resume=args.resume,
                           devices=jax.local_device_count())
    except OSError as e:
        raise InputError(f"{_os_line(e, parts)} (cannot write the chunk files of -o {out})") from None
    resumed = store.count()
    resume = f"kdm-sweep run {args.sweep} -o {out} --resume"
    try:
        res = compute(cfg, progress=False if args.quiet else None, store=store, executor=executor)
    except KeyboardInterrupt:
        print(f"kdm-sweep: interrupted; {store.count()} finished chunks kept in {parts}. "
              f"Resume with: {resume}", file=sys.stderr)
        return 130
    except OSError as e:
        if e.errno not in DISK_ERRNOS:
            raise
        raise RunFault(f"{_os_line(e, parts)}; {store.count()} finished chunks kept in {parts}; "
                       f"free some space, then: {resume}") from None
    try:
        write_result(res, out, provenance(cfg))
    except NonFiniteError as e:
        store.remove()  # they would give the same numbers again
        raise RunFault(f"{e}: the sweep's inputs are beyond what the kernels can compute; nothing written, "
                       f"the chunk files removed") from None
    except OSError as e:
        if e.errno not in DISK_ERRNOS:
            raise
        raise RunFault(f"{_os_line(e, out)}; the result was not written; its {store.count()} chunks are kept in "
                       f"{parts}; free some space, then: {resume}") from None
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
    faults = {k: int(np.sum(x.data)) for k, x in v.items() if k.startswith("nonfinite_")}
    if faults:
        parts.append("not finite (masked): " + ", ".join(f"{n} points in {k}" for k, n in faults.items()))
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
    from ..io.store import is_hdf5_file, open_result

    src, out = Path(args.result), Path(args.output)
    open_result(src).close()
    _output_folder(out)
    if out.exists() or out.is_symlink():
        if _same_file(out, src):
            raise InputError(f"{out}: is the input result file; the atlas never overwrites it (choose another -o)")
        if is_hdf5_file(out):
            raise InputError(f"{out}: is an HDF5 file; the atlas never overwrites one, even with --force "
                             "(choose another -o)")
        if not args.force:
            raise InputError(f"{out}: exists; pass --force to overwrite it")
    tmp = out.with_name(out.name + f".tmp{os.getpid()}")
    try:  # the folder takes a file: found before any drawing
        os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
    except OSError as e:
        raise InputError(f"{_os_line(e, tmp)} (cannot write the atlas -o {out})") from None
    try:
        info = render_atlas(src, tmp)  # it writes tmp.tmp and renames it to tmp
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, out)
    except OSError as e:
        if e.errno not in DISK_ERRNOS:
            raise
        raise RunFault(f"{_os_line(e, out)}; the atlas was not written") from None
    finally:
        for p in (tmp, tmp.with_name(tmp.name + ".tmp")):
            try:
                os.unlink(p)
            except OSError:
                pass
    print(f"{args.output}: {info['pages']} pages, {out.stat().st_size / 1e6:.2f} MB, "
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
    from ..runtime import RuntimeConfigError

    try:
        if args.cmd not in ("info", "atlas"):  # these read a file: no JAX
            from .. import runtime

            runtime.configure(strict=False)
    except RuntimeConfigError as e:  # e.g. a bad KDM_SWEEP_CPU_DEVICES
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print("kdm-sweep: interrupted; nothing was written", file=sys.stderr)
        return 130
    from ..engine.checkpoint import CheckpointError
    from ..engine.watchdog import WatchdogError
    from ..io.keys import ConfigError
    from ..io.store import ResultFileError

    try:
        return {"run": cmd_run, "info": cmd_info, "atlas": cmd_atlas, "validate": cmd_validate,
                "find-selections": cmd_find, "bench": cmd_bench}[args.cmd](args)
    except (ConfigError, ResultFileError, InputError, CheckpointError) as e:
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except RuntimeConfigError as e:  # e.g. a bad KDM_SWEEP_WATCHDOG
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return EXIT_INPUT
    except (WatchdogError, RunFault) as e:  # a chunk failed in every attempt, a full disk: chunks are kept
        print(f"kdm-sweep: error: {e}", file=sys.stderr)
        return EXIT_FAIL
    except KeyboardInterrupt:
        print("kdm-sweep: interrupted; nothing was written under the output name", file=sys.stderr)
        return 130
    except BrokenPipeError:  # pragma: no cover - e.g. `kdm-sweep info X | head`
        return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

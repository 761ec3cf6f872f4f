"""``kdm-sweep bench``: the workloads of SPEC §10, kdm_sweep against its peers.

In one process (each peer beside kdm_sweep in the same run, the ratios printed):

- W1: ``passivity_index`` of ``force`` control, mc2e (θ1, θ2, d4), constant
  M = diag(1, 1, 3), B = 50 I, Kp = 0.6 I, Ki = I, tip/base, 16 × 16 × 4 configurations,
  all 21 selections, 128 log-spaced ω in [1e-2, 1e3]: 2,752,512 Hermitian 6×6 evaluations.
- W1 exact: Property 1 decided without the grid and the index refined
  (:mod:`kdm_sweep.physics.exact_passivity`) at every W1 point, as the sweep's
  ``passivity_exact`` stage runs it after the grid stage: its cost per point beside the
  grid test's, and its verdicts against python-control's ``ispassive`` (an LMI).
- W2: the configurations thinned to 256, all 21 selections, 16 contacts in [0, 0.35] m,
  stiffness {1e3, 1e4}: 172,032 closed-loop 9×9 spectral abscissae.
- W3: mc2e with all four joints (n = 4), constant M = diag(1, 1, 0.05, 3), the gains of
  W1, θ1, θ2 × 16, θ3 ∈ {0, 1}, d4 × 4 (2,048 configurations), all 16 selections, the ω
  grid of W1: 4,194,304 Hermitian 6×6 evaluations; 8 contacts in [0, 0.35] m at
  k_t = 1e3: 262,144 closed-loop 12×12 spectral abscissae (:data:`W3_SWEEP`).
- n = 5, "youBot-sized": the shipped youBot arm URDF, 5 joints, all 7 selections, J at
  the arm_link_5 origin in the tool axes, M(q) from the URDF: the grid of
  ``sweeps/youbot_arm.toml`` (648 configurations, 128 ω in [1e-3, 1e4]: 580,608
  evaluations; 33 contacts × 2 stiffnesses with a 10 N m/rad rotational clamp: 299,376
  closed-loop 15×15 systems) (:data:`N5_SWEEP`).

W3 and n = 5 are built from their sweep texts: the configuration grid, J, M and the
contact offsets come from the sweep's own kinematics stage, Assumption 1 from its
conditions stage, and the kdm_sweep side runs the same :class:`GridKernel` calls as W1
and W2 (:func:`kdm_passivity`, :func:`kdm_closed_loop`; sharded over the host devices
where the kernel is LAPACK-free, ``SAFE_CHUNK`` calls on one device where it is not,
as the sweep does). Their agreement is checked where Assumption 1 holds (the points a
sweep stores): index to 1e-9, classes identical.

Peers: the same maths with NumPy on stacked arrays (``np.linalg.solve`` /
``eigvalsh`` / ``eigvals`` on (..., k, k) stacks), and python-control per system
(``ss(...).frequency_response`` and ``ispassive``) on a subset of W1, reported per
system. The NumPy closed-loop peer of W2 builds its state matrices inside its timing
(as it always has); those of W3 and n = 5 time ``np.linalg.eigvals`` on prebuilt stacks
only (the state matrices are built outside the timing).

Start-up (subprocesses, min / median of a few runs, interleaved): a warm run of a
one-point sweep (:data:`ONE_POINT_SWEEP`, run once first to fill the compilation cache)
against ``python -c "import jax"`` (target <= 2x), ``kdm-sweep --help`` against
``python -c "import numpy"`` (target <= 3x), and where the warm run's seconds go
(:data:`_PROFILE_CODE`: ``jax.monitoring`` events in one more run).

End to end (``--end-to-end``; minutes at full size, not part of the default bench):
the wall time of ``kdm-sweep run`` subprocesses on ``benchmarks/w1_x16.toml``,
``w2_x16.toml``, ``w3_x8.toml`` and ``youbot_n5.toml`` (``[frequency] exact = false``:
the grid test only, the peer's work), start-up included, against a NumPy peer process
(``benchmarks/numpy_peer.py``, run with the same Python) that is given the kinematics
(J, M, contact offsets; written outside its timing) and computes Assumption 1, the
passivity index and the closed-loop classes on stacks; the two results are compared.
Targets: 16×W1 >= 20x, 16×W2 >= 5x, 8×W3 >= 10x.

FLOP count per W1 evaluation (documented, nominal, for kdm_sweep's structured path of
:mod:`kdm_sweep.numerics.spectral`, n = 3): forming ``A`` (≈ 110) and ``G = Ut D Γ D̄ Utᵀ``
(Gram form, triangular ``Ut``, ≈ 140) from the modal factors ≈ 250; scaling and the
sextic ``q`` ≈ 220; the inertia tests of the check ≈ 120; Laguerre steps ≈ 48 each,
≈ 12 per evaluation (mean over W1, both extremes) ≈ 580; Newton polish ≈ 120 each,
≈ 2 per evaluation ≈ 240: ``FLOPS_W1 = 1,410``. (The
straightforward route, a solve per ω and a Hermitian 6×6 ``eigvalsh``, is ≈ 2,000
flops of LAPACK-counted work, and ~1/12 of the speed.) Per W2 system, for the
characteristic-polynomial path of :mod:`kdm_sweep.numerics.hurwitz` (n = 3, degree 9): the pencil
and its determinant with the cancellation bound ≈ 1,000; 16 Graeffe steps ≈ 1,600;
34 Routh tests (Taylor shift + array) ≈ 200 each ≈ 6,800; Newton on Orlando's product
≈ 600: ``FLOPS_W2 = 10,000``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.base import Point
from ..controllers.force import Force, force_nu_fast, force_nu_reference
from ..engine.batching import SAFE_CHUNK, GridKernel, eval_grid, padded_batches
from ..engine.plan import LANES_PER_DEVICE
from ..io.config import all_selections, selection_matrix
from ..physics import environment as env
from ..robots import MC2E

FLOPS_W1 = 250 + 220 + 120 + 580 + 240
FLOPS_W2 = 1000 + 1600 + 6800 + 600
W2_BATCH = 8192  # systems per call and device (measured best on XLA:CPU with every point defined)
SECTIONS = ("w1", "w2", "w3", "n5", "startup", "e2e")
DEFAULT_SECTIONS = ("w1", "w2", "w3", "n5", "startup")  # e2e: --end-to-end (minutes)
TARGETS = {"startup_run": 2.0, "startup_help": 3.0}  # at most this many times the reference
BENCH_DIR = Path(__file__).resolve().parents[2] / "benchmarks"  # the checkout's sweep files and peer

W3_SWEEP = """\
schema = 1
name = "bench-w3"

[robot]
model = "mc2e"
joints = ["theta1", "theta2", "theta3", "d4"]
inertia = { constant = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.05, 0.0], [0.0, 0.0, 0.0, 3.0]] }
instrument_length = 0.35

[controller]
kind = "force"

[axes]
theta1 = { start = -0.6, stop = 0.6, num = 16 }
theta2 = { start = -0.6, stop = 0.6, num = 16 }
theta3 = [0.0, 1.0]
d4 = { start = 0.03, stop = 0.12, num = 4 }
kp = [0.6]
ki = [1.0]
b = [50.0]
contact = { start = 0.0, stop = 0.35, num = 8 }
stiffness = [1000.0]

[selection]
components = "all"

[frequency]
omega = { start = 1e-2, stop = 1e3, num = 128, spacing = "log" }
exact = false
"""
W3_REDUCED = dict(theta1="[-0.6, 0.05, 0.45]", theta2="[-0.35, 0.3]", d4="[0.04, 0.1]",
                  contact="[0.0, 0.2, 0.35]", omega='{ start = 1e-2, stop = 1e3, num = 32, spacing = "log" }')

N5_SWEEP = """\
schema = 1
name = "bench-youbot-n5"

[robot]
model = "urdf"
urdf = "youbot_arm"
tool_link = "arm_link_5"
joints = ["arm_joint_1", "arm_joint_2", "arm_joint_3", "arm_joint_4", "arm_joint_5"]

[expression]
point = "tip"
frame = "tool"

[controller]
kind = "force"

[axes]
arm_joint_1 = [2.9496064358704166]
arm_joint_2 = { start = 0.3, stop = 2.4, num = 6 }
arm_joint_3 = { start = -4.5, stop = -0.5, num = 6 }
arm_joint_4 = { start = 0.3, stop = 3.2, num = 6 }
arm_joint_5 = [0.0, 0.7853981633974483, 1.5707963267948966]
kp = [0.6]
ki = [1.0]
b = [5.0]
contact = { start = -0.4, stop = 0.4, num = 33 }
stiffness = [1000.0, 10000.0]

[environment]
rotational_stiffness = 10.0

[selection]
components = "all"

[frequency]
omega = { start = 1e-3, stop = 1e4, num = 128, spacing = "log" }
exact = false
"""
N5_REDUCED = dict(arm_joint_2="[0.8, 1.9]", arm_joint_3="[-3.0, -1.5]", arm_joint_4="[1.0, 2.5]",
                  arm_joint_5="[0.0, 0.7853981633974483]", contact="[-0.2, 0.1, 0.4]", stiffness="[1000.0]",
                  omega='{ start = 1e-3, stop = 1e4, num = 32, spacing = "log" }')

# The start-up probe: one configuration, one selection, both stages and the exact test
# (what a user's sweep runs), so that its warm run is all start-up.
ONE_POINT_SWEEP = """\
schema = 1
name = "bench-one-point"

[robot]
model = "mc2e"
joints = ["theta1", "theta2", "d4"]
frozen = { theta3 = 0.0 }
inertia = { constant = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]] }

[controller]
kind = "force"

[axes]
theta1 = [0.1]
theta2 = [0.2]
d4 = [0.08]
kp = [0.6]
ki = [1.0]
b = [50.0]
contact = [0.1]
stiffness = [1000.0]

[selection]
components = [["fx", "fy", "fz"]]

[frequency]
omega = { start = 1e-2, stop = 1e3, num = 128, spacing = "log" }
"""

# End to end: (key, label, sweep file in BENCH_DIR, its --reduced replacements, target ratio)
E2E_CASES = (
    ("w1_x16", "16x W1", "w1_x16.toml",
     dict(theta1="{ start = -0.6, stop = 0.6, num = 3 }", theta2="{ start = -0.6, stop = 0.6, num = 3 }",
          d4="[0.05, 0.1]", omega='{ start = 1e-2, stop = 1e3, num = 32, spacing = "log" }'), 20.0),
    ("w2_x16", "16x W2", "w2_x16.toml",
     dict(theta1="{ start = -0.6, stop = 0.6, num = 3 }", theta2="{ start = -0.6, stop = 0.6, num = 3 }",
          contact="{ start = 0.0, stop = 0.35, num = 3 }"), 5.0),
    ("w3_x8", "8x W3", "w3_x8.toml", W3_REDUCED, 10.0),
    ("n5", "n=5 youBot", "youbot_n5.toml", N5_REDUCED, None),
)


def shrink(text: str, **repl) -> str:
    """Replace whole ``key = value`` lines of a sweep text (the first line of each key)."""
    lines = text.splitlines()
    for key, value in repl.items():
        for i, line in enumerate(lines):
            if line.split("=")[0].strip() == key:
                lines[i] = f"{key} = {value}"
                break
        else:
            raise KeyError(key)
    return "\n".join(lines) + "\n"


def workload(scale: int = 1, reduced: bool = False):
    """Arrays of W1/W2. ``scale`` multiplies the configurations (16× for the scale test);
    ``reduced`` shrinks both for CI."""
    n1 = 16 * int(round(np.sqrt(scale))) if scale > 1 else 16
    th = np.linspace(-0.6, 0.6, 4 if reduced else n1)
    d4 = np.linspace(0.03, 0.12, 2 if reduced else 4)
    Q = np.stack([m.ravel() for m in np.meshgrid(th, th, d4, indexing="ij")], -1)
    robot = MC2E(active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.0),),
                 inertia_constant=np.diag([1.0, 1.0, 3.0]))
    labels = all_selections(3)
    S = np.stack([selection_matrix(s) for s in labels])
    omega = np.logspace(-2, 3, 32 if reduced else 128)
    Q2 = Q[:: 4 if not reduced else 2]
    contacts = np.linspace(0.0, 0.35, 4 if reduced else 16)
    K = np.array([1e3, 1e4])
    return dict(robot=robot, Q=Q, S=S, labels=labels, omega=omega, Q2=Q2, contacts=contacts, K=K,
                M=np.diag([1.0, 1.0, 3.0]), B=50.0 * np.eye(3), Kp=0.6 * np.eye(3), Ki=np.eye(3))


def sweep_workload(text: str, reduce: dict | None = None):
    """The arrays of a one-gain-point force sweep (W3, n = 5) from its sweep text, through
    the sweep's own stages: the configuration grid, J, M and the contact offsets of its
    kinematics stage, Assumption 1 over (configuration, selection) of its conditions stage.
    ``M`` is (n, n) where it is the same at every configuration, else (C, n, n)."""
    from ..engine.batching import evaluate
    from ..engine.plan import Plan
    from ..io.config import parse_sweep

    cfg = parse_sweep(shrink(text, **reduce) if reduce else text)
    plan = Plan(cfg)
    if len(plan.G) != 1 or not isinstance(cfg.controller, Force):
        raise ValueError("sweep_workload: one gain point of force control")
    kin = evaluate(plan.stage("kinematics").kernel, [plan.Q], chunk=4096)
    defined = evaluate(plan.stage("conditions").kernel, [kin, plan.S], chunk=4096)[0]
    J, M, r = (np.asarray(x) for x in (kin.J, kin.M, kin.r))
    if np.array_equal(M, np.broadcast_to(M[:1], M.shape)):
        M = M[0]
    kp, ki, b = plan.G[0]
    n = cfg.n
    return dict(cfg=cfg, n=n, Q=plan.Q, J=J, M=M, r=r, defined=np.asarray(defined, bool), S=plan.S,
                labels=cfg.selections, omega=np.asarray(plan.omega), contacts=np.asarray(plan.contacts),
                K=np.asarray(plan.K, float), kr=float(cfg.rotational_stiffness),
                B=b * np.eye(n), Kp=kp * np.eye(n), Ki=ki * np.eye(n))


# --------------------------------------------------------------------------- kdm_sweep
def _kinematics(w, Q):
    robot = w["robot"]

    def kin(q):
        J = robot.jacobian(q, "tip", "base")
        p = robot.expression_point(q, "tip")
        r = jax.vmap(lambda c: robot.contact_point(q, c) - p)(jnp.asarray(w["contacts"]))
        return J, r
    J, r = jax.jit(jax.vmap(kin))(jnp.asarray(Q))
    return np.asarray(J), np.asarray(r)


def _jit_s(t_first, t, total, batch):
    """Compilation time of a first call: its time less that of one steady call."""
    return max(t_first - t / -(-total // batch), 0.0)


def _timed(gk, placed, total, batch):
    """``(outputs, seconds, first-call seconds)`` of a :class:`GridKernel` over a flat grid,
    the first call (compilation) timed apart. A kernel with a fallback runs the grid once
    more before the timed pass, so that the fallback's compilation is not counted as
    throughput."""
    t0 = time.perf_counter()
    jax.block_until_ready(gk.dispatch(placed, np.arange(batch) % total))
    t_first = time.perf_counter() - t0
    if gk.ref is not None:
        eval_grid(gk, placed, 0, total, batch)
    t0 = time.perf_counter()
    out = eval_grid(gk, placed, 0, total, batch)
    return out, time.perf_counter() - t0, t_first


def _config_group(J, M, *rest):
    """The configuration group of a kernel and how a point reads ``(J, M, *rest)`` from
    it: a constant ``M`` (n, n) stays a constant of the kernel, a (C, n, n) one is gathered."""
    if np.ndim(M) == 2:
        Mc = jnp.asarray(M)
        return (J, *rest), lambda c: (c[0], Mc, *c[1:])
    return (J, M, *rest), lambda c: tuple(c)


def kdm_passivity(J, M, B, Kp, Ki, S, omega, lanes=None):
    """``min_ω ν`` over (configuration, selection) by the force controller's kernel
    (:func:`kdm_sweep.controllers.force.force_nu_fast`: certified structured path for
    n <= 5 with the ``eigvalsh`` fallback), compiled and batched by
    the sweep's engine: sharded calls of ``LANES_PER_DEVICE`` (point, ω) lanes per device
    where the kernel is LAPACK-free, else ``SAFE_CHUNK`` points per call on one device
    (what the sweep's passivity stage does). Returns ``(index (C, Ns), s, first-call s,
    points per call, sharded)``."""
    B, Kp, Ki, om = (jnp.asarray(x) for x in (B, Kp, Ki, omega))
    group, read = _config_group(J, M)

    def fast(c, S_):
        J_, M_ = read(c)
        nu, ok = force_nu_fast(J_, M_, B, Kp, Ki, S_, om)
        return jnp.min(nu), jnp.all(ok)

    def reference(c, S_):
        J_, M_ = read(c)
        return (jnp.min(force_nu_reference(J_, M_, B, Kp, Ki, S_, om)),)

    Ns = len(S)
    shard = Force().lapack_free("passivity", J.shape[-1])
    gk = GridKernel(fast, (len(J), Ns), reference, shard=shard)
    batch = gk.devices * max(1, (lanes or LANES_PER_DEVICE) // len(om)) if shard else SAFE_CHUNK
    (idx,), t, t_first = _timed(gk, gk.put([group, S]), len(J) * Ns, batch)
    return idx.reshape(len(J), Ns), t, t_first, batch, shard


def kdm_w1(w, J, lanes=None):
    """passivity_index over (configuration, selection) of W1 (:func:`kdm_passivity`)."""
    idx, t, t_first, batch, _ = kdm_passivity(J, w["M"], w["B"], w["Kp"], w["Ki"], w["S"], w["omega"], lanes)
    return idx, t, t_first, batch


def kdm_w1_exact(w, J):
    """The sweep's passivity stages on W1's points, as ``[frequency] exact`` runs them: the
    grid verdict alone (``exact = false``; fast path, ``eigvalsh`` fallback; sharded), the
    grid stage with the refined index (sharded), and the exact verdict where the grid says
    passive (the zeros by NumPy on the host between two sharded kernels, calls of
    ``GATED_CALL``). Returns ``(grid outputs, exact
    outputs, grid s, refined-grid s, exact s)``."""
    from ..physics import exact_passivity as ex

    M, B, Kp, Ki = (jnp.asarray(w[k]) for k in ("M", "B", "Kp", "Ki"))
    om = jnp.asarray(w["omega"])
    plan = ex.index_plan(w["omega"])
    ctrl = Force()
    pt = lambda J_, S: Point(J_, M, Kp, Ki, B, S)  # noqa: E731
    Ns = len(w["S"])
    total = len(J) * Ns
    gk_batch = max(1, LANES_PER_DEVICE // len(om))
    gk = GridKernel(lambda J_, S: ctrl.passivity(pt(J_, S), om), (len(J), Ns),
                    lambda J_, S: ctrl.passivity_reference(pt(J_, S), om), shard=True)
    _, t_grid, _ = _timed(gk, gk.put([J, w["S"]]), total, gk.devices * gk_batch)
    rk = GridKernel(lambda J_, S: ctrl.passivity_refined(pt(J_, S), om, plan), (len(J), Ns),
                    lambda J_, S: ctrl.passivity_refined(pt(J_, S), om, plan, fast=False)[:5], shard=True)
    batch = rk.devices * max(1, LANES_PER_DEVICE // ex.index_lanes(plan))
    grid, t_refined, _ = _timed(rk, rk.put([J, w["S"]]), total, batch)
    gated = np.flatnonzero(np.asarray(grid[2]) != 0)
    exact = [np.array(x) for x in ex.skipped_verdict(tuple(grid))]
    t_exact = 0.0
    if len(gated):
        from ..engine.stages import GATED_CALL

        zk = GridKernel(lambda J_, S: ctrl.passivity_zeros(pt(J_, S), om), (len(J), Ns), shard=True)
        zplaced = zk.put([J, w["S"]])
        zk.dispatch(zplaced, np.resize(gated, GATED_CALL))  # compile, untimed
        ek = GridKernel(lambda J_, S, g: ctrl.passivity_exact(pt(J_, S), om, g[:5], g[5:]), (len(J), Ns),
                        lambda J_, S, g: ctrl.passivity_exact(pt(J_, S), om, g[:5], g[5:], fast=False)[:4],
                        shard=True)
        t0 = time.perf_counter()
        zeros = eval_grid(zk, zplaced, 0, total, GATED_CALL, keep=lambda i: np.asarray(grid[2])[i] != 0)
        b, rcond = ex.breakpoints_host(*(z[gated] for z in zeros))
        t_zeros = time.perf_counter() - t0
        nb = b.shape[-1]
        full_b, full_r = np.ones((total, nb)), np.zeros(total)
        full_b[gated], full_r[gated] = b, rcond
        placed = ek.put([J, w["S"], tuple(grid) + (full_b, full_r)])
        jax.block_until_ready(ek.dispatch(placed, np.resize(gated, GATED_CALL)))  # compile, untimed
        t0 = time.perf_counter()
        for idx, e in padded_batches(gated, GATED_CALL):
            out = ek.collect(placed, idx, ek.dispatch(placed, idx))
            for x, o in zip(exact, out):
                x[idx[:e]] = o[:e]
        t_exact = t_zeros + time.perf_counter() - t0
    return grid, exact, t_grid, t_refined, t_exact


def kdm_closed_loop(J, M, r, B, Kp, Ki, S, K, kr=0.0, chunk=None):
    """Spectral abscissa and class over (configuration, selection, contact, stiffness) by
    the force controller's closed-loop kernel
    (:meth:`~kdm_sweep.controllers.Controller.closed_loop_fast`: the certified char-poly
    path, ``eig`` at the points it does not certify, as the sweep's stage), sharded,
    ``W2_BATCH`` systems per call and device. Returns ``(α, class, s, first-call s,
    index grid, systems per call)``."""
    B, Kp, Ki = (jnp.asarray(x) for x in (B, Kp, Ki))
    De = env.environment_matrix(0.0, 0.0)
    group, read = _config_group(J, M, r)
    ctrl = Force()

    def args(c, S_, ci, k):
        J_, M_, r_ = read(c)
        return Point(J_, M_, Kp, Ki, B, S_), r_[ci], env.environment_matrix(k, kr), De

    sizes = (len(J), len(S), r.shape[1], len(K))
    gk = GridKernel(lambda *a: ctrl.closed_loop_fast(*args(*a)), sizes,
                    lambda *a: ctrl.closed_loop_reference(*args(*a)), shard=True)
    total = int(np.prod(sizes))
    chunk = -(-min(chunk or W2_BATCH * gk.devices, total) // gk.devices) * gk.devices
    (alpha, cls), t, t_first = _timed(gk, gk.put([group, S, np.arange(sizes[2]), K]), total, chunk)
    grid = np.stack([g.ravel() for g in np.meshgrid(*[np.arange(n) for n in sizes], indexing="ij")], -1)
    return alpha, cls, t, t_first, grid, chunk


def kdm_w2(w, J, r, chunk=None):
    """Spectral abscissa and class of W2 (:func:`kdm_closed_loop`)."""
    return kdm_closed_loop(J, w["M"], r, w["B"], w["Kp"], w["Ki"], w["S"], w["K"], 0.0, chunk)


# --------------------------------------------------------------------------- NumPy peer
def numpy_passivity(J, M, B, Kp, Ki, S, omega):
    """``(min_ω ν over (configuration, selection), seconds)``: per configuration, one
    ``np.linalg.solve`` and one ``np.linalg.eigvalsh`` on the (selections, ω, 6, 6) stack.
    ``M``: (n, n), or (C, n, n) per configuration."""
    t0 = time.perf_counter()
    s = 1j * omega
    C = Kp[None] + Ki[None] / s[:, None, None]
    A0 = s[:, None, None] * M + B if np.ndim(M) == 2 else None  # (W, n, n)
    out = np.empty((len(J), len(S)))
    for c in range(len(J)):
        A = A0 if A0 is not None else s[:, None, None] * M[c] + B
        Jt = J[c].T
        rhs = Jt[None, None] + np.einsum("wij,sjk->swik", C, Jt[None] @ S)  # (S, W, n, 6)
        X = np.linalg.solve(np.broadcast_to(A, rhs.shape[:2] + A.shape[1:]), rhs)
        Y = J[c][None, None] @ X
        H = Y + np.conj(np.swapaxes(Y, -1, -2))
        lam = np.linalg.eigvalsh(H)
        scale = np.abs(lam).max(-1)
        nu = np.where(scale > 0, lam[..., 0] / np.where(scale > 0, scale, 1), 0.0)
        out[c] = nu.min(-1)
    return out, time.perf_counter() - t0


def numpy_w1(w, J):
    return numpy_passivity(J, w["M"], w["B"], w["Kp"], w["Ki"], w["S"], w["omega"])


def numpy_state_matrices(J, M, r, S, K, grid, B, Kp, Ki, kr=0.0, block=65536):
    """The (systems, 3n, 3n) stack of SPEC §5 state matrices over the index ``grid``
    (configuration, selection, contact, stiffness), built in blocks of ``block``."""
    n = J.shape[-1]
    Minv_all = np.linalg.inv(M)  # (n, n) or (C, n, n)
    A = np.zeros((len(grid), 3 * n, 3 * n))
    for s0 in range(0, len(grid), block):
        g = grid[s0:s0 + block]
        m = len(g)
        Jg, rg = J[g[:, 0]], r[g[:, 0], g[:, 2]]
        Sg, k = S[g[:, 1]], K[g[:, 3]]
        Minv = Minv_all if Minv_all.ndim == 2 else Minv_all[g[:, 0]]
        T = np.tile(np.eye(6), (m, 1, 1))
        T[:, 0, 4], T[:, 0, 5] = rg[:, 2], -rg[:, 1]
        T[:, 1, 3], T[:, 1, 5] = -rg[:, 2], rg[:, 0]
        T[:, 2, 3], T[:, 2, 4] = rg[:, 1], -rg[:, 0]
        Ke = np.zeros((m, 6, 6))
        Ke[:, [0, 1, 2], [0, 1, 2]] = k[:, None]
        Ke[:, [3, 4, 5], [3, 4, 5]] = kr
        Jc = T @ Jg
        Ga = np.swapaxes(Jc, 1, 2) @ Ke @ Jc
        Gm = np.swapaxes(Jg, 1, 2) @ Sg @ np.swapaxes(T, 1, 2) @ Ke @ Jc
        a = A[s0:s0 + m]
        a[:, :n, n:2 * n] = np.eye(n)
        a[:, n:2 * n, :n] = -Minv @ (Ga + Kp @ Gm)
        a[:, n:2 * n, n:2 * n] = -Minv @ B
        a[:, n:2 * n, 2 * n:] = Minv @ Ki
        a[:, 2 * n:, :n] = -Gm
    return A


def numpy_abscissa_class(A, block=32768, scale=False):
    """``(α, class)`` of a stack of state matrices: ``np.linalg.eigvals`` per block,
    ε = 1e-9 max(1, max|λ|) (SPEC §5); with ``scale``, also ``max(1, max|λ|)``."""
    alpha, cls, lam_max = np.empty(len(A)), np.empty(len(A), np.int8), np.empty(len(A))
    for s0 in range(0, len(A), block):
        lam = np.linalg.eigvals(A[s0:s0 + block])
        a = lam.real.max(-1)
        lam_max[s0:s0 + block] = np.maximum(1.0, np.abs(lam).max(-1))
        eps = 1e-9 * lam_max[s0:s0 + block]
        alpha[s0:s0 + block] = a
        cls[s0:s0 + block] = np.where(a > eps, 2, np.where(a < -eps, 0, 1))
    return (alpha, cls, lam_max) if scale else (alpha, cls)


def numpy_w2(w, J, r, grid):
    """W2's NumPy peer: the state matrices built and their eigenvalues, both timed."""
    t0 = time.perf_counter()
    A = numpy_state_matrices(J, w["M"], r, w["S"], w["K"], grid, w["B"], w["Kp"], w["Ki"])
    alpha, cls = numpy_abscissa_class(A)
    return alpha, cls, time.perf_counter() - t0


# --------------------------------------------------------------------------- python-control peer
def control_w1(w, J, idx_points):
    import control

    M, B, Kp, Ki = w["M"], w["B"], w["Kp"], w["Ki"]
    n = 3
    Minv = np.linalg.inv(M)
    out, t_fr, t_isp, n_isp, isp = [], 0.0, 0.0, 0, []
    for c, s in idx_points:
        S = w["S"][s]
        Jc = J[c]
        # states [q̇; z], z = -∫ J^T S (-u)... input u = -w_e, output v = J q̇
        A = np.block([[-Minv @ B, Minv @ Ki], [np.zeros((n, n)), np.zeros((n, n))]])
        Bu = np.vstack([Minv @ (Jc.T + Kp @ Jc.T @ S), Jc.T @ S])
        C = np.hstack([Jc, np.zeros((6, n))])
        sys = control.ss(A, Bu, C, np.zeros((6, 6)))
        t0 = time.perf_counter()
        fr = sys.frequency_response(w["omega"])
        Y = np.moveaxis(np.asarray(fr.complex), -1, 0)
        H = Y + np.conj(np.swapaxes(Y, -1, -2))
        lam = np.linalg.eigvalsh(H)
        scale = np.abs(lam).max(-1)
        out.append(float(np.min(np.where(scale > 0, lam[:, 0] / np.where(scale > 0, scale, 1), 0.0))))
        t_fr += time.perf_counter() - t0
        if n_isp < 5:
            t0 = time.perf_counter()
            try:
                isp.append((c, s, bool(control.ispassive(sys))))
            except Exception:  # noqa: BLE001 - cvxopt may call the integrator case ill-posed
                pass
            t_isp += time.perf_counter() - t0
            n_isp += 1
    return np.array(out), t_fr, t_isp / max(n_isp, 1), isp


def matmul_rate(n=1024, reps=3):
    a = np.random.default_rng(0).standard_normal((n, n))
    a @ a
    t0 = time.perf_counter()
    for _ in range(reps):
        a @ a
    return 2 * n**3 * reps / (time.perf_counter() - t0)


# --------------------------------------------------------------------------- W3 and n = 5
def run_sweep_workload(text, reduce=None, label=""):
    """Passivity and closed loop of a sweep workload (W3, n = 5): kdm_sweep and the NumPy
    stacks side by side, agreement where Assumption 1 holds."""
    t0 = time.perf_counter()
    w = sweep_workload(text, reduce)
    t_kin = time.perf_counter() - t0
    J, M, r, S, defined = w["J"], w["M"], w["r"], w["S"], w["defined"]
    n, C, Ns = w["n"], len(w["J"]), len(w["S"])
    evals = C * Ns * len(w["omega"])
    idx_k, t_k1, t_first1, batch1, shard1 = kdm_passivity(J, M, w["B"], w["Kp"], w["Ki"], S, w["omega"])
    idx_n, t_n1 = numpy_passivity(J, M, w["B"], w["Kp"], w["Ki"], S, w["omega"])
    d_idx = np.abs(idx_k - idx_n)[defined]
    a_k, c_k, t_k2, t_first2, grid, batch2 = kdm_closed_loop(J, M, r, w["B"], w["Kp"], w["Ki"], S, w["K"], w["kr"])
    A = numpy_state_matrices(J, M, r, S, w["K"], grid, w["B"], w["Kp"], w["Ki"], w["kr"])  # outside the timing
    t0 = time.perf_counter()
    a_n, c_n, scale = numpy_abscissa_class(A, scale=True)
    t_n2 = time.perf_counter() - t0
    del A
    keep = defined[grid[:, 0], grid[:, 1]]
    systems = len(grid)
    diff = keep & (c_k.astype(int) != c_n.astype(int))
    pas = {"evaluations": evals, "values": int(idx_k.size), "defined": int(defined.sum()),
           "kdm_evals_per_s": evals / t_k1, "numpy_evals_per_s": evals / t_n1, "ratio_vs_numpy": t_n1 / t_k1,
           "jit_compile_s": _jit_s(t_first1, t_k1, C * Ns, batch1), "sharded": bool(shard1),
           "points_per_call": int(batch1),
           "max_abs_diff_numpy": float(d_idx.max()) if d_idx.size else 0.0}
    cl = {"systems": systems, "defined": int(keep.sum()), "matrix": 3 * n,
          "kdm_systems_per_s": systems / t_k2, "numpy_systems_per_s": systems / t_n2, "ratio_vs_numpy": t_n2 / t_k2,
          "jit_compile_s": _jit_s(t_first2, t_k2, systems, batch2),
          "classes_identical": not bool(diff.any()), "classes_differing": int(diff.sum()),
          "class_counts": {name: int(np.sum(c_k[keep] == k)) for k, name in
                           ((0, "stable"), (1, "marginal"), (2, "unstable"))},
          "max_abs_diff_alpha": float(np.abs(a_k - a_n)[keep].max()) if keep.any() else 0.0,
          "max_scaled_diff_alpha": float((np.abs(a_k - a_n) / scale)[keep].max()) if keep.any() else 0.0}
    return {"label": label, "n": n, "configurations": C, "selections": Ns, "omega": len(w["omega"]),
            "contacts": int(r.shape[1]), "stiffnesses": len(w["K"]), "kinematics_s": t_kin,
            "passivity": pas, "closed_loop": cl,
            "agree": pas["max_abs_diff_numpy"] <= 1e-9 and cl["classes_identical"]
            and cl["max_scaled_diff_alpha"] <= 1e-9}


# --------------------------------------------------------------------------- subprocesses
def kdm_command() -> list[str]:
    """How to start ``kdm-sweep`` with this Python: its console script beside the
    interpreter, else ``python -m kdm_sweep``."""
    script = Path(sys.executable).parent / "kdm-sweep"
    return [str(script)] if script.exists() else [sys.executable, "-m", "kdm_sweep"]


# Runs a command and writes [wall s, peak RSS KiB, exit code] to argv[1]. The peak RSS of a
# child counts what it inherited at fork time, so the bench (hundreds of MB) does not fork
# the measured commands itself: this small interpreter (-S: no site) does.
_TIMER_CODE = (
    "import json, resource, subprocess, sys, time\n"
    "t = time.perf_counter()\n"
    "rc = subprocess.call(sys.argv[2:])\n"
    "w = time.perf_counter() - t\n"
    "m = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss\n"
    "open(sys.argv[1], 'w').write(json.dumps([w, m, rc]))\n")


def timed_process(cmd, env=None, cwd=None):
    """``(wall s, peak RSS MB, exit code, output)`` of one subprocess, timed and measured by
    a small intermediate interpreter (:data:`_TIMER_CODE`)."""
    with tempfile.TemporaryFile() as log, tempfile.TemporaryDirectory(prefix="kdm_bench_t_") as d:
        rec = Path(d) / "t.json"
        p = subprocess.run([sys.executable, "-S", "-c", _TIMER_CODE, str(rec), *map(str, cmd)],
                           stdout=log, stderr=subprocess.STDOUT, env=env, cwd=cwd)
        log.seek(0)
        text = log.read().decode(errors="replace")
        if not rec.exists():
            return float("nan"), float("nan"), p.returncode or 1, text
        wall, rss, rc = json.loads(rec.read_text())
    return float(wall), rss / 1024.0, int(rc), text


def _checked(cmd, **kw):
    wall, rss, rc, text = timed_process(cmd, **kw)
    if rc != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))}: exit {rc}\n{text[-2000:]}")
    return wall, rss, text


def _stats(xs):
    return {"min": float(min(xs)), "median": float(statistics.median(xs)), "runs": [float(x) for x in xs]}


# Run inside one more warm run of the one-point sweep: where its seconds go, from
# jax.monitoring's events (tracing, lowering to MLIR, compilation, persistent-cache reads),
# the sweep's own stage timings and the time spent writing the result.
_PROFILE_CODE = r"""
import json, sys, time
t0 = time.perf_counter()
import jax
t_jax = time.perf_counter() - t0
import jax.monitoring as mon
ev = {}
def on(name, d, **kw):
    e = ev.setdefault(name, [0.0, 0]); e[0] += d; e[1] += 1
mon.register_event_duration_secs_listener(on)
t1 = time.perf_counter()
from kdm_sweep.apps import cli
import kdm_sweep.api, kdm_sweep.engine.sweep as sw, kdm_sweep.io.store as store
t_imp = time.perf_counter() - t1
info = {}
run_sweep, write_result = sw.run_sweep, store.write_result
def run_sweep_(*a, **k):
    r = run_sweep(*a, **k); info["stages"] = dict(r.timings); return r
def write_result_(*a, **k):
    t = time.perf_counter(); p = write_result(*a, **k); info["write"] = time.perf_counter() - t; return p
sw.run_sweep, store.write_result = run_sweep_, write_result_
t2 = time.perf_counter()
rc = cli.main(sys.argv[1:])
t_main = time.perf_counter() - t2
print("KDM_PROFILE " + json.dumps(dict(rc=rc, import_jax=t_jax, imports=t_imp, main=t_main,
      inside=time.perf_counter() - t0, events=ev, **info)), flush=True)
if cli._quick_exit_ok():  # as the console script ends
    import os
    os._exit(rc)
"""


def profile_one_point(sweep, out):
    """Where a warm one-point run's seconds go (one run with :data:`_PROFILE_CODE`)."""
    wall, _, text = _checked([sys.executable, "-c", _PROFILE_CODE, "run", str(sweep), "-o", str(out),
                              "--force", "--quiet"])
    p = json.loads(next(line for line in text.splitlines() if line.startswith("KDM_PROFILE "))[12:])
    ev = {k.rsplit("/", 1)[-1]: v for k, v in p["events"].items()}
    g = lambda k, i=0: ev.get(k, [0.0, 0])[i]  # noqa: E731
    trace, lower = g("jaxpr_trace_duration"), g("jaxpr_to_mlir_module_duration")
    backend, cache = g("backend_compile_duration"), g("cache_retrieval_time_sec")
    write = p.get("write", 0.0)
    return {"wall": wall, "interpreter": max(wall - p["inside"], 0.0), "import_jax": p["import_jax"],
            "imports_other": p["imports"], "trace": trace, "lower": lower, "cache_load": cache,
            "compile": max(backend - cache, 0.0), "functions": int(g("jaxpr_trace_duration", 1)),
            "compile_saved": g("compile_time_saved_sec"), "write": write,
            "execute_and_host": max(p["main"] - trace - lower - backend - write, 0.0),
            "stages": p.get("stages", {})}


def startup(reps=5, workdir=None):
    """Start-up in subprocesses, the runs interleaved: a warm one-point sweep (after one
    run that fills the compilation cache) against ``python -c "import jax"``, and
    ``kdm-sweep --help`` against ``python -c "import numpy"``; then one profiled run."""
    with tempfile.TemporaryDirectory(prefix="kdm_bench_", dir=workdir) as d:
        sweep, out = Path(d) / "one_point.toml", Path(d) / "one_point.h5"
        sweep.write_text(ONE_POINT_SWEEP)
        run = kdm_command() + ["run", str(sweep), "-o", str(out), "--force", "--quiet"]
        cold, _, _ = _checked(run)
        cmds = {"run": run, "import_jax": [sys.executable, "-c", "import jax"],
                "help": kdm_command() + ["--help"], "import_numpy": [sys.executable, "-c", "import numpy"]}
        times = {k: [] for k in cmds}
        for _ in range(reps):
            for k, c in cmds.items():
                times[k].append(_checked(c)[0])
        prof = profile_one_point(sweep, out)
    st = {k: _stats(v) for k, v in times.items()}
    res = {"reps": reps, "first_run_s": cold, **st, "profile": prof}
    res["run_over_import_jax"] = st["run"]["median"] / st["import_jax"]["median"]
    res["help_over_import_numpy"] = st["help"]["median"] / st["import_numpy"]["median"]
    res["run_target_met"] = res["run_over_import_jax"] <= TARGETS["startup_run"]
    res["help_target_met"] = res["help_over_import_numpy"] <= TARGETS["startup_help"]
    return res


# --------------------------------------------------------------------------- end to end
def _peer_inputs(cfg, path):
    """The NumPy peer's inputs (the sweep's kinematics, its grids), written outside any timing."""
    from ..engine.batching import evaluate
    from ..engine.plan import Plan

    plan = Plan(cfg)
    kin = evaluate(plan.stage("kinematics").kernel, [plan.Q], chunk=4096)
    np.savez(path, J=np.asarray(kin.J), M=np.asarray(kin.M), r=np.asarray(kin.r), S=plan.S, G=plan.G,
             omega=np.asarray(plan.omega if cfg.has_passivity else np.zeros(0)),
             K=np.asarray(plan.K if cfg.has_closed_loop else np.zeros(0), float),
             kr=float(cfg.rotational_stiffness), dt=float(cfg.damping), dr=float(cfg.rotational_damping))
    return plan


def _compare(plan, result_path, peer_path):
    """kdm_sweep's result file against the peer's output: Assumption 1 masks, the index
    (max |Δ|) and the classes (count of points that differ)."""
    from ..api import open as open_dataset

    cfg = plan.cfg
    ds = open_dataset(result_path)
    peer = np.load(peer_path)
    C, Ng, Ns = len(plan.Q), len(plan.G), len(plan.S)
    out = {"masks_identical": True}
    if cfg.has_passivity:
        stage = plan.stage("passivity")
        k = ds["passivity_index"].transpose(*plan.variable_dims(stage)).values.reshape(C, Ng, Ns)
        p = peer["passivity_index"]
        out["masks_identical"] &= bool(np.array_equal(np.isnan(k), np.isnan(p)))
        both = ~np.isnan(k) & ~np.isnan(p)
        out["index_points"] = int(both.sum())
        out["max_abs_diff_index"] = float(np.abs(k - p)[both].max()) if both.any() else 0.0
    if cfg.has_closed_loop:
        stage = plan.stage("closed_loop")
        p = peer["stability_class"]
        k = ds["stability_class"].transpose(*plan.variable_dims(stage)).values.reshape(p.shape)
        out["masks_identical"] &= bool(np.array_equal(k < 0, p < 0))
        out["systems"] = int(np.sum(p >= 0))
        out["classes_differing"] = int(np.sum(k.astype(int) != p.astype(int)))
    out["agree"] = out["masks_identical"] and out.get("max_abs_diff_index", 0.0) <= 1e-9 \
        and out.get("classes_differing", 0) == 0
    return out


def _work(cfg, plan):
    C, Ng, Ns = len(plan.Q), len(plan.G), len(plan.S)
    w = {"configurations": C, "selections": Ns, "n": cfg.n}
    if cfg.has_passivity:
        w["evaluations"] = C * Ng * Ns * len(plan.omega)
    if cfg.has_closed_loop:
        w["systems"] = C * Ng * Ns * len(plan.contacts) * len(plan.K)
    return w


def end_to_end(bench_dir=None, reduced=False, reps=2, parallel_peers=False, workdir=None, cases=None):
    """``kdm-sweep run`` subprocesses on the benchmark sweep files against the NumPy peer
    process (module docstring). ``reps``: kdm runs per sweep (the first may compile; the
    ratio uses the fastest). ``parallel_peers``: start the peers side by side, one thread
    each (a machine with free cores, e.g. a GPU host), after all kdm runs. ``cases``: keys of
    :data:`E2E_CASES`, or case tuples like its entries (a sweep file name is relative to
    ``bench_dir``)."""
    from ..io.config import parse_sweep

    bench_dir = Path(bench_dir or BENCH_DIR)
    peer_script = bench_dir / "numpy_peer.py"
    if not peer_script.exists():
        raise FileNotFoundError(f"{peer_script}: the NumPy peer (run from a checkout, or pass --bench-dir)")
    todo = [c for c in E2E_CASES if c[0] in cases] if cases is not None and all(isinstance(c, str) for c in cases) \
        else list(cases or E2E_CASES)
    res = {"reps": reps, "reduced": reduced, "parallel_peers": parallel_peers, "cases": {}}
    with tempfile.TemporaryDirectory(prefix="kdm_bench_e2e_", dir=workdir) as d:
        d = Path(d)
        jobs = []
        for key, label, fname, repl, target in todo:
            text = (bench_dir / fname).read_text()
            if reduced:
                text = shrink(text, **repl)
            cfg = parse_sweep(text, str(bench_dir / fname))
            if cfg.has_passivity and cfg.exact_passivity:
                raise ValueError(f"{fname}: set [frequency] exact = false (the peer does no exact test)")
            sweep, out, inp, pout = (d / f"{key}{ext}" for ext in (".toml", ".h5", "_in.npz", "_peer.npz"))
            sweep.write_text(text)
            plan = _peer_inputs(cfg, inp)
            runs = [timed_process(kdm_command() + ["run", str(sweep), "-o", str(out), "--force", "--quiet"])
                    for _ in range(reps)]
            exact = []  # the same sweep with the default [frequency] exact = true: what the exact test costs
            if cfg.has_passivity:
                xsweep = d / f"{key}_exact.toml"
                xsweep.write_text("\n".join(ln for ln in text.splitlines() if ln.replace(" ", "") != "exact=false"))
                exact = [timed_process(kdm_command() + ["run", str(xsweep), "-o", str(d / f"{key}_exact.h5"),
                                                        "--force", "--quiet"]) for _ in range(reps)]
            for wall, rss, rc, text_ in runs + exact:
                if rc != 0:
                    raise RuntimeError(f"kdm-sweep run {fname}: exit {rc}\n{text_[-2000:]}")
            jobs.append((key, label, target, cfg, plan, out, inp, pout, runs, exact))
        peer_env = dict(os.environ)
        if parallel_peers:
            peer_env.update({k: "1" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
        cmds = [[sys.executable, str(peer_script), str(inp), str(pout)] for *_, inp, pout, _, _ in jobs]
        if parallel_peers:
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(len(cmds)) as ex:
                peers = list(ex.map(lambda c: timed_process(c, env=peer_env), cmds))
        else:
            peers = [timed_process(c, env=peer_env) for c in cmds]
        for (key, label, target, cfg, plan, out, inp, pout, runs, exact), (pw, prss, prc, ptext) in zip(jobs, peers):
            if prc != 0:
                raise RuntimeError(f"numpy peer {key}: exit {prc}\n{ptext[-2000:]}")
            walls = [r[0] for r in runs]
            best = min(walls)
            case = {"label": label, **_work(cfg, plan), "kdm_s": _stats(walls),
                    "kdm_rss_mb": max(r[1] for r in runs), "peer_s": pw, "peer_rss_mb": prss,
                    "kdm_summary": runs[-1][3].strip().splitlines()[-1] if runs[-1][3].strip() else "",
                    "peer_compute_s": float(np.load(pout)["seconds"]), "ratio": pw / best, "target": target,
                    "target_met": None if target is None else pw / best >= target,
                    **_compare(plan, out, pout)}
            if exact:
                case["kdm_exact_s"] = _stats([r[0] for r in exact])
                case["exact_over_grid"] = min(r[0] for r in exact) / best
            res["cases"][key] = case
    res["agree"] = all(c["agree"] for c in res["cases"].values())
    return res


# --------------------------------------------------------------------------- the bench
def run_bench(reduced=False, scale=1, control_points=48, sections=None, startup_reps=None, e2e_reps=None,
              parallel_peers=False, bench_dir=None, e2e_cases=None):
    """The bench's results (a JSON-able dict). ``sections``: a subset of :data:`SECTIONS`
    (default :data:`DEFAULT_SECTIONS`); ``reduced``: small sizes (CI), agreement not speed."""
    from .. import runtime

    runtime.ensure()
    sections = tuple(DEFAULT_SECTIONS if sections is None else sections)
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown bench sections {sorted(unknown)}; choose from {', '.join(SECTIONS)}")
    res = {"workload": "reduced" if reduced else ("full" if scale == 1 else f"{scale}x W1/W2"),
           "sections": list(sections), "device": f"{jax.devices()[0].platform}", "devices": jax.local_device_count()}
    agree, timings = [], {}
    t0 = time.perf_counter()
    if "w1" in sections or "w2" in sections:
        res.update(_w1_w2(reduced, scale, control_points, "w1" in sections, "w2" in sections))
        agree.append(res.pop("_agree"))
        timings["w1_w2"] = time.perf_counter() - t0
    for key, sec, text, repl, label in (("W3", "w3", W3_SWEEP, W3_REDUCED, "W3 n=4 mc2e"),
                                        ("N5", "n5", N5_SWEEP, N5_REDUCED, "n=5 youBot arm")):
        if sec in sections:
            t0 = time.perf_counter()
            res[key] = run_sweep_workload(text, repl if reduced else None, label)
            agree.append(res[key]["agree"])
            timings[sec] = time.perf_counter() - t0
    res["matmul_gflops"] = matmul_rate() / 1e9
    for k in ("W1", "W2"):
        if k in res:
            res[k]["fraction_of_matmul_rate"] = res[k]["gflops"] / res["matmul_gflops"]
    if "startup" in sections:
        t0 = time.perf_counter()
        res["startup"] = startup(startup_reps or (1 if reduced else 5))
        timings["startup"] = time.perf_counter() - t0
    if "e2e" in sections:
        t0 = time.perf_counter()
        res["end_to_end"] = end_to_end(bench_dir, reduced, e2e_reps or (1 if reduced else 2), parallel_peers,
                                        cases=e2e_cases)
        agree.append(res["end_to_end"]["agree"])
        timings["e2e"] = time.perf_counter() - t0
    res["section_s"] = timings  # wall time of each section, compilation included
    res["agree"] = all(agree)
    return res


def _w1_w2(reduced, scale, control_points, do_w1, do_w2):
    w = workload(scale=scale, reduced=reduced)
    res, agree = {}, True
    t0 = time.perf_counter()
    J, r = _kinematics(w, w["Q"]) if do_w1 else (None, None)
    J2, r2 = _kinematics(w, w["Q2"]) if do_w2 else (None, None)
    res["kinematics_s"] = time.perf_counter() - t0
    Ns = len(w["S"])
    if do_w1:
        evals1 = len(J) * Ns * len(w["omega"])
        idx_k, t_k1, t_first1, batch1 = kdm_w1(w, J)
        idx_n, t_n1 = numpy_w1(w, J)
        rng = np.random.default_rng(0)
        pts = [(int(rng.integers(len(J))), int(rng.integers(Ns))) for _ in range(control_points)]
        idx_c, t_c1, t_isp, isp = control_w1(w, J, pts)
        pgrid, exact, t_grid, t_refined, t_exact = kdm_w1_exact(w, J)
        ex_passive = np.asarray(exact[2]).reshape(len(J), Ns)
        res["W1"] = {
            "evaluations": evals1, "values": int(idx_k.size),
            "kdm_evals_per_s": evals1 / t_k1, "numpy_evals_per_s": evals1 / t_n1,
            "control_evals_per_s": len(pts) * len(w["omega"]) / t_c1,
            "ispassive_s_per_system": t_isp,
            "ratio_vs_numpy": t_n1 / t_k1,
            "ratio_vs_control": (evals1 / t_k1) / (len(pts) * len(w["omega"]) / t_c1),
            "jit_compile_s": _jit_s(t_first1, t_k1, len(J) * Ns, batch1),
            "max_abs_diff_numpy": float(np.abs(idx_k - idx_n).max()),
            "max_abs_diff_control": float(max(abs(idx_k[c, s] - v) for (c, s), v in zip(pts, idx_c))),
            "gflops": evals1 / t_k1 * FLOPS_W1 / 1e9}
        res["W1_exact"] = {
            "points": int(len(J) * Ns), "grid_s_per_point": t_grid / (len(J) * Ns),
            "refined_grid_s_per_point": t_refined / (len(J) * Ns),
            "gated_points": int(np.sum(np.asarray(pgrid[2]) != 0)),
            "exact_s_per_gated_point": t_exact / max(1, int(np.sum(np.asarray(pgrid[2]) != 0))),
            "exact_s_per_point": (t_refined + t_exact) / (len(J) * Ns),
            "exact_over_grid": (t_refined + t_exact) / t_grid,
            "exact_over_ispassive": (t_exact / (len(J) * Ns)) / t_isp if t_isp > 0 else None,
            "certified_fraction": float(np.mean(exact[3])),
            "passive": int(np.sum(exact[2])), "passive_grid": int(np.sum(pgrid[2])),
            "max_index_drop": float(np.max(np.asarray(pgrid[0]) - np.asarray(exact[0]))),
            "ispassive_checked": len(isp),
            "ispassive_agree": bool(all(bool(ex_passive[c, s]) == v for c, s, v in isp))}
        agree &= res["W1"]["max_abs_diff_numpy"] <= 1e-9 and res["W1"]["max_abs_diff_control"] <= 1e-9 \
            and res["W1_exact"]["ispassive_agree"]
    if do_w2:
        a_k, c_k, t_k2, t_first2, grid, batch2 = kdm_w2(w, J2, r2)
        a_n, c_n, t_n2 = numpy_w2(w, J2, r2, grid)
        sys2 = len(grid)
        res["W2"] = {"systems": sys2, "kdm_systems_per_s": sys2 / t_k2, "numpy_systems_per_s": sys2 / t_n2,
                     "ratio_vs_numpy": t_n2 / t_k2, "jit_compile_s": _jit_s(t_first2, t_k2, sys2, batch2),
                     "classes_identical": bool(np.array_equal(c_k.astype(int), c_n.astype(int))),
                     "max_abs_diff_alpha": float(np.abs(a_k - a_n).max()),
                     "gflops": sys2 / t_k2 * FLOPS_W2 / 1e9}
        agree &= res["W2"]["classes_identical"]
    res["_agree"] = bool(agree)
    return res


def _met(ok):
    return "met" if ok else "NOT met"


def _format_sweep_workload(x):
    p, c = x["passivity"], x["closed_loop"]
    path = (f"LAPACK-free, sharded, {p['points_per_call']} points/call" if p["sharded"]
            else f"LAPACK eigvalsh, one device, {p['points_per_call']} points/call")
    cc = c["class_counts"]
    return [
        f"{x['label']} passivity: {p['evaluations']:,} Hermitian 6x6 evaluations -> {p['values']:,} values "
        f"({x['configurations']:,} configurations x {x['selections']} selections x {x['omega']} omega; "
        f"{p['defined']:,} defined)",
        f"  kdm_sweep          {p['kdm_evals_per_s'] / 1e6:8.3f} M eval/s   ({path}); JIT {p['jit_compile_s']:.2f} s",
        f"  NumPy stacks       {p['numpy_evals_per_s'] / 1e6:8.3f} M eval/s   ratio {p['ratio_vs_numpy']:.2f}x",
        f"  agreement: max|Δ index| NumPy {p['max_abs_diff_numpy']:.2e} (defined points)",
        f"{x['label']} stability: {c['systems']:,} closed-loop {c['matrix']}x{c['matrix']} spectral abscissae "
        f"({x['contacts']} contacts x {x['stiffnesses']} stiffness; {c['defined']:,} defined: "
        f"{cc['stable']:,} stable, {cc['marginal']:,} marginal, {cc['unstable']:,} unstable)",
        f"  kdm_sweep          {c['kdm_systems_per_s'] / 1e3:8.1f} k sys/s    JIT {c['jit_compile_s']:.2f} s",
        f"  NumPy eigvals      {c['numpy_systems_per_s'] / 1e3:8.1f} k sys/s    ratio {c['ratio_vs_numpy']:.2f}x "
        "(state matrices prebuilt, not timed)",
        f"  agreement: classes identical {c['classes_identical']} ({c['classes_differing']} differ), "
        f"max|Δα| {c['max_abs_diff_alpha']:.2e}, max|Δα|/max(1, max|λ|) {c['max_scaled_diff_alpha']:.1e} (target 1e-9)",
    ]


def _format_startup(s):
    r, j, h, n, p = s["run"], s["import_jax"], s["help"], s["import_numpy"], s["profile"]
    return [
        f"Start-up (subprocesses, min / median of {s['reps']}, interleaved; first run {s['first_run_s']:.2f} s):",
        f"  warm one-point sweep {r['min']:6.2f} / {r['median']:6.2f} s  vs python -c \"import jax\"   "
        f"{j['min']:5.2f} / {j['median']:5.2f} s: {s['run_over_import_jax']:5.2f}x (target <= "
        f"{TARGETS['startup_run']:.0f}x: {_met(s['run_target_met'])})",
        f"  kdm-sweep --help     {h['min']:6.2f} / {h['median']:6.2f} s  vs python -c \"import numpy\" "
        f"{n['min']:5.2f} / {n['median']:5.2f} s: {s['help_over_import_numpy']:5.2f}x (target <= "
        f"{TARGETS['startup_help']:.0f}x: {_met(s['help_target_met'])})",
        f"  warm one-point run, {p['wall']:.2f} s: interpreter start + exit {p['interpreter']:.2f}, "
        f"import jax {p['import_jax']:.2f}, "
        f"other imports {p['imports_other']:.2f}, tracing {p['trace']:.2f} ({p['functions']} functions), "
        f"lowering {p['lower']:.2f}, cache loads {p['cache_load']:.2f}, compiling {p['compile']:.2f}, "
        f"executing + host {p['execute_and_host']:.2f}, writing {p['write']:.2f}",
        "  per stage (s): " + ", ".join(f"{k} {v:.2f}" for k, v in p["stages"].items() if k != "compute_s"),
    ]


def _format_e2e(e):
    note = "reduced: compilation-bound, the ratios mean nothing" if e["reduced"] else "full size"
    rows = [f"End to end ({note}; kdm-sweep run vs a NumPy peer process, wall times with start-up; sweeps with "
            "[frequency] exact = false, the peer's work (it does no exact test; it is given J, M and the contact "
            f"offsets); kdm: first and best of {e['reps']} run(s)"
            + (", peers side by side" if e.get("parallel_peers") else "") + "):"]
    for c in e["cases"].values():
        size = " + ".join(s for s in (f"{c['evaluations']:,} evals" if "evaluations" in c else "",
                                      f"{c['systems']:,} systems" if "systems" in c else "") if s)
        tgt = "" if c["target"] is None else f" (target >= {c['target']:.0f}x: {_met(c['target_met'])})"
        agree = []
        if "max_abs_diff_index" in c:
            agree.append(f"max|Δ index| {c['max_abs_diff_index']:.1e}")
        if "classes_differing" in c:
            agree.append(f"{c['classes_differing']} classes differ")
        agree.append("masks identical" if c["masks_identical"] else "MASKS DIFFER")
        k = c["kdm_s"]
        rows.append(f"  {c['label']:11} {size:38} kdm first {k['runs'][0]:6.2f} s, best {k['min']:6.2f} s "
                    f"({c['kdm_rss_mb']:.0f} MB)  NumPy {c['peer_s']:7.2f} s ({c['peer_rss_mb']:.0f} MB)  "
                    f"ratio {c['ratio']:6.2f}x{tgt}; " + ", ".join(agree))
        if "kdm_exact_s" in c:
            x = c["kdm_exact_s"]
            rows.append(f"  {'':11} with the default exact = true: first {x['runs'][0]:6.2f} s, best {x['min']:6.2f} s: "
                        f"{c['exact_over_grid']:.2f}x the exact = false run")
    return rows


def format_bench(res) -> str:
    rows = [f"kdm-sweep bench ({res['workload']}, {res['device']} x {res.get('devices', 1)}; "
            f"float64 matmul {res['matmul_gflops']:.0f} GFLOP/s; sections "
            + ", ".join(f"{k} {v:.0f} s" for k, v in res.get("section_s", {}).items()) + ")"]
    if "W1" in res:
        w1, we = res["W1"], res["W1_exact"]
        rows += [
            f"W1 passivity: {w1['evaluations']:,} Hermitian 6x6 evaluations -> {w1['values']:,} values",
            f"  kdm_sweep          {w1['kdm_evals_per_s'] / 1e6:8.3f} M eval/s   {w1['gflops']:.2f} GFLOP/s "
            f"({100 * w1['fraction_of_matmul_rate']:.1f} % of matmul); JIT {w1['jit_compile_s']:.2f} s",
            f"  NumPy stacks       {w1['numpy_evals_per_s'] / 1e6:8.3f} M eval/s   ratio {w1['ratio_vs_numpy']:.2f}x",
            f"  python-control     {w1['control_evals_per_s'] / 1e6:8.3f} M eval/s   ratio {w1['ratio_vs_control']:.1f}x; "
            f"ispassive {1e3 * w1['ispassive_s_per_system']:.1f} ms/system",
            f"  agreement: max|Δ index| NumPy {w1['max_abs_diff_numpy']:.2e}, python-control {w1['max_abs_diff_control']:.2e}",
            f"W1 exact Property 1 (grid-free) at {we['points']:,} points: grid + global index "
            f"{1e6 * we['refined_grid_s_per_point']:.1f} us/point, exact verdict at the {we['gated_points']:,} "
            f"grid-passive points {1e6 * we['exact_s_per_gated_point']:.0f} us/point; in all "
            f"{1e6 * we['exact_s_per_point']:.1f} us/point against the grid test's "
            f"{1e6 * we['grid_s_per_point']:.1f} us/point ({we['exact_over_grid']:.2f}x); "
            f"ispassive {1e3 * w1['ispassive_s_per_system']:.1f} ms/system",
            f"  passive {we['passive']:,} (grid {we['passive_grid']:,}), certified {100 * we['certified_fraction']:.2f} %, "
            f"index lowered by <= {we['max_index_drop']:.1e}; agrees with ispassive on {we['ispassive_checked']}: "
            f"{we['ispassive_agree']}",
        ]
    if "W2" in res:
        w2 = res["W2"]
        rows += [
            f"W2 stability: {w2['systems']:,} closed-loop 9x9 spectral abscissae",
            f"  kdm_sweep          {w2['kdm_systems_per_s'] / 1e3:8.1f} k sys/s    {w2['gflops']:.2f} GFLOP/s; "
            f"JIT {w2['jit_compile_s']:.2f} s",
            f"  NumPy stacks       {w2['numpy_systems_per_s'] / 1e3:8.1f} k sys/s    ratio {w2['ratio_vs_numpy']:.2f}x "
            "(state matrices built in the timing)",
            f"  agreement: classes identical {w2['classes_identical']}, max|Δα| {w2['max_abs_diff_alpha']:.2e}",
        ]
    for k in ("W3", "N5"):
        if k in res:
            rows += _format_sweep_workload(res[k])
    if "startup" in res:
        rows += _format_startup(res["startup"])
    if "end_to_end" in res:
        rows += _format_e2e(res["end_to_end"])
    rows.append("AGREE" if res["agree"] else "DISAGREE")
    return "\n".join(rows)


def to_json(res) -> str:
    return json.dumps(res, indent=2)

"""``kdm-sweep bench``: workloads W1 and W2 of SPEC §10, kdm_sweep against its peers in
one process.

- W1: ``passivity_index`` of ``force`` control, mc2e (θ1, θ2, d4), constant
  M = diag(1, 1, 3), B = 50 I, Kp = 0.6 I, Ki = I, tip/base, 16 × 16 × 4 configurations,
  all 21 selections, 128 log-spaced ω in [1e-2, 1e3]: 2,752,512 Hermitian 6×6 evaluations.
- W1 exact: Property 1 decided without the grid and the index refined
  (:mod:`kdm_sweep.physics.exact_passivity`) at every W1 point, as the sweep's
  ``passivity_exact`` stage runs it after the grid stage: its cost per point beside the
  grid test's, and its verdicts against python-control's ``ispassive`` (an LMI).
- W2: the configurations thinned to 256, all 21 selections, 16 contacts in [0, 0.35] m,
  stiffness {1e3, 1e4}: 172,032 closed-loop 9×9 spectral abscissae.

Peers: the same maths with NumPy on stacked arrays (``np.linalg.solve`` /
``eigvalsh`` / ``eigvals`` on (..., k, k) stacks), and python-control per system
(``ss(...).frequency_response`` and ``ispassive``) on a subset, reported per system.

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
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..controllers.base import Point
from ..controllers.force import Force, force_abscissa_class, force_nu_fast, force_nu_reference
from ..engine.batching import GridKernel, eval_grid
from ..engine.plan import LANES_PER_DEVICE
from ..io.config import all_selections, selection_matrix
from ..physics import environment as env
from ..robots import MC2E

FLOPS_W1 = 250 + 220 + 120 + 580 + 240
FLOPS_W2 = 1000 + 1600 + 6800 + 600
W2_BATCH = 8192  # systems per call and device (measured best on XLA:CPU; the sweep uses the same)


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


def _timed(gk, placed, total, batch):
    """``(outputs, seconds, first-call seconds)`` of a :class:`GridKernel` over a flat grid,
    the first call (compilation) timed apart."""
    t0 = time.perf_counter()
    jax.block_until_ready(gk.dispatch(placed, np.arange(batch) % total))
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = eval_grid(gk, placed, 0, total, batch)
    return out, time.perf_counter() - t0, t_first


def kdm_w1(w, J, lanes=None):
    """passivity_index over (configuration, selection): the force controller's kernel
    (:func:`kdm_sweep.controllers.force.force_nu_fast`, certified, with the ``eigvalsh``
    fallback), compiled and batched by the sweep's engine."""
    M, B, Kp, Ki = (jnp.asarray(w[k]) for k in ("M", "B", "Kp", "Ki"))
    om = jnp.asarray(w["omega"])

    def fast(J_, S):
        nu, ok = force_nu_fast(J_, M, B, Kp, Ki, S, om)
        return jnp.min(nu), jnp.all(ok)

    def reference(J_, S):
        return (jnp.min(force_nu_reference(J_, M, B, Kp, Ki, S, om)),)

    Ns = len(w["S"])
    gk = GridKernel(fast, (len(J), Ns), reference, shard=True)
    batch = gk.devices * max(1, (lanes or LANES_PER_DEVICE) // len(om))
    (idx,), t, t_first = _timed(gk, gk.put([J, w["S"]]), len(J) * Ns, batch)
    return idx.reshape(len(J), Ns), t, t_first, batch


def kdm_w1_exact(w, J):
    """The sweep's two passivity stages on W1's points: the grid verdict (fast path,
    ``eigvalsh`` fallback; sharded) and the exact test from it (LAPACK, one device).
    Returns ``(grid outputs, exact outputs, grid s, exact s)``."""
    M, B, Kp, Ki = (jnp.asarray(w[k]) for k in ("M", "B", "Kp", "Ki"))
    om = jnp.asarray(w["omega"])
    ctrl = Force()
    pt = lambda J_, S: Point(J_, M, Kp, Ki, B, S)  # noqa: E731
    Ns = len(w["S"])
    total = len(J) * Ns
    gk = GridKernel(lambda J_, S: ctrl.passivity(pt(J_, S), om), (len(J), Ns),
                    lambda J_, S: ctrl.passivity_reference(pt(J_, S), om), shard=True)
    grid, t_grid, _ = _timed(gk, gk.put([J, w["S"]]), total, gk.devices * max(1, LANES_PER_DEVICE // len(om)))
    ek = GridKernel(lambda J_, S, g: ctrl.passivity_exact(pt(J_, S), om, g), (len(J), Ns),
                    lambda J_, S, g: ctrl.passivity_exact(pt(J_, S), om, g, fast=False)[:4], shard=False)
    exact, t_exact, _ = _timed(ek, ek.put([J, w["S"], tuple(grid)]), total, 512)
    return grid, exact, t_grid, t_exact


def kdm_w2(w, J, r, chunk=None):
    """Spectral abscissa and class over (configuration, selection, contact, stiffness):
    the force controller's closed-loop kernel (:func:`kdm_sweep.controllers.force.force_abscissa_class`)."""
    M, B, Kp, Ki = (jnp.asarray(w[k]) for k in ("M", "B", "Kp", "Ki"))
    De = env.environment_matrix(0.0, 0.0)

    def point(config, S, ci, k):
        J_, r_ = config
        a, _, c = force_abscissa_class(J_, M, B, Kp, Ki, S, r_[ci], env.environment_matrix(k, 0.0), De)
        return a, c

    sizes = (len(J), len(w["S"]), len(w["contacts"]), len(w["K"]))
    gk = GridKernel(point, sizes, shard=True)
    total = int(np.prod(sizes))
    chunk = -(-min(chunk or W2_BATCH * gk.devices, total) // gk.devices) * gk.devices
    (alpha, cls), t, t_first = _timed(gk, gk.put([(J, r), w["S"], np.arange(sizes[2]), w["K"]]), total, chunk)
    grid = np.stack([g.ravel() for g in np.meshgrid(*[np.arange(n) for n in sizes], indexing="ij")], -1)
    return alpha, cls, t, t_first, grid, chunk


# --------------------------------------------------------------------------- NumPy peer
def numpy_w1(w, J):
    M, B, Kp, Ki = w["M"], w["B"], w["Kp"], w["Ki"]
    om = w["omega"]
    S = w["S"]
    t0 = time.perf_counter()
    s = 1j * om
    A = s[:, None, None] * M + B  # (W, n, n)
    C = Kp[None] + Ki[None] / s[:, None, None]
    out = np.empty((len(J), len(S)))
    for c in range(len(J)):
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


def numpy_w2(w, J, r, grid):
    M, B, Kp, Ki = w["M"], w["B"], w["Kp"], w["Ki"]
    t0 = time.perf_counter()
    n = 3
    Jg, rg = J[grid[:, 0]], r[grid[:, 0], grid[:, 2]]
    S, k = w["S"][grid[:, 1]], w["K"][grid[:, 3]]
    z = np.zeros(len(grid))
    T = np.tile(np.eye(6), (len(grid), 1, 1))
    T[:, 0, 4], T[:, 0, 5] = rg[:, 2], -rg[:, 1]
    T[:, 1, 3], T[:, 1, 5] = -rg[:, 2], rg[:, 0]
    T[:, 2, 3], T[:, 2, 4] = rg[:, 1], -rg[:, 0]
    Ke = np.zeros((len(grid), 6, 6))
    Ke[:, [0, 1, 2], [0, 1, 2]] = k[:, None]
    Jc = T @ Jg
    Ga = np.swapaxes(Jc, 1, 2) @ Ke @ Jc
    Gm = np.swapaxes(Jg, 1, 2) @ S @ np.swapaxes(T, 1, 2) @ Ke @ Jc
    Minv = np.linalg.inv(M)
    A = np.zeros((len(grid), 3 * n, 3 * n))
    A[:, :n, n:2 * n] = np.eye(n)
    A[:, n:2 * n, :n] = -Minv @ (Ga + Kp @ Gm)
    A[:, n:2 * n, n:2 * n] = -Minv @ B
    A[:, n:2 * n, 2 * n:] = Minv @ Ki
    A[:, 2 * n:, :n] = -Gm
    lam = np.linalg.eigvals(A)
    alpha = lam.real.max(-1)
    eps = 1e-9 * np.maximum(1.0, np.abs(lam).max(-1))
    cls = np.where(alpha > eps, 2, np.where(alpha < -eps, 0, 1))
    del z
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


def run_bench(reduced=False, scale=1, control_points=48):
    from .. import runtime

    runtime.ensure()
    w = workload(scale=scale, reduced=reduced)
    t0 = time.perf_counter()
    J, r = _kinematics(w, w["Q"])
    J2, r2 = _kinematics(w, w["Q2"])
    t_kin = time.perf_counter() - t0
    evals1 = len(J) * len(w["S"]) * len(w["omega"])
    idx_k, t_k1, t_first1, batch1 = kdm_w1(w, J)
    idx_n, t_n1 = numpy_w1(w, J)
    rng = np.random.default_rng(0)
    pts = [(int(rng.integers(len(J))), int(rng.integers(len(w["S"])))) for _ in range(control_points)]
    idx_c, t_c1, t_isp, isp = control_w1(w, J, pts)
    pgrid, exact, t_grid, t_exact = kdm_w1_exact(w, J)
    Ns = len(w["S"])
    ex_passive = np.asarray(exact[2]).reshape(len(J), Ns)
    a_k, c_k, t_k2, t_first2, grid, batch2 = kdm_w2(w, J2, r2)
    a_n, c_n, t_n2 = numpy_w2(w, J2, r2, grid)
    rate = matmul_rate()
    sys2 = len(grid)
    res = {
        "workload": "reduced" if reduced else ("W1/W2" if scale == 1 else f"{scale}x W1/W2"),
        "W1": {"evaluations": evals1, "values": int(idx_k.size),
               "kdm_evals_per_s": evals1 / t_k1, "numpy_evals_per_s": evals1 / t_n1,
               "control_evals_per_s": len(pts) * len(w["omega"]) / t_c1,
               "ispassive_s_per_system": t_isp,
               "ratio_vs_numpy": t_n1 / t_k1,
               "ratio_vs_control": (evals1 / t_k1) / (len(pts) * len(w["omega"]) / t_c1),
               "jit_compile_s": max(t_first1 - t_k1 * batch1 / (len(J) * len(w["S"])), 0.0),
               "max_abs_diff_numpy": float(np.abs(idx_k - idx_n).max()),
               "max_abs_diff_control": float(max(abs(idx_k[c, s] - v) for (c, s), v in zip(pts, idx_c))),
               "gflops": evals1 / t_k1 * FLOPS_W1 / 1e9},
        "W1_exact": {"points": int(len(J) * Ns), "grid_s_per_point": t_grid / (len(J) * Ns),
                     "exact_s_per_point": t_exact / (len(J) * Ns), "exact_over_grid": t_exact / t_grid,
                     "exact_over_ispassive": (t_exact / (len(J) * Ns)) / t_isp if t_isp > 0 else None,
                     "certified_fraction": float(np.mean(exact[3])),
                     "passive": int(np.sum(exact[2])), "passive_grid": int(np.sum(pgrid[2])),
                     "max_index_drop": float(np.max(np.asarray(pgrid[0]) - np.asarray(exact[0]))),
                     "ispassive_checked": len(isp),
                     "ispassive_agree": bool(all(bool(ex_passive[c, s]) == v for c, s, v in isp))},
        "W2": {"systems": sys2, "kdm_systems_per_s": sys2 / t_k2, "numpy_systems_per_s": sys2 / t_n2,
               "ratio_vs_numpy": t_n2 / t_k2, "jit_compile_s": max(t_first2 - t_k2 * batch2 / sys2, 0.0),
               "classes_identical": bool(np.array_equal(c_k.astype(int), c_n.astype(int))),
               "max_abs_diff_alpha": float(np.abs(a_k - a_n).max()),
               "gflops": sys2 / t_k2 * FLOPS_W2 / 1e9},
        "kinematics_s": t_kin,
        "matmul_gflops": rate / 1e9,
        "device": f"{jax.devices()[0].platform}",
    }
    res["W1"]["fraction_of_matmul_rate"] = res["W1"]["gflops"] / res["matmul_gflops"]
    res["W2"]["fraction_of_matmul_rate"] = res["W2"]["gflops"] / res["matmul_gflops"]
    res["agree"] = res["W1"]["max_abs_diff_numpy"] <= 1e-9 and res["W1"]["max_abs_diff_control"] <= 1e-9 \
        and res["W2"]["classes_identical"] and res["W1_exact"]["ispassive_agree"]
    return res


def format_bench(res) -> str:
    w1, w2, we = res["W1"], res["W2"], res["W1_exact"]
    rows = [
        f"kdm-sweep bench ({res['workload']}, {res['device']}; float64 matmul {res['matmul_gflops']:.0f} GFLOP/s)",
        f"W1 passivity: {w1['evaluations']:,} Hermitian 6x6 evaluations -> {w1['values']:,} values",
        f"  kdm_sweep          {w1['kdm_evals_per_s'] / 1e6:8.3f} M eval/s   {w1['gflops']:.2f} GFLOP/s "
        f"({100 * w1['fraction_of_matmul_rate']:.1f} % of matmul); JIT {w1['jit_compile_s']:.2f} s",
        f"  NumPy stacks       {w1['numpy_evals_per_s'] / 1e6:8.3f} M eval/s   ratio {w1['ratio_vs_numpy']:.2f}x",
        f"  python-control     {w1['control_evals_per_s'] / 1e6:8.3f} M eval/s   ratio {w1['ratio_vs_control']:.1f}x; "
        f"ispassive {1e3 * w1['ispassive_s_per_system']:.1f} ms/system",
        f"  agreement: max|Δ index| NumPy {w1['max_abs_diff_numpy']:.2e}, python-control {w1['max_abs_diff_control']:.2e}",
        f"W1 exact Property 1 (grid-free) at {we['points']:,} points: {1e6 * we['exact_s_per_point']:.0f} us/point "
        f"against the grid test's {1e6 * we['grid_s_per_point']:.1f} us/point ({we['exact_over_grid']:.1f}x); "
        f"ispassive {1e3 * w1['ispassive_s_per_system']:.1f} ms/system",
        f"  passive {we['passive']:,} (grid {we['passive_grid']:,}), certified {100 * we['certified_fraction']:.2f} %, "
        f"index lowered by <= {we['max_index_drop']:.1e}; agrees with ispassive on {we['ispassive_checked']}: "
        f"{we['ispassive_agree']}",
        f"W2 stability: {w2['systems']:,} closed-loop 9x9 spectral abscissae",
        f"  kdm_sweep          {w2['kdm_systems_per_s'] / 1e3:8.1f} k sys/s    {w2['gflops']:.2f} GFLOP/s; "
        f"JIT {w2['jit_compile_s']:.2f} s",
        f"  NumPy stacks       {w2['numpy_systems_per_s'] / 1e3:8.1f} k sys/s    ratio {w2['ratio_vs_numpy']:.2f}x",
        f"  agreement: classes identical {w2['classes_identical']}, max|Δα| {w2['max_abs_diff_alpha']:.2e}",
        "AGREE" if res["agree"] else "DISAGREE",
    ]
    return "\n".join(rows)


def to_json(res) -> str:
    return json.dumps(res, indent=2)




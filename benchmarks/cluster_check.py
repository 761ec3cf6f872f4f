"""Closed-loop accuracy at clustered eigenvalues: kdm_sweep's α against an independent NumPy oracle.

The case (an outside check of a youBot-like 5-joint arm): with small damping ``b`` the n
integral modes of ``force`` control bunch up near ``-ki/(1 + kp)``, and a spectral abscissa
computed through the characteristic polynomial loses about three digits there. Reported
point: S = I, kp 3, ki 1, b 0.05, k_t 1000, k_r 5, contact -0.05,
q = (0.3, -0.2, -1.3, 1.1, -1.2): α = -0.2498291 instead of -0.2500000.

The oracle (no kdm_sweep import; only the shipped URDF file is shared):

- ``J`` (6 x n, ``[linear; angular]``) at the origin of ``arm_link_5`` in its own axes
  (Pinocchio ``LOCAL``; SPEC §1: tool axes) and ``M(q)`` (Pinocchio ``crba``), from
  ``kdm_sweep/robots/descriptions/youbot_arm.urdf``;
- the contact at signed distance ``contact`` along the tool z axis (SPEC §2, urdf), so in
  tool axes ``r = (0, 0, contact)``, ``T(r) = [[I, -[r]x], [0, I]]``, ``J_c = T(r) J``;
- ``K_e = diag(k_t I3, k_r I3)``, ``D_e = diag(d_t I3, d_r I3)``, ``G_a = J_cᵀ K_e J_c``,
  ``G_m = Jᵀ S T(r)ᵀ K_e J_c`` (and ``^D`` with ``D_e``), and the state matrix of SPEC §5 /
  docs/derivations.md for ``x = [Δq; q̇; z]``;
- ``α = max Re eig(A)`` by ``np.linalg.eigvals`` (LAPACK ``geev``), ``ε = 1e-9 max(1, max|λ|)``,
  class 0 (α < -ε), 1 (|α| <= ε), 2 (α > ε), -1 where Assumption 1 fails
  (σ_min/σ_max <= 1e-9 for ``J`` or ``RJ``; SPEC §6), where kdm_sweep stores α = NaN.

Usage::

    python benchmarks/cluster_check.py           # ~78k closed-loop points
    python benchmarks/cluster_check.py --small   # a few hundred (the grid of the CI test)

Prints the number of points, max |Δα| / max(1, max|λ|), the number outside
1e-9 max(1, max|λ|), the classes that differ and the worst point. Exit status 1 when any
point is outside the tolerance or any class differs, 0 otherwise.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
URDF_PATH = ROOT / "kdm_sweep" / "robots" / "descriptions" / "youbot_arm.urdf"
TOOL = "arm_link_5"
JOINTS = ("arm_joint_1", "arm_joint_2", "arm_joint_3", "arm_joint_4", "arm_joint_5")
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")
IDENTITY = ",".join(COMPONENTS)
REL_TOL = 1e-9  # SPEC §5: ε = 1e-9 max(1, max|λ|)
A1_TOL = 1e-9   # SPEC §6: Assumption 1, σ_min/σ_max > 1e-9

# The reported point (exactly on both grids below).
CLUSTER = dict(q=(0.3, -0.2, -1.3, 1.1, -1.2), kp=3.0, ki=1.0, b=0.05, selection=IDENTITY,
               contact=-0.05, stiffness=1000.0, rotational_stiffness=5.0)

# ~78k closed-loop points: 16 configurations x 8 gains x 7 selections x 22 contacts x 4 stiffnesses
# = 78,848 (2 of the 7 selections, without fz or mz, fail Assumption 1 on the youBot: class -1).
FULL = dict(
    arm_joint_1=[0.3],                      # with tool axes J does not depend on joint 1
    arm_joint_2=[-0.2, 1.0],
    arm_joint_3=[-2.5, -1.3],
    arm_joint_4=[1.1, 2.0],
    arm_joint_5=[-1.2, 0.5],
    kp=[1.0, 3.0],
    ki=[1.0],
    b=[0.02, 0.05, 0.2, 1.0],               # small damping: the integral modes cluster
    selection="all",
    contact=sorted([round(x, 12) for x in np.linspace(-0.4, 0.4, 21)] + [-0.05]),
    stiffness=[300.0, 1000.0, 3000.0, 10000.0],
)

# A few hundred points for CI: 2 configurations x 4 gains x 3 selections x 5 contacts x 2 stiffnesses = 240.
SMALL = dict(
    arm_joint_1=[0.3],
    arm_joint_2=[-0.2, 1.0],
    arm_joint_3=[-1.3],
    arm_joint_4=[1.1],
    arm_joint_5=[-1.2],
    kp=[1.0, 3.0],
    ki=[1.0],
    b=[0.05, 0.5],
    selection=[IDENTITY, "fx,fy,fz,mx,mz", "fy,fz,mx,my,mz"],
    contact=[-0.2, -0.05, 0.0, 0.1, 0.3],
    stiffness=[1000.0, 10000.0],
)


# ------------------------------------------------------------------ the sweep (kdm_sweep input)
def _toml_list(values) -> str:
    return "[" + ", ".join(repr(float(v)) for v in values) + "]"


def sweep_text(grid: dict, rotational_stiffness: float = CLUSTER["rotational_stiffness"],
               damping: float = 0.0, rotational_damping: float = 0.0, name: str = "cluster-check") -> str:
    """The sweep file (TOML text for ``kdm_sweep.run``) of a grid like ``FULL``: youBot URDF,
    J at the arm_link_5 origin in tool axes, ``force`` control, no ``[frequency]`` (the
    closed loop only)."""
    sel = grid["selection"]
    if sel == "all":
        comp = '"all"'
    else:
        comp = "[" + ", ".join("[" + ", ".join(f'"{c}"' for c in lab.split(",")) + "]" for lab in sel) + "]"
    lines = [
        "schema = 1",
        f'name = "{name}"',
        "[robot]",
        'model = "urdf"',
        'urdf = "youbot_arm"',
        f'tool_link = "{TOOL}"',
        "joints = [" + ", ".join(f'"{j}"' for j in JOINTS) + "]",
        "[expression]",
        'point = "tip"',
        'frame = "tool"',
        "[controller]",
        'kind = "force"',
        "[axes]",
        *[f"{j} = {_toml_list(grid[j])}" for j in JOINTS],
        *[f"{k} = {_toml_list(grid[k])}" for k in ("kp", "ki", "b", "contact", "stiffness")],
        "[environment]",
        f"rotational_stiffness = {float(rotational_stiffness)!r}",
        f"damping = {float(damping)!r}",
        f"rotational_damping = {float(rotational_damping)!r}",
        "[selection]",
        f"components = {comp}",
    ]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------ the oracle (NumPy + Pinocchio)
@functools.lru_cache(maxsize=1)
def _pin():
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(URDF_PATH))
    ids = {model.names[i]: i for i in range(1, model.njoints)}
    for j in JOINTS:
        jm = model.joints[ids[j]]
        if jm.nq != 1 or jm.nv != 1:  # pragma: no cover - the youBot's joints are all revolute
            raise ValueError(f"{j}: expected a 1-dof joint")
    iq = [model.joints[ids[j]].idx_q for j in JOINTS]
    iv = [model.joints[ids[j]].idx_v for j in JOINTS]
    return pin, model, iq, iv, model.getFrameId(TOOL)


def jacobian_inertia(q) -> tuple[np.ndarray, np.ndarray]:
    """Pinocchio's ``J`` (6 x n, the arm_link_5 origin, its own axes: ``LOCAL``) and ``M(q)``."""
    pin, model, iq, iv, fid = _pin()
    data = model.createData()
    qf = pin.neutral(model)
    qf[iq] = np.asarray(q, dtype=float)
    pin.computeJointJacobians(model, data, qf)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, fid, pin.LOCAL)[:, iv]
    M = pin.crba(model, data, qf)
    M = np.triu(M) + np.triu(M, 1).T  # crba fills the upper triangle
    return np.array(J), np.array(M[np.ix_(iv, iv)])


def selection_matrix(label: str) -> np.ndarray:
    names = label.split(",")
    return np.diag([1.0 if c in names else 0.0 for c in COMPONENTS])


def all_selections(n: int) -> list[str]:
    """SPEC §1: all C(6, n) labels, then the identity."""
    labels = [",".join(c) for c in itertools.combinations(COMPONENTS, n)]
    return labels + ([IDENTITY] if IDENTITY not in labels else [])


def skew(r) -> np.ndarray:
    x, y, z = r
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def transport(r) -> np.ndarray:
    """``T(r) = [[I, -[r]x], [0, I]]`` (SPEC §1): the twist at the point moved by ``r``."""
    T = np.eye(6)
    T[:3, 3:] = -skew(r)
    return T


def contact_offset(contact: float) -> np.ndarray:
    """``r = p_c - p_expr`` in tool axes: the contact lies ``contact`` along the tool z axis."""
    return np.array([0.0, 0.0, float(contact)])


def environment(k_t, k_r, d_t=0.0, d_r=0.0) -> tuple[np.ndarray, np.ndarray]:
    """``K_e = diag(k_t I3, k_r I3)``, ``D_e = diag(d_t I3, d_r I3)`` (SPEC §5)."""
    return np.diag([k_t] * 3 + [k_r] * 3).astype(float), np.diag([d_t] * 3 + [d_r] * 3).astype(float)


def state_matrix(J, M, Kp, Ki, B, S, r, K_e, D_e) -> np.ndarray:
    """The ``force`` closed loop of SPEC §5 (docs/derivations.md), ``x = [Δq; q̇; z]``::

        A = [[ 0,                 I,                            0      ],
             [ -M⁻¹(G_a + Kp G_m), -M⁻¹(B + G_a^D + Kp G_m^D),  M⁻¹ Ki ],
             [ -G_m,              -G_m^D,                       0      ]]
    """
    J, M, Kp, Ki, B, S = (np.asarray(x, dtype=float) for x in (J, M, Kp, Ki, B, S))
    n = J.shape[1]
    T = transport(r)
    Jc = T @ J
    Ga, GaD = Jc.T @ K_e @ Jc, Jc.T @ D_e @ Jc
    Gm, GmD = J.T @ S @ T.T @ K_e @ Jc, J.T @ S @ T.T @ D_e @ Jc
    A = np.zeros((3 * n, 3 * n))
    A[:n, n:2 * n] = np.eye(n)
    A[n:2 * n, :n] = -np.linalg.solve(M, Ga + Kp @ Gm)
    A[n:2 * n, n:2 * n] = -np.linalg.solve(M, B + GaD + Kp @ GmD)
    A[n:2 * n, 2 * n:] = np.linalg.solve(M, Ki)
    A[2 * n:, :n] = -Gm
    A[2 * n:, n:2 * n] = -GmD
    return A


def assumption1(J, S) -> bool:
    """rank J = n and rank RJ = n, as σ_min/σ_max > 1e-9 (SPEC §6)."""
    n = J.shape[1]
    RJ = J[np.diag(S) > 0]
    for X in (J, RJ):
        if X.shape[0] < n:
            return False
        s = np.linalg.svd(X, compute_uv=False)
        if not s[-1] > A1_TOL * s[0]:
            return False
    return True


def classify(alpha, lam_max) -> np.ndarray:
    """Stability class of SPEC §5 from α and max|λ| (arrays): 0, 1 or 2."""
    eps = REL_TOL * np.maximum(1.0, lam_max)
    return np.where(alpha < -eps, 0, np.where(alpha > eps, 2, 1)).astype(np.int8)


def spectrum(A) -> tuple[np.ndarray, np.ndarray]:
    """``(α, max|λ|)`` of a stack of state matrices (..., k, k) by ``np.linalg.eigvals``."""
    lam = np.linalg.eigvals(A)
    return lam.real.max(axis=-1), np.abs(lam).max(axis=-1)


def eig_error_bound(A) -> float:
    """First-order bound on the oracle's own error in α: ``u ‖A‖_F κ(λ)`` for the
    eigenvalue(s) with the largest real part, κ = 1/|yᴴx| (unit left/right vectors); for a
    tight cluster κ overestimates what matters (the cluster's mean), so this is an upper bound."""
    import scipy.linalg as sla

    w, vl, vr = sla.eig(A, left=True, right=True)
    top = np.flatnonzero(w.real >= w.real.max() - 1e-12 * max(1.0, np.abs(w).max()))
    kappa = max(1.0 / abs(np.vdot(vl[:, i], vr[:, i]) / (np.linalg.norm(vl[:, i]) * np.linalg.norm(vr[:, i])))
                for i in top)
    return float(np.finfo(float).eps * np.linalg.norm(A) * kappa)


def oracle(ds, rotational_stiffness=None, damping=0.0, rotational_damping=0.0) -> dict:
    """α, max|λ| and the class at every closed-loop point of a sweep result ``ds``, in the
    dimension order of ``ds.spectral_abscissa``. Only the coordinates of ``ds`` are read."""
    da = ds.spectral_abscissa
    dims = list(da.dims)
    k_r = float(ds.attrs["rotational_stiffness"]) if rotational_stiffness is None else rotational_stiffness
    coords = {d: ds[d].values for d in dims}
    shape = tuple(len(coords[d]) for d in dims)
    alpha = np.full(shape, np.nan)
    lmax = np.full(shape, np.nan)
    cls = np.full(shape, -1, dtype=np.int8)
    jdims = [d for d in dims if d in JOINTS]
    assert jdims == list(JOINTS), dims
    rest = [d for d in dims if d not in JOINTS]
    cache = {}
    for idx_j in itertools.product(*[range(len(coords[d])) for d in jdims]):
        q = np.array([coords[d][i] for d, i in zip(jdims, idx_j)])
        J, M = jacobian_inertia(q)
        n = J.shape[1]
        I = np.eye(n)
        mats, where = [], []
        for idx_r in itertools.product(*[range(len(coords[d])) for d in rest]):
            v = {d: coords[d][i] for d, i in zip(rest, idx_r)}
            S = selection_matrix(str(v["selection"]))
            key = (idx_j, str(v["selection"]))
            if key not in cache:
                cache[key] = assumption1(J, S)
            if not cache[key]:
                continue
            K_e, D_e = environment(float(v["stiffness"]), k_r, damping, rotational_damping)
            mats.append(state_matrix(J, M, v["kp"] * I, v["ki"] * I, v["b"] * I, S,
                                     contact_offset(v["contact"]), K_e, D_e))
            where.append(idx_j + idx_r)
        if not mats:
            continue
        a, lm = spectrum(np.stack(mats))
        ix = tuple(np.array(where).T)
        alpha[ix], lmax[ix] = a, lm
        cls[ix] = classify(a, lm)
    return dict(alpha=alpha, lam_max=lmax, cls=cls, dims=dims, coords=coords)


def compare(ds, ref: dict) -> dict:
    """kdm_sweep's α and class against the oracle: the summary numbers and the worst point."""
    got_a = ds.spectral_abscissa.transpose(*ref["dims"]).values
    got_c = ds.stability_class.transpose(*ref["dims"]).values
    defined = ref["cls"] >= 0
    scale = np.maximum(1.0, ref["lam_max"])
    err = np.where(defined, np.abs(got_a - ref["alpha"]) / np.where(defined, scale, 1.0), 0.0)
    err = np.where(defined & ~np.isfinite(got_a), np.inf, err)  # a defined point without α
    flat = int(np.argmax(err))
    worst_ix = np.unravel_index(flat, err.shape)
    worst = {d: ref["coords"][d][i].item() for d, i in zip(ref["dims"], worst_ix)}
    worst.update(alpha_kdm=float(got_a[worst_ix]), alpha_eig=float(ref["alpha"][worst_ix]),
                 lam_max=float(ref["lam_max"][worst_ix]), rel_err=float(err[worst_ix]),
                 class_kdm=int(got_c[worst_ix]), class_eig=int(ref["cls"][worst_ix]))
    abs_err = np.where(defined, np.abs(got_a - ref["alpha"]), 0.0)
    return dict(points=int(err.size), defined=int(defined.sum()), max_rel_err=float(err.max()),
                max_abs_err=float(np.nanmax(np.where(np.isfinite(abs_err), abs_err, np.inf))),
                outside=int((err > REL_TOL).sum()), class_diff=int((got_c != ref["cls"]).sum()),
                undefined_alpha_not_nan=int((~defined & np.isfinite(got_a)).sum()),
                worst=worst, err=err, got_alpha=got_a, got_class=got_c)


def cluster_index(ref: dict) -> tuple:
    """The index of the reported point in a result's closed-loop array (KeyError if absent)."""
    want = dict(zip(JOINTS, CLUSTER["q"]), kp=CLUSTER["kp"], ki=CLUSTER["ki"], b=CLUSTER["b"],
                selection=CLUSTER["selection"], contact=CLUSTER["contact"], stiffness=CLUSTER["stiffness"])
    out = []
    for d in ref["dims"]:
        vals = ref["coords"][d]
        hit = [i for i, v in enumerate(vals) if (v == want[d] if d == "selection" else np.isclose(v, want[d], 0, 1e-12))]
        if not hit:
            raise KeyError(d)
        out.append(hit[0])
    return tuple(out)


def report(summary: dict, ref: dict, stream=sys.stdout) -> None:
    p = functools.partial(print, file=stream)
    p(f"points                               {summary['points']} ({summary['defined']} with Assumption 1)")
    p(f"max |Δα| / max(1, max|λ|)            {summary['max_rel_err']:.3e}")
    p(f"max |Δα| (absolute)                  {summary['max_abs_err']:.3e}")
    p(f"outside 1e-9·max(1, max|λ|)          {summary['outside']}")
    p(f"classes differing                    {summary['class_diff']}")
    counts = {c: int((ref["cls"] == c).sum()) for c in (0, 1, 2, -1)}
    p("classes (eig)                        " + ", ".join(f"{c}: {k}" for c, k in counts.items()))
    if summary["undefined_alpha_not_nan"]:
        p(f"undefined points with a finite α     {summary['undefined_alpha_not_nan']}")
    w = summary["worst"]
    p("worst point: " + ", ".join(f"{k}={v}" for k, v in w.items()))
    try:
        ix = cluster_index(ref)
        p(f"reported point: α kdm {summary['got_alpha'][ix]:.10f}, eig {ref['alpha'][ix]:.10f}, "
          f"rel err {summary['err'][ix]:.3e}, class kdm {summary['got_class'][ix]} / eig {ref['cls'][ix]}")
    except KeyError:
        pass


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--small", action="store_true", help="the few-hundred-point grid of the CI test")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import kdm_sweep

    kdm_sweep.configure()
    grid = SMALL if args.small else FULL
    text = sweep_text(grid)
    t0 = time.perf_counter()
    ds = kdm_sweep.run(text)
    t1 = time.perf_counter()
    ref = oracle(ds)
    t2 = time.perf_counter()
    summary = compare(ds, ref)
    report(summary, ref)
    bound = eig_error_bound(_worst_matrix(summary["worst"], float(ds.attrs["rotational_stiffness"])))
    print(f"oracle error bound at the worst point {bound / max(1.0, summary['worst']['lam_max']):.1e} "
          "(u ‖A‖ κ / max(1, max|λ|))")
    print(f"time: kdm_sweep.run {t1 - t0:.1f} s, oracle {t2 - t1:.1f} s")
    return 1 if summary["outside"] or summary["class_diff"] else 0


def _worst_matrix(w: dict, k_r: float) -> np.ndarray:
    J, M = jacobian_inertia([w[j] for j in JOINTS])
    I = np.eye(J.shape[1])
    K_e, D_e = environment(w["stiffness"], k_r)
    return state_matrix(J, M, w["kp"] * I, w["ki"] * I, w["b"] * I, selection_matrix(w["selection"]),
                        contact_offset(w["contact"]), K_e, D_e)


if __name__ == "__main__":
    sys.exit(main())

"""Small sweep texts and independent NumPy oracles shared by the tests.

The oracles are plain NumPy, written from SPEC §1-2 and the paper: they must not
import kdm_sweep (they are what the kernels are checked against).
"""

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "sweeps" / "paper_mc2e.toml").read_text()
ONE_DOF = (ROOT / "sweeps" / "one_dof_fig1.toml").read_text()


def shrink(text: str, **repl) -> str:
    """Replace whole ``key = value`` lines of a sweep text (first match of each key)."""
    lines = text.splitlines()
    for key, value in repl.items():
        for i, line in enumerate(lines):
            if line.split("=")[0].strip() == key:
                lines[i] = f"{key} = {value}"
                break
        else:
            raise KeyError(key)
    return "\n".join(lines) + "\n"


def small_paper(**extra) -> str:
    """The shipped paper sweep on a coarse grid (same physics)."""
    kw = dict(theta1="{ start = -0.6, stop = 0.6, num = 5 }",
              theta2="{ start = -0.6, stop = 0.6, num = 4 }",
              contact="[0.0, 0.04, 0.08, 0.12, 0.2, 0.28, 0.35]",
              omega='{ start = 1e-3, stop = 1e4, num = 64, spacing = "log" }')
    kw.update(extra)
    return shrink(PAPER, **kw)


# ------------------------------------------------------------------ NumPy oracles
COMPONENTS = ("fx", "fy", "fz", "mx", "my", "mz")  # the rows of a twist/wrench (linear; angular)
MC2E_JOINTS = ("theta1", "theta2", "theta3", "d4")


def Rx(a):
    """Rotation by a about x (right-handed): [[1, 0, 0], [0, c, -s], [0, s, c]]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def Ry(a):
    """Rotation by a about y (right-handed): [[c, 0, s], [0, 1, 0], [-s, 0, c]]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def Rz(a):
    """Rotation by a about z (right-handed): [[c, -s, 0], [s, c, 0], [0, 0, 1]]."""
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def vee_np(W):
    """The inverse of [.]x applied to the skew part of W: vee_np(W) = vee((W - Wᵀ) / 2)."""
    return np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]]) / 2


def T_np(r):
    """T(r) = [[I, -[r]x], [0, I]] (SPEC §1): twist (v; ω) at the old point -> twist at old + r, v + ω × r."""
    T = np.eye(6)
    for k in range(3):  # column k of the upper-right block: ω = e_k
        T[:3, 3 + k] = np.cross(np.eye(3)[k], r)
    return T


def blockdiag2(R):
    """diag(R, R) (6 x 6): a twist or wrench (linear; angular) with both halves multiplied by R."""
    Z = np.zeros((3, 3))
    return np.block([[R, Z], [Z, R]])


def env(t, r):
    """diag(t I3, r I3): environment stiffness or damping, translational t, rotational r."""
    return np.diag([t] * 3 + [r] * 3)


def reduction(label):
    """R (n x 6): the rows of I6 of the components named in label ("fx,fy,fz"), in COMPONENTS order; S = RᵀR."""
    names = label.split(",")
    return np.eye(6)[[i for i, c in enumerate(COMPONENTS) if c in names]]


def sel(label):
    """S = RᵀR: the 6 x 6 diagonal 0/1 selection matrix of the components named in label ("fx,fy,fz")."""
    R = reduction(label)
    return R.T @ R


def spd(rng, n, floor=0.3):
    """A random SPD n x n matrix X Xᵀ + floor I, X standard normal drawn from rng."""
    X = rng.standard_normal((n, n))
    return X @ X.T + floor * np.eye(n)


def scalar_gains(n, kp=0.6, ki=1.0, b=50.0):
    """(B, Kp, Ki) = (b I, kp I, ki I), n x n: scalar joint damping and PI gains (defaults: the paper's)."""
    return b * np.eye(n), kp * np.eye(n), ki * np.eye(n)


def rel_err(a, b):
    """max|a - b| / max|b|, elementwise over the arrays (denominator floored at 1e-300)."""
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def mc2e_u(t1, t2):
    """MC2E instrument axis (SPEC §2), base axes: u = Rx(θ1) Ry(θ2) (-e_z), pointing from the fulcrum to the tip."""
    return Rx(t1) @ Ry(t2) @ np.array([0.0, 0.0, -1.0])


def mc2e_tool_R(t1, t2, t3):
    """MC2E tool axes (SPEC §2): R = Rx(θ1) Ry(θ2) Rx(π) Rz(θ3), so the tool z axis is u."""
    return Rx(t1) @ Ry(t2) @ Rx(np.pi) @ Rz(t3)


def mc2e_J(q, point="tip", frame="base", active=MC2E_JOINTS):
    """Closed-form MC2E Jacobian (SPEC §2): columns (v; ω) of the active joints of q = (θ1, θ2, θ3, d4).

    ω: e_x, a2 = Rx(θ1) e_y, u, 0. The tip P = d4 u moves with d4 (axis × u) for θ1, θ2,
    not at all for the spin θ3, and with u for d4; the instrument point P − δ u
    (point: "tip" δ = 0, "fulcrum" δ = d4, or δ in metres from the tip) with
    (d4 − δ)(axis × u) and u. frame "tool": both halves in the tool axes R of mc2e_tool_R.
    """
    th1, th2, th3, d4 = q
    u = mc2e_u(th1, th2)
    ex, a2 = np.array([1.0, 0, 0]), Rx(th1) @ np.array([0, 1.0, 0])
    delta = {"tip": 0.0, "fulcrum": d4}.get(point, point)
    lever = d4 - delta
    cols = {"theta1": np.r_[lever * np.cross(ex, u), ex], "theta2": np.r_[lever * np.cross(a2, u), a2],
            "theta3": np.r_[np.zeros(3), u], "d4": np.r_[u, np.zeros(3)]}
    J = np.stack([cols[a] for a in active], axis=1)
    if frame == "tool":
        J = blockdiag2(mc2e_tool_R(th1, th2, th3).T) @ J
    return J

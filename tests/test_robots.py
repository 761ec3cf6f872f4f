"""Oracle tests for kdm_sweep/robots.py (SPEC §1-2).

The forward kinematics of every model is re-written here in plain NumPy (rotation
matrices and homogeneous DH transforms); Jacobians are checked against central
finite differences of that independent FK (linear rows: dp/dq of the expression
point; angular rows: vee(dR/dq R^T)), the MC2E Jacobian against its closed form,
and the MC2E inertia against an independent NumPy evaluation of SPEC §2's body
model (rotors + carriage + instrument) with analytic body Jacobians.
"""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from kdm_sweep.robots import MC2E, DHRow, Link, OneDof, Serial

from helpers import MC2E_JOINTS as MC2E_NAMES, Rx, Ry, Rz, T_np, blockdiag2, mc2e_J, mc2e_tool_R, mc2e_u, vee_np

SEED = 4242
H = 1e-6  # finite-difference step
FD_ATOL = 2e-8

EX, EY, EZ = np.eye(3)


# ======================================================================= NumPy helpers
# Rx, Ry, Rz, vee_np, T_np, blockdiag2 and the MC2E closed forms: tests/helpers.py
def fd_jacobian(pose, q, h=H):
    """6 x n central-difference twist Jacobian of pose(q) -> (p, R), base axes."""
    q = np.asarray(q, float)
    _, R0 = pose(q)
    J = np.zeros((6, q.size))
    for i in range(q.size):
        dq = np.zeros_like(q)
        dq[i] = h
        pp, Rp = pose(q + dq)
        pm, Rm = pose(q - dq)
        J[:3, i] = (pp - pm) / (2 * h)
        J[3:, i] = vee_np(((Rp - Rm) / (2 * h)) @ R0.T)
    return J


def with_active(robot_names, active, frozen, fn):
    """Lift a full-joint-vector function to the active joints (frozen held)."""
    def lifted(qa):
        qf = np.zeros(len(robot_names))
        for k, v in frozen:
            qf[robot_names.index(k)] = v
        for k, v in zip(active, qa):
            qf[robot_names.index(k)] = v
        return fn(qf)
    return lifted


# ---- MC2E, SPEC §2 --------------------------------------------------------------
def mc2e_tool_pose(qf):
    t1, t2, t3, d4 = qf
    return d4 * mc2e_u(t1, t2), mc2e_tool_R(t1, t2, t3)


def mc2e_point_pose(delta):
    """Pose of the instrument point p(δ) = P − δ u (body-fixed to the instrument)."""
    def pose(qf):
        P, R = mc2e_tool_pose(qf)
        return P - delta * mc2e_u(qf[0], qf[1]), R
    return pose


def mc2e_inertia_np(qf, L=0.35, rotor=(0.9, 0.9, 0.01, 2.5), mc=0.8, off=0.06,
                    Ic=(2e-3, 2e-3, 1e-3), mi=0.15, spin=1e-6):
    """SPEC §2 body model with analytic body Jacobians (columns θ1, θ2, θ3, d4)."""
    t1, t2, t3, d4 = qf
    u = mc2e_u(t1, t2)
    a2 = Rx(t1) @ EY
    Rc = Rx(t1) @ Ry(t2)
    _, RI = mc2e_tool_pose(qf)
    # carriage: point O - off u, moves with θ1, θ2 only
    pc = -off * u
    Jv_c = np.stack([np.cross(EX, pc), np.cross(a2, pc), np.zeros(3), np.zeros(3)], 1)
    Jw_c = np.stack([EX, a2, np.zeros(3), np.zeros(3)], 1)
    Iw_c = Rc @ np.diag(Ic) @ Rc.T
    # instrument: point P - (L/2) u = (d4 - L/2) u, moves with all joints
    pi_ = (d4 - L / 2) * u
    Jv_i = np.stack([np.cross(EX, pi_), np.cross(a2, pi_), np.cross(u, pi_), u], 1)
    Jw_i = np.stack([EX, a2, u, np.zeros(3)], 1)
    Iw_i = RI @ np.diag([mi * L**2 / 12, mi * L**2 / 12, spin]) @ RI.T
    M = np.diag(rotor).astype(float)
    M = M + mc * Jv_c.T @ Jv_c + Jw_c.T @ Iw_c @ Jw_c
    M = M + mi * Jv_i.T @ Jv_i + Jw_i.T @ Iw_i @ Jw_i
    return M


# ---- standard DH ------------------------------------------------------------------
def hom(R=np.eye(3), p=np.zeros(3)):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def dh_frames_np(rows, qf):
    """Homogeneous 4x4 of frames 1..N: A_i = Rz(θ) Tz(d) Tx(a) Rx(α)."""
    T = np.eye(4)
    out = []
    for (typ, a, alpha, d, theta), qi in zip(rows, qf):
        th = theta + (qi if typ == "revolute" else 0.0)
        dd = d + (qi if typ == "prismatic" else 0.0)
        T = T @ hom(Rz(th)) @ hom(p=[0, 0, dd]) @ hom(p=[a, 0, 0]) @ hom(Rx(alpha))
        out.append(T.copy())
    return out


def dh_tool_pose_np(rows, tool_t, tool_rpy):
    def pose(qf):
        T = dh_frames_np(rows, qf)[-1]
        r, p, y = tool_rpy
        T = T @ hom(Rz(y) @ Ry(p) @ Rx(r), tool_t)
        return T[:3, 3], T[:3, :3]
    return pose


SERIAL_CASES = {
    # RRP (SCARA-like) with a skewed tool
    "rrp": dict(
        rows=(("revolute", 0.3, 0.0, 0.2, 0.0), ("revolute", 0.25, math.pi, 0.0, 0.1),
              ("prismatic", 0.0, 0.0, 0.05, 0.3)),
        tool_t=(0.02, 0.01, 0.1), tool_rpy=(0.1, -0.2, 0.3),
        active=("q1", "q2", "q3"), frozen=()),
    # spatial 3R arm with a tool offset
    "3r": dict(
        rows=(("revolute", 0.0, math.pi / 2, 0.4, 0.0), ("revolute", 0.3, 0.0, 0.0, 0.2),
              ("revolute", 0.25, 0.3, 0.05, 0.0)),
        tool_t=(0.0, 0.03, 0.08), tool_rpy=(0.0, 0.4, 0.0),
        active=("q1", "q2", "q3"), frozen=()),
    # same 3R arm with q2 frozen (n = 2)
    "3r_frozen": dict(
        rows=(("revolute", 0.0, math.pi / 2, 0.4, 0.0), ("revolute", 0.3, 0.0, 0.0, 0.2),
              ("revolute", 0.25, 0.3, 0.05, 0.0)),
        tool_t=(0.0, 0.03, 0.08), tool_rpy=(0.0, 0.4, 0.0),
        active=("q1", "q3"), frozen=(("q2", 0.4),)),
}

LINKS_3R = (
    Link(mass=2.0, com=(0.0, -0.1, 0.0), inertia=((0.02, 0.0, 0.0), (0.0, 0.01, 0.001), (0.0, 0.001, 0.02))),
    Link(mass=1.5, com=(-0.15, 0.0, 0.01), inertia=((0.003, 0.0, 0.0), (0.0, 0.012, 0.0), (0.0, 0.0, 0.012))),
    Link(mass=0.7, com=(-0.1, 0.0, 0.0), inertia=((0.001, 0.0002, 0.0), (0.0002, 0.005, 0.0), (0.0, 0.0, 0.005))),
)


def make_serial(case, links=(), const=None):
    c = SERIAL_CASES[case]
    rows = tuple(DHRow(type=t, a=a, alpha=al, d=d, theta=th) for t, a, al, d, th in c["rows"])
    return Serial(active=c["active"], frozen=c["frozen"], rows=rows, tool_translation=c["tool_t"],
                  tool_rpy=c["tool_rpy"], links=links, inertia_constant=const)


def mc2e_random_q(rng, k):
    return np.column_stack([rng.uniform(-0.7, 0.7, k), rng.uniform(-0.7, 0.7, k),
                            rng.uniform(-np.pi, np.pi, k), rng.uniform(0.02, 0.15, k)])


def J_of(robot, q, point="tip", frame="base"):
    return np.asarray(robot.jacobian(jnp.asarray(q, dtype=jnp.float64), point, frame))


# ======================================================================= MC2E
MC2E_VARIANTS = {
    "n4": dict(active=MC2E_NAMES, frozen=()),
    "n3": dict(active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.37),)),
}


@pytest.mark.parametrize("variant", sorted(MC2E_VARIANTS))
def test_mc2e_jacobian_against_finite_differences(variant):
    v = MC2E_VARIANTS[variant]
    robot = MC2E(active=v["active"], frozen=v["frozen"])
    rng = np.random.default_rng(SEED)
    for k, qf in enumerate(mc2e_random_q(rng, 3)):
        if variant == "n3":
            qf[2] = 0.37
        qa = np.array([qf[MC2E_NAMES.index(a)] for a in v["active"]])
        for delta, point in [(0.0, "tip"), (0.1, 0.1), (qf[3], "fulcrum"), (0.35, 0.35)][k:k + 3]:
            pose = with_active(MC2E_NAMES, v["active"], v["frozen"], mc2e_point_pose(delta))
            Jfd = fd_jacobian(pose, qa)
            np.testing.assert_allclose(J_of(robot, qa, point, "base"), Jfd, atol=FD_ATOL)
        R = mc2e_tool_pose(qf)[1]
        np.testing.assert_allclose(J_of(robot, qa, point, "tool"), blockdiag2(R.T) @ Jfd, atol=FD_ATOL)


@pytest.mark.parametrize("variant", sorted(MC2E_VARIANTS))
def test_mc2e_tip_jacobian_closed_form(variant):
    v = MC2E_VARIANTS[variant]
    robot = MC2E(active=v["active"], frozen=v["frozen"])
    rng = np.random.default_rng(SEED + 1)
    for qf in mc2e_random_q(rng, 6):
        if variant == "n3":
            qf[2] = 0.37
        qa = np.array([qf[MC2E_NAMES.index(a)] for a in v["active"]])
        np.testing.assert_allclose(J_of(robot, qa), mc2e_J(qf, active=v["active"]), atol=1e-14)


def test_mc2e_tool_pose_and_points():
    robot = MC2E(active=MC2E_NAMES)
    rng = np.random.default_rng(SEED + 2)
    for qf in mc2e_random_q(rng, 4):
        p, R = robot.tool_pose(jnp.asarray(qf))
        P_np, R_np = mc2e_tool_pose(qf)
        np.testing.assert_allclose(np.asarray(p), P_np, atol=1e-15)
        np.testing.assert_allclose(np.asarray(R), R_np, atol=1e-15)
        u = mc2e_u(qf[0], qf[1])
        np.testing.assert_allclose(R_np[:, 2], u, atol=1e-15)  # tool z axis is u
        np.testing.assert_allclose(np.asarray(robot.line_direction(jnp.asarray(qf))), u, atol=1e-15)
        for c in (0.0, 0.05, qf[3], 0.35):
            np.testing.assert_allclose(np.asarray(robot.contact_point(jnp.asarray(qf), c)), P_np - c * u, atol=1e-15)
        np.testing.assert_allclose(np.asarray(robot.expression_point(jnp.asarray(qf), 0.2)), P_np - 0.2 * u, atol=1e-15)
        np.testing.assert_allclose(np.asarray(robot.expression_point(jnp.asarray(qf), "fulcrum")), np.zeros(3), atol=1e-15)


def test_mc2e_fulcrum_tool_axes_rows_vx_vy_zero():
    """At O in tool axes, revolute columns have no linear velocity and d4 moves along
    the tool z axis: rows vx, vy vanish, so S = fz,mx,my,mz gives SJ = J (n = 4)."""
    robot = MC2E(active=MC2E_NAMES)
    S = np.diag([0.0, 0.0, 1.0, 1.0, 1.0, 1.0])
    rng = np.random.default_rng(SEED + 3)
    Q = mc2e_random_q(rng, 8)
    for qf in Q:
        J = J_of(robot, qf, "fulcrum", "tool")
        scale = np.max(np.abs(J))
        assert np.max(np.abs(J[:2])) <= 1e-15 * scale, J[:2]
        np.testing.assert_allclose(S @ J, J, rtol=0, atol=1e-14 * scale)
        # closed form: [0 0 0 u; ex a2 u 0] in base axes, rotated to tool axes
        t1, t2 = qf[0], qf[1]
        u, a2 = mc2e_u(t1, t2), Rx(t1) @ EY
        J0 = np.stack([np.r_[np.zeros(3), EX], np.r_[np.zeros(3), a2], np.r_[np.zeros(3), u],
                       np.r_[u, np.zeros(3)]], 1)
        R = mc2e_tool_pose(qf)[1]
        np.testing.assert_allclose(J, blockdiag2(R.T) @ J0, atol=1e-14)
        np.testing.assert_allclose(J[:3, 3], [0.0, 0.0, 1.0], atol=1e-15)


def test_mc2e_expression_point_and_frame_round_trip():
    rng = np.random.default_rng(SEED + 4)
    for active in (MC2E_NAMES, ("theta1", "theta2", "d4")):
        robot = MC2E(active=active, frozen=(() if len(active) == 4 else (("theta3", -1.1),)))
        for qf in mc2e_random_q(rng, 2):
            if len(active) == 3:
                qf[2] = -1.1
            qa = np.array([qf[MC2E_NAMES.index(a)] for a in active])
            u = mc2e_u(qf[0], qf[1])
            R = mc2e_tool_pose(qf)[1]
            J_tip = J_of(robot, qa)
            for d in (0.2, -0.05):
                Jd = J_of(robot, qa, d)
                np.testing.assert_allclose(Jd, T_np(-d * u) @ J_tip, atol=1e-14)
                np.testing.assert_allclose(T_np(d * u) @ Jd, J_tip, atol=1e-14)
                Jd_tool = J_of(robot, qa, d, "tool")
                np.testing.assert_allclose(Jd_tool, blockdiag2(R.T) @ Jd, atol=1e-14)
                np.testing.assert_allclose(blockdiag2(R) @ Jd_tool, Jd, atol=1e-14)
            np.testing.assert_allclose(J_of(robot, qa, "fulcrum"), J_of(robot, qa, float(qf[3])), atol=1e-14)


def test_mc2e_inertia_spd_over_workspace_grid():
    robot = MC2E(active=MC2E_NAMES)
    grid = np.array(list(itertools.product(np.linspace(-0.7, 0.7, 5), np.linspace(-0.7, 0.7, 5),
                                           np.linspace(-np.pi, np.pi, 5), np.linspace(0.02, 0.15, 4))))
    Ms = np.asarray(jax.jit(jax.vmap(robot.inertia))(jnp.asarray(grid)))
    assert Ms.shape == (len(grid), 4, 4)
    np.testing.assert_allclose(Ms, np.swapaxes(Ms, 1, 2), rtol=0, atol=1e-14)
    lam = np.linalg.eigvalsh(0.5 * (Ms + np.swapaxes(Ms, 1, 2)))
    assert np.all(lam > 0)
    # M = rotor + (sum of PSD body terms): M - diag(rotor) is PSD, so λ_min(M) >= 0.01
    lam_body = np.linalg.eigvalsh(Ms - np.diag([0.9, 0.9, 0.01, 2.5]))
    assert np.all(lam_body >= -1e-14)
    # n = 3 (θ3 frozen): the principal submatrix, still SPD
    r3 = MC2E(active=("theta1", "theta2", "d4"), frozen=(("theta3", 0.0),))
    g3 = grid[grid[:, 2] == 0.0][:, [0, 1, 3]]
    M3 = np.asarray(jax.jit(jax.vmap(r3.inertia))(jnp.asarray(g3)))
    assert np.all(np.linalg.eigvalsh(M3) > 0)


def test_mc2e_inertia_against_numpy_body_model():
    rng = np.random.default_rng(SEED + 5)
    r4 = MC2E(active=MC2E_NAMES)
    for qf in mc2e_random_q(rng, 5):
        M = np.asarray(r4.inertia(jnp.asarray(qf)))
        np.testing.assert_allclose(M, mc2e_inertia_np(qf), rtol=1e-12, atol=1e-15)
        # frozen θ3: the (θ1, θ2, d4) principal submatrix at that θ3
        r3 = MC2E(active=("theta1", "theta2", "d4"), frozen=(("theta3", float(qf[2])),))
        M3 = np.asarray(r3.inertia(jnp.asarray(qf[[0, 1, 3]])))
        np.testing.assert_allclose(M3, mc2e_inertia_np(qf)[np.ix_([0, 1, 3], [0, 1, 3])], rtol=1e-12, atol=1e-15)
    # non-default parameters travel through
    qf = np.array([0.2, -0.4, 0.9, 0.1])
    kw = dict(instrument_length=0.4, rotor=(1.0, 0.7, 0.02, 3.0), carriage_mass=1.1, carriage_offset=0.08,
              carriage_inertia=(3e-3, 2.5e-3, 1.5e-3), instrument_mass=0.2, instrument_spin_inertia=2e-6)
    M = np.asarray(MC2E(active=MC2E_NAMES, **kw).inertia(jnp.asarray(qf)))
    Mnp = mc2e_inertia_np(qf, L=0.4, rotor=kw["rotor"], mc=1.1, off=0.08, Ic=kw["carriage_inertia"],
                          mi=0.2, spin=2e-6)
    np.testing.assert_allclose(M, Mnp, rtol=1e-12, atol=1e-15)


def test_mc2e_constant_inertia_replaces_model():
    Mc = np.array([[1.0, 0.1, 0.0], [0.1, 1.0, 0.0], [0.0, 0.0, 3.0]])
    robot = MC2E(active=("theta1", "theta2", "d4"), inertia_constant=Mc)
    np.testing.assert_array_equal(np.asarray(robot.inertia(jnp.asarray([0.3, 0.1, 0.05]))), Mc)


# ======================================================================= OneDof
def onedof_pose(ls):
    def pose(q):
        th = q[0]
        return ls * np.array([-np.sin(th), np.cos(th), 0.0]), Rz(th)
    return pose


@pytest.mark.parametrize("ls", [0.3, 0.5])
def test_one_dof_jacobian(ls):
    robot = OneDof(active=("theta",), sensor_offset=ls)
    for th in (-1.0, 0.0, 0.4, 2.5):
        J = J_of(robot, [th])
        np.testing.assert_allclose(J, fd_jacobian(onedof_pose(ls), [th]), atol=FD_ATOL)
        # closed form at O_s: [l_s d'(θ); e_z]
        np.testing.assert_allclose(J[:, 0], [-ls * np.cos(th), -ls * np.sin(th), 0, 0, 0, 1], atol=1e-15)
        # a contact at signed distance c along the link moves with c d'(θ)
        d = np.array([-np.sin(th), np.cos(th), 0.0])
        for c in (-0.2, 0.0, 0.15):
            pc = np.asarray(robot.contact_point(jnp.asarray([th]), c))
            np.testing.assert_allclose(pc, c * d, atol=1e-15)
            Jc = T_np(pc - ls * d) @ J
            np.testing.assert_allclose(Jc[:3, 0], c * np.array([-np.cos(th), -np.sin(th), 0.0]), atol=1e-15)
    np.testing.assert_allclose(np.asarray(robot.inertia(jnp.asarray([0.3]))), [[2.0]])


# ======================================================================= Serial (DH)
def serial_pose_np(case, active_only=True):
    c = SERIAL_CASES[case]
    full = dh_tool_pose_np(c["rows"], c["tool_t"], c["tool_rpy"])
    names = tuple(f"q{i + 1}" for i in range(len(c["rows"])))
    return with_active(names, c["active"], c["frozen"], full)


@pytest.mark.parametrize("case", sorted(SERIAL_CASES))
def test_serial_tool_pose_and_jacobian_against_fd(case):
    robot = make_serial(case, const=np.eye(len(SERIAL_CASES[case]["active"])))
    pose = serial_pose_np(case)
    rng = np.random.default_rng(SEED + 6)
    n = robot.n
    for _ in range(3):
        q = rng.uniform(-1.2, 1.2, n)
        p, R = robot.tool_pose(jnp.asarray(q))
        p_np, R_np = pose(q)
        np.testing.assert_allclose(np.asarray(p), p_np, atol=1e-14)
        np.testing.assert_allclose(np.asarray(R), R_np, atol=1e-14)
        Jfd = fd_jacobian(pose, q)
        np.testing.assert_allclose(J_of(robot, q), Jfd, atol=FD_ATOL)
        np.testing.assert_allclose(J_of(robot, q, "tip", "tool"), blockdiag2(R_np.T) @ Jfd, atol=FD_ATOL)


@pytest.mark.parametrize("case", ["rrp", "3r"])
def test_serial_expression_point_on_tool_axis(case):
    """A distance-from-tip point lies on the tool z axis (the contact line); its
    Jacobian equals the FD velocity of that body-fixed point and T(r) J_tip."""
    robot = make_serial(case, const=np.eye(3))
    pose = serial_pose_np(case)
    rng = np.random.default_rng(SEED + 7)
    for _ in range(2):
        q = rng.uniform(-1.0, 1.0, 3)
        p_np, R_np = pose(q)
        z = R_np[:, 2]
        J_tip = J_of(robot, q)
        for d in (0.1, -0.07):
            r = np.asarray(robot.expression_point(jnp.asarray(q), d)) - p_np
            assert abs(abs(r @ z) - abs(d)) < 1e-14 and np.linalg.norm(r - (r @ z) * z) < 1e-14
            Jd = J_of(robot, q, d)
            np.testing.assert_allclose(Jd, T_np(r) @ J_tip, atol=1e-14)

            def point_pose(x, r_body=R_np.T @ r):
                pp, RR = pose(x)
                return pp + RR @ r_body, RR
            np.testing.assert_allclose(Jd, fd_jacobian(point_pose, q), atol=FD_ATOL)
            # contact line = tool z axis
            for c in (-0.1, 0.2):
                np.testing.assert_allclose(np.asarray(robot.contact_point(jnp.asarray(q), c)), p_np + c * z, atol=1e-14)


def serial_inertia_np(case, links, q):
    c = SERIAL_CASES[case]
    names = tuple(f"q{i + 1}" for i in range(len(c["rows"])))
    M = np.zeros((len(q), len(q)))
    for i, link in enumerate(links):
        def body(qf, i=i, link=link):
            T = dh_frames_np(c["rows"], qf)[i]
            return T[:3, 3] + T[:3, :3] @ np.asarray(link.com), T[:3, :3]
        pose = with_active(names, c["active"], c["frozen"], body)
        Jb = fd_jacobian(pose, q)
        Rb = pose(q)[1]
        Iw = Rb @ np.asarray(link.inertia) @ Rb.T
        M += link.mass * Jb[:3].T @ Jb[:3] + Jb[3:].T @ Iw @ Jb[3:]
    return M


@pytest.mark.parametrize("case", ["3r", "3r_frozen"])
def test_serial_link_inertia_against_numpy(case):
    robot = make_serial(case, links=LINKS_3R)
    rng = np.random.default_rng(SEED + 8)
    for _ in range(3):
        q = rng.uniform(-1.2, 1.2, robot.n)
        M = np.asarray(robot.inertia(jnp.asarray(q)))
        np.testing.assert_allclose(M, M.T, atol=1e-14)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        np.testing.assert_allclose(M, serial_inertia_np(case, LINKS_3R, q), rtol=1e-7, atol=1e-9)

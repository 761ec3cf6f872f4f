"""The ``urdf`` robot model against Pinocchio (J in LOCAL_WORLD_ALIGNED and LOCAL, M by
CRBA), the built-in mc2e, and plain NumPy for the passivity index and the closed loop;
bad files give one line and exit 2."""

import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

from helpers import T_np, env, sel

pin = pytest.importorskip("pinocchio")

from kdm_sweep.io.config import ConfigError, parse_sweep  # noqa: E402
from kdm_sweep.robots import MC2E, URDF  # noqa: E402
from kdm_sweep.robots.urdf import shipped  # noqa: E402

SHIPPED = {  # name -> (tool link, active joints)
    "youbot_arm": ("arm_link_5", [f"arm_joint_{i}" for i in range(1, 6)]),
    "mc2e": ("instrument", ["theta1", "theta2", "theta3", "d4"]),
    "scara": ("tool0", ["joint_1", "joint_2", "joint_3", "joint_4"]),
}


def _xyz(v):
    return " ".join(f"{x:.17g}" for x in v)


def _inertial(rng, mass):
    X = rng.standard_normal((3, 3))
    d = rng.uniform(0.01, 0.05, 3)
    I = X @ np.diag(d) @ X.T * 0.1 + np.diag(d)  # SPD, off-diagonal terms
    return (f'<inertial><origin xyz="{_xyz(rng.uniform(-0.1, 0.1, 3))}" rpy="{_xyz(rng.uniform(-1, 1, 3))}"/>'
            f'<mass value="{mass}"/><inertia ixx="{I[0, 0]:.17g}" ixy="{I[0, 1]:.17g}" ixz="{I[0, 2]:.17g}" '
            f'iyy="{I[1, 1]:.17g}" iyz="{I[1, 2]:.17g}" izz="{I[2, 2]:.17g}"/></inertial>')


def random_urdf(seed=0) -> str:
    """A chain world -fixed- base -rev- l1 -fixed- l1b -prism- l2 -cont- l3 -rev- flange -fixed- tool,
    with a revolute branch off l2 (frozen in the sweeps), rpy origins and random unit axes."""
    rng = np.random.default_rng(seed)
    links = {"world": "", "base": _inertial(rng, 3.0), "l1": _inertial(rng, 2.0), "l1b": _inertial(rng, 0.7),
             "l2": _inertial(rng, 1.5), "l3": _inertial(rng, 1.0), "flange": "", "tool": _inertial(rng, 0.4),
             "branch": _inertial(rng, 0.9)}
    joints = [("mount", "fixed", "world", "base"), ("j1", "revolute", "base", "l1"), ("weld", "fixed", "l1", "l1b"),
              ("j2", "prismatic", "l1b", "l2"), ("j3", "continuous", "l2", "l3"), ("bj", "revolute", "l2", "branch"),
              ("j4", "revolute", "l3", "flange"), ("tcp", "fixed", "flange", "tool")]
    out = ['<?xml version="1.0"?>', '<robot name="random">']
    out += [f'<link name="{n}">{body}</link>' for n, body in links.items()]
    for name, jtype, parent, child in joints:
        axis = rng.standard_normal(3)
        axis /= np.linalg.norm(axis)
        lim = '<limit lower="-2" upper="2" effort="1" velocity="1"/>' if jtype in ("revolute", "prismatic") else ""
        out.append(f'<joint name="{name}" type="{jtype}"><parent link="{parent}"/><child link="{child}"/>'
                   f'<origin xyz="{_xyz(rng.uniform(-0.3, 0.3, 3))}" rpy="{_xyz(rng.uniform(-np.pi, np.pi, 3))}"/>'
                   f'<axis xyz="{_xyz(axis)}"/>{lim}</joint>')
    out.append("</robot>")
    return "\n".join(out)


class PinOracle:
    """J (6 x n, [linear; angular]) and M (n x n) of the active joints from Pinocchio."""

    def __init__(self, path, tool, active, frozen=None, armature=None):
        self.model = pin.buildModelFromUrdf(str(path))
        self.data = self.model.createData()
        self.fid = self.model.getFrameId(tool)
        self.active = active
        self.frozen = frozen or {}
        ids = {self.model.names[i]: i for i in range(1, self.model.njoints)}
        self.jq = {n: (self.model.joints[i].idx_q, self.model.joints[i].nq) for n, i in ids.items()}
        self.iv = [self.model.joints[ids[a]].idx_v for a in active]
        for name, val in (armature or {}).items():
            self.model.armature[self.model.joints[ids[name]].idx_v] = val

    def q(self, qa):
        q = pin.neutral(self.model)
        values = dict(self.frozen, **dict(zip(self.active, qa)))
        for name, (iq, nq) in self.jq.items():
            v = values.get(name, 0.0)
            q[iq:iq + nq] = [np.cos(v), np.sin(v)] if nq == 2 else [v]
        return q

    def J(self, qa, ref):
        q = self.q(qa)
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, self.fid, ref)[:, self.iv]

    def M(self, qa):
        M = pin.crba(self.model, self.data, self.q(qa))
        M = np.triu(M) + np.triu(M, 1).T
        return M[np.ix_(self.iv, self.iv)]

    def tool(self, qa):
        pin.framesForwardKinematics(self.model, self.data, self.q(qa))
        T = self.data.oMf[self.fid]
        return T.translation.copy(), T.rotation.copy()


def _robot(path, tool, active, frozen=None, armature=None):
    table = {"model": "urdf", "urdf": str(path), "tool_link": tool, "joints": list(active)}
    if frozen:
        table["frozen"] = dict(frozen)
    if armature:
        table["inertia"] = {"armature": dict(armature)}
    return URDF.from_table(table)


def _compare(robot, oracle, rng, n_q=6, limits=1.2):
    for _ in range(n_q):
        qa = rng.uniform(-limits, limits, robot.n)
        q = jnp.asarray(qa)
        Jw = oracle.J(qa, pin.LOCAL_WORLD_ALIGNED)
        Jl = oracle.J(qa, pin.LOCAL)
        np.testing.assert_allclose(np.asarray(robot.jacobian(q, "tip", "base")), Jw, rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(robot.jacobian(q, "tip", "tool")), Jl, rtol=0, atol=1e-10)
        M = oracle.M(qa)
        np.testing.assert_allclose(np.asarray(robot.inertia(q)), M, rtol=1e-10, atol=1e-12 * np.abs(M).max())
        p, R = oracle.tool(qa)
        pt, Rt = robot.tool_pose(q)
        np.testing.assert_allclose(np.asarray(pt), p, atol=1e-12)
        np.testing.assert_allclose(np.asarray(Rt), R, atol=1e-12)


@pytest.mark.parametrize("active,frozen", [(["j1", "j2", "j3", "j4"], {"bj": 0.4}),
                                           (["j4", "j1", "j2"], {"j3": 0.7, "bj": -0.3}),
                                           (["j1", "j2", "j3", "j4"], {})])
def test_random_urdf_against_pinocchio(tmp_path, active, frozen):
    path = tmp_path / "random.urdf"
    path.write_text(random_urdf(3))
    robot = _robot(path, "tool", active, frozen)
    _compare(robot, PinOracle(path, "tool", active, frozen), np.random.default_rng(1))


def test_random_urdf_other_seeds_and_armature(tmp_path):
    for seed in (5, 11):
        path = tmp_path / f"r{seed}.urdf"
        path.write_text(random_urdf(seed))
        arm = {"j1": 0.3, "j2": 1.1, "j4": 0.05}
        robot = _robot(path, "tool", ["j1", "j2", "j3", "j4"], armature=arm)
        _compare(robot, PinOracle(path, "tool", ["j1", "j2", "j3", "j4"], armature=arm), np.random.default_rng(seed))


def test_fixed_joints_are_folded_into_their_parent(tmp_path):
    path = tmp_path / "random.urdf"
    path.write_text(random_urdf(3))
    robot = _robot(path, "tool", ["j1", "j2", "j3", "j4"])
    chain = robot._chain
    assert len(chain["steps"]) == 4  # only the active joints move
    assert sum(b is not None for b in chain["bodies"]) == 4  # l1+l1b, l2+branch, l3, tool (flange massless)
    m = [b[0] for b in chain["bodies"]]
    assert m == pytest.approx([2.7, 2.4, 1.0, 0.4])


def test_base_link_below_the_root_against_pinocchio(tmp_path):
    """base_link = l1 (not the root): J in l1's axes = blockdiag(R_l1ᵀ, R_l1ᵀ) J_world; the
    tool-axes J and M do not depend on what is above l1 (j1, at any value)."""
    path = tmp_path / "random.urdf"
    path.write_text(random_urdf(6))
    active = ["j2", "j3", "j4"]
    robot = URDF.from_table({"model": "urdf", "urdf": str(path), "tool_link": "tool", "base_link": "l1",
                             "joints": active, "frozen": {"bj": 0.3}})
    assert "j1" not in robot.joint_names
    rng = np.random.default_rng(3)
    for j1 in (0.0, 0.8):
        oracle = PinOracle(path, "tool", active, {"bj": 0.3, "j1": j1})
        l1 = oracle.model.getFrameId("l1")
        for _ in range(3):
            qa = rng.uniform(-1.2, 1.2, 3)
            pin.framesForwardKinematics(oracle.model, oracle.data, oracle.q(qa))
            R1 = oracle.data.oMf[l1].rotation.copy()
            B = np.kron(np.eye(2), R1.T)
            q = jnp.asarray(qa)
            np.testing.assert_allclose(np.asarray(robot.jacobian(q, "tip", "base")),
                                       B @ oracle.J(qa, pin.LOCAL_WORLD_ALIGNED), atol=1e-10)
            np.testing.assert_allclose(np.asarray(robot.jacobian(q, "tip", "tool")), oracle.J(qa, pin.LOCAL),
                                       atol=1e-10)
            np.testing.assert_allclose(np.asarray(robot.inertia(q)), oracle.M(qa), rtol=1e-10, atol=1e-13)


def test_a_massless_link_with_inertia_counts_as_pinocchio_counts_it(tmp_path):
    """A rotor-like link: mass 0, a rotational inertia (lumped without a centre of mass)."""
    text = random_urdf(2).replace('<link name="flange"></link>',
                                  '<link name="flange"><inertial><origin xyz="0.05 0 0" rpy="0.3 0 0"/>'
                                  '<mass value="0"/><inertia ixx="0.2" ixy="0" ixz="0" iyy="0.3" iyz="0" izz="0.4"/>'
                                  '</inertial></link>')
    assert text.count("0.3 0 0") == 1
    path = tmp_path / "rotor.urdf"
    path.write_text(text)
    robot = _robot(path, "tool", ["j1", "j2", "j3", "j4"])
    _compare(robot, PinOracle(path, "tool", ["j1", "j2", "j3", "j4"]), np.random.default_rng(4), n_q=3)


def test_a_declared_latin1_file_is_read(tmp_path):
    path = tmp_path / "latin.urdf"
    path.write_bytes(f'<?xml version="1.0" encoding="ISO-8859-1"?>\n<!-- Gelenk f\xfcr -->\n<robot name="x">'
                     f'{GOOD_LINKS}{GOOD_JOINT}</robot>'.encode("latin-1"))
    robot = URDF.from_table({"model": "urdf", "urdf": str(path), "tool_link": "b", "joints": ["j"]})
    assert robot.n == 1 and robot.digest


@pytest.mark.parametrize("name", sorted(SHIPPED))
def test_shipped_urdf_against_pinocchio(name):
    tool, active = SHIPPED[name]
    path = shipped()[name]
    robot = _robot(name, tool, active)
    rng = np.random.default_rng(7)
    _compare(robot, PinOracle(path, tool, active), rng, n_q=8, limits=0.15 if name == "mc2e" else 2.0)


def test_every_shipped_urdf_has_a_pinocchio_check():
    assert set(shipped()) == set(SHIPPED)


MC2E_ARMATURE = {"theta1": 0.9, "theta2": 0.9, "theta3": 0.01, "d4": 2.5}


@pytest.mark.parametrize("active", [("theta1", "theta2", "theta3", "d4"), ("theta1", "theta2", "d4")])
def test_mc2e_urdf_equals_the_built_in_model(active):
    frozen = {"theta3": 0.4} if "theta3" not in active else {}
    u = _robot("mc2e", "instrument", active, frozen, MC2E_ARMATURE)
    m = MC2E(active=active, frozen=tuple(frozen.items()))
    rng = np.random.default_rng(2)
    for _ in range(6):
        qa = rng.uniform(-0.6, 0.6, len(active))
        qa[-1] = rng.uniform(0.02, 0.15)
        q = jnp.asarray(qa)
        for frame in ("base", "tool"):
            np.testing.assert_allclose(np.asarray(u.jacobian(q, "tip", frame)), np.asarray(m.jacobian(q, "tip", frame)),
                                       atol=1e-12)
        d = 0.4 * qa[-1]  # a point between tip and fulcrum: built-in distance from the tip
        np.testing.assert_allclose(np.asarray(u.jacobian(q, d, "tool")), np.asarray(m.jacobian(q, d, "tool")),
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(u.contact_point(q, -d)), np.asarray(m.contact_point(q, d)), atol=1e-14)
        np.testing.assert_allclose(np.asarray(u.inertia(q)), np.asarray(m.inertia(q)), rtol=1e-12, atol=1e-15)


def test_link_expression_point_is_that_links_origin(tmp_path):
    path = tmp_path / "random.urdf"
    path.write_text(random_urdf(3))
    robot = _robot(path, "tool", ["j1", "j2", "j3", "j4"], {"bj": 0.4})
    point = robot.parse_point({"link": "l3"})
    oracle = PinOracle(path, "l3", ["j1", "j2", "j3", "j4"], {"bj": 0.4})
    qa = np.array([0.3, 0.1, -0.8, 1.1])
    pin.framesForwardKinematics(oracle.model, oracle.data, oracle.q(qa))
    np.testing.assert_allclose(np.asarray(robot.expression_point(jnp.asarray(qa), point)),
                               oracle.data.oMf[oracle.fid].translation, atol=1e-12)
    tool = PinOracle(path, "tool", ["j1", "j2", "j3", "j4"], {"bj": 0.4})
    r = oracle.data.oMf[oracle.fid].translation - tool.tool(qa)[0]  # the tool's twist expressed at l3's origin
    np.testing.assert_allclose(np.asarray(robot.jacobian(jnp.asarray(qa), point, "base")),
                               T_np(r) @ tool.J(qa, pin.LOCAL_WORLD_ALIGNED), atol=1e-10)
    with pytest.raises(ConfigError, match=r"expression.point.link: unknown value 'nope'"):
        robot.parse_point({"link": "nope"})


# ---- a sweep with model = "urdf", exactly as SPEC §2 writes it, against Pinocchio + NumPy ----

SWEEP = """
schema = 1
name = "random-urdf"
[robot]
model = "urdf"
urdf = "random.urdf"
tool_link = "tool"
base_link = "world"
joints = ["j1", "j2", "j3"]
frozen = {{ j4 = 0.5, bj = 0.2 }}
[controller]
kind = "force"
[axes]
j1 = [-0.4, 0.9]
j2 = [0.1, -0.2]
j3 = [0.3, 2.0]
kp = [0.6]
ki = [1.0]
b = [{b}]
contact = [0.0, -0.15, 0.25]
stiffness = [2000.0]
[selection]
components = [["fx", "fy", "fz"], ["fx", "fy", "fz", "mx", "my", "mz"]]
[frequency]
omega = {{ start = 1e-2, stop = 1e3, num = 40, spacing = "log" }}
"""


def _np_index(J, M, b, kp, ki, S, omega):
    n = J.shape[1]
    nus = []
    for w in omega:
        s = 1j * w
        Y = J @ np.linalg.solve(M * s + b * np.eye(n), J.T + (kp + ki / s) * J.T @ S)
        lam = np.linalg.eigvalsh(Y + Y.conj().T)
        nus.append(lam[0] / np.abs(lam).max())
    return min(nus)


def _np_abscissa(J, M, b, kp, ki, S, r, k):
    n = J.shape[1]
    Ke = env(k, 0.0)
    Jc = T_np(r) @ J
    Ga = Jc.T @ Ke @ Jc
    Gm = J.T @ S @ T_np(r).T @ Ke @ Jc
    Mi = np.linalg.inv(M)
    Z = np.zeros((n, n))
    A = np.block([[Z, np.eye(n), Z], [-Mi @ (Ga + kp * Gm), -Mi * b, Mi * ki], [-Gm, Z, Z]])
    return np.linalg.eigvals(A).real.max()


def test_urdf_sweep_against_pinocchio_and_numpy(tmp_path):
    import kdm_sweep

    (tmp_path / "random.urdf").write_text(random_urdf(4))
    (tmp_path / "s.toml").write_text(SWEEP.format(b=50.0))
    ds = kdm_sweep.run(tmp_path / "s.toml")
    oracle = PinOracle(tmp_path / "random.urdf", "tool", ["j1", "j2", "j3"], {"j4": 0.5, "bj": 0.2})
    omega = ds["omega"].values
    checked = 0
    for a in ds["j1"].values:
        for b2 in ds["j2"].values:
            for c in ds["j3"].values:
                qa = np.array([a, b2, c])
                J, M = oracle.J(qa, pin.LOCAL_WORLD_ALIGNED), oracle.M(qa)
                p_tool, R_tool = oracle.tool(qa)
                for label in ds["selection"].values:
                    S = sel(label)
                    pt = dict(j1=a, j2=b2, j3=c, selection=label, kp=0.6, ki=1.0, b=50.0)
                    idx = float(ds["passivity_index"].sel(**pt))
                    assert idx == pytest.approx(_np_index(J, M, 50.0, 0.6, 1.0, S, omega), abs=1e-9)
                    for cval in ds["contact"].values:
                        r = cval * R_tool[:, 2]
                        alpha = _np_abscissa(J, M, 50.0, 0.6, 1.0, S, r, 2000.0)
                        got = float(ds["spectral_abscissa"].sel(**pt, contact=cval, stiffness=2000.0))
                        assert got == pytest.approx(alpha, abs=1e-9 * max(1.0, abs(alpha)))
                        cls = int(ds["stability_class"].sel(**pt, contact=cval, stiffness=2000.0))
                        assert cls == (0 if alpha < -1e-6 else 2 if alpha > 1e-6 else cls)
                        checked += 1
    assert checked == 8 * 2 * 3
    assert ds.attrs["robot_sha256"]


# ---- bad files: one line, exit 2, nothing written ----

GOOD_LINKS = '<link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
GOOD_JOINT = ('<joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>'
              '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')

BAD_CHILD = GOOD_JOINT.replace('child link="b"', 'child link="zz"')
BAD_INERTIA = GOOD_LINKS.replace('iyy="1"', 'iyy="-1"')

NAN_JOINT = GOOD_JOINT.replace("<axis", "<origin xyz='nan 0 0'/><axis")
TWIN_JOINT = GOOD_JOINT.replace('child link="b"', 'child link="c"')

BAD = {
    "missing file": (None, {}, "robot.urdf: file not found"),
    "malformed xml": ('<robot name="x"><link name="a"></robot>', {}, "robot.urdf: x.urdf: malformed XML"),
    "unknown tool link": (f'<robot name="x">{GOOD_LINKS}{GOOD_JOINT}</robot>', {"tool_link": "c"},
                          "robot.tool_link: unknown value 'c'"),
    "unknown joint": (f'<robot name="x">{GOOD_LINKS}{GOOD_JOINT}</robot>', {"joints": ["k"]},
                      "robot.joints[0]: unknown value 'k'"),
    "joint names an unknown link": (f'<robot name="x">{GOOD_LINKS}{BAD_CHILD}</robot>', {},
                                    "joint 'j' names an unknown link 'zz'"),
    "non-SPD inertia": (f'<robot name="x">{BAD_INERTIA}{GOOD_JOINT}</robot>', {},
                        "link 'b': inertia is not symmetric positive definite"),
    "chain does not reach the tool": (f'<robot name="x">{GOOD_LINKS}<link name="c"/>{GOOD_JOINT}'
                                      '<joint name="k" type="fixed"><parent link="a"/><child link="c"/></joint></robot>',
                                      {"base_link": "b", "tool_link": "c"},
                                      "robot.tool_link: link 'c' is not reached from base_link 'b'"),
    "active joint off the chain": (f'<robot name="x">{GOOD_LINKS}<link name="c"/>{GOOD_JOINT}'
                                   '<joint name="k" type="revolute"><parent link="a"/><child link="c"/><axis xyz="1 0 0"/>'
                                   '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>',
                                   {"joints": ["j", "k"]}, "robot.joints[1]: joint 'k' is not on the chain"),
    "non-finite origin": (f'<robot name="x">{GOOD_LINKS}{NAN_JOINT}</robot>', {},
                          "joint 'j': origin xyz=\"nan 0 0\" must be finite"),
    "duplicate joint names": (f'<robot name="x">{GOOD_LINKS}<link name="c"/>{GOOD_JOINT}{TWIN_JOINT}</robot>', {},
                              "two joints share a name"),
    "joints off the tree (a cycle)": (f'<robot name="x">{GOOD_LINKS}<link name="c"/><link name="d"/>{GOOD_JOINT}'
                                      '<joint name="k" type="fixed"><parent link="c"/><child link="d"/></joint>'
                                      '<joint name="l" type="fixed"><parent link="d"/><child link="c"/></joint></robot>',
                                      {}, "joint 'l' closes a loop (2 joints: k, l)"),
    "active joint moves no mass": (f'<robot name="x"><link name="a"/><link name="b"/>{GOOD_JOINT}</robot>', {},
                                   "robot.joints[0]: joint 'j' moves no link with mass"),
    "floating joint": (f'<robot name="x">{GOOD_LINKS}<link name="c"/>{GOOD_JOINT}'
                       '<joint name="f" type="floating"><parent link="b"/><child link="c"/></joint></robot>', {},
                       "joint 'f' has type 'floating'"),
}


def _sweep(**robot):
    table = {"urdf": '"x.urdf"', "tool_link": '"b"', "joints": '["j"]'}
    table.update({k: (f'"{v}"' if isinstance(v, str) else "[" + ", ".join(f'"{x}"' for x in v) + "]")
                  for k, v in robot.items()})
    rows = "\n".join(f"{k} = {v}" for k, v in table.items())
    return textwrap.dedent(f"""\
        schema = 1
        [robot]
        model = "urdf"
        {{rows}}
        [controller]
        kind = "force"
        [axes]
        j = [0.1]
        k = [0.1]
        kp = [0.6]
        ki = [1.0]
        b = [50.0]
        [frequency]
        omega = [1.0]
        """).replace("{rows}", rows)


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_urdf_one_line_exit_2_nothing_written(tmp_path, case):
    xml, robot, message = BAD[case]
    if xml is not None:
        (tmp_path / "x.urdf").write_text(xml)
    text = _sweep(**robot)
    if "k" not in robot.get("joints", []):
        text = text.replace("k = [0.1]\n", "")
    (tmp_path / "s.toml").write_text(text)
    out = tmp_path / "out.h5"
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "run", str(tmp_path / "s.toml"), "-o", str(out)],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], p.stderr
    assert "Traceback" not in p.stderr
    assert not out.exists() and not list(tmp_path.glob("out.h5*"))


def test_bad_urdf_errors_in_process(tmp_path):
    (tmp_path / "x.urdf").write_text(f'<robot name="x">{GOOD_LINKS}{GOOD_JOINT}</robot>')
    parse_sweep(_sweep().replace("k = [0.1]\n", ""), str(tmp_path / "s.toml"))  # the good file parses
    with pytest.raises(ConfigError, match="robot.urdf: missing required key"):
        parse_sweep(_sweep().replace('urdf = "x.urdf"\n', "").replace("k = [0.1]\n", ""), str(tmp_path / "s.toml"))


def test_the_urdf_file_is_part_of_the_sweeps_identity(tmp_path, capsys):
    """``--resume`` on a finished output: exit 0 for the same sweep and the same URDF file;
    exit 2 once the URDF file has changed (same sweep text, another robot)."""
    from kdm_sweep.apps.cli import main

    urdf = tmp_path / "random.urdf"
    urdf.write_text(random_urdf(4))
    sweep = tmp_path / "s.toml"
    sweep.write_text(SWEEP.format(b=50.0).replace("j1 = [-0.4, 0.9]", "j1 = [0.2]").replace("j2 = [0.1, -0.2]",
                                                                                          "j2 = [0.1]"))
    out = tmp_path / "r.h5"
    assert main(["run", str(sweep), "-o", str(out), "--quiet"]) == 0
    before = out.stat().st_mtime_ns
    assert main(["run", str(sweep), "-o", str(out), "--quiet", "--resume"]) == 0
    urdf.write_text(random_urdf(5))
    capsys.readouterr()
    assert main(["run", str(sweep), "-o", str(out), "--quiet", "--resume"]) == 2
    assert "another sweep" in capsys.readouterr().err
    assert out.stat().st_mtime_ns == before

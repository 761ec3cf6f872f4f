"""Bounded and extreme URDF input (issue 24): a size limit (``KDM_SWEEP_MAX_URDF_BYTES``,
validated), link and joint count limits, tree checks in linear time, values beyond a
physical range refused at parse time, messages that name the real problem (a directory, a
device, an external entity, a loop) and stay one short line whatever the file holds. The
large files are generated here; none of these tests times anything."""

import os
import socket
import stat
import subprocess
import sys
import textwrap
import warnings
from pathlib import Path

import numpy as np
import pytest

from kdm_sweep.io.config import ConfigError, parse_sweep
from kdm_sweep.robots import URDF
from kdm_sweep.robots import urdf as U

INERTIAL = '<inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>'
LINKS = f'<link name="a"/><link name="b">{INERTIAL}</link>'
JOINT = ('<joint name="j" type="revolute"><parent link="a"/><child link="b"/>{origin}<axis xyz="{axis}"/>'
         '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
LINE = 160  # longest error line the checks accept (a message shows a count and a few names)


def robot(links=LINKS, origin="", axis="0 0 1", extra="", prolog=""):
    """A two-link URDF (a -revolute j- b) with the given pieces replaced."""
    return f'{prolog}<robot name="x">{links}{JOINT.format(origin=origin, axis=axis)}{extra}</robot>'


def chain(n, unconnected=False):
    """a -revolute j- b, then ``n`` links f0..f{n-1} on fixed joints in a chain (1 mm apart),
    or not joined at all (``unconnected``: n + 1 roots)."""
    parts = ['<robot name="x">', LINKS, JOINT.format(origin="", axis="0 0 1")]
    for i in range(n):
        parts.append(f'<link name="f{i}"/>')
        if not unconnected:
            parts.append(f'<joint name="w{i}" type="fixed"><parent link="{"b" if i == 0 else f"f{i - 1}"}"/>'
                         f'<child link="f{i}"/><origin xyz="0 0 0.001"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


def table(path, tool="b", **kw):
    return {"model": "urdf", "urdf": str(path), "tool_link": tool, "joints": ["j"], **kw}


def refuse(tmp_path, xml, match, tool="b", name="x.urdf", **kw) -> str:
    """Parse ``xml`` in process: a ConfigError of one short line containing ``match``, and no
    warning on the way (an inf origin used to print four RuntimeWarnings first)."""
    path = tmp_path / name
    if isinstance(xml, bytes):
        path.write_bytes(xml)
    else:
        path.write_text(xml)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        with pytest.raises(ConfigError) as e:
            URDF.from_table(table(path, tool, **kw))
    msg = str(e.value)
    assert match in msg, msg
    assert "\n" not in msg and len(msg) <= LINE, msg
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in seen]
    return msg


SWEEP = textwrap.dedent("""\
    schema = 1
    [robot]
    model = "urdf"
    urdf = "{urdf}"
    tool_link = "b"
    joints = ["j"]
    [controller]
    kind = "force"
    [axes]
    j = [0.1]
    kp = [0.6]
    ki = [1.0]
    b = [50.0]
    [frequency]
    omega = [1.0]
    """)


def cli(tmp_path, urdf="x.urdf", env=None):
    """``python -m kdm_sweep run s.toml -o R.h5`` in ``tmp_path``, as a user runs it: exit 2,
    one line on stderr, no traceback and nothing written; returns that line."""
    (tmp_path / "s.toml").write_text(SWEEP.format(urdf=urdf))
    before = set(os.listdir(tmp_path))
    p = subprocess.run([sys.executable, "-m", "kdm_sweep", "run", "s.toml", "-o", "R.h5"], cwd=tmp_path,
                       capture_output=True, text=True, env={**os.environ, **(env or {})}, timeout=300)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr and "Warning" not in p.stderr, p.stderr
    assert len(lines[0]) <= LINE + len("kdm-sweep: error: "), lines[0]
    assert set(os.listdir(tmp_path)) == before  # no R.h5, R.h5.parts, R.h5.lock
    return lines[0]


# ---- 1. bounded inputs -------------------------------------------------------

def test_a_file_over_the_default_16_mb_limit_is_refused_before_it_is_parsed(tmp_path, monkeypatch):
    monkeypatch.delenv(U.MAX_URDF_BYTES_ENV, raising=False)
    assert U.max_urdf_bytes() == U.MAX_URDF_BYTES == 16_000_000
    text = robot().encode()
    pad = U.MAX_URDF_BYTES - len(text)
    comment = b"<!--" + b"x" * (1_000_000 - 7) + b"-->\n"  # 1 MB each: libxml2 refuses a 10 MB comment
    full = text + comment * (pad // len(comment)) + b" " * (pad % len(comment))
    assert len(full) == U.MAX_URDF_BYTES
    (tmp_path / "x.urdf").write_bytes(full)
    URDF.from_table(table(tmp_path / "x.urdf"))  # at the limit: parses
    msg = refuse(tmp_path, full + b" ", "x.urdf is 16,000,001 bytes, over the 16,000,000-byte limit for URDF files")
    assert msg.endswith(f"(set {U.MAX_URDF_BYTES_ENV} to raise it)")


def test_the_size_limit_follows_the_environment_variable(tmp_path, monkeypatch):
    text = robot()
    monkeypatch.setenv(U.MAX_URDF_BYTES_ENV, str(len(text) - 1))
    refuse(tmp_path, text, f"x.urdf is {len(text):,} bytes, over the {len(text) - 1:,}-byte limit")
    monkeypatch.setenv(U.MAX_URDF_BYTES_ENV, f"{len(text):.6e}")  # exactly the size, in float notation
    URDF.from_table(table(tmp_path / "x.urdf"))
    monkeypatch.setenv(U.MAX_URDF_BYTES_ENV, " 1e300 ")  # no limit in practice
    URDF.from_table(table(tmp_path / "x.urdf"))


@pytest.mark.skipif(not os.path.isfile("/proc/self/status"), reason="no /proc")
def test_a_file_that_says_it_is_empty_is_still_held_to_the_limit(monkeypatch):
    """/proc files are regular and report size 0: the limit also holds while reading."""
    monkeypatch.setenv(U.MAX_URDF_BYTES_ENV, "10")
    with pytest.raises(ConfigError, match=r"^robot\.urdf: status is over the 10-byte limit for URDF files"):
        U.load_description(Path("/proc/self/status"))


@pytest.mark.parametrize("value", ["abc", "nan", "inf", "-inf", "-1", "0", "0.5", "1e400", "16 MB"])
def test_a_bad_size_limit_is_one_line_naming_the_variable(tmp_path, monkeypatch, value):
    monkeypatch.setenv(U.MAX_URDF_BYTES_ENV, value)
    msg = refuse(tmp_path, robot(), "KDM_SWEEP_MAX_URDF_BYTES: must be a finite number of bytes >= 1")
    assert f"got '{value}'" in msg


def test_a_bad_size_limit_through_the_cli(tmp_path):
    (tmp_path / "x.urdf").write_text(robot())
    line = cli(tmp_path, env={U.MAX_URDF_BYTES_ENV: "abc"})
    assert line == "kdm-sweep: error: KDM_SWEEP_MAX_URDF_BYTES: must be a finite number of bytes >= 1 " \
                   "(e.g. 64e6), got 'abc'"


def test_too_many_links_is_refused_with_the_count_and_the_limit(tmp_path):
    n = U.MAX_LINKS + 1 - 2
    links = LINKS + "".join(f'<link name="l{i}"/>' for i in range(n))
    refuse(tmp_path, robot(links=links), f"x.urdf: {U.MAX_LINKS + 1:,} <link> elements, over the limit of 100,000")


def test_too_many_joints_is_refused_with_the_count_and_the_limit(tmp_path):
    joints = "".join(f'<joint name="k{i}" type="fixed"><parent link="a"/><child link="a"/></joint>'
                     for i in range(U.MAX_JOINTS_IN_FILE))
    refuse(tmp_path, robot(extra=joints), "x.urdf: 100,001 <joint> elements, over the limit of 100,000")


class CountingJoint(U.UrdfJoint):
    """A joint that counts how often its ``parent`` and ``child`` are read: a tree walk
    that scans every joint for every link (the 23 s for 15,000 links) reads them N² times."""

    reads = 0

    def __getattribute__(self, name):
        if name in ("parent", "child"):
            type(self).reads += 1
        return super().__getattribute__(name)


def _reads_per_joint(tmp_path, n):
    path = tmp_path / f"c{n}.urdf"
    path.write_text(chain(n))
    robot_ = URDF.from_table(table(path, tool=f"f{n - 1}"))
    joints = tuple(CountingJoint(*(getattr(j, f) for f in j.__dataclass_fields__)) for j in robot_.joints)
    CountingJoint.reads = 0
    kids = U._children(joints)
    root = U._tree(joints, robot_.links, path.name, kids)
    sub = URDF._subtree(joints, root)
    URDF._path(joints, root, f"f{n - 1}")
    URDF(active=("j",), file=robot_.file, tool_link=f"f{n - 1}", base_link=root, joints=joints,
         links=robot_.links)  # __post_init__: subtree and fold
    assert root == "a" and len(sub) == n + 1
    return CountingJoint.reads / len(joints)


def test_tree_walks_read_each_joint_a_bounded_number_of_times(tmp_path):
    """Linear work, without a clock: the reads per joint do not grow with the file (the
    quadratic walk read each joint's parent once per link)."""
    small, large = _reads_per_joint(tmp_path, 2_000), _reads_per_joint(tmp_path, 20_000)
    assert large <= 20 and large <= 1.1 * small, (small, large)


def test_a_20k_link_chain_parses_with_its_tool_20_m_up(tmp_path):
    n = 20_000
    (tmp_path / "c.urdf").write_text(chain(n))
    r = URDF.from_table(table(tmp_path / "c.urdf", tool=f"f{n - 1}"))
    assert len(r.joints) == n + 1 and len(r.links) == n + 2 and r.joint_names == ("j",)
    p, _ = r.tool_pose(np.array([0.3]))
    np.testing.assert_allclose(np.asarray(p), [0.0, 0.0, n * 1e-3], atol=1e-9)


@pytest.mark.slow
def test_a_100k_link_chain_parses(tmp_path):
    """At the limit: 100,000 links (99,998 on fixed joints). By hand this took about 5 s of
    CPU (see the issue's closing note); here only the result is checked."""
    n = U.MAX_LINKS - 2
    (tmp_path / "c.urdf").write_text(chain(n))
    r = URDF.from_table(table(tmp_path / "c.urdf", tool=f"f{n - 1}"))
    assert len(r.links) == U.MAX_LINKS
    np.testing.assert_allclose(np.asarray(r.tool_pose(np.array([0.0]))[0]), [0.0, 0.0, n * 1e-3], atol=1e-8)


def test_many_roots_show_a_count_and_the_first_few_names(tmp_path):
    msg = refuse(tmp_path, chain(20_000, unconnected=True), "x.urdf: 20,001 links have no parent joint (roots): "
                 "a, f0, f1, f2, f3, …; the links must form one tree")
    assert "f5" not in msg


def test_an_unknown_tool_link_in_a_large_file_shows_a_few_choices(tmp_path):
    msg = refuse(tmp_path, chain(20_000), "robot.tool_link: unknown value 'zz'; choose from a, b, f0, f1, f2, … "
                 "(20,002 links)", tool="zz")
    assert "f3" not in msg


def test_an_unknown_joint_or_base_link_in_a_large_file_shows_a_few_choices(tmp_path):
    movable = "".join(f'<link name="m{i}"/><joint name="r{i}" type="revolute"><parent link="b"/>'
                      f'<child link="m{i}"/><axis xyz="1 0 0"/></joint>' for i in range(50))
    refuse(tmp_path, robot(extra=movable), "robot.joints[0]: unknown value 'jj' (did you mean 'j'?); choose from "
           "j, r0, r1, r2, r3, … (51 movable joints)", joints=["jj"])
    refuse(tmp_path, chain(50), "robot.base_link: unknown value 'q'; choose from a, b, f0, f1, f2, … (52 links)",
           base_link="q")


def test_a_huge_or_multi_line_name_is_shortened_to_one_line(tmp_path):
    long = "n" * 1_000_000
    msg = refuse(tmp_path, robot(links=LINKS + f'<link name="{long}"/><link name="{long}"/>'),
                 f"link '{'n' * 60}... (1,000,000 characters)' is defined twice")
    assert len(msg) < 150
    refuse(tmp_path, robot(links=LINKS + '<link name="c&#10;d"/>', extra='<joint name="k" type="floating">'
                           '<parent link="b"/><child link="c&#10;d"/></joint>'), "joint 'k' has type 'floating'")
    refuse(tmp_path, robot(links=LINKS + '<link name="c&#10;d"/>'), "links have no parent joint (roots): a, c\\nd")


# ---- 2. extreme values -----------------------------------------------------------

EXTREME = {  # (URDF pieces, message)
    "origin 1e300": (dict(origin='<origin xyz="1e300 0 0"/>'),
                     "joint 'j': origin xyz=\"1e300 0 0\" is out of range: each |x| must be <= 1e6 m"),
    "origin just over 1e6": (dict(origin='<origin xyz="0 0 -1000000.5"/>'),
                             "is out of range: each |x| must be <= 1e6 m"),
    "origin inf": (dict(origin='<origin xyz="inf 0 0"/>'), "joint 'j': origin xyz=\"inf 0 0\" must be finite"),
    "origin -inf": (dict(origin='<origin xyz="0 -inf 0"/>'), "joint 'j': origin xyz=\"0 -inf 0\" must be finite"),
    "origin nan": (dict(origin='<origin xyz="0 0 nan"/>'), "joint 'j': origin xyz=\"0 0 nan\" must be finite"),
    "rpy nan": (dict(origin='<origin rpy="nan 0 0"/>'), "joint 'j': origin rpy=\"nan 0 0\" must be finite"),
    "rpy inf": (dict(origin='<origin xyz="1 2 3" rpy="0 inf 0"/>'), "joint 'j': origin rpy=\"0 inf 0\" must be finite"),
    "axis zero": (dict(axis="0 0 0"), "joint 'j': axis xyz=\"0 0 0\" is zero: a revolute joint needs a direction"),
    "axis inf": (dict(axis="0 inf 0"), "joint 'j': axis xyz=\"0 inf 0\" must be finite"),
    "axis nan": (dict(axis="nan 0 1"), "joint 'j': axis xyz=\"nan 0 1\" must be finite"),
    "axis of 2 numbers": (dict(axis="0 1"), "joint 'j': axis xyz=\"0 1\" must be 3 numbers"),
    "mass 1e9": (dict(links=LINKS.replace('mass value="1"', 'mass value="1e9"')),
                 "link 'b': mass 1e9 kg is out of range: it must be finite, >= 0 and <= 1e6 kg"),
    "mass negative": (dict(links=LINKS.replace('mass value="1"', 'mass value="-1"')), "link 'b': mass -1 kg is out"),
    "mass nan": (dict(links=LINKS.replace('mass value="1"', 'mass value="nan"')), "link 'b': mass nan kg is out"),
    "mass not a number": (dict(links=LINKS.replace('mass value="1"', 'mass value="heavy"')),
                          "not a valid URDF: link 'b': <mass value=\"heavy\"> must be a number"),
    "inertia 1e9": (dict(links=LINKS.replace('ixx="1"', 'ixx="1e9"').replace('iyy="1"', 'iyy="1e9"')
                         .replace('izz="1"', 'izz="1e9"')),
                    "link 'b': inertia entry 1e9 is out of range: each must be finite with |I| <= 1e6 kg m²"),
    "inertia inf": (dict(links=LINKS.replace('ixy="0"', 'ixy="inf"')), "link 'b': inertia entry inf is out of range"),
    "inertia not a number": (dict(links=LINKS.replace('ixy="0"', 'ixy="x"')),
                             "link 'b': <inertia ixy=\"x\"> must be a number"),
    "centre of mass 1e300": (dict(links=LINKS.replace("<mass", '<origin xyz="0 1e300 0"/><mass')),
                             "link 'b': inertial origin xyz=\"0 1e300 0\" rpy=\"0 0 0\" is out of range"),
    "centre of mass rpy nan": (dict(links=LINKS.replace("<mass", '<origin rpy="0 0 nan"/><mass')),
                               "link 'b': inertial origin xyz=\"0 0 0\" rpy=\"0 0 nan\" is out of range"),
}


@pytest.mark.parametrize("case", sorted(EXTREME))
def test_extreme_values_are_refused_at_parse_time_with_the_element(tmp_path, case):
    pieces, message = EXTREME[case]
    msg = refuse(tmp_path, robot(**pieces), message)
    assert msg.startswith("robot.urdf: x.urdf: "), msg


def test_values_at_the_edges_of_the_range_are_accepted(tmp_path):
    """|x| = 1e6 m, mass and inertia of 1e6, an axis of 1e300 or 1e-300 (normalised without
    overflow), a zero axis on a fixed joint (unused)."""
    links = (LINKS.replace('mass value="1"', 'mass value="1e6"').replace('ixx="1"', 'ixx="1e6"')
             .replace("<mass", '<origin xyz="-1e6 0 0"/><mass') + '<link name="c"/>')
    extra = '<joint name="k" type="fixed"><parent link="b"/><child link="c"/><axis xyz="0 0 0"/></joint>'
    for axis, unit in (("0 1e300 0", (0.0, 1.0, 0.0)), ("0 0 1e-300", (0.0, 0.0, 1.0)), ("3 0 4", (0.6, 0.0, 0.8))):
        (tmp_path / "x.urdf").write_text(robot(links=links, origin='<origin xyz="1e6 -1e6 0"/>', axis=axis,
                                               extra=extra))
        r = URDF.from_table(table(tmp_path / "x.urdf"))
        np.testing.assert_allclose(r.joints[0].axis, unit, rtol=1e-15)


def test_an_extreme_origin_further_down_names_that_joint(tmp_path):
    xml = chain(1000).replace('<origin xyz="0 0 0.001"/></joint>\n<link name="f700"/>',
                              '<origin xyz="0 0 2e6"/></joint>\n<link name="f700"/>')
    refuse(tmp_path, xml, "joint 'w699': origin xyz=\"0 0 2e6\" is out of range", tool="f999")


# ---- 3. messages that name the real problem ----------------------------------------

def test_a_directory_is_named_as_such(tmp_path):
    (tmp_path / "robots").mkdir()
    with pytest.raises(ConfigError, match=r"^robot\.urdf: .*robots is a directory, not a URDF file$"):
        URDF.from_table(table(tmp_path / "robots"))


def test_a_shipped_name_still_wins_over_a_folder_of_that_name(tmp_path, monkeypatch):
    (tmp_path / "youbot_arm").mkdir()
    monkeypatch.chdir(tmp_path)
    r = URDF.from_table({"model": "urdf", "urdf": "youbot_arm", "tool_link": "arm_link_5", "joints": ["arm_joint_1"]})
    assert r.file.endswith("youbot_arm.urdf")


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_a_device_is_not_a_regular_file():
    with pytest.raises(ConfigError, match=r"^robot\.urdf: /dev/zero is not a regular file \(a character device\)$"):
        URDF.from_table(table("/dev/zero"))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes")
def test_a_named_pipe_is_refused_without_blocking(tmp_path):
    os.mkfifo(tmp_path / "p.urdf")
    assert stat.S_ISFIFO(os.stat(tmp_path / "p.urdf").st_mode)
    with pytest.raises(ConfigError, match=r"p\.urdf is not a regular file \(a named pipe\)"):
        URDF.from_table(table(tmp_path / "p.urdf"))
    with pytest.raises(ConfigError, match="is not a regular file"):  # the reader checks too
        U.load_description(tmp_path / "p.urdf")


def test_a_missing_file_is_still_not_found(tmp_path):
    with pytest.raises(ConfigError, match=r"robot\.urdf: file not found: .*nope\.urdf \(shipped robots: "):
        URDF.from_table(table(tmp_path / "nope.urdf"))


SECRET = "kdm-sweep-secret-3141"


@pytest.mark.parametrize("where", ["attribute", "content", "parameter"])
def test_an_external_entity_is_named_and_not_read(tmp_path, where):
    (tmp_path / "secret.txt").write_text(SECRET)
    url = (tmp_path / "secret.txt").as_uri()
    if where == "parameter":
        prolog = f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY % p SYSTEM "{url}"> %p;]>'
        links = LINKS
    else:
        prolog = f'<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY c SYSTEM "{url}">]>'
        links = LINKS.replace('<link name="a"/>', '<link name="&c;"/>' if where == "attribute" else
                              '<link name="a">&c;</link>')
    msg = refuse(tmp_path, robot(links=links, prolog=prolog), "x.urdf: external entities are not allowed (entity '")
    assert SECRET not in msg


def test_internal_entities_still_work_and_a_billion_laughs_is_refused(tmp_path):
    prolog = '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY base "a">]>'
    (tmp_path / "x.urdf").write_text(robot(links=LINKS.replace('"a"', '"&base;"'), prolog=prolog))
    assert URDF.from_table(table(tmp_path / "x.urdf")).base_link == "a"
    decl = '<!ENTITY l0 "lol">' + "".join(f'<!ENTITY l{i} "{f"&l{i - 1};" * 10}">' for i in range(1, 10))
    prolog = f'<?xml version="1.0"?><!DOCTYPE robot [{decl}]>'
    refuse(tmp_path, robot(links=LINKS.replace('"a"', '"&l9;"'), prolog=prolog), "x.urdf: malformed XML: ")


def test_deep_nesting_is_refused(tmp_path):
    refuse(tmp_path, robot(extra="<g>" * 10_000 + "</g>" * 10_000), "x.urdf: malformed XML: ")


def test_a_remote_dtd_is_not_fetched(tmp_path):
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        server.setblocking(False)
        port = server.getsockname()[1]
        prolog = f'<?xml version="1.0"?><!DOCTYPE robot SYSTEM "http://127.0.0.1:{port}/robot.dtd">'
        (tmp_path / "x.urdf").write_text(robot(prolog=prolog))
        URDF.from_table(table(tmp_path / "x.urdf"))
        with pytest.raises(BlockingIOError):
            server.accept()  # nobody connected


def test_a_loop_names_the_joint_that_closes_it(tmp_path):
    loop = ('<link name="c"/><link name="d"/><link name="e"/>'
            '<joint name="k" type="fixed"><parent link="c"/><child link="d"/></joint>'
            '<joint name="l" type="fixed"><parent link="d"/><child link="e"/></joint>'
            '<joint name="m" type="fixed"><parent link="e"/><child link="c"/></joint>')
    refuse(tmp_path, robot(links=LINKS + loop[:loop.index("<joint")], extra=loop[loop.index("<joint"):]),
           "x.urdf: joint 'm' closes a loop (3 joints: k, l, m); the links must form a tree")
    # every link on a loop (no root at all): the message used to be "roots: " and nothing
    back = '<joint name="k" type="fixed"><parent link="b"/><child link="a"/></joint>'
    refuse(tmp_path, robot(extra=back), "x.urdf: joint 'k' closes a loop (2 joints: j, k)")


def test_a_long_loop_shows_its_size_and_a_few_joints(tmp_path):
    xml = chain(3000).replace('<joint name="w0" type="fixed"><parent link="b"/>',
                              '<joint name="w0" type="fixed"><parent link="f2999"/>')
    refuse(tmp_path, xml, "x.urdf: joint 'w2999' closes a loop (3,000 joints: w0, w1, w2, w3, w4, …)",
           tool="f0")


def test_structural_faults_yourdfpy_raises_on_are_worded(tmp_path):
    refuse(tmp_path, robot(extra='<joint name="k" type="fixed"><child link="b"/></joint>'),
           "x.urdf: not a valid URDF: joint 'k' has no <parent link=\"...\"/>")
    refuse(tmp_path, robot(origin='<origin xyz="1 2"/>'),
           "x.urdf: not a valid URDF: joint 'j': <origin xyz=\"1 2\"> must be 3 numbers")
    refuse(tmp_path, robot().replace('<robot name="x">', "<robot>"), "x.urdf: not a valid URDF: <robot> has no 'name'")


def test_parse_sweep_carries_the_line(tmp_path):
    (tmp_path / "x.urdf").write_text(robot(origin='<origin xyz="1e300 0 0"/>'))
    with pytest.raises(ConfigError, match=r"^robot\.urdf: x\.urdf: joint 'j': origin xyz=\"1e300 0 0\" is out"):
        parse_sweep(SWEEP.format(urdf="x.urdf"), str(tmp_path / "s.toml"))


# ---- 4. the user's view: exit 2, one line, nothing written ---------------------------

CLI = {  # name -> (how to make the input in tmp_path, robot.urdf value, start of the message after "robot.urdf: ")
    "origin 1e300": (lambda d: (d / "x.urdf").write_text(robot(origin='<origin xyz="1e300 0 0"/>')), "x.urdf",
                     "x.urdf: joint 'j': origin xyz=\"1e300 0 0\" is out of range"),
    "origin inf": (lambda d: (d / "x.urdf").write_text(robot(origin='<origin xyz="inf 0 0"/>')), "x.urdf",
                   "x.urdf: joint 'j': origin xyz=\"inf 0 0\" must be finite"),
    "external entity": (lambda d: (d / "x.urdf").write_text(robot(
        links=LINKS.replace('"a"', '"&c;"'), prolog='<!DOCTYPE robot [<!ENTITY c SYSTEM "/etc/hostname">]>')),
        "x.urdf", "x.urdf: external entities are not allowed"),
    "directory": (lambda d: (d / "adir").mkdir(), "adir", "adir is a directory, not a URDF file"),
    "device": (lambda d: None, "/dev/zero", "/dev/zero is not a regular file (a character device)"),
    "loop": (lambda d: (d / "x.urdf").write_text(robot(extra='<joint name="k" type="fixed"><parent link="b"/>'
                                                             '<child link="a"/></joint>')), "x.urdf",
             "x.urdf: joint 'k' closes a loop"),
    "too large": (lambda d: (d / "x.urdf").write_bytes(b" " * (U.MAX_URDF_BYTES + 1)), "x.urdf",
                  "x.urdf is 16,000,001 bytes, over the 16,000,000-byte limit"),
}


@pytest.mark.parametrize("case", sorted(CLI))
def test_cli_exit_2_one_line_nothing_written(tmp_path, case):
    make, urdf, message = CLI[case]
    if urdf.startswith("/dev/") and not os.path.exists(urdf):
        pytest.skip(f"no {urdf}")
    make(tmp_path)
    line = cli(tmp_path, urdf)
    assert line.startswith(f"kdm-sweep: error: robot.urdf: {message}"), line

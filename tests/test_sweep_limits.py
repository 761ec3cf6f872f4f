"""Bounded sweep files (issue 24, items 3, 4, 6): the file size, a byte-order mark, free
text, duplicate axis values, axis sizes and the physical range of every number. Each
threshold is tried from both sides; a refusal is one line naming the key path."""

import numpy as np
import pytest

from kdm_sweep.apps.cli import main
from kdm_sweep.io import config, keys
from kdm_sweep.io.config import MAX_AXIS_POINTS, MAX_SWEEP_BYTES, ConfigError, load_sweep, parse_sweep
from kdm_sweep.io.keys import MAX_TEXT_LENGTH, MIN_POSITIVE, QUANTITY_LIMITS, quantity_of

from helpers import shrink, small_paper

BASE = small_paper(theta1="[0.1]", theta2="[0.2]")
SERIAL = """
schema = 1
[robot]
model = "serial"
dh = [{ type = "revolute", a = 0.3 }, { type = "revolute", a = 0.2 }, { type = "prismatic", alpha = 0.0 }]
tool = { translation = [0.0, 0.0, 0.05] }
[robot.inertia]
constant = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]
[controller]
kind = "force"
[axes]
q1 = [0.1]
q2 = [0.2, 0.4]
q3 = [0.0]
kp = [0.6]
ki = [1.0]
b = [50.0]
[frequency]
omega = [1.0, 10.0]
"""


def refused(text, source="<sweep>"):
    """The one-line message of a refused sweep text."""
    with pytest.raises(ConfigError) as e:
        parse_sweep(text, source)
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 400, msg
    return msg


def cli(tmp_path, capsys, text, name="bad.toml"):
    """``kdm-sweep run bad.toml -o out.h5``: exit code, the stderr line; nothing written."""
    src = tmp_path / name
    src.write_bytes(text) if isinstance(text, bytes) else src.write_text(text, encoding="utf-8")
    code = main(["run", str(src), "-o", str(tmp_path / "out.h5"), "--quiet"])
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) <= 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]
    return code, err.removeprefix("kdm-sweep: error: ")


# ----------------------------------------------------------------- file size
def test_size_limit_is_one_megabyte():
    assert MAX_SWEEP_BYTES == 1_000_000


def _padded(size: int) -> str:
    """BASE padded with a comment to exactly ``size`` bytes (UTF-8)."""
    pad = size - len(BASE.encode()) - 3
    return BASE + "# " + "x" * pad + "\n"


def test_file_at_the_size_limit_is_read(tmp_path):
    src = tmp_path / "ok.toml"
    src.write_text(_padded(MAX_SWEEP_BYTES))
    assert src.stat().st_size == MAX_SWEEP_BYTES
    assert load_sweep(src).joint_axes[0][0] == "theta1"


def test_file_over_the_size_limit_is_refused_before_parsing(tmp_path, monkeypatch, capsys):
    src = tmp_path / "big.toml"
    src.write_text(_padded(MAX_SWEEP_BYTES + 1))
    monkeypatch.setattr(config.tomllib, "loads", lambda *a: pytest.fail("parsed"))
    with pytest.raises(ConfigError) as e:
        load_sweep(src)
    assert str(e.value).startswith(f"{src}: sweep file too large (1 MB)")
    assert "the limit is 1 MB (1000000 bytes), comments included" in str(e.value)
    monkeypatch.undo()
    code, err = cli(tmp_path, capsys, _padded(MAX_SWEEP_BYTES + 1), "big.toml")
    assert code == 2 and "sweep file too large" in err


def test_sweep_text_over_the_limit_is_refused():
    assert parse_sweep(_padded(MAX_SWEEP_BYTES)).name == "paper-mc2e"
    assert "sweep file too large" in refused(_padded(MAX_SWEEP_BYTES + 1))
    # the limit is in bytes: 2-byte characters count twice
    multi = BASE + "# " + "é" * ((MAX_SWEEP_BYTES - len(BASE)) // 2) + "\n"
    assert len(multi) <= MAX_SWEEP_BYTES < len(multi.encode())
    assert "sweep file too large" in refused(multi)


def test_a_stream_without_a_size_is_read_only_to_the_limit():
    with pytest.raises(ConfigError) as e:
        load_sweep("/dev/zero")
    assert str(e.value) == ("/dev/zero: sweep file too large (more than 1000000 bytes read); the limit is 1 MB (1000000 bytes), "
                            "comments included")


def test_a_directory_is_named(tmp_path):
    with pytest.raises(ConfigError, match="is a directory, not a sweep file"):
        load_sweep(tmp_path)


# ----------------------------------------------------------------- encoding
def test_utf8_byte_order_mark_is_accepted(tmp_path, capsys):
    src = tmp_path / "bom.toml"
    src.write_bytes(b"\xef\xbb\xbf" + BASE.encode())
    cfg = load_sweep(src)
    plain = parse_sweep(BASE, str(src))
    assert cfg.text == plain.text and cfg.identity == plain.identity and cfg.name == "paper-mc2e"
    assert parse_sweep("\ufeff" + BASE).text == BASE  # the Python API's text too


def test_utf16_and_other_encodings_are_named(tmp_path):
    src = tmp_path / "u16.toml"
    src.write_bytes(BASE.encode("utf-16"))
    with pytest.raises(ConfigError, match="is UTF-16 .* save it as UTF-8"):
        load_sweep(src)
    src.write_bytes(b"schema = 1\nname = \"caf\xe9\"\n")
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xe9 on line 2\); save it as UTF-8"):
        load_sweep(src)


def test_toml_the_parser_cannot_read_is_one_line():
    assert "malformed TOML: arrays or tables nested too deeply" in refused(
        BASE + "x = " + "[" * 5000 + "]" * 5000 + "\n")
    assert "malformed TOML: an integer literal too long to read" in refused(
        BASE.replace("d4 = [0.08]", "d4 = [1" + "0" * 5000 + "]"))


# ----------------------------------------------------------------- free text
def test_name_length_limit():
    assert MAX_TEXT_LENGTH == 200
    assert parse_sweep(BASE.replace('"paper-mc2e"', '"' + "n" * 200 + '"')).name == "n" * 200
    assert refused(BASE.replace('"paper-mc2e"', '"' + "n" * 201 + '"')) == "name: too long: 201 characters, at most 200"


def test_name_is_one_line():
    assert parse_sweep(BASE.replace('"paper-mc2e"', '"MC²E — paper (θ3 = 0)"')).name == "MC²E — paper (θ3 = 0)"
    assert refused(BASE.replace('"paper-mc2e"', '"a\\nb"')).startswith("name: control character '\\n' at position 1")
    assert refused(BASE.replace('"paper-mc2e"', '"a\\u0000"')).startswith("name: control character")


def test_default_name_is_the_file_stem_capped():
    text = BASE.replace('name = "paper-mc2e"\n', "")
    assert parse_sweep(text, "/x/" + "s" * 250 + ".toml").name == "s" * 200


def test_dh_joint_names_are_free_text():
    ok = SERIAL.replace('a = 0.3 }', f'a = 0.3, name = "{"j" * 200}" }}').replace("q1 = [0.1]", f"{'j' * 200} = [0.1]")
    assert parse_sweep(ok).robot.joint_names[0] == "j" * 200
    bad = SERIAL.replace('a = 0.3 }', f'a = 0.3, name = "{"j" * 201}" }}')
    assert refused(bad) == "robot.dh[0].name: too long: 201 characters, at most 200"


def test_echoed_keys_and_values_are_shortened():
    msg = refused("k" * 100_000 + " = 1\n" + BASE)
    assert msg.endswith("... (100000 characters): unknown key")
    msg = refused(BASE.replace('kind = "force"', 'kind = "' + "f" * 100_000 + '"'))
    assert msg.startswith("controller.kind: unknown value 'ffff") and "(100000 characters)" in msg


# ----------------------------------------------------------------- duplicate axis values
AXES = {  # axis -> (key as written in BASE's line, its key path)
    "theta1": "axes.theta1", "d4": "axes.d4", "kp": "axes.kp", "ki": "axes.ki", "b": "axes.b",
    "contact": "axes.contact", "stiffness": "axes.stiffness", "omega": "frequency.omega",
}


@pytest.mark.parametrize("axis", sorted(AXES))
def test_duplicate_list_value_is_refused(axis):
    path = AXES[axis]
    assert refused(shrink(BASE, **{axis: "[3.0, 1.0, 3.0]" if axis != "omega" else "[1.0, 3.0, 3.0]"})).startswith(
        f"{path}[2]: duplicate value 3.0 (already at [")


@pytest.mark.parametrize("axis", sorted(AXES))
def test_distinct_neighbours_are_accepted(axis):
    nxt = repr(float(np.nextafter(3.0, 4.0)))
    cfg = parse_sweep(shrink(BASE, **{axis: f"[1.0, 3.0, {nxt}]"}))
    vals = dict(cfg.joint_axes + cfg.gains + (("contact", cfg.contact), ("stiffness", cfg.stiffness),
                                             ("omega", cfg.omega)))[axis]
    assert len(np.unique(vals)) == 3


@pytest.mark.parametrize("axis", sorted(AXES))
def test_range_with_start_equal_stop_is_refused(axis):
    path = AXES[axis]
    assert refused(shrink(BASE, **{axis: "{ start = 2.0, stop = 2.0, num = 3 }"})) == (
        f"{path}: duplicate value 2.0: start == stop with num = 3 (use num = 1)")
    one = parse_sweep(shrink(BASE, **{axis: "{ start = 2.0, stop = 2.0, num = 1 }"}))
    assert one is not None


def test_signed_zero_is_a_duplicate():
    assert refused(shrink(BASE, theta1="[0.0, -0.0]")) == "axes.theta1[1]: duplicate value -0.0 (already at [0])"


def test_collapsed_log_range_is_refused():
    narrow = '{ start = 1.0, stop = 1.0000000000000004, num = 5, spacing = "log" }'
    assert refused(shrink(BASE, omega=narrow)) == (
        "frequency.omega: duplicate value 1.0 (start = 1.0, stop = 1.0000000000000004: too close for num = 5)")
    assert refused(shrink(BASE, stiffness=narrow)).startswith("axes.stiffness: duplicate value")
    ok = '{ start = 1.0, stop = 1.0000000000000004, num = 3, spacing = "log" }'
    assert len(parse_sweep(shrink(BASE, stiffness=ok)).stiffness) == 3
    assert refused(shrink(BASE, theta1="{ start = 0.0, stop = 1e-323, num = 4 }")).startswith(
        "axes.theta1: duplicate value")


# ----------------------------------------------------------------- axis sizes
def test_axis_limit_is_ten_million():
    assert MAX_AXIS_POINTS == 10**6


@pytest.mark.parametrize("num", [10**6 + 1, 10**12, 10**400])
def test_absurd_num_is_refused_before_any_allocation(num, monkeypatch):
    def no(*a, **k):
        pytest.fail("allocated")
    monkeypatch.setattr(config.np, "linspace", no)
    monkeypatch.setattr(config.np, "logspace", no)
    msg = refused(shrink(BASE, theta1=f"{{ start = -0.6, stop = 0.6, num = {num} }}"))
    assert msg.startswith("axes.theta1.num: ") and msg.endswith("values, over the limit of 1000000 per axis")
    msg = refused(shrink(BASE, omega=f'{{ start = 1e-3, stop = 1e4, num = {num}, spacing = "log" }}'))
    assert msg.startswith("frequency.omega.num: ")


def test_num_at_the_limit_is_accepted(monkeypatch):
    monkeypatch.setattr(config, "MAX_AXIS_POINTS", 64)  # the real one (10**6) would cost a second here
    assert len(dict(parse_sweep(shrink(BASE, theta1="{ start = -0.6, stop = 0.6, num = 64 }")).joint_axes)["theta1"]) == 64
    assert refused(shrink(BASE, theta1="{ start = -0.6, stop = 0.6, num = 65 }")) == (
        "axes.theta1.num: 65 values, over the limit of 64 per axis")
    assert len(parse_sweep(shrink(BASE, kp=str(list(range(1, 65))))).gains[0][1]) == 64
    assert refused(shrink(BASE, kp=str(list(range(1, 66))))) == "axes.kp: 65 values, over the limit of 64 per axis"


def test_absurd_num_from_the_command_line(tmp_path, capsys):
    code, err = cli(tmp_path, capsys, shrink(BASE, theta1="{ start = -0.6, stop = 0.6, num = 1000000000000 }"))
    assert code == 2 and err == "axes.theta1.num: 1000000000000 values, over the limit of 1000000 per axis"


# ----------------------------------------------------------------- physical ranges
def test_limits_table():
    assert {q: lim for q, (lim, _) in QUANTITY_LIMITS.items()} == {
        "length": 1e6, "joint": 1e6, "angle": 1e6, "mass": 1e6, "inertia": 1e6, "gain": 1e12,
        "stiffness": 1e12, "damping": 1e12, "frequency": 1e12, "ratio": 1e12, "other": 1e12}
    assert MIN_POSITIVE == 1e-12


@pytest.mark.parametrize("path, quantity", [
    ("axes.theta1[3]", "joint"), ("axes.d4.start", "joint"), ("axes.q1.stop", "joint"), ("robot.frozen.theta3", "joint"),
    ("axes.kp[0]", "gain"), ("axes.ki.start", "gain"), ("axes.b[2]", "gain"),
    ("axes.contact[1]", "length"), ("axes.stiffness.stop", "stiffness"), ("frequency.omega[0]", "frequency"),
    ("frequency.omega.start", "frequency"), ("environment.rotational_stiffness", "stiffness"),
    ("environment.damping", "damping"), ("environment.rotational_damping", "damping"),
    ("expression.point.distance_from_tip", "length"), ("robot.instrument_length", "length"),
    ("robot.sensor_offset", "length"), ("robot.dh[2].a", "length"), ("robot.dh[0].d", "length"),
    ("robot.dh[1].alpha", "angle"), ("robot.dh[1].theta", "angle"), ("robot.tool.translation[2]", "length"),
    ("robot.tool.rpy[0]", "angle"), ("robot.inertia.carriage_offset", "length"),
    ("robot.inertia.links[1].com[0]", "length"), ("robot.inertia.links[1].mass", "mass"),
    ("robot.inertia.carriage_mass", "mass"), ("robot.inertia.instrument_mass", "mass"),
    ("robot.inertia.links[0].inertia[1][2]", "inertia"), ("robot.inertia.constant[0][0]", "inertia"),
    ("robot.inertia.rotor[3]", "inertia"), ("robot.inertia.carriage_inertia[0]", "inertia"),
    ("robot.inertia.instrument_spin_inertia", "inertia"), ("robot.inertia.value", "inertia"),
    ("robot.inertia.armature.joint_1", "inertia"), ("controller.damper[5]", "damping"),
    ("controller.damper_reduced", "damping"), ("controller.a", "ratio"), ("controller.A[0][1]", "ratio"),
    ("run.something", "other"),
])
def test_every_key_has_its_quantity(path, quantity):
    assert quantity_of(path) == quantity


def _serial(**kw):
    """SERIAL with body links instead of the constant inertia, then edits."""
    text = SERIAL.replace("constant = [[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]", "links = [" + ", ".join(
        "{ mass = 1.0, com = [0.0, 0.0, 0.0], inertia = [[0.01, 0, 0], [0, 0.01, 0], [0, 0, 0.01]] }"
        for _ in range(3)) + "]")
    for old, new in kw.items():
        assert old in text
        text = text.replace(old, new, 1)
    return text


# (edit of a valid text putting a value in, key path, largest accepted |value|, the sign rule:
# "any" (-hi accepted), "nonneg" (0 accepted, < 0 refused), "pos" (MIN_POSITIVE accepted, below it
# refused) or "" (the lower side is another rule's: ordering, SPD))
RANGES = [
    (lambda v: shrink(BASE, theta1=f"[{v}]"), "axes.theta1[0]", 1e6, "any"),
    (lambda v: shrink(BASE, d4=f"[{v}]"), "axes.d4[0]", 1e6, "any"),
    (lambda v: shrink(BASE, theta1=f"{{ start = 0.0, stop = {v}, num = 3 }}"), "axes.theta1.stop", 1e6, "any"),
    (lambda v: shrink(BASE, contact=f"[0.0, {v}]"), "axes.contact[1]", 1e6, "any"),
    (lambda v: shrink(BASE, kp=f"[{v}]"), "axes.kp[0]", 1e12, "pos"),
    (lambda v: shrink(BASE, ki=f"{{ start = {v}, stop = {v}, num = 1 }}"), "axes.ki.start", 1e12, "pos"),
    (lambda v: shrink(BASE, b=f"[{v}]"), "axes.b[0]", 1e12, "pos"),
    (lambda v: shrink(BASE, stiffness=f"[{v}]"), "axes.stiffness[0]", 1e12, "pos"),
    (lambda v: shrink(BASE, omega=f"[{v}]"), "frequency.omega[0]", 1e12, "pos"),
    (lambda v: shrink(BASE, omega=f'{{ start = 1.0, stop = {v}, num = 3, spacing = "log" }}'), "frequency.omega.stop",
     1e12, ""),
    (lambda v: shrink(BASE, rotational_stiffness=str(v)), "environment.rotational_stiffness", 1e12, "nonneg"),
    (lambda v: shrink(BASE, damping=str(v)), "environment.damping", 1e12, "nonneg"),
    (lambda v: shrink(BASE, frozen=f"{{ theta3 = {v} }}"), "robot.frozen.theta3", 1e6, "any"),
    (lambda v: shrink(BASE, instrument_length=str(v)), "robot.instrument_length", 1e6, "pos"),
    (lambda v: shrink(BASE, point=f"{{ distance_from_tip = {v} }}"), "expression.point.distance_from_tip", 1e6, "any"),
    (lambda v: BASE.replace("[expression]", f"[robot.inertia]\ncarriage_mass = {v}\n\n[expression]"),
     "robot.inertia.carriage_mass", 1e6, "pos"),
    (lambda v: BASE.replace("[expression]", f"[robot.inertia]\nrotor = [0.9, 0.9, {v}, 2.5]\n\n[expression]"),
     "robot.inertia.rotor[2]", 1e6, "pos"),
    (lambda v: BASE.replace("[expression]", f"[robot.inertia]\nconstant = [[{v}, 0, 0], [0, 1.0, 0], [0, 0, 3.0]]"
                            "\n\n[expression]"), "robot.inertia.constant[0][0]", 1e6, ""),
    (lambda v: BASE.replace('kind = "force"', f'kind = "damping_force"\ndamper = {v}'), "controller.damper", 1e12, "pos"),
    (lambda v: BASE.replace('kind = "force"', f'kind = "damping_velocity"\na = {v}'), "controller.a", 1e12, "pos"),
    (lambda v: _serial(**{"a = 0.3": f"a = {v}"}), "robot.dh[0].a", 1e6, "any"),
    (lambda v: _serial(**{"alpha = 0.0": f"alpha = {v}"}), "robot.dh[2].alpha", 1e6, "any"),
    (lambda v: _serial(**{"translation = [0.0, 0.0, 0.05]": f"translation = [0.0, 0.0, {v}]"}),
     "robot.tool.translation[2]", 1e6, "any"),
    (lambda v: _serial(**{"mass = 1.0": f"mass = {v}"}), "robot.inertia.links[0].mass", 1e6, "pos"),
    (lambda v: _serial(**{"com = [0.0, 0.0, 0.0]": f"com = [{v}, 0.0, 0.0]"}), "robot.inertia.links[0].com[0]",
     1e6, "any"),
]


@pytest.mark.parametrize("edit, path, hi, sign", RANGES, ids=[r[1] for r in RANGES])
def test_range_edges(edit, path, hi, sign):
    quantity = quantity_of(path)
    assert QUANTITY_LIMITS[quantity][0] == hi
    parse_sweep(edit(repr(hi)))  # just inside
    over = hi * (1 + 1e-9)  # just outside
    msg = refused(edit(repr(over)))
    assert msg.startswith(f"{path}: out of range: |value| must be <= ") and f"({quantity}), got " in msg, msg
    if sign == "any":
        parse_sweep(edit(repr(-hi)))
        assert refused(edit(repr(-over))).startswith(f"{path}: out of range")
    elif sign == "nonneg":
        parse_sweep(edit("0.0"))
        assert refused(edit("-1e-300")) == f"{path}: must be >= 0"
    elif sign == "pos":
        parse_sweep(edit(repr(MIN_POSITIVE)))
        msg = refused(edit(repr(MIN_POSITIVE * (1 - 1e-9))))
        assert msg.startswith(f"{path}: out of range: must be >= 1e-12") and f"({quantity})" in msg, msg
        assert refused(edit("0.0")) == f"{path}: must be > 0"
    for bad in ("inf", "-inf", "nan"):
        assert refused(edit(bad)) == f"{path}: must be finite (NaN/inf given)"
    assert refused(edit("1" + "0" * 400)).startswith(f"{path}: out of range: |value| must be <= ")


def test_spd_matrix_eigenvalue_floor():
    base = BASE.replace("[expression]", "[robot.inertia]\nconstant = [[@, 0, 0], [0, 1.0, 0], [0, 0, 3.0]]\n\n[expression]")
    assert parse_sweep(base.replace("@", "1e-12")).robot.inertia_constant[0, 0] == 1e-12
    assert refused(base.replace("@", "1e-13")) == (
        "robot.inertia.constant: out of range: smallest eigenvalue 1e-13, must be >= 1e-12")
    assert refused(base.replace("@", "0.0")) == "robot.inertia.constant: must be positive definite"


def test_range_message_names_the_unit():
    assert refused(shrink(BASE, stiffness="[2e12]")) == (
        "axes.stiffness[0]: out of range: |value| must be <= 1e12 N/m or N·m/rad (stiffness), got 2e12")
    assert refused(shrink(BASE, contact="[0.0, 1e300]")) == (
        "axes.contact[1]: out of range: |value| must be <= 1e6 m (length), got 1e300")
    assert refused(shrink(BASE, omega="[1e-13, 1.0]")) == (
        "frequency.omega[0]: out of range: must be >= 1e-12 rad/s (frequency), got 1e-13")


@pytest.mark.parametrize("text, first", [
    (shrink(BASE, d4="[1e300]"), "axes.d4[0]: out of range: |value| must be <= 1e6 rad or m (joint), got 1e300"),
    (shrink(BASE, stiffness="[1e300]"), "axes.stiffness[0]: out of range"),
    (shrink(BASE, omega="[0.0, 1.0]"), "frequency.omega[0]: must be > 0"),
    (shrink(BASE, theta1="[0.0, 0.0]"), "axes.theta1[1]: duplicate value 0.0 (already at [0])"),
    ('name = "' + "n" * 300 + '"\n' + BASE.replace('name = "paper-mc2e"\n', ""), "name: too long: 300 characters"),
])
def test_refused_from_the_command_line(tmp_path, capsys, text, first):
    code, err = cli(tmp_path, capsys, text)
    assert code == 2 and err.startswith(first), err


def test_keys_number_limits_apply_to_any_caller():
    assert keys.number(1e12, "something.new") == 1e12
    with pytest.raises(ConfigError, match=r"^something\.new: out of range"):
        keys.number(1.1e12, "something.new")

"""Sweep-file validation (SPEC §7): every error names its key path."""

import numpy as np
import pytest

from kdm_sweep.io.config import (IDENTITY_LABEL, ConfigError, all_selections, axis_values, parse_sweep,
                              selection_label, selection_matrix)

from helpers import ONE_DOF, PAPER, shrink


def err(text):
    with pytest.raises(ConfigError) as e:
        parse_sweep(text)
    return str(e.value)


def test_paper_sweep_parses():
    cfg = parse_sweep(PAPER)
    assert cfg.robot.active == ("theta1", "theta2", "d4")
    assert cfg.selections == ("fx,fy,fz", IDENTITY_LABEL)
    assert [j for j, _ in cfg.joint_axes] == ["theta1", "theta2", "d4"]
    np.testing.assert_allclose(cfg.joint_axes[0][1], np.linspace(-0.6, 0.6, 33))
    np.testing.assert_allclose(cfg.omega, np.logspace(-3, 4, 256))
    assert cfg.contact.shape == (36,) and cfg.has_closed_loop and cfg.has_passivity


def test_all_selections_counts():
    for n in range(1, 6):
        from math import comb
        labels = all_selections(n)
        assert len(labels) == comb(6, n) + 1 and labels[-1] == IDENTITY_LABEL
        assert len(set(labels)) == len(labels)
    assert selection_label(["fz", "fx"]) == "fx,fz"
    np.testing.assert_array_equal(np.diag(selection_matrix("fx,mz")), [1, 0, 0, 0, 0, 1])


def test_axis_forms():
    np.testing.assert_allclose(axis_values([1, 2.5], "a"), [1, 2.5])
    np.testing.assert_allclose(axis_values({"start": 1, "stop": 100, "num": 3, "spacing": "log"}, "a"), [1, 10, 100])
    np.testing.assert_allclose(axis_values({"start": 2.0, "stop": 2.0, "num": 1}, "a"), [2.0])
    np.testing.assert_allclose(axis_values([3.0, 1.0, 2.0], "a"), [3.0, 1.0, 2.0])  # order kept


@pytest.mark.parametrize("spec, expected", [
    ([1.0, 2.0, 1.0], "axes.x[2]: duplicate value 1.0 (already at [0])"),
    ({"start": 1.0, "stop": 1.0, "num": 2}, "axes.x: duplicate value 1.0: start == stop with num = 2"),
    ({"start": 0.0, "stop": 1.0, "num": 10**8}, "axes.x.num: 100000000 values, over the limit of 1000000 per axis"),
    ({"start": 0.0, "stop": 2e6, "num": 3}, "axes.x.stop: out of range: |value| must be <= 1e6 rad or m (joint)"),
])
def test_axis_limits(spec, expected):
    with pytest.raises(ConfigError) as e:
        axis_values(spec, "axes.x")
    assert str(e.value).startswith(expected)


@pytest.mark.parametrize("repl, expected", [
    ({"ki": "[1.0, 2.0, -1.0]"}, "axes.ki[2]: must be > 0"),
    ({"kp": "[]"}, "axes.kp: empty axis"),
    ({"b": '["fifty"]'}, "axes.b[0]: must be a number"),
    ({"d4": "[nan]"}, "axes.d4[0]: must be finite"),
    ({"stiffness": "[inf]"}, "axes.stiffness[0]: must be finite"),
    ({"theta1": "{ start = -0.6, stop = 0.6, num = 0 }"}, "axes.theta1.num: empty axis"),
    ({"model": '"mc3e"'}, "robot.model: unknown value 'mc3e' (did you mean 'mc2e'?)"),
    ({"kind": '"forse"'}, "controller.kind: unknown value 'forse' (did you mean 'force'?)"),
    ({"schema": "7"}, "schema: version 7 is from the future"),
    ({"joints": '["theta1", "theta9", "d4"]'}, "robot.joints[1]: unknown value 'theta9'"),
    ({"components": '[["fx", "fy", "fq"]]'}, "selection.components[0][2]: unknown value 'fq'"),
    ({"components": '[["fx", "fy"]]'}, "selection.components[0]: must select n = 3 components"),
    ({"point": '"elbow"'}, "expression.point: unknown value 'elbow'"),
])
def test_bad_values_name_the_key(repl, expected):
    assert expected in err(shrink(PAPER, **repl))


def test_unknown_key_did_you_mean():
    msg = err(PAPER.replace("rotational_stiffness", "rotational_stifness"))
    assert msg.startswith("environment.rotational_stifness: unknown key (did you mean 'rotational_stiffness'?)")


def test_malformed_toml():
    assert "malformed TOML" in err(PAPER + "\n[axes\n")


def test_missing_joint_axis_and_pairs():
    assert "axes.d4: missing" in err(PAPER.replace("d4 = [0.08]\n", ""))
    assert "axes.stiffness: contact and stiffness go together" in err("\n".join(l for l in PAPER.splitlines() if not l.startswith("stiffness =")))


def test_inertia_constant_must_be_spd():
    base = PAPER.replace("[expression]", "[robot.inertia]\nconstant = @\n\n[expression]")
    assert "robot.inertia.constant: must be positive definite" in err(
        base.replace("@", "[[1.0,0,0],[0,-1.0,0],[0,0,3.0]]"))
    assert "robot.inertia.constant: must be symmetric" in err(base.replace("@", "[[1.0,0.5,0],[0,1.0,0],[0,0,3.0]]"))
    assert "robot.inertia.constant: must be a 3x3 matrix" in err(base.replace("@", "[[1.0,0],[0,1.0]]"))
    cfg = parse_sweep(base.replace("@", "[[1.0,0,0],[0,1.0,0],[0,0,3.0]]"))
    np.testing.assert_array_equal(cfg.robot.inertia_constant, np.diag([1.0, 1.0, 3.0]))


def test_one_dof_defaults():
    cfg = parse_sweep(ONE_DOF)
    assert cfg.robot.active == ("theta",) and len(cfg.selections) == 7
    assert cfg.robot.sensor_offset == 0.3


def test_serial_robot_parses():
    text = """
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
    cfg = parse_sweep(text)
    assert cfg.robot.joint_names == ("q1", "q2", "q3") and cfg.n == 3
    assert "robot.dh[0].type: unknown value 'rev'" in err(text.replace('type = "revolute", a = 0.3', 'type = "rev"'))

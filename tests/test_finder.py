"""The passive-selection finder (kdm_sweep.finder) against independent oracles.

Oracles: the MC2E Jacobian in closed form (NumPy, from SPEC §2 by hand), a
brute-force loop over every selection and grid point evaluating ``S J − J`` and the
ranks with ``np.linalg``, and the geometry of the one_dof / one-link serial pivot.
"""

import itertools
import math

import jax.numpy as jnp
import numpy as np
import pytest

from kdm_sweep.apps import finder
from kdm_sweep.io.config import parse_sweep
from kdm_sweep.robots import MC2E, DHRow, OneDof, Serial

from helpers import COMPONENTS, MC2E_JOINTS as N4, ONE_DOF, mc2e_J, shrink, small_paper


# --------------------------------------------------------------------------- oracles
# the MC2E Jacobian in closed form is helpers.mc2e_J (at the fulcrum, δ = d4, only ḋ4 u is left)
def mc2e_grid(active, axes, frozen=None):
    """Grid rows (active joints) and the full (θ1, θ2, θ3, d4) per row."""
    Q = np.array(list(itertools.product(*[axes[a] for a in active])), dtype=float)
    full = np.zeros((len(Q), 4))
    for name, v in (frozen or {}).items():
        full[:, N4.index(name)] = v
    for k, a in enumerate(active):
        full[:, N4.index(a)] = Q[:, k]
    return Q, full


def brute_force(Js, n, tol=1e-12, rank_tol=1e-9):
    """{label: (worst residual, assumption 1 everywhere)} for every S ≠ I, one grid point at a time."""
    out = {}
    for keep in itertools.combinations(range(6), n):
        label = ",".join(COMPONENTS[i] for i in keep)
        S = np.diag([1.0 if i in keep else 0.0 for i in range(6)])
        worst, a1 = 0.0, True
        for J in Js:
            worst = max(worst, np.max(np.abs(S @ J - J)) / np.max(np.abs(J)))
        if worst <= tol:  # ranks only matter where C1 holds
            for J in Js:
                for A in (J, S @ J):
                    s = np.linalg.svd(A, compute_uv=False)
                    a1 &= bool(s[-1] > rank_tol * s[0])
        out[label] = (worst, a1)
    return out


def check_against_brute_force(robot, Q, full, points, tol=1e-12):
    found, near = finder.scan_selections(robot, Q, points)
    n = robot.n
    expected = set()
    by_pf = {(r["point_spec"], r["frame"]): r for r in near}
    for p in points:
        for f in ("base", "tool"):
            Js = [mc2e_J(qf, p, f, robot.active) for qf in full]
            bf = brute_force(Js, n)
            expected |= {(p, f, lab) for lab, (w, a1) in bf.items() if w <= tol and a1}
            best = min(w for w, _ in bf.values())
            np.testing.assert_allclose(by_pf[(p, f)]["worst_residual"], best, rtol=1e-9, atol=1e-14)
            assert by_pf[(p, f)]["c1_holds"] == (best <= tol)
    got = {(r["point_spec"], r["frame"], r["selection"]) for r in found}
    assert got == expected
    return found, near


ROBOT4 = MC2E(active=N4)  # one object: the finder compiles its kernel once per robot object
AXES4 = {"theta1": np.linspace(-0.6, 0.6, 3), "theta2": np.linspace(-0.6, 0.6, 3),
         "theta3": np.linspace(-math.pi, math.pi, 4), "d4": np.linspace(0.03, 0.12, 3)}


# --------------------------------------------------------------------------- mc2e
def test_mc2e_n4_fulcrum_tool_is_the_only_passive_place():
    robot = ROBOT4
    Q, full = mc2e_grid(N4, AXES4)
    points = finder.candidate_points(robot)
    found, near = check_against_brute_force(robot, Q, full, points)
    # closed form: at the fulcrum the material point moves with ḋ4 u, u = tool z
    assert [(r["point"], r["frame"], r["selection"]) for r in found] == [("fulcrum", "tool", "fz,mx,my,mz")]
    assert found[0]["worst_residual"] <= 1e-14 and found[0]["assumption1_everywhere"]
    assert not [r for r in found if r["point"] == "tip" and r["frame"] == "base"]
    tip_base = next(r for r in near if r["point"] == "tip" and r["frame"] == "base")
    assert tip_base["worst_residual"] > 1e-2 and not tip_base["c1_holds"]
    assert len(near) == 2 * len(points)


def test_finder_jacobians_match_closed_form_and_robot_jacobian():
    robot = ROBOT4
    Q, full = mc2e_grid(N4, AXES4)
    points = ["tip", "fulcrum", 0.1, 0.3]
    Js = finder.jacobians(robot, Q, points)
    for (p, f), J in Js.items():
        ref = np.stack([mc2e_J(qf, p, f, N4) for qf in full])
        np.testing.assert_allclose(J, ref, atol=1e-14)
    k = 17  # and the robot's own jacobian (what the sweep uses), at one grid point
    for p, f in (("fulcrum", "tool"), (0.1, "base")):
        np.testing.assert_allclose(Js[(p, f)][k], np.asarray(robot.jacobian(jnp.asarray(Q[k]), p, f)), atol=1e-15)


@pytest.mark.parametrize("theta2", [np.linspace(-0.6, 0.6, 4), np.array([0.0])], ids=["theta2-swept", "theta2-0"])
def test_mc2e_n3_theta3_frozen_matches_brute_force(theta2):
    active = ("theta1", "theta2", "d4")
    robot = MC2E(active=active, frozen=(("theta3", 0.0),))
    axes = {"theta1": np.linspace(-0.6, 0.6, 4), "theta2": theta2, "d4": np.linspace(0.03, 0.12, 3)}
    Q, full = mc2e_grid(active, axes, {"theta3": 0.0})
    points = ["tip", "fulcrum", 0.05, 0.1, 0.2, 0.35]
    found, _ = check_against_brute_force(robot, Q, full, points)
    got = {(r["point"], r["frame"], r["selection"]) for r in found}
    if len(theta2) > 1:  # fx, fy free at the fulcrum (tool), but ω_tool has 3 nonzero rows
        assert got == set()
    else:  # θ2 = 0: ω_tool = (θ̇1, −θ̇2, 0), so mz is free too
        assert got == {("fulcrum", "tool", "fz,mx,my")}


def test_assumption1_failure_is_filtered_or_flagged():
    # d4 = 0: the tip is the fulcrum, v = 0, so mx,my,mz meets C1; θ2 = π/2 is gimbal lock
    robot = MC2E(active=("theta1", "theta2", "theta3"), frozen=(("d4", 0.0),))
    Q = np.array(list(itertools.product([-0.3, 0.3], [0.0, math.pi / 2], [0.0])))
    assert finder.find_selections(robot, Q, ["tip"], ("base",)) == []
    rows = finder.find_selections(robot, Q, ["tip"], ("base",), require_assumption1=False)
    assert [(r["selection"], r["assumption1_everywhere"]) for r in rows] == [("mx,my,mz", False)]
    Q[Q[:, 1] > 0, 1] = 0.4  # away from the gimbal lock
    rows = finder.find_selections(robot, Q, ["tip"], ("base",))
    assert [(r["selection"], r["assumption1_everywhere"]) for r in rows] == [("mx,my,mz", True)]


def test_candidate_points_mc2e():
    pts = finder.candidate_points(MC2E(active=N4, instrument_length=0.4), n_line=5)
    assert pts[:2] == ["tip", "fulcrum"]
    np.testing.assert_allclose(pts[2:], [0.1, 0.2, 0.3, 0.4])
    assert pts[-1] == 0.4 and 0.0 not in pts


# --------------------------------------------------------------------------- one_dof, serial
def test_one_dof_pivot_admits_mz_sensor_nothing():
    robot = OneDof(active=("theta",), sensor_offset=0.3)
    Q = np.linspace(-1.0, 1.0, 5)[:, None]
    points = finder.candidate_points(robot)
    found, near = finder.scan_selections(robot, Q, points)
    assert {(r["frame"], r["selection"]) for r in found} == {("base", "mz"), ("tool", "mz")}
    for r in found:  # the found point is the pivot O, whatever the sign convention of the line
        assert "pivot" in r["point"]
        for th in (-0.7, 0.4):
            assert np.max(np.abs(np.asarray(robot.expression_point(jnp.asarray([th]), r["point_spec"])))) < 1e-15
    assert not [r for r in found if r["point"] == "tip"]
    for f in ("base", "tool"):  # at O_s the best (mz) leaves |v| = l_s against |ω| = 1
        r = next(r for r in near if r["point"] == "tip" and r["frame"] == f)
        assert (r["selection"], r["c1_holds"]) == ("mz", False)
        np.testing.assert_allclose(r["worst_residual"], 0.3, rtol=1e-12)


def test_serial_one_link_pivot_frames():
    # tool z along the link: the joint axis lies a = 0.3 behind the tip (δ = +a towards the base)
    robot = Serial(active=("q1",), rows=(DHRow("revolute", a=0.3),), tool_rpy=(0.0, math.pi / 2, 0.0),
                   inertia_constant=np.eye(1))
    pts = finder.candidate_points(robot)
    assert pts[0] == "tip" and min(pts[1:]) == -0.3 and max(pts[1:]) == 0.3
    found = finder.find_selections(robot, np.linspace(-1.0, 1.0, 4)[:, None], pts)
    # ω = e_z in base axes = −x of the tool (Ry(π/2) turns the tool x onto −z0)
    got = {(r["point_spec"], r["frame"], r["selection"]) for r in found}
    assert got == {(0.3, "base", "mz"), (0.3, "tool", "mx")}


# --------------------------------------------------------------------------- sweep files, text
def test_find_selections_for_config_uses_the_sweep_grid_and_point():
    text = shrink(ONE_DOF, theta="{ start = -1.0, stop = 1.0, num = 5 }", point="{ distance_from_tip = 0.1 }")
    cfg = parse_sweep(text)
    assert 0.1 in finder.config_points(cfg)
    assert finder.config_grid(cfg).shape == (5, 1)
    found, near = finder.scan_selections_for_config(cfg)
    assert {(r["frame"], r["selection"]) for r in found} == {("base", "mz"), ("tool", "mz")}
    assert any(r["point_spec"] == 0.1 for r in near)
    assert finder.find_selections_for_config(cfg) == found


def test_format_table():
    rows = [{"point": "fulcrum", "frame": "tool", "selection": "fz,mx,my,mz", "worst_residual": 2.1e-16},
            {"point": "0.100 m from tip", "frame": "base", "selection": "mz", "worst_residual": 0.25}]
    lines = finder.format_table(rows).splitlines()
    assert lines[0].split() == ["point", "frame", "selection", "worst", "‖SJ", "−", "J‖", "(relative)"]
    assert len(lines) == 4 and set(lines[1]) <= {"-", " "}
    col = lines[0].index("frame")
    assert [ln[col:col + 4] for ln in lines[2:]] == ["tool", "base"]
    assert "2.10e-16" in lines[2] and "2.50e-01" in lines[3]
    assert finder.format_table([]).splitlines()[-1] == "(none)"


def test_distinct_near_misses_are_listed_once():
    """The atlas lists each distinct nearest miss once: the paper sweep's 18 near misses
    (9 points x 2 frames) are fz,mx,my with residual sin 0.6, limited by fx in base axes
    and by mz in tool axes: two rows."""
    from kdm_sweep.apps.extras import finder_table

    cfg = parse_sweep(small_paper(theta1="[-0.6, 0.6]", theta2="[-0.6, 0.6]"))
    _, near = finder.scan_selections_for_config(cfg)
    rows = finder.distinct(near)
    assert len(rows) < len(near)
    keys = [(r["selection"], round(r["worst_residual"], 12), r["limiting"]) for r in rows]
    assert len(set(keys)) == len(keys) == 2
    assert {(r["frame"], r["limiting"]) for r in rows} == {("base", "fx"), ("tool", "mz")}
    assert sum(len(r["point"].split(", ")) * len(r["frame"].split(", ")) for r in rows) >= len(near)
    _, v = finder_table(cfg)
    got = sorted(zip(v["finder_selection"].data, v["finder_residual"].data, v["finder_frame"].data))
    assert len(got) == len(set(got)) == len(rows)
    worst = [r for r in rows if abs(r["worst_residual"] - np.sin(0.6)) < 1e-12]
    assert len(worst) == 2 and all(len(r["point"].split(", ")) == 9 for r in worst)

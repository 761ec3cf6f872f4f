"""The grid-free Property 1 test and the refined index (kdm_sweep/physics/exact_passivity.py).

Oracles: each kind's own admittance (for its realisation), NumPy ``eigvalsh`` of
``H(ω)`` on dense grids and a Brent root of ``λ_min(H(ω))`` (for the zeros and the
index), the closed-form threshold of Prop. 5 for (50) with scalar gains (both sides),
and python-control's ``ispassive`` (an LMI, per system) on a sample of every kind.
"""

import subprocess
import sys

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import kdm_sweep
from kdm_sweep import controllers
from kdm_sweep.controllers.base import Point
from kdm_sweep.physics import exact_passivity as ex

from helpers import ROOT, mc2e_J, sel, shrink

M3 = np.diag([1.0, 1.0, 3.0])
LABELS = ("fx,fy,fz,mx,my,mz", "fx,fy,fz", "fx,fy,mz", "fy,mx,my")
_exact_fast_z = jax.jit(lambda ctrl, p, om, g, z: ctrl.passivity_exact(p, om, g, z))
_exact_ref_z = jax.jit(lambda ctrl, p, om, g, z: ctrl.passivity_exact(p, om, g, z, fast=False))
_zeros_in = jax.jit(lambda ctrl, p, om: ctrl.passivity_zeros(p, om))


def _zeros(ctrl, p, om):
    """The breakpoints as the engine computes them: the compiled inputs, then NumPy on the host."""
    return tuple(jnp.asarray(x) for x in ex.breakpoints_host(*_zeros_in(ctrl, p, om)))


def _exact_fast(ctrl, p, om, g):
    return _exact_fast_z(ctrl, p, om, g, _zeros(ctrl, p, om))


def _exact_ref(ctrl, p, om, g):
    return _exact_ref_z(ctrl, p, om, g, _zeros(ctrl, p, om))
_REFINED: dict = {}


def _refined(ctrl, p, omega, fast=True):
    """The grid stage of an exact sweep: the grid verdict and the refined index (5 values)."""
    omega = np.asarray(omega, float)
    key = (omega.tobytes(), fast)
    if key not in _REFINED:
        plan = ex.index_plan(omega)
        _REFINED[key] = jax.jit(lambda c, p_: c.passivity_refined(p_, jnp.asarray(omega), plan, fast=fast))
    out = _REFINED[key](ctrl, p)
    if fast and not bool(out[5]):
        return _refined(ctrl, p, omega, fast=False)
    return tuple(out[:5])


def _exact(ctrl, p, om, g):
    """As the engine does: the exact test only where the grid says passive; the kind's
    certified fast ν, the reference where not verified."""
    if not bool(g[2]):
        return tuple(float(x) for x in ex.skipped_verdict(g))
    out = _exact_fast(ctrl, p, om, g)
    return out[:4] if bool(out[4]) else _exact_ref(ctrl, p, om, g)[:4]


_grid = jax.jit(lambda ctrl, p, om: ctrl.passivity(p, om)[:3])
_real = jax.jit(lambda ctrl, p: ctrl.realisation(p))
_Y = jax.jit(lambda ctrl, p, s: ctrl.admittance(s, p))


def _point(q, kp, ki, b, label="fx,fy,fz,mx,my,mz", M=M3):
    J = mc2e_J((q[0], q[1], 0.0, q[2]), active=("theta1", "theta2", "d4"))  # θ3 = 0
    n = J.shape[1]
    return Point(*(jnp.asarray(x) for x in (J, M, kp * np.eye(n), ki * np.eye(n), b * np.eye(n), sel(label))))


def _nu_np(ctrl, p, w):
    """ν(ω) by NumPy eigvalsh of H = Y + Yᴴ (Y: the kind's admittance)."""
    Y = np.asarray(_Y(ctrl, p, 1j * w))
    lam = np.linalg.eigvalsh(Y + Y.conj().T)
    top = np.abs(lam).max()
    return lam[0] / top if top > 0 else 0.0


def _lam_min_np(ctrl, p, w):
    """λ_min of H on range J (for S = I, H = J(·)Jᵀ has 6 - n zero eigenvalues besides)."""
    Q = np.linalg.qr(np.asarray(p.J))[0]
    Y = np.asarray(_Y(ctrl, p, 1j * w))
    return np.linalg.eigvalsh(Q.T @ (Y + Y.conj().T) @ Q)[0]


def _verdicts(ctrl, p, omega):
    g = _refined(ctrl, p, omega)
    return [float(x) for x in g[:3]], [float(x) for x in _exact(ctrl, p, jnp.asarray(omega), g)]


def _prop5_bound(a, b, kp, M):
    """(50) with scalar gains: passive iff ki <= (1 + a)(b + kp) kp / (a σ_max(M))."""
    return (1 + a) * (b + kp) * kp / (a * np.linalg.norm(M, 2))


Q0 = np.array([0.2, -0.1, 0.08])


# ------------------------------------------------------------------ the realisation of every kind
@pytest.mark.parametrize("kind", sorted(controllers.REGISTRY))
def test_realisation_is_the_admittance(kind):
    ctrl = controllers.lookup(kind).example(3)
    rng = np.random.default_rng(5)
    for label in LABELS:
        p = _point(rng.uniform([-0.5, -0.5, 0.03], [0.5, 0.5, 0.12]), 0.8, 2.0, 30.0, label)
        A, Bm, C = (np.asarray(x) for x in _real(ctrl, p))
        assert A.shape == (6, 6)
        for s in (0.3 + 1.7j, -2.0 + 0.1j, 40j, 1e-3 + 0.0j):
            Y = np.asarray(_Y(ctrl, p, s))
            R = C @ np.linalg.solve(s * np.eye(6) - A, Bm)
            assert np.abs(R - Y).max() <= 1e-11 * np.abs(Y).max(), (label, s)


# ------------------------------------------------------------------ a grid that misses the band
def _band_case(ki=400.0):
    """(47) with (50), a = 0.05, ki above the threshold: H turns indefinite above ~17 rad/s."""
    return controllers.lookup("damping_velocity")(a=0.05), _point(Q0, 0.6, ki, 50.0)


def test_the_zeros_give_the_band_edge():
    ctrl, p = _band_case()
    edge = brentq(lambda lw: _lam_min_np(ctrl, p, 10 ** lw), 0.0, 1.5, xtol=1e-14)  # NumPy: the sign change
    s, rcond = ex.popov_zeros(*(np.asarray(x) for x in _real(ctrl, p)))
    assert float(rcond) > ex.RCOND
    on_axis = s[np.isfinite(s) & (np.abs(s.real) <= 1e-8 * np.abs(s))]
    assert np.min(np.abs(np.abs(on_axis.imag) / 10 ** edge - 1)) < 1e-8


def test_a_coarse_grid_below_the_band_is_fooled_the_exact_test_is_not():
    ctrl, p = _band_case()
    g, e = _verdicts(ctrl, p, np.logspace(-3, np.log10(8.0), 16))
    assert g[2] == 1.0 and e[2] == 0.0 and e[3] == 1.0
    g, e = _verdicts(ctrl, p, np.logspace(-3, 4, 256))  # a grid through the band agrees
    assert g[2] == 0.0 and e[2] == 0.0


@pytest.mark.parametrize("side", [-1, 1])
def test_prop5_threshold_from_both_sides_on_a_grid_that_stops_at_1_rad_s(side):
    """Below the band the grid always says passive; the exact verdict follows the closed form."""
    ctrl = controllers.lookup("damping_velocity")(a=0.05)
    bound = _prop5_bound(0.05, 50.0, 0.6, M3)
    p = _point(Q0, 0.6, bound * (1 + side * 1e-3), 50.0)
    g, e = _verdicts(ctrl, p, np.logspace(-3, 0, 24))
    assert g[2] == 1.0
    assert e[2] == (1.0 if side < 0 else 0.0)
    assert e[3] == 1.0


# ------------------------------------------------------------------ the refined index
def _spd(rng, n, lo, hi):
    Qr = np.linalg.qr(rng.normal(size=(n, n)))[0]
    return Qr @ np.diag(rng.uniform(lo, hi, n)) @ Qr.T


def _matrix_point(seed, label="fx,fy,fz,mx,my,mz"):
    """Non-commuting M, B, Kp, Ki: ν has interior minima between the modes."""
    rng = np.random.default_rng(seed)
    J = mc2e_J((0.3, 0.2, 0.0, 0.07), active=("theta1", "theta2", "d4"))
    M = _spd(rng, 3, 0.05, 3.0)
    return Point(*(jnp.asarray(x) for x in (J, M, _spd(rng, 3, 0.3, 2.0), _spd(rng, 3, 0.5, 30.0),
                                            _spd(rng, 3, 0.5, 20.0), sel(label))))


CASES = [("damping_velocity", dict(a=0.05), lambda: _point(Q0, 0.6, 400.0, 50.0)),
         ("damping_velocity", dict(a=0.2), lambda: _point(np.array([0.3, 0.2, 0.05]), 1.2, 300.0, 20.0))]
CASES += [("joint_torque", {}, lambda s=s: _matrix_point(s)) for s in range(4)]
CASES += [("force", {}, lambda s=s: _matrix_point(s, "fx,fy,mz")) for s in range(2)]


@pytest.mark.parametrize("case", CASES, ids=lambda c: c[0])
def test_refined_index_on_a_coarse_grid_is_the_4000_point_minimum(case):
    """Coarse and dense grids share the band's ends, so the refined index equals the dense
    minimum to 1e-6 whether that is interior (the refinement finds it) or at an end."""
    kind, kw, make = case
    ctrl, p = controllers.lookup(kind)(**kw), make()
    dense = np.logspace(-2, 3, 4000)
    nu = np.array([_nu_np(ctrl, p, w) for w in dense])
    g, e = _verdicts(ctrl, p, np.logspace(-2, 3, 12))
    assert e[0] <= g[0] + 1e-15  # only towards the infimum
    assert e[0] <= nu.min() + 1e-12
    assert abs(e[0] - nu.min()) <= 1e-6, (e[0], nu.min(), g[0])
    assert abs(_nu_np(ctrl, p, e[1]) - e[0]) <= 1e-12  # the index is ν at the ω stored with it
    if kind == "damping_velocity" and kw["a"] == 0.05:  # this one is interior and the coarse grid misses it
        assert 0 < np.argmin(nu) < len(dense) - 1 and g[0] - nu.min() > 1e-5


@pytest.mark.parametrize("label", LABELS)
def test_force_fast_nu_and_reference_give_the_same_exact_outputs(label):
    ctrl = controllers.lookup("force")()
    for seed in range(3):
        p = _matrix_point(seed, label)
        om = np.logspace(-2, 3, 24)
        gf, gr = _refined(ctrl, p, om), _refined(ctrl, p, om, fast=False)
        assert abs(float(gf[3]) - float(gr[3])) <= 1e-9 and [bool(gf[2])] == [bool(gr[2])]
        g = tuple(jnp.asarray(x) for x in gf[:2]) + (jnp.asarray(True),) + tuple(gf[3:])  # as if passive: both paths
        fast, ref = _exact_fast(ctrl, p, jnp.asarray(om), g), _exact_ref(ctrl, p, jnp.asarray(om), g)
        assert bool(fast[4]) and bool(ref[4])
        assert abs(float(fast[0]) - float(ref[0])) <= 1e-9
        assert [bool(fast[k]) for k in (2, 3)] == [bool(ref[k]) for k in (2, 3)]


# ------------------------------------------------------------------ python-control ispassive
def _ispassive(A, Bm, C):
    sys_ = control.ss(A, Bm, C, np.zeros((C.shape[0], Bm.shape[1])))
    try:
        return control.ispassive(sys_)
    except ValueError:  # cvxopt ill-conditioning on the integrator poles: move them left by 1e-9
        return control.ispassive(control.ss(A - 1e-9 * np.eye(len(A)), Bm, C, sys_.D))


@pytest.mark.parametrize("kind", sorted(controllers.REGISTRY))
def test_agrees_with_python_control_ispassive_on_a_sample(kind):
    ctrl = controllers.lookup(kind).example(3)
    rng = np.random.default_rng(11)
    om = np.logspace(-3, 4, 96)
    verdicts = []
    for k in range(8):
        q = rng.uniform([-0.5, -0.5, 0.03], [0.5, 0.5, 0.12])
        p = _point(q, rng.uniform(0.3, 2.0), rng.uniform(0.5, 30.0), rng.uniform(1.0, 60.0), LABELS[k % 4])
        _, e = _verdicts(ctrl, p, om)
        A, Bm, C = (np.asarray(x) for x in _real(ctrl, p))
        assert bool(e[2]) == bool(_ispassive(A, Bm, C)), (kind, k)
        verdicts.append(e[2])
    if kind in ("joint_torque", "force"):
        assert 0 < sum(verdicts) < len(verdicts)  # the sample has both sides


# ------------------------------------------------------------------ the sweep variables
def _dv_text(stop, exact=True):
    text = (ROOT / "sweeps" / "paper_mc2e.toml").read_text()
    text = text.replace('kind = "force"', 'kind = "damping_velocity"\na = 0.05')
    text = shrink(text, theta1="[-0.3, 0.2]", theta2="[0.1]", ki="[1.0, 400.0]",
                  omega=f'{{ start = 1e-3, stop = {stop}, num = 24, spacing = "log" }}')
    text = text.split("[atlas]")[0]  # no extras
    text = "\n".join(line for line in text.splitlines() if not line.startswith(("contact", "stiffness")))
    if not exact:
        text = text.replace('spacing = "log" }', 'spacing = "log" }\nexact = false', 1)
    return text


def test_sweep_below_the_band_stores_passive_0_and_passive_grid_1():
    res = kdm_sweep.run(_dv_text(8.0))
    ki = list(res["ki"].values)
    hi, lo = res.sel(ki=400.0), res.sel(ki=1.0)
    assert ki == [1.0, 400.0]
    assert int(hi["passive_grid"].min()) == 1 and int(hi["passive"].max()) == 0
    assert int(lo["passive"].min()) == 1 and int(lo["passive_grid"].min()) == 1
    assert int(res["passive_certified"].min()) == 1
    assert float((res["passivity_index"] - res["passivity_index_grid"]).max()) <= 0


def test_grid_mode_stores_the_grid_verdict_under_the_plain_names():
    exact = kdm_sweep.run(_dv_text(8.0))
    grid = kdm_sweep.run(_dv_text(8.0, exact=False))
    assert "passive_grid" not in grid and "passive_certified" not in grid
    np.testing.assert_array_equal(grid["passive"].values, exact["passive_grid"].values)
    np.testing.assert_allclose(grid["passivity_index"].values, exact["passivity_index_grid"].values, rtol=1e-12)


@pytest.mark.parametrize("bad, path", [('exact = "yes"', "frequency.exact"),
                                        ("omega = [1.0, 10.0, 5.0]", "frequency.omega")])
def test_bad_frequency_keys_exit_2(tmp_path, bad, path):
    text = _dv_text(8.0)
    if bad.startswith("exact"):
        text = text.replace('spacing = "log" }', 'spacing = "log" }\n' + bad, 1)
    else:
        text = "\n".join(bad if line.startswith("omega") else line for line in text.splitlines())
    f = tmp_path / "bad.toml"
    f.write_text(text)
    out = tmp_path / "out.h5"
    r = subprocess.run([sys.executable, "-m", "kdm_sweep", "run", str(f), "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and path in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()

"""Golden regression sweeps (tests/golden/): one small sweep per controller kind and
variant, plus mc2e with n = 4 and a serial arm. Their expected values were recorded with
kdm_sweep b320ab0, before the redesign into controller and robot objects; the redesign
promised that no number moves: classes and verdicts identical, masks identical, floats
to 1e-12 relative. Since the exact Property 1 test, the recorded grid quantities are the
``_grid`` variables; the exact ones may only move towards the truth: the refined index
at most the grid's, ``passive`` at most ``passive_grid``.

Each sweep also draws the atlas's frequency curves (``[atlas] frequency_plots``), which
come from the controller object's own admittance: for every registered kind, ν on the
frequency page must have the stored passivity index of the worst point as its minimum
(before the redesign the joint_torque page plotted ν of the 6 x 6 ``J Y_τ Jᵀ``, never
above 0, against a stored index of the n x n ``Y_τ``)."""

from pathlib import Path

import numpy as np
import pytest

import kdm_sweep
from kdm_sweep import controllers
from kdm_sweep.api import compute

GOLDEN = Path(__file__).parent / "golden"
IN_CI = {"force", "joint_torque", "velocity", "damping_force_eq40", "damping_velocity_eq48"}
NAMES = [p.stem if p.stem in IN_CI else pytest.param(p.stem, marks=pytest.mark.slow)
         for p in sorted(GOLDEN.glob("*.toml"))]
_RESULTS: dict = {}
GRID_NAMES = ("passivity_index", "passivity_omega", "passive")  # recorded before the exact test


def _result(name):
    if name not in _RESULTS:
        _RESULTS[name] = compute(kdm_sweep.load_sweep(GOLDEN / f"{name}.toml"), progress=False)
    return _RESULTS[name]


def test_every_registered_kind_has_a_golden_sweep():
    kinds = {kdm_sweep.load_sweep(p).kind for p in GOLDEN.glob("*.toml")}
    assert kinds == set(controllers.REGISTRY)


@pytest.mark.parametrize("name", NAMES)
def test_golden_values_have_not_moved(name):
    res = _result(name)
    expected = np.load(GOLDEN / f"{name}.npz")
    names = [k for k in expected.files if not k.endswith("__mask")]
    grid = {k: k + "_grid" for k in GRID_NAMES if k + "_grid" in res.variables}
    assert names and {grid.get(k, k) for k in names} <= set(res.variables)
    for k in names:
        v, exp = res.variables[grid.get(k, k)], expected[k]
        assert v.data.shape == exp.shape, k
        defined = np.ones(exp.shape, bool)
        if f"{k}__mask" in expected.files:
            mask = expected[f"{k}__mask"]
            np.testing.assert_array_equal(v.mask, mask, err_msg=k)
            defined = ~mask
        if k == "passivity_omega":  # where ν ≡ 0 (C = 0, S J = J) the recorded argmin was rounding noise
            idx = expected["passivity_index"]
            defined = defined & ~(np.abs(idx) <= 1e-12)
        if np.issubdtype(exp.dtype, np.floating):
            # α was recorded with eig; every kind now has the certified char-poly path,
            # accurate to VERIFY_REL max(1, max|λ|) (issue 13): 1e-9 absolute covers these sweeps
            atol = 1e-9 if k == "spectral_abscissa" else 1e-15
            np.testing.assert_allclose(v.data[defined], exp[defined], rtol=1e-12, atol=atol, err_msg=k)
        else:
            np.testing.assert_array_equal(v.data[defined], exp[defined], err_msg=k)


@pytest.mark.parametrize("name", NAMES)
def test_exact_verdict_only_moves_towards_the_truth(name):
    """The refined index is at most the grid minimum, ``passive`` implies ``passive_grid``,
    the exact test decided every point the grid calls passive on these sweeps, and a
    grid-non-passive point is final (certified: the exact stage does not run there)."""
    res = _result(name)
    v = res.variables
    if "passivity_index_grid" not in v:
        pytest.skip("no passivity")
    d = ~v["passive"].mask
    assert d.any()
    np.testing.assert_array_equal(v["passive"].mask, v["passive_grid"].mask)
    assert np.all(v["passivity_index"].data[d] <= v["passivity_index_grid"].data[d] + 1e-15)
    assert np.all(v["passive"].data[d] <= v["passive_grid"].data[d])
    assert np.all(v["passive_certified"].data[d] == 1)


@pytest.mark.parametrize("name", NAMES)
def test_frequency_page_minimum_is_the_stored_index(name):
    res = _result(name)
    idx = res.variables["passivity_index_grid"]
    nu = res.variables["nu_worst"]
    sel = list(idx.dims).index("selection")
    checked = 0
    for s in range(nu.data.shape[0]):
        stored = np.take(np.where(idx.mask, np.inf, idx.data), s, axis=sel)
        if nu.mask[s].all():
            assert not np.isfinite(stored).any()
            continue
        assert abs(nu.data[s].min() - stored.min()) <= 1e-9, (name, s, nu.data[s].min(), stored.min())
        checked += 1
    assert checked > 0

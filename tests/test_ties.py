"""Ties decided on purpose (kdm_sweep.numerics.ties): the first candidate within rounding
of the extreme wins, so that a choice is the same on every CPU."""

import jax
import jax.numpy as jnp
import numpy as np

from kdm_sweep.apps import finder
from kdm_sweep.numerics import ties
from kdm_sweep.physics import passivity as pas


def test_an_exact_tie_goes_to_the_first():
    assert ties.first_min([3.0, 1.0, 2.0, 1.0]) == 1
    assert ties.first_max([0.5, 2.0, 2.0]) == 1
    assert ties.first_min(np.array([[2.0, 1.0], [1.0, 5.0]])) == 1  # C order


def test_a_tie_within_rounding_goes_to_the_first_from_both_sides():
    lo = 0.1
    for d in (+1e-15, -1e-15):  # the later candidate a hair below or above the first
        assert ties.first_min([lo, 7.0, lo + d]) == 0
        assert ties.first_max([lo, -7.0, lo + d]) == 0
    # beyond the tolerance (1e-9 of the largest magnitude, 7) the true extreme wins
    assert ties.first_min([lo, 7.0, lo - 1e-7]) == 2
    assert ties.first_max([lo, -7.0, lo + 1e-7]) == 2


def test_nan_never_wins():
    assert ties.first_min([np.nan, 2.0, 1.0]) == 2
    assert ties.first_min([np.nan, np.nan]) == -1
    assert ties.first_min([np.inf, 3.0]) == 1


def test_the_finder_breaks_a_tie_by_component_order():
    rr = np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.6])  # fx and mz tie exactly
    assert finder.limiting_component(rr, (0, 5)) == "fx"
    assert finder.limiting_component(rr, (5, 0)) == "fx"  # the order given does not matter
    rr[0] = np.nextafter(0.6, 0.0)  # one ulp below: still a tie
    assert finder.limiting_component(rr, (0, 5)) == "fx"
    rr[0] = 0.59  # not a tie
    assert finder.limiting_component(rr, (0, 5)) == "mz"
    assert finder.limiting_component(rr, ()) == ""


def test_the_grid_index_reports_the_min_at_the_first_tied_frequency():
    om = jnp.array([1.0, 2.0, 3.0, 4.0])
    nu = jnp.array([0.5, -0.25, -0.25 + 1e-17, -0.25 - 1e-17])
    idx, w = jax.jit(pas.grid_index)(nu, om)
    assert float(idx) == float(jnp.min(nu)) and float(w) == 2.0
    idx, w = jax.jit(pas.grid_index)(jnp.array([0.5, -0.25, -0.3, 0.0]), om)
    assert float(idx) == -0.3 and float(w) == 3.0

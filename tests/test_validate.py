"""``kdm-sweep validate prop2..prop5`` at the reduced (CI) size, and the Prop. 5 finding
against a closed form."""

import numpy as np
import pytest

import jax.numpy as jnp

from kdm_sweep.apps import validate as val
from kdm_sweep.controllers import damping_velocity as dvc
@pytest.mark.parametrize("prop", ["prop2", pytest.param("prop3", marks=pytest.mark.slow),  # prop3: ~55 s; CI runs
                                  "prop4", "prop5"])                                    # the test below
def test_validators_pass_at_reduced_size(prop):
    rep = val.run(prop)
    assert rep.ok, val.format_report(rep)
    c = rep.confusion
    assert rep.cases == sum(c.values())
    assert c["numeric_passive__analytic_passive"] > 0 and c["numeric_not__analytic_not"] > 0
    text = val.format_report(rep)
    assert "PASS" in text and "analytic passive" in text


def test_prop3_finds_the_mc2e_fulcrum_selection():
    rep = val.validate_prop3(n_cases=16, ns=(3,))  # every n: test_validators_pass_at_reduced_size
    row = rep.extra["by_case"]["mc2e fulcrum/tool n=4"]
    assert row["passive selections S != I"] == ["fz,mx,my,mz"]
    assert rep.extra["by_case"]["mc2e tip/base n=3"]["passive selections S != I"] == []


def test_prop5_counterexamples_are_reported():
    rep = val.validate_prop5(n_cases=32)
    assert rep.ok
    assert any("(49c) is not necessary" in c for c in rep.counterexamples)
    assert any("omits" in c for c in rep.counterexamples)


@pytest.mark.parametrize("side", [+1, -1])
def test_prop5_practical_choice_needs_an_inertia_bound_closed_form(side):
    """n = 1, W = a Kp^-1 J^T (50): (73) is G = ((1+a)s + a ki/kp) / (m s^2 + b' s + ki) and
    Re G(jω) |den|^2 = a ki^2/kp + ω^2 ((1+a) b' - a ki m / kp): PR iff (1+a) b' >= a ki m / kp.
    The paper's (49 a-e) hold for every positive m here."""
    kp, ki, b, a = 0.6, 1.0, 50.0, 0.5
    bp = b + kp
    m_crit = (1 + a) * bp * kp / (a * ki)
    m = m_crit * (1 - side * 0.05)
    J = np.zeros((6, 1))
    J[5, 0] = 1.0  # a revolute joint about z at the expression point
    M, B, Kp, Ki = (np.array([[v]]) for v in (m, b, kp, ki))
    W = (a / kp) * J.T
    conds = val.prop5_conditions(J, M, B, Kp, Ki, W)
    assert all(conds[k] for k in ("48", "a", "b", "c", "d", "e"))  # the paper says passive
    assert conds["d_corrected"] is (side > 0)
    om = jnp.logspace(-4, 5, 400)
    ok = bool(dvc.damping_velocity_passivity(jnp.asarray(J), jnp.asarray(M), jnp.asarray(B), jnp.asarray(Kp),
                                             jnp.asarray(Ki), jnp.asarray(W), om)[2])
    assert ok is (side > 0)

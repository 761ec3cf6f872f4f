"""The sweep engine on the shipped sweeps: the paper's findings (§VII-B, Fig. 1)."""

import dataclasses

import numpy as np
import pytest

import kdm_sweep
from kdm_sweep import controllers
from kdm_sweep.engine.plan import Plan, estimate_result_bytes
from kdm_sweep.physics.environment import MARGINAL, STABLE, UNDEFINED, UNSTABLE
from kdm_sweep.io.config import IDENTITY_LABEL

from helpers import ONE_DOF, PAPER, shrink, small_paper


def _run(text):
    return kdm_sweep.run_sweep(kdm_sweep.parse_sweep(text), progress=False)


@pytest.fixture(scope="module")
def paper():
    return _run(small_paper())


def _classes(res, selection):
    v = res.variables["stability_class"]
    sel = list(res.coords["selection"][0]).index(selection)
    return np.take(v.data, sel, axis=v.dims.index("selection"))  # (..., contact, stiffness)


def _check_paper_findings(res):
    contact = res.coords["contact"][0]
    d4 = res.coords["d4"][0]
    assert len(d4) == 1
    fulcrum = np.isclose(contact, d4[0])
    assert fulcrum.any()
    force = _classes(res, "fx,fy,fz")
    ident = _classes(res, IDENTITY_LABEL)
    # Exp. 1: the force-only selection with the clamp at the tip P is stable
    assert np.all(force[..., 0, :] == STABLE)
    # Exp. 2: the same selection with the clamp at the handle H is unstable
    assert np.isclose(contact[-1], 0.35)
    assert np.all(force[..., -1, :] == UNSTABLE)
    # Exp. 3: the identity is never unstable; stable except where the clamp leaves joints free
    assert not np.any(ident == UNSTABLE)
    assert np.all(ident[..., ~fulcrum, :] == STABLE)
    assert np.all(ident[..., fulcrum, :] == MARGINAL)
    # Prop. 3: S = I passive (C1 holds, gains satisfy (24)); the force selection is not
    p = res.variables["passive"]
    sel = list(res.coords["selection"][0])
    passive = np.moveaxis(p.data, p.dims.index("selection"), 0)
    assert np.all(passive[sel.index(IDENTITY_LABEL)] == 1)
    assert np.all(passive[sel.index("fx,fy,fz")] == 0)


def test_paper_findings_reduced(paper):
    _check_paper_findings(paper)


@pytest.mark.slow
def test_paper_findings_full_shipped_sweep():
    _check_paper_findings(_run(PAPER))


def test_passivity_does_not_depend_on_contact(paper):
    assert "contact" not in paper.variables["passivity_index"].dims
    assert paper.variables["assumption1"].dims == ("theta1", "theta2", "d4", "selection")
    assert paper.variables["prop2_margin"].dims == ("theta1", "theta2", "d4", "kp", "ki", "b")


def test_prop2_stored_quantities_agree(paper):
    v = paper.variables
    assert np.all(v["prop2_analytic"].data == 1) and np.all(v["prop2_numeric"].data == 1)
    # (24): b (kp + 1) / ki - sigma_max(M) with b = 50, kp = 0.6, ki = 1
    np.testing.assert_allclose(v["prop2_margin"].data[..., 0, 0, 0], 80.0 - v["sigma_max_M"].data, rtol=1e-12)


def test_chunking_does_not_change_results():
    text = small_paper(theta1="[-0.3, 0.2, 0.5]", theta2="[0.1, -0.4]", contact="[0.0, 0.2, 0.35]")
    a = _run(text)
    b = _run(text.replace("[frequency]", "[run]\nchunk_size = 5\n\n[frequency]"))
    for name in a.variables:
        np.testing.assert_allclose(a.variables[name].data, b.variables[name].data, rtol=1e-12, atol=1e-15,
                                   err_msg=name)
    np.testing.assert_array_equal(a.variables["stability_class"].data, b.variables["stability_class"].data)


def test_one_dof_fx_unstable_exactly_on_the_other_side():
    res = _run(ONE_DOF)
    contact = res.coords["contact"][0]
    fx = _classes(res, "fx")[..., 0, 0, 0, :, 0]  # (theta, contact)
    assert np.all(fx[:, contact < 0] == UNSTABLE)
    assert np.all(fx[:, contact > 0] == STABLE)
    assert np.all(fx[:, contact == 0] == MARGINAL)
    ident = _classes(res, IDENTITY_LABEL)[..., 0, 0, 0, :, 0]
    assert np.all(ident[:, contact != 0] == STABLE)


def test_singular_configurations_are_masked_not_nan():
    # n = 4 mc2e at theta2 = pi/2: the instrument axis lies on the theta1 axis (rank J = 3)
    text = shrink(small_paper(theta1="[0.2]", theta2=f"[0.3, {np.pi / 2!r}]", d4="[0.08]",
                              contact="[0.0, 0.35]"),
                  joints='["theta1", "theta2", "theta3", "d4"]', frozen="{}",
                  components='[["fx", "fy", "fz", "mz"], ["fx", "fy", "fz", "mx", "my", "mz"]]')
    text = text.replace("b = [50.0]", "b = [50.0]\ntheta3 = [0.0]")
    res = _run(text)
    a1 = res.variables["assumption1"].data  # theta1, theta2, theta3, d4, selection
    assert np.all(a1[0, 1] == 0) and np.all(a1[0, 0] == 1)
    sc = res.variables["stability_class"].data
    assert np.all(sc[0, 1] == UNDEFINED) and not np.any(sc[0, 0] == UNDEFINED)
    for name in ("passivity_index", "passive", "spectral_abscissa"):
        v = res.variables[name]
        assert np.all(v.mask[0, 1]) and not np.any(v.mask[0, 0])


def test_tip_at_fulcrum_masks_the_force_selection():
    # d4 = 0: the tip sits on the fulcrum, force rows of J see only d4 (rank RJ = 1)
    res = _run(small_paper(d4="[0.0]", theta1="[0.1]", theta2="[0.2]"))
    a1 = res.variables["assumption1"].data[0, 0, 0]
    assert list(a1) == [0, 1]


@pytest.mark.parametrize("d4, defined", [(1e-6, True), (1e-11, False)])
def test_assumption1_threshold_near_the_tip_singularity(d4, defined):
    # fx,fy,fz at the tip: the theta1/theta2 force rows scale with d4 -> sigma ratio ~ d4
    res = _run(small_paper(d4=f"[{d4!r}]", theta1="[0.1]", theta2="[0.2]"))
    a1 = res.variables["assumption1"].data[0, 0, 0]
    assert bool(a1[0]) is defined and bool(a1[1])
    v = res.variables["passivity_index"]
    assert bool(v.mask[0, 0, 0, 0, 0, 0, 0]) is (not defined)
    assert np.all(np.isfinite(v.data[~v.mask]))
    assert np.all(np.isfinite(res.variables["spectral_abscissa"].data[~res.variables["spectral_abscissa"].mask]))


def _kinds():
    """Every registered kind: the force controller in CI, the others (~12 s each) in the full suite."""
    for name in controllers.REGISTRY:
        yield name if name == "force" else pytest.param(name, marks=pytest.mark.slow)


def _plan_for(kind):
    text = shrink(PAPER, theta1="[0.1, 0.2]", theta2="[0.3]", contact="[0.0, 0.35]",
                  omega='{ start = 1e-2, stop = 1e2, num = 4, spacing = "log" }')
    cfg = kdm_sweep.parse_sweep(text.replace('kind = "force"', f'kind = "{kind}"'))
    cls = controllers.lookup(kind)
    return Plan(dataclasses.replace(cfg, controller=cls.example(cfg.n)))


def _lowered_lapack_calls(plan, stage):
    """Names of the LAPACK custom calls in the lowered ``jit(vmap(kernel))`` of a stage."""
    import re

    import jax

    kin_stage = plan.stage("kinematics")
    kin = [np.asarray(x) for x in jax.jit(jax.vmap(kin_stage.kernel))(plan.Q[:2])]
    # the outputs of the prior stages: the grid stage's (index_grid, omega_grid, passive_grid, index, omega),
    # the zeros stage's (breakpoints, rcond)
    outs = {"passivity": (np.zeros(2), np.ones(2), np.ones(2, bool), np.zeros(2), np.ones(2)),
            "passivity_zeros": (np.ones((2, 4 * plan.cfg.n + 2)), np.ones(2))}
    prior = sum((outs[s] for s in stage.prior), ()) if stage.prior else None
    args = [jax.tree_util.tree_map(lambda a: np.asarray(a)[np.arange(2) % len(a)], g)
            for g in plan.groups(stage, kin, prior)]
    text = jax.jit(jax.vmap(stage.kernel)).lower(*args).as_text()
    return sorted(set(re.findall(r"lapack_\w+", text)))


@pytest.mark.parametrize("kind", list(_kinds()))
def test_stages_declared_lapack_free_have_no_lapack_call(kind):
    """A stage's ``lapack_free`` declaration (the controller's :meth:`lapack_free` for its
    own stages) decides whether it is sharded over several host devices (batched LAPACK
    on several devices at once can deadlock, docs/notes.md): check it against the
    compiled program. The force controller, the tool's main case, must be LAPACK-free
    in every stage (the exact test's zeros are NumPy's, in a host callback)."""
    plan = _plan_for(kind)
    for stage in plan.stages:
        calls = _lowered_lapack_calls(plan, stage)
        if stage.lapack_free:
            assert calls == [], (kind, stage.name, calls)
        else:
            assert calls, (kind, stage.name)  # the declaration is not needlessly conservative
    if kind == "force":
        assert all(s.lapack_free for s in plan.stages)
    assert plan.stage("closed_loop").lapack_free  # every kind has a pencil


def test_keep_selects_exactly_the_points_where_assumption1_holds():
    """Passivity and closed-loop points where Assumption 1 fails are stored masked and not
    computed (``Plan.keep``): the flat-index mask must be ``defined[config, selection]``."""
    plan = Plan.from_text(small_paper())
    rng = np.random.default_rng(7)
    defined = rng.random((len(plan.Q), len(plan.S))) < 0.6
    assert plan.keep(plan.stage("conditions"), defined) is None
    assert plan.keep(plan.stage("passivity"), None) is None
    for name in ("passivity", "closed_loop"):
        stage = plan.stage(name)
        sizes = plan.sizes(stage)
        idx = np.arange(int(np.prod(sizes)))
        got = plan.keep(stage, defined)(idx)
        multi = np.unravel_index(idx, sizes)
        assert np.array_equal(got, np.array([defined[c, s] for c, s in zip(multi[0], multi[2])]))
    # the exact verdict also needs the grid's passive (prior output 2): computed only where it can change
    stage = plan.stage("passivity_exact")
    idx = np.arange(int(np.prod(plan.sizes(stage))))
    grid_passive = rng.random(len(idx)) < 0.3
    prior = (np.zeros(len(idx)), np.ones(len(idx)), grid_passive.astype(np.int8), np.zeros(len(idx)), np.ones(len(idx)))
    got = plan.keep(stage, defined, prior)(idx)
    multi = np.unravel_index(idx, plan.sizes(stage))
    assert np.array_equal(got, grid_passive & np.array([defined[c, s] for c, s in zip(multi[0], multi[2])]))


def test_size_estimate_is_the_declared_variables(paper):
    """``estimate_result_bytes`` is read off the stages' declarations: it equals the bytes
    of the variables a run stores."""
    assert estimate_result_bytes(kdm_sweep.parse_sweep(small_paper())) == \
        sum(v.data.nbytes for v in paper.variables.values())

"""The on-disk cache of traced stage programs (kdm_sweep.engine.programs): a warm run
skips tracing and gives bitwise the traced program's results."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import kdm_sweep
from kdm_sweep.engine import programs
from kdm_sweep.engine.batching import FALLBACK_CALL, GridKernel, eval_grid
from kdm_sweep.engine.programs import ProgramCache

from helpers import ONE_DOF, shrink


def _kernel(counter):
    def kernel(x, y):  # counts its traces
        counter.append(1)
        return jnp.sin(x) * y, jnp.cumsum(jnp.stack([x, y])), x > y
    return kernel


def _groups():
    return [np.linspace(-1.0, 1.0, 6), np.linspace(0.5, 2.0, 5)]


def _eval(gk, groups):
    return eval_grid(gk, gk.put(groups), 0, 30, 8)


@pytest.mark.parametrize("shard", [False, True])
def test_stored_program_is_bitwise_and_not_retraced(tmp_path, shard):
    if shard and jax.local_device_count() < 2:
        pytest.skip("one host device: nothing to shard over")
    cache, groups = ProgramCache(tmp_path), _groups()
    traced = []
    plain = _eval(GridKernel(_kernel(traced), (6, 5), shard=shard), groups)
    first = _eval(GridKernel(_kernel(traced), (6, 5), shard=shard, programs=(cache, "t")), groups)
    assert len(list(tmp_path.glob("*.jaxexport"))) == 1
    n = len(traced)
    again = _eval(GridKernel(_kernel(traced), (6, 5), shard=shard, programs=(cache, "t")), groups)
    assert len(traced) == n  # loaded, not traced
    for a, b, c in zip(plain, first, again):
        assert a.dtype == b.dtype == c.dtype
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
    other = _eval(GridKernel(_kernel(traced), (6, 5), shard=shard, programs=(cache, "other sweep")), groups)
    assert len(traced) > n and len(list(tmp_path.glob("*.jaxexport"))) == 2
    np.testing.assert_array_equal(other[0], plain[0])


def test_key_names_the_tag_and_the_call():
    c = ProgramCache("/nonexistent")
    k = c.key("sweep stage", (6, 5), 2, ("sig",))
    assert k == c.key("sweep stage", (6, 5), 2, ("sig",))
    assert len({k, c.key("sweep other", (6, 5), 2, ("sig",)), c.key("sweep stage", (5, 6), 2, ("sig",)),
                c.key("sweep stage", (6, 5), 1, ("sig",)), c.key("sweep stage", (6, 5), 2, ("sig2",))}) == 5
    assert len(programs.code_version()) == 64


def test_unreadable_program_is_a_miss_and_removed(tmp_path):
    cache, groups, traced = ProgramCache(tmp_path), _groups(), []
    ref = _eval(GridKernel(_kernel(traced), (6, 5), shard=False, programs=(cache, "t")), groups)
    (path,) = tmp_path.glob("*.jaxexport")
    path.write_bytes(b"\x00garbage")
    assert cache.load(path.name[:-len(".jaxexport")]) is None and not path.exists()
    out = _eval(GridKernel(_kernel(traced), (6, 5), shard=False, programs=(cache, "t")), groups)
    for a, b in zip(ref, out):
        np.testing.assert_array_equal(a, b)
    assert path.exists()  # stored again


def test_prune_keeps_the_most_recently_used(tmp_path):
    import os
    for i in range(5):
        p = tmp_path / f"{i}.jaxexport"
        p.write_bytes(b"x")
        os.utime(p, (1000 + i, 1000 + i))
    ProgramCache(tmp_path).prune(keep=2)
    assert sorted(p.name for p in tmp_path.glob("*.jaxexport")) == ["3.jaxexport", "4.jaxexport"]


def test_unexportable_kernel_runs_as_it_is(tmp_path):
    def kernel(x, y):  # a host callback cannot be serialised
        z = jax.pure_callback(lambda a: np.asarray(a) * 2.0, jax.ShapeDtypeStruct((), jnp.float64), x,
                              vmap_method="sequential")
        return z + y,
    cache, groups = ProgramCache(tmp_path), _groups()
    (out,) = _eval(GridKernel(kernel, (6, 5), shard=False, programs=(cache, "t")), groups)
    x, y = np.meshgrid(*groups, indexing="ij")
    np.testing.assert_array_equal(out, (2.0 * x + y).ravel())
    assert not list(tmp_path.glob("*"))


def test_sweep_with_stored_programs_is_bitwise_the_traced_one(tmp_path, monkeypatch):
    text = shrink(ONE_DOF, theta="[-0.4, 0.0, 0.9]", contact="[-0.3, 0.1, 0.5]",
                  omega='{ start = 1e-3, stop = 1e4, num = 16, spacing = "log" }')
    cfg = kdm_sweep.parse_sweep(text)
    monkeypatch.setenv(programs.PROGRAM_CACHE_ENV, "off")
    ref = kdm_sweep.run_sweep(cfg, progress=False)
    monkeypatch.delenv(programs.PROGRAM_CACHE_ENV)
    cache = ProgramCache(tmp_path)
    monkeypatch.setattr(programs, "default_cache", lambda: cache)
    exports = []
    real = jax.export.export
    monkeypatch.setattr(jax.export, "export", lambda *a, **k: exports.append(1) or real(*a, **k))
    stored = kdm_sweep.run_sweep(cfg, progress=False)
    n_stages = len(list(tmp_path.glob("*.jaxexport")))
    assert n_stages >= 5 and len(exports) == n_stages
    warm = kdm_sweep.run_sweep(cfg, progress=False)
    assert len(exports) == n_stages  # every stage's program loaded
    for name, v in ref.variables.items():
        for res in (stored, warm):
            np.testing.assert_array_equal(res.variables[name].data, v.data, err_msg=name)


class Plugin:  # a class of this test file: its source is part of the key
    pass


def test_source_key_covers_classes_defined_outside_the_package(tmp_path):
    import sys
    import types

    cfg = kdm_sweep.parse_sweep(shrink(ONE_DOF, theta="[0.1]"))
    inside = programs.source_key(cfg.controller, cfg.robot)
    assert programs.source_key(cfg.controller, Plugin()) not in (inside, None)

    class Local:  # not reachable by name in its module: not stored
        pass

    assert programs.source_key(Local()) is None
    mod = types.ModuleType("kdm_test_no_file")  # no source file: nothing is stored
    exec("class K:\n    pass\n", mod.__dict__)
    sys.modules[mod.__name__] = mod
    try:
        assert programs.source_key(mod.K()) is None
    finally:
        del sys.modules[mod.__name__]
    src = tmp_path / "kdm_test_plugin.py"
    src.write_text("class P:\n    pass\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import kdm_test_plugin
        k1 = programs.source_key(kdm_test_plugin.P())
        src.write_text("class P:\n    x = 1\n")  # the plugin edited: another key
        assert programs.source_key(kdm_test_plugin.P()) != k1
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("kdm_test_plugin", None)


def test_plan_stores_nothing_for_a_kind_without_source_and_keys_the_objects():
    import dataclasses

    from kdm_sweep.engine.plan import Plan

    cfg = kdm_sweep.parse_sweep(shrink(ONE_DOF, theta="[0.1]"))
    if programs.default_cache() is None:
        pytest.skip("no compilation cache in this session")
    plan = Plan(cfg)
    assert plan.jitted(plan.stage("passivity")).programs is not None
    other = dataclasses.replace(cfg, omega=cfg.omega[::2])  # same text, other objects: another tag
    assert programs.sweep_tag(other) != programs.sweep_tag(cfg)
    shadow = type("Shadow", (type(cfg.controller),), {"__module__": "kdm_test_not_a_module"})
    ctrl = object.__new__(shadow)  # a kind whose module has no source file
    ctrl.__dict__.update(vars(cfg.controller))
    assert programs.sweep_tag(dataclasses.replace(cfg, controller=ctrl)) is None


def _flagged(counter):
    def kernel(x, y):  # unverified where x > y: more than 8 points of the grid
        counter.append(1)
        return jnp.sin(x) * y, x <= y
    return kernel


def _exact(x, y):
    return (jnp.sin(x) * y + 0.0,)


def test_fallback_goes_through_the_cache_in_bounded_calls(tmp_path):
    groups = [np.linspace(-1.0, 2.0, 12), np.linspace(0.5, 1.5, 10)]
    plain = eval_grid(GridKernel(_flagged([]), (12, 10), fallback=_exact, shard=False),
                      GridKernel(_flagged([]), (12, 10), fallback=_exact, shard=False).put(groups), 0, 120, 40)
    cache = ProgramCache(tmp_path)
    gk = GridKernel(_flagged([]), (12, 10), fallback=_exact, shard=False, programs=(cache, "t"))
    got = eval_grid(gk, gk.put(groups), 0, 120, 40)
    x, y = np.meshgrid(*groups, indexing="ij")
    assert (x > y).sum() > 8
    np.testing.assert_array_equal(got[0], plain[0])
    np.testing.assert_allclose(got[0], (np.sin(x) * y).ravel(), rtol=1e-15)
    shapes = {k[3] for k in gk._calls if k[0] == "fallback"}
    assert shapes == {(FALLBACK_CALL,)}  # one compiled shape, several calls in a chunk of 40
    assert len(list(tmp_path.glob("*.jaxexport"))) == 2


def test_a_stored_program_that_fails_when_called_is_removed(tmp_path):
    cache, groups, traced = ProgramCache(tmp_path), _groups(), []
    ref = _eval(GridKernel(_kernel(traced), (6, 5), shard=False, programs=(cache, "t")), groups)
    (path,) = tmp_path.glob("*.jaxexport")
    wrong = jax.export.export(jax.jit(lambda a: a + 1.0))(jnp.ones(3))  # reads fine, another signature
    path.write_bytes(wrong.serialize())
    out = _eval(GridKernel(_kernel(traced), (6, 5), shard=False, programs=(cache, "t")), groups)
    for a, b in zip(ref, out):
        np.testing.assert_array_equal(a, b)
    assert not path.exists()


def test_prefetch_loads_the_later_stages_programs(tmp_path, monkeypatch):
    from concurrent.futures import ThreadPoolExecutor

    from kdm_sweep.engine.plan import Plan, StageInputs
    from kdm_sweep.engine.sweep import LocalExecutor, Progress, _run_stage

    cache = ProgramCache(tmp_path)
    monkeypatch.setattr(programs, "default_cache", lambda: cache)
    plan = Plan(kdm_sweep.parse_sweep(shrink(ONE_DOF, theta="[-0.4, 0.9]", contact="[0.1]")))
    kin = _run_stage(plan, plan.stage("kinematics"), None, LocalExecutor(), None, Progress(1, False))
    with ThreadPoolExecutor(2) as pool:
        futures = plan.prefetch(StageInputs(kin), pool)
        for f in futures:
            assert f.exception() is None
    warmed = [s.name for s in plan.stages[1:] if s.name in plan._jit and any(e[2] for e in plan._jit[s.name]._calls.values())]
    expected = [s.name for s in plan.stages
                if s.name != "kinematics" and s.lapack_free and s.prior is None]
    assert len(futures) == len(expected) >= 3 and warmed == expected
    assert len(list(tmp_path.glob("*.jaxexport"))) == len(expected) + 1  # and the kinematics stage's

"""``kdm-sweep bench`` at the reduced size: agreement with the peers, not speed.

One reduced bench run (W1, W1 exact, W2) is shared by the CI tests of this module;
compilation dominates its time. The slow ones share a run of every default section
(n = 5 and start-up too). The end-to-end test
runs the start-up probe's one-point sweep (with ``exact = false``), whose kernels that
run has already put in the session's compilation cache.
"""

import contextlib
import io
import json

import numpy as np
import pytest

from kdm_sweep.apps import bench
from kdm_sweep.apps.cli import main

from helpers import ROOT


def _bench(*args):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["bench", "--reduced", "--json", *args])
    return rc, json.loads(buf.getvalue())


@pytest.fixture(scope="module")
def reduced():
    """W1, W1 exact and W2 (CI; W3 and n = 5 are slow here: their kernels' agreement is
    asserted in CI by tests/test_spectral.py (n = 4 passivity), tests/test_registry.py
    (every kind's pencil) and tests/test_cluster_accuracy.py (n = 5 closed loop against an
    independent oracle))."""
    return _bench("--only", "w1,w2")


@pytest.fixture(scope="module")
def reduced_all():
    return _bench()


def test_bench_reduced_agrees_with_numpy_and_python_control(reduced):
    rc, res = reduced
    assert rc == 0
    assert res["agree"]
    assert res["W1"]["max_abs_diff_numpy"] <= 1e-9 and res["W1"]["max_abs_diff_control"] <= 1e-9
    assert res["W2"]["classes_identical"]
    assert res["W1"]["evaluations"] == res["W1"]["values"] * 32
    for key in ("kdm_evals_per_s", "numpy_evals_per_s", "control_evals_per_s", "ratio_vs_numpy", "gflops"):
        assert res["W1"][key] > 0


@pytest.mark.parametrize("key, n, selections, configurations",
                         [("W3", 4, 16, 24), ("N5", 5, 7, 16)])
@pytest.mark.slow
def test_bench_reduced_w3_and_n5_agree_with_numpy(reduced_all, key, n, selections, configurations):
    _, res = reduced_all
    x = res[key]
    p, c = x["passivity"], x["closed_loop"]
    assert x["agree"] and x["n"] == n and x["selections"] == selections and x["configurations"] == configurations
    assert p["evaluations"] == p["values"] * x["omega"] == configurations * selections * 32
    assert 0 < p["defined"] <= p["values"]
    assert p["max_abs_diff_numpy"] <= 1e-9
    assert c["matrix"] == 3 * n and c["systems"] == p["values"] * x["contacts"] * x["stiffnesses"]
    assert c["classes_identical"] and c["classes_differing"] == 0 and c["max_scaled_diff_alpha"] <= 1e-9
    assert sum(c["class_counts"].values()) == c["defined"] > 0
    for v in (p["kdm_evals_per_s"], p["numpy_evals_per_s"], c["kdm_systems_per_s"], c["numpy_systems_per_s"]):
        assert v > 0


@pytest.mark.slow
def test_bench_reduced_startup(reduced_all):
    _, res = reduced_all
    s = res["startup"]
    for k in ("run", "import_jax", "help", "import_numpy"):
        assert 0 < s[k]["min"] <= s[k]["median"] and len(s[k]["runs"]) == s["reps"]
    assert s["run_over_import_jax"] > 0 and s["help_over_import_numpy"] > 0
    p = s["profile"]
    assert p["functions"] > 0 and p["trace"] > 0 and p["import_jax"] > 0
    assert {"kinematics", "passivity", "passivity_exact", "closed_loop"} <= set(p["stages"])
    assert p["import_jax"] + p["trace"] + p["lower"] + p["cache_load"] <= p["wall"]


@pytest.mark.slow
def test_bench_text_has_the_new_lines(reduced_all):
    _, res = reduced_all
    text = bench.format_bench(res)
    for line in ("W1 passivity:", "W2 stability:", "W3 n=4 mc2e passivity: 12,288 Hermitian 6x6 evaluations",
                 "closed-loop 12x12 spectral abscissae", "n=5 youBot arm passivity: 3,584",
                 "closed-loop 15x15 spectral abscissae", "(state matrices prebuilt, not timed)",
                 "Start-up (subprocesses", "warm one-point sweep", 'vs python -c "import jax"',
                 "kdm-sweep --help", 'vs python -c "import numpy"', "tracing", "cache loads", "per stage (s):"):
        assert line in text, line
    assert text.splitlines()[-1] == "AGREE"


@pytest.mark.slow
def test_end_to_end_against_the_numpy_peer_process(reduced_all, tmp_path):
    """The end-to-end machinery on the start-up probe (warm in the cache): a ``kdm-sweep
    run`` subprocess and the NumPy peer process agree, and the lines are printed."""
    sweep = tmp_path / "one.toml"
    sweep.write_text(bench.ONE_POINT_SWEEP + "exact = false\n")
    e = bench.end_to_end(reduced=True, reps=1, cases=[("one", "one point", str(sweep), {}, None)])
    c = e["cases"]["one"]
    assert e["agree"] and c["agree"] and c["masks_identical"]
    assert c["evaluations"] == 128 and c["systems"] == 1
    assert c["max_abs_diff_index"] <= 1e-9 and c["classes_differing"] == 0
    assert c["kdm_s"]["min"] > 0 and c["peer_s"] > 0 and c["ratio"] > 0 and c["kdm_rss_mb"] > c["peer_rss_mb"] > 0
    # the console script's own line, flushed before its quick exit
    assert "one.h5: " in c["kdm_summary"] and "passive;" in c["kdm_summary"], c["kdm_summary"]
    text = "\n".join(bench._format_e2e(e))
    assert "End to end" in text and "exact = false" in text and "one point" in text


def _plan(text):
    from kdm_sweep.engine.plan import Plan
    from kdm_sweep.io.config import parse_sweep

    cfg = parse_sweep(text)
    return cfg, Plan(cfg, align=1)


def test_end_to_end_sweep_files():
    """The sweep files of the end-to-end bench: the sizes of the issue, ``exact = false``,
    reduced forms that parse; W3 and n = 5 as in the in-process bench; n = 5 on the grid
    of the shipped youBot sweep."""
    sizes = {"w1_x16": dict(evaluations=44_040_192), "w2_x16": dict(systems=2_752_512),
             "w3_x8": dict(evaluations=33_554_432, systems=2_097_152),
             "n5": dict(evaluations=580_608, systems=299_376)}
    for key, _, fname, repl, _ in bench.E2E_CASES:
        text = (bench.BENCH_DIR / fname).read_text()
        cfg, plan = _plan(text)
        assert not (cfg.has_passivity and cfg.exact_passivity), fname
        work = bench._work(cfg, plan)
        assert {k: work[k] for k in sizes[key]} == sizes[key], fname
        small = bench._work(*_plan(bench.shrink(text, **repl)))
        assert small["configurations"] < work["configurations"]
    for text, fname in ((bench.W3_SWEEP, "w3.toml"), (bench.N5_SWEEP, "youbot_n5.toml")):
        a, b = _plan(text)[1], _plan((bench.BENCH_DIR / fname).read_text())[1]
        for attr in ("Q", "G", "S", "omega", "contacts", "K"):
            np.testing.assert_array_equal(getattr(a, attr), getattr(b, attr))
    w3 = bench._work(*_plan(bench.W3_SWEEP))
    assert (w3["configurations"], w3["selections"], w3["evaluations"], w3["systems"]) == (2048, 16, 4_194_304, 262_144)
    yb, n5 = _plan((ROOT / "sweeps" / "youbot_arm.toml").read_text())[1], _plan(bench.N5_SWEEP)[1]
    for attr in ("Q", "G", "S", "omega", "contacts", "K"):
        np.testing.assert_array_equal(getattr(yb, attr), getattr(n5, attr))
    assert yb.cfg.rotational_stiffness == n5.cfg.rotational_stiffness and n5.cfg.frame == "tool"


@pytest.mark.parametrize("args, message", [(["--only", "w9"], "--only: unknown section w9"),
                                           (["--reps", "0"], "--reps: must be >= 1"),
                                           (["--e2e-reps", "0"], "--e2e-reps: must be >= 1")])
def test_bench_bad_options_exit_2(args, message, capsys):
    assert main(["bench", *args]) == 2
    assert message in capsys.readouterr().err

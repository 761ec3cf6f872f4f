"""``kdm-sweep bench`` at the reduced size: agreement with the peers, not speed."""

import json

from kdm_sweep.apps.cli import main


def test_bench_reduced_agrees_with_numpy_and_python_control(capsys):
    assert main(["bench", "--reduced", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["agree"]
    assert res["W1"]["max_abs_diff_numpy"] <= 1e-9 and res["W1"]["max_abs_diff_control"] <= 1e-9
    assert res["W2"]["classes_identical"]
    assert res["W1"]["evaluations"] == res["W1"]["values"] * 32
    for key in ("kdm_evals_per_s", "numpy_evals_per_s", "control_evals_per_s", "ratio_vs_numpy", "gflops"):
        assert res["W1"][key] > 0

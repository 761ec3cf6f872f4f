"""A floating-point fault inside a kernel is a per-point status, stored (issue 24): a toy
kind whose admittance is NaN at one gain gives, at those points only, masked outputs and
``nonfinite_<stage> = 1``; the run ends with exit 0 and says so in its summary line."""

import jax.numpy as jnp
import numpy as np
import pytest

import kdm_sweep
from kdm_sweep import controllers
from kdm_sweep.apps import cli

from test_registry import ToyDamper, _toy_text


class NaNAtHighGain(ToyDamper):
    """``ToyDamper`` whose admittance is NaN where ``kp > 1`` (a stand-in for overflow)."""

    name = "toy_nan"

    def admittance(self, s, p):
        return super().admittance(s, p) * jnp.where(p.Kp[0, 0] > 1.0, jnp.nan, 1.0)


@pytest.fixture
def toy_nan():
    controllers.register(NaNAtHighGain)
    yield NaNAtHighGain
    controllers.unregister("toy_nan")


def _text():
    return (_toy_text().replace('kind = "toy_damper"', 'kind = "toy_nan"')
            .replace("kp = [0.6]", "kp = [0.6, 2.0]"))


def test_nonfinite_points_are_masked_and_flagged(toy_nan):
    text = _text()
    assert "kp = [0.6, 2.0]" in text
    ds = kdm_sweep.run(text)
    flag = ds["nonfinite_passivity"]
    hi = flag.sel(kp=2.0)
    lo = flag.sel(kp=0.6)
    defined = ~np.isnan(ds["passive"].sel(kp=0.6).values)
    assert int(lo.sum()) == 0 and bool((hi.values == 1)[defined].all())
    idx = ds["passivity_index"]
    assert np.isnan(idx.sel(kp=2.0).values).all()  # masked: NaN in xarray
    assert np.isfinite(idx.sel(kp=0.6).values[defined]).all()


def test_the_cli_stores_them_and_says_so(toy_nan, tmp_path, capsys):
    (tmp_path / "s.toml").write_text(_text())
    code = cli.main(["run", str(tmp_path / "s.toml"), "-o", str(tmp_path / "r.h5"), "--quiet"])
    out = capsys.readouterr().out
    assert code == 0 and (tmp_path / "r.h5").exists()
    assert "not finite (masked): " in out and "nonfinite_passivity" in out

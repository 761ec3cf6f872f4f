"""Scale-out on Dask: a loopback LocalCluster gives the local numbers (its workers have one
host device each, the client two: floats to rounding, verdicts and classes exactly), and
resumes from the same chunk files."""

import shutil

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

import kdm_sweep  # noqa: E402
from kdm_sweep.engine.checkpoint import ChunkStore  # noqa: E402
from kdm_sweep.engine.distributed import DaskExecutor, client_for  # noqa: E402
from kdm_sweep.engine.plan import Plan  # noqa: E402

from helpers import small_paper  # noqa: E402


@pytest.fixture(scope="module")
def client():
    c = client_for(workers=2)
    yield c
    cluster = c.cluster
    c.close()
    cluster.close()


def _same(a, b):
    assert a.variables.keys() == b.variables.keys()
    for k in a.variables:
        x, y = a.variables[k].data, b.variables[k].data
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14, err_msg=k)
        else:
            assert np.array_equal(x, y), k


def test_local_cluster_matches_local_run_and_resumes(client, tmp_path):
    text = small_paper(theta1="[-0.4, 0.1, 0.5]", theta2="[0.2, -0.3]").replace(
        "[frequency]", "[run]\nchunk_size = 4\n\n[frequency]")
    cfg = kdm_sweep.parse_sweep(text)
    sha = Plan(cfg).sha256
    local_store = ChunkStore(tmp_path / "local", sha, cfg.chunk_size, resume=False)
    local = kdm_sweep.run_sweep(cfg, progress=False, store=local_store)
    remote = kdm_sweep.run_sweep(cfg, progress=False, executor=DaskExecutor(client))
    _same(local, remote)
    # resume on the cluster from half of the local chunk files
    half = tmp_path / "half"
    half.mkdir()
    files = sorted(local_store.dir.glob("*.npz"))
    for f in files[::2] + [local_store.dir / "manifest.json"]:
        shutil.copy(f, half / f.name)
    store = ChunkStore(half, sha, cfg.chunk_size, resume=True)
    resumed = kdm_sweep.run_sweep(cfg, progress=False, store=store, executor=DaskExecutor(client))
    _same(local, resumed)
    assert store.count() == len(files)


@pytest.mark.slow  # ~30 s; the cluster path itself is tested above
def test_cli_workers_flag(tmp_path, capsys):
    from kdm_sweep.apps.cli import main

    s = tmp_path / "s.toml"
    s.write_text(small_paper(theta1="[0.1]", theta2="[0.2]"))
    assert main(["run", str(s), "-o", str(tmp_path / "o.h5"), "--quiet", "--workers", "1"]) == 0
    assert (tmp_path / "o.h5").exists()
    assert main(["run", str(s), "-o", str(tmp_path / "p.h5"), "--quiet", "--workers", "0"]) == 2


def test_local_cluster_runs_a_urdf_robot_from_the_clients_file(client, tmp_path, monkeypatch):
    """The workers get the client's parsed config (a URDF robot carries its file's
    contents), not the sweep text to re-parse: a relative ``robot.urdf`` they could not
    resolve from their own working directory still runs, with the local numbers."""
    from helpers import ROOT, shrink

    text = shrink((ROOT / "sweeps" / "mc2e_urdf.toml").read_text(), theta1="[-0.4, 0.5]", theta2="[0.2]",
                  contact="[0.0, -0.3]", omega='{ start = 1e-3, stop = 1e4, num = 16, spacing = "log" }')
    text = text[:text.index("[atlas]")].replace('urdf = "mc2e"', 'urdf = "robot/arm.urdf"')
    text = text.replace('spacing = "log" }', 'spacing = "log" }\nexact = false', 1)  # exact stage: the test above
    from kdm_sweep.robots.urdf import shipped

    (tmp_path / "robot").mkdir()
    shutil.copy(shipped()["mc2e"], tmp_path / "robot" / "arm.urdf")
    (tmp_path / "s.toml").write_text(text)
    cfg = kdm_sweep.load_sweep(tmp_path / "s.toml")
    monkeypatch.chdir(tmp_path.parent)
    local = kdm_sweep.run_sweep(cfg, progress=False)
    remote = kdm_sweep.run_sweep(cfg, progress=False, executor=DaskExecutor(client))
    _same(local, remote)

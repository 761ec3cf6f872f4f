"""The README as a new user reads it: its Python blocks run as written (from the repository
root, in a scratch copy of the layout), its two set-up commands are the ones CI runs, and
every ``kdm-sweep`` command it shows is one the CLI has."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")
BLOCKS = re.findall(r"^```(\w*)\n(.*?)^```", README, flags=re.S | re.M)
# blocks that need what CI has not (a Slurm cluster): compiled, not run
NEEDS_CLUSTER = ("dask_jobqueue",)


def _python_blocks():
    return [b for lang, b in BLOCKS if lang == "python"]


def test_the_readme_has_its_blocks():
    assert len(_python_blocks()) >= 2
    assert sum(lang == "bash" for lang, _ in BLOCKS) >= 2


@pytest.mark.parametrize("k", range(len(_python_blocks())))
def test_python_block_runs_as_written(k, tmp_path):
    code = _python_blocks()[k]
    compile(code, f"README python block {k}", "exec")
    if any(m in code for m in NEEDS_CLUSTER):
        return  # compiled above; needs a cluster to run
    (tmp_path / "sweeps").symlink_to(ROOT / "sweeps")
    (tmp_path / "reports").mkdir()
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.strip()  # each runnable block prints what it shows


def test_the_setup_commands_are_the_ones_ci_runs():
    setup = README[README.index("## Set-up on a fresh machine"):README.index("## Command line")]
    cmds = re.findall(r"^```bash\n(.*?)\n^```", setup, flags=re.S | re.M)
    assert len(cmds) == 2, "exactly two set-up commands"
    main, tests = cmds
    assert "pip install ." in main and "kdm-sweep run sweeps/paper_mc2e.toml" in main and "kdm-sweep atlas" in main
    ci = (ROOT / ".ci" / "run").read_text()
    test_cmd = tests.split("&&")[-1].strip()
    assert test_cmd in ci, (test_cmd, ci)
    assert 'pip install ".[test]"' in tests and 'install -q ".[test]"' in ci


def test_every_command_shown_exists():
    from kdm_sweep.apps.cli import _parser

    sub = next(a for a in _parser()._actions if a.__class__.__name__ == "_SubParsersAction")
    shown = set(re.findall(r"`kdm-sweep ([a-z][a-z-]*)", README)) | set(re.findall(r"kdm-sweep ([a-z][a-z-]*) ", README))
    assert shown and shown <= set(sub.choices), shown - set(sub.choices)

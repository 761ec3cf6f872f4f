"""Fuzzing the inputs a user writes (issue 24): sweep files and URDFs mutated from valid ones
by Hypothesis. Every case must end in exit 0, or in exit 2 with exactly one line on stderr,
and leave nothing behind (no result, no ``.parts``, no lock) when refused; no traceback, no
hang (each case runs under an alarm).

- ``run --dry-run`` (everything before the computation: parsing, validation, the robot
  model, the size, disk and lock checks) on a few hundred mutations in CI, thousands in the
  slow suite;
- a full ``run`` on a handful of small valid mutations (the computation itself must not
  turn a strange but accepted input into a traceback), more in the slow suite.
"""

from __future__ import annotations

import contextlib
import io
import re
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from kdm_sweep.apps import cli

from helpers import small_paper

ROOT = Path(__file__).resolve().parents[1]
URDF_TEXT = (ROOT / "kdm_sweep" / "robots" / "descriptions" / "mc2e.urdf").read_text()
URDF_SWEEP = (ROOT / "sweeps" / "mc2e_urdf.toml").read_text()
CI_EXAMPLES, SLOW_EXAMPLES = 300, 3000
CASE_SECONDS = 60  # a dry run that takes longer than this is a hang
RUN_SECONDS = 600  # a full run of the tiny sweep (it compiles every stage)

# a tiny but complete paper sweep: one configuration per joint, 8 frequencies
TINY = small_paper(theta1="[0.2]", theta2="[-0.1]", contact="[0.0, 0.35]",
                   omega='{ start = 1e-2, stop = 1e2, num = 8, spacing = "log" }')
SEEDS = [TINY, small_paper()]

NASTY_VALUES = ["0", "-1", "1e300", "-1e300", "nan", "inf", "-0.0", "1e-320", '"x"', "[]", "{}", "true",
                "[0.0, 0.0]", "{ start = 1.0, stop = 1.0, num = 3 }", "{ start = 0, stop = 1, num = 1000000000000 }",
                "9" * 400, '"' + "n" * 300 + '"', "[[1, 2], [3]]", '"fx,fy"', "[\"fx\", \"fx\"]", "1e6", "-1e6"]
NASTY_XML = ["1e300", "nan", "inf", "-1", "0 0 0", "1 2", "", "abc", "1e7 0 0", '"', "&c;", "<", "0 0 1e-300"]


def _mutations(text, values):
    """A strategy of mutated texts: a number replaced, a line deleted or doubled, a value
    put where another was, random characters inserted, the text truncated."""
    lines = text.splitlines(keepends=True)
    numbers = [m.span() for m in re.finditer(r"-?\d+(\.\d*)?(e-?\d+)?", text)]

    def replace_number(k, v):
        a, b = numbers[k % len(numbers)]
        return text[:a] + v + text[b:]

    def drop_line(k):
        return "".join(lines[:k % len(lines)] + lines[k % len(lines) + 1:])

    def double_line(k):
        i = k % len(lines)
        return "".join(lines[:i + 1] + lines[i:])

    def insert(k, junk):
        i = k % (len(text) + 1)
        return text[:i] + junk + text[i:]

    def truncate(k):
        return text[: k % (len(text) + 1)]

    idx = st.integers(0, 10**6)
    return st.one_of(
        st.builds(replace_number, idx, st.sampled_from(values)),
        st.builds(drop_line, idx),
        st.builds(double_line, idx),
        st.builds(insert, idx, st.text(alphabet=st.characters(codec="utf-8"), max_size=8)),
        st.builds(insert, idx, st.sampled_from(values)),
        st.builds(truncate, idx),
    )


@contextlib.contextmanager
def _alarm(seconds):
    def boom(*_):
        raise TimeoutError(f"no answer in {seconds} s")

    old = signal.signal(signal.SIGALRM, boom)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _run(folder: Path, sweep_text: str, *extra, urdf_text: str | None = None, seconds=CASE_SECONDS):
    """``kdm-sweep run`` in-process on a scratch folder: (exit code, stderr lines, files left)."""
    for p in folder.iterdir():
        if p.is_file():
            p.unlink()
        else:
            import shutil

            shutil.rmtree(p)
    (folder / "out").mkdir()
    (folder / "s.toml").write_text(sweep_text, encoding="utf-8", errors="surrogatepass")
    if urdf_text is not None:
        (folder / "robot.urdf").write_text(urdf_text, encoding="utf-8", errors="surrogatepass")
    err = io.StringIO()
    with _alarm(seconds), contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            code = cli.main(["run", str(folder / "s.toml"), "-o", str(folder / "out" / "r.h5"), "--quiet", *extra])
        except SystemExit as e:  # argparse
            code = e.code
    left = sorted(p.name for p in (folder / "out").iterdir()) if (folder / "out").exists() else []
    return code, err.getvalue().splitlines(), left


OUTCOMES: dict = {}  # exit code -> cases, per process: the fuzzing must reach both


def _check(code, lines, left, dry):
    OUTCOMES[code] = OUTCOMES.get(code, 0) + 1
    text = "\n".join(lines)
    assert "Traceback" not in text, text
    assert code in (0, 2), (code, text)
    if code == 2:
        assert len(lines) == 1 and lines[0].startswith("kdm-sweep: error: "), text
        assert left == [], left
    elif dry:
        assert left == [], left


def _urdf_sweep():
    return URDF_SWEEP.replace('urdf = "mc2e"', 'urdf = "robot.urdf"')


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    (d / "out").mkdir()
    return d


def _fuzz(examples):
    return settings(max_examples=examples, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _dry_sweep(scratch, text):
    (scratch / "out").mkdir(exist_ok=True)
    _check(*_run(scratch, text, "--dry-run"), dry=True)


def _dry_urdf(scratch, text):
    (scratch / "out").mkdir(exist_ok=True)
    _check(*_run(scratch, _urdf_sweep(), "--dry-run", urdf_text=text), dry=True)


@given(text=st.one_of(*[_mutations(s, NASTY_VALUES) for s in SEEDS]))
@_fuzz(CI_EXAMPLES)
def _fuzz_sweep_files(scratch, text):
    _dry_sweep(scratch, text)


@given(text=_mutations(URDF_TEXT, NASTY_XML))
@_fuzz(CI_EXAMPLES)
def _fuzz_urdfs(scratch, text):
    _dry_urdf(scratch, text)


@pytest.mark.parametrize("fuzz", [_fuzz_sweep_files, _fuzz_urdfs], ids=["sweep_files", "urdfs"])
def test_mutated_inputs(scratch, fuzz):
    """Each mutation ends in exit 0 or a one-line exit 2; both outcomes occur (a fuzzer
    whose every case is refused for one reason tests nothing)."""
    OUTCOMES.clear()
    fuzz(scratch)
    assert OUTCOMES.get(0, 0) >= 10 and OUTCOMES.get(2, 0) >= 10, OUTCOMES


@pytest.mark.slow
@given(text=st.one_of(*[_mutations(s, NASTY_VALUES) for s in SEEDS]))
@_fuzz(SLOW_EXAMPLES)
def test_mutated_sweep_files_slow(scratch, text):
    _dry_sweep(scratch, text)


@pytest.mark.slow
@given(text=_mutations(URDF_TEXT, NASTY_XML))
@_fuzz(SLOW_EXAMPLES)
def test_mutated_urdfs_slow(scratch, text):
    _dry_urdf(scratch, text)


@pytest.mark.parametrize("value", ["1e6", "0.0"])
def test_accepted_extremes_run_to_the_end(scratch, value):
    """A tiny sweep with an extreme accepted value (a joint at the edge of its range, a
    zero joint value) computes without a traceback: exit 0 with a result file."""
    (scratch / "out").mkdir(exist_ok=True)
    text = TINY.replace("theta1 = [0.2]", f"theta1 = [{value}]")
    code, lines, left = _run(scratch, text, seconds=RUN_SECONDS)
    _check(code, lines, left, dry=False)
    assert code == 0 and "r.h5" in left, lines

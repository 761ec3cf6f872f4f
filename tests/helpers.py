"""Small sweep texts shared by the tests."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PAPER = (ROOT / "sweeps" / "paper_mc2e.toml").read_text()
ONE_DOF = (ROOT / "sweeps" / "one_dof_fig1.toml").read_text()


def shrink(text: str, **repl) -> str:
    """Replace whole ``key = value`` lines of a sweep text (first match of each key)."""
    lines = text.splitlines()
    for key, value in repl.items():
        for i, line in enumerate(lines):
            if line.split("=")[0].strip() == key:
                lines[i] = f"{key} = {value}"
                break
        else:
            raise KeyError(key)
    return "\n".join(lines) + "\n"


def small_paper(**extra) -> str:
    """The shipped paper sweep on a coarse grid (same physics)."""
    kw = dict(theta1="{ start = -0.6, stop = 0.6, num = 5 }",
              theta2="{ start = -0.6, stop = 0.6, num = 4 }",
              contact="[0.0, 0.04, 0.08, 0.12, 0.2, 0.28, 0.35]",
              omega='{ start = 1e-3, stop = 1e4, num = 64, spacing = "log" }')
    kw.update(extra)
    return shrink(PAPER, **kw)

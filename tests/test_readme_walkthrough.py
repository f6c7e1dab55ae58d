"""The README's first-mission walk-through, followed verbatim as a newcomer would.

Every shell block of its "A first mission" section runs, in order, in one bash session that
starts in the checkout, with HOME a fresh folder outside it (so ``~/.local/bin/lf`` and
``~/lf-first`` are the newcomer's own); the walk-through fails if any command does. The
flight is the real SITL chain (ground station, emulated PX4, onboard service on VO).
"""

import os
import re
import subprocess
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SECTION = "## A first mission"


def walkthrough_blocks(readme: str) -> list[str]:
    """The fenced code blocks of the README's first-mission section, dedented."""
    start = readme.index(SECTION)
    end = readme.find("\n## ", start + len(SECTION))
    section = readme[start:end if end >= 0 else None]
    return [textwrap.dedent(m.group(1)) for m in re.finditer(r"^ *```\n(.*?)^ *```$", section, re.S | re.M)]


def test_the_walkthrough_has_every_step():
    blocks = walkthrough_blocks((ROOT / "README.md").read_text())
    script = "\n".join(blocks)
    for command in ("ln -sf", "cat > first.yaml", "lf plan first.yaml", "lf check first.yaml", "lf sitl first.yaml",
                    "cat flight/report.md"):
        assert command in script, command


@pytest.mark.realtime  # it flies: see tests/conftest.py
def test_a_newcomer_follows_the_walkthrough(tmp_path):
    home = tmp_path / "home"
    home.mkdir()
    script = "set -euo pipefail\n" + "\n".join(walkthrough_blocks((ROOT / "README.md").read_text()))
    env = dict(os.environ, HOME=str(home), PATH=f"{home}/.local/bin:{os.environ['PATH']}")
    r = subprocess.run(["bash", "-c", script], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-4000:]
    first = home / "lf-first"
    assert {"first.yaml", "plan.json", "reference.csv", "plan.png"} <= {p.name for p in first.iterdir()}
    assert "(satisfied)" in r.stdout  # plan, check and the flight each say so
    report = (first / "flight" / "report.md").read_text()
    assert "flown robustness" in report and "(satisfied)" in report

"""Every numbered tutorial runs in --quick mode (a tutorial that breaks fails CI)."""

import subprocess
import sys
from pathlib import Path

import pytest

TUTORIALS = sorted(Path(__file__).resolve().parent.parent.joinpath("tutorials").glob("[0-9][0-9]_*.py"))


@pytest.mark.parametrize("script", TUTORIALS, ids=[t.stem for t in TUTORIALS])
def test_tutorial_runs_in_quick_mode(script, tmp_path):
    proc = subprocess.run([sys.executable, str(script), "--quick", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert list(tmp_path.glob("*.png")), "a tutorial ends in a picture"


def test_tutorials_are_listed_in_their_readme():
    readme = (TUTORIALS[0].parent / "README.md").read_text()
    for script in TUTORIALS:
        assert script.name in readme

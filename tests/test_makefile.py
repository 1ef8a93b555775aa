"""The Makefile's targets install what they run: checked with ``make -n`` against an empty venv folder."""
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")


def dry_run(target: str, tmp_path: Path) -> str:
    """What ``make TARGET`` would run on a fresh clone (its venv not created yet)."""
    proc = subprocess.run(["make", "-n", target, f"VENV={tmp_path / 'venv'}"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.parametrize("target", ["test-slow", "docs"])
def test_a_target_that_builds_the_site_installs_the_docs_extra_first(target, tmp_path):
    commands = dry_run(target, tmp_path).splitlines()
    docs_install = [i for i, c in enumerate(commands) if "pip install" in c and ".[docs]" in c]
    assert docs_install, f"make {target} never installs the docs extra:\n" + "\n".join(commands)
    run = [i for i, c in enumerate(commands) if " -m pytest " in c or c.endswith("build_site.py")]
    assert run and docs_install[0] < run[0]


@pytest.mark.parametrize("target", ["test", "test-slow", "demo"])
def test_every_entry_target_creates_the_venv_and_installs_the_toolkit(target, tmp_path):
    out = dry_run(target, tmp_path)
    assert "-m venv" in out and '.[test]' in out

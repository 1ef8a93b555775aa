"""The toolkit as pip installs it: a wheel into a fresh environment, used from outside the repository.

The wheel carries one package, ``arl`` (the core, both stages, the benchmarks, the committed suites and
checkpoints); a command run elsewhere finds the suites and checkpoints through the package, not the
repository.
"""

from __future__ import annotations

import os
import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out),
                    str(ROOT)], check=True, capture_output=True)
    (path,) = out.glob("arl_toolkit-*.whl")
    return path


def test_the_wheel_holds_one_top_level_package_with_its_data(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {name.split("/")[0] for name in names if not name.startswith("arl_toolkit-")}
    assert tops == {"arl"}, tops
    for needed in ("arl/suites/heldout_2d.json", "arl/suites/heldout_wide_3d.json",
                   "arl/checkpoints/standard_2d_ppo-smdp-mpc_s0.pt", "arl/checkpoints/README.md"):
        assert needed in names, needed


def test_the_installed_wheel_evaluates_a_committed_suite_outside_the_repository(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=False)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    # the dependencies from this environment's site-packages (a path line: its .pth files, among them the
    # editable toolkit's, are not read), the toolkit from the wheel alone
    deps = [p for p in site.getsitepackages() if Path(p).is_dir()]
    Path(purelib, "deps.pth").write_text("\n".join(deps) + "\n")
    with zipfile.ZipFile(wheel) as archive:
        archive.extractall(purelib)
    work = tmp_path / "elsewhere"
    work.mkdir()
    environment = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = subprocess.run([str(python), "-c", "import arl.shared, arl.suites; print(arl.shared.__file__)"],
                           cwd=work, env=environment, check=True, capture_output=True, text=True).stdout
    assert Path(where.strip()).is_relative_to(purelib) and not Path(where.strip()).is_relative_to(ROOT), where
    proc = subprocess.run([str(python), "-m", "arl.shared.cli", "evaluate", "--controller", "mpc", "--suite",
                           "heldout_2d", "--episodes", "3", "--out", str(work / "eval.json")],
                          cwd=work, env=environment, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert (work / "eval.json").exists()
    assert sorted(p.name for p in work.iterdir()) == ["eval.json"], "the command wrote only what it was asked to"

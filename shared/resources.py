"""Where the toolkit's committed data is found once installed: the suites and the shipped weights.

``pip install`` puts ``suites/`` and ``checkpoints/`` into the ``arl`` package (``arl.suites``,
``arl.checkpoints``); they are read through :mod:`importlib.resources`, never by walking up from
a source file, so the same calls work in the repository, in an editable install and from a wheel.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path


def _package_dir(package: str) -> Path:
    return Path(str(resources.files(package)))


def suites_dir() -> Path:
    """The folder of the committed scenario suites (``suites/`` in the repository)."""
    return _package_dir("arl.suites")


def checkpoints_dir() -> Path:
    """The folder of the shipped checkpoints and their records (``checkpoints/`` in the repository)."""
    return _package_dir("arl.checkpoints")


def packaged_suite(name: str) -> Path | None:
    """The committed suite called ``name`` (``heldout_2d`` or ``heldout_2d.json``), or None if there is none."""
    stem = name[:-5] if name.endswith(".json") else name
    if not stem or any(c in stem for c in "/\\") or stem.startswith("."):
        return None
    path = suites_dir() / f"{stem}.json"
    return path if path.is_file() else None


def packaged_suite_names() -> list[str]:
    """The names of the committed suites, sorted."""
    return sorted(p.stem for p in suites_dir().glob("*.json"))

"""Which code and which machine made a result: the fingerprints every run, evaluation and record carries.

Two fingerprints, both plain JSON data:

* :func:`code_fingerprint`: the toolkit's version and a SHA-256 of the
  ``.py`` sources of the installed ``arl`` package (every subpackage: the core,
  both stages and the benchmarks), so it exists wherever the toolkit runs,
  with or without git. In a git checkout of the toolkit it also holds the
  commit and whether tracked files differ from it (``git_dirty``). Two results
  come from the same code exactly when their ``sources_sha256`` agree: the
  commit alone would miss uncommitted edits, and an installed copy has no commit.
* :func:`machine_fingerprint`: what decides the last bits of a floating-point
  result besides the code: the CPU (model and instruction-set flags: which
  vectorised kernels the libraries pick), the Python version and the versions
  of the numerical libraries. Closed-loop episodes (policy, MPC, simulator)
  reproduce bit for bit only where this fingerprint matches.

A training run directory holds ``provenance.json`` (:func:`record_run_segment`):
one entry per training segment, the code and machine that ran it and the step
it started from, so a run resumed from a checkpoint, or continued by other
code, says so.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

#: the distribution the toolkit is installed as
DISTRIBUTION = "arl-toolkit"
#: the subpackages of ``arl`` whose sources make the code fingerprint
PACKAGES = ("arl.shared", "arl.stage1_2d", "arl.stage2_3d", "arl.bench")
#: libraries whose versions decide floating-point results (the machine fingerprint)
LIBRARIES = ("numpy", "scipy", "torch", "pybullet", "pymunk", "osqp", "cvxpy", "gymnasium")
#: a run directory's record of the code and machine of each training segment
RUN_PROVENANCE = "provenance.json"


def toolkit_version() -> str:
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _package_dirs() -> list[tuple[str, Path]]:
    dirs = []
    for name in PACKAGES:
        try:
            module = importlib.import_module(name)
        except ImportError:  # arl.bench imports nothing optional at package level; a missing one is skipped
            continue
        dirs.extend((name, Path(p)) for p in module.__path__)
    return dirs


def sources_sha256() -> str:
    """SHA-256 over every ``.py`` file of the ``arl`` package: its dotted place and its bytes, in sorted order."""
    digest = hashlib.sha256()
    for name, root in _package_dirs():
        for path in sorted(root.rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            digest.update(f"{name}/{path.relative_to(root).as_posix()}\0".encode())
            digest.update(path.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()


def _git(root: Path, *args: str) -> str | None:
    try:
        proc = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return proc.stdout.strip() if proc.returncode == 0 else None


def git_state() -> dict[str, Any] | None:
    """``{"git_commit", "git_dirty"}`` when the toolkit runs from a git checkout of itself, else None.

    Only the checkout whose top holds the core package (``shared/``) counts: an
    installed copy inside some other repository is not that repository's commit.
    """
    core = next((root for name, root in _package_dirs() if name == "arl.shared"), None)
    if core is None:
        return None
    top = _git(core, "rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != core.resolve().parent:
        return None
    commit = _git(core, "rev-parse", "HEAD")
    status = _git(core, "status", "--porcelain", "--untracked-files=no")
    if commit is None or status is None:
        return None
    return {"git_commit": commit, "git_dirty": bool(status)}


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> dict[str, Any]:
    """``{"toolkit_version", "sources_sha256"}`` and, in a git checkout, ``git_commit`` and ``git_dirty``.

    Computed once per process: the sources do not change under a running job.
    """
    return {"toolkit_version": toolkit_version(), "sources_sha256": sources_sha256(), **(git_state() or {})}


def same_code(a: dict[str, Any] | None, b: dict[str, Any] | None) -> bool:
    """True when two code fingerprints name the same sources (a missing fingerprint is never the same)."""
    return bool(a) and bool(b) and a.get("sources_sha256") is not None \
        and a.get("sources_sha256") == b.get("sources_sha256")


def describe_code(fingerprint: dict[str, Any] | None) -> str:
    """One line: ``arl-toolkit 0.1.0, sources 1a2b3c4d5e6f (git 0123abcd, clean)``."""
    if not fingerprint:
        return "unknown code (no fingerprint recorded)"
    text = f"{DISTRIBUTION} {fingerprint.get('toolkit_version', '?')}, sources {fingerprint.get('sources_sha256', '?')[:12]}"
    if fingerprint.get("git_commit"):
        text += f" (git {fingerprint['git_commit'][:8]}{', uncommitted changes' if fingerprint.get('git_dirty') else ''})"
    return text


# -- the machine --------------------------------------------------------------------------------------
def _cpuinfo() -> dict[str, str]:
    """The first processor's fields of /proc/cpuinfo (Linux), else {}."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return {}
    fields: dict[str, str] = {}
    for line in text.split("\n\n", 1)[0].splitlines():
        key, sep, value = line.partition(":")
        if sep:
            fields.setdefault(key.strip(), value.strip())
    return fields


def _library_version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.lru_cache(maxsize=1)
def machine_fingerprint() -> dict[str, Any]:
    """CPU model, its instruction-set flags (hashed), architecture and core count, OS, Python, library versions."""
    info = _cpuinfo()
    flags = info.get("flags") or info.get("Features") or ""
    return {
        "cpu_model": info.get("model name") or info.get("Model") or platform.processor() or platform.machine(),
        "cpu_flags_sha256": hashlib.sha256(" ".join(sorted(flags.split())).encode()).hexdigest()[:16] if flags else None,
        "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "system": platform.system(),
        "python": platform.python_version(),
        "libraries": {name: _library_version(name) for name in LIBRARIES},
    }


#: the machine fields that decide floating-point results (the core count does not: one thread per process)
NUMERIC_FIELDS = ("cpu_model", "cpu_flags_sha256", "machine", "system", "python", "libraries")


def same_machine(a: dict[str, Any] | None, b: dict[str, Any] | None) -> bool:
    """True when two machine fingerprints agree on every field that decides the last bits of a result."""
    return bool(a) and bool(b) and all(a.get(k) == b.get(k) for k in NUMERIC_FIELDS)


def machine_differences(a: dict[str, Any] | None, b: dict[str, Any] | None) -> list[str]:
    """The numeric fields (``libraries.torch``, ``cpu_model``, ...) in which two machine fingerprints differ."""
    a, b = a or {}, b or {}
    out = []
    for key in NUMERIC_FIELDS:
        x, y = a.get(key), b.get(key)
        if isinstance(x, dict) or isinstance(y, dict):
            x, y = x or {}, y or {}
            out += [f"{key}.{k}" for k in sorted(set(x) | set(y)) if x.get(k) != y.get(k)]
        elif x != y:
            out.append(key)
    return out


def describe_machine(fingerprint: dict[str, Any] | None) -> str:
    """One line: ``AMD EPYC, 2 cores, Linux x86_64, Python 3.11.9, torch 2.5.1, ...``."""
    if not fingerprint:
        return "unknown machine"
    libs = ", ".join(f"{k} {v}" for k, v in (fingerprint.get("libraries") or {}).items() if v)
    return (f"{fingerprint.get('cpu_model')}, {fingerprint.get('cpu_count')} cores, {fingerprint.get('system')} "
            f"{fingerprint.get('machine')}, Python {fingerprint.get('python')}, {libs}")


# -- a run directory -------------------------------------------------------------------------------
def read_run_provenance(run_dir: str | Path) -> dict[str, Any] | None:
    """The run's ``provenance.json`` (``{"segments": [...]}``), or None for a run made before it existed."""
    try:
        data = json.loads((Path(run_dir) / RUN_PROVENANCE).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("segments"), list) else None


def record_run_segment(run_dir: str | Path, start_timesteps: int) -> dict[str, Any]:
    """Append this training segment (code, machine, command line, the step it starts at) to ``provenance.json``."""
    path = Path(run_dir) / RUN_PROVENANCE
    data = read_run_provenance(run_dir) or {"segments": []}
    if start_timesteps == 0:
        data["segments"] = []  # a fresh start: earlier segments' weights are gone
    data["segments"].append({"start_timesteps": int(start_timesteps), "code": code_fingerprint(),
                             "machine": machine_fingerprint(), "argv": list(sys.argv)})
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(data, indent=1) + "\n")
    tmp.replace(path)
    return data


def resumed_at(provenance: dict[str, Any] | None) -> list[int]:
    """The steps at which a run was resumed from a checkpoint (empty: trained in one session)."""
    return [int(s["start_timesteps"]) for s in (provenance or {}).get("segments", []) if s.get("start_timesteps")]

"""The trained weights that ship with the toolkit (``checkpoints/``), and the check that they reproduce.

Each shipped checkpoint ``checkpoints/<name>.pt`` has a record ``<name>.json``
beside it: the command that trained it, and the per-scenario outcome of its
deterministic policy on a small slice of the held-out suite (the first
``PER_KIND`` scenarios of each kind). :func:`reproduce` runs that slice again;
``tests/test_shipped_checkpoints.py`` asserts that the outcomes are the same,
scenario by scenario. The full held-out figures are in ``checkpoints/README.md``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from arl.shared.errors import ToolkitError
from arl.shared.resources import checkpoints_dir

#: where the shipped checkpoints live (``checkpoints/`` in the repository, ``arl.checkpoints`` installed)
CHECKPOINT_DIR = checkpoints_dir()
#: scenarios per scene kind in the reproduction slice
PER_KIND = 2


def slice_of(suite_path: str | Path, stage: str, per_kind: int = PER_KIND) -> list:
    """The first ``per_kind`` scenarios of every kind in the suite, in the suite's order."""
    from arl.shared.task.scenario import load_suite_for_stage

    taken: dict[str, int] = {}
    out = []
    for scenario in load_suite_for_stage(suite_path, stage):
        if taken.get(scenario.group, 0) < per_kind:
            taken[scenario.group] = taken.get(scenario.group, 0) + 1
            out.append(scenario)
    return out


def reproduce(checkpoint: str | Path, suite_path: str | Path, per_kind: int = PER_KIND) -> dict[str, Any]:
    """Evaluate the checkpoint's deterministic policy on the slice: ``{scenario: {success, collided, steps}}``."""
    from arl.shared.runs.agents import controller_for_agent, load_agent
    from arl.shared.runs.evaluation import evaluate

    agent, config = load_agent(checkpoint)
    controller = controller_for_agent(agent, config)
    results = evaluate(controller, slice_of(suite_path, config.stage, per_kind), config.env, config.stage)
    return {e["scenario"]: {"success": bool(e["success"]), "collided": bool(e["collided"]), "steps": int(e["steps"])}
            for e in results["episodes"]}


def record(checkpoint: str | Path, suite_path: str | Path, command: str) -> Path:
    """Write the checkpoint's record (``<name>.json``) beside it."""
    checkpoint = Path(checkpoint)
    if not checkpoint.is_file():
        raise ToolkitError(f"{checkpoint}: no such checkpoint file")
    out = checkpoint.with_suffix(".json")
    data = {"checkpoint": checkpoint.name, "command": command, "suite": str(suite_path), "per_kind": PER_KIND,
            "episodes": reproduce(checkpoint, suite_path)}
    out.write_text(json.dumps(data, indent=1) + "\n")
    return out


def shipped() -> list[Path]:
    """The shipped checkpoint files."""
    return sorted(CHECKPOINT_DIR.glob("*.pt"))

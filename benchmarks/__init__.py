"""The speed and memory benchmarks (``arl bench ...``); each module is also a script.

``--json FILE`` writes a benchmark's figures with what made them (:func:`write_json`): the command,
the machine fingerprint (CPU model, core count, library versions) and the code fingerprint, so a
figure in the README can name the hardware it was measured on and the code it measured.
"""

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def outcome_counts(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Successes, collisions and episodes of an evaluation, and ``[successes, episodes]`` per scene kind."""
    kinds: dict[str, list[bool]] = {}
    for e in episodes:
        kinds.setdefault(e["group"], []).append(e["success"])
    return {"success": sum(e["success"] for e in episodes), "collision": sum(e["collided"] for e in episodes),
            "n": len(episodes), "by_kind": {k: [sum(v), len(v)] for k, v in kinds.items()}}


def at_least_one(text: str) -> int:
    """argparse type of a count (steps, repeats, rounds, episodes): a whole number >= 1, else a usage error."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def write_json(path: str | Path, benchmark: str, figures: Any, argv: list[str] | None = None) -> Path:
    """Write ``{"benchmark", "command", "machine", "code", "load_average", "figures"}`` to ``path`` (atomically).

    ``argv``: the benchmark's own arguments (default: this process's), kept as the
    ``arl bench`` command that reproduces the file. ``load_average``: the machine's
    1-minute load when the benchmark ended (Unix), since other work on the same
    cores slows every figure down.
    """
    import os

    from arl.shared.runs.provenance import code_fingerprint, machine_fingerprint

    args = list(sys.argv[1:] if argv is None else argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    data = {"benchmark": benchmark, "command": " ".join(["arl", "bench", benchmark, *args]),
            "machine": machine_fingerprint(), "code": code_fingerprint(), "load_average": load, "figures": figures}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(data, indent=1, default=float) + "\n")
    tmp.replace(path)
    return path

"""Checkpoints: weights plus plain data, loaded with ``torch.load(weights_only=True)``.

A checkpoint holds the agent's tensors (policy, optimizer), and as plain
Python data (numbers, strings, lists, dicts, tensors) the config, counters,
RNG states and normaliser statistics. Loading a file never runs code from it:
a checkpoint with a pickled object in it is refused.
"""

from __future__ import annotations

import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from arl.shared.errors import ToolkitError
from arl.shared.rl.ppo import PPOAgent
from arl.shared.runs.config import TrainConfig


def plain_data(value: Any) -> Any:
    """``value`` with numpy arrays and scalars turned into tensors, lists and Python numbers (safe to load)."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: plain_data(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_data(v) for v in value]
    return value


def rng_state() -> dict[str, Any]:
    """torch, numpy and Python RNG states as plain data."""
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": [name, torch.from_numpy(keys.astype(np.int64)), int(pos), int(has_gauss), float(cached)],
            "python": [version, list(internal), gauss]}


def restore_rng(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    name, keys, pos, has_gauss, cached = state["numpy"]
    np.random.set_state((name, np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss), float(cached)))
    version, internal, gauss = state["python"]
    random.setstate((version, tuple(internal), gauss))


CHECKPOINT_FORMAT = "arl-checkpoint-1"


def save_checkpoint(path: Path, agent: PPOAgent, config: TrainConfig, counters: dict[str, int],
                    extra: dict[str, Any] | None = None) -> None:
    """Write weights, optimizer, normaliser statistics, RNG states, counters and config to ``path``."""
    state = plain_data({"format": CHECKPOINT_FORMAT, "algo": config.algo, "config": config.to_dict(),
                        "agent": agent.state_dict(), **counters, "rng": rng_state(), **(extra or {})})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    torch.save(state, tmp)
    tmp.replace(path)  # atomic: an interrupted save never leaves a half-written latest.pt


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint file, or a run directory's ``checkpoints/latest.pt``; clear errors otherwise."""
    path = Path(path)
    if path.is_dir():
        candidate = path / "checkpoints" / "latest.pt"
        if not candidate.exists():
            raise ToolkitError(f"{path} is not a training run with checkpoints (no checkpoints/latest.pt); "
                               "pass a run directory written by `arl train` or a .pt file")
        path = candidate
    if not path.exists():
        raise ToolkitError(f"checkpoint {path} does not exist; pass a .pt file or a run directory")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "global" in str(err).lower():  # the weights-only unpickler met a class or function to import
            raise ToolkitError(f"checkpoint {path} holds a pickled Python object, not only weights and plain "
                               "data; refusing to load it (loading could run code from the file)") from None
        raise ToolkitError(f"checkpoint {path} is corrupt or not a torch file (UnpicklingError); "
                           "use another checkpoint from the run's checkpoints/ directory") from None
    except Exception as err:  # torch raises many types for a truncated or foreign file
        raise ToolkitError(f"checkpoint {path} is corrupt or not a torch file ({type(err).__name__}); "
                           "use another checkpoint from the run's checkpoints/ directory") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ToolkitError(f"{path} is not an ARL Toolkit checkpoint (expected format {CHECKPOINT_FORMAT})")
    if not isinstance(state.get("config"), dict):
        raise ToolkitError(f"checkpoint {path} has no config; it cannot be rebuilt (use a checkpoint written "
                           "by `arl train`)")
    state["path"] = str(path)
    return state



"""Checkpoints: weights plus plain data, loaded with ``torch.load(weights_only=True)``.

A checkpoint holds the agent's tensors (policy, optimizer), and as plain
Python data (numbers, strings, lists, dicts, tensors) the config, counters,
RNG states and normaliser statistics. Loading a file never runs code from it:
a checkpoint with a pickled object in it is refused, and so is one whose
config names a module for gymnasium to import (:mod:`arl.shared.runs.env_ids`).

What a loaded checkpoint holds is checked before anything uses it
(:func:`check_checkpoint`): the agent a dict of weights, every number and
tensor finite (a NaN weight evaluates to NaN rewards), the counters whole
numbers >= 0, the observation normaliser's statistics of the size the run's
observation has, the RNG states ones the generators accept. Each problem is one
line naming the file and the field.
"""

from __future__ import annotations

import math
import pickle
import random
from pathlib import Path
from typing import Any

import numpy as np
import torch

from arl.shared.errors import ToolkitError
from arl.shared.files import atomic_path
from arl.shared.rl.ppo import PPOAgent
from arl.shared.runs.config import TrainConfig
from arl.shared.runs.env_ids import check_env_id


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
    with atomic_path(path) as tmp:   # an interrupted save never leaves a half-written latest.pt
        torch.save(state, tmp)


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
    if not path.is_file():
        raise ToolkitError(f"checkpoint {path} is not a regular file; pass a .pt file or a run directory")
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
    check_env_id(state["config"].get("env_id"), f"checkpoint {path}: field 'config.env_id'")
    check_checkpoint(state, str(path))
    state["path"] = str(path)
    return state


#: the counters every checkpoint holds
COUNTERS = ("timesteps", "episodes", "updates")


def _first_non_finite(value: Any, key: str) -> str | None:
    """The dotted name of the first NaN or infinite number or tensor entry in ``value``, else None."""
    if isinstance(value, torch.Tensor):
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            return key
        return None
    if isinstance(value, float):
        return None if math.isfinite(value) else key
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = ((f"[{i}]", v) for i, v in enumerate(value))
    else:
        return None
    for name, item in items:
        found = _first_non_finite(item, f"{key}{name}" if str(name).startswith("[") else f"{key}.{name}")
        if found is not None:
            return found
    return None


def _shape(value: Any) -> tuple[int, ...] | None:
    return tuple(value.shape) if isinstance(value, (torch.Tensor, np.ndarray)) else None


def check_checkpoint(state: dict[str, Any], source: str) -> None:
    """Refuse, in one line naming ``source`` and the field, a checkpoint whose contents cannot be used."""
    def fail(fieldname: str, problem: str) -> ToolkitError:
        return ToolkitError(f"checkpoint {source}: field {fieldname!r}: {problem}; use another checkpoint of "
                            "the run (checkpoints/) or one written by `arl train`")

    for name in COUNTERS:
        value = state.get(name)
        if not _whole(value):
            raise fail(name, f"must be a whole number >= 0, got {repr(value)[:40]}")
    agent = state.get("agent")
    if not isinstance(agent, dict):
        raise fail("agent", f"must be the agent's weights (a dict), got {type(agent).__name__}")
    for part in ("policy", "optimizer", "obs_rms"):
        if not isinstance(agent.get(part), dict):
            raise fail(f"agent.{part}", f"must be a dict, got {type(agent.get(part)).__name__}")
    for part, value in agent["policy"].items():
        if not isinstance(value, torch.Tensor):
            raise fail(f"agent.policy.{part}", f"must be a tensor, got {type(value).__name__}")
    bad = _first_non_finite({k: v for k, v in state.items() if k != "config"}, "")
    if bad is not None:
        raise fail(bad.lstrip("."), "holds NaN or infinite values")
    rms = agent["obs_rms"]
    if rms:   # empty when the run does not normalise observations
        mean, var = _shape(rms.get("mean")), _shape(rms.get("var"))
        if mean is None or len(mean) != 1 or var != mean:
            raise fail("agent.obs_rms", f"mean and var must be vectors of one size, got shapes {mean} and {var}")
        expected = _observation_size(state["config"])
        if expected is not None and mean != (expected,):
            raise fail("agent.obs_rms.mean", f"has {mean[0]} values: it was trained on observations of size "
                       f"{mean[0]}, the env of its config gives {expected} (the observation holds the joint "
                       "configuration and the time left since); train it again")
        if bool((torch.as_tensor(rms["var"]) < 0).any()):
            raise fail("agent.obs_rms.var", "holds negative variances")
        count = rms.get("count")
        if isinstance(count, bool) or not isinstance(count, (int, float)) or count < 0:
            raise fail("agent.obs_rms.count", f"must be a number >= 0, got {repr(count)[:40]}")
    _check_rng(state.get("rng"), fail)
    _check_extras(state, fail)


def _observation_size(config: dict[str, Any]) -> int | None:
    """The observation size of a stage run's config (None for a gymnasium env or a config that is not one)."""
    from arl.shared.task.observation import observation_size
    from arl.shared.world.stages import get_stage

    if config.get("env_id") is not None:
        return None
    env = config.get("env") if isinstance(config.get("env"), dict) else {}
    try:
        spec = get_stage(config.get("stage", "2d"))
        return observation_size(spec.dim, bool(env.get("extended_obs", True)), spec.n_joints)
    except (ToolkitError, TypeError):
        return None   # the config's own check (TrainConfig.from_dict) names what is wrong


def _whole(value: Any, low: int = 0, high: int = 2**63 - 1) -> bool:
    return not isinstance(value, bool) and isinstance(value, int) and low <= value <= high


def _check_extras(state: dict[str, Any], fail) -> None:
    """The reward scaler's statistics and the curriculum's position, when the run has them."""
    scaler = state.get("reward_scaler")
    if scaler is not None:
        if not isinstance(scaler, dict):
            raise fail("reward_scaler", f"must be a dict, got {type(scaler).__name__}")
        for key in ("mean", "var", "count"):
            value = scaler.get(key)
            if isinstance(value, bool) or not isinstance(value, (int, float, torch.Tensor)):
                raise fail(f"reward_scaler.{key}", f"must be a number, got {repr(value)[:40]}")
            if key != "mean" and bool(torch.as_tensor(value).lt(0).any()):
                raise fail(f"reward_scaler.{key}", "must be >= 0")
    curriculum = state.get("curriculum")
    if curriculum is not None:
        levels = (state["config"].get("curriculum") or {}).get("levels") if isinstance(
            state["config"].get("curriculum"), dict) else None
        top = len(levels) - 1 if isinstance(levels, list) and levels else 2**31
        if not isinstance(curriculum, dict):
            raise fail("curriculum", f"must be a dict, got {type(curriculum).__name__}")
        if not _whole(curriculum.get("stage_index"), 0, top):
            raise fail("curriculum.stage_index", f"must be a level index 0..{top}, got "
                                                 f"{repr(curriculum.get('stage_index'))[:40]}")
        if not _whole(curriculum.get("episodes_at_level")):
            raise fail("curriculum.episodes_at_level", "must be a whole number >= 0")
        recent = curriculum.get("recent")
        if not isinstance(recent, list) or not all(isinstance(x, bool) for x in recent):
            raise fail("curriculum.recent", "must be a list of true/false episode outcomes")


def _check_rng(rng: Any, fail) -> None:
    """The saved RNG states are ones torch, numpy and Python accept (tried on fresh generators)."""
    if not isinstance(rng, dict):
        raise fail("rng", f"must be the RNG states (a dict), got {type(rng).__name__}")
    try:
        torch.Generator().set_state(rng["torch"])
    except Exception:  # noqa: BLE001 - torch raises several types for a foreign state
        raise fail("rng.torch", "is not a torch RNG state") from None
    try:
        name, keys, pos, has_gauss, cached = rng["numpy"]
        np.random.RandomState().set_state((name, np.asarray(keys, dtype=np.uint32), int(pos), int(has_gauss),
                                           float(cached)))
    except Exception:  # noqa: BLE001
        raise fail("rng.numpy", "is not a numpy RNG state") from None
    try:
        version, internal, gauss = rng["python"]
        random.Random().setstate((version, tuple(internal), gauss))
    except Exception:  # noqa: BLE001
        raise fail("rng.python", "is not a Python RNG state") from None


#: the files of a run folder that only `arl train` writes (a run cannot make them again)
RUN_FILES = ("config.json", "progress.csv", "eval.json", "promotion.json")


def is_run_folder(folder: Path) -> bool:
    """A training run's folder: ``config.json`` beside ``progress.csv`` or ``checkpoints/``."""
    return (folder / "config.json").is_file() and ((folder / "progress.csv").is_file()
                                                   or (folder / "checkpoints").is_dir())


def run_file_owner(path: str | Path) -> Path | None:
    """The run folder whose own file ``path`` would be (``config.json``, ``progress.csv``, ``eval.json``,
    ``promotion.json``, anything under ``checkpoints/`` or ``tensorboard/``), else None.

    Another command writing there would overwrite what only training can make.
    """
    path = Path(path).resolve()
    for folder in path.parents:
        if is_run_folder(folder):
            inside = path.relative_to(folder).parts
            owned = (len(inside) == 1 and inside[0] in RUN_FILES) or inside[0] in ("checkpoints", "tensorboard")
            return folder if owned else None
    return None

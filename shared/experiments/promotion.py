"""Promotion: start a 3D run from a trained 2D run (the paper's staged pipeline, section VII).

The paper develops on a 2D arm and then moves to the 3D KUKA with "the same
core promoted unchanged". This module makes that a command::

    arl promote RUN_2D --out runs/NAME [--timesteps N] [--from-scratch]

The new run inherits the 2D run's resolved config -- PPO hyperparameters,
reward weights, options, hybrid/MPC settings, curriculum, seed -- with the
stage switched to ``"3d"`` and the 3D preset's timesteps (or ``--timesteps``),
and its networks start from the 2D weights lifted to 3D. ``--from-scratch``
makes the control run: the same config and seed, fresh weights.

The lift: z = 0 embeds the 2D task in the 3D one
-------------------------------------------------
Every 2D vector block of the observation (``ee``, each obstacle slot, ``goal``,
``ee_velocity``; with ``extended_obs`` also ``goal_rel``, each ``obstacle_rel``
and obstacle velocity) becomes the 3D block with z = 0; the scalar blocks
(``mask``, ``radii``, ``time_left``) map one to one, and the planar arm's three
joints feed the KUKA's first three joint inputs (joint 1, the base turn, is the
same joint on both arms; the others have no counterpart, and PPO must relearn
what they mean). :func:`observation_index_map` gives, for
every 2D index, its 3D index (matched by the labels of
:func:`arl.shared.task.observation.observation_labels`), e.g. in the plain layout::

    2D  ee_x ee_y | o0_x o0_y | o1_x o1_y | o2_x o2_y | g_x g_y | v_x v_y | m0 m1 m2    (15)
    3D  ee_x ee_y ee_z | o0_x o0_y o0_z | ... | g_x g_y g_z | v_x v_y v_z | m0 m1 m2   (21)

The weights are initialised so that the lifted network computes exactly the 2D
network's function on z = 0 inputs:

=============================  ==========================================================
part                           3D initialisation
=============================  ==========================================================
observation normaliser         2D mean/var at the mapped indices; z entries mean 0, var 1
                               (so a raw z = 0 normalises to exactly 0); count carried over
input layers (every Linear     2D columns at the mapped indices; the columns of the new z
that reads the observation)    inputs are 0 (z cannot change the output until PPO trains them)
flat actor head (mean)         x, y rows copied; the z row and its bias are 0 (mean_z = 0)
flat ``log_std``               x, y copied; z = the mean of the 2D log-stds
options actor heads (per       x, y rows of the parameter head copied, z row 0 (param_z = 0);
option, continuous mode)       ``log_stds[o, z]`` = mean of option o's 2D log-stds
hidden layers, critic heads,   copied unchanged (their shapes do not depend on the dimension)
option selector's output,
duration head
=============================  ==========================================================

Inputs: "input layers" are ``bodies.0`` of :class:`~arl.shared.rl.networks.ActorCritic`
(the actor's and the critic's first layers, stacked; ``backbone.0`` with a shared backbone)
and ``backbone.0`` and ``selector.0`` of
:class:`~arl.shared.rl.networks.OptionsActorCritic`. In the discrete options mode
the parameter heads have size 1 in both stages and are copied unchanged.

So on a z = 0 observation the lifted agent's action mean (x, y), log-stds,
value, option logits and duration logits equal the 2D agent's (to float
rounding; ``tests/test_promotion.py`` checks this at 1e-6). Off the plane the
z inputs are ignored and the z action is 0 at first: the promoted agent starts
as the 2D reacher acting in the arm's xy projection, and PPO must learn the
rest. Whether that start helps is an empirical question
(``benchmarks/bench_promote.py``).

Also carried over: the reward scaler's statistics (the critic was fit to
rewards on that scale). Not carried over: the optimizer state (the shapes
changed; Adam starts fresh), the curriculum position (the 3D run starts at the
curriculum's first level), counters (timesteps start at 0), RNG states (seeded
from ``config.seed`` like any new run) and the 2D world's physics settings
(``env.world`` is stage-specific).

The run directory is a normal one, plus ``promotion.json`` (provenance):
``checkpoints/step_00000000.pt`` holds the lifted (or fresh) agent, training
resumes from it, and ``arl train --out DIR --resume`` / ``arl evaluate --stage
3d --controller ALGO --checkpoint DIR`` work as on any run.
"""

from __future__ import annotations

import json
import random
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from arl.shared.errors import ToolkitError
from arl.shared.files import write_json
from arl.shared.rl.networks import OptionsActorCritic
from arl.shared.task.observation import observation_labels
from arl.shared.world.stages import get_stage

AXES = "xyz"


# -- index maps -----------------------------------------------------------------------------
def _labels(stage: str, extended: bool) -> list[str]:
    spec = get_stage(stage)
    return observation_labels(spec.dim, extended, spec.n_joints)


def observation_index_map(extended: bool = False, stage_from: str = "2d", stage_to: str = "3d") -> np.ndarray:
    """For each index of the ``stage_from`` observation, its index in the ``stage_to`` observation.

    Matched by label (``ee_x`` -> ``ee_x``, ``mask0`` -> ``mask0``, ``joint0_sin`` -> ``joint0_sin``); the
    ``stage_to`` indices not in the map are the new entries (the z axes, the joints the 2D arm lacks).
    """
    labels_to = {label: i for i, label in enumerate(_labels(stage_to, extended))}
    return np.array([labels_to[label] for label in _labels(stage_from, extended)])


def new_observation_indices(extended: bool = False, stage_from: str = "2d", stage_to: str = "3d") -> np.ndarray:
    """The indices of the ``stage_to`` observation that have no ``stage_from`` counterpart."""
    n_to = len(_labels(stage_to, extended))
    return np.setdiff1d(np.arange(n_to), observation_index_map(extended, stage_from, stage_to))


def embed_observation(obs: np.ndarray, extended: bool = False, stage_from: str = "2d",
                      stage_to: str = "3d") -> np.ndarray:
    """A 2D observation (or batch) as the 3D observation with z = 0 and the joints the 2D arm lacks at 0."""
    obs = np.asarray(obs)
    out = np.zeros((*obs.shape[:-1], len(_labels(stage_to, extended))), dtype=obs.dtype)
    out[..., observation_index_map(extended, stage_from, stage_to)] = obs
    return out


# -- the lift of one policy -------------------------------------------------------------------
def _input_layers(policy) -> list[str]:
    """Names of the Linear layers that read the observation."""
    if isinstance(policy, OptionsActorCritic):
        return ["backbone.0", "selector.0"]
    return ["backbone.0"] if policy.shared_backbone else ["bodies.0"]


def _action_layers(policy) -> list[str]:
    """Names of the Linear layers whose output rows are action (or option-parameter) axes."""
    if isinstance(policy, OptionsActorCritic):
        return [f"actor_heads.{k}.0" for k in range(policy.num_options)] if policy.continuous else []
    return ["actor_head"] if policy.shared_backbone else ["heads"]


def _stacked(policy) -> bool:
    """Whether the flat policy's layers are :class:`~arl.shared.rl.fast.StackedLinear` (weight ``(2, in, out)``)."""
    return not isinstance(policy, OptionsActorCritic) and not policy.shared_backbone


def lift_policy_state(state_2d: dict[str, torch.Tensor], policy_3d, obs_map: np.ndarray,
                      act_map: np.ndarray) -> dict[str, torch.Tensor]:
    """The 3D policy's ``state_dict`` from the 2D one (the table in the module docstring).

    ``obs_map[i]`` is the 3D index of 2D observation index ``i``; ``act_map``
    likewise for the action (or option-parameter) axes. Every tensor the table
    does not name must have the same shape in both stages.
    """
    target = policy_3d.state_dict()
    inputs, actions = set(_input_layers(policy_3d)), set(_action_layers(policy_3d))
    stacked = _stacked(policy_3d)
    out: dict[str, torch.Tensor] = {}
    obs_idx, act_idx = torch.as_tensor(obs_map), torch.as_tensor(act_map)
    for name, like in target.items():
        if name not in state_2d:
            raise ToolkitError(f"the 2D checkpoint has no tensor {name!r}; it comes from another network layout")
        old = state_2d[name].detach().clone()
        layer, _, kind = name.rpartition(".")
        new = torch.zeros_like(like)
        if stacked and layer in inputs and kind == "weight":
            new[:, obs_idx, :] = old                   # (2, in, out): zero input rows for z
        elif stacked and layer in actions:
            new[0][..., act_idx] = old[0]              # the actor's mean columns; mean_z = 0
            new[1][..., 0] = old[1][..., 0]            # the critic's V column (the rest is zero padding)
        elif layer in inputs and kind == "weight":
            new[:, obs_idx] = old                      # zero columns for the z inputs
        elif layer in actions and kind == "weight":
            new[act_idx, :] = old                      # zero rows: mean_z = 0 (tanh(0) = 0 too)
        elif layer in actions and kind == "bias":
            new[act_idx] = old
        elif name == "log_std" and old.shape != like.shape:
            new[:] = old.mean()                        # the new axis copies the mean log-std
            new[act_idx] = old
        elif name == "log_stds" and old.shape != like.shape:
            new[:] = old.mean(dim=1, keepdim=True)     # per option
            new[:, act_idx] = old
        elif old.shape == like.shape:
            new = old
        else:
            raise ToolkitError(f"cannot lift {name!r} from shape {tuple(old.shape)} to {tuple(like.shape)}")
        out[name] = new
    return out


def lift_normalizer_state(state_2d: dict[str, Any], obs_map: np.ndarray, obs_dim_3d: int) -> dict[str, Any]:
    """The observation normaliser's statistics in 3D: mapped entries copied, z entries mean 0 / var 1."""
    if not state_2d:  # observation normalisation off (IdentityNormalizer)
        return {}
    mean, var = np.zeros(obs_dim_3d), np.ones(obs_dim_3d)
    mean[obs_map] = np.asarray(state_2d["mean"])
    var[obs_map] = np.asarray(state_2d["var"])
    return {**state_2d, "mean": mean, "var": var}


def action_index_map(algo: str, continuous: bool = True) -> np.ndarray:
    """3D indices of the 2D action axes: x, y -> x, y (identity on the first two axes).

    In the options' discrete mode the (unused) parameter head has size 1 in
    both stages and nothing is lifted, so the map is empty.
    """
    if algo != "ppo" and not continuous:
        return np.zeros(0, dtype=int)
    return np.arange(2)


# -- a promoted run -----------------------------------------------------------------------------
def promoted_config(config_2d, timesteps: int | None = None):
    """The 3D run's TrainConfig: the 2D run's, with the stage switched and the 3D preset's settings.

    The 3D preset of the same name as the 2D run's (``quick`` -> the 3D quick
    preset; ``quick`` when the 2D run names none) supplies the timesteps (unless
    ``timesteps`` is given) and the learning rate: the 3D quick preset's notes
    measure that the 2D rate (1e-3) makes flat PPO collapse in 3D.
    ``env.world`` (the 2D world's physics kwargs) is dropped.
    """
    from arl.shared.runs.config import PRESETS, make_preset

    preset = config_2d.preset if config_2d.preset in PRESETS else "quick"
    preset_3d = make_preset(preset, config_2d.algo, "3d")
    total = timesteps if timesteps is not None else preset_3d.total_timesteps
    if total < 1:
        raise ToolkitError(f"--timesteps must be >= 1, got {total}")
    return replace(config_2d, stage="3d", total_timesteps=int(total), env=replace(config_2d.env, world={}),
                   ppo=replace(config_2d.ppo, learning_rate=preset_3d.ppo.learning_rate))


def _check_source(state: dict[str, Any], source: Path):
    from arl.shared.runs.config import TrainConfig

    config = TrainConfig.from_dict(state["config"], f"{source} (config)")
    if config.env_id is not None:
        raise ToolkitError(f"{source} was trained on {config.env_id}, not on the 2D reaching stage; "
                           "promote a run made with `arl train --stage 2d`")
    if config.stage != "2d":
        raise ToolkitError(f"{source} is a stage-{config.stage} run; `arl promote` lifts 2D runs to 3D "
                           "(continue a 3D run with `arl train --out DIR --resume`)")
    return config


def start_promoted_run(run_2d: str | Path, out: str | Path, timesteps: int | None = None,
                       from_scratch: bool = False) -> tuple[Path, dict[str, Any]]:
    """Create the 3D run directory ``out`` from the 2D run ``run_2d`` without training it.

    Writes ``config.json``, ``promotion.json`` and ``checkpoints/step_00000000.pt``
    (= ``latest.pt``); ``arl.shared.runs.training.train(None, out, resume=True)`` then
    trains it. Returns ``(out, provenance)``.
    """
    from arl.shared.runs.agents import build_agent
    from arl.shared.runs.checkpoints import read_checkpoint, save_checkpoint
    from arl.shared.runs.vector_env import make_env

    source = Path(run_2d)
    if not source.exists():
        raise ToolkitError(f"{source} does not exist; pass a 2D run directory written by `arl train --stage 2d`")
    state = read_checkpoint(source)
    config_2d = _check_source(state, source)
    out = Path(out)
    if (out / "progress.csv").exists() or (out / "checkpoints" / "latest.pt").exists():
        raise ToolkitError(f"{out} already holds a run; continue it with `arl train --out {out} --resume` "
                           "or choose another --out")
    config = promoted_config(config_2d, timesteps)

    # seed exactly as train() does for a new run (one thread too: orthogonal init's QR gives
    # other last digits with two), so the from-scratch run starts where `arl train` would
    torch.set_num_threads(1)
    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    env = make_env(config)
    try:
        agent = build_agent(config, env.observation_space, env.action_space)
    finally:
        env.close()
    extended = bool(config.env.extended_obs)
    obs_map = observation_index_map(extended)
    extra: dict[str, Any] = {}
    if not from_scratch:
        source_agent = state["agent"]
        act_map = action_index_map(config.algo, config.options.mode == "continuous")
        lifted = lift_policy_state(source_agent["policy"], agent.policy, obs_map, act_map)
        agent.policy.load_state_dict(lifted)
        agent.obs_rms.load_state_dict(lift_normalizer_state(source_agent["obs_rms"], obs_map, agent.obs_dim))
        agent._snapshot = None
        if "reward_scaler" in state:
            extra["reward_scaler"] = state["reward_scaler"]
    counters = {"timesteps": 0, "episodes": 0, "updates": 0}
    ckpt = out / "checkpoints"
    save_checkpoint(ckpt / "step_00000000.pt", agent, config, counters, extra)
    save_checkpoint(ckpt / "latest.pt", agent, config, counters, extra)
    write_json(out / "config.json", config.to_dict(), indent=2)
    provenance = {
        "promoted_from": str(source.resolve()),
        "checkpoint": str(Path(state["path"]).resolve()),
        "source_timesteps": int(state.get("timesteps", 0)),
        "source_stage": config_2d.stage,
        "algo": config.algo,
        "seed": config.seed,
        "from_scratch": bool(from_scratch),
        "weights": "fresh (control run)" if from_scratch else "lifted from 2D with z = 0 (arl.shared.experiments.promotion)",
        "observation_index_map": obs_map.tolist(),
        "new_observation_indices": new_observation_indices(extended).tolist(),
    }
    write_json(out / "promotion.json", provenance, indent=2)
    return out, provenance


def read_provenance(run: str | Path) -> dict[str, Any] | None:
    """A run's ``promotion.json`` (None for a run that was not promoted)."""
    path = Path(run) / "promotion.json"
    return json.loads(path.read_text()) if path.exists() else None


def promote(run_2d: str | Path, out: str | Path, timesteps: int | None = None, from_scratch: bool = False,
            progress: bool = True) -> Path:
    """:func:`start_promoted_run`, then train the 3D run to its timesteps; returns the run directory."""
    from arl.shared.runs.training import train

    run, _ = start_promoted_run(run_2d, out, timesteps, from_scratch)
    return train(None, run, resume=True, progress=progress)

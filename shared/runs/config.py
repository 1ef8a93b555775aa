"""Training configs and presets: one dataclass per concern, composed into :class:`TrainConfig`.

``TrainConfig`` is what a run saves as ``config.json`` and reloads to the same
run (:mod:`arl.shared.config` converts it, refusing unknown keys at any depth).
The presets are functions returning a TrainConfig: ``paper`` (section V's
values) and ``quick`` (a check that learns in minutes on a laptop CPU).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

from arl.shared.config import Section, config_from_dict, config_to_dict, require
from arl.shared.control.config import HybridConfig
from arl.shared.control.options import PLANAR_SIDES, OptionsConfig
from arl.shared.errors import ToolkitError
from arl.shared.rl.imitation import DETOUR_SEQUENCES, PLANAR_DETOURS
from arl.shared.rl.ppo import PPOConfig
from arl.shared.task.curriculum import CurriculumConfig
from arl.shared.task.env import EnvConfig
from arl.shared.task.reward import REWARD_PRESETS
from arl.shared.runs.registry import PRESET_NAMES
from arl.shared.world.stages import get_stage

ALGOS = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
#: algorithms whose agent picks macro-actions (the options agent); the last adds the MPC layer
SMDP_ALGOS = ("ppo-smdp", "ppo-smdp-mpc")
VECTOR_MODES = ("serial", "async")

@dataclass
class TrainConfig(Section):
    """Everything a training run needs; saved as ``config.json`` in the run directory."""

    algo: str = "ppo"
    """"ppo" (flat PPO), "ppo-smdp" (the options agent) or "ppo-smdp-mpc" (options + MPC layer)."""
    stage: str = "2d"
    """Stage whose reaching env is trained on (ignored when env_id is set)."""
    env_id: str | None = None
    """Any gymnasium id with a Box action space (e.g. "Pendulum-v1"); None uses the stage's env."""
    seed: int = 0
    """Seeds torch, numpy, Python and the env resets."""
    total_timesteps: int = 10_000_000
    """Primitive env steps to train for (paper: 10M); SMDP decisions count their duration."""
    num_envs: int = 1
    """Env copies stepped together."""
    n_steps: int = 2048
    """Decisions per env copy per update (rollout length; the batch is n_steps * num_envs)."""
    vector: str = "serial"
    """"serial" (in-process, fastest for one or two copies here) or "async" (subprocesses)."""
    eval_every: int = 100_000
    """Evaluate the deterministic policy every this many timesteps (0: only at the end)."""
    eval_episodes: int = 20
    """Episodes (scenarios of the validation suite) per evaluation; 0 disables evaluation."""
    eval_seed: int = 10_000
    """Seed of the fixed validation suite (distinct from training seeds)."""
    checkpoint_every: int = 500_000
    """Write checkpoints/step_*.pt and latest.pt every this many timesteps (and at the end)."""
    checkpoint_minutes: float = 5.0
    """Also write them after this many minutes of wall-clock since the last one (0: by steps only), so a
    killed run loses at most that much work."""
    stats_window: int = 20
    """Training return/success/length are means over the last this many finished episodes."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """The stage env's settings (reward weights, difficulty, observation, ...)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    options: OptionsConfig = field(default_factory=OptionsConfig)
    """Macro-action settings (used by ppo-smdp and ppo-smdp-mpc)."""
    hybrid: HybridConfig = field(default_factory=HybridConfig)
    """When the MPC takes over from the options' low level (used by ppo-smdp-mpc)."""
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    """Difficulty schedule of the generated training scenarios (stage envs only)."""
    preset: str = ""
    """Name of the preset this config started from (informational)."""

    def __post_init__(self):
        require(self.algo in ALGOS, "algo", f"must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        require(self.total_timesteps >= 1, "total_timesteps", f"must be >= 1, got {self.total_timesteps}")
        require(self.num_envs >= 1, "num_envs", f"must be >= 1, got {self.num_envs}")
        require(self.n_steps >= 1, "n_steps", f"must be >= 1, got {self.n_steps}")
        require(self.vector in VECTOR_MODES, "vector", f"must be one of {', '.join(VECTOR_MODES)}, got {self.vector!r}")
        require(self.eval_episodes >= 0, "eval_episodes", f"must be >= 0, got {self.eval_episodes}")
        require(self.stats_window >= 1, "stats_window", f"must be >= 1, got {self.stats_window}")
        require(self.checkpoint_minutes >= 0, "checkpoint_minutes", f"must be >= 0, got {self.checkpoint_minutes}")
        off_plane = [n for n in self.ppo.imitation.sequences if n in DETOUR_SEQUENCES and n not in PLANAR_DETOURS]
        require(not off_plane or get_stage(self.stage).dim == 3, "ppo.imitation.sequences",
                f"the planar arm has no detour {', '.join(off_plane)}: only {', '.join(PLANAR_DETOURS)}")
        off_plane = [side for side in self.options.recovery.sides if side not in PLANAR_SIDES]
        require(not off_plane or get_stage(self.stage).dim == 3, "options.recovery.sides",
                f"the planar arm has no detour {', '.join(off_plane)}: only {', '.join(PLANAR_SIDES)}")
        for name in ("seed", "eval_seed"):   # numpy's seeders take 0 .. 2^32 - 1
            value = getattr(self, name)
            require(0 <= value <= 2**32 - 1, name, f"must be 0 to {2**32 - 1}, got {value}")

    @property
    def smdp(self) -> bool:
        """True for the options agents (ppo-smdp, ppo-smdp-mpc), whose decisions last several steps."""
        return self.algo in SMDP_ALGOS


# -- presets -----------------------------------------------------------------------------
#: The presets, one literal per preset and stage, written as a config file would hold them (fields left
#: out keep their defaults): ``"all"`` applies to every algorithm, an algorithm's entry on top of it.
#: ``docs/results/`` holds the measurements behind the choices, with the commands that make them.
PRESETS: dict[str, dict[str, dict[str, dict]]] = {
    # section V's values: 10M steps, the paper's PPO hyperparameters, reward weights and two options;
    # difficulty 2 (moving obstacles crossing the path) stands in for the end of its curriculum
    "paper": {
        stage: {
            "all": {"total_timesteps": 10_000_000, "eval_every": 100_000, "eval_episodes": 40,
                    "checkpoint_every": 500_000, "env": {"reward": "paper", "difficulty": 2},
                    "options": {"configuration_option": False}, "ppo": {"batch_size": 64}},
            "ppo-smdp": {"ppo": {"batch_size": 128}},
            "ppo-smdp-mpc": {"ppo": {"batch_size": 128}},
        } for stage in ("2d", "3d")
    },
    # a check that learns in minutes: open reaching, then one static blocker
    "quick": {
        "2d": {
            "all": {"total_timesteps": 100_000, "num_envs": 2, "n_steps": 1024, "eval_every": 25_000,
                    "eval_episodes": 20, "checkpoint_every": 50_000,
                    "env": {"reward": "toolkit", "difficulty": 0, "max_steps": 200},
                    "ppo": {"batch_size": 256, "learning_rate": 1e-3, "normalize_reward": True, "ent_coef": 0.0,
                            "log_std_init": -0.5},
                    "curriculum": {"levels": [0, 1], "promote_at": 0.8, "window": 40, "min_episodes": 40}},
            "ppo-smdp": {"n_steps": 512},
            "ppo-smdp-mpc": {"n_steps": 512, "hybrid": {"train_low_level": "option"}},
        },
        "3d": {
            "all": {"total_timesteps": 100_000, "num_envs": 2, "n_steps": 1024, "eval_every": 25_000,
                    "eval_episodes": 20, "checkpoint_every": 50_000,
                    "env": {"reward": "toolkit", "difficulty": 0, "max_steps": 200},
                    "ppo": {"batch_size": 256, "learning_rate": 3e-4, "normalize_reward": True, "ent_coef": 0.0,
                            "log_std_init": -0.5},
                    "curriculum": {"levels": [0, 1], "promote_at": 0.8, "window": 40, "min_episodes": 40}},
            "ppo-smdp": {"n_steps": 512},
            "ppo-smdp-mpc": {"n_steps": 512,
                             "hybrid": {"train_low_level": "mpc", "train_free_replan_every": 10,
                                        "mpc": {"follow_clearance": 0.05}}},
        },
    },
    # every scene kind of the wide family (any start within the joint limits, any reachable goal), from its
    # open level to every kind mixed. 2D: the hybrid's high level cloned from 600 demonstrated scenes, then 3M
    # PPO steps on the options' P-control at a tenth of the paper's step size, Move to Configuration started
    # only where it can arrive before the episode ends, the MPC executing it keeping its obstacle constraints
    # nearly hard (slack penalty 1e5), and in use Move to Configuration where the arm stalls at a joint
    # limit (also chosen on suites/tune_indep_2d.json); 3D: cloned from 300 scenes demonstrated with the goal
    # and the four detours, then 300k steps at the same step size, the MPC in the training loop, and in use the
    # four detours tried in turn where the arm stalls, after Move to Configuration where it stalls at a joint
    # limit (each chosen on suites/tune_wide_*.json, tune_walls_3d.json
    # and tune_*.json, checkpoints/README.md). Both stages in use: where the arm stalls among static obstacles,
    # first Move to Configuration to a goal configuration clear of them (chosen on every tuning suite of the
    # stage and suites/tune_shield_course_3d.json). Every learner of a stage gets the
    # same budget, as `arl compare` assumes
    "standard": {
        "2d": {
            "all": {"total_timesteps": 3_000_000, "num_envs": 2, "n_steps": 1024, "eval_every": 250_000,
                    "eval_episodes": 20, "checkpoint_every": 250_000,
                    "env": {"reward": "toolkit", "difficulty": 10},
                    "ppo": {"batch_size": 256, "learning_rate": 3e-4, "normalize_reward": True, "ent_coef": 0.0,
                            "log_std_init": -0.5},
                    "curriculum": {"levels": [8, 10], "promote_at": 0.8, "window": 40, "min_episodes": 40}},
            "ppo-smdp": {"n_steps": 64, "ppo": {"batch_size": 64}},
            "ppo-smdp-mpc": {"n_steps": 64, "ppo": {"batch_size": 64, "learning_rate": 3e-5, "imitation": {"scenes": 600}},
                             "hybrid": {"train_low_level": "option", "mpc": {"slack_penalty": 1.0e5}},
                             "options": {"configuration_initiation": True, "configuration_time_share": 1.0,
                                         "configuration_sweep": 3.0,
                                         "recovery": {"reconfigure": True, "clear_configuration": True}}},
        },
        "3d": {
            "all": {"total_timesteps": 300_000, "num_envs": 2, "n_steps": 1024, "eval_every": 100_000,
                    "eval_episodes": 20, "checkpoint_every": 100_000,
                    "env": {"reward": "toolkit", "difficulty": 10},
                    "ppo": {"batch_size": 256, "learning_rate": 3e-4, "normalize_reward": True, "ent_coef": 0.0,
                            "log_std_init": -0.5},
                    "curriculum": {"levels": [8, 10], "promote_at": 0.8, "window": 40, "min_episodes": 40}},
            "ppo-smdp": {"n_steps": 64, "ppo": {"batch_size": 64}},
            "ppo-smdp-mpc": {"n_steps": 64,
                             "ppo": {"batch_size": 64, "learning_rate": 3e-5,
                                     "imitation": {"scenes": 300, "sequences": [
                                         "goal", "detour-left", "detour-right", "detour-over", "detour-under"]}},
                             "hybrid": {"train_low_level": "mpc"},
                             "options": {"recovery": {"sides": ["left", "right", "over", "under"],
                                                      "reconfigure": True, "clear_configuration": True}}},
        },
    },
}
assert set(PRESETS) == set(PRESET_NAMES)

#: the faster ``vector`` mode per algorithm with two env copies on two cores, what ``arl train`` and ``arl demo``
#: use unless told (``arl bench cores`` measures both)
FASTER_VECTOR = {"ppo": "async", "ppo-smdp": "async", "ppo-smdp-mpc": "async"}


def default_vector(config: TrainConfig) -> str:
    """``FASTER_VECTOR`` for the config's algorithm when it has two or more env copies and the machine two or
    more cores; "serial" otherwise (and for gymnasium envs, which the measurement did not cover)."""
    if config.env_id is not None or config.num_envs < 2 or (os.cpu_count() or 1) < 2:
        return "serial"
    return FASTER_VECTOR.get(config.algo, "serial")


def _merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for key, value in top.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def preset_dict(name: str, algo: str = "ppo", stage: str = "2d") -> dict:
    """Preset ``name`` for ``algo`` on ``stage`` as config data (what ``--config`` files hold)."""
    if name not in PRESETS:
        raise ToolkitError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    if algo not in ALGOS:
        raise ToolkitError(f"unknown algo {algo!r}; known: {', '.join(ALGOS)}")
    get_stage(stage)  # an unknown stage fails here, with the known ones named
    table = PRESETS[name].get(stage) or PRESETS[name]["2d"]   # a stage the table does not list: the 2D entry
    data = _merge(_merge({"algo": algo, "stage": stage, "preset": name}, table["all"]), table.get(algo, {}))
    env = data.get("env", {})
    if isinstance(env.get("reward"), str):
        env["reward"] = config_to_dict(REWARD_PRESETS[env["reward"]])
    return data


def make_preset(name: str, algo: str = "ppo", stage: str = "2d", **overrides) -> TrainConfig:
    """A preset's TrainConfig with top-level fields overridden (e.g. ``seed=3, total_timesteps=...``)."""
    config = config_from_dict(TrainConfig, preset_dict(name, algo, stage), f"preset {name!r}")
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})


def training_levels(config: TrainConfig) -> tuple[int, ...]:
    """Difficulty levels the run trains on: the curriculum's, or the env's one level without it."""
    if config.curriculum.enabled and config.env_id is None:
        return tuple(config.curriculum.levels)
    return (int(config.env.difficulty),)

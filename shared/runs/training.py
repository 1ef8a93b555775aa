"""Training runs: configs and presets, the rollout loop, run directories, checkpoints, resume.

One loop trains both agents (Spinning-Up shape): collect a rollout into a
:class:`~shared.rl.ppo.RolloutBuffer`, estimate advantages (GAE for PPO, SMDP GAE
for the options agent), run the PPO update, log, evaluate, checkpoint.

A run directory holds::

    config.json                  the resolved TrainConfig actually used
    progress.csv                 one row per update (columns: PROGRESS_COLUMNS)
    checkpoints/step_XXXXXXXX.pt checkpoints (weights, optimizer, normaliser, RNG, counters, config)
    checkpoints/latest.pt        the newest checkpoint (what --resume and `arl evaluate` load)
    eval.json                    final evaluation summary

Vector envs: ``vector="serial"`` (default) steps the copies in this process
through :class:`SerialVectorEnv`; ``"async"`` uses gymnasium's
``AsyncVectorEnv`` (one subprocess per copy). Measured on the 2-core machine
with the 2D env: gymnasium's ``SyncVectorEnv`` adds ~150 us of info batching
to a ~100 us env step, so the serial env keeps only what the loop reads; see
``benchmarks/bench_throughput.py`` for the async comparison.
"""

from __future__ import annotations

import csv
import json
import math
import random
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from shared.task.curriculum import Curriculum, CurriculumConfig
from shared.errors import ToolkitError
from shared.control.hybrid import HybridConfig, HybridLowLevel
from shared.control.options import OptionsConfig, OptionsWrapper
from shared.rl.ppo import PPOAgent, PPOConfig, RewardScaler, RolloutBuffer
from shared.task.reward import PAPER, TOOLKIT
from shared.rl.smdp import SMDPAgent

ALGOS = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
#: algorithms whose agent picks macro-actions (the options agent); the last adds the MPC layer
SMDP_ALGOS = ("ppo-smdp", "ppo-smdp-mpc")
PROGRESS_COLUMNS = ["timesteps", "episodes", "updates", "level", "return_mean", "success_rate", "episode_length",
                    "eval_return_mean", "eval_success_rate", "eval_episode_length", "policy_loss",
                    "value_loss", "entropy", "approx_kl", "clip_fraction", "explained_variance",
                    "steps_per_s", "time_s"]


def _default_env() -> dict[str, Any]:
    from shared.task.env import EnvConfig

    return EnvConfig().to_dict()


@dataclass
class TrainConfig:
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
    stats_window: int = 20
    """Training return/success/length are means over the last this many finished episodes."""
    env: dict[str, Any] = field(default_factory=_default_env)
    """EnvConfig.to_dict() of the stage env (reward weights, difficulty, ...)."""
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

    def to_dict(self) -> dict[str, Any]:
        data = {k: v for k, v in asdict(self).items() if k not in ("ppo", "options", "hybrid", "curriculum")}
        data["ppo"] = asdict(self.ppo)
        data["ppo"]["hidden"] = list(self.ppo.hidden)
        data["options"] = self.options.to_dict()
        data["hybrid"] = self.hybrid.to_dict()
        data["curriculum"] = asdict(self.curriculum)
        data["curriculum"]["levels"] = list(self.curriculum.levels)
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrainConfig:
        data = dict(data)
        ppo = dict(data.pop("ppo", {}))
        if "hidden" in ppo:
            ppo["hidden"] = tuple(ppo["hidden"])
        options = OptionsConfig.from_dict(data.pop("options", {}))
        hybrid = HybridConfig.from_dict(data.pop("hybrid", {}))
        curriculum = dict(data.pop("curriculum", {}))
        if "levels" in curriculum:
            curriculum["levels"] = tuple(curriculum["levels"])
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ToolkitError(f"unknown training config field(s) {sorted(unknown)}; known: {sorted(known)}")
        return cls(ppo=PPOConfig(**ppo), options=options, hybrid=hybrid,
                   curriculum=CurriculumConfig(**curriculum), **data)

    def env_config(self):
        from shared.task.env import EnvConfig

        return EnvConfig.from_dict(self.env)


# -- presets -----------------------------------------------------------------------------
def paper_preset(algo: str = "ppo", stage: str = "2d") -> TrainConfig:
    """The paper's configuration (section V): 10M steps, its PPO hyperparameters and reward weights.

    Batch (minibatch) 64 for PPO, 128 for PPO+SMDP; everything else is the
    PPOConfig default. Difficulty 2 (two to three moving obstacles) stands in
    for the end of the paper's curriculum.
    """
    from shared.task.env import EnvConfig

    ppo = PPOConfig(batch_size=128 if algo in SMDP_ALGOS else 64)
    env = EnvConfig(reward=PAPER, difficulty=2).to_dict()
    return TrainConfig(algo=algo, stage=stage, total_timesteps=10_000_000, env=env, ppo=ppo,
                       eval_every=100_000, eval_episodes=40, checkpoint_every=500_000, preset="paper")


def quick_preset(algo: str = "ppo", stage: str = "2d") -> TrainConfig:
    """The toolkit's quick check: learns on the 2D stage in about a minute on 2 cores.

    Choices and why (measured on the 2-core machine, seed 0):

    * difficulty 0 ("open": reach a goal 0.2-0.6 reach away, no obstacles):
      flat PPO reaches ~95 % deterministic success after 20k steps here, while
      random gets 10 % and hold 0 %. At difficulty 1 (static obstacles) flat
      PPO stayed at 0 % after 250k steps (the -500 collision penalty makes it
      timid), so it cannot be a < 5 minute check; the options agent reached
      ~25-50 % there after 100k steps.
    * reward ``toolkit`` (w_dist 1, w_coll 500): with the paper's weights an
      untrained agent learns that crashing early is cheapest (see shared.task.reward).
    * 100k timesteps, n_steps 1024 x 2 env copies (2048 per update, as usual
      for PPO; 512 decisions for the SMDP agent, whose decisions last several
      steps), 10 epochs: ~45 s of training plus ~5 s of evaluation.
    * minibatch 256 instead of 64 (128 for SMDP): four times fewer Adam steps
      per update; learning rate 1e-3 to make up for fewer steps in a short run.
    * entropy 0 and initial log-std -0.5: actions are clipped to [-1, 1], so
      with std 1 and an entropy bonus the std grows at no cost and the policy
      never gets precise enough for the 5 cm success radius.
    * reward scaling on: returns of several hundred (goal bonus 500) make the
      critic's targets large; dividing by the running return std keeps the
      value loss in range without touching the task.
    * max_steps 200 per episode: a reach takes 15-40 steps, and shorter failed
      episodes give more resets (more goals seen) per minute.
    """
    from shared.task.env import EnvConfig

    if stage == "3d":
        return quick_preset_3d(algo)
    ppo = PPOConfig(batch_size=256, learning_rate=1e-3, normalize_reward=True, ent_coef=0.0, log_std_init=-0.5)
    env = EnvConfig(reward=TOOLKIT, difficulty=0, max_steps=200).to_dict()
    n_steps = 512 if algo in SMDP_ALGOS else 1024
    curriculum = CurriculumConfig(levels=(0, 1), promote_at=0.8, window=40, min_episodes=40)
    return TrainConfig(algo=algo, stage=stage, total_timesteps=100_000, num_envs=2, n_steps=n_steps, env=env,
                       ppo=ppo, eval_every=25_000, eval_episodes=20, checkpoint_every=50_000, preset="quick",
                       curriculum=curriculum)


#: the 3D quick preset's training steps (also what `arl promote` trains by default)
QUICK_3D_TIMESTEPS = 100_000


def quick_preset_3d(algo: str = "ppo") -> TrainConfig:
    """The quick check on the 3D KUKA: the 2D quick preset with the paper's learning rate, 3e-4.

    Everything else is the 2D quick preset's (reward, PPO settings, curriculum
    (0, 1), rollout sizes, 100k steps), so a 2D run promoted to 3D (``arl
    promote``) and a 3D run trained from scratch differ only in where their
    weights come from. Measured on the 2-core machine (shared with other runs), seed 0:

    * learning rate 3e-4 (paper) instead of the 2D preset's 1e-3: with 1e-3 flat
      PPO learns open reaching (85 % deterministic success after 50k steps)
      but collapses once the curriculum adds obstacles (level 1): training
      success 90 % -> 0-5 % within 10k steps, 0 % at the end of 200k steps,
      with or without observation normalisation, and also when trained at
      level 1 from the start. With 3e-4 it keeps learning at level 1: 85 %
      validation success at 100k steps, 55-90 % up to 200k (20 episodes, so
      +-10 %). The options agent is no better with either rate (see below).
      (A likely cause: at level 0 the obstacle inputs are always 0, so their
      first-layer weights are still untrained when obstacles appear, and the
      -500 collisions that follow push a large-step policy into holding still.)
    * 100k steps, as in 2D: the hybrid's MPC (~2.5 ms a solve) acts on most of
      its steps in 3D (goals lie 0.2-0.6 m away and it takes over within
      0.15 m of the goal), so ppo-smdp-mpc trains at ~100-250 steps/s here
      against ~1,000-2,000 for ppo and ppo-smdp; 100k steps keep it under 20
      minutes. Random scores 5 % on open reaching and 0 % at level 1.
    * the options agent (ppo-smdp) keeps 55-80 % *training* success at level 1
      but only 5-25 % deterministic validation success: the mean policy times
      out 0.09-0.22 m from the goal, which fits a mean waypoint parameter off
      the goal that sampled parameters still get past. An untrained options
      agent, whose parameter means are ~0 (waypoint = goal), scores 65-95 %
      there. The hybrid does not have that problem: within 0.15 m of the goal
      the MPC tracks the goal itself.

    Measured with ``arl train --stage 3d --algo ALGO`` (seed 0, one run at a
    time beside one other process), final validation success on the 20
    scenarios of levels 0-1 (random 0 %, hold 0 %, greedy and mpc 100 %):
    ppo 85 % in 74 s, ppo-smdp 20 % in 76 s, ppo-smdp-mpc 80 % (95-100 % at
    25-50k steps) in 577 s.
    """
    config = quick_preset(algo, "2d")
    return replace(config, stage="3d", total_timesteps=QUICK_3D_TIMESTEPS,
                   ppo=replace(config.ppo, learning_rate=3e-4))


PRESETS = {"paper": paper_preset, "quick": quick_preset}


def make_preset(name: str, algo: str = "ppo", stage: str = "2d", **overrides) -> TrainConfig:
    """A preset's TrainConfig with top-level fields overridden (e.g. ``seed=3, total_timesteps=...``)."""
    if name not in PRESETS:
        raise ToolkitError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    if algo not in ALGOS:
        raise ToolkitError(f"unknown algo {algo!r}; known: {', '.join(ALGOS)}")
    config = PRESETS[name](algo, stage)
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})


# -- envs --------------------------------------------------------------------------------
class _EnvFactory:
    """Picklable env constructor (AsyncVectorEnv sends it to a subprocess)."""

    def __init__(self, config_dict: dict[str, Any]):
        self.config_dict = config_dict

    def __call__(self) -> gym.Env:
        return make_env(TrainConfig.from_dict(self.config_dict))


def make_env(config: TrainConfig, scenarios=None) -> gym.Env:
    """One training env: the stage env (wrapped in OptionsWrapper for ppo-smdp) or ``gym.make(env_id)``."""
    if config.env_id is not None:
        if config.algo in SMDP_ALGOS:
            raise ToolkitError(f"{config.algo} needs the reaching env (its options steer an end effector); "
                               "use --stage instead of --env, or --algo ppo")
        try:
            env = gym.make(config.env_id)
        except gym.error.Error as err:
            raise ToolkitError(f"cannot make env {config.env_id!r}: {err}") from None
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ToolkitError(f"{config.env_id} has a {type(env.action_space).__name__} action space; "
                               "this PPO needs a Box (continuous) action space")
        return env
    from shared.task.env import ArmReachEnv

    env = ArmReachEnv(config.stage, config.env_config(), scenarios=scenarios)
    if config.algo in SMDP_ALGOS:
        env = OptionsWrapper(env, options_for(config))
    return env


def options_for(config: TrainConfig) -> OptionsConfig:
    """The options config with eq. (6)'s gamma tied to PPO's, and the MPC low level for ppo-smdp-mpc."""
    low_level = HybridLowLevel(config.hybrid) if config.algo == "ppo-smdp-mpc" else None
    return replace(config.options, gamma=config.ppo.gamma, low_level=low_level)


def set_difficulty(envs: gym.vector.VectorEnv, level: int) -> None:
    """Make every env copy generate its next scenarios at difficulty ``level`` (the curriculum)."""
    if isinstance(envs, SerialVectorEnv):
        for env in envs.envs:
            env.unwrapped.set_difficulty(level)
    else:
        envs.call("set_difficulty", level)


class SerialVectorEnv(gym.vector.VectorEnv):
    """In-process vector env with same-step autoreset and only the infos the training loop reads.

    ``step`` returns ``infos`` with ``final_obs`` / ``final_info`` (lists with
    ``None`` for copies whose episode did not end) and ``duration`` and
    ``undiscounted_reward`` arrays when the envs report them (SMDP).
    """

    def __init__(self, env_fns):
        self.envs = [fn() for fn in env_fns]
        self.num_envs = len(self.envs)
        self.single_observation_space = self.envs[0].observation_space
        self.single_action_space = self.envs[0].action_space
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, self.num_envs)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, self.num_envs)
        self.metadata = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}
        n = self.num_envs
        self._obs = np.zeros((n, *self.single_observation_space.shape), dtype=np.float32)
        self._rew = np.zeros(n)
        self._term = np.zeros(n, dtype=bool)
        self._trunc = np.zeros(n, dtype=bool)
        self._dur = np.ones(n)
        self._undisc = np.zeros(n)

    def reset(self, *, seed=None, options=None):
        seeds = [None] * self.num_envs if seed is None else (
            list(seed) if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)])
        for i, env in enumerate(self.envs):
            self._obs[i], _ = env.reset(seed=seeds[i], options=options)
        return self._obs.copy(), {}

    def step(self, actions):
        final_obs: list = [None] * self.num_envs
        final_info: list = [None] * self.num_envs
        smdp = False
        for i, env in enumerate(self.envs):
            obs, self._rew[i], self._term[i], self._trunc[i], info = env.step(actions[i])
            if "duration" in info:
                smdp = True
                self._dur[i] = info["duration"]
                self._undisc[i] = info["undiscounted_reward"]
            if self._term[i] or self._trunc[i]:
                final_obs[i], final_info[i] = obs, info
                obs, _ = env.reset()
            self._obs[i] = obs
        infos: dict[str, Any] = {"final_obs": final_obs, "final_info": final_info}
        if smdp:
            infos["duration"] = self._dur.copy()
            infos["undiscounted_reward"] = self._undisc.copy()
        return self._obs.copy(), self._rew.copy(), self._term.copy(), self._trunc.copy(), infos

    def close_extras(self, **kwargs):
        for env in self.envs:
            env.close()


def _unbatch_final(infos: dict, i: int) -> tuple[np.ndarray | None, dict | None]:
    """Final obs/info of copy ``i`` from either SerialVectorEnv's lists or gymnasium's batched dicts."""
    fo, fi = infos.get("final_obs"), infos.get("final_info")
    if fo is None:
        return None, None
    if isinstance(fi, list):
        return fo[i], fi[i]
    if not infos["_final_obs"][i]:
        return None, None
    return fo[i], {k: v[i] for k, v in fi.items() if not k.startswith("_")}


def _smdp_fields(infos: dict, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Durations and undiscounted rewards of the last macro-actions, whichever vector env batched them.

    gymnasium's vector envs replace a finished copy's info by its reset info and keep the step's
    info under ``final_info``, so a finished copy's duration is read from there.
    """
    if isinstance(infos.get("final_info"), list):  # SerialVectorEnv: flat arrays for every copy
        return infos["duration"], infos["undiscounted_reward"]
    dur, raw = np.ones(n), np.zeros(n)
    for i in range(n):
        _, final = _unbatch_final(infos, i)
        source = final if final is not None else {k: infos[k][i] for k in ("duration", "undiscounted_reward")}
        dur[i], raw[i] = source["duration"], source["undiscounted_reward"]
    return dur, raw


def make_vector_env(config: TrainConfig) -> gym.vector.VectorEnv:
    fns = [_EnvFactory(config.to_dict()) for _ in range(config.num_envs)]
    if config.vector == "serial":
        return SerialVectorEnv(fns)
    if config.vector == "async":
        return gym.vector.AsyncVectorEnv(fns, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    raise ToolkitError(f"unknown vector mode {config.vector!r}; use 'serial' or 'async'")


# -- agents ------------------------------------------------------------------------------
def build_agent(config: TrainConfig, observation_space, action_space) -> PPOAgent:
    """The untrained agent of ``config`` for these spaces (seeded by ``config.seed``)."""
    obs_dim = int(np.prod(observation_space.shape))
    if config.algo == "ppo":
        return PPOAgent.build(obs_dim, int(np.prod(action_space.shape)), config.ppo, config.seed)
    if config.algo in SMDP_ALGOS:
        opt = config.options
        continuous = opt.mode == "continuous"
        # the decision vector is [o, param..., d]; in discrete mode the (unused) heads get size 1
        param_dim = int(action_space.shape[0]) - 2 if continuous else 1
        return SMDPAgent.build(obs_dim, param_dim, config.ppo, config.seed, opt.num_options, opt.max_duration,
                               continuous)
    raise ToolkitError(f"unknown algo {config.algo!r}; known: {', '.join(ALGOS)}")


# -- checkpoints -------------------------------------------------------------------------
CHECKPOINT_FORMAT = "arl-checkpoint-1"


def save_checkpoint(path: Path, agent: PPOAgent, config: TrainConfig, counters: dict[str, int],
                    extra: dict[str, Any] | None = None) -> None:
    """Write weights, optimizer, normaliser statistics, RNG states, counters and config to ``path``."""
    state = {"format": CHECKPOINT_FORMAT, "algo": config.algo, "config": config.to_dict(),
             "agent": agent.state_dict(), **counters,
             "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
                     "python": random.getstate()},
             **(extra or {})}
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
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises many types for a truncated or foreign file
        raise ToolkitError(f"checkpoint {path} is corrupt or not a torch file ({type(err).__name__}); "
                           "use another checkpoint from the run's checkpoints/ directory") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        raise ToolkitError(f"{path} is not an ARL Toolkit checkpoint (expected format {CHECKPOINT_FORMAT})")
    state["path"] = str(path)
    return state


# -- evaluation (kept small; shared.runs.evaluation is the full version) -----------------------
def training_levels(config: TrainConfig) -> tuple[int, ...]:
    """Difficulty levels the run trains on: the curriculum's, or the env's one level without it."""
    if config.curriculum.enabled:
        return tuple(config.curriculum.levels)
    return (int(config.env["difficulty"]),)


def validation_suite(config: TrainConfig):
    """The fixed, seeded validation scenarios of the run (stage envs only): equal shares of every level trained on."""
    from shared.task.suites import default_suite

    levels = training_levels(config)
    per_level = -(-config.eval_episodes // len(levels))
    suite = default_suite(config.stage, per_level, config.eval_seed, levels,
                          max_steps=config.env.get("max_steps") or 400)
    return suite[:config.eval_episodes] if len(levels) == 1 else suite


def evaluate_agent(agent: PPOAgent, config: TrainConfig, scenarios=None) -> dict[str, Any]:
    """Deterministic-policy evaluation: mean return, success rate and episode length (primitive steps).

    Stage envs run the validation suite through the same controllers as ``arl
    evaluate`` (:mod:`shared.runs.agents`); generic envs run ``eval_episodes`` seeded episodes.
    """
    from shared.runs.agents import controller_for_agent

    returns, successes, lengths = [], [], []
    if config.env_id is not None:
        env = gym.make(config.env_id)
        for k in range(config.eval_episodes):
            obs, _ = env.reset(seed=config.eval_seed + k)
            done, ret, n = False, 0.0, 0
            while not done:
                action, _, _ = agent.act(agent.obs_rms.normalize(obs[None]), deterministic=True)
                action = np.clip(action[0], env.action_space.low, env.action_space.high)
                obs, r, term, trunc, info = env.step(action)
                ret, n, done = ret + float(r), n + 1, term or trunc
            returns.append(ret)
            lengths.append(n)
            successes.append(float(info.get("is_success", np.nan)))
        env.close()
    else:
        from shared.runs.evaluation import evaluate

        results = evaluate(controller_for_agent(agent, config),
                           scenarios if scenarios is not None else validation_suite(config),
                           config.env_config(), config.stage)
        returns = [e["return"] for e in results["episodes"]]
        successes = [float(e["success"]) for e in results["episodes"]]
        lengths = [e["steps"] for e in results["episodes"]]
    return {"return_mean": float(np.mean(returns)), "return_std": float(np.std(returns)),
            "success_rate": float(np.mean(successes)), "episode_length": float(np.mean(lengths)),
            "episodes": len(returns)}


# -- the run directory -------------------------------------------------------------------
def _read_progress(path: Path, up_to: int) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open() as f:
        return [row for row in csv.DictReader(f) if int(float(row["timesteps"])) <= up_to]


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _crossed(before: int, after: int, every: int) -> bool:
    return every > 0 and after // every > before // every


def _restore_rng(rng: dict[str, Any]) -> None:
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])


# -- the training loop -------------------------------------------------------------------
def train(config: TrainConfig | None, out_dir: str | Path, resume: bool = False, progress: bool = True) -> Path:
    """Train ``config`` into run directory ``out_dir`` (or continue it with ``resume``); returns the dir.

    With ``resume`` the run's ``checkpoints/latest.pt`` supplies weights,
    optimizer, normaliser, RNG states and counters; ``config`` may be None (the
    saved config is used) or give a larger ``total_timesteps`` to extend the run.
    Rows of ``progress.csv`` written after that checkpoint are dropped, so the
    curve has no duplicated rows. Env episodes restart at the resume point, so a
    resumed run is a faithful continuation but not bit-identical to an
    uninterrupted one.
    """
    torch.set_num_threads(1)
    out = Path(out_dir)
    ckpt_dir = out / "checkpoints"
    state = None
    if resume:
        if not (out / "config.json").exists() or not (ckpt_dir / "latest.pt").exists():
            raise ToolkitError(f"cannot resume: {out} is not a training run with checkpoints "
                               "(config.json and checkpoints/latest.pt); drop --resume to start a new run")
        state = read_checkpoint(ckpt_dir / "latest.pt")
        saved = TrainConfig.from_dict(state["config"])
        if config is not None and config.total_timesteps > saved.total_timesteps:
            saved = replace(saved, total_timesteps=config.total_timesteps)
        config = saved
    else:
        if config is None:
            raise ToolkitError("train() needs a TrainConfig unless resume=True")
        if (out / "progress.csv").exists():
            raise ToolkitError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    if config.algo not in ALGOS:
        raise ToolkitError(f"unknown algo {config.algo!r}; known: {', '.join(ALGOS)}")
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=2) + "\n")

    random.seed(config.seed)
    np.random.seed(config.seed)
    torch.manual_seed(config.seed)
    envs = make_vector_env(config)
    agent = build_agent(config, envs.single_observation_space, envs.single_action_space)
    cfg = config.ppo
    n_env, n_steps = config.num_envs, config.n_steps
    scaler = RewardScaler(n_env, cfg.gamma) if cfg.normalize_reward else None
    timesteps = episodes = updates = 0
    if state is not None:
        agent.load_state_dict(state["agent"])
        timesteps, episodes, updates = state["timesteps"], state["episodes"], state["updates"]
        _restore_rng(state["rng"])
        if scaler is not None and "reward_scaler" in state:
            scaler.rms.load_state_dict(state["reward_scaler"])
    smdp = config.algo in SMDP_ALGOS
    box = envs.single_action_space
    use_curriculum = config.env_id is None and config.curriculum.enabled
    curriculum = Curriculum(config.curriculum) if use_curriculum else None
    if curriculum is not None:
        if state is not None and "curriculum" in state:
            curriculum.load_state_dict(state["curriculum"])
        set_difficulty(envs, curriculum.difficulty)
    act_dim = int(np.prod(box.shape))
    buf = RolloutBuffer(n_steps, n_env, int(np.prod(envs.single_observation_space.shape)), act_dim)

    rows = _read_progress(out / "progress.csv", timesteps) if state is not None else []
    csv_file = (out / "progress.csv").open("w", newline="")
    writer = csv.DictWriter(csv_file, fieldnames=PROGRESS_COLUMNS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    csv_file.flush()

    def checkpoint():
        counters = {"timesteps": timesteps, "episodes": episodes, "updates": updates}
        extra = {"reward_scaler": scaler.rms.state_dict()} if scaler is not None else {}
        if curriculum is not None:
            extra["curriculum"] = curriculum.state_dict()
        save_checkpoint(ckpt_dir / f"step_{timesteps:08d}.pt", agent, config, counters, extra)
        save_checkpoint(ckpt_dir / "latest.pt", agent, config, counters, extra)

    # the env stream restarts from a seed that depends on where the run is (fresh: config.seed)
    obs, _ = envs.reset(seed=config.seed + 7919 * updates)
    agent.obs_rms.update(obs)
    ep_return, ep_length = np.zeros(n_env), np.zeros(n_env, dtype=int)
    recent_ret, recent_len = deque(maxlen=config.stats_window), deque(maxlen=config.stats_window)
    recent_succ: deque = deque(maxlen=config.stats_window)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=config.total_timesteps, initial=min(timesteps, config.total_timesteps), unit="step",
                   desc=f"{config.algo} {config.env_id or config.stage}", dynamic_ncols=True)
    t_start = time.perf_counter()
    low, high = (box.low, box.high) if not smdp else (None, None)
    try:
        while timesteps < config.total_timesteps:
            t0 = time.perf_counter()
            steps_before = timesteps
            # ---- collect a rollout (buffer) ----
            for t in range(n_steps):
                obs_n = agent.obs_rms.normalize(obs)
                action, logp, value = agent.act(obs_n)
                env_action = action if smdp else np.clip(action, low, high)
                next_obs, reward, term, trunc, infos = envs.step(env_action)
                dur, raw = _smdp_fields(infos, n_env) if smdp else (None, reward)
                done = term | trunc
                if scaler is not None:
                    reward = scaler(reward, done, dur)
                for i in np.flatnonzero(trunc & ~term):  # time limit: bootstrap, eq. (4) with V(final)
                    final_obs, _ = _unbatch_final(infos, i)
                    v_final = agent.value(agent.obs_rms.normalize(final_obs[None]))[0]
                    reward[i] += (cfg.gamma ** (dur[i] if smdp else 1)) * v_final
                buf.obs[t], buf.actions[t], buf.logprobs[t], buf.values[t] = obs_n, action, logp, value
                buf.rewards[t], buf.dones[t] = reward, done
                if smdp:
                    buf.durations[t] = dur
                steps = dur if smdp else 1
                ep_return += raw
                ep_length += steps.astype(int) if smdp else 1
                timesteps += int(np.sum(steps)) if smdp else n_env
                for i in np.flatnonzero(done):
                    _, final_info = _unbatch_final(infos, i)
                    recent_ret.append(ep_return[i])
                    recent_len.append(ep_length[i])
                    recent_succ.append(float(final_info.get("is_success", np.nan)) if final_info else np.nan)
                    ep_return[i], ep_length[i] = 0.0, 0
                    episodes += 1
                    if curriculum is not None and curriculum.record(bool(final_info.get("is_success"))):
                        set_difficulty(envs, curriculum.difficulty)  # takes effect at each copy's next reset
                agent.obs_rms.update(next_obs)
                obs = next_obs
            # ---- advantages and update ----
            last_value = agent.value(agent.obs_rms.normalize(obs))
            agent.advantages(buf, last_value)
            stats = agent.update(buf, max(0.0, 1.0 - timesteps / config.total_timesteps))
            updates += 1
            elapsed = time.perf_counter() - t0
            row: dict[str, Any] = {
                "timesteps": timesteps, "episodes": episodes, "updates": updates,
                "level": curriculum.difficulty if curriculum is not None else None,
                "return_mean": float(np.mean(recent_ret)) if recent_ret else None,
                "success_rate": float(np.nanmean(recent_succ)) if recent_succ and not
                np.all(np.isnan(recent_succ)) else None,
                "episode_length": float(np.mean(recent_len)) if recent_len else None,
                "steps_per_s": (timesteps - steps_before) / elapsed,
                "time_s": time.perf_counter() - t_start, **stats}
            final = timesteps >= config.total_timesteps
            if config.eval_episodes > 0 and (final or _crossed(steps_before, timesteps, config.eval_every)):
                if final:  # the final evaluation is eval.json's: run it once, log it here too
                    summary = write_eval_summary(out, agent, config)["summary"]
                    ev = {"return_mean": summary.get("average_reward", summary.get("return_mean")),
                          "success_rate": summary.get("success_rate"),
                          "episode_length": summary.get("episode_length")}
                else:
                    ev = evaluate_agent(agent, config)
                row.update(eval_return_mean=ev["return_mean"], eval_success_rate=ev["success_rate"],
                           eval_episode_length=ev["episode_length"])
            writer.writerow({k: _fmt(row.get(k)) for k in PROGRESS_COLUMNS})
            csv_file.flush()
            if final or _crossed(steps_before, timesteps, config.checkpoint_every):
                checkpoint()
            if bar is not None:
                bar.update(min(timesteps, config.total_timesteps) - bar.n)
                bar.set_postfix_str(f"{row['steps_per_s']:.0f} sps  return {_fmt(row['return_mean'])}  "
                                    f"success {_fmt(row['success_rate'])}")
    finally:
        csv_file.close()
        envs.close()
        if bar is not None:
            bar.close()
    if config.eval_episodes > 0 and not (out / "eval.json").exists():
        write_eval_summary(out, agent, config)
    return out


def write_eval_summary(out: Path, agent: PPOAgent, config: TrainConfig) -> dict[str, Any]:
    """Evaluate the final policy on the validation suite and write ``eval.json``.

    Uses ``shared.runs.evaluation.evaluate`` (the metrics of ``arl evaluate``) when it
    exists, else this module's :func:`evaluate_agent`.
    """
    summary: dict[str, Any]
    try:
        from shared.runs.evaluation import evaluate  # the lead's full evaluation, when present
    except ImportError:
        evaluate = None
    if evaluate is not None and config.env_id is None:
        from shared.runs.agents import controller_for_agent

        summary = evaluate(controller_for_agent(agent, config), validation_suite(config), config.env_config(),
                           config.stage)
    else:
        summary = {"summary": evaluate_agent(agent, config)}
    summary = {"algo": config.algo, "env": config.env_id or config.stage, "suite_seed": config.eval_seed,
               **summary}
    (out / "eval.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return summary

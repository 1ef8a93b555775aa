"""Vector envs for training: the stage env (or any gymnasium id), wrapped for the SMDP agents.

``vector="serial"`` (default) steps the copies in this process through
:class:`SerialVectorEnv`, in lockstep; ``"async"`` puts each copy in its own
subprocess, where it collects its whole rollout with the frozen policy
(:class:`AsyncCopies`, :mod:`arl.shared.runs.async_copies`: no copy waits for
another's macro-action to end). Measured on the 2-core machine with the 2D env: gymnasium's
``SyncVectorEnv`` adds ~150 us of info batching to a ~100 us env step, so the
serial env keeps only what the loop reads; gymnasium's lockstep
``AsyncVectorEnv`` trained the hybrid no faster than one process (0.91x in 2D,
1.05x in 3D), which is why ``"async"`` is not lockstep
(``benchmarks/bench_cores.py`` measures both modes).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from arl.shared.control.options import OptionsConfig, OptionsWrapper
from arl.shared.errors import ToolkitError
from arl.shared.runs.config import TrainConfig
from arl.shared.runs.env_ids import check_env_id
from arl.shared.runs.registry import resolve
from arl.shared.task.env import ArmReachEnv


class EnvFactory:
    """Picklable env constructor (the async copies send it to their subprocesses)."""

    def __init__(self, config_dict: dict[str, Any]):
        self.config_dict = config_dict

    def __call__(self) -> gym.Env:
        return make_env(TrainConfig.from_dict(self.config_dict))


def make_env(config: TrainConfig, scenarios=None) -> gym.Env:
    """One training env: the stage env (wrapped in OptionsWrapper for ppo-smdp) or ``gym.make(env_id)``."""
    if config.env_id is not None:
        if config.smdp:
            raise ToolkitError(f"{config.algo} needs the reaching env (its options steer an end effector); "
                               "use --stage instead of --env, or --algo ppo")
        check_env_id(config.env_id, "the run's config")   # before gymnasium imports any module it names
        try:
            env = gym.make(config.env_id)
        except Exception as err:  # noqa: BLE001 - a trusted module's own error (ImportError, ...) on one line
            message = str(err).strip().splitlines()[0] if str(err).strip() else ""
            raise ToolkitError(f"cannot make env {config.env_id!r}: {type(err).__name__}: {message}") from None
        if not isinstance(env.action_space, gym.spaces.Box):
            raise ToolkitError(f"{config.env_id} has a {type(env.action_space).__name__} action space; "
                               "this PPO needs a Box (continuous) action space")
        return env
    env = ArmReachEnv(config.stage, config.env, scenarios=scenarios)
    if config.smdp:
        env = OptionsWrapper(env, options_for(config, training=True))
    return env


#: the low level of each SMDP algorithm, as an import string resolved on use (ppo-smdp: P-control)
LOW_LEVELS = {"ppo-smdp-mpc": "arl.shared.control.hybrid:HybridLowLevel"}


def options_for(config: TrainConfig, training: bool = False) -> OptionsConfig:
    """The options config with eq. (6)'s gamma tied to PPO's, and the MPC low level for ppo-smdp-mpc.

    ``training=True`` (the training envs): a ppo-smdp-mpc run whose
    ``hybrid.train_low_level`` is "option" gets the options' P-control instead, so its
    high level trains as PPO+SMDP does; the MPC executes it everywhere else. With the MPC
    in the loop, its ``free_replan_every`` is ``hybrid.train_free_replan_every`` there. The
    hybrid's module (and with it cvxpy) is imported only when a run uses it.
    """
    entry = LOW_LEVELS.get(config.algo)
    hybrid = config.hybrid
    if training and entry:
        if hybrid.train_low_level == "option":
            entry = None
        elif hybrid.train_free_replan_every != hybrid.mpc.free_replan_every:
            hybrid = replace(hybrid, mpc=replace(hybrid.mpc, free_replan_every=hybrid.train_free_replan_every))
    low_level = resolve(entry)(hybrid) if entry else None
    return replace(config.options, gamma=config.ppo.gamma, low_level=low_level)


def set_difficulty(envs: SerialVectorEnv | AsyncCopies, level: int) -> None:
    """Make every env copy generate its next scenarios at difficulty ``level`` (the curriculum)."""
    envs.set_difficulty(level)


class SerialVectorEnv(gym.vector.VectorEnv):
    """In-process vector env with same-step autoreset and only the infos the training loop reads.

    ``step`` returns ``infos`` with ``final_obs`` / ``final_info`` (lists with
    ``None`` for copies whose episode did not end) and, when the envs report
    them (SMDP), ``duration`` and ``undiscounted_reward`` arrays and
    ``step_info``, the list of every copy's info.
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
        step_info: list = [None] * self.num_envs
        for i, env in enumerate(self.envs):
            obs, self._rew[i], self._term[i], self._trunc[i], info = env.step(actions[i])
            step_info[i] = info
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
            infos["step_info"] = step_info
        return self._obs.copy(), self._rew.copy(), self._term.copy(), self._trunc.copy(), infos

    def set_difficulty(self, level: int) -> None:
        for env in self.envs:
            env.unwrapped.set_difficulty(level)

    def close_extras(self, **kwargs):
        for env in self.envs:
            env.close()


def unbatch_final(infos: dict, i: int) -> tuple[np.ndarray | None, dict | None]:
    """Final obs/info of copy ``i`` (``None, None`` unless its episode ended at this step)."""
    fo, fi = infos.get("final_obs"), infos.get("final_info")
    if fo is None:
        return None, None
    return fo[i], fi[i]


def step_durations(infos: dict, rewards: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Durations tau and undiscounted rewards of the decisions just taken.

    A flat env's decision lasts one step (tau = 1, reward as given): flat PPO is
    the SMDP path with duration 1.
    """
    if "duration" not in infos:
        return np.ones(rewards.shape[0]), np.array(rewards, dtype=float)  # a copy: the loop adds bootstraps
    return infos["duration"], infos["undiscounted_reward"]


class AsyncCopies:
    """``vector = "async"``: the env copies in subprocesses (:class:`~arl.shared.runs.async_copies.CopyWorkers`),
    each collecting its own rollout, with the spaces the agent is built from. Not a lockstep vector env:
    the training loop's ``_collect_async`` hands every copy the frozen policy and gathers their rollouts."""

    def __init__(self, config: TrainConfig):
        from arl.shared.runs.async_copies import CopyWorkers

        probe = make_env(config)   # for the spaces only
        self.single_observation_space, self.single_action_space = probe.observation_space, probe.action_space
        probe.close()
        self.num_envs = config.num_envs
        self.workers = CopyWorkers([EnvFactory(config.to_dict()) for _ in range(config.num_envs)])

    def reset(self, seed: int):
        return self.workers.reset(seed).astype(np.float32), {}

    def set_difficulty(self, level: int) -> None:
        self.workers.set_difficulty(level)

    def close(self) -> None:
        self.workers.close()


def make_vector_env(config: TrainConfig) -> SerialVectorEnv | AsyncCopies:
    """The training envs: ``SerialVectorEnv`` (in-process, lockstep) or ``AsyncCopies`` (a process per copy)."""
    if config.vector == "serial":
        return SerialVectorEnv([EnvFactory(config.to_dict()) for _ in range(config.num_envs)])
    if config.vector == "async":
        return AsyncCopies(config)
    raise ToolkitError(f"unknown vector mode {config.vector!r}; use 'serial' or 'async'")


def set_duration_caps(envs: SerialVectorEnv, caps: list[int]) -> None:
    """Cap the next macro-action of copy ``i`` at ``caps[i]`` primitive steps (exact training budgets).

    Sets :attr:`~arl.shared.control.options.OptionsWrapper.duration_cap` in each copy.
    """
    for env, cap in zip(envs.envs, caps):
        env.duration_cap = int(cap)

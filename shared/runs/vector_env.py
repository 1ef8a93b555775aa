"""The training env of a config: the stage env wrapped for the SMDP agents, or any gymnasium id.

:func:`make_env` builds one copy; :mod:`arl.shared.runs.copies` runs several of
them, in this process or one process each. :func:`options_for` fits the options'
settings to the run: eq. (6)'s gamma tied to PPO's, and the hybrid's MPC under
the options of ``ppo-smdp-mpc``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import gymnasium as gym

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
        elif hybrid.train_free_replan_every != getattr(hybrid.mpc, "free_replan_every", 1):
            hybrid = replace(hybrid, mpc=replace(hybrid.mpc, free_replan_every=hybrid.train_free_replan_every))
    low_level = resolve(entry)(hybrid) if entry else None
    return replace(config.options, gamma=config.ppo.gamma, low_level=low_level)

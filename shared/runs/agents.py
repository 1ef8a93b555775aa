"""Agents: building one for a config, loading one from a checkpoint, and trained agents as controllers, for ``arl evaluate --controller ppo|ppo-smdp --checkpoint PATH``.

A controller acts one primitive step at a time (:mod:`arl.shared.control.baselines`):

* :class:`PolicyController` - the flat PPO policy, deterministic (the Gaussian mean).
* :class:`SMDPController` - the options agent: at each decision it takes the
  modes of option, parameter and duration, then runs the macro-action through
  the same :class:`~arl.shared.control.options.OptionExecutor` as training's
  :class:`~arl.shared.control.options.OptionsWrapper`; ``decisions`` counts macro-actions
  and ``layer`` says which layer produced the last action.

Both normalise observations with the statistics saved in the checkpoint.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from arl.shared.errors import ToolkitError
from arl.shared.control.options import OptionExecutor, StallRecovery
from arl.shared.rl.ppo import PPOAgent
from arl.shared.rl.smdp import SMDPAgent
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import ALGOS, TrainConfig
from arl.shared.runs.vector_env import make_env, options_for
from arl.shared.world.stages import get_stage


def _check_obs(agent, obs: np.ndarray, name: str) -> None:
    expected = agent.obs_dim
    if obs.shape[-1] != expected:
        raise ToolkitError(f"{name}: the checkpoint expects observations of size {expected}, the env gives "
                           f"{obs.shape[-1]}; evaluate on the stage/env config it was trained on")


class PolicyController:
    """Deterministic flat PPO policy as a controller."""

    name = "ppo"

    def __init__(self, agent, dim: int | None = None):
        self.agent = agent
        self.decisions = 0
        self.layer = "policy"

    def reset(self, env) -> None:
        self.decisions = 0

    def act(self, obs, info):
        obs = np.asarray(obs, dtype=np.float32)
        _check_obs(self.agent, obs, self.name)
        self.decisions += 1
        action, _, _ = self.agent.act(self.agent.obs_rms.normalize(obs[None]), deterministic=True)
        return np.clip(action[0], -1.0, 1.0).astype(np.float32)


class SMDPController:
    """The options agent, evaluated primitive step by primitive step with the training semantics."""

    name = "ppo-smdp"

    def __init__(self, agent, options_config, dim: int):
        self.agent = agent
        self.executor = OptionExecutor(options_config, dim)
        self.recovery = StallRecovery(options_config.recovery, options_config.max_duration)
        self.recovery_detours = 0
        self.recovery_reconfigurations = 0
        self.recovery_clear_configurations = 0
        self.env = None
        self.active = False
        self.decisions = 0
        self.layer = "option"

    def reset(self, env) -> None:
        self.env = env
        self.active = False
        self.decisions = 0
        self.recovery_detours += self.recovery.detours   # the episode before's, kept for diagnostics()
        self.recovery_reconfigurations += self.recovery.reconfigured
        self.recovery_clear_configurations += self.recovery.cleared
        self.recovery.reset()

    def act(self, obs, info):
        obs = np.asarray(obs, dtype=np.float32)
        _check_obs(self.agent, obs, self.name)
        self.recovery.observe(self.env)
        # the previous primitive step's info decides whether the running option ends (rolling horizon)
        if self.active and self.executor.advance(info):
            self.active = False
        if not self.active:
            decision = self.recovery.decision(self.env, self.executor.ended_by)   # None: the policy decides
            if decision is None:
                decision = self.agent.act(self.agent.obs_rms.normalize(obs[None]), deterministic=True)[0][0]
            self.executor.begin(self.env, decision, joints=self.recovery.take_joints())
            self.active = True
            self.decisions += 1
        action = self.executor.action(self.env)
        self.layer = self.executor.layer
        return np.asarray(action, dtype=np.float32)

    def reset_diagnostics(self) -> None:
        self.recovery_detours = 0
        self.recovery_reconfigurations = 0
        self.recovery_clear_configurations = 0
        self.recovery.reset()
        if hasattr(self.executor.config.low_level, "reset_diagnostics"):
            self.executor.config.low_level.reset_diagnostics()

    def diagnostics(self) -> dict[str, Any]:
        """The MPC layer's counters for ppo-smdp-mpc (``mpc_steps``, ...) and, with a stall recovery, the
        detours, reconfigurations and clear configurations it started (``recovery_detours``,
        ``recovery_reconfigurations``, ``recovery_clear_configurations``)."""
        low = self.executor.config.low_level
        out = low.diagnostics() if hasattr(low, "diagnostics") else {}
        if self.recovery.config.sides:
            out["recovery_detours"] = self.recovery_detours + self.recovery.detours
        if self.recovery.config.reconfigure:
            out["recovery_reconfigurations"] = self.recovery_reconfigurations + self.recovery.reconfigured
        if self.recovery.config.clear_configuration:
            out["recovery_clear_configurations"] = self.recovery_clear_configurations + self.recovery.cleared
        return out


def build_agent(config: TrainConfig, observation_space, action_space) -> PPOAgent:
    """The untrained agent of ``config`` for these spaces (seeded by ``config.seed``)."""
    obs_dim = int(np.prod(observation_space.shape))
    if config.algo == "ppo":
        return PPOAgent.build(obs_dim, int(np.prod(action_space.shape)), config.ppo, config.seed)
    if config.smdp:
        opt = config.options
        continuous = opt.mode == "continuous"
        # the decision vector is [o, param..., d]; in discrete mode the (unused) heads get size 1
        param_dim = int(action_space.shape[0]) - 2 if continuous else 1
        return SMDPAgent.build(obs_dim, param_dim, config.ppo, config.seed, opt.num_options, opt.max_duration,
                               continuous, opt.default_bias)
    raise ToolkitError(f"unknown algo {config.algo!r}; known: {', '.join(ALGOS)}")


def controller_for_agent(agent, config: TrainConfig):
    """The controller of an in-memory agent (training's periodic evaluation uses this)."""
    if config.smdp:
        controller = SMDPController(agent, options_for(config), get_stage(config.stage).dim)
        controller.name = config.algo
        return controller
    return PolicyController(agent)


def load_agent(path: str | Path):
    """``(agent, TrainConfig)`` from a checkpoint file or a run directory (its ``checkpoints/latest.pt``).

    The agent's weights and observation-normaliser statistics are restored; it
    is ready for ``agent.act(agent.obs_rms.normalize(obs), deterministic=True)``.
    """
    state = read_checkpoint(path)
    config = TrainConfig.from_dict(state["config"], f"{state['path']} (config)")
    env = make_env(config)
    try:
        agent = build_agent(config, env.observation_space, env.action_space)
    finally:
        env.close()
    check_agent_state(agent, state["agent"], state["path"])
    try:
        agent.load_state_dict(state["agent"])
    except (RuntimeError, KeyError, TypeError, ValueError) as err:
        raise ToolkitError(f"checkpoint {state['path']} does not match its own config ({err.__class__.__name__}); "
                           "it may come from another toolkit version") from None
    agent.policy.eval()
    return agent, config


def check_agent_state(agent: PPOAgent, saved: dict[str, Any], source: str) -> None:
    """Refuse, naming the field, saved weights that do not fit ``agent`` (built from the checkpoint's own
    config): a missing or extra policy tensor, one of another shape, a normaliser of another size."""
    expected = agent.state_dict()
    names, given = set(expected["policy"]), set(saved["policy"])
    for name in sorted(names ^ given):
        problem = "is missing" if name in names else "is not a tensor of this agent"
        raise ToolkitError(f"checkpoint {source}: field 'agent.policy.{name}' {problem}; the checkpoint does not "
                           "match its own config (another toolkit version?)")
    for name, tensor in expected["policy"].items():
        if tuple(saved["policy"][name].shape) != tuple(tensor.shape):
            raise ToolkitError(f"checkpoint {source}: field 'agent.policy.{name}' has shape "
                               f"{tuple(saved['policy'][name].shape)}, the agent's config needs {tuple(tensor.shape)}")
    rms, saved_rms = expected["obs_rms"], saved["obs_rms"]
    if rms and (not saved_rms or tuple(np.shape(saved_rms.get("mean"))) != tuple(np.shape(rms["mean"]))):
        shape = tuple(np.shape(saved_rms.get("mean"))) if saved_rms else None
        raise ToolkitError(f"checkpoint {source}: field 'agent.obs_rms.mean' has shape {shape}, the agent "
                           f"observes {agent.obs_dim} values")


def make_policy_controller(path: str | Path, algo: str | None = None):
    """A deterministic controller for the checkpoint at ``path`` (file or run directory).

    ``algo`` (the ``--controller`` name) is checked against the checkpoint's.
    """
    agent, config = load_agent(path)
    if algo is not None and algo != config.algo:
        raise ToolkitError(f"{path} holds a {config.algo} agent; use --controller {config.algo}")
    if config.env_id is not None:
        raise ToolkitError(f"{path} was trained on {config.env_id}, not a reaching stage; "
                           "arl evaluate runs reaching scenarios only")
    return controller_for_agent(agent, config)


def checkpoint_controller(dim: int, algo: str, checkpoint: str | Path | None = None, **_: Any):
    """Registry factory of the learned controllers (:mod:`arl.shared.runs.registry`): needs ``checkpoint``."""
    if checkpoint is None:
        raise ToolkitError(f"--controller {algo} needs --checkpoint PATH (a run directory or .pt file)")
    return make_policy_controller(checkpoint, algo)

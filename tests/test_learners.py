"""What the three learners share: the same observation, and a hybrid that starts no worse than its MPC."""

import numpy as np
import pytest
from arl.shared.experiments.promotion import promoted_config
from arl.shared.rl.networks import IdentityNormalizer
from arl.shared.runs.agents import build_agent, controller_for_agent
from arl.shared.runs.config import ALGOS, make_preset
from arl.shared.runs.evaluation import evaluate
from arl.shared.runs.registry import make_controller
from arl.shared.runs.vector_env import make_env
from arl.shared.task.suites import kind_suite


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_every_learner_observes_the_same_vector(stage):
    spaces = {}
    for algo in ALGOS:
        env = make_env(make_preset("quick", algo, stage))
        spaces[algo] = env.observation_space
        env.close()
    assert len({(s.shape, s.low.tobytes(), s.high.tobytes()) for s in spaces.values()}) == 1
    # obstacle velocities and radii, the joint configuration and the time left are in it: what the options,
    # the MPC and the choice among the options use, flat PPO sees too
    dim, joints = (2, 3) if stage == "2d" else (3, 7)
    assert spaces["ppo"].shape[0] == 13 * dim + 6 + 2 * joints + 1


class _AlwaysTheGoal:
    """A scripted high level: Move to Waypoint with parameter 0 (the goal itself) at every decision."""

    def __init__(self, dim: int):
        self.dim = dim
        self.obs_dim = None

    def act(self, obs_norm, deterministic=True):
        decision = np.zeros((obs_norm.shape[0], self.dim + 2), dtype=np.float32)
        decision[:, -1] = 8.0
        return decision, None, None


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_a_hybrid_that_always_picks_the_goal_itself_is_the_mpc_alone_episode_for_episode(stage):
    """Move to Waypoint with parameter 0 under the hybrid's MPC tracks the goal at every step, as the MPC
    alone does: the same steps, outcomes and returns on every scene kind of the wide family. The stall
    recovery (the 3D preset's) is a scripted layer beside the high level, and is off here: it exists to
    leave where the MPC alone stalls."""
    from dataclasses import replace

    from arl.shared.control.options import OptionExecutor, RecoveryConfig
    from arl.shared.runs.agents import SMDPController
    from arl.shared.runs.vector_env import options_for

    config = make_preset("standard", "ppo-smdp-mpc", stage)
    dim = 2 if stage == "2d" else 3
    options = replace(options_for(config), recovery=RecoveryConfig())
    scripted = SMDPController(_AlwaysTheGoal(dim), options, dim)
    scripted.agent.obs_rms = IdentityNormalizer()
    scripted.agent.obs_dim = make_env(config).observation_space.shape[0]
    suite = kind_suite(stage, per_kind=2 if stage == "2d" else 1, seed=77)
    hybrid = evaluate(scripted, suite, config.env, stage)["episodes"]
    mpc = evaluate(make_controller("mpc", dim, config=config.hybrid.mpc), suite, config.env, stage)["episodes"]
    keys = ("scenario", "success", "collided", "steps", "return")
    assert [{k: e[k] for k in keys} for e in hybrid] == [{k: e[k] for k in keys} for e in mpc]
    assert isinstance(scripted.executor, OptionExecutor)


@pytest.mark.parametrize("algo", ["ppo-smdp", "ppo-smdp-mpc"])
def test_an_untrained_options_agent_decides_move_to_waypoint_with_parameter_zero(algo):
    """The default decision (OptionsConfig.default_bias): the goal itself, whatever the observation."""
    config = make_preset("standard", algo, "2d")
    env = make_env(config)
    agent = build_agent(config, env.observation_space, env.action_space)
    obs = np.stack([env.reset(seed=k)[0] for k in range(16)])
    env.close()
    decision, _, _ = agent.act(agent.obs_rms.normalize(obs), deterministic=True)
    assert (decision[:, 0] == 0).all() and np.abs(decision[:, 1:-1]).max() == 0.0


def test_promotion_trains_with_the_3d_presets_learning_rate():
    config_2d = make_preset("quick", "ppo-smdp", "2d")
    assert config_2d.ppo.learning_rate != make_preset("quick", "ppo-smdp", "3d").ppo.learning_rate
    promoted = promoted_config(config_2d)
    assert promoted.stage == "3d"
    assert promoted.ppo.learning_rate == make_preset("quick", "ppo-smdp", "3d").ppo.learning_rate
    assert promoted.total_timesteps == make_preset("quick", "ppo-smdp", "3d").total_timesteps


def test_a_hybrid_trained_on_the_options_p_control_trains_as_ppo_smdp_and_is_executed_by_the_mpc(tmp_path):
    """hybrid.train_low_level="option": the high level's training is PPO+SMDP's, step for step; the
    controller that evaluates it runs the whole-arm MPC under it."""
    from dataclasses import replace

    from arl.shared.control.hybrid import HybridLowLevel
    from arl.shared.runs.agents import load_agent
    from arl.shared.runs.training import train
    from arl.shared.viz.curves import read_progress

    curves = {}
    for algo in ("ppo-smdp", "ppo-smdp-mpc"):
        config = make_preset("standard", algo, "2d", total_timesteps=1500, eval_episodes=0,
                             checkpoint_every=10**12)
        assert config.hybrid.train_low_level == ("option" if algo == "ppo-smdp-mpc" else "mpc")  # 2D standard
        # the same PPO settings for both (the standard hybrid's own, a warm start and a smaller step, differ)
        config = replace(config, ppo=make_preset("standard", "ppo-smdp", "2d").ppo)
        train(config, tmp_path / algo, progress=False)
        curves[algo] = read_progress(tmp_path / algo)
    for column in ("timesteps", "return_mean", "policy_loss", "value_loss", "option_share_move_to_configuration"):
        assert list(curves["ppo-smdp"][column]) == list(curves["ppo-smdp-mpc"][column]), column
    agent, config = load_agent(tmp_path / "ppo-smdp-mpc")
    assert isinstance(controller_for_agent(agent, config).executor.config.low_level, HybridLowLevel)
    assert make_preset("standard", "ppo-smdp-mpc", "3d").hybrid.train_low_level == "mpc"
    with pytest.raises(Exception, match="train_low_level"):
        replace(config.hybrid, train_low_level="pid")

"""What the three learners share: the same observation, and a hybrid that starts no worse than its MPC."""

import pytest
from arl.shared.experiments.promotion import promoted_config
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
    # obstacle velocities and radii are in it: what the options and the MPC use, flat PPO sees too
    assert spaces["ppo"].shape[0] == 13 * (2 if stage == "2d" else 3) + 6


def test_an_untrained_hybrid_reaches_open_goals_as_often_as_the_mpc_alone():
    config = make_preset("quick", "ppo-smdp-mpc", "2d")
    env = make_env(config)
    agent = build_agent(config, env.observation_space, env.action_space)
    env.close()
    suite = kind_suite("2d", ["open"], 6, seed=4242)
    hybrid = evaluate(controller_for_agent(agent, config), suite, config.env, "2d")["summary"]
    mpc = evaluate(make_controller("mpc", 2), suite, config.env, "2d")["summary"]
    assert mpc["success_rate"] == 1.0
    assert hybrid["success_rate"] >= mpc["success_rate"] and hybrid["collision_rate"] == 0.0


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
        train(config, tmp_path / algo, progress=False)
        curves[algo] = read_progress(tmp_path / algo)
    for column in ("timesteps", "return_mean", "policy_loss", "value_loss", "option_share_move_to_configuration"):
        assert list(curves["ppo-smdp"][column]) == list(curves["ppo-smdp-mpc"][column]), column
    agent, config = load_agent(tmp_path / "ppo-smdp-mpc")
    assert isinstance(controller_for_agent(agent, config).executor.config.low_level, HybridLowLevel)
    assert make_preset("standard", "ppo-smdp-mpc", "3d").hybrid.train_low_level == "mpc"
    with pytest.raises(Exception, match="train_low_level"):
        replace(config.hybrid, train_low_level="pid")

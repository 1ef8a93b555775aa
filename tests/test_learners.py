"""What the three learners share: the same observation, and a hybrid that starts no worse than its MPC."""

import pytest

from shared.experiments.promotion import promoted_config
from shared.runs.agents import build_agent, controller_for_agent
from shared.runs.config import ALGOS, make_preset
from shared.runs.evaluation import evaluate
from shared.runs.registry import make_controller
from shared.runs.vector_env import make_env
from shared.task.suites import kind_suite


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

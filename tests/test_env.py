import gymnasium as gym
import numpy as np
import pytest
from arl.shared.errors import ToolkitError
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.observation import observation_labels, observation_size, unpack_observation
from arl.shared.task.reward import PAPER
from arl.shared.task.scenario import ObstacleSpec, Scenario
from gymnasium.utils.env_checker import check_env


def test_check_env_is_clean():
    env = gym.make("ARL/PlanarArmReach-v0", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)


def test_check_env_extended_observation():
    check_env(gym.make("ARL/PlanarArmReach-v0", config=EnvConfig(extended_obs=True)).unwrapped)


def test_observation_holds_the_paper_state_in_fixed_slots():
    env = ArmReachEnv("2d")
    scenario = Scenario("o", "2d", (0.6, 0.4), obstacles=(ObstacleSpec((0.3, -0.5), 0.08, (0.1, 0.0)),))
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    assert obs.shape == (observation_size(2, extended=True, n_joints=3),) == (39,)  # the default: the extended layout
    assert len(observation_labels(2)) == 15                          # of which the paper's state and mask come first
    parts = unpack_observation(obs, 2)
    np.testing.assert_allclose(parts["ee"], env.world.ee_position, atol=1e-6)
    np.testing.assert_allclose(parts["goal"], [0.6, 0.4], atol=1e-6)
    np.testing.assert_allclose(parts["obstacles"][0], [0.3, -0.5], atol=1e-6)
    np.testing.assert_allclose(parts["obstacles"][1:], 0.0)
    np.testing.assert_allclose(parts["mask"], [1, 0, 0])
    assert observation_size(2, True, 3) == len(observation_labels(2, True, 3)) == 15 + 2 + 12 + 3 + 2 * 3 + 1


def test_success_terminates_with_goal_bonus():
    env = ArmReachEnv("2d", EnvConfig(reward=PAPER))
    obs, info = env.reset(seed=0, options={"scenario": Scenario("g", "2d", (0.6, 0.4))})
    for _ in range(200):
        direction = env.goal - env.world.ee_position
        obs, r, terminated, truncated, info = env.step(env.action_from_command(
            4.0 * direction if np.linalg.norm(direction) < 0.1 else 0.5 * direction / np.linalg.norm(direction)))
        if terminated:
            break
    assert terminated and info["is_success"] and info["r_goal"] == 500.0
    assert info["goal_distance"] < 0.05


def test_reaching_the_goal_while_colliding_is_a_collision_not_a_success():
    env = ArmReachEnv("2d", EnvConfig())
    scenario = Scenario("at-goal-hit", "2d", (1.2, 0.0), start_joints=(0.0, 0.0, 0.0),
                        obstacles=(ObstacleSpec((1.2, 0.05), 0.05, (0.0, 0.0)),))  # touching the hand at the goal
    env.reset(seed=0, options={"scenario": scenario})
    _, _, terminated, _, info = env.step(np.zeros(2))
    assert info["goal_distance"] < env.config.delta_goal and info["collision"]
    assert terminated and not info["is_success"]


def test_truncation_at_max_steps():
    env = ArmReachEnv("2d", EnvConfig(max_steps=7))
    env.reset(seed=0)
    for _ in range(7):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
    assert truncated and not terminated


def test_collision_can_be_configured_not_to_terminate():
    env = ArmReachEnv("2d", EnvConfig(terminate_on_collision=False))
    scenario = Scenario("hit", "2d", (0.0, 1.0), start_joints=(0.0, 0.0, 0.0),
                        obstacles=(ObstacleSpec((0.7, 0.3), 0.08, (0.0, -0.5)),))
    env.reset(seed=0, options={"scenario": scenario})
    hits = 0
    for _ in range(30):
        _, _, terminated, _, info = env.step(np.zeros(2))
        hits += info["collision"]
        assert not terminated
    assert hits > 0


def _rollout(seed):
    env = gym.make("ARL/PlanarArmReach-v0")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(50):
        obs, r, te, tr, _ = env.step(env.action_space.sample())
        out.append(np.append(obs, r))
        if te or tr:
            obs, _ = env.reset()
    return np.concatenate(out)


def test_same_seed_same_numbers():
    np.testing.assert_array_equal(_rollout(3), _rollout(3))
    assert not np.array_equal(_rollout(3), _rollout(4))


def test_render_returns_an_rgb_image():
    env = ArmReachEnv("2d", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8


def test_unknown_render_mode_is_refused():
    with pytest.raises(ValueError, match="render_mode"):
        ArmReachEnv("2d", render_mode="human")


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_the_observation_holds_the_joint_configuration_and_the_time_left(stage):
    from arl.shared.task.observation import observation_slices

    env = ArmReachEnv(stage, EnvConfig(max_steps=40))
    obs, _ = env.reset(seed=5)
    s = observation_slices(env.dim, True, env.world.n_joints)
    assert obs[s["time_left"]][0] == 1.0
    for k in range(1, 4):
        obs, *_ = env.step(env.action_space.sample())
        q = env.world.joint_positions
        np.testing.assert_allclose(obs[s["joints_sin"]], np.sin(q), atol=1e-6)
        np.testing.assert_allclose(obs[s["joints_cos"]], np.cos(q), atol=1e-6)
        assert obs[s["time_left"]][0] == pytest.approx(1.0 - k / 40)
    assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("limit", [40, 100, 500])
def test_the_time_left_in_steps_means_the_same_seconds_whatever_the_episode_limit(limit):
    from arl.shared.task.observation import observation_slices

    env = ArmReachEnv("2d", EnvConfig(max_steps=limit, time_left_steps=400))
    obs, _ = env.reset(seed=5)
    slot = observation_slices(env.dim, True, env.world.n_joints)["time_left"]
    assert obs[slot][0] == pytest.approx(min(limit / 400, 1.0))
    obs, *_ = env.step(env.action_space.sample())
    assert obs[slot][0] == pytest.approx(min((limit - 1) / 400, 1.0))
    assert env.observation_space.contains(obs)
    env.close()


def test_a_time_left_scale_below_one_step_is_refused():
    with pytest.raises(ToolkitError, match="time_left_steps"):
        EnvConfig(time_left_steps=0)

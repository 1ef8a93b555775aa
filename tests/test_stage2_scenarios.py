import json

import gymnasium as gym
import numpy as np
import pytest
from arl.shared.errors import ScenarioError
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.feasibility import START_CLEARANCE
from arl.shared.task.observation import observation_labels, observation_size, unpack_observation
from arl.shared.task.scenario import ObstacleSpec, Scenario, load_suite, parse_suite
from arl.shared.task.suites import default_suite, generate_suite
from arl.shared.world.stages import get_stage
from arl.stage2_3d import kinematics
from gymnasium.utils.env_checker import check_env

SPEC = get_stage("3d")

GOOD = {"name": "kuka-01", "stage": "3d", "seed": 3, "goal": [0.5, 0.2, 0.5],
        "start_joints": [0.0, 0.5, 0.0, -1.5, 0.0, 0.6, 0.0],
        "obstacles": [{"position": [0.4, -0.3, 0.6], "radius": 0.08, "velocity": [0.0, 0.1, 0.0]}]}


def _with(**changes):
    s = json.loads(json.dumps(GOOD))
    s.update(changes)
    return s


def test_stage_figures_are_measured_on_the_urdf():
    m = kinematics.model()
    assert SPEC.n_joints == 7 and SPEC.dim == 3 and SPEC.env_id == "ARL/KukaReach-v0"
    np.testing.assert_allclose(SPEC.joint_low, m.joint_low)
    np.testing.assert_allclose(SPEC.joint_high, m.joint_high)
    assert SPEC.joint_high[1] == pytest.approx(2.0944, abs=1e-4)  # 120 deg, from the URDF
    # the straight arm reaches exactly `reach` from the shoulder, and no sampled pose reaches farther
    straight = kinematics.link_points(np.zeros(7))
    assert np.linalg.norm(straight[-1] - SPEC.base) == pytest.approx(SPEC.reach, abs=1e-6)
    assert SPEC.reach == pytest.approx(0.901, abs=1e-3)
    rng = np.random.default_rng(1)
    for _ in range(200):
        points = kinematics.link_points(rng.uniform(m.joint_low, m.joint_high))
        np.testing.assert_allclose(points[2], SPEC.base, atol=1e-6)  # the shoulder never moves
        assert kinematics.min_reach() - 1e-6 <= np.linalg.norm(points[-1] - SPEC.base) <= SPEC.reach + 1e-6


def test_check_env_is_clean():
    env = gym.make("ARL/KukaReach-v0", render_mode="rgb_array")
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_observation_is_the_paper_state_in_3_vectors_then_the_mask():
    env = ArmReachEnv("3d")
    scenario = Scenario("o", "3d", (0.5, 0.2, 0.5), obstacles=(ObstacleSpec((0.3, -0.5, 0.4), 0.08, (0.1, 0.0, 0.0)),))
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    assert obs.shape == (observation_size(3, extended=True, n_joints=7),) == (60,)  # the default: the extended layout
    assert len(observation_labels(3)) == 21 and len(observation_labels(3, extended=True, n_joints=7)) == 60
    parts = unpack_observation(obs, 3)
    np.testing.assert_allclose(parts["ee"], env.world.ee_position, atol=1e-6)
    np.testing.assert_allclose(parts["goal"], [0.5, 0.2, 0.5], atol=1e-6)
    np.testing.assert_allclose(parts["obstacles"][0], [0.3, -0.5, 0.4], atol=1e-6)
    np.testing.assert_allclose(parts["mask"], [1, 0, 0])
    np.testing.assert_allclose(obs[:18], np.concatenate([parts["ee"], parts["obstacles"].ravel(), parts["goal"],
                                                         parts["ee_velocity"]]))
    _, _, _, _, info = env.step(np.array([1.0, 0.0, 0.0], dtype=np.float32))
    assert set(info) == {"r_dist", "r_prog", "r_goal", "r_time", "r_coll", "r_move", "r_expl",
                         "is_success", "collision", "clearance", "goal_distance", "steps"}
    env.close()


def _rollout(seed):
    env = gym.make("ARL/KukaReach-v0")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(40):
        obs, r, te, tr, _ = env.step(env.action_space.sample())
        out.append(np.append(obs, r))
        if te or tr:
            obs, _ = env.reset()
    env.close()
    return np.concatenate(out)


def test_same_seed_same_numbers():
    np.testing.assert_array_equal(_rollout(5), _rollout(5))
    assert not np.array_equal(_rollout(5), _rollout(6))


def test_rgb_array_render_through_the_env():
    env = gym.make("ARL/KukaReach-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    env.close()


def test_the_example_loads():
    suite = parse_suite([GOOD, {"name": "mini", "stage": "3d", "goal": [0.6, -0.2, 0.4]}], "kuka.json")
    assert suite[1].resolved().start_joints == SPEC.default_start_joints
    assert suite[0].obstacles[0].velocity == (0.0, 0.1, 0.0)


BAD = [
    ("joint count", _with(start_joints=[0.0] * 6), "field 'start_joints': must have 7 values, got 6"),
    ("joint beyond its URDF limit", _with(start_joints=[0.0, 2.2, 0.0, -1.5, 0.0, 0.6, 0.0]),
     "field 'start_joints[1]': 2.2 is outside the joint limits [-2.09439510239, 2.09439510239]"),
    ("goal below the floor", _with(goal=[0.5, 0.0, -0.1]), "field 'goal': [0.5, 0.0, -0.1] is below the floor"),
    ("goal outside the workspace", _with(goal=[-0.5, 0.0, 0.5]), "field 'goal': [-0.5, 0.0, 0.5] is outside the workspace"),
    ("goal beyond reach", _with(goal=[0.8, 0.5, 0.9]), "field 'goal': [0.8, 0.5, 0.9] is 1.087 m from the base, "
                                                      "beyond the arm's reach of 0.901 m"),
    ("goal inside the smallest reach", _with(goal=[0.1, 0.1, 0.5]), "inside the smallest reach of 0.329 m"),
    ("goal with 2 values", _with(goal=[0.5, 0.2]), "field 'goal': must have 3 values, got 2"),
    ("start pose through the floor", _with(start_joints=[0.0, 2.0, 0.0, -0.5, 0.0, 0.0, 0.0]),
     "field 'start_joints': puts a joint of the arm below the floor"),
    ("obstacle outside the workspace", _with(obstacles=[{"position": [0.4, -0.3, 1.5], "radius": 0.08}]),
     "field 'obstacles[0].position': [0.4, -0.3, 1.5] is outside the workspace"),
]


@pytest.mark.parametrize("label, raw, message", BAD, ids=[b[0] for b in BAD])
def test_bad_3d_input_gives_one_line_error_naming_file_scenario_field(tmp_path, label, raw, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps([raw]))
    with pytest.raises(ScenarioError) as err:
        load_suite(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{path}: scenario 'kuka-01' (#0): field ")
    assert message in text


def test_default_suite_gives_sensible_3d_tasks():
    suite = default_suite("3d", per_level=5)
    assert len(suite) == 20 and suite == default_suite("3d", per_level=5)
    assert parse_suite([s.to_dict() for s in suite], "gen") == suite  # every task passes validation
    env = ArmReachEnv("3d")
    for s in suite:
        goal = np.asarray(s.goal)
        assert goal[2] >= 0.15 and SPEC.goal_radii[0] <= np.linalg.norm(goal - SPEC.base) <= SPEC.goal_radii[1]
        arm = kinematics.link_points(np.asarray(s.start_joints))
        assert arm[1:, 2].min() > 0.1
        _, info = env.reset(options={"scenario": s})
        assert not info["collision"] and not env.world.touching_floor
        if s.obstacles:  # spheres start off the arm's link capsules by the generator's margin
            assert info["clearance"] >= START_CLEARANCE - 1e-9
    assert {s.group for s in suite} == {"open", "blocker", "crossing", "three-moving"}
    assert {len(s.obstacles) for s in suite if s.group == "three-moving"} == {3}
    env.close()


def test_greedy_reaches_open_3d_goals():
    env = ArmReachEnv("3d")
    greedy = make_controller("greedy", 3)
    suite = generate_suite("3d", 0, 12, seed=1)
    successes = 0
    for s in suite:
        obs, info = env.reset(options={"scenario": s})
        greedy.reset(env)
        for _ in range(s.max_steps):
            obs, _, terminated, truncated, info = env.step(greedy.act(obs, info))
            if terminated or truncated:
                break
        successes += info["is_success"]
    assert successes >= 10
    env.close()


def test_3d_env_can_run_without_terminating_on_collision():
    env = ArmReachEnv("3d", EnvConfig(terminate_on_collision=False, max_steps=30))
    scenario = Scenario("hit", "3d", (0.5, 0.0, 0.6),
                        obstacles=(ObstacleSpec(tuple(kinematics.link_points(np.array(SPEC.default_start_joints))[4]
                                                      + [0.0, 0.3, 0.0]), 0.08, (0.0, -0.25, 0.0)),))
    env.reset(seed=0, options={"scenario": scenario})
    hits = 0
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(np.zeros(3))
        hits += info["collision"]
        assert not terminated
    assert hits > 0 and truncated
    env.close()

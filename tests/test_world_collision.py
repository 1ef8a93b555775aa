import numpy as np
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.world.contract import World
from arl.stage1_2d.world import PlanarArmWorld


def _collision_course():
    # resting arm along +x from (0,0) to (1.2,0); an obstacle falls onto the middle link
    return Scenario("hit", "2d", (0.0, 1.0), start_joints=(0.0, 0.0, 0.0),
                    obstacles=(ObstacleSpec((0.7, 0.6), 0.08, (0.0, -0.5)),))


def test_world_implements_the_protocol():
    assert isinstance(PlanarArmWorld(), World)


def test_hold_arm_hit_by_obstacle_reports_collision():
    env = ArmReachEnv("2d")
    hold = make_controller("hold", 2)
    obs, info = env.reset(seed=0, options={"scenario": _collision_course()})
    hold.reset(env)
    assert not info["collision"] and info["clearance"] > 0.4
    terminated = False
    steps = 0
    while not terminated and steps < 60:
        obs, reward, terminated, truncated, info = env.step(hold.act(obs, info))
        steps += 1
    assert info["collision"] and terminated
    assert info["r_coll"] == -env.config.reward.w_coll
    # it took about (0.6 - 0.08 - 0.02) / 0.5 s = 1.0 s = 20 steps to arrive
    assert 15 <= steps <= 25


def test_clearance_is_exact_segment_to_circle_distance():
    env = ArmReachEnv("2d")
    scenario = Scenario("c", "2d", (0.0, 1.0), start_joints=(0.0, 0.0, 0.0),
                        obstacles=(ObstacleSpec((0.7, 0.5), 0.1, (0.0, 0.0)),
                                   ObstacleSpec((1.2, -0.6), 0.1, (0.0, 0.0))))
    _, info = env.reset(seed=0, options={"scenario": scenario})
    # nearest: the first obstacle, 0.5 above the link axis; minus its radius and the link half-thickness
    np.testing.assert_allclose(info["clearance"], 0.5 - 0.1 - 0.02, atol=1e-6)


def test_no_collision_without_obstacles():
    env = ArmReachEnv("2d")
    _, info = env.reset(seed=0, options={"scenario": Scenario("o", "2d", (0.5, 0.5))})
    for _ in range(20):
        _, _, _, _, info = env.step(np.array([0.5, 0.5]))
    assert not info["collision"] and info["clearance"] == float("inf")

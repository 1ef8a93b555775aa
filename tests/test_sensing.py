"""The sensed view: each perturbation changes what it should and nothing else.

Every test drives the arm open loop (a fixed, seeded action sequence), so the simulator's trajectory does not
depend on what is sensed; a sensing perturbation must then leave the reward, the info and the true state
exactly as they are without it, and an actuation perturbation must leave the sensing exact.
"""

import math

import numpy as np
import pytest
from arl.shared.control.hybrid import UNCERTAINTY_SIGMAS, planning_obstacles
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.observation import observation_slices
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.world.perturbation import PerturbConfig

SCENE = Scenario("open-field", "2d", (0.9, 0.5), start_joints=(0.3, 0.9, 0.6),
                 obstacles=(ObstacleSpec((-0.6, -0.7), 0.07, (0.12, 0.05)), ObstacleSpec((0.2, 1.0), 0.08, (0.05, -0.1))))
SCENE_3D = Scenario("open-field", "3d", (0.5, 0.3, 0.6),
                    obstacles=(ObstacleSpec((0.2, -0.5, 0.9), 0.08, (0.05, 0.08, -0.02)),))


def _actions(n: int, dim: int = 2, seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-0.6, 0.6, size=(n, dim))


def _run(perturb, actions, scenario=SCENE, joint_rates=None):
    """Step open loop; per step the observation, reward, info, true joints and obstacles, sensed world values."""
    env = ArmReachEnv(scenario.stage, EnvConfig(perturb=perturb, terminate_on_collision=False))
    obs, info = env.reset(seed=11, options={"scenario": scenario})
    out = [_state(env, obs, 0.0, info)]
    for k, action in enumerate(actions):
        if joint_rates is not None:
            env.command_joint_rates(joint_rates[k])
        obs, reward, _, truncated, info = env.step(action)
        out.append(_state(env, obs, reward, info))
        if truncated:
            break
    return env, out


def _state(env, obs, reward, info):
    sim, world = env.simulator, env.world
    return {"obs": obs, "reward": reward, "info": dict(info), "q": sim.joint_positions, "qdot": sim.joint_velocities,
            "obstacles": np.array(sim.obstacles.positions), "velocities": np.array(sim.obstacles.velocities),
            "ee_velocity": sim.ee_velocity, "sensed_q": world.joint_positions,
            "measured_q": getattr(world, "measured_joints", world.joint_positions),
            "sensed_obstacles": np.array(world.obstacles.positions),
            "sensed_velocities": np.array(world.obstacles.velocities), "sensed_ee_velocity": world.ee_velocity,
            "sensed_qdot": world.joint_velocities, "rates": np.array(sim.last_joint_rates)}


def _same_truth(a, b, keys=("reward", "info", "q", "obstacles", "velocities")):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        for key in keys:
            if key in ("reward", "info"):
                assert x[key] == y[key], key
            else:
                np.testing.assert_array_equal(x[key], y[key], err_msg=key)


def test_joint_noise_has_its_standard_deviation_and_touches_nothing_else():
    actions = _actions(150)
    _, clean = _run("none", actions)
    env, noisy = _run({"joint_noise_deg": 1.0}, actions)
    _same_truth(clean, noisy)                                   # the world and the task are untouched
    errors = np.array([s["measured_q"] - s["q"] for s in noisy])
    assert abs(errors.std() - math.radians(1.0)) < 0.1 * math.radians(1.0) and abs(errors.mean()) < 0.002
    filtered = np.array([s["sensed_q"] - s["q"] for s in noisy[20:]])
    assert filtered.std() < errors.std() / 2                    # the joint filter's share
    for s in noisy:                                             # obstacles sensed exactly
        np.testing.assert_array_equal(s["sensed_obstacles"], s["obstacles"])
        np.testing.assert_array_equal(s["sensed_velocities"], s["velocities"])
    sl = observation_slices(2, True, 3)
    obs = np.array([s["obs"] for s in noisy])
    assert np.abs(obs[:, sl["obstacles"]] - np.array([c["obs"][sl["obstacles"]] for c in clean])).max() < 1e-6
    assert np.abs(obs[:, sl["ee"]] - np.array([c["obs"][sl["ee"]] for c in clean])).max() > 1e-3


def test_obstacle_noise_has_its_standard_deviation_and_touches_nothing_else():
    actions = _actions(150)
    _, clean = _run("none", actions)
    _, noisy = _run({"obstacle_noise": 0.01}, actions)
    _same_truth(clean, noisy)
    errors = np.array([s["sensed_obstacles"] - s["obstacles"] for s in noisy])
    assert abs(errors.std() - 0.01) < 0.001 and abs(errors.mean()) < 0.002
    for s in noisy:
        np.testing.assert_array_equal(s["sensed_q"], s["q"])
        np.testing.assert_array_equal(s["sensed_velocities"], s["velocities"])   # handed over: not estimated


def test_estimated_velocities_replace_the_handed_over_ones_and_converge():
    actions = _actions(150)
    _, clean = _run("none", actions)
    env, estimated = _run({"obstacle_noise": 0.01, "estimate_velocities": True}, actions)
    _same_truth(clean, estimated)
    error = np.array([np.linalg.norm(s["sensed_velocities"] - s["velocities"], axis=1) for s in estimated])
    assert error[0].max() > 0.1                                  # unknown at the first reading (estimate 0)
    assert error[-40:].mean() < 0.04                              # converged within a few seconds
    centre_error = np.array([s["sensed_obstacles"] - s["obstacles"] for s in estimated[-40:]])
    assert centre_error.std() < 0.01                              # filtered centres beat the raw 1 cm
    assert np.all(env.world.obstacle_position_std < 0.01) and np.all(env.world.obstacle_velocity_std > 0)


@pytest.mark.parametrize("k", [1, 3])
def test_an_observation_delay_of_k_steps_shows_the_state_of_exactly_k_steps_before(k):
    actions = _actions(60)
    _, clean = _run("none", actions)
    _, late = _run({"observation_delay": k}, actions)
    _same_truth(clean, late)
    for t, s in enumerate(late):
        before = clean[max(t - k, 0)]
        np.testing.assert_array_equal(s["measured_q"], before["q"])
        np.testing.assert_array_equal(s["sensed_qdot"], before["qdot"])
        np.testing.assert_array_equal(s["sensed_ee_velocity"], before["ee_velocity"])
        # the centres k steps old, brought forward at their (handed over) velocity: the latency is known
        np.testing.assert_allclose(s["sensed_obstacles"], before["obstacles"] + k * 0.05 * before["velocities"])
    sl = observation_slices(2, True, 3)
    for t in range(k, len(late)):
        np.testing.assert_array_equal(late[t]["obs"][sl["ee_velocity"]], clean[t - k]["obs"][sl["ee_velocity"]])


@pytest.mark.parametrize("k", [1, 2])
def test_an_actuation_delay_of_k_steps_executes_each_command_exactly_k_steps_later(k):
    actions = _actions(60)
    shifted = np.vstack([np.zeros((k, 2)), actions])[:len(actions)]
    _, clean = _run("none", shifted)
    _, delayed = _run({"actuation_delay": k}, actions)
    _same_truth(clean, delayed, keys=("q", "obstacles", "velocities"))
    for c, d in zip(clean, delayed):
        for key in ("clearance", "collision", "goal_distance", "is_success"):
            assert c["info"][key] == d["info"][key]
        np.testing.assert_array_equal(d["measured_q"], d["q"])    # sensing stays exact


def test_a_rate_gain_error_scales_every_executed_joint_rate_by_its_own_gain():
    rates = np.tile([0.4, -0.3, 0.2], (20, 1))
    env, run = _run({"rate_gain_error": 0.1}, _actions(20), joint_rates=rates)
    gains = env.world.gains
    assert np.all(np.abs(gains - 1.0) <= 0.1) and len(set(gains.tolist())) == 3
    for s in run[1:]:
        np.testing.assert_allclose(s["rates"], gains * rates[0])
    same_env, again = _run({"rate_gain_error": 0.1}, _actions(20), joint_rates=rates)
    np.testing.assert_array_equal(same_env.world.gains, gains)   # drawn from the episode's seed


def test_rate_noise_has_its_standard_deviation():
    rates = np.tile([0.3, -0.2, 0.1], (200, 1))
    _, run = _run({"rate_noise": 0.02}, np.zeros((200, 2)), joint_rates=rates)
    executed = np.array([s["rates"] for s in run[1:]])
    noise = executed - rates[0]
    assert abs(noise.std() - 0.02) < 0.003 and abs(noise.mean()) < 0.003


def test_3d_link_masses_and_damping_are_drawn_per_episode_and_restored_and_2d_ignores_them():
    import pybullet as pb

    env = ArmReachEnv("3d", EnvConfig(perturb=PerturbConfig(randomize=("none",), mass_spread=0.3, damping_spread=0.5)))
    nominal = [pb.getDynamicsInfo(env.simulator.arm, j, physicsClientId=env.simulator.client)[0] for j in range(7)]
    env.reset(seed=0, options={"scenario": SCENE_3D})
    masses = [pb.getDynamicsInfo(env.simulator.arm, j, physicsClientId=env.simulator.client)[0] for j in range(7)]
    ratio = np.array(masses) / np.array(nominal)
    assert np.all(np.abs(ratio - 1.0) <= 0.3 + 1e-9) and np.abs(ratio - 1.0).max() > 0.05
    env.config.perturb = PerturbConfig(randomize=("none",))
    env.reset(seed=0, options={"scenario": SCENE_3D})
    restored = [pb.getDynamicsInfo(env.simulator.arm, j, physicsClientId=env.simulator.client)[0] for j in range(7)]
    np.testing.assert_allclose(restored, nominal)
    actions = _actions(40)
    _, clean = _run("none", actions)
    _, ignored = _run({"mass_spread": 0.3, "damping_spread": 0.5}, actions)
    _same_truth(clean, ignored)


def test_obstacle_motion_changes_the_obstacles_and_nothing_the_arm_does():
    actions = _actions(80)
    _, clean = _run("none", actions)
    _, weaving = _run({"turn_rate_deg": 45}, actions)
    for c, w in zip(clean, weaving):
        np.testing.assert_array_equal(c["q"], w["q"])              # the arm moves as commanded
        np.testing.assert_array_equal(w["sensed_obstacles"], w["obstacles"])  # and senses them exactly
    gap = np.abs(clean[-1]["obstacles"] - weaving[-1]["obstacles"]).max()
    assert gap > 0.05                                              # the obstacles left their straight lines
    speeds = [np.linalg.norm(s["velocities"], axis=1) for s in weaving]
    np.testing.assert_allclose(speeds, [speeds[0]] * len(speeds))  # a weave keeps the speed


def test_the_mpc_plans_against_obstacles_grown_by_the_uncertainty_of_the_sensed_distance():
    env = ArmReachEnv("2d", EnvConfig(perturb={"obstacle_noise": 0.01, "estimate_velocities": True,
                                               "joint_noise_deg": 1.0}))
    env.reset(seed=0, options={"scenario": SCENE})
    for _ in range(10):
        env.step(np.zeros(2))
    world, t = env.world, 0.25
    grown = planning_obstacles(world, t)
    arm = np.linalg.norm(world.ee_jacobian()) * world.joint_position_std.max()
    sigma = np.sqrt(world.obstacle_position_std**2 + (t * world.obstacle_velocity_std) ** 2 + arm**2)
    expected = world.obstacles.radii + UNCERTAINTY_SIGMAS * sigma + 0.5 * world.obstacle_acceleration * t**2
    np.testing.assert_allclose(grown.radii, expected)
    np.testing.assert_array_equal(grown.positions, world.obstacles.positions)
    plain = ArmReachEnv("2d", EnvConfig())
    plain.reset(seed=0, options={"scenario": SCENE})
    assert planning_obstacles(plain.world, t) is plain.world.obstacles   # the simulator is exact


def test_sensed_link_distances_are_the_true_rows_moved_to_the_sensed_joints_to_first_order():
    env = ArmReachEnv("2d", EnvConfig(perturb={"joint_noise_deg": 2.0}))
    env.reset(seed=5, options={"scenario": SCENE})
    env.step(np.zeros(2))
    world, sim = env.world, env.simulator
    offset = world.joint_positions - sim.joint_positions
    assert np.abs(offset).max() > 1e-4
    true_rows, sensed = sim.link_distances(world.obstacles), world.link_distances()
    np.testing.assert_allclose(sensed.distance, true_rows.distance + true_rows.distance_jacobian() @ offset)
    # and that is the distance of the arm at the sensed joints, up to second order in the offset
    points = env.stage.link_points(world.joint_positions)
    moved_error, unmoved_error = 0.0, 0.0
    for i, (centre, radius) in enumerate(zip(world.obstacles.positions, world.obstacles.radii)):
        gaps = []
        for a, b in zip(points[:-1], points[1:]):
            u = np.clip((centre - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            gaps.append(np.linalg.norm(centre - (a + u * (b - a))) - radius - env.stage.link_radius)
        first_order = sensed.distance[sensed.obstacle == i].min()
        assert abs(first_order - min(gaps)) < 2.0 * np.abs(offset).sum() ** 2 + 1e-6
        moved_error += abs(first_order - min(gaps))
        unmoved_error += abs(true_rows.distance[true_rows.obstacle == i].min() - min(gaps))
    assert moved_error < unmoved_error / 10
    rows = sensed.obstacle >= 0
    assert world.clearance() == pytest.approx(sim.clearance() + sensed.distance[rows].min()
                                              - sim.link_distances().distance[rows].min())

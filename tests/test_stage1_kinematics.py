import numpy as np
import pytest
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.scenario import Scenario
from arl.stage1_2d.kinematics import forward_kinematics, jacobian, link_points
from arl.stage1_2d.world import PlanarArmWorld


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0), (0.3, 1.0, 0.8), (-1.2, 2.5, -2.0)])
def test_forward_kinematics_matches_pymunk_bodies(q):
    world = PlanarArmWorld()
    world.reset(Scenario("k", "2d", (0.5, 0.5), start_joints=q).resolved())
    np.testing.assert_allclose(world.joint_positions, q, atol=1e-9)
    np.testing.assert_allclose(world.link_points(), link_points(np.array(q)), atol=1e-6)
    # also after moving: the bodies' pose and FK of the bodies' joint angles agree
    for _ in range(10):
        world.step(np.array([0.2, -0.3]))
    np.testing.assert_allclose(world.link_points(), link_points(world.joint_positions), atol=2e-3)


def test_straight_arm_reaches_sum_of_links():
    np.testing.assert_allclose(forward_kinematics(np.zeros(3)), [1.2, 0.0])
    np.testing.assert_allclose(forward_kinematics(np.array([np.pi / 2, 0, 0])), [0.0, 1.2], atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_jacobian_matches_finite_differences(seed):
    q = np.random.default_rng(seed).uniform(-2.5, 2.5, 3)
    eps = 1e-6
    numeric = np.column_stack([(forward_kinematics(q + eps * e) - forward_kinematics(q - eps * e)) / (2 * eps)
                               for e in np.eye(3)])
    np.testing.assert_allclose(jacobian(q), numeric, atol=1e-7)


@pytest.mark.parametrize("command", [(0.3, 0.0), (0.0, -0.4), (-0.25, 0.25)])
def test_commanded_ee_velocity_is_achieved_in_free_space(command):
    env = ArmReachEnv("2d")
    env.reset(seed=0, options={"scenario": Scenario("free", "2d", (0.0, 1.0), start_joints=(0.3, 1.0, 0.8))})
    command = np.array(command)
    for _ in range(3):
        env.step(env.action_from_command(command))
    achieved = env.world.ee_velocity
    assert np.linalg.norm(achieved - command) <= 0.10 * np.linalg.norm(command)
    # and the displacement over one period matches too
    p0 = env.world.ee_position
    env.step(env.action_from_command(command))
    displacement = (env.world.ee_position - p0) / env.world.control_period
    assert np.linalg.norm(displacement - command) <= 0.10 * np.linalg.norm(command)


def test_joint_limits_hold_when_pushed():
    env = ArmReachEnv("2d")
    env.reset(seed=0, options={"scenario": Scenario("lim", "2d", (0.3, 0.3), start_joints=(0.0, 2.6, 0.0))})
    for _ in range(60):  # keep pulling the tip toward the base: the elbow wants to fold further
        env.step(env.action_from_command(-0.5 * env.world.ee_position / np.linalg.norm(env.world.ee_position)))
    assert np.all(np.abs(env.world.joint_positions[1:]) <= 2.8 + 0.02)

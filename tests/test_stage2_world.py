import numpy as np
import pybullet as pb
import pytest
from arl.shared.errors import ToolkitError
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.world.contract import World
from arl.shared.world.obstacles import ObstacleField
from arl.stage2_3d import STAGE
from arl.stage2_3d.kinematics import EE_LINK, HOME, forward_kinematics, jacobian, link_points, model
from arl.stage2_3d.world import KukaPhysicsConfig, KukaWorld

RNG = np.random.default_rng(0)
POSES = [np.array(HOME)] + [RNG.uniform(0.8 * model().joint_low, 0.8 * model().joint_high) for _ in range(4)]


def _scenario(start=HOME, obstacles=(), goal=(0.5, 0.0, 0.6)):
    return Scenario("t", "3d", goal, start_joints=tuple(start), obstacles=tuple(obstacles)).resolved()


@pytest.fixture(scope="module")
def world():
    w = KukaWorld()
    yield w
    w.close()


def test_world_implements_the_protocol(world):
    assert isinstance(world, World)
    assert world.substeps == 12 and world.control_period == 0.05


def _finite_differences(f, q, eps=3e-3):
    # PyBullet computes poses in single precision: a smaller eps drowns in rounding
    return np.column_stack([(f(q + eps * e) - f(q - eps * e)) / (2 * eps) for e in np.eye(7)])


def _com_of_link6(q):
    m = model()
    m.link_points(q)
    return np.array(pb.getLinkState(m.arm, EE_LINK, computeForwardKinematics=True, physicsClientId=m.client)[0])


@pytest.mark.parametrize("q", POSES, ids=range(len(POSES)))
def test_jacobian_matches_finite_differences_of_the_link6_origin(q):
    numeric = _finite_differences(forward_kinematics, q)
    np.testing.assert_allclose(jacobian(q), numeric, atol=1e-4)
    # localPosition is in the link frame: the inertial offset gives the centre of mass's Jacobian instead
    m = model()
    offset = pb.getDynamicsInfo(m.arm, EE_LINK, physicsClientId=m.client)[3]
    com, _ = pb.calculateJacobian(m.arm, EE_LINK, offset, list(q), [0.0] * 7, [0.0] * 7,
                                  physicsClientId=m.client)
    np.testing.assert_allclose(com, _finite_differences(_com_of_link6, q), atol=1e-4)
    assert np.abs(np.array(com) - numeric).max() > 5e-3


def test_forward_kinematics_matches_the_world(world):
    q = POSES[2]
    world.reset(_scenario(start=q))
    np.testing.assert_allclose(world.joint_positions, q, atol=1e-9)
    np.testing.assert_allclose(world.link_points(), link_points(q), atol=1e-9)
    np.testing.assert_allclose(world.ee_position, forward_kinematics(q), atol=1e-9)
    np.testing.assert_allclose(world.jacobian, jacobian(q), atol=1e-9)


def test_ee_velocity_is_the_velocity_of_the_link6_origin(world):
    world.reset(_scenario())
    for _ in range(3):
        world.step(np.array([0.1, 0.25, -0.15]))
    state = pb.getLinkState(world.arm, EE_LINK, computeLinkVelocity=True, computeForwardKinematics=True,
                            physicsClientId=world.client)
    com, origin = np.array(state[0]), np.array(state[4])
    v_com, omega = np.array(state[6]), np.array(state[7])
    # rigid body: v_origin = v_com + omega x (origin - com)
    np.testing.assert_allclose(world.ee_velocity, v_com + np.cross(omega, origin - com), atol=1e-6)
    assert np.linalg.norm(v_com - world.ee_velocity) > 1e-3  # the centre of mass moves differently


@pytest.mark.parametrize("command", [(0.3, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.0, -0.3),
                                     (-0.2, 0.15, 0.2), (0.15, -0.2, 0.1)])
def test_commanded_ee_velocity_is_achieved_in_free_space(world, command):
    world.reset(_scenario())
    command = np.array(command)
    for _ in range(3):
        world.step(command)
    assert np.linalg.norm(world.ee_velocity - command) <= 0.10 * np.linalg.norm(command)
    p0 = world.ee_position
    world.step(command)
    displacement = (world.ee_position - p0) / world.control_period
    assert np.linalg.norm(displacement - command) <= 0.10 * np.linalg.norm(command)


def test_velocity_motors_hold_the_arm_against_gravity(world):
    world.reset(_scenario())
    p0 = world.ee_position
    for _ in range(40):  # 2 s
        world.step(np.zeros(3))
    assert np.linalg.norm(world.ee_position - p0) < 2e-3


def test_joint_limits_hold_when_pushed(world):
    # elbow almost folded (joint 4 near -2.09); pulling the hand toward the shoulder folds it further
    start = (0.0, 0.6, 0.0, -1.95, 0.0, 0.5, 0.0)
    world.reset(_scenario(start=start))
    shoulder = np.asarray(STAGE.base)
    for _ in range(60):
        to_shoulder = shoulder - world.ee_position
        world.step(0.3 * to_shoulder / np.linalg.norm(to_shoulder))
        q = world.joint_positions
        assert np.all(q >= world.joint_low - 1e-3) and np.all(q <= world.joint_high + 1e-3)
    assert abs(world.joint_positions[3]) > 2.0  # it did get pushed to the limit


def test_rates_are_scaled_to_the_joint_velocity_limits(world):
    world.reset(_scenario())
    world.step(np.array([2.0, 0.0, 0.0]))  # far faster than the arm can go
    assert np.all(np.abs(world.last_joint_rates) <= world._rate_limits + 1e-12)
    assert np.isclose(np.max(np.abs(world.last_joint_rates) / world._rate_limits), 1.0)


def _elbow_strike():
    # a sphere coming sideways (+y -> -y) at the elbow (joint 4) of the resting arm
    elbow = link_points(np.array(HOME))[4]
    centre = elbow + np.array([0.0, 0.45, 0.0])
    return _scenario(obstacles=[ObstacleSpec(tuple(centre), 0.06, (0.0, -0.3, 0.0))]), elbow


def test_resting_arm_struck_at_the_elbow_reports_a_collision():
    scenario, elbow = _elbow_strike()
    env = ArmReachEnv("3d")
    hold = make_controller("hold", 3)
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    hold.reset(env)
    assert not info["collision"] and info["clearance"] > 0.2
    start_clearance = info["clearance"]
    terminated, steps = False, 0
    while not terminated and steps < 60:
        obs, reward, terminated, truncated, info = env.step(hold.act(obs, info))
        steps += 1
    assert info["collision"] and terminated and env.world.touching_obstacle and not env.world.touching_floor
    assert info["r_coll"] == -env.config.reward.w_coll
    # it arrived when the gap had closed at 0.3 m/s (steps of 0.05 s) ...
    assert abs(steps - start_clearance / (0.3 * 0.05)) <= 2
    # ... on the middle of the arm: the end effector is far from the sphere
    sphere = env.world.obstacles
    assert np.linalg.norm(env.world.ee_position - sphere.positions[0]) - sphere.radii[0] > 0.2
    env.close()


@pytest.mark.parametrize("exact_spheres", [False, True])
def test_clearance_is_the_exact_minimum_over_links_and_spheres(exact_spheres):
    # radii off the 1 mm shape grid, moving spheres: compare with brute force per-link queries
    obstacles = [ObstacleSpec((0.5, 0.35, 0.55), 0.0734, (0.0, -0.2, 0.05)),
                 ObstacleSpec((0.2, -0.5, 0.3), 0.0917, (0.1, 0.25, 0.0)),
                 ObstacleSpec((0.8, 0.2, 1.0), 0.1052, (-0.2, 0.0, -0.2))]
    world = KukaWorld(KukaPhysicsConfig(physical_contact=exact_spheres))
    world.reset(_scenario(obstacles=obstacles))
    seen = []
    for k in range(60):
        world.step(np.array([0.2 * np.cos(k / 8), 0.2 * np.sin(k / 8), 0.05]))
        # each body's own sphere may differ in size from the scenario's: distance to centre minus radius
        brute = min(pt[8] - (r - pb.getCollisionShapeData(body, -1, physicsClientId=world.client)[0][3][0])
                    for body, r in zip(world.obstacle_bodies, world.obstacles.radii)
                    for link in range(-1, 7)
                    for pt in pb.getClosestPoints(world.arm, body, 10.0, linkIndexA=link,
                                                  physicsClientId=world.client))
        assert world.clearance() == pytest.approx(brute, abs=1e-9)
        # a search guess that is far too tight still gives the exact answer (only slower)
        assert world._measure_clearance(search=1e-3) == pytest.approx(brute, abs=1e-9)
        seen.append(brute)
    assert min(seen) < 0.05 < max(seen)  # the test passed through near and far
    world.close()


def test_floor_contact_is_a_collision_unless_switched_off():
    scenario = Scenario("floor", "3d", (0.6, 0.0, 0.2), start_joints=HOME)
    for floor_collision in (True, False):
        # the hand passes the goal on its way down: a success radius of 1 um keeps the episode going
        env = ArmReachEnv("3d", EnvConfig(world={"floor_collision": floor_collision}, terminate_on_collision=False,
                                          delta_goal=1e-6))
        env.reset(seed=0, options={"scenario": scenario})
        touched = False
        for _ in range(60):  # the hand goes straight down into the floor
            _, _, _, _, info = env.step(env.action_from_command(np.array([0.0, 0.0, -0.3])))
            touched |= info["collision"]
        assert touched == floor_collision
        assert env.world.ee_position[2] < 0.15  # it really went down to the floor
        env.close()


def test_spheres_move_with_the_shared_obstacle_model(world):
    obstacles = [ObstacleSpec((0.9, 0.6, 1.0), 0.08, (0.25, 0.2, 0.15)),
                 ObstacleSpec((-0.2, -0.6, 0.2), 0.06, (-0.1, -0.2, -0.1))]
    world.reset(_scenario(obstacles=obstacles))
    reference = ObstacleField(3, np.array(STAGE.workspace_low), np.array(STAGE.workspace_high))
    reference.reset([o.position for o in obstacles], [o.velocity for o in obstacles], [o.radius for o in obstacles])
    start_v = reference.velocities.copy()
    for _ in range(60):
        world.step(np.zeros(3))
        reference.advance(world.control_period)
        bodies = [pb.getBasePositionAndOrientation(b, physicsClientId=world.client)[0] for b in world.obstacle_bodies]
        np.testing.assert_allclose(bodies, reference.positions, atol=1e-6)
        np.testing.assert_allclose(world.obstacles.positions, reference.positions, atol=1e-12)
    assert np.any(np.sign(reference.velocities) != np.sign(start_v))  # they did bounce off the walls


def _run(world, scenario, n=30):
    world.reset(scenario)
    out = []
    for k in range(n):
        world.step(np.array([0.2 * np.cos(k / 5), 0.1, -0.2 + 0.2 * np.sin(k / 5)]))
        out.append(np.concatenate([world.joint_positions, world.ee_velocity, [world.clearance()]]))
    return np.array(out)


def test_reset_forgets_the_previous_episode_and_other_worlds():
    busy, other = KukaWorld(), KukaWorld()
    busy.reset(_scenario(start=(0.0, 1.6, 0.0, -0.4, 0.0, 0.4, 0.0)))
    other.reset(_elbow_strike()[0])
    for _ in range(40):  # press the hand into the floor, and step another world in between
        busy.step(np.array([0.0, 0.0, -0.5]))
        other.step(np.array([0.3, 0.0, 0.0]))
    assert busy.touching_floor
    # the next episode starts right where the last one pressed on the floor: stale contacts would show
    scenario = _scenario(start=busy.joint_positions, obstacles=_elbow_strike()[0].obstacles)
    fresh = KukaWorld()
    np.testing.assert_array_equal(_run(busy, scenario), _run(fresh, scenario))
    for w in (busy, other, fresh):
        w.close()


def test_rgb_array_render_shows_the_scene():
    world = KukaWorld(render_mode="rgb_array")
    world.reset(_elbow_strike()[0])
    image = world.render()
    assert image.shape == (240, 320, 3) and image.dtype == np.uint8
    assert image.std() > 10  # not a blank frame
    world.close()
    world.close()  # closing twice is harmless


def test_human_mode_without_a_display_is_a_clear_error(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    with pytest.raises(ToolkitError, match="needs a display"):
        KukaWorld(render_mode="human")


def test_bad_physics_settings_are_clear_errors():
    with pytest.raises(ToolkitError, match="whole number of time steps"):
        KukaWorld(KukaPhysicsConfig(control_period=0.051))
    with pytest.raises(ToolkitError, match="joint_velocity_limits needs 7"):
        KukaWorld(KukaPhysicsConfig(joint_velocity_limits=(1.0, 1.0)))

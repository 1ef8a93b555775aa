"""Link x obstacle closest points (distance, normal, the point's Jacobian) and the joint-rate command path."""

import numpy as np
import pytest
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.world.contract import LinkDistances, ObstacleState
from arl.shared.world.geometry import spheres_to_capsules
from arl.stage1_2d.kinematics import link_points as planar_link_points
from arl.stage1_2d.world import PlanarArmWorld

RNG = np.random.default_rng(3)


def _planar_scenario(q, obstacles=()):
    return Scenario("g", "2d", (0.0, 1.0), start_joints=tuple(q), obstacles=tuple(obstacles)).resolved()


def _planar_cases():
    """A few poses, each with three discs placed around (and one touching) the arm."""
    cases = []
    for q in [(0.3, 1.0, 0.8), (0.0, 0.0, 0.0), (-1.2, 2.5, -2.0), (2.0, -1.5, 1.0)]:
        pts = planar_link_points(np.array(q))
        obstacles = []
        for k in range(3):
            on_link = pts[k] + RNG.uniform(0.2, 0.8) * (pts[k + 1] - pts[k])
            obstacles.append(ObstacleSpec(tuple(on_link + RNG.uniform(-0.3, 0.3, 2)), 0.08, (0.1, -0.05)))
        cases.append((q, obstacles))
    return cases


PLANAR_CASES = _planar_cases()


def _planar_world(q, obstacles=()):
    world = PlanarArmWorld()
    world.reset(_planar_scenario(q, obstacles))
    return world


@pytest.mark.parametrize("case", range(len(PLANAR_CASES)))
def test_planar_min_link_distance_is_the_clearance_exactly(case):
    world = _planar_world(*PLANAR_CASES[case])
    for _ in range(3):  # also after moving, when the bodies are where pymunk put them
        ld = world.link_distances()
        assert isinstance(ld, LinkDistances) and ld.count == 9
        assert ld.distance.min() == world.clearance()
        world.step(np.array([0.2, -0.1]))


def _pivot_give(world):
    """How far pymunk's link segments have come apart at the joints (m): its pivot joints are soft."""
    return max(np.linalg.norm(np.subtract(world.links[k + 1].position,
                                          world.links[k].local_to_world((world.lengths[k], 0.0))))
               for k in range(2))


@pytest.mark.parametrize("case", range(len(PLANAR_CASES)))
def test_planar_distances_and_normals_match_pymunk_point_queries(case):
    world = _planar_world(*PLANAR_CASES[case])
    for moved in (False, True):
        if moved:
            for _ in range(3):
                world.step(np.array([0.3, 0.4]))
        ld = world.link_distances()
        obstacles = world.obstacles
        # at reset pymunk's segments are the polyline itself; after moving they differ by the joints' give
        atol = 1e-9 + (_pivot_give(world) if moved else 0.0)
        for row in range(ld.count):
            shape = next(iter(world.links[ld.link[row]].shapes))
            centre, radius = obstacles.positions[ld.obstacle[row]], obstacles.radii[ld.obstacle[row]]
            query = shape.point_query(tuple(centre))  # distance from the centre to the link's surface, signed
            np.testing.assert_allclose(ld.distance[row], query.distance - radius, atol=atol)
            # pymunk's surface point is our axis point moved by the half-thickness toward the obstacle
            np.testing.assert_allclose(query.point, ld.point[row] - world.config.link_radius * ld.normal[row],
                                       atol=atol)
            # a shift of the segment by the give turns the direction by at most give / |centre - axis|
            axis_distance = ld.distance[row] + radius + world.config.link_radius
            np.testing.assert_allclose(query.gradient, -ld.normal[row], atol=2 * atol / axis_distance)
        np.testing.assert_allclose(np.linalg.norm(ld.normal, axis=1), 1.0)


@pytest.mark.parametrize("case", range(len(PLANAR_CASES)))
def test_planar_point_jacobians_and_distance_gradients_match_finite_differences(case):
    q, obstacles = PLANAR_CASES[case]
    q = np.array(q)
    ld = _planar_world(q, obstacles).link_distances()
    pts = planar_link_points(q)
    a, b = pts[ld.link], pts[ld.link + 1]
    t = ((ld.point - a) * (b - a)).sum(1) / ((b - a) ** 2).sum(1)  # where on its link each point sits
    eps = 1e-6
    fd_point, fd_distance = [], []
    for e in np.eye(3):
        moved = []
        for sign in (1.0, -1.0):
            p = planar_link_points(q + sign * eps * e)
            moved.append((p[ld.link] + t[:, None] * (p[ld.link + 1] - p[ld.link]),
                          _planar_world(q + sign * eps * e, obstacles).link_distances().distance))
        fd_point.append((moved[0][0] - moved[1][0]) / (2 * eps))
        fd_distance.append((moved[0][1] - moved[1][1]) / (2 * eps))
    np.testing.assert_allclose(ld.jacobian, np.stack(fd_point, axis=-1), atol=1e-6)
    # the closest point slides along the link, which does not change the distance to first order
    np.testing.assert_allclose(ld.distance_jacobian(), np.stack(fd_distance, axis=-1), atol=1e-5)


def test_planar_link_jacobian_at_the_tip_is_the_end_effector_jacobian():
    world = _planar_world((0.3, 1.0, 0.8), [ObstacleSpec((1.5, 1.5), 0.05, (0.0, 0.0))])
    ld = world.link_distances()
    tip = np.flatnonzero(ld.link == 2)[0]
    np.testing.assert_allclose(ld.point[tip], world.ee_position, atol=1e-12)  # the far disc is nearest the tip
    np.testing.assert_allclose(ld.jacobian[tip], world.ee_jacobian(), atol=1e-12)


def test_planar_given_obstacles_are_measured_without_touching_the_world():
    q, obstacles = PLANAR_CASES[0]
    world = _planar_world(q, obstacles)
    before = (world.obstacles, world.clearance(), [tuple(b.position) for b in world.obstacle_bodies])
    ahead = ObstacleState(world.obstacles.positions + 0.3, world.obstacles.velocities, np.array([0.05, 0.1, 0.2]))
    ld = world.link_distances(ahead)
    np.testing.assert_array_equal(world.obstacles.positions, before[0].positions)
    assert world.clearance() == before[1]
    assert [tuple(b.position) for b in world.obstacle_bodies] == before[2]
    # the same numbers as a world whose obstacles really are there
    moved = [ObstacleSpec(tuple(p), r, (0.0, 0.0)) for p, r in zip(ahead.positions, ahead.radii)]
    there = _planar_world(q, moved).link_distances()
    np.testing.assert_allclose(ld.distance, there.distance, atol=1e-12)
    np.testing.assert_allclose(ld.jacobian, there.jacobian, atol=1e-12)
    empty = world.link_distances(ObstacleState(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)))
    assert empty.count == 0 and empty.jacobian.shape == (0, 2, 3)


def test_spheres_to_capsules_on_the_axis_still_gives_a_unit_normal():
    distance, normal, point = spheres_to_capsules(np.array([[0.5, 0.0]]), np.array([0.1]),
                                                  np.array([[0.0, 0.0]]), np.array([[1.0, 0.0]]), np.array([0.02]))
    np.testing.assert_allclose(distance, [[-0.12]])
    np.testing.assert_allclose(np.linalg.norm(normal, axis=-1), 1.0)
    np.testing.assert_allclose(point, [[[0.5, 0.0]]])


def test_planar_joint_rate_path_moves_the_joints_at_the_commanded_rates():
    world = _planar_world((0.3, 1.0, 0.8))
    qdot = np.array([0.6, -1.0, 0.8])
    T, substeps = world.control_period, world.config.substeps
    for k in range(4):
        q0 = world.joint_positions
        world.step(np.array([5.0, 5.0]), joint_rates=qdot)  # the end-effector command is ignored
        np.testing.assert_array_equal(world.last_joint_rates, qdot)
        # from rest, pymunk's first substep still moves at the old rates (zero): (substeps - 1) / substeps
        expected = qdot * ((substeps - 1) / substeps if k == 0 else 1.0)
        np.testing.assert_allclose((world.joint_positions - q0) / T, expected, atol=0.02)
    np.testing.assert_allclose(world.joint_velocities, qdot, atol=1e-3)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        world.step(np.zeros(2), joint_rates=np.zeros(2))


def test_planar_joint_rate_path_clips_to_rate_and_position_limits():
    world = _planar_world((0.0, 2.6, 0.0))
    low, high = world.joint_limits
    np.testing.assert_array_equal(high, [np.inf, 2.8, 2.8])
    np.testing.assert_array_equal(low, -high)
    world.step(np.zeros(2), joint_rates=np.array([10.0, 0.0, -10.0]))
    np.testing.assert_array_equal(world.last_joint_rates, [4.0, 0.0, -4.0])  # each clipped on its own
    np.testing.assert_array_equal(world.joint_rate_limits, 4.0)
    for _ in range(10):  # the elbow is driven into its limit: it lands there and stays
        world.step(np.zeros(2), joint_rates=np.array([0.0, 4.0, 0.0]))
        assert world.joint_positions[1] <= 2.8 + 1e-3
    assert world.joint_positions[1] > 2.8 - 1e-3 and abs(world.last_joint_rates[1]) < 0.05


def test_env_joint_rates_drive_only_the_next_step():
    env = ArmReachEnv("2d")
    env.reset(seed=0, options={"scenario": _planar_scenario((0.3, 1.0, 0.8))})
    qdot = np.array([0.5, -0.5, 1.0])
    action = env.action_from_command(env.world.ee_jacobian() @ qdot)
    env.command_joint_rates(qdot)
    _, _, _, _, info = env.step(action)
    np.testing.assert_array_equal(env.world.last_joint_rates, qdot)
    np.testing.assert_array_equal(env.prev_action, np.clip(action, -1.0, 1.0))
    env.step(np.array([0.0, 0.0]))  # one-shot: back to the end-effector path, which holds still
    np.testing.assert_allclose(env.world.last_joint_rates, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.command_joint_rates(np.zeros(7))


# -- 3D: the KUKA iiwa's capsules against PyBullet -------------------------------------------------

#: PyBullet's convex hulls carry a 1 mm collision margin that getClosestPoints counts as link: the
#: capsules (which enclose the bare mesh vertices) may read up to that much farther, plus float32 noise
MARGIN = 1.5e-3
#: how much closer than PyBullet a capsule may read: the most its surface stands off the mesh where an
#: obstacle can touch it (measured on 150 random poses x 6 spheres: 7.3 cm on the moving links, 7.9 cm
#: on the base; median 0.8 cm, p95 3 cm)
CAPSULE_EXCESS = 0.08


@pytest.fixture(scope="module")
def kuka():
    from arl.stage2_3d.world import KukaWorld

    world = KukaWorld()
    yield world
    world.close()


@pytest.fixture(scope="module")
def probe():
    """A private PyBullet client with the arm, the floor and one sphere per radius, for per-link queries."""
    import pybullet as pb
    from arl.stage2_3d.kinematics import connect, load_arm

    client = connect()
    arm, plane = load_arm(client), pb.loadURDF("plane.urdf", physicsClientId=client)
    spheres = {}

    def sphere(radius):
        if radius not in spheres:
            shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=radius, physicsClientId=client)
            spheres[radius] = pb.createMultiBody(0.0, shape, -1, (0.0, 0.0, -50.0), physicsClientId=client)
        return spheres[radius]

    def closest(q, other, link, where=None):
        for j, angle in enumerate(q):
            pb.resetJointState(arm, j, float(angle), 0.0, physicsClientId=client)
        if where is not None:
            pb.resetBasePositionAndOrientation(other, tuple(where), (0.0, 0.0, 0.0, 1.0), physicsClientId=client)
        return min(p[8] for p in pb.getClosestPoints(arm, other, 5.0, linkIndexA=int(link), physicsClientId=client))

    yield {"client": client, "arm": arm, "plane": plane, "sphere": sphere, "closest": closest}
    pb.disconnect(physicsClientId=client)


def _kuka_scenario(q, obstacles=()):
    return Scenario("g", "3d", (0.5, 0.0, 0.6), start_joints=tuple(q), obstacles=tuple(obstacles)).resolved()


def _kuka_cases(n):
    """Random poses inside 90 % of the joint ranges, each with spheres placed around its links."""
    from arl.stage2_3d.kinematics import link_points, model

    rng = np.random.default_rng(11)
    cases = []
    for _ in range(n):
        q = rng.uniform(0.9 * model().joint_low, 0.9 * model().joint_high)
        pts = link_points(q)
        obstacles = []
        for _ in range(3):
            k = int(rng.integers(0, 7))
            centre = pts[k] + rng.uniform() * (pts[k + 1] - pts[k]) + rng.normal(size=3) * 0.12
            obstacles.append(ObstacleSpec(tuple(centre), float(rng.choice([0.03, 0.06, 0.1])), (0.0, 0.1, 0.0)))
        cases.append((q, obstacles))
    return cases


KUKA_CASES = _kuka_cases(12)


def test_kuka_capsule_distances_bound_pybullet_closest_points_per_link(kuka, probe):
    gaps = []
    for q, obstacles in KUKA_CASES:
        kuka.reset(_kuka_scenario(q, obstacles))
        ld = kuka.link_distances()
        assert ld.count == 8 * 3 + 7
        np.testing.assert_allclose(np.linalg.norm(ld.normal, axis=1), 1.0)
        for row in range(ld.count):
            if ld.obstacle[row] >= 0:
                o = obstacles[ld.obstacle[row]]
                true = probe["closest"](q, probe["sphere"](o.radius), ld.link[row], o.position)
            else:
                true = probe["closest"](q, probe["plane"], ld.link[row])
            gaps.append(true - ld.distance[row])
    gaps = np.array(gaps)
    # the capsules enclose the meshes: never farther than PyBullet (up to its margin), and not much closer
    assert gaps.min() >= -MARGIN and gaps.max() <= CAPSULE_EXCESS
    assert np.median(gaps) < 0.015


def test_kuka_min_obstacle_distance_is_the_clearance_within_the_capsule_tolerance(kuka):
    for q, obstacles in KUKA_CASES:
        kuka.reset(_kuka_scenario(q, obstacles))
        for _ in range(2):
            ld = kuka.link_distances()
            gap = kuka.clearance() - ld.distance[ld.obstacle >= 0].min()
            assert -MARGIN <= gap <= CAPSULE_EXCESS
            kuka.step(np.array([0.1, -0.1, 0.05]))


def test_kuka_point_jacobians_are_pybullets_and_match_finite_differences(kuka):
    import pybullet as pb
    from arl.stage2_3d.world import KukaWorld

    q, obstacles = KUKA_CASES[0]
    kuka.reset(_kuka_scenario(q, obstacles))
    ld = kuka.link_distances()
    zeros = [0.0] * 7
    moving = np.flatnonzero(ld.link >= 0)
    local = []
    for row in moving:  # calculateJacobian takes the point in the link's own frame
        state = pb.getLinkState(kuka.arm, int(ld.link[row]), computeForwardKinematics=True,
                                physicsClientId=kuka.client)
        rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        local.append(rot.T @ (ld.point[row] - np.array(state[4])))
        linear, _ = pb.calculateJacobian(kuka.arm, int(ld.link[row]), local[-1].tolist(), list(q), zeros, zeros,
                                         physicsClientId=kuka.client)
        np.testing.assert_allclose(ld.jacobian[row], linear, atol=1e-6)
    np.testing.assert_array_equal(ld.jacobian[ld.link == -1], 0.0)  # nothing moves the base
    # finite differences of the same link points and of the distances (PyBullet poses in float32)
    eps = 1e-3
    other = KukaWorld()
    fd_point, fd_distance = [], []
    for e in np.eye(7):
        ends = []
        for sign in (1.0, -1.0):
            other.reset(_kuka_scenario(q + sign * eps * e, obstacles))
            states = pb.getLinkStates(other.arm, list(range(7)), computeForwardKinematics=True,
                                      physicsClientId=other.client)
            points = [np.array(states[ld.link[row]][4])
                      + np.array(pb.getMatrixFromQuaternion(states[ld.link[row]][5])).reshape(3, 3) @ p
                      for row, p in zip(moving, local)]
            ends.append((np.array(points), other.link_distances().distance))
        fd_point.append((ends[0][0] - ends[1][0]) / (2 * eps))
        fd_distance.append((ends[0][1] - ends[1][1]) / (2 * eps))
    other.close()
    np.testing.assert_allclose(ld.jacobian[moving], np.stack(fd_point, axis=-1), atol=1e-4)
    np.testing.assert_allclose(ld.distance_jacobian(), np.stack(fd_distance, axis=-1), atol=1e-3)


def test_kuka_floor_rows_point_up_from_the_lowest_capsule_point(kuka):
    from arl.stage2_3d.kinematics import FLOOR, link_capsules

    kuka.reset(_kuka_scenario((0.0, 1.6, 0.0, -0.4, 0.0, 0.4, 0.0)))  # the hand leaning toward the floor
    ld = kuka.link_distances()
    floor = ld.obstacle == -1
    np.testing.assert_array_equal(ld.link[floor], np.arange(7))
    np.testing.assert_array_equal(ld.normal[floor], np.tile([0.0, 0.0, 1.0], (7, 1)))
    np.testing.assert_allclose(ld.distance[floor], ld.point[floor, 2] - link_capsules()[2][1:] - FLOOR)
    assert ld.distance[floor].argmin() >= 4  # the wrist and hand are the lowest


def test_kuka_given_obstacles_are_measured_without_touching_pybullet(kuka):
    import pybullet as pb

    q, obstacles = KUKA_CASES[1]
    kuka.reset(_kuka_scenario(q, obstacles))
    ld_now = kuka.link_distances()

    def sim_state():
        bodies = [pb.getBasePositionAndOrientation(b, physicsClientId=kuka.client)[0] for b in kuka.obstacle_bodies]
        joints = [s[:2] for s in pb.getJointStates(kuka.arm, list(range(7)), physicsClientId=kuka.client)]
        return bodies, joints, kuka.clearance()

    before = sim_state()
    ahead = ObstacleState(kuka.obstacles.positions + 0.2, kuka.obstacles.velocities, np.array([0.05, 0.1, 0.15]))
    ld = kuka.link_distances(ahead)
    assert sim_state() == before
    np.testing.assert_array_equal(kuka.link_distances().distance, ld_now.distance)
    moved = [ObstacleSpec(tuple(p), float(r), (0.0, 0.0, 0.0)) for p, r in zip(ahead.positions, ahead.radii)]
    kuka.reset(_kuka_scenario(q, moved))
    there = kuka.link_distances()
    np.testing.assert_allclose(ld.distance, there.distance, atol=1e-9)
    np.testing.assert_allclose(ld.jacobian, there.jacobian, atol=1e-9)
    empty = kuka.link_distances(ObstacleState(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)))
    assert empty.count == 7 and set(empty.obstacle) == {-1}


def test_kuka_joint_rate_path_moves_the_joints_at_the_commanded_rates(kuka):
    from arl.stage2_3d.kinematics import HOME

    kuka.reset(_kuka_scenario(HOME))
    qdot = np.array([0.3, -0.2, 0.4, 0.3, -0.5, 0.6, -0.8])
    for k in range(4):
        q0 = kuka.joint_positions
        kuka.step(np.array([1.0, 0.0, 0.0]), joint_rates=qdot)  # the end-effector command is ignored
        np.testing.assert_array_equal(kuka.last_joint_rates, qdot)
        if k > 0:  # after the first period's acceleration from rest
            np.testing.assert_allclose((kuka.joint_positions - q0) / kuka.control_period, qdot, atol=0.01)
    np.testing.assert_allclose(kuka.joint_velocities, qdot, atol=0.01)
    np.testing.assert_allclose(kuka.ee_velocity, kuka.ee_jacobian() @ kuka.joint_velocities, atol=1e-12)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        kuka.step(np.zeros(3), joint_rates=np.zeros(3))


def test_kuka_joint_rate_path_clips_to_rate_and_position_limits(kuka):
    kuka.reset(_kuka_scenario((0.0, 0.6, 0.0, -1.95, 0.0, 0.5, 0.0)))  # elbow near its -2.09 rad limit
    low, high = kuka.joint_limits
    np.testing.assert_allclose(low, kuka.joint_low + kuka.config.joint_limit_margin)
    np.testing.assert_allclose(high, kuka.joint_high - kuka.config.joint_limit_margin)
    kuka.step(np.zeros(3), joint_rates=np.full(7, 10.0))
    np.testing.assert_array_equal(kuka.last_joint_rates, kuka.joint_rate_limits)  # each clipped on its own
    kuka.reset(_kuka_scenario((0.0, 0.6, 0.0, -1.95, 0.0, 0.5, 0.0)))
    for _ in range(8):
        kuka.step(np.zeros(3), joint_rates=np.array([0.0, 0.0, 0.0, -1.3, 0.0, 0.0, 0.0]))
        assert kuka.joint_positions[3] >= low[3] - 1e-4
    assert kuka.joint_positions[3] < low[3] + 1e-3 and abs(kuka.last_joint_rates[3]) < 1e-3


def test_kuka_env_joint_rates_drive_only_the_next_step():
    from arl.stage2_3d.kinematics import HOME

    env = ArmReachEnv("3d")
    env.reset(seed=0, options={"scenario": _kuka_scenario(HOME)})
    qdot = np.array([0.0, 0.2, 0.0, -0.3, 0.0, 0.3, 0.5])
    env.command_joint_rates(qdot)
    env.step(env.action_from_command(env.world.ee_jacobian() @ qdot))
    np.testing.assert_array_equal(env.world.last_joint_rates, qdot)
    env.step(np.zeros(3))
    np.testing.assert_allclose(env.world.last_joint_rates, 0.0, atol=1e-12)
    env.close()

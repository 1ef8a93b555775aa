import numpy as np
import pytest
from arl.shared.world.obstacles import ObstacleField, reflect_in_box


def test_obstacle_reflects_at_the_wall_and_keeps_its_surface_inside():
    field = ObstacleField(2, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    field.reset([[0.8, 0.0]], [[1.0, 0.0]], [0.1])
    xs = []
    for _ in range(20):  # 1 m of travel: 0.1 m to the wall, 0.9 m back
        field.advance(0.05)
        xs.append(field.positions[0, 0])
    assert max(xs) <= 0.9 + 1e-12           # the surface never passes x = 1
    assert field.velocities[0, 0] == -1.0   # moving back after the bounce
    np.testing.assert_allclose(field.positions[0, 1], 0.0)


def test_reflection_is_exact_fold():
    p, v = reflect_in_box(np.array([[0.95, -0.97, 0.2]]), np.array([[1.0, -2.0, 0.5]]), np.array([0.1]),
                          np.full(3, -1.0), np.full(3, 1.0))
    np.testing.assert_allclose(p, [[0.85, -0.83, 0.2]])
    np.testing.assert_allclose(v, [[-1.0, 2.0, 0.5]])


def test_static_obstacle_stays():
    field = ObstacleField(3, np.zeros(3), np.ones(3))
    field.reset([[0.5, 0.5, 0.5]], [[0.0, 0.0, 0.0]], [0.1])
    field.advance(1.0)
    np.testing.assert_allclose(field.positions, [[0.5, 0.5, 0.5]])


# -- motion beyond constant velocity ------------------------------------------------------------------
import math  # noqa: E402

from arl.shared.world.obstacles import SPEED_CAP, STOP_SECONDS, ObstacleMotion, turn_about  # noqa: E402

DT = 0.05


def _heading(v):
    return math.atan2(v[1], v[0])


def test_a_weave_turns_at_up_to_the_turn_rate_and_back_about_the_starting_course():
    rate = math.radians(45.0)
    motion = ObstacleMotion(np.random.default_rng(0), turn_rate=rate)
    v = np.array([[0.2, 0.0], [0.0, 0.0]])
    motion.reset(v)
    headings, turns = [], []
    for _ in range(240):  # 12 s, two or more periods
        new = motion.step(np.zeros((2, 2)), v, DT, np.zeros(2))
        turns.append((_heading(new[0]) - _heading(v[0]) + math.pi) % (2 * math.pi) - math.pi)
        np.testing.assert_array_equal(new[1], 0.0)                  # a static obstacle stays put
        assert np.linalg.norm(new[0]) == pytest.approx(0.2)         # a weave keeps the speed
        v = new
        headings.append(_heading(v[0]))
    turns = np.abs(turns) / DT
    assert turns.max() <= rate + 1e-9 and turns.max() > 0.5 * rate
    swing = np.degrees(np.abs(headings))
    assert swing.max() < 45.0 and swing.max() > 5.0                  # off the course and back, never round
    assert abs(np.degrees(np.mean(headings))) < 15.0


def test_a_pursuer_turns_toward_its_target_at_the_turn_rate_and_closes_in():
    rate = math.radians(90.0)
    motion = ObstacleMotion(np.random.default_rng(1), turn_rate=rate, pursuers=1)
    p, v, target = np.array([[0.0, 0.0]]), np.array([[0.2, 0.0]]), np.array([0.0, 1.0])
    motion.reset(v)
    first = motion.step(p, v, DT, target)
    assert _heading(first[0]) == pytest.approx(rate * DT)               # one step's turn, toward +y
    distances = []
    for _ in range(100):
        v = motion.step(p, v, DT, target)
        p = p + DT * v
        distances.append(np.linalg.norm(target - p[0]))
    assert min(distances) < 0.2 / rate   # within its turning radius (v / omega) of the target


def test_sudden_events_stop_an_obstacle_for_a_second_or_turn_it_sharply():
    motion = ObstacleMotion(np.random.default_rng(2), sudden_rate=4.0)
    v = np.array([[0.2, 0.0]])
    motion.reset(v)
    stops, sharp = 0, 0
    for _ in range(400):
        new = motion.step(np.zeros((1, 2)), v, DT, np.zeros(2))
        if np.linalg.norm(new) == 0.0 and np.linalg.norm(v) > 0.0:
            stops += 1
            still = 1
            while True:
                v = new
                new = motion.step(np.zeros((1, 2)), v, DT, np.zeros(2))
                if np.linalg.norm(new) > 0.0:
                    break
                still += 1
            assert still * DT == pytest.approx(STOP_SECONDS, abs=DT)
            assert np.linalg.norm(new) == pytest.approx(0.2)        # resumes at its speed
        elif np.linalg.norm(v) > 0.0:
            angle = abs((_heading(new[0]) - _heading(v[0]) + math.pi) % (2 * math.pi) - math.pi)
            if angle > 1e-9:
                sharp += 1
                assert math.radians(60) - 1e-9 <= angle <= math.radians(120) + 1e-9
        v = new
    assert stops > 3 and sharp > 3


def test_random_acceleration_has_its_standard_deviation_and_a_speed_cap():
    motion = ObstacleMotion(np.random.default_rng(3), accel=0.4)
    v = np.array([[1.0, 0.0, 0.0]])
    motion.reset(v)
    kicks, capped = [], 0
    for _ in range(1000):
        new = motion.step(np.zeros((1, 3)), v, DT, np.zeros(3))
        speed = np.linalg.norm(new)
        assert speed <= SPEED_CAP * 1.0 + 1e-12
        if speed < SPEED_CAP - 1e-9:
            kicks.append(new[0] - v[0])
        else:
            capped += 1
        v = new
    assert capped < 100 and np.std(kicks) == pytest.approx(0.4 * DT, rel=0.1)


def test_turning_in_3d_is_a_rotation_about_the_axis():
    v = np.array([0.2, 0.0, 0.0])
    turned = turn_about(v, np.array([0.0, 0.0, 1.0]), math.pi / 2)
    np.testing.assert_allclose(turned, [0.0, 0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(turn_about(v[:2], np.zeros(2), math.pi / 2), [0.0, 0.2], atol=1e-12)


def test_a_perturbed_obstacle_bounces_off_the_fixed_base_and_no_course_sweeps_it():
    """Heading at the base, an obstacle is mirrored off it, as the scene generator's rule keeps every
    unperturbed course off it; elsewhere its velocity is untouched."""
    from arl.shared.task.feasibility import BASE_MARGIN, base_keep_out
    from arl.shared.world.geometry import points_to_segments_distance
    from arl.shared.world.obstacles import bounce_off_segment
    from arl.shared.world.stages import get_stage

    a, b, keep = base_keep_out(get_stage("2d"))
    radius, dt = 0.08, 0.05
    motion = ObstacleMotion(np.random.default_rng(0), turn_rate=math.radians(45.0), base=(a, b, keep))
    p, v = np.array([[0.5, 0.0]]), np.array([[-0.3, 0.0]])   # straight at the base
    motion.reset(v, np.array([radius]))
    gaps = []
    for _ in range(120):
        v = motion.step(p, v, dt, np.zeros(2))
        p = p + dt * v
        gaps.append(float(points_to_segments_distance(p, a[None], b[None])[0, 0]) - radius)
    assert min(gaps) >= keep - BASE_MARGIN - 1e-9 and gaps[-1] > gaps[int(np.argmin(gaps))]
    far = np.array([0.2, 0.1])
    np.testing.assert_array_equal(bounce_off_segment(np.array([0.9, 0.0]), far, dt, radius, a, b, keep), far)
    np.testing.assert_array_equal(bounce_off_segment(np.array([0.15, 0.0]), np.array([0.3, 0.0]), dt, radius,
                                                     a, b, keep), [0.3, 0.0])  # heading out: unchanged

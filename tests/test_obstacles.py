import numpy as np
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

"""The estimators of the sensed view: the obstacles' constant-velocity Kalman filter and the joints' filter."""

import math

import numpy as np
from arl.shared.world.estimation import JointFilter, ObstacleTracker, constant_velocity_model

DT = 0.05


def _track(velocity_at, steps: int, noise: float, seed: int = 0, accel: float = 0.5):
    """Filter a noisy obstacle whose velocity at step k is ``velocity_at(k)``; returns true and estimated
    velocities and positions, step by step."""
    rng = np.random.default_rng(seed)
    p = np.array([[0.2, -0.3]])
    tracker = ObstacleTracker(DT, noise, accel)
    tracker.reset(p + rng.normal(0.0, noise, p.shape))
    true_v, est_v, true_p, est_p, std = [], [], [], [], []
    for k in range(steps):
        p = p + DT * velocity_at(k)
        tracker.update(p + rng.normal(0.0, noise, p.shape))
        true_v.append(velocity_at(k)[0])
        est_v.append(tracker.velocities[0].copy())
        true_p.append(p[0].copy())
        est_p.append(tracker.positions[0].copy())
        std.append(tracker.position_std[0])
    return np.array(true_v), np.array(est_v), np.array(true_p), np.array(est_p), np.array(std)


def test_the_model_is_the_discrete_white_noise_acceleration_model():
    f, q = constant_velocity_model(0.1, 2.0)
    np.testing.assert_allclose(f, [[1.0, 0.1], [0.0, 1.0]])
    np.testing.assert_allclose(q, 4.0 * np.array([[1e-4 / 4, 1e-3 / 2], [1e-3 / 2, 1e-2]]))


def test_the_filter_converges_on_a_constant_velocity_obstacle():
    v = np.array([[0.2, -0.1]])
    true_v, est_v, true_p, est_p, std = _track(lambda k: v, 120, noise=0.01)
    late = slice(80, None)  # the last two seconds
    velocity_error = np.linalg.norm(est_v[late] - true_v[late], axis=1)
    assert velocity_error.mean() < 0.05          # differencing two readings would be off by ~28 cm/s
    position_error = np.sqrt(np.mean((est_p[late] - true_p[late]) ** 2))
    assert position_error < 0.01                 # better than a single 1 cm reading
    assert std[-1] < std[0] and 0.002 < std[-1] < 0.01  # the filter's own uncertainty settles below the noise


def test_the_filter_tracks_a_turning_obstacle_with_the_lag_a_constant_velocity_model_has():
    speed, omega = 0.2, math.radians(45.0)

    def turning(k):
        return speed * np.array([[math.cos(omega * k * DT), math.sin(omega * k * DT)]])

    true_v, est_v, *_ = _track(turning, 160, noise=0.01)
    straight_v, straight_est, *_ = _track(lambda k: turning(0), 160, noise=0.01)
    late = slice(80, None)
    turning_error = np.linalg.norm(est_v[late] - true_v[late], axis=1).mean()
    straight_error = np.linalg.norm(straight_est[late] - straight_v[late], axis=1).mean()
    assert turning_error < 0.06                   # it follows the turn ...
    assert turning_error > straight_error         # ... behind it, as a constant-velocity model must
    # the velocity estimate turns with the obstacle: its heading is within 30 degrees of the true one
    heading = np.arctan2(est_v[late, 1], est_v[late, 0]) - np.arctan2(true_v[late, 1], true_v[late, 0])
    assert np.all(np.abs((heading + np.pi) % (2 * np.pi) - np.pi) < math.radians(30))


def test_predicting_ahead_moves_the_estimate_at_its_velocity_and_widens_its_uncertainty():
    tracker = ObstacleTracker(DT, 0.01, 0.5)
    tracker.reset(np.array([[0.0, 0.0, 0.5]]))
    for k in range(1, 40):
        tracker.update(np.array([[0.1 * k * DT, 0.0, 0.5]]))
    positions, velocities, std, velocity_std = tracker.ahead(3)
    np.testing.assert_allclose(positions, tracker.positions + 3 * DT * tracker.velocities)
    np.testing.assert_array_equal(velocities, tracker.velocities)
    assert std[0] > tracker.position_std[0] and velocity_std[0] > tracker.velocity_std[0]
    same = tracker.ahead(0)
    np.testing.assert_array_equal(same[0], tracker.positions)


def test_the_joint_filter_removes_most_of_the_angle_noise_given_exact_rates():
    rng = np.random.default_rng(1)
    noise = math.radians(1.0)
    q = np.array([0.3, -0.5, 1.0])
    joint_filter = JointFilter(DT, noise)
    joint_filter.reset(q + rng.normal(0.0, noise, 3))
    raw, filtered = [], []
    for k in range(400):
        rates = np.array([0.5 * math.sin(0.05 * k), -0.3, 0.2 * math.cos(0.1 * k)])
        q = q + DT * rates
        measured = q + rng.normal(0.0, noise, 3)
        joint_filter.update(measured, rates)
        raw.append(measured - q)
        filtered.append(joint_filter.joints - q)
    raw_std, filtered_std = np.std(raw[100:]), np.std(filtered[100:])
    assert abs(raw_std - noise) < 0.1 * noise
    assert filtered_std < raw_std / 2
    assert np.all(joint_filter.std < noise / 2)

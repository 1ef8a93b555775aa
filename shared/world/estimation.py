"""State estimation under sensing noise: the obstacles' centres and velocities, and the arm's joints.

Background
----------
A real arm does not get its obstacles' velocities handed over: a camera or a
motion-capture system measures centres, with noise, and the velocity is
estimated from them. Differencing two noisy centres 0.05 s apart would give a
velocity noise of ``sqrt(2) sigma / dt``, 28 cm/s for 1 cm of noise, more than
the obstacles' speeds; the Kalman filter (Kalman 1960) averages over the
measurements as a constant-velocity model says they should move.

Key equations
-------------
Per obstacle and axis, state ``x = (p, v)``, measurement ``z = p + noise``:

    predict:  x <- F x,   P <- F P F^T + Q,      F = [[1, dt], [0, 1]]
              Q = a^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]          (white acceleration of std a)
    update:   K = P H^T / (H P H^T + r^2),  x <- x + K (z - H x),  P <- (I - K H) P,   H = [1, 0]

``a`` is the acceleration the filter allows an obstacle (``filter_accel``):
larger follows a turn sooner and passes more noise through. The axes are
independent with the same noise, so one 2x2 covariance per obstacle serves
every axis, and all obstacles are filtered in a few array operations per step.
A centre known exactly (``r = 0``) is filtered with ``r = 1 mm``, which keeps
the covariance well conditioned.

:meth:`ObstacleTracker.ahead` predicts the estimate ``k`` steps forward without
a measurement: the sensed view uses it to bring measurements ``k`` steps old
(observation delay) to the present, and its position standard deviation is what
the MPC inflates the obstacles by (:mod:`arl.shared.control.hybrid`).

Why not ``filterpy``: its ``KalmanFilter`` is one filter object per obstacle
and axis, stepped in Python; the filter here is the same equations on arrays of
all obstacles at once, in thirty lines, with no dependency that is no longer
maintained.

The joints are filtered the same way with what an arm measures beside its
angles, its joint rates (taken as exact): per joint, ``q <- q + dt qdot_t``
then the same update with the noisy angle (:class:`JointFilter`). The rates
read after a step predict that step's motion to a few milliradians
(``JOINT_PROCESS_STD``, measured on both stages' MPC episodes); the filtered
angle is then off by a fraction of the angle noise.

References: Kalman, "A New Approach to Linear Filtering and Prediction
Problems" (1960); Bar-Shalom, Li & Kirubarajan, "Estimation with Applications
to Tracking and Navigation" (2001), section 6.3.2 (the discrete white-noise
acceleration model).
"""

from __future__ import annotations

import numpy as np

#: the smallest measurement standard deviation (m) the filter assumes
MIN_MEASUREMENT_STD = 1e-3
#: prior standard deviation (m/s) of an obstacle's velocity before its second measurement
INITIAL_SPEED_STD = 0.3


def constant_velocity_model(dt: float, accel_std: float) -> tuple[np.ndarray, np.ndarray]:
    """``F`` and ``Q`` of the module's equations for one axis, each (2, 2)."""
    transition = np.array([[1.0, dt], [0.0, 1.0]])
    noise = accel_std**2 * np.array([[dt**4 / 4.0, dt**3 / 2.0], [dt**3 / 2.0, dt**2]])
    return transition, noise


class ObstacleTracker:
    """Constant-velocity Kalman filters of ``n`` obstacle centres in ``dim`` axes (the module's equations).

    ``reset(z)`` starts every filter at the measured centres ``z`` (n, dim) with velocity 0 and a prior
    of ``INITIAL_SPEED_STD``; ``update(z)`` predicts one control period and corrects with the new
    measurement; ``positions``, ``velocities`` (n, dim) and ``position_std`` (n,) are the estimate.
    """

    def __init__(self, dt: float, measurement_std: float, accel_std: float):
        self.dt = float(dt)
        self.r2 = max(float(measurement_std), MIN_MEASUREMENT_STD) ** 2
        self.transition, self.process_noise = constant_velocity_model(self.dt, accel_std)
        self.positions = np.zeros((0, 0))
        self.velocities = np.zeros((0, 0))
        self.covariance = np.zeros((0, 2, 2))

    def reset(self, measured: np.ndarray) -> None:
        measured = np.asarray(measured, dtype=float)
        n = measured.shape[0]
        self.positions = measured.copy()
        self.velocities = np.zeros_like(measured)
        self.covariance = np.tile(np.diag([self.r2, INITIAL_SPEED_STD**2]), (n, 1, 1))

    def update(self, measured: np.ndarray) -> None:
        """One predict-and-correct step with the centres ``measured`` (n, dim) one control period later."""
        dt = self.dt
        p = self.positions + dt * self.velocities
        v = self.velocities
        f = self.transition
        cov = f @ self.covariance @ f.T + self.process_noise
        innovation = np.asarray(measured, dtype=float) - p
        s = cov[:, 0, 0] + self.r2
        gain = cov[:, :, 0] / s[:, None]                     # (n, 2): K for position and velocity
        self.positions = p + gain[:, :1] * innovation
        self.velocities = v + gain[:, 1:] * innovation
        # P <- (I - K H) P, H = [1, 0]
        self.covariance = cov - gain[:, :, None] * cov[:, None, 0, :]

    def ahead(self, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Positions, velocities and their standard deviations (position, velocity; per axis) predicted
        ``steps`` periods ahead without a measurement."""
        cov = self.covariance
        f, q = self.transition, self.process_noise
        for _ in range(max(steps, 0)):
            cov = f @ cov @ f.T + q
        positions = self.positions + max(steps, 0) * self.dt * self.velocities
        return (positions, self.velocities, np.sqrt(np.maximum(cov[:, 0, 0], 0.0)),
                np.sqrt(np.maximum(cov[:, 1, 1], 0.0)))

    @property
    def position_std(self) -> np.ndarray:
        """Standard deviation (m) of every estimated centre, per axis, shape (n,)."""
        return np.sqrt(np.maximum(self.covariance[:, 0, 0], 0.0))

    @property
    def velocity_std(self) -> np.ndarray:
        """Standard deviation (m/s) of every estimated velocity, per axis, shape (n,)."""
        return np.sqrt(np.maximum(self.covariance[:, 1, 1], 0.0))


#: standard deviation (rad) of a control step's joint motion about ``dt qdot`` with qdot read after the step
#: (measured on the 2D arm's MPC episodes, 2-3 mrad rms; the 3D arm's velocity motors track to < 1 mrad)
JOINT_PROCESS_STD = 0.003


class JointFilter:
    """Per-joint Kalman filters of the angles from noisy angles and exact joint rates (the module's text).

    ``reset(z)`` starts at the measured angles with the measurement's variance; ``update(z, qdot)``
    predicts one control period with the rates ``qdot`` and corrects with the angles ``z``.
    """

    def __init__(self, dt: float, measurement_std: float, process_std: float = JOINT_PROCESS_STD):
        self.dt = float(dt)
        self.r2 = max(float(measurement_std), 1e-6) ** 2
        self.q2 = float(process_std) ** 2
        self.joints = np.zeros(0)
        self.variance = np.zeros(0)

    def reset(self, measured: np.ndarray) -> None:
        self.joints = np.array(measured, dtype=float)
        self.variance = np.full(self.joints.shape, self.r2)

    def update(self, measured: np.ndarray, rates: np.ndarray) -> None:
        predicted = self.joints + self.dt * np.asarray(rates, dtype=float)
        variance = self.variance + self.q2
        gain = variance / (variance + self.r2)
        self.joints = predicted + gain * (np.asarray(measured, dtype=float) - predicted)
        self.variance = (1.0 - gain) * variance

    @property
    def std(self) -> np.ndarray:
        """Standard deviation (rad) of every filtered angle, shape (n_joints,)."""
        return np.sqrt(self.variance)

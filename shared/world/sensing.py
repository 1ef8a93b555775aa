"""The world as the controllers sense it: a :class:`~arl.shared.world.contract.World` around the simulator.

Background
----------
With a perturbation on (:mod:`arl.shared.world.perturbation`), the env keeps
the true simulator for the task -- reward, success, collision and the
clearance in ``info`` -- and hands every controller :class:`SensedWorld`
instead, through ``env.world``: the options, the MPC and the observation read
the same sensed view, so every controller faces the same perturbation.

What the sensed view reports at control step ``t``, with ``k`` the observation
delay, ``a`` the actuation delay and ``s_t`` the true state after step ``t``
(``s_0`` before the first). The latency is known to the arm's software, so the
view brings its measurements forward to when the next command will act,
``k + a`` steps on: the obstacles by their velocities, the joints by the
rates of the ``k + a`` commands sent since (a Smith predictor's idea; both
nothing without delays):

=========================  ===============================================================
``joint_positions``        ``q_{t-k} + noise`` (Gaussian, ``joint_noise_deg``, fresh every step),
                           through a Kalman filter with the joint rates when there is noise
                           (:class:`~arl.shared.world.estimation.JointFilter`), plus
                           ``dt`` times the joint rates of the last ``k + a`` commands
``joint_position_std``     the filter's standard deviation (rad); 0 without noise
``joint_velocities``       ``qdot_{t-k}`` (rate sensors are taken to be exact)
``ee_position``            ``p_{t-k} + J_{t-k} (q_sensed - q_{t-k})``: the end effector where the
                           sensed joints put it, to first order
``ee_velocity``            ``pdot_{t-k}``;  ``ee_jacobian()``: ``J_{t-k}``
``obstacles``              centres ``o_{t-k} + noise``; with ``estimate_velocities`` the Kalman
                           estimate (:class:`~arl.shared.world.estimation.ObstacleTracker`) of
                           centres and velocities from those, otherwise the noisy centres and
                           ``v_{t-k}``; centres predicted ``k + a`` steps ahead at that velocity
``obstacle_position_std``  per obstacle, the standard deviation (m) of its sensed centre, and
                           ``obstacle_velocity_std`` (m/s) of its velocity (0 when handed over);
                           ``obstacle_acceleration`` the filter's ``filter_accel``
``link_distances(o)``      the simulator's rows for the true arm against ``o`` (default: the
                           sensed obstacles), moved to the sensed joints to first order:
                           ``d + (n^T J)(q_sensed - q_t)``, ``point + J (q_sensed - q_t)``
``clearance()``            the simulator's exact clearance plus what those first-order rows
                           change in it: ``clearance_t + min_sensed - min_true`` (obstacle rows)
=========================  ===============================================================

The simplification: no world is asked where its links would be at joints it
is not at (PyBullet cannot be, without moving the arm); the first-order moves
above are what the world contract's rows already define
(:class:`~arl.shared.world.contract.LinkDistances`). For 1 degree of noise the
second-order error is a fraction of a millimetre. ``link_points()``, the
render, ``in_collision()`` and the limits are the simulator's own: pictures
show the true arm.

A command (``step``) goes through the actuation perturbations before the
simulator executes it: queued for ``actuation_delay`` steps (zero velocity
until the first arrives); with a tracking error, an end-effector command is
turned into joint rates as the worlds do (damped least squares within the
limits, :func:`~arl.shared.world.kinematics.rates_within_limits`) and every
joint executes ``gain_j qdot_j + noise``. The obstacles' velocities for the
period come from :class:`~arl.shared.world.obstacles.ObstacleMotion` when their
motion is perturbed. In 3D, ``reset`` scales the link masses and joint damping
(``scale_dynamics``, a method a stage without such dynamics does not have).

With a perturbation whose every field is zero the view reports exactly what
the simulator does (tested), so ``none`` inside domain randomisation changes
nothing but the random draws.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from arl.shared.world.contract import LinkDistances, ObstacleState
from arl.shared.world.estimation import JointFilter, ObstacleTracker
from arl.shared.world.kinematics import rates_within_limits
from arl.shared.world.obstacles import ObstacleMotion
from arl.shared.world.perturbation import Perturbation, PerturbConfig, resolve_perturbation

#: damping of the damped-least-squares inverse that turns a command into joint rates (both stages' default)
DLS_DAMPING = 0.05


@dataclass(frozen=True)
class _Snapshot:
    """The true state after one step: what a delayed observation reads."""

    joints: np.ndarray
    joint_velocities: np.ndarray
    ee: np.ndarray
    ee_velocity: np.ndarray
    jacobian: np.ndarray
    obstacle_positions: np.ndarray
    obstacle_velocities: np.ndarray


class SensedWorld:
    """The simulator as the controllers sense it under one :class:`Perturbation` (the module's table).

    ``configure(perturbation, seed)`` before ``reset(scenario)`` sets the episode's perturbation and
    its random streams (sensing, actuation, obstacle motion, dynamics: one each, so an obstacle's path
    does not depend on how the arm moved, nor the sensing noise on the commands).
    """

    def __init__(self, simulator, base: tuple[np.ndarray, np.ndarray, float] | None = None):
        self.simulator = simulator
        #: the arm's fixed base (a segment and the distance to keep), which perturbed obstacles bounce off
        self.base = base
        self.dim = simulator.dim
        self.n_joints = simulator.n_joints
        self.control_period = simulator.control_period
        self.configure(resolve_perturbation(PerturbConfig()), 0)

    def configure(self, perturbation: Perturbation, seed: int) -> None:
        """The perturbation and random seed of the next episode (applied at :meth:`reset`)."""
        self.perturbation = perturbation
        streams = np.random.SeedSequence(int(seed)).spawn(4)
        self._sensing, self._actuation, self._motion_rng, self._dynamics = (np.random.default_rng(s) for s in streams)

    # -- episode -------------------------------------------------------------------------------
    def reset(self, scenario) -> None:
        sim, p, n = self.simulator, self.perturbation, self.n_joints
        sim.reset(scenario)
        masses = 1.0 + self._dynamics.uniform(-p.mass_spread, p.mass_spread, n)
        damping = 1.0 + self._dynamics.uniform(-p.damping_spread, p.damping_spread, n)
        scale = getattr(sim, "scale_dynamics", None)
        if scale is not None:  # every episode, so one drawn before never carries over
            scale(masses, damping)
        self.gains = 1.0 + self._actuation.uniform(-p.rate_gain_error, p.rate_gain_error, n)
        self._commands: deque = deque([(np.zeros(self.dim), None)] * p.actuation_delay)
        # the joint rates of the commands whose effect the next measurement will not show yet
        self._sent: deque = deque(maxlen=p.observation_delay + p.actuation_delay)
        self.motion = None
        if p.moves_obstacles:
            self.motion = ObstacleMotion(self._motion_rng, p.obstacle_accel, math.radians(p.turn_rate_deg),
                                         p.sudden_rate, p.pursuers, base=self.base)
            self.motion.reset(sim.obstacles.velocities, sim.obstacles.radii)
        self.joint_filter = None
        if p.joint_noise_deg:
            self.joint_filter = JointFilter(self.control_period, math.radians(p.joint_noise_deg))
        self.tracker = None
        if p.estimate_velocities:
            self.tracker = ObstacleTracker(self.control_period, p.obstacle_noise, p.filter_accel)
        first = self._snapshot()
        self._history = deque([first] * (p.observation_delay + 1), maxlen=p.observation_delay + 1)
        self._sense(first=True)

    def step(self, ee_velocity_command: np.ndarray, joint_rates: np.ndarray | None = None) -> None:
        sim, p = self.simulator, self.perturbation
        command = (np.array(ee_velocity_command, dtype=float),
                   None if joint_rates is None else np.array(joint_rates, dtype=float))
        if self._sent.maxlen:
            self._sent.append(command[1] if command[1] is not None else self._rates_for(command[0], sensed=True))
        if p.actuation_delay:
            self._commands.append(command)
            command = self._commands.popleft()
        ee_command, rates = command
        if p.rate_gain_error or p.rate_noise:
            if rates is None:
                rates = self._rates_for(ee_command, sensed=False)
            rates = self.gains * rates + self._actuation.normal(0.0, p.rate_noise, self.n_joints)
        if self.motion is not None:
            obstacles = sim.obstacles
            sim.steer_obstacles(self.motion.step(obstacles.positions, obstacles.velocities, self.control_period,
                                                 sim.ee_position))
        sim.step(ee_command, joint_rates=rates)
        self._history.append(self._snapshot())
        self._sense()

    def _rates_for(self, ee_command: np.ndarray, sensed: bool) -> np.ndarray:
        """The joint rates a world turns an end-effector command into (damped least squares within the
        limits), at the sensed joints (what the arm's software expects) or the true ones (what it does)."""
        sim = self.simulator
        low, high = sim.joint_limits
        jacobian, joints = (self._old.jacobian, self._joints) if sensed else (sim.ee_jacobian(), sim.joint_positions)
        return rates_within_limits(jacobian, ee_command, joints, low, high, sim.joint_rate_limits, DLS_DAMPING,
                                   self.control_period)

    # -- what is sensed --------------------------------------------------------------------------
    def _snapshot(self) -> _Snapshot:
        sim = self.simulator
        obstacles = sim.obstacles
        return _Snapshot(sim.joint_positions, sim.joint_velocities, sim.ee_position, sim.ee_velocity,
                         sim.ee_jacobian(), np.array(obstacles.positions), np.array(obstacles.velocities))

    def _sense(self, first: bool = False) -> None:
        """Read the delayed snapshot through the noise (and the filter): every sensed property until the next step."""
        p, rng = self.perturbation, self._sensing
        old = self._history[0]
        noise = rng.normal(0.0, math.radians(p.joint_noise_deg), self.n_joints)
        measured = old.obstacle_positions + rng.normal(0.0, p.obstacle_noise, old.obstacle_positions.shape)
        self._old = old
        self.measured_joints = old.joints + noise
        if self.joint_filter is None:
            self._joints, self._joint_std = self.measured_joints, np.zeros(self.n_joints)
        else:
            if first:
                self.joint_filter.reset(self.measured_joints)
            else:
                self.joint_filter.update(self.measured_joints, old.joint_velocities)
            self._joints, self._joint_std = self.joint_filter.joints.copy(), self.joint_filter.std
        if self._sent:
            self._joints = self._joints + self.control_period * np.sum(self._sent, axis=0)
        self._ee = old.ee + old.jacobian @ (self._joints - old.joints) if (p.joint_noise_deg or self._sent) else old.ee
        self._offset = self._joints - self.simulator.joint_positions   # sensed minus true joints now
        lead = p.observation_delay + p.actuation_delay
        if self.tracker is not None:
            (self.tracker.reset if first else self.tracker.update)(measured)
            positions, velocities, std, velocity_std = self.tracker.ahead(lead)
        else:
            velocities = old.obstacle_velocities
            positions = measured + (lead * self.control_period) * velocities if lead else measured
            std, velocity_std = np.full(measured.shape[0], p.obstacle_noise), np.zeros(measured.shape[0])
        positions, velocities = np.array(positions), np.array(velocities)
        positions.flags.writeable = velocities.flags.writeable = False  # shared by every reader, as the field's
        self._obstacles = ObstacleState(positions, velocities, self.simulator.obstacles.radii)
        self._std, self._velocity_std = np.array(std), np.array(velocity_std)
        self._clearance: float | None = None

    @property
    def ee_position(self) -> np.ndarray:
        return self._ee.copy()

    @property
    def ee_velocity(self) -> np.ndarray:
        return self._old.ee_velocity.copy()

    @property
    def joint_positions(self) -> np.ndarray:
        return self._joints.copy()

    @property
    def joint_velocities(self) -> np.ndarray:
        return self._old.joint_velocities.copy()

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.simulator.joint_limits

    @property
    def joint_rate_limits(self) -> np.ndarray:
        return self.simulator.joint_rate_limits

    def ee_jacobian(self) -> np.ndarray:
        return self._old.jacobian.copy()

    @property
    def obstacles(self) -> ObstacleState:
        return self._obstacles

    @property
    def obstacle_position_std(self) -> np.ndarray:
        """Standard deviation (m, per axis) of every sensed obstacle centre, shape (n,)."""
        return self._std.copy()

    @property
    def obstacle_velocity_std(self) -> np.ndarray:
        """Standard deviation (m/s, per axis) of every sensed obstacle velocity, shape (n,); 0 when handed over."""
        return self._velocity_std.copy()

    @property
    def obstacle_acceleration(self) -> float:
        """The acceleration (m/s^2) the velocity estimate allows an obstacle (``filter_accel``; 0 when the
        velocities are handed over): a constant-velocity prediction ``t`` ahead may be off by ``a t^2 / 2``."""
        return self.perturbation.filter_accel if self.tracker is not None else 0.0

    @property
    def joint_position_std(self) -> np.ndarray:
        """Standard deviation (rad) of every sensed joint angle, shape (n_joints,)."""
        return self._joint_std.copy()

    def link_distances(self, obstacles: ObstacleState | None = None) -> LinkDistances:
        rows = self.simulator.link_distances(self._obstacles if obstacles is None else obstacles)
        if not self._offset.any():
            return rows
        moved = rows.jacobian @ self._offset                          # (m, dim): J dq per row
        return LinkDistances(distance=rows.distance + np.einsum("md,md->m", rows.normal, moved),
                             normal=rows.normal, point=rows.point + moved, jacobian=rows.jacobian,
                             link=rows.link, obstacle=rows.obstacle)

    def clearance(self) -> float:
        if self._clearance is None:
            true = self.simulator.clearance()
            sensed = self.link_distances()
            exact = self.simulator.link_distances()
            rows = sensed.obstacle >= 0
            if not rows.any() or not math.isfinite(true):
                self._clearance = true
            else:
                self._clearance = true + (float(sensed.distance[rows].min()) - float(exact.distance[rows].min()))
        return self._clearance

    def in_collision(self) -> bool:
        return self.simulator.in_collision()

    def steer_obstacles(self, velocities: np.ndarray) -> None:
        self.simulator.steer_obstacles(velocities)

    def link_points(self) -> np.ndarray:
        return self.simulator.link_points()

    def render(self) -> np.ndarray:
        return self.simulator.render()

    def close(self) -> None:
        self.simulator.close()


def episode_perturbation(config: PerturbConfig, rng: np.random.Generator) -> tuple[Perturbation, int]:
    """One episode's perturbation and seed, drawn from the episode's generator ``rng``: a level of
    ``config.randomize`` (domain randomisation) or ``config.level``, the set fields on top. A
    ``config.draw`` other than 0 mixes into the seed: the same episode seed, independent streams."""
    seed = int(rng.integers(2**63))
    if config.draw:
        seed = int(np.random.SeedSequence([seed, config.draw]).generate_state(1, np.uint64)[0] >> np.uint64(1))
    level = None
    if config.randomize:
        level = config.randomize[int(np.random.default_rng(seed).integers(len(config.randomize)))]
    return resolve_perturbation(config, level), seed


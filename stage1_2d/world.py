"""The pymunk world of stage 1: a top-down planar 3-link arm among moving discs.

* Links are pymunk bodies with segment shapes, joined by pivot joints and
  driven by ``SimpleMotor`` s (one per joint); joints 2 and 3 are limited to
  +-2.8 rad by ``RotaryLimitJoint`` s. No gravity by default (top-down view).
* An end-effector velocity command becomes joint rates by damped least squares
  on the analytic 2x3 Jacobian (:func:`shared.world.kinematics.damped_least_squares`),
  scaled to the joint-rate limit, and is held for one control period of
  ``substeps`` physics steps.
* Obstacles are kinematic circles: pymunk moves them at the velocity the shared
  motion model (:mod:`shared.world.obstacles`) gives and contact never pushes them.
  Contact between a link and an obstacle is seen by a ``space.on_collision``
  callback (pymunk 7 API); clearance is exact segment-to-circle distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk

from shared.world.contract import ObstacleState
from shared.world.geometry import points_to_segments_distance
from shared.world.kinematics import damped_least_squares, scale_to_limits
from shared.world.obstacles import ObstacleField
from stage1_2d.kinematics import LINK_LENGTHS, jacobian

ARM, OBSTACLE = 1, 2


@dataclass
class PlanarArmConfig:
    """Physics settings of the planar arm."""

    link_lengths: tuple[float, float, float] = LINK_LENGTHS
    """Link lengths (m), base to tip."""
    link_radius: float = 0.02
    """Half-thickness of each link's segment shape (m)."""
    link_mass: float = 1.0
    """Mass of each link (kg)."""
    gravity: tuple[float, float] = (0.0, 0.0)
    """Gravity (m/s^2); zero for the top-down arm."""
    joint_limit: float = 2.8
    """Limit (rad) of joints 2 and 3."""
    control_period: float = 0.05
    """Seconds per control step."""
    substeps: int = 5
    """Physics steps per control step."""
    dls_damping: float = 0.05
    """Damping lambda of the damped-least-squares inverse."""
    max_joint_rate: float = 4.0
    """Joint-rate limit (rad/s)."""
    motor_max_force: float = 500.0
    """Torque limit (N m) of each joint motor."""
    physical_contact: bool = True
    """Let obstacles push the arm on contact (False: contacts are only detected)."""


class PlanarArmWorld:
    """A :class:`shared.world.contract.World` backed by pymunk."""

    dim = 2
    n_joints = 3

    def __init__(self, config: PlanarArmConfig | None = None, render_mode: str | None = None):
        self.config = cfg = config or PlanarArmConfig()
        self.control_period = cfg.control_period
        self.render_mode = render_mode
        self.lengths = np.asarray(cfg.link_lengths, dtype=float)
        self._rate_limits = np.full(3, cfg.max_joint_rate)
        self._dt = cfg.control_period / cfg.substeps
        self.field = ObstacleField(2, np.array([-1.3, -1.3]), np.array([1.3, 1.3]))
        self.goal = np.zeros(2)
        self._touched = False
        self._build(np.zeros(3))  # a valid arm before the first reset, so every property answers
        self._clearance = float("inf")

    # -- construction ----------------------------------------------------------------------
    def _build(self, q: np.ndarray) -> None:
        cfg = self.config
        space = pymunk.Space()
        space.gravity = cfg.gravity
        self.links, self.motors = [], []
        prev, joint_point, angle = space.static_body, (0.0, 0.0), 0.0
        no_self_collision = pymunk.ShapeFilter(group=1)
        for i, length in enumerate(self.lengths):
            angle += q[i]
            body = pymunk.Body(cfg.link_mass, pymunk.moment_for_segment(cfg.link_mass, (0, 0), (length, 0),
                                                                        cfg.link_radius))
            body.position = joint_point
            body.angle = angle
            shape = pymunk.Segment(body, (0, 0), (length, 0), cfg.link_radius)
            shape.collision_type = ARM
            shape.filter = no_self_collision
            pivot = pymunk.PivotJoint(prev, body, joint_point)
            pivot.collide_bodies = False
            motor = pymunk.SimpleMotor(prev, body, 0.0)
            motor.max_force = cfg.motor_max_force
            space.add(body, shape, pivot, motor)
            if i > 0:
                space.add(pymunk.RotaryLimitJoint(prev, body, -cfg.joint_limit, cfg.joint_limit))
            self.links.append(body)
            self.motors.append(motor)
            joint_point = body.local_to_world((length, 0))
            prev = body
        self.obstacle_bodies = []
        for p, r in zip(self.field.positions, self.field.radii):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(p)
            shape = pymunk.Circle(body, float(r))
            shape.collision_type = OBSTACLE
            space.add(body, shape)
            self.obstacle_bodies.append(body)
        space.on_collision(ARM, OBSTACLE, pre_solve=self._on_contact)
        self.space = space

    def _on_contact(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data) -> None:
        self._touched = True
        arbiter.process_collision = self.config.physical_contact

    # -- World protocol ------------------------------------------------------------------
    def reset(self, scenario) -> None:
        self.field.reset([o.position for o in scenario.obstacles],
                         [o.velocity for o in scenario.obstacles],
                         [o.radius for o in scenario.obstacles],
                         scenario.workspace_low, scenario.workspace_high)
        self.goal = np.asarray(scenario.goal, dtype=float)
        self._build(np.asarray(scenario.start_joints, dtype=float))
        self._touched = False
        self._clearance = self._compute_clearance()

    def step(self, ee_velocity_command: np.ndarray) -> None:
        q = self.joint_positions
        rates = damped_least_squares(jacobian(q, self.lengths), np.asarray(ee_velocity_command, dtype=float),
                                     self.config.dls_damping)
        rates = scale_to_limits(rates, self._rate_limits)
        for motor, rate in zip(self.motors, rates):
            motor.rate = -float(rate)  # pymunk's SimpleMotor drives b.w - a.w = -rate
        T = self.control_period
        next_p, next_v = self.field.peek(T)
        for body, v in zip(self.obstacle_bodies, ((next_p - self.field.positions) / T).tolist()):
            body.velocity = v
        self._touched = False
        for _ in range(self.config.substeps):
            self.space.step(self._dt)
        self.field.positions, self.field.velocities = next_p, next_v
        for body, p in zip(self.obstacle_bodies, next_p.tolist()):
            body.position = p
        self._clearance = self._compute_clearance()

    @property
    def ee_position(self) -> np.ndarray:
        return np.array(self.links[-1].local_to_world((self.lengths[-1], 0.0)))

    @property
    def ee_velocity(self) -> np.ndarray:
        return np.array(self.links[-1].velocity_at_local_point((self.lengths[-1], 0.0)))

    @property
    def joint_positions(self) -> np.ndarray:
        a0, a1, a2 = (b.angle for b in self.links)
        return np.array([a0, a1 - a0, a2 - a1])

    @property
    def joint_velocities(self) -> np.ndarray:
        w = [b.angular_velocity for b in self.links]
        return np.array([w[0], w[1] - w[0], w[2] - w[1]])

    @property
    def obstacles(self) -> ObstacleState:
        return self.field.state()

    def link_points(self) -> np.ndarray:
        pts = [tuple(b.position) for b in self.links]
        return np.array(pts + [tuple(self.links[-1].local_to_world((self.lengths[-1], 0.0)))])

    def _compute_clearance(self) -> float:
        if self.field.radii.size == 0:
            return float("inf")
        pts = self.link_points()
        d = points_to_segments_distance(self.field.positions, pts[:-1], pts[1:])
        return float((d.min(axis=1) - self.field.radii).min() - self.config.link_radius)

    def clearance(self) -> float:
        return self._clearance

    def in_collision(self) -> bool:
        return self._touched or self._clearance <= 0.0

    def render(self) -> np.ndarray:
        from shared.viz.scenes import render_scene

        return render_scene(self.link_points(), self.obstacles, self.goal,
                            self.field.low, self.field.high)

    def close(self) -> None:
        self.space = None

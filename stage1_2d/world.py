"""The pymunk world of stage 1: a top-down planar 3-link arm among moving discs.

* Links are pymunk bodies with segment shapes, joined by pivot joints and
  driven by ``SimpleMotor`` s (one per joint); joints 2 and 3 are limited to
  +-2.8 rad by ``RotaryLimitJoint`` s. No gravity by default (top-down view).
  The arm's constants come from :mod:`arl.stage1_2d.kinematics`.
* An end-effector velocity command becomes joint rates by damped least squares
  on the analytic 2x3 Jacobian, in closed form on plain floats
  (:func:`arl.shared.world.kinematics.damped_least_squares_2xn`),
  scaled to the joint-rate limit, and is held for one control period of
  ``substeps`` physics steps. A joint-rate command (``step(..., joint_rates=)``)
  goes to the motors directly, each rate clipped to its limit and to what keeps
  the joint inside its limits (:func:`arl.shared.world.contract.limit_joint_rates`);
  the limit joints stay as the physical backstop of both paths. pymunk moves
  the bodies before it solves the motors, so a new rate takes effect one
  substep late: the first control step after a change covers
  ``(substeps - 1) / substeps`` of the commanded motion, the following ones all of it.
* Obstacles are kinematic circles: pymunk moves them at the velocity the shared
  motion model (:mod:`arl.shared.world.obstacles`) gives and contact never pushes them.
  Contact between a link and an obstacle is seen by a ``space.on_collision``
  callback (pymunk 7 API); clearance is exact segment-to-circle distance.
* After every step the world reads pymunk once (joint angles, link points, the
  end effector's position and velocity) and computes the clearance; every
  property and :meth:`PlanarArmWorld.link_points` answer from that until the next step.
* :meth:`PlanarArmWorld.link_distances` gives, per link x obstacle, the same
  segment-to-circle geometry with the normal and the closest point's planar
  Jacobian (:mod:`arl.shared.world.geometry`), from the link points measured after
  the last step, so it never touches pymunk and its minimum is ``clearance()``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pymunk
from arl.shared.world.contract import LinkDistances, ObstacleState, limit_joint_rates
from arl.shared.world.geometry import PosedCapsules, revolute_point_jacobians
from arl.shared.world.kinematics import damped_least_squares_2xn, rates_within_limits
from arl.shared.world.obstacles import ObstacleField
from arl.stage1_2d.kinematics import (
    JOINT_LIMIT,
    LINK_LENGTHS,
    LINK_RADIUS,
    MAX_JOINT_RATE,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    jacobian,
    jacobian_rows,
)

ARM, OBSTACLE = 1, 2
# pymunk's property setters, called directly: its bodies route ``body.x = v`` through a Python
# __setattr__ first, which doubles the cost of the few sets every control step makes
_SET_VELOCITY = pymunk.Body.velocity.fset
_SET_POSITION = pymunk.Body.position.fset
_SET_RATE = pymunk.SimpleMotor.rate.fset


@dataclass
class PlanarArmConfig:
    """Physics settings of the planar arm."""

    link_lengths: tuple[float, float, float] = LINK_LENGTHS
    """Link lengths (m), base to tip."""
    link_radius: float = LINK_RADIUS
    """Half-thickness of each link's segment shape (m)."""
    link_mass: float = 1.0
    """Mass of each link (kg)."""
    gravity: tuple[float, float] = (0.0, 0.0)
    """Gravity (m/s^2); zero for the top-down arm."""
    joint_limit: float = JOINT_LIMIT
    """Limit (rad) of joints 2 and 3."""
    control_period: float = 0.05
    """Seconds per control step."""
    substeps: int = 5
    """Physics steps per control step."""
    dls_damping: float = 0.05
    """Damping lambda of the damped-least-squares inverse."""
    max_joint_rate: float = MAX_JOINT_RATE
    """Joint-rate limit (rad/s)."""
    motor_max_force: float = 500.0
    """Torque limit (N m) of each joint motor."""
    physical_contact: bool = True
    """Let obstacles push the arm on contact (False: contacts are only detected)."""


class PlanarArmWorld:
    """A :class:`arl.shared.world.contract.World` backed by pymunk."""

    dim = 2
    n_joints = 3

    def __init__(self, config: PlanarArmConfig | None = None, render_mode: str | None = None):
        self.config = cfg = config or PlanarArmConfig()
        self.control_period = cfg.control_period
        self.render_mode = render_mode
        self.lengths = np.asarray(cfg.link_lengths, dtype=float)
        self._length_floats = tuple(self.lengths.tolist())
        self._ee_local = (self._length_floats[-1], 0.0)  # the end effector in the last link's frame
        self._rate_limits = np.full(3, cfg.max_joint_rate)
        self._joint_low = np.array([-np.inf, -cfg.joint_limit, -cfg.joint_limit])
        self._joint_high = -self._joint_low
        self._joint_low_list, self._joint_high_list = self._joint_low.tolist(), self._joint_high.tolist()
        self._dt = cfg.control_period / cfg.substeps
        self.field = ObstacleField(2, np.array(WORKSPACE_LOW), np.array(WORKSPACE_HIGH))
        # link k is moved by joints 0..k: the Jacobians of its two ends need that count
        self._n_moving_ends = np.tile(np.arange(1, 4), 2)
        self.goal = np.zeros(2)
        self._touched = False
        self._link_radii = np.full(3, cfg.link_radius)
        self.last_joint_rates = np.zeros(3)
        self._build(np.zeros(3))  # a valid arm before the first reset, so every property answers
        self._read_state()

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
        self.last_joint_rates = np.zeros(3)
        self._read_state()

    def step(self, ee_velocity_command: np.ndarray, joint_rates: np.ndarray | None = None) -> None:
        cfg = self.config
        if joint_rates is not None:
            # pymunk integrates positions before it solves the motors, so the first substep still
            # moves at the current rates: the limits apply to where that leaves the joints
            rates = limit_joint_rates(joint_rates, self.joint_positions + self._dt * self.joint_velocities,
                                      self._joint_low, self._joint_high, self._rate_limits,
                                      self.control_period - self._dt)
            rate_list = rates.tolist()
        else:
            vx, vy = np.asarray(ee_velocity_command, dtype=float).tolist()
            jx, jy = jacobian_rows(*self._q, self._length_floats)
            rate_list = damped_least_squares_2xn(jx, jy, vx, vy, cfg.dls_damping)
            # scale_to_limits (one factor for all joints, keeping the direction), on floats
            ratio = max(map(abs, rate_list)) / cfg.max_joint_rate
            if ratio > 1.0:
                rate_list = [r / ratio for r in rate_list]
            if any(not lo <= q + self.control_period * r <= hi
                   for q, r, lo, hi in zip(self._q, rate_list, self._joint_low_list, self._joint_high_list)):
                # a joint would pass its limit within the period: the limit-aware solve (rare)
                rate_list = rates_within_limits(np.array([jx, jy]), np.array([vx, vy]), np.array(self._q),
                                                self._joint_low, self._joint_high, self._rate_limits,
                                                cfg.dls_damping, self.control_period).tolist()
            rates = np.array(rate_list)
        self.last_joint_rates = rates
        for motor, rate in zip(self.motors, rate_list):
            _SET_RATE(motor, -rate)  # pymunk's SimpleMotor drives b.w - a.w = -rate
        T = self.control_period
        field = self.field
        next_p, next_v = field.peek(T)
        bodies = self.obstacle_bodies
        if bodies:  # kinematic bodies: pymunk moves them at this velocity through the period
            for body, v in zip(bodies, ((next_p - field.positions) / T).tolist()):
                _SET_VELOCITY(body, v)
        self._touched = False
        space_step, dt = self.space.step, self._dt
        for _ in range(cfg.substeps):
            space_step(dt)
        field.positions, field.velocities = next_p, next_v
        if bodies:
            for body, p in zip(bodies, next_p.tolist()):
                _SET_POSITION(body, p)
        self._read_state()

    def _read_state(self) -> None:
        """Read the arm from pymunk once per step: joints, link points, end effector, clearance.

        Every property, :meth:`link_distances` and :meth:`link_points` answer
        from these until the next step, without asking pymunk again.
        """
        l0, l1, l2 = self.links
        a0, a1, a2 = l0.angle, l1.angle, l2.angle
        self._q = (a0, a1 - a0, a2 - a1)
        self._ee = ee = l2.local_to_world(self._ee_local)
        self._ee_velocity = l2.velocity_at_local_point(self._ee_local)
        self._point_tuple = points = (l0.position, l1.position, l2.position, ee)
        self._points = None  # the (4, 2) array, made when asked for
        self._posed = None
        self._clearance = self._compute_clearance(points)

    @property
    def ee_position(self) -> np.ndarray:
        return np.array(self._ee)

    @property
    def ee_velocity(self) -> np.ndarray:
        return np.array(self._ee_velocity)

    @property
    def joint_positions(self) -> np.ndarray:
        return np.array(self._q)

    @property
    def joint_velocities(self) -> np.ndarray:
        w = [b.angular_velocity for b in self.links]
        return np.array([w[0], w[1] - w[0], w[2] - w[1]])

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(-inf, -joint_limit, -joint_limit)`` and ``(inf, joint_limit, joint_limit)`` (rad)."""
        return self._joint_low.copy(), self._joint_high.copy()

    @property
    def joint_rate_limits(self) -> np.ndarray:
        return self._rate_limits.copy()

    def ee_jacobian(self) -> np.ndarray:
        """The analytic 2x3 Jacobian at the current joint angles, the one the end-effector path inverts."""
        return jacobian(self.joint_positions, self.lengths)

    def link_distances(self, obstacles: ObstacleState | None = None) -> LinkDistances:
        """Every link (a segment of half-thickness ``link_radius``) against every obstacle disc.

        With ``p`` the closest point of link ``k``'s axis ``a_k b_k`` to the
        centre ``c`` (:func:`arl.shared.world.geometry.spheres_to_capsules`):
        ``distance = |c - p| - r - link_radius``, ``normal = (p - c) / |p - c|``
        and ``jacobian[:, j] = z x (p - o_j)`` for the joints ``j <= k`` that
        move the link (``o_j`` the joint points), shape ``(2, 3)`` per row.
        Rows: obstacle-major, ``3 n`` of them. The arm is the one measured
        after the last step, as for :meth:`clearance` (the minimum distance):
        the polyline through the bodies' joint points, which pymunk's own
        segments match up to the give of its pivot joints (a few 0.1 mm in
        free motion at 0.5 m/s); ``obstacles`` only replaces the discs.
        """
        obs = self.field if obstacles is None else obstacles
        centres = np.asarray(obs.positions, dtype=float).reshape(-1, 2)
        radii = np.asarray(obs.radii, dtype=float).reshape(-1)
        if self._posed is None:  # once per step: what depends on the joints
            pts = self._link_point_array()
            # both ends of link k as points of link k: the joint points 0..2, then 1..3
            ends = revolute_point_jacobians(np.vstack([pts[:-1], pts[1:]]), self._n_moving_ends, pts[:-1])
            self._posed = PosedCapsules(pts[:-1], pts[1:], self._link_radii, ends[:3], ends[3:])
        distance, normal, point, jac = self._posed.to_spheres(centres, radii)
        link, obstacle = _row_index(3, radii.shape[0])
        return LinkDistances(distance=distance.reshape(-1), normal=normal.reshape(-1, 2),
                             point=point.reshape(-1, 2), jacobian=jac.reshape(-1, 2, 3),
                             link=link, obstacle=obstacle)

    @property
    def obstacles(self) -> ObstacleState:
        return self.field.state()

    def steer_obstacles(self, velocities: np.ndarray) -> None:
        self.field.velocities = np.array(velocities, dtype=float).reshape(-1, 2)

    def link_points(self) -> np.ndarray:
        return self._link_point_array().copy()

    def _link_point_array(self) -> np.ndarray:
        if self._points is None:
            self._points = np.array(self._point_tuple)
        return self._points

    def _compute_clearance(self, points) -> float:
        """Minimum over links x discs of ``|c - p| - r - link_radius``, the closest axis point ``p`` as in
        :func:`arl.shared.world.geometry.spheres_to_capsules`, with the same operations in the same order on
        plain floats (nine pairs: numpy's per-call cost would be most of the time), so it equals the
        minimum of :meth:`link_distances` to the bit."""
        field = self.field
        if field.radii.size == 0:
            return float("inf")
        segments = []
        for (ax, ay), (bx, by) in zip(points[:-1], points[1:]):
            abx, aby = bx - ax, by - ay
            segments.append((ax, ay, abx, aby, max(abx * abx + aby * aby, 1e-12)))
        rho = self.config.link_radius
        best = math.inf
        for (cx, cy), r in zip(field.positions.tolist(), field.radii.tolist()):
            for ax, ay, abx, aby, denom in segments:
                apx, apy = cx - ax, cy - ay
                t = (apx * abx + apy * aby) / denom
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                gx, gy = apx - t * abx, apy - t * aby
                distance = (math.sqrt(gx * gx + gy * gy) - r) - rho
                if distance < best:
                    best = distance
        return best

    def clearance(self) -> float:
        return self._clearance

    def in_collision(self) -> bool:
        return self._touched or self._clearance <= 0.0

    def render(self) -> np.ndarray:
        from arl.shared.viz.scenes import render_scene

        return render_scene(self.link_points(), self.obstacles, self.goal,
                            self.field.low, self.field.high)

    def close(self) -> None:
        self.space = None



@functools.lru_cache(maxsize=16)
def _row_index(n_links: int, n_obstacles: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``link`` and ``obstacle`` columns of obstacle-major rows (read-only: shared between calls)."""
    link = np.tile(np.arange(n_links), n_obstacles)
    obstacle = np.repeat(np.arange(n_obstacles), n_links)
    link.flags.writeable = obstacle.flags.writeable = False
    return link, obstacle

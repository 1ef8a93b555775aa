"""The PyBullet world of stage 2: the KUKA LBR iiwa among moving spheres.

* The arm is ``kuka_iiwa/model.urdf`` from ``pybullet_data``, base fixed at the
  origin on ``plane.urdf``. Every world owns its own physics client (DIRECT,
  or the GUI for ``render_mode="human"``) and passes ``physicsClientId`` on
  every call, so several worlds in one process never interfere.
* An end-effector velocity command becomes joint rates by damped least squares
  on the 3x7 linear Jacobian of the link-6 frame origin (``calculateJacobian``),
  scaled to the joint-rate limits and clamped at the joint limits
  (:func:`arl.shared.world.kinematics.rates_within_limits`), and is sent as
  VELOCITY_CONTROL motor targets held for one control period of
  ``control_period / time_step`` physics substeps (12 by default). With gravity
  on, the velocity motors (300 N m each) hold the arm up. A joint-rate command
  (``step(..., joint_rates=)``) becomes the motor targets directly, each rate
  clipped to its limit and to what keeps the joint inside the same inset
  limits (:func:`arl.shared.world.contract.limit_joint_rates`).
* Obstacles are static (mass-0) sphere bodies moved by
  ``resetBasePositionAndOrientation`` along the shared motion model
  (:class:`arl.shared.world.obstacles.ObstacleField`), so contact never moves them. By
  default they do not push the arm either (``physical_contact``): contact is
  detected, not simulated, and the sphere bodies (one per obstacle slot, kept
  between episodes) can all have one reference radius, the distances being
  corrected to each scenario's radius. Every reset also drops the cached
  contacts, so an episode never depends on the ones before it.
* Collision means any link (base included) within 0 m of a sphere, or a link
  other than the base touching the floor (``floor_collision``). It is sampled
  at the end of every control step: per step a sphere moves <= 1.25 cm and the
  hand <= 2.5 cm, far less than a sphere's diameter plus a link's thickness,
  so a sphere cannot pass through the arm unseen.
* After every step the world reads its state once: joint states, the EE
  position, the Jacobian (reused for the EE velocity and the next command),
  the exact clearance (``getClosestPoints``, one query per sphere over all
  links, see :meth:`KukaWorld._measure_clearance`) and the floor contacts.
* Whole-arm distances (:meth:`KukaWorld.link_distances`) come from a capsule
  per link (:func:`arl.stage2_3d.kinematics.link_capsules`), posed once per step
  from ``getLinkStates``, with the closest points' Jacobians from the joint
  axes; measuring obstacles against it never touches PyBullet. The link states
  are fetched once per step, when first asked for, and shared with
  :meth:`KukaWorld.link_points`.
"""

from __future__ import annotations

import functools
import os
import sys
import time
from dataclasses import dataclass

import numpy as np
import pybullet as pb
from arl.shared.errors import ToolkitError
from arl.shared.world.contract import LinkDistances, ObstacleState, limit_joint_rates
from arl.shared.world.geometry import PosedCapsules, revolute_point_jacobians
from arl.shared.world.kinematics import rates_within_limits
from arl.shared.world.obstacles import ObstacleField
from arl.stage2_3d.kinematics import (
    EE_LINK,
    FLOOR,
    HOME,
    JACOBIAN_POINT,
    JOINTS,
    N_JOINTS,
    connect,
    link_capsules,
    load_arm,
    read_joint_limits,
)

#: KUKA LBR iiwa 14 R820 axis speeds (datasheet: 85, 85, 100, 75, 130, 135, 135 deg/s);
#: the URDF's 10 rad/s for every joint is a placeholder, far above the real arm
IIWA14_JOINT_SPEEDS = tuple(float(np.radians(v)) for v in (85, 85, 100, 75, 130, 135, 135))

#: collision radius (m) of the sphere bodies when only distances are needed (see KukaWorld.reset)
REFERENCE_RADIUS = 0.05
#: sphere shapes of the exact size are made (and cached) in steps of this radius (m)
RADIUS_QUANTUM = 1e-3

#: bound on how far any point of the arm lies from any joint axis (m): base to flange, 1.261 + 0.05
ARM_EXTENT = 1.32

WORKSPACE_LOW = (-0.4, -0.8, 0.05)
WORKSPACE_HIGH = (1.0, 0.8, 1.2)


def display_available() -> bool:
    """True where a PyBullet GUI window can open (an X11/Wayland display on Linux)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


@dataclass
class KukaPhysicsConfig:
    """Physics settings of the KUKA world (the paper's "customizable physics")."""

    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    """Gravity (m/s^2); the velocity motors hold the arm against it."""
    time_step: float = 1.0 / 240.0
    """Physics time step (s), PyBullet's default."""
    control_period: float = 0.05
    """Seconds per control step, as in 2D; must be a whole number of time steps (12 by default)."""
    solver_iterations: int = 10
    """Constraint-solver iterations per physics step. PyBullet's default is 50; with 10 the
    velocity motors track and hold exactly as well here (measured) and a step costs ~10% less."""
    joint_damping: float = 0.5
    """Viscous damping of every joint (N m s/rad); 0.5 is the URDF's value."""
    motor_force: float = 300.0
    """Torque limit (N m) of each joint's velocity motor; 300 is the URDF's effort limit."""
    joint_velocity_limits: tuple[float, ...] = IIWA14_JOINT_SPEEDS
    """Joint-rate limits (rad/s), one per joint; default the real iiwa 14's axis speeds."""
    joint_limit_margin: float = 0.01
    """Commanded joint motion stops this far (rad) inside the URDF joint limits."""
    dls_damping: float = 0.05
    """Damping lambda of the damped-least-squares inverse."""
    floor_collision: bool = True
    """A link other than the base touching the floor counts as a collision."""
    physical_contact: bool = False
    """Let the spheres push the arm. Off by default: a mass-0 sphere moved by teleporting has no
    velocity for the solver, so contact becomes an unbounded push that can throw the arm past its
    joint limits. Off, spheres pass through the arm and contact is still detected exactly."""
    clearance_horizon: float = 10.0
    """Search distance (m) of the clearance queries; farther obstacles read as ``clearance_horizon``."""
    obstacles_every_substep: bool = False
    """Move the spheres every substep (smooth in the GUI) instead of once per control step (faster)."""
    image_size: tuple[int, int] = (320, 240)
    """Width and height (px) of ``render()`` images."""


class KukaWorld:
    """A :class:`arl.shared.world.contract.World` backed by PyBullet."""

    dim = 3
    n_joints = N_JOINTS

    def __init__(self, config: KukaPhysicsConfig | None = None, render_mode: str | None = None):
        self.config = cfg = config or KukaPhysicsConfig()
        self.render_mode = render_mode
        self.control_period = cfg.control_period
        substeps = cfg.control_period / cfg.time_step
        self.substeps = int(round(substeps))
        if self.substeps < 1 or abs(substeps - self.substeps) > 1e-6:
            raise ToolkitError(f"control_period {cfg.control_period} s must be a whole number of "
                               f"time steps of {cfg.time_step} s")
        if len(cfg.joint_velocity_limits) != N_JOINTS:
            raise ToolkitError(f"joint_velocity_limits needs {N_JOINTS} values, got {len(cfg.joint_velocity_limits)}")
        if render_mode not in (None, "rgb_array", "human"):
            raise ToolkitError(f"render_mode {render_mode!r} is not one of None, 'rgb_array', 'human'")
        self._gui = render_mode == "human"
        self.client = self._connect()
        self._closed = False
        c = self.client
        pb.setTimeStep(cfg.time_step, physicsClientId=c)
        pb.setGravity(*cfg.gravity, physicsClientId=c)
        pb.setPhysicsEngineParameter(numSolverIterations=cfg.solver_iterations, physicsClientId=c)
        self.plane = pb.loadURDF("plane.urdf", physicsClientId=c)
        self.arm = load_arm(c)
        for j in JOINTS:
            pb.changeDynamics(self.arm, j, jointDamping=cfg.joint_damping, physicsClientId=c)
        self.joint_low, self.joint_high = read_joint_limits(self.arm, c)
        self._low = self.joint_low + cfg.joint_limit_margin
        self._high = self.joint_high - cfg.joint_limit_margin
        self._rate_limits = np.asarray(cfg.joint_velocity_limits, dtype=float)
        self._forces = [float(cfg.motor_force)] * N_JOINTS
        self.jacobian_point = list(JACOBIAN_POINT)
        self._zeros = [0.0] * N_JOINTS
        self._identity = (0.0, 0.0, 0.0, 1.0)
        self._goal_marker = None
        if render_mode is not None:
            shape = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.03, rgbaColor=(0.1, 0.8, 0.2, 1.0),
                                         physicsClientId=c)
            self._goal_marker = pb.createMultiBody(0.0, -1, shape, (0.0, 0.0, -1.0), physicsClientId=c)
        self.field = ObstacleField(3, np.array(WORKSPACE_LOW), np.array(WORKSPACE_HIGH))
        info = [pb.getJointInfo(self.arm, j, physicsClientId=c) for j in JOINTS]
        self._joint_axes = np.array([i[13] for i in info])  # in each child link's frame
        self._nominal_dynamics: list | None = None  # (mass, local inertia) per link, read when first scaled
        self._capsules = None  # link_capsules() arranged for posing, on the first link_distances
        self._posed = None  # the capsules at the current joints, built once per step when asked
        # exact-size spheres only where their size shows: in pictures and in physical contact
        self._exact_spheres = cfg.physical_contact or render_mode is not None
        self._spheres: list[int] = []  # one body per obstacle slot, parked when unused
        self._sphere_keys: list[int] = []  # their radius / RADIUS_QUANTUM
        self._shapes: dict[int, tuple[int, int]] = {}  # radius key -> (collision, visual) shape
        self.obstacle_bodies: list[int] = []
        self._radius_error: list[float] = []
        self._nearest = 0
        self._travel: list[float] = []
        self._clearance = float("inf")
        self.last_joint_rates = np.zeros(N_JOINTS)
        self.last_search = None
        self.goal = np.zeros(3)
        self._wall_clock = time.perf_counter()
        self._set_joints(np.asarray(HOME))
        self._read_state()

    def _connect(self) -> int:
        if not self._gui:
            return connect(pb.DIRECT)
        if not display_available():
            raise ToolkitError("render_mode='human' opens the PyBullet GUI, which needs a display "
                               "(DISPLAY is not set); use render_mode='rgb_array' to render headless")
        try:
            client = connect(pb.GUI)
        except (pb.error, RuntimeError) as err:  # PyBullet allows one GUI per process
            raise ToolkitError(f"could not open the PyBullet GUI ({err}); only one GUI world can "
                               "exist per process, use render_mode='rgb_array' for the others") from None
        pb.configureDebugVisualizer(pb.COV_ENABLE_GUI, 0, physicsClientId=client)
        pb.resetDebugVisualizerCamera(1.8, 50.0, -30.0, (0.3, 0.0, 0.4), physicsClientId=client)
        return client

    # -- World protocol ------------------------------------------------------------------
    def reset(self, scenario) -> None:
        c = self.client
        scenario = scenario.resolved()  # the stage defaults for a start pose or workspace not given
        self.field.reset([o.position for o in scenario.obstacles],
                         [o.velocity for o in scenario.obstacles],
                         [o.radius for o in scenario.obstacles],
                         scenario.workspace_low, scenario.workspace_high)
        radii = self.field.radii.tolist()
        reference = round(REFERENCE_RADIUS / RADIUS_QUANTUM)
        keys = [round(r / RADIUS_QUANTUM) if self._exact_spheres else reference for r in radii]
        for i, key in enumerate(keys):
            if i == len(self._spheres):
                self._spheres.append(-1)
                self._sphere_keys.append(-1)
            if self._sphere_keys[i] != key:  # PyBullet cannot resize a shape: a new body
                if self._spheres[i] >= 0:
                    pb.removeBody(self._spheres[i], physicsClientId=c)
                self._spheres[i], self._sphere_keys[i] = self._make_sphere(key, i), key
        self.obstacle_bodies = self._spheres[:len(keys)]
        # getClosestPoints measures to the body's sphere; this turns it into the scenario's radius
        self._radius_error = [r - key * RADIUS_QUANTUM for r, key in zip(radii, keys)]
        # forget the last episode's contacts: with the arm at HOME and every sphere parked nothing
        # overlaps, so one collision pass drops every cached contact (and its solver warm start)
        for i, body in enumerate(self._spheres):
            pb.resetBasePositionAndOrientation(body, self._parking(i), self._identity, physicsClientId=c)
        self._set_joints(np.asarray(HOME))
        pb.performCollisionDetection(physicsClientId=c)
        self._place_obstacles(self.field.positions)
        self._nearest = 0
        # a sphere moves at most |v| T per step (reflection keeps the speed)
        self._travel = (np.linalg.norm(self.field.velocities, axis=1) * self.control_period).tolist()
        self.last_joint_rates = np.zeros(N_JOINTS)
        self.goal = np.asarray(scenario.goal, dtype=float)
        if self._goal_marker is not None:
            pb.resetBasePositionAndOrientation(self._goal_marker, self.goal.tolist(), self._identity,
                                               physicsClientId=c)
        self._set_joints(np.asarray(scenario.start_joints, dtype=float))
        self._wall_clock = time.perf_counter()
        self._read_state()

    def _make_sphere(self, key: int, slot: int) -> int:
        """A parked static sphere body of radius ``key * RADIUS_QUANTUM`` (shapes cached by radius)."""
        c = self.client
        if key not in self._shapes:
            radius = key * RADIUS_QUANTUM
            visual = -1
            if self.render_mode is not None:
                visual = pb.createVisualShape(pb.GEOM_SPHERE, radius=radius, rgbaColor=(0.85, 0.2, 0.15, 0.8),
                                              physicsClientId=c)
            self._shapes[key] = (pb.createCollisionShape(pb.GEOM_SPHERE, radius=radius, physicsClientId=c), visual)
        collision, visual = self._shapes[key]
        body = pb.createMultiBody(0.0, collision, visual, self._parking(slot), physicsClientId=c)
        if not self.config.physical_contact:  # invisible to the solver; getClosestPoints still measures it
            pb.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=c)
        return body

    @staticmethod
    def _parking(slot: int) -> tuple[float, float, float]:
        """Where unused sphere ``slot`` waits: far below the floor, apart from the others."""
        return (0.0, 10.0 * (slot + 1), -100.0)

    def step(self, ee_velocity_command: np.ndarray, joint_rates: np.ndarray | None = None) -> None:
        c, cfg = self.client, self.config
        T = self.control_period
        if joint_rates is not None:
            rates = limit_joint_rates(joint_rates, self._q, self._low, self._high, self._rate_limits, T)
        else:
            rates = rates_within_limits(self._jacobian, np.asarray(ee_velocity_command, dtype=float), self._q,
                                        self._low, self._high, self._rate_limits, cfg.dls_damping, T)
        pb.setJointMotorControlArray(self.arm, JOINTS, pb.VELOCITY_CONTROL, targetVelocities=rates.tolist(),
                                     forces=self._forces, physicsClientId=c)
        next_p, next_v = self.field.peek(T)
        if cfg.obstacles_every_substep and self.obstacle_bodies:
            dt = T / self.substeps
            for k in range(1, self.substeps + 1):
                self._place_obstacles(self.field.peek(k * dt)[0])
                pb.stepSimulation(physicsClientId=c)
        else:
            # the spheres jump to where they are at the end of the period, where the
            # distances are measured; with <= 0.25 m/s they move <= 1.25 cm per jump
            self._place_obstacles(next_p)
            for _ in range(self.substeps):
                pb.stepSimulation(physicsClientId=c)
        # how far any arm point or the nearest sphere can have moved: bounds the new clearance
        moved = ARM_EXTENT * T * sum(map(abs, rates.tolist()))
        if self._travel:
            moved += self._travel[self._nearest]
        self.field.positions, self.field.velocities = next_p, next_v
        self.last_joint_rates = rates
        self.last_search = max(self._clearance, 0.0) + moved + 0.01
        self._read_state(self.last_search)
        if self._gui:  # show the motion at real speed
            self._wall_clock += T
            time.sleep(max(0.0, self._wall_clock - time.perf_counter()))

    @property
    def ee_position(self) -> np.ndarray:
        return self._ee.copy()

    @property
    def ee_velocity(self) -> np.ndarray:
        """Velocity of the link-6 frame origin, ``J(q) qdot`` with the Jacobian of that point."""
        if self._ee_velocity is None:
            self._ee_velocity = self._jacobian @ self._qd
        return self._ee_velocity.copy()

    @property
    def joint_positions(self) -> np.ndarray:
        return self._q.copy()

    @property
    def joint_velocities(self) -> np.ndarray:
        return self._qd.copy()

    @property
    def jacobian(self) -> np.ndarray:
        """The 3x7 linear Jacobian of the end-effector point at the current joint angles."""
        return self._jacobian.copy()

    @property
    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """The URDF limits inset by ``joint_limit_margin`` (rad): where both command paths stop a joint."""
        return self._low.copy(), self._high.copy()

    @property
    def joint_rate_limits(self) -> np.ndarray:
        return self._rate_limits.copy()

    def ee_jacobian(self) -> np.ndarray:
        """The 3x7 linear Jacobian of the end-effector point (``calculateJacobian``, read after every step)."""
        return self._jacobian.copy()

    def link_distances(self, obstacles: ObstacleState | None = None) -> LinkDistances:
        """Every link's capsule against every obstacle sphere, then every moving link against the floor.

        Link ``k`` (PyBullet's index: -1 the base, 0..6 the moving links) is
        the capsule of :func:`arl.stage2_3d.kinematics.link_capsules`, segment
        ``a_k b_k`` of radius ``rho_k`` fixed in the link's frame. Against a
        sphere ``(c, r)``, with ``p`` the point of the segment closest to ``c``:
        ``distance = |c - p| - r - rho_k``, ``normal = (p - c) / |p - c|``;
        against the floor (``obstacle = -1``, links 0..6 only, as for
        ``floor_collision``): the lower end point ``p``,
        ``distance = p_z - rho_k - FLOOR``, ``normal = +z``. In both,
        ``jacobian[:, j] = z_j x (p - o_j)`` for the joints ``j <= k`` that move
        the link (axis ``z_j`` through ``o_j``), ``(3, 7)`` per row; it equals
        ``calculateJacobian`` at ``p``. Rows: obstacle-major (8 per sphere),
        then the 7 floor rows.

        The capsules enclose the collision meshes, so each distance is at most
        PyBullet's (``getClosestPoints``; up to the 1 mm collision margin it
        adds to the meshes) and the obstacle rows' minimum at most
        :meth:`clearance`: lower by 0.8 cm in the median and at most 8 cm
        where a capsule stands off its mesh most (``tests/test_link_geometry.py``). ``obstacles`` only replaces the
        spheres: the arm is the one read after the last step, and no PyBullet
        call is made after the first call of a step.
        """
        obs = self.field if obstacles is None else obstacles
        centres = np.asarray(obs.positions, dtype=float).reshape(-1, 3)
        radii = np.asarray(obs.radii, dtype=float).reshape(-1)
        if self._posed is None:
            self._posed = self._pose_capsules()
        posed, floor = self._posed
        distance, normal, point, jac = posed.to_spheres(centres, radii)
        link, obstacle = _row_index(radii.shape[0])
        return LinkDistances(distance=np.concatenate([distance.reshape(-1), floor.distance]),
                             normal=np.concatenate([normal.reshape(-1, 3), floor.normal]),
                             point=np.concatenate([point.reshape(-1, 3), floor.point]),
                             jacobian=np.concatenate([jac.reshape(-1, 3, N_JOINTS), floor.jacobian]),
                             link=link, obstacle=obstacle)

    @property
    def obstacles(self) -> ObstacleState:
        return self.field.state()

    def steer_obstacles(self, velocities: np.ndarray) -> None:
        self.field.velocities = np.array(velocities, dtype=float).reshape(-1, 3)
        # the clearance search's bound on how far a sphere moves in a step
        self._travel = (np.linalg.norm(self.field.velocities, axis=1) * self.control_period).tolist()

    def scale_dynamics(self, mass_factors, damping_factors) -> None:
        """Scale every moving link's mass and inertia, and every joint's damping, from their nominal values.

        ``mass_factors`` and ``damping_factors`` hold one factor per joint (link ``j`` is the one joint ``j``
        moves); factors of 1 restore the URDF's masses and ``joint_damping``. A perturbation draws them
        per episode (``changeDynamics``; the velocity motors still command the rates, so heavier links
        mostly show under gravity and in how fast a rate is reached).
        """
        c = self.client
        if self._nominal_dynamics is None:
            self._nominal_dynamics = [pb.getDynamicsInfo(self.arm, j, physicsClientId=c)[:3:2] for j in JOINTS]
        for j, (mass, inertia), f, g in zip(JOINTS, self._nominal_dynamics, np.asarray(mass_factors, dtype=float).tolist(),
                                            np.asarray(damping_factors, dtype=float).tolist()):
            pb.changeDynamics(self.arm, j, mass=mass * f, localInertiaDiagonal=[x * f for x in inertia],
                              jointDamping=self.config.joint_damping * g, physicsClientId=c)

    def in_collision(self) -> bool:
        return self.touching_obstacle or self.touching_floor

    def clearance(self) -> float:
        return self._clearance

    def link_points(self) -> np.ndarray:
        """Base origin, the 7 joint positions and (last) the end effector: ``(8, 3)``."""
        return np.array([(0.0, 0.0, 0.0)] + [s[4] for s in self._link_states()])

    def _link_states(self) -> tuple:
        """``getLinkStates`` of the 7 links, fetched once per step, when first asked for (link points,
        link distances)."""
        if self._states is None:
            self._states = pb.getLinkStates(self.arm, JOINTS, computeForwardKinematics=True,
                                            physicsClientId=self.client)
        return self._states

    def render(self) -> np.ndarray | None:
        """An RGB image from a fixed camera (TinyRenderer, headless); None in the GUI, which shows itself."""
        if self._gui:
            return None
        width, height = self.config.image_size
        view = pb.computeViewMatrixFromYawPitchRoll((0.3, 0.0, 0.45), 2.0, 50.0, -25.0, 0.0, 2,
                                                    physicsClientId=self.client)
        projection = pb.computeProjectionMatrixFOV(50.0, width / height, 0.05, 10.0,
                                                   physicsClientId=self.client)
        _, _, rgba, _, _ = pb.getCameraImage(width, height, view, projection, renderer=pb.ER_TINY_RENDERER,
                                             physicsClientId=self.client)
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()

    def close(self) -> None:
        if not getattr(self, "_closed", True):
            self._closed = True
            pb.disconnect(physicsClientId=self.client)

    def __del__(self):  # a forgotten world should not keep its physics client alive
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be gone
            pass

    # -- internals -----------------------------------------------------------------------
    def _set_joints(self, q: np.ndarray) -> None:
        c = self.client
        for j, angle in enumerate(q.tolist()):
            pb.resetJointState(self.arm, j, angle, 0.0, physicsClientId=c)
        # hold still until the first command (PyBullet's default motors would too, at another force)
        pb.setJointMotorControlArray(self.arm, JOINTS, pb.VELOCITY_CONTROL, targetVelocities=self._zeros,
                                     forces=self._forces, physicsClientId=c)

    def _pose_capsules(self) -> tuple[PosedCapsules, LinkDistances]:
        """The link capsules at the current joints, and the floor rows (which depend on nothing else)."""
        if self._capsules is None:
            local_a, local_b, radii = link_capsules()
            # per moving link, the columns (a, b, joint axis) in its frame: one product rotates all three
            self._capsules = (local_a[0], local_b[0], radii,
                              np.stack([local_a[1:], local_b[1:], self._joint_axes], axis=-1))
        base_a, base_b, radii, local = self._capsules
        states = self._link_states()
        origins = np.array([s[4] for s in states])  # (7, 3): joint j lies at link j's frame origin
        rot = np.array([pb.getMatrixFromQuaternion(s[5]) for s in states]).reshape(-1, 3, 3)
        world = rot @ local                         # (7, 3, 3): columns a, b, axis in the world frame
        # the base frame is the world frame (load_arm fixes it at the origin, unrotated)
        seg_a = np.vstack([base_a, origins + world[:, :, 0]])
        seg_b = np.vstack([base_b, origins + world[:, :, 1]])
        jac = revolute_point_jacobians(np.vstack([seg_a, seg_b]), _N_MOVING_ENDS, origins, world[:, :, 2])
        jac_a, jac_b = jac[:N_JOINTS + 1], jac[N_JOINTS + 1:]
        posed = PosedCapsules(seg_a, seg_b, radii, jac_a, jac_b)
        # floor: the lower end point of each moving link's segment is its point nearest the plane
        lower_a = seg_a[1:, 2] <= seg_b[1:, 2]
        point = np.where(lower_a[:, None], seg_a[1:], seg_b[1:])
        floor = LinkDistances(distance=point[:, 2] - radii[1:] - FLOOR, normal=_UP, point=point,
                              jacobian=np.where(lower_a[:, None, None], jac_a[1:], jac_b[1:]),
                              link=_FLOOR_ROWS[0], obstacle=_FLOOR_ROWS[1])
        return posed, floor

    def _place_obstacles(self, positions: np.ndarray) -> None:
        c, orn = self.client, self._identity
        for body, p in zip(self.obstacle_bodies, positions.tolist()):
            pb.resetBasePositionAndOrientation(body, p, orn, physicsClientId=c)

    def _read_state(self, search: float | None = None) -> None:
        """Read everything the env and the next command need, once per step."""
        c, arm = self.client, self.arm
        states = pb.getJointStates(arm, JOINTS, physicsClientId=c)
        q = [s[0] for s in states]
        self._q = np.array(q)
        self._qd = np.array([s[1] for s in states])
        self._ee = np.array(pb.getLinkState(arm, EE_LINK, computeForwardKinematics=True, physicsClientId=c)[4])
        linear, _ = pb.calculateJacobian(arm, EE_LINK, self.jacobian_point, q, self._zeros, self._zeros,
                                         physicsClientId=c)
        self._jacobian = np.array(linear)
        self._ee_velocity = None  # J qdot, when first asked for
        self._states = None  # every link's state, when first asked for
        self._posed = None
        self._clearance = self._measure_clearance(search)
        self.touching_obstacle = self._clearance <= 0.0
        self.touching_floor = False
        if self.config.floor_collision:
            for point in pb.getContactPoints(arm, self.plane, physicsClientId=c):
                if point[8] <= 0.0 and (point[3] if point[1] == arm else point[4]) >= 0:
                    self.touching_floor = True
                    break

    def _measure_clearance(self, search: float | None) -> float:
        """Exact minimum arm-obstacle distance from ``getClosestPoints``, searching no farther than needed.

        A query with a search distance ``h`` only works on the links within
        ``h`` of the sphere and returns the exact closest distance if it is
        ``<= h`` (nothing otherwise); a far search touches every link and costs
        about 4x more. So the obstacle nearest last step is queried first
        within ``search`` (last clearance plus how far arm and sphere can have
        moved), again over the whole ``clearance_horizon`` if that finds
        nothing, and each other obstacle only within the best distance so far:
        the result is the exact minimum either way, the guess only sets the cost.
        """
        ids = self.obstacle_bodies
        if not ids:
            return float("inf")
        c, arm = self.client, self.arm
        horizon = self.config.clearance_horizon
        first = self._nearest if self._nearest < len(ids) else 0
        best, nearest = horizon, first
        for k, i in enumerate([first] + [i for i in range(len(ids)) if i != first]):
            error = self._radius_error[i]  # distances to the pooled sphere -> to the scenario's sphere
            reach = min(search, horizon) if (k == 0 and search is not None) else best
            points = pb.getClosestPoints(arm, ids[i], reach + error, physicsClientId=c)
            if not points and k == 0 and reach < horizon:
                points = pb.getClosestPoints(arm, ids[i], horizon + error, physicsClientId=c)
            for point in points:
                if point[8] - error < best:
                    best, nearest = point[8] - error, i
        self._nearest = nearest
        return best


#: capsule k (PyBullet link k - 1) is moved by the joints before it: none for the base, k for link k - 1;
#: twice, for the segments' a and b ends
_N_MOVING_ENDS = np.tile(np.arange(N_JOINTS + 1), 2)
#: the floor rows' normal (+z), link (0..6) and obstacle (-1) columns; read-only, concatenated into each answer
_UP = np.tile((0.0, 0.0, 1.0), (N_JOINTS, 1))
_FLOOR_ROWS = (np.arange(N_JOINTS), np.full(N_JOINTS, -1))
for _array in (_N_MOVING_ENDS, _UP, *_FLOOR_ROWS):
    _array.flags.writeable = False


@functools.lru_cache(maxsize=16)
def _row_index(n_obstacles: int) -> tuple[np.ndarray, np.ndarray]:
    """``link`` and ``obstacle`` of the rows of :meth:`KukaWorld.link_distances` (read-only: shared)."""
    link = np.concatenate([np.tile(np.arange(-1, N_JOINTS), n_obstacles), np.arange(N_JOINTS)])
    obstacle = np.concatenate([np.repeat(np.arange(n_obstacles), N_JOINTS + 1), np.full(N_JOINTS, -1)])
    link.flags.writeable = obstacle.flags.writeable = False
    return link, obstacle

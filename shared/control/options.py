"""Macro-actions (options) and their executor (paper sections III-A, III-B, IV-C).

Background
----------
In the SMDP formulation the agent does not pick a velocity every control step:
it picks a macro-action, its parameter and a duration ``d``; a low-level
controller then runs for up to ``d`` primitive steps, and the agent sees one
transition with the discounted reward of eq. (6).

The macro-actions (``param`` is in [-1, 1]^dim; 0 is the default used in
the discrete mode). The paper names the first two; the third is ours
(``OptionsConfig.configuration_option``, off in the ``paper`` preset):

======  ================  ===========================================================
index   name              waypoint the low level steers the end effector to
======  ================  ===========================================================
0       Move to Waypoint  ``goal + c * |goal - ee| * clip1(param)``
                          (``c = waypoint_contraction``): a point within ``c``
                          times the goal distance of the goal, parameter 0 the
                          goal itself; fixed when the option starts; the option
                          ends when the EE is within ``waypoint_reached`` of it
1       Avoid Obstacle    a point on the circle/sphere of radius ``r + avoid_margin``
                          around the obstacle nearest to the end effector, in the
                          direction ``unit(t + param)``, where ``t`` is the unit
                          tangent at the EE's bearing pointing toward the goal's
                          side; recomputed every step as obstacle and EE move (so
                          the EE orbits the obstacle toward the goal). Without
                          obstacles it steers to the goal.
2       Move to           a *joint-space* target: the inverse-kinematics solution of
        Configuration     the goal on the side the parameter picks (sign of param[1]:
                          which way the elbow bends; sign of param[0]: which way the
                          base turns, the long way round included, where joint 1 turns
                          freely); fixed when the option starts; it runs to its
                          own termination, whatever ``d``: when the joints are
                          within ``configuration_reached`` of the target, when
                          they stop getting closer to it
                          (``configuration_patience``), or after
                          ``configuration_time_share`` of the steps left
======  ================  ===========================================================

Why a configuration option: a wall of static obstacles across the straight
path is a local minimum for every reactive controller, and an end-effector
waypoint does not choose how the links wrap around it. Measured on the 2D
tuning suite (``suites/tune_2d.json``), the whole-arm MPC alone reaches the
goal in 0 of 10 wall scenes and 4 of 10 blocker scenes; one Move to
Configuration (one of its four sign choices) followed by the same MPC toward
the goal reaches it in 10 of 10 of each (``python -m arl.bench.bench_options
--configuration``). Choosing the side from what the arm observes is the
learned high level's job.

Key equation
------------
    R(s, a, d, s') = sum_{i=0}^{d-1} gamma^i r(s_i, a)                      (6)

Rolling-horizon re-evaluation: an option ends before its ``d`` steps on
success, collision (any episode termination), truncation, or when the arm's
clearance drops below ``safety_radius`` having been at least ``safety_radius``
when the option started (an obstacle *entered* the safety radius; an option
started inside it is not stopped for that, or the agent could never act there
for more than one step), unless the step was the MPC's (the hybrid), which
keeps its own margin to every link. The transition records the duration actually run.

Stall recovery (ours; evaluation and use only, off unless ``OptionsConfig.recovery.sides``
names detours or ``recovery.reconfigure`` is set): when the learned high level's decisions
have not brought the end effector ``recovery.progress`` closer to the goal over
``recovery.window`` steps, the next decisions are scripted instead (:class:`StallRecovery`):

* with ``reconfigure``, once an episode, if a joint is within ``LIMIT_TOLERANCE`` of
  its limit: Move to Configuration with parameter 0 (the goal's IK solution on the
  current elbow side, the base turned toward the goal; :func:`configuration_target`).
  An arm that has swung its base to the end of its range, or folded its elbow shut,
  cannot reach a goal beyond that limit by small motions, and the MPC tracking the
  goal stops there. Obstacles moving or not: Move to Configuration's MPC keeps every
  link clear;
* else, with ``clear_configuration``, once an episode, where no obstacle moves: Move to Configuration
  to the goal's IK solution nearest the current joints whose every link keeps the MPC's margin from every
  obstacle (:func:`clear_configuration`). An arm stalled a few centimetres short of a goal behind a bowl of
  obstacles is held there by one of its links, not by its end effector, and no waypoint near the goal
  changes which way the links wrap round the bowl;
* else, where no obstacle moves, a detour: Move to Waypoint beside the goal on the first
  side of ``sides`` not yet tried (:func:`detour_parameter`), decided again until it
  reaches its waypoint or for ``recovery.decisions`` decisions. A bowl of static
  obstacles in front of the goal (the 3D shield) holds the whole-arm MPC at its bottom
  whatever waypoint near the goal it is given; the learned policy rarely picks a point
  past the rim from there;

then the learned high level again. Training never sees these decisions: every
transition PPO learns from is the policy's own.

The low level is pluggable: ``OptionsConfig.low_level(env_unwrapped,
option_index, waypoint, gain) -> action`` or ``-> (action, layer_name)``; the default
is proportional EE-velocity control toward the waypoint (layer ``"option"``).
The MPC layer and the hybrid switching rule plug in here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import gymnasium as gym
import numpy as np
from arl.shared.config import Section, require
from arl.shared.control.config import MPCConfig
from arl.shared.task.reward import smdp_return
from arl.shared.world.kinematics import (
    DEFAULT_GAIN,
    ik_starts,
    inverse_kinematics,
    proportional_command,
)
from gymnasium import spaces

OPTION_NAMES = ("move_to_waypoint", "avoid_obstacle", "move_to_configuration")
MOVE_TO_WAYPOINT, AVOID_OBSTACLE, MOVE_TO_CONFIGURATION = 0, 1, 2


#: the detours' sides (:func:`detour_parameter`); a planar arm has the first two
DETOUR_SIDES = ("left", "right", "over", "under")
PLANAR_SIDES = DETOUR_SIDES[:2]
#: a detour's Move to Waypoint is decided again at most this many times (demonstrations, stall recovery)
DETOUR_DECISIONS = 6
#: an obstacle sensed slower than this (m/s), beyond ``MOVING_SIGMAS`` standard deviations of its velocity
#: estimate (the hybrid's margin uses as many), counts as standing still for the stall recovery
MOVING_SPEED = 0.02
MOVING_SIGMAS = 2.0
#: a joint this close (rad, or m for a prismatic one) to a limit counts as at it for the stall recovery
LIMIT_TOLERANCE = 0.02


@dataclass
class RecoveryConfig(Section):
    """The stall recovery of the evaluated high level (:class:`StallRecovery`); no sides and no
    ``reconfigure``: off."""

    sides: tuple[str, ...] = ()
    """Detours tried in this order, each at most once an episode, when the end effector stalls: names from
    ``left``, ``right`` and (3D) ``over``, ``under``; empty: no recovery."""
    window: int = 25
    """Steps over which the goal distance must shrink by ``progress`` before the arm counts as stalled."""
    progress: float = 0.02
    """Shrinkage of the goal distance (m) that counts as progress."""
    decisions: int = DETOUR_DECISIONS
    """A detour's Move to Waypoint is decided again at most this many times before the policy decides again."""
    while_moving: bool = False
    """Also start a detour while an obstacle moves (sensed speed above ``MOVING_SPEED``); False: a stall
    among moving obstacles is the arm waiting for one to pass, and the policy keeps deciding."""
    reconfigure: bool = False
    """Before any detour, once an episode, a stall with a joint within ``LIMIT_TOLERANCE`` of its limit is
    met by Move to Configuration with parameter 0 (the goal's IK solution on the current elbow side),
    whether obstacles move or not."""
    clear_configuration: bool = False
    """After that and before any detour, once an episode, a stall where no obstacle moves is met by Move to
    Configuration to the goal's IK solution nearest the current joints that keeps every link the MPC's
    obstacle margin clear of every obstacle (:func:`clear_configuration`); where there is none, the detours."""

    def __post_init__(self):
        require(not isinstance(self.sides, str) and all(s in DETOUR_SIDES for s in self.sides)
                and len(set(self.sides)) == len(self.sides), "sides",
                f"must be a list of distinct names from {', '.join(DETOUR_SIDES)}, got {self.sides!r}")
        self.sides = tuple(self.sides)
        for name in ("window", "decisions"):
            value = getattr(self, name)
            require(isinstance(value, int) and not isinstance(value, bool) and value >= 1, name,
                    f"must be a whole number >= 1, got {value!r}")
        require(isinstance(self.progress, (int, float)) and np.isfinite(self.progress) and self.progress >= 0,
                "progress", f"must be a number >= 0 (m), got {self.progress!r}")
        for name in ("while_moving", "reconfigure", "clear_configuration"):
            require(isinstance(getattr(self, name), bool), name, f"must be true or false, got {getattr(self, name)!r}")


@dataclass
class OptionsConfig(Section):
    """Macro-action settings of the SMDP agent."""

    mode: str = "continuous"
    """"continuous": the agent picks option, parameter and duration; "discrete": option and duration."""
    max_duration: int = 8
    """Largest duration d the agent may choose; d is in 1..max_duration, in units of ``duration_unit`` steps."""
    duration_unit: int = 1
    """Primitive steps per unit of the chosen duration: a macro-action runs up to ``d * duration_unit`` steps
    (it may end sooner by its termination condition). Longer units mean fewer decisions per episode, so
    a young, noisy policy changes its mind less often."""
    gamma: float = 0.99
    """Discount of eq. (6); training sets it to the PPO gamma."""
    waypoint_contraction: float = 0.8
    """Move to Waypoint's offset from the goal is at most this fraction of the goal distance (parameter
    clipped to the unit ball), so every reached waypoint is closer to the goal than the EE was: a
    deterministic policy cannot park its waypoint short of the goal."""
    waypoint_reached: float = 0.02
    """Move to Waypoint ends when the EE is this close (m) to its waypoint (the option's termination
    condition beta); 0 runs it for its whole duration."""
    avoid_margin: float = 0.12
    """Avoid Obstacle's detour radius beyond the obstacle's radius (m)."""
    safety_radius: float = 0.05
    """Clearance (m) whose crossing ends an option early (rolling-horizon re-evaluation)."""
    configuration_option: bool = True
    """Offer the third macro-action, Move to Configuration (ours; the paper has the first two)."""
    configuration_reached: float = 0.1
    """Move to Configuration ends when the joints are this close (rad, L2 norm) to its target."""
    configuration_rate: float = 0.8
    """Largest joint-rate norm (rad/s) of a configuration move: 1 rad/s of the base joint moves the 2D
    arm's tip at 1.2 m/s, more than twice the end-effector speed limit, so it is capped."""
    configuration_patience: int = 20
    """Move to Configuration also ends when its joint distance to the target has not shrunk by 0.05 rad
    over this many steps (blocked: the arm hands back to the high level instead of running the clock out)."""
    configuration_time_share: float = 0.5
    """... and runs at most this share of the episode's steps left when it starts, leaving the rest for
    the reach."""
    configuration_initiation: bool = False
    """Move to Configuration starts only where it can arrive within its time share: the joints' distance to
    the target at ``configuration_rate`` must fit in ``configuration_time_share`` of the time left (the
    option's initiation set); elsewhere the decision runs Move to Waypoint with parameter 0, the goal itself
    (under the hybrid: the MPC alone)."""
    configuration_sweep: float | None = None
    """Move to Configuration also starts only where its move keeps clear of the moving obstacles from the
    MPC's horizon (``SWEEP_FROM``) to this many seconds ahead: the straight joint-space path at
    ``configuration_rate``, held at the target once there, against every moving obstacle predicted at
    constant velocity (:func:`configuration_path_clear`); elsewhere the decision runs Move to Waypoint with
    parameter 0. None: no check."""
    default_bias: float = 1.0
    """Logit of Move to Waypoint over the other options in the untrained selector; with the parameter
    heads' zero initial weights the untrained policy's decision is Move to Waypoint with parameter 0, the
    goal itself (under the hybrid's MPC: the MPC alone). 0: a uniform selector."""
    gain: float = DEFAULT_GAIN
    """Proportional gain (1/s) of every P-controller steering to a waypoint (the default low level and
    the hybrid's option layer): v = gain * (waypoint - ee), capped."""
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    """What the evaluated high level does when the arm stalls (:class:`StallRecovery`); off by default."""
    low_level: Callable[..., Any] | None = field(default=None, repr=False, compare=False,
                                                 metadata={"save": False})
    """Optional low level ``(env_unwrapped, option, waypoint, gain) -> action | (action, layer)``; not saved."""

    def __post_init__(self):
        require(self.max_duration >= 1, "max_duration", f"must be at least 1, got {self.max_duration}")
        require(self.duration_unit >= 1, "duration_unit", f"must be at least 1 step, got {self.duration_unit}")
        require(self.configuration_patience >= 1, "configuration_patience",
                f"must be at least 1, got {self.configuration_patience}")
        require(0.0 < self.configuration_time_share <= 1.0, "configuration_time_share",
                f"must be in (0, 1], got {self.configuration_time_share}")
        require(np.isfinite(self.default_bias), "default_bias", f"must be a number, got {self.default_bias}")
        require(self.configuration_sweep is None or (np.isfinite(self.configuration_sweep)
                                                      and self.configuration_sweep >= 0),
                "configuration_sweep", f"must be a number >= 0 (seconds) or null, got {self.configuration_sweep}")
        for name in ("configuration_reached", "configuration_rate"):
            value = getattr(self, name)
            require(np.isfinite(value) and value > 0, name, f"must be a number > 0, got {value}")
        if isinstance(self.recovery, dict):
            self.recovery = RecoveryConfig(**self.recovery)
        for name in ("reconfigure", "clear_configuration"):
            require(self.configuration_option or not getattr(self.recovery, name), f"recovery.{name}",
                    "needs Move to Configuration (configuration_option = true)")

    @property
    def num_options(self) -> int:
        return len(OPTION_NAMES) if self.configuration_option else len(OPTION_NAMES) - 1


@dataclass(frozen=True)
class JointTarget:
    """Move to Configuration's target, handed to the low level instead of an end-effector waypoint."""

    joints: np.ndarray
    """target joint positions (rad)"""
    rate: float
    """largest joint-rate norm (rad/s) of the move"""


# -- waypoints of the two macro-actions ---------------------------------------------------
def unit(v: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > eps else np.zeros_like(v)


def _perpendicular(e: np.ndarray) -> np.ndarray:
    """Some unit vector perpendicular to unit vector ``e`` (2D: rotated +90 degrees)."""
    if e.shape[0] == 2:
        return np.array([-e[1], e[0]])
    axis = np.eye(e.shape[0])[int(np.argmin(np.abs(e)))]
    return unit(np.cross(e, axis))


def move_to_waypoint_target(ee: np.ndarray, goal: np.ndarray, param: np.ndarray, cfg: OptionsConfig):
    """Move to Waypoint's target: ``goal + c |goal - ee| u``, ``u`` the parameter clipped to the unit ball.

    With ``c = waypoint_contraction`` the waypoint lies inside the ball of radius
    ``c |goal - ee|`` around the goal, so reaching it shrinks the goal distance
    by at least the factor c, and parameter 0 (the untrained policy's mean) is
    the goal itself.
    """
    param = np.asarray(param, dtype=float)
    norm = float(np.linalg.norm(param))
    u = param / norm if norm > 1.0 else param
    return goal + cfg.waypoint_contraction * float(np.linalg.norm(goal - ee)) * u


def detour_parameter(ee: np.ndarray, goal: np.ndarray, side: str) -> np.ndarray:
    """Move to Waypoint's unit parameter for a detour on ``side`` of the line from ``ee`` to the goal.

    With ``u = unit(goal - ee)``: "over" is world up (z) made perpendicular to ``u`` (the x axis where
    ``u`` is vertical), "under" its opposite, "left" ``over x u`` and "right" its opposite; in 2D "left"
    is ``u`` turned by +90 degrees. The waypoint, ``goal + c |goal - ee| param``, then lies beside the goal
    at ``c`` times its distance (:func:`move_to_waypoint_target`).
    """
    u = unit(np.asarray(goal, dtype=float) - np.asarray(ee, dtype=float))
    if u.shape[0] == 2:
        if side not in PLANAR_SIDES:
            raise ValueError(f"a planar arm has no detour {side!r}: only {' and '.join(PLANAR_SIDES)}")
        left = np.array([-u[1], u[0]])
        return left if side == "left" else -left
    up = np.array([0.0, 0.0, 1.0])
    over = unit(up - (up @ u) * u)
    if not over.any():
        over = np.array([1.0, 0.0, 0.0])
    left = np.cross(over, u)
    return {"over": over, "under": -over, "left": left, "right": -left}[side]


def nearest_obstacle(ee: np.ndarray, positions: np.ndarray, radii: np.ndarray) -> int | None:
    """Index of the obstacle whose surface is nearest to the end effector (None if there is none)."""
    if radii.shape[0] == 0:
        return None
    return int(np.argmin(np.linalg.norm(positions - ee, axis=1) - radii))


def avoid_obstacle_target(ee: np.ndarray, goal: np.ndarray, centre: np.ndarray, radius: float,
                          param: np.ndarray, cfg: OptionsConfig) -> np.ndarray:
    """Avoid Obstacle: a point at ``radius + avoid_margin`` from the obstacle centre.

    Direction ``unit(t + param)``: ``t`` is the unit tangent at the EE's bearing
    ``e = unit(ee - centre)`` that points toward the goal, i.e. the part of
    ``goal - centre`` perpendicular to ``e``.
    """
    e = unit(ee - centre)
    if not e.any():
        e = unit(goal - centre)
    to_goal = goal - centre
    t = unit(to_goal - (to_goal @ e) * e)
    if not t.any():
        t = _perpendicular(e)
    u = unit(t + np.asarray(param))
    if not u.any():
        u = e
    return centre + (radius + cfg.avoid_margin) * u


#: joint-space progress (rad, L2) that counts as Move to Configuration getting closer to its target
STALL_PROGRESS = 0.05
#: a base turn shorter than this (rad) is always taken the short way: near its target the sign of the
#: remaining turn flips, and the long way would then be a whole extra turn
SHORT_TURN = 0.3


#: the further seeds' shoulder (joint index 1) angles, rad, pitched toward the goal; negated where the base is
#: turned half a turn from it (:func:`nearest_solution`)
FALLBACK_SHOULDER = (0.5, -0.5, 0.0, 1.0, -1.0)


def nearest_solution(link_points, goal: np.ndarray, current: np.ndarray, low: np.ndarray, high: np.ndarray,
                     bearing: float, elbow: int) -> np.ndarray | None:
    """The IK solution of ``goal`` nearest ``current`` (L2 in joint space) among further seeds, or None.

    The seeds: the base at ``bearing`` or half a turn either way from it, the shoulder at each of
    ``FALLBACK_SHOULDER`` (negated for the turned base: leaning back over it), the elbow bent 1.5 rad
    either way, the other joints 0. Where the base's range is limited, an arm that starts leaning back
    over its base near a base limit has its goal's solution on the other side of the shoulder, which
    damped least squares from the current shoulder angle does not find."""
    best, best_distance = None, np.inf
    for turn in (0.0, -np.pi, np.pi):
        for shoulder in FALLBACK_SHOULDER:
            for side in (1.0, -1.0):
                seed = np.zeros_like(current)
                seed[0] = bearing + turn
                seed[1] = -shoulder if turn else shoulder
                seed[elbow] = side * 1.5
                q = inverse_kinematics(link_points, goal, np.clip(seed, low, high), low, high)
                if q is not None and np.linalg.norm(q - current) < best_distance:
                    best, best_distance = q, float(np.linalg.norm(q - current))
    return best


def configuration_target(env, param: np.ndarray) -> np.ndarray:
    """Move to Configuration's joint target: an IK solution of the goal on the side ``param`` picks.

    Damped least squares (:func:`arl.shared.world.kinematics.inverse_kinematics`)
    from a seed that fixes the side: joint 1 pointing at the goal's bearing,
    the elbow joint (``StageSpec.elbow_joint``) bent by 1.5 rad with the sign
    of ``param[1]`` (0: the current side), the joints past it straight.
    Where joint 1 turns freely (2D) the sign of ``param[0]`` picks which way
    it turns to the solution (0: the short way); where it is limited (3D),
    ``param[0]`` turns the seed's bearing by up to 45 degrees, and where
    that seed finds no solution, the solution nearest the current joints from
    further seeds (:func:`nearest_solution`). ``param[2]`` (3D) is not used.
    If no solution is found, the current joints (the option then ends at once).
    """
    world, stage = env.world, env.stage
    param = np.asarray(param, dtype=float)
    current = np.asarray(world.joint_positions, dtype=float)
    low, high = (np.asarray(x, dtype=float) for x in world.joint_limits)
    base = np.asarray(stage.base, dtype=float)
    goal = np.asarray(env.goal, dtype=float)
    free_base = not (np.isfinite(low[0]) or np.isfinite(high[0]))
    seed = current.copy()
    bearing = float(np.arctan2(goal[1] - base[1], goal[0] - base[0]))
    seed[0] = bearing + (0.0 if free_base else param[0] * np.pi / 4)
    elbow = stage.elbow_joint
    side = np.sign(param[1]) if param[1] != 0 else (np.sign(current[elbow]) or 1.0)
    seed[elbow] = side * 1.5
    seed[elbow + 1:] = 0.0
    q = inverse_kinematics(stage.link_points, goal, np.clip(seed, low, high), low, high)
    if q is None and not free_base:
        q = nearest_solution(stage.link_points, goal, current, low, high, bearing, elbow)
    if q is None:
        return current
    q = q.copy()
    if free_base:
        turn = (q[0] - current[0] + np.pi) % (2 * np.pi) - np.pi
        if abs(turn) > SHORT_TURN and param[0] != 0 and np.sign(turn) != np.sign(param[0]):
            turn -= 2 * np.pi * np.sign(turn)      # the long way round the base
        q[0] = current[0] + turn
    return q


def configuration_seconds(env, joints: np.ndarray, rate: float) -> float:
    """The least time (s) a move of the joints to ``joints`` takes: their distance at ``rate`` (rad/s, L2).

    That norm is the cap a configuration move obeys, under P-control and under the MPC alike; its joint
    rates are not held to the end-effector speed limit, so the end effector's path is no bound on its time."""
    start = np.asarray(env.world.joint_positions, dtype=float)
    return float(np.linalg.norm(np.asarray(joints, dtype=float) - start)) / rate


#: a configuration move's path is checked at this spacing (s) along its prediction ...
SWEEP_STEP = 0.1
#: ... from this many seconds ahead: the default MPC's horizon (``MPCConfig.horizon`` steps of ``dt``, 0.5 s),
#: within which the MPC that executes the move plans around what is coming
SWEEP_FROM = MPCConfig.horizon * MPCConfig.dt


def configuration_path_clear(env, joints: np.ndarray, rate: float, ahead: float) -> bool:
    """Whether the move to ``joints`` keeps every link clear of every moving obstacle, as predicted now,
    from ``SWEEP_FROM`` to ``ahead`` seconds from now.

    The prediction: the joints along the straight line to ``joints`` at ``rate`` (rad/s, L2), held there
    once they arrive; each moving obstacle at constant velocity, ``o + t v``. The arm is the planner's
    capsules (:func:`arl.shared.control.planner.arm_geometry`), checked every ``SWEEP_STEP`` seconds.
    Static obstacles are not checked, nor the first ``SWEEP_FROM`` seconds: the MPC that executes the move
    bends it around what its horizon sees. Beyond its horizon it does not see a moving obstacle coming, and
    a link near the base cannot get out of its way fast.
    """
    from arl.shared.control.planner import arm_geometry

    obstacles = env.world.obstacles
    moving = np.linalg.norm(obstacles.velocities, axis=1) > 0.0
    if not moving.any():
        return True
    start = np.asarray(env.world.joint_positions, dtype=float)
    joints = np.asarray(joints, dtype=float)
    seconds = configuration_seconds(env, joints, rate)
    geometry = arm_geometry(env.stage)
    positions, velocities = obstacles.positions[moving], obstacles.velocities[moving]
    radii = obstacles.radii[moving].tolist()
    for t in np.arange(SWEEP_FROM, ahead + 1e-9, SWEEP_STEP):
        q = start + (joints - start) * (min(t / seconds, 1.0) if seconds > 0 else 1.0)
        if geometry.clearance(q, (positions + t * velocities).tolist(), radii) <= 0.0:
            return False
    return True


def proportional_low_level(env, option: int, waypoint, gain: float) -> np.ndarray:
    """``v = gain * (waypoint - ee)`` with its norm capped at the speed limit, as a normalised action.

    For a :class:`JointTarget` the same in joint space, ``qdot = gain * (q_target - q)`` capped at the
    target's rate, driven through ``env.command_joint_rates``.
    """
    if isinstance(waypoint, JointTarget):
        world = env.world
        qdot = proportional_command(waypoint.joints, world.joint_positions, gain, waypoint.rate)
        env.command_joint_rates(qdot)
        return env.action_from_command(world.ee_jacobian() @ qdot)
    command = proportional_command(waypoint, env.world.ee_position, gain, env.config.speed_limit)
    return env.action_from_command(command)


# -- the executor shared by the wrapper and the evaluation controller ------------------------
class OptionExecutor:
    """Runs one macro-action primitive step by primitive step.

    Use::

        executor.begin(env_unwrapped, decision)       # decision = [o, (param...), d]
        while True:
            action = executor.action(env_unwrapped)   # one primitive step's normalised action
            ... env.step(action) ...
            if executor.advance(info, terminated, truncated):
                break                                 # executor.ended_by says why
    """

    def __init__(self, config: OptionsConfig, dim: int):
        self.config = config
        self.dim = dim
        self.option = 0
        self.param = np.zeros(dim)
        self.duration = 1
        self.steps = 0
        self.waypoint = np.zeros(dim)
        self.joint_target: JointTarget | None = None
        self.obstacle: int | None = None
        self.started_inside = False
        self.layer = "option"
        self.ended_by = ""
        self.env = None
        self.substituted = 0           # Move to Configuration decisions outside its initiation set
        self._best_distance = np.inf   # Move to Configuration: the closest the joints came to the target ...
        self._best_at = 0              # ... and at which step

    @property
    def param_dim(self) -> int:
        return self.dim if self.config.mode == "continuous" else 0

    def action_space(self) -> spaces.Box:
        """Box ``[o, param_1..param_P, d]`` (continuous) or ``[o, d]`` (discrete); o and d are rounded."""
        cfg = self.config
        low = [0.0] + [-1.0] * self.param_dim + [1.0]
        high = [cfg.num_options - 1.0] + [1.0] * self.param_dim + [float(cfg.max_duration)]
        return spaces.Box(np.array(low, np.float32), np.array(high, np.float32), dtype=np.float32)

    def decode(self, decision) -> tuple[int, np.ndarray, int]:
        """``decision`` vector -> (option index, parameter, duration), rounded and clipped."""
        decision = np.asarray(decision, dtype=float).ravel()
        if decision.shape != self.action_space().shape or not np.all(np.isfinite(decision)):
            raise ValueError(f"a decision is {self.action_space().shape[0]} finite numbers [o, param..., d], "
                             f"got {decision.tolist()}")
        option = int(np.clip(np.rint(decision[0]), 0, self.config.num_options - 1))
        duration = int(np.clip(np.rint(decision[-1]), 1, self.config.max_duration))
        if self.config.mode == "continuous":
            param = np.clip(decision[1:1 + self.dim], -1.0, 1.0)
        else:
            param = np.zeros(self.dim)
        return option, param, duration

    def begin(self, env, decision, joints: np.ndarray | None = None) -> None:
        """Start the macro-action ``decision`` in the (unwrapped) env; ``joints``: Move to Configuration's
        target instead of :func:`configuration_target` (the stall recovery's clear configuration)."""
        self.option, self.param, self.duration = self.decode(decision)
        self.duration *= self.config.duration_unit
        self.env = env
        self.steps = 0
        self.ended_by = ""
        world = env.world
        self.started_inside = world.clearance() < self.config.safety_radius
        obstacles = world.obstacles
        self.obstacle = nearest_obstacle(world.ee_position, obstacles.positions, obstacles.radii)
        self.joint_target = None
        cfg = self.config
        steps_left = max(env.max_steps - env.steps, 1)
        if self.option == MOVE_TO_CONFIGURATION:
            joints = configuration_target(env, self.param) if joints is None else np.asarray(joints, dtype=float)
            budget = cfg.configuration_time_share * steps_left * env.stage.control_period
            late = cfg.configuration_initiation and configuration_seconds(env, joints, cfg.configuration_rate) > budget
            if late or (cfg.configuration_sweep is not None and not configuration_path_clear(
                    env, joints, cfg.configuration_rate, cfg.configuration_sweep)):
                # outside the option's initiation set: the default decision, the goal itself
                self.option, self.param = MOVE_TO_WAYPOINT, np.zeros_like(self.param)
                self.substituted += 1
        if self.option == MOVE_TO_CONFIGURATION:
            self.joint_target = JointTarget(joints, cfg.configuration_rate)
            # its own termination decides, not d: a change of configuration cut short leaves the arm between
            # two sides, and the high level would have to choose the same side again to finish it
            self.duration = max(1, int(cfg.configuration_time_share * steps_left))
            self.waypoint = np.asarray(env.goal, dtype=float).copy()   # where the configuration puts the EE
            self._best_distance, self._best_at = self._configuration_distance(), 0
        else:
            self.waypoint = self._waypoint(env)

    def _waypoint(self, env) -> np.ndarray:
        ee, goal = env.world.ee_position, np.asarray(env.goal, dtype=float)
        if self.option == MOVE_TO_WAYPOINT or self.obstacle is None:
            return move_to_waypoint_target(ee, goal, self.param if self.option == MOVE_TO_WAYPOINT
                                           else np.zeros(self.dim), self.config)
        obstacles = env.world.obstacles
        return avoid_obstacle_target(ee, goal, obstacles.positions[self.obstacle],
                                     float(obstacles.radii[self.obstacle]), self.param, self.config)

    def action(self, env) -> np.ndarray:
        """The low level's normalised action for the next primitive step (sets ``self.layer``)."""
        if self.option == AVOID_OBSTACLE and self.obstacle is not None and self.steps > 0:
            self.waypoint = self._waypoint(env)  # the obstacle moved: keep orbiting it
        target = self.joint_target if self.joint_target is not None else self.waypoint
        if self.config.low_level is None:
            self.layer = "option"
            return proportional_low_level(env, self.option, target, self.config.gain)
        out = self.config.low_level(env, self.option, target, self.config.gain)
        if isinstance(out, tuple):
            out, self.layer = out
        else:
            self.layer = "custom"
        return np.asarray(out, dtype=np.float32)

    def _configuration_distance(self) -> float:
        error = np.asarray(self.env.world.joint_positions, dtype=float) - self.joint_target.joints
        return float(np.linalg.norm(error))

    def _configuration_ended(self) -> str:
        """Move to Configuration's termination conditions: "configuration" when the joints have reached the
        target, "stalled" when they have not come 0.05 rad closer to it in ``configuration_patience`` steps."""
        if self.joint_target is None or self.env is None:
            return ""
        distance = self._configuration_distance()
        if distance < self.config.configuration_reached:
            return "configuration"
        if distance < self._best_distance - STALL_PROGRESS:
            self._best_distance, self._best_at = distance, self.steps
        elif self.steps - self._best_at >= self.config.configuration_patience:
            return "stalled"
        return ""

    def _waypoint_reached(self, info: dict[str, Any]) -> bool:
        """Move to Waypoint's termination condition: the EE has reached the waypoint."""
        if self.option != MOVE_TO_WAYPOINT or self.config.waypoint_reached <= 0 or self.env is None:
            return False
        return float(np.linalg.norm(self.env.world.ee_position - self.waypoint)) < self.config.waypoint_reached

    def advance(self, info: dict[str, Any], terminated: bool = False, truncated: bool = False) -> bool:
        """Count the step just taken; True when the option ends (reason in ``ended_by``)."""
        self.steps += 1
        if info.get("is_success"):
            self.ended_by = "success"
        elif info.get("collision"):
            self.ended_by = "collision"
        elif terminated:
            self.ended_by = "terminated"
        elif truncated:
            self.ended_by = "truncated"
        elif (not self.started_inside and not self.layer.startswith("mpc")
              and info.get("clearance", np.inf) < self.config.safety_radius):
            self.ended_by = "safety"   # only for steps no MPC guarded: the MPC keeps its own margin
        elif self._waypoint_reached(info):
            self.ended_by = "waypoint"
        elif ended := self._configuration_ended():
            self.ended_by = ended
        elif self.steps >= self.duration:
            self.ended_by = "duration"
        return bool(self.ended_by)


def obstacles_moving(env) -> bool:
    """True when an obstacle's sensed speed is above ``MOVING_SPEED`` plus what its estimate's error alone
    could give it (``MOVING_SIGMAS`` standard deviations of the estimated velocity, ``obstacle_velocity_std``
    of a sensed world; the simulator's velocities are exact)."""
    world = env.world
    velocities = np.asarray(world.obstacles.velocities, dtype=float)
    if not velocities.size:
        return False
    error = MOVING_SIGMAS * np.asarray(getattr(world, "obstacle_velocity_std", 0.0), dtype=float)
    return bool(np.any(np.linalg.norm(velocities, axis=-1) > MOVING_SPEED + error))


def at_joint_limit(env) -> bool:
    """True when a sensed joint is within ``LIMIT_TOLERANCE`` of its lower or upper limit."""
    world = env.world
    joints = np.asarray(world.joint_positions, dtype=float)
    low, high = (np.asarray(x, dtype=float) for x in world.joint_limits)
    return bool(np.any((joints - low < LIMIT_TOLERANCE) | (high - joints < LIMIT_TOLERANCE)))


#: IK starts of :func:`clear_configuration`: the current joints, the home pose, the rest drawn within the limits
CLEAR_SEEDS = 16


def clear_configuration(env, seeds: int = CLEAR_SEEDS, margin: float = MPCConfig.obstacle_margin) -> np.ndarray | None:
    """The goal's IK solution nearest the current joints (L2) whose every link keeps ``margin`` from every
    sensed obstacle, or None if no start finds one.

    Damped least squares (:func:`arl.shared.world.kinematics.inverse_kinematics`) from ``seeds`` starts: the
    current joints, the stage's home pose, the rest uniform within the limits (a joint without limits within
    half a turn of where it is), drawn from the scene's own seed, so an episode's target does not depend on
    what ran before it. A solution's clearance is the planner's capsule geometry at that configuration
    (:class:`arl.shared.control.planner.ArmGeometry`, a little more conservative than the worlds' own).
    """
    # imported here: the planner imports the hybrid, which imports this module
    from arl.shared.control.planner import arm_geometry

    world, stage = env.world, env.stage
    current = np.asarray(world.joint_positions, dtype=float)
    low, high = (np.asarray(x, dtype=float) for x in world.joint_limits)
    rng = np.random.default_rng([int(getattr(env.scenario, "seed", 0) or 0), 11])
    starts = ik_starts(current, stage.default_start_joints, low, high, seeds, rng)
    obstacles = world.obstacles
    centres = np.asarray(obstacles.positions, dtype=float).reshape(-1, env.dim).tolist()
    radii = np.asarray(obstacles.radii, dtype=float).reshape(-1).tolist()
    geometry, goal = arm_geometry(stage), np.asarray(env.goal, dtype=float)
    best, best_distance = None, np.inf
    for start in starts:
        q = inverse_kinematics(stage.link_points, goal, start, low, high)
        if q is None or geometry.clearance(q, centres, radii) < margin:
            continue
        distance = float(np.linalg.norm(q - current))
        if distance < best_distance:
            best, best_distance = q, distance
    return best


class StallRecovery:
    """The stall recovery under an evaluated high level (module docstring; ``OptionsConfig.recovery``).

    Use, at every primitive step, before the option executor decides::

        recovery.observe(env_unwrapped)              # the sensed goal distance of this step
        ... when the running option has ended (executor.ended_by says why):
        decision = recovery.decision(env_unwrapped, executor.ended_by) or policy(obs)
        executor.begin(env_unwrapped, decision, joints=recovery.take_joints())
    """

    def __init__(self, config: RecoveryConfig, max_duration: int):
        self.config = config
        self.max_duration = max_duration
        self.reset()

    def reset(self) -> None:
        self.distances: list[float] = []
        self.tried = 0        # sides tried this episode
        self.running = 0      # decisions of the detour now running; 0: the policy decides
        self.side = ""
        self.detours = 0      # detours started this episode (diagnostics)
        self.reconfigured = 0 # reconfigurations started this episode (diagnostics; at most one)
        self.clear_tried = False
        self.cleared = 0      # moves to a clear configuration started this episode (diagnostics; at most one)
        self.joints: np.ndarray | None = None   # the joint target of the Move to Configuration just decided

    def observe(self, env) -> None:
        """Take this step's sensed goal distance."""
        ee = np.asarray(env.world.ee_position, dtype=float)
        self.distances.append(float(np.linalg.norm(ee - np.asarray(env.goal, dtype=float))))

    def stalled(self) -> bool:
        """The goal distance has not shrunk by ``progress`` over the last ``window`` steps."""
        window = self.config.window
        if len(self.distances) <= window:
            return False
        return self.distances[-window - 1] - min(self.distances[-window:]) < self.config.progress

    def decision(self, env, ended_by: str) -> np.ndarray | None:
        """The scripted decision for the next option, ``[Move to Configuration, 0, longest d]`` or
        ``[Move to Waypoint, detour parameter, longest d]``, or None when the policy decides (the running
        option ended by ``ended_by``). A move to a clear configuration leaves its joint target in
        ``joints`` (:meth:`take_joints`) for :meth:`OptionExecutor.begin`."""
        cfg = self.config
        self.joints = None
        if self.running and (ended_by == "waypoint" or self.running >= cfg.decisions):
            self.running = 0                       # the detour is done: the policy decides, the window anew
            self.distances = self.distances[-1:]
            return None
        if not self.running:
            if cfg.reconfigure and not self.reconfigured and self.stalled() and at_joint_limit(env):
                self.reconfigured = 1              # its own termination ends it; then the policy, the window anew
                self.distances = self.distances[-1:]
                return np.array([MOVE_TO_CONFIGURATION, *np.zeros(env.dim), float(self.max_duration)],
                                dtype=np.float32)
            # (a stall at a joint limit to be reconfigured has returned above)
            if cfg.clear_configuration and not self.clear_tried and self.stalled() and not obstacles_moving(env):
                self.clear_tried = True
                self.joints = clear_configuration(env)
                if self.joints is not None:        # its own termination ends it; then the policy, the window anew
                    self.cleared = 1
                    self.distances = self.distances[-1:]
                    return np.array([MOVE_TO_CONFIGURATION, *np.zeros(env.dim), float(self.max_duration)],
                                    dtype=np.float32)
            waiting = not cfg.while_moving and obstacles_moving(env)   # among moving obstacles: waiting
            if self.tried >= len(cfg.sides) or waiting or not self.stalled():
                return None
            self.side, self.tried, self.detours = cfg.sides[self.tried], self.tried + 1, self.detours + 1
        self.running += 1
        param = detour_parameter(env.world.ee_position, env.goal, self.side)
        return np.array([MOVE_TO_WAYPOINT, *param, float(self.max_duration)], dtype=np.float32)

    def take_joints(self) -> np.ndarray | None:
        """The joint target of the decision just made (a clear configuration), once; None otherwise."""
        joints, self.joints = self.joints, None
        return joints


class OptionsWrapper(gym.Wrapper):
    """Turns the reaching env into an SMDP: one ``step`` runs one whole macro-action.

    Action space: ``Box([o, param_1..param_dim, d])`` in continuous mode,
    ``Box([o, d])`` in discrete mode; ``o`` (0..num_options - 1) and ``d`` (1..max_duration)
    are rounded to integers. A Box keeps vector envs and PPO's buffer unchanged.

    ``step`` returns the eq. (6) reward and adds to ``info``: ``duration`` (steps
    run), ``chosen_duration`` (the steps the decision allowed: d * duration_unit, or for Move to
    Configuration its share of the steps left), ``primitive_steps`` (env steps so far this episode),
    ``undiscounted_reward`` (plain sum, for episode returns), ``option``,
    ``waypoint``, ``ended_by`` and ``layers`` (which layer acted at each
    primitive step; ``layer`` is the last one).
    """

    def __init__(self, env: gym.Env, config: OptionsConfig | None = None):
        super().__init__(env)
        self.config = config or OptionsConfig()
        self.executor = OptionExecutor(self.config, env.unwrapped.dim)
        self.action_space = self.executor.action_space()
        #: the most primitive steps the next macro-action may run (training sets it so that a run
        #: stops at exactly its step budget; the option then ends as if its duration were shorter)
        self.duration_cap: int | None = None

    def step(self, action):
        env = self.env.unwrapped
        ex = self.executor
        ex.begin(env, action)
        chosen = ex.duration
        if self.duration_cap is not None:
            ex.duration = max(1, min(ex.duration, self.duration_cap))
        rewards, layers = [], []
        while True:
            obs, reward, terminated, truncated, info = self.env.step(ex.action(env))
            rewards.append(float(reward))
            layers.append(ex.layer)
            if ex.advance(info, terminated, truncated):
                break
        info = dict(info)
        info.update(duration=len(rewards), chosen_duration=chosen, primitive_steps=env.steps, undiscounted_reward=float(sum(rewards)),
                    option=ex.option, waypoint=ex.waypoint.copy(), ended_by=ex.ended_by, layers=layers,
                    layer=layers[-1])
        return obs, smdp_return(rewards, self.config.gamma), terminated, truncated, info

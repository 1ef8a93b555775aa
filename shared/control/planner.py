"""``planner``: a sampling-based motion planner in joint space (OMPL's RRT-Connect), tracked by the MPC.

Background
----------
What a user who just wants the arm to get there would pick instead of RL: plan
a collision-free path of joint configurations from where the arm is to a
configuration that puts the end effector on the goal, then follow it. This
baseline does that with RRT-Connect (Kuffner & LaValle 2000) from OMPL
(Sucan, Moll & Kavraki 2012), the planner MoveIt uses by default: two trees,
one grown from the start and one from the goal configurations, each greedily
extended toward the other's newest node. It is bidirectional and needs no cost
function, so it finds a first path among a few static obstacles in tens of
milliseconds; an optimal planner (RRT*, BIT*) would spend its whole time limit
improving a path the receding-horizon tracker replaces within a second anyway.

Key equations
-------------
State validity, the same capsule geometry as the worlds' ``link_distances``
measured at any ``q`` without touching the simulator. The stage's forward
kinematics (``StageSpec.link_points(q)``) gives the points ``p_0 .. p_K`` of the
arm; capsule ``c`` is the segment ``p_a(c) p_b(c)`` thickened by ``rho_c``, and

    clearance(q) = min( min_{c, i} |o_i - closest_c(o_i)| - r_i - rho_c,      every obstacle ball
                        min_{c moving} min(p_a,z, p_b,z) - rho_c - floor )      3D: the floor
    valid(q)     = clearance(q) >= margin      (> 0 within end_tolerance of the start or a goal configuration)

(2D: the three link segments of half-thickness ``link_radius``, exactly the
world's; 3D: each link's centre-line segment with the radius that encloses its
collision mesh about it (``StageSpec.link_radii``), and the hand a
ball around the end effector: a little more conservative than the world's
fitted capsules, never less.)

An edge ``q -> q'`` is valid if the states along it are, checked every
``check_step`` metres of the largest link-point displacement
``max_k |p_k(q') - p_k(q)|`` (:class:`_EdgeChecker`, an OMPL MotionValidator).

Goal configurations, by inverse kinematics (damped least squares, as the
worlds move the arm, :func:`arl.shared.world.kinematics.damped_least_squares`):

    q <- clip(q + J^T (J J^T + lambda^2 I)^-1 (g - p_ee(q)), q_low, q_high)

from ``ik_seeds`` seeds (the current joints, the stage's home pose, the rest
uniform within the limits), once per episode (the goal does not move); every
converged, distinct solution goes into OMPL's ``GoalStates``, and each planning
call keeps those valid against the obstacles of that moment. So the planner's
goal is a finite set of configurations, not the whole goal region (OMPL's
``GoalLazySamples`` could sample the region during the solve, but would run the
IK inside the planner's time limit; a handful of diverse solutions is what
RRT-Connect's goal tree needs).

Pseudocode of one control step (``PlannerController.act``)
----------------------------------------------------------
    1. replan if there is no path, or every ``replan_every`` steps (the moving
       obstacles), or when the path ahead is blocked (a state within
       ``blocked_lookahead`` waypoints ahead is no longer valid):
       snapshot the obstacles -> valid goal configurations -> RRT-Connect for
       at most ``time_limit`` s -> simplify -> waypoints every ``waypoint_step`` rad
    2. no path (time out, no valid goal configuration, start in collision):
       a counted failure; the MPC holds the end effector where it is, keeping
       every link clear of the moving obstacles, and planning is tried again
       ``retry_every`` steps later
    3. otherwise follow the path (``tracker``): the waypoint ``lookahead``
       ahead of the nearest one is the target; on the last waypoint the MPC
       tracks the goal itself

The tracker (``PlannerConfig.tracker``)
---------------------------------------
``"mpc"`` (default): the whole-arm MPC (:class:`~arl.shared.control.hybrid.EnvMPC`,
eq. 7) tracks the end-effector position of the target waypoint,
``p_ee(q_target)``, under its per-link distance constraints: successive EE
waypoints along the path's forward kinematics. Its objective weighs only the
end effector, so its null-space motion is its own, but it keeps every link
clear of obstacles that moved since the plan. ``"joint"``: joint-rate
P-control toward the target configuration, ``qdot = gain (q_target - q)``
scaled to the rate limits and the EE speed limit, through
``env.command_joint_rates``: the arm follows exactly the planned joints and
nothing reacts between plans except the blocked-path check. Measured on
``kind_suite("2d", ["wall"], 3, seed=0)``: "joint" reached 3 of 3 goals (225
steps on average), "mpc" 1 of 3 and the other two timed out 0.07 and 0.16 m
short: the MPC's objective weighs only the end effector, so on the way round
the wall the arm drifts away from the planned configurations in the null space,
the nearest waypoint stops advancing and the EE target with it. A joint-space
reference in the arm MPC's objective would let it track the plan itself;
eq. (7) as written has none, so "joint" is the default and the MPC holds the
arm when there is no path and makes the final approach to the goal.

You should know
---------------
* The plan is against a snapshot: a moving obstacle is where it was at the
  planning call. Replanning at 2 Hz and on a blocked path, and the MPC's
  constraints between plans, are what handles motion.
* RRT-Connect stops at its first solution, so with a seeded OMPL RNG
  (``ompl.util.RNG.setSeed``, per episode from the controller and scenario
  seeds) a plan is reproducible as long as no call hits its time limit; a call
  that times out depends on the machine's speed.
* Planning time is wall clock and is reported per call (median and p95);
  on a busy machine it grows, and so do the time-outs.
* OMPL is optional (``pip install 'arl-toolkit[planner]'``); without it the
  controller refuses to build with a one-line error that says so.

References: Kuffner & LaValle, "RRT-Connect: An Efficient Approach to
Single-Query Path Planning" (ICRA 2000); Sucan, Moll & Kavraki, "The Open
Motion Planning Library" (IEEE RAM 2012); Wampler (1986) for damped least squares.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from arl.shared.control.hybrid import MPC_GOAL, EnvMPC
from arl.shared.errors import ToolkitError
from arl.shared.world.contract import ObstacleState
from arl.shared.world.kinematics import ee_jacobian, ik_starts, inverse_kinematics  # noqa: F401  (re-exported)
from arl.shared.world.stages import StageSpec

#: layers this controller reports (``controller.layer``): following the path, holding without one
PLANNER, MPC_HOLD = "planner", "mpc-hold"
TRACKERS = ("mpc", "joint")
#: failure reasons counted in ``diagnostics()``
FAILURES = ("timeout", "no_goal_configuration", "invalid_start")


def _ompl():
    """The OMPL modules ``(base, geometric, util)``; a one-line error naming the fix if it is missing."""
    try:
        from ompl import base, geometric, util
    except ImportError:
        raise ToolkitError("the planner baseline needs OMPL: pip install 'arl-toolkit[planner]' "
                           "(or pip install ompl)") from None
    util.setLogLevel(util.LOG_NONE)  # the outcome is returned and counted; OMPL's own log only says it again
    return base, geometric, util


@dataclass
class PlannerConfig:
    """Settings of the planner baseline (ours; the paper has no planner)."""

    time_limit: float = 0.5
    """seconds (wall clock) one RRT-Connect call may take before it counts as a failure"""
    margin: float = 0.03
    """clearance (m) every link keeps from every obstacle surface (and the floor) at a valid state; the
    MPC's obstacle_margin"""
    check_step: float = 0.02
    """an edge is checked every this many metres of the largest link-point displacement along it"""
    range: float = 0.5
    """RRT-Connect's extension length (rad, L2 in joint space); 0: OMPL's default, 20 % of the space's extent
    (about 3 rad on these arms: each edge would then need ~50 state checks, and most are wasted on edges
    that fail)"""
    waypoint_step: float = 0.05
    """joint-space spacing (rad, L2) of the waypoints the tracker follows"""
    lookahead: int = 3
    """the tracker aims this many waypoints past the nearest one"""
    replan_every: int = 10
    """control steps between planning calls while a path is followed (10 = 0.5 s: 2 Hz)"""
    retry_every: int = 5
    """control steps after a failed planning call before the next one"""
    blocked_lookahead: int = 20
    """waypoints ahead checked every step against the current obstacles; an invalid one replans"""
    tracker: str = "joint"
    """"joint": joint-rate P-control toward the target configuration; "mpc": the whole-arm MPC tracks the
    end-effector position of the target waypoint (module docstring: measured, "joint" follows the plan)"""
    joint_gain: float = 5.0
    """"joint" tracker: proportional gain (1/s) on the joint error"""
    ik_seeds: int = 12
    """IK starts per episode: the current joints, the home pose, the rest uniform within the limits"""
    ik_iterations: int = 60
    """damped-least-squares iterations per IK start"""
    ik_damping: float = 0.05
    """lambda of the damped least squares"""
    ik_tolerance: float = 0.005
    """an IK solution counts when its end effector is within this distance (m) of the goal"""
    end_tolerance: float = 0.1
    """states within this joint distance (rad, L2) of the start or of a goal configuration need only be
    collision-free (clearance > 0): an arm an obstacle has come near can still plan its way out, and a goal
    beside an obstacle stays a goal (the MPC, with the worlds' own capsules, does the last approach)"""

    def __post_init__(self):
        if self.tracker not in TRACKERS:
            raise ToolkitError(f"planner tracker must be one of {', '.join(TRACKERS)}, got {self.tracker!r}")
        for name in ("time_limit", "check_step", "waypoint_step", "joint_gain", "ik_damping", "ik_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ToolkitError(f"planner {name} must be a number > 0, got {value}")
        for name in ("lookahead", "replan_every", "retry_every", "blocked_lookahead", "ik_seeds", "ik_iterations"):
            if getattr(self, name) < 1:
                raise ToolkitError(f"planner {name} must be at least 1, got {getattr(self, name)}")


# -- the arm's geometry at any configuration -------------------------------------------------------
@dataclass(frozen=True)
class ArmGeometry:
    """The arm as capsules over the stage's forward kinematics, for any ``q`` (module docstring)."""

    link_points: Callable[[np.ndarray], np.ndarray]
    """``q -> (K + 1, dim)`` points along the arm, the end effector last (``StageSpec.link_points``)"""
    seg_a: np.ndarray
    """(C,) index of each capsule's first point"""
    seg_b: np.ndarray
    """(C,) index of its second point (equal to ``seg_a``: a ball)"""
    radii: np.ndarray
    """(C,) capsule radii (m)"""
    floor: float | None = None
    """height (m) of the floor the moving capsules keep clear of; None: no floor (2D)"""
    on_floor: np.ndarray | None = None
    """(C,) bool: capsules exempt from the floor (the base stands on it)"""

    def clearance(self, q: np.ndarray, centres: list, radii: list) -> float:
        """The smallest signed distance (m) of any capsule to any ball ``(centres, radii)`` or the floor.

        ``centres`` and ``radii`` are plain lists of floats: a planning call asks this thousands of times
        for a handful of capsule x ball pairs, where numpy's per-call cost would be most of the time. The
        arithmetic is :func:`arl.shared.world.geometry.spheres_to_capsules`'s.
        """
        points = self.link_points(q).tolist()
        if len(points[0]) == 2:  # the same arithmetic with z = 0
            points = [(x, y, 0.0) for x, y in points]
            centres = [(x, y, 0.0) for x, y in centres]
        best = math.inf
        for a_index, b_index, rho, exempt in self._capsules:
            ax, ay, az = points[a_index]
            bx, by, bz = points[b_index]
            abx, aby, abz = bx - ax, by - ay, bz - az
            denom = max(abx * abx + aby * aby + abz * abz, 1e-12)
            for (cx, cy, cz), r in zip(centres, radii):
                apx, apy, apz = cx - ax, cy - ay, cz - az
                t = (apx * abx + apy * aby + apz * abz) / denom
                t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
                gx, gy, gz = apx - t * abx, apy - t * aby, apz - t * abz
                distance = (math.sqrt(gx * gx + gy * gy + gz * gz) - r) - rho
                if distance < best:
                    best = distance
            if self.floor is not None and not exempt:
                distance = min(az, bz) - rho - self.floor
                if distance < best:
                    best = distance
        return best

    @functools.cached_property  # writes the instance __dict__ directly, so a frozen dataclass allows it
    def _capsules(self) -> list[tuple[int, int, float, bool]]:
        exempt = self.on_floor if self.on_floor is not None else np.zeros(len(self.radii), dtype=bool)
        return list(zip(self.seg_a.tolist(), self.seg_b.tolist(), self.radii.tolist(), exempt.tolist()))


def arm_geometry(stage: StageSpec) -> ArmGeometry:
    """The stage's arm as capsules: its link segments, thickened per segment by ``StageSpec.link_radii``
    when the stage gives them, else by ``link_radius``; the stage's ``floor``, if it has one."""
    k = len(stage.link_points(np.asarray(stage.default_start_joints, dtype=float)))
    radii = list(stage.link_radii()) if stage.link_radii is not None else [stage.link_radius] * (k - 1)
    # one radius per segment; one more is the hand, a ball around the end effector (3D)
    seg_a = np.arange(len(radii))
    seg_b = np.minimum(seg_a + 1, k - 1)
    on_floor = seg_a == 0  # the base segment stands on the floor
    return ArmGeometry(stage.link_points, seg_a, seg_b, np.asarray(radii, dtype=float),
                       None if stage.floor is None else float(stage.floor), on_floor)


# -- inverse kinematics -----------------------------------------------------------------------------
# -- OMPL glue ----------------------------------------------------------------------------------------
def _edge_checker_class(base):
    """An OMPL MotionValidator that checks an edge every ``check_step`` metres of link-point motion."""

    class _EdgeChecker(base.MotionValidator):
        def __init__(self, si, n: int, valid: Callable[[np.ndarray], bool],
                     points: Callable[[np.ndarray], np.ndarray], step: float):
            super().__init__(si)
            self.n, self.valid, self.points, self.step = n, valid, points, step

        def checkMotion(self, s1, s2):  # noqa: N802 - OMPL's name
            q1 = np.array([s1[i] for i in range(self.n)])
            q2 = np.array([s2[i] for i in range(self.n)])
            return edge_is_valid(q1, q2, self.valid, self.points, self.step)

    return _EdgeChecker


def edge_is_valid(q1: np.ndarray, q2: np.ndarray, valid: Callable[[np.ndarray], bool],
                  points: Callable[[np.ndarray], np.ndarray], step: float) -> bool:
    """True if every state along ``q1 -> q2`` (``q1`` excluded) is valid, checked every ``step`` metres
    of the largest link-point displacement (the chord, which the arc exceeds little on short edges)."""
    travel = float(np.linalg.norm(points(q2) - points(q1), axis=1).max())
    count = max(1, math.ceil(travel / step))
    # the end first, then the middle out: an invalid edge is usually found in a few checks
    order = [count] + sorted(range(1, count), key=lambda i: abs(i - count / 2))
    return all(valid(q1 + (i / count) * (q2 - q1)) for i in order)


def densify(vertices: np.ndarray, step: float) -> np.ndarray:
    """The polyline through ``vertices`` ``(m, n)`` resampled every ``step`` (L2) or finer, ends kept."""
    out = [vertices[0]]
    for a, b in zip(vertices[:-1], vertices[1:]):
        count = max(1, math.ceil(float(np.linalg.norm(b - a)) / step))
        out += [a + (i / count) * (b - a) for i in range(1, count + 1)]
    return np.array(out)


# -- the controller -----------------------------------------------------------------------------------
class PlannerController:
    """``planner``: RRT-Connect in joint space to IK goal configurations, replanned at 2 Hz or when blocked,
    tracked by the whole-arm MPC (module docstring). ``decisions`` counts planning calls."""

    name = "planner"

    def __init__(self, dim: int, seed: int = 0, config: PlannerConfig | dict | None = None,
                 mpc_config=None):
        self.base, self.geometric, self.util = _ompl()
        self.dim = dim
        self.seed = int(seed)
        self.config = PlannerConfig(**config) if isinstance(config, dict) else (config or PlannerConfig())
        self.env_mpc = EnvMPC(mpc_config)
        self.layer = PLANNER
        self.decisions = 0
        self.env = None
        self._geometry: ArmGeometry | None = None
        self._geometry_stage: str | None = None
        self.reset_diagnostics()

    # -- diagnostics -----------------------------------------------------------------------------
    def reset_diagnostics(self) -> None:
        self.planning_ms: list[float] = []
        self.failures = dict.fromkeys(FAILURES, 0)
        self.replans = {"start": 0, "periodic": 0, "blocked": 0, "retry": 0}
        self.env_mpc.reset_diagnostics()

    def diagnostics(self) -> dict[str, Any]:
        """Planning calls, their median and p95 wall-clock ms, failures (total and by reason), why each
        call was made, and the MPC's own counters."""
        ms = self.planning_ms
        out = {"planning_calls": len(ms),
               "planning_ms_median": float(np.median(ms)) if ms else None,
               "planning_ms_p95": float(np.percentile(ms, 95)) if ms else None,
               "planning_failures": int(sum(self.failures.values())),
               **{f"planning_failures_{k}": v for k, v in self.failures.items()},
               **{f"planning_calls_{k}": v for k, v in self.replans.items()}}
        out.update(self.env_mpc.diagnostics())
        return out

    # -- episode ---------------------------------------------------------------------------------
    def reset(self, env) -> None:
        self.env = env
        self.env_mpc.reset()
        self.decisions = 0
        cfg = self.config
        if self._geometry_stage != env.stage.name:
            self._geometry, self._geometry_stage = arm_geometry(env.stage), env.stage.name
        scenario_seed = int(getattr(env.scenario, "seed", 0) or 0)
        self.rng = np.random.default_rng([self.seed, scenario_seed])
        # OMPL draws every planner's and sampler's seed from one generator: seeded per episode, the
        # episode's plans do not depend on what ran before it
        self.util.RNG.setSeed(int(self.rng.integers(1, 2**31 - 1)))
        world = env.world
        self.low, self.high = (np.asarray(x, dtype=float) for x in world.joint_limits)
        self.rate_limits = np.asarray(world.joint_rate_limits, dtype=float)
        self.goal = np.asarray(env.goal, dtype=float)
        self.goal_configurations = self._solve_ik(world.joint_positions, cfg.ik_seeds)
        self.path: np.ndarray | None = None
        self.index = 0
        self.next_plan = 0
        self.hold: np.ndarray | None = None

    def _solve_ik(self, current: np.ndarray, seeds: int) -> list[np.ndarray]:
        cfg, stage = self.config, self.env.stage
        found: list[np.ndarray] = []
        for start in ik_starts(current, stage.default_start_joints, self.low, self.high, seeds, self.rng):
            q = inverse_kinematics(stage.link_points, self.goal, start, self.low, self.high, cfg.ik_iterations,
                                   cfg.ik_damping, cfg.ik_tolerance)
            if q is not None and all(np.linalg.norm(q - other) > 0.1 for other in found):
                found.append(q)
        return found

    # -- validity --------------------------------------------------------------------------------
    def _validity(self, obstacles: ObstacleState, ends: list[np.ndarray] = ()) -> Callable[[np.ndarray], bool]:
        """``valid(q)``: clearance >= margin, or > 0 within ``end_tolerance`` of one of ``ends``."""
        geometry, margin, near = self._geometry, self.config.margin, self.config.end_tolerance
        centres = np.asarray(obstacles.positions, dtype=float).reshape(-1, self.dim).tolist()
        radii = np.asarray(obstacles.radii, dtype=float).reshape(-1).tolist()
        ends = np.asarray(ends, dtype=float).reshape(-1, self.low.shape[0])

        def valid(q: np.ndarray) -> bool:
            clearance = geometry.clearance(q, centres, radii)
            if clearance >= margin:
                return True
            return clearance > 0.0 and bool(ends.size) and float(np.min(np.linalg.norm(ends - q, axis=1))) < near

        return valid

    def _goal_copies(self, goal: np.ndarray, around: np.ndarray) -> list[np.ndarray]:
        """``goal`` with every unlimited joint turned by whole turns to within pi of ``around``, and the copy
        one turn the other way: the two ways round the base (a wall may leave only the long one)."""
        free = ~np.isfinite(self.low)
        if not free.any():
            return [goal]
        near = goal.copy()
        near[free] = around[free] + (goal[free] - around[free] + math.pi) % (2 * math.pi) - math.pi
        far = near.copy()
        far[free] -= 2 * math.pi * np.sign(near[free] - around[free])
        return [near, far]

    def _valid_goals(self, q0: np.ndarray) -> list[np.ndarray]:
        copies = [c for g in self.goal_configurations for c in self._goal_copies(g, q0)]
        collision_free = self._validity(self.env.world.obstacles, copies)
        return [c for c in copies if collision_free(c)]

    # -- planning --------------------------------------------------------------------------------
    def plan(self, reason: str) -> bool:
        """One planning call from the current joints against the current obstacle snapshot; True if a path."""
        ob, og = self.base, self.geometric
        cfg, world = self.config, self.env.world
        started = time.perf_counter()
        self.decisions += 1
        self.replans[reason] += 1
        q0 = np.asarray(world.joint_positions, dtype=float)
        n = q0.shape[0]
        outcome = None
        if not self._validity(world.obstacles, [q0])(q0):
            outcome = "invalid_start"
        goals = self._valid_goals(q0)
        if outcome is None and not goals:  # a few more IK starts before giving up
            self.goal_configurations += self._solve_ik(q0, 3)
            goals = self._valid_goals(q0)
            if not goals:
                outcome = "no_goal_configuration"
        valid = self._validity(world.obstacles, [q0] + goals)
        path = None
        if outcome is None:
            space = ob.RealVectorStateSpace(n)
            bounds = ob.RealVectorBounds(n)
            # an unlimited joint: a whole turn either way of where it is, room for both goal copies
            low = np.where(np.isfinite(self.low), self.low, q0 - 2 * math.pi)
            high = np.where(np.isfinite(self.high), self.high, q0 + 2 * math.pi)
            for j in range(n):
                bounds.setLow(j, float(low[j]))
                bounds.setHigh(j, float(high[j]))
            space.setBounds(bounds)
            si = ob.SpaceInformation(space)
            si.setStateValidityChecker(lambda s: valid(np.array([s[i] for i in range(n)])))
            checker = _edge_checker_class(ob)(si, n, valid, self._geometry.link_points, cfg.check_step)
            si.setMotionValidator(checker)
            si.setup()
            pdef = ob.ProblemDefinition(si)
            start = si.allocState()
            for j in range(n):
                start[j] = float(q0[j])
            pdef.addStartState(start)
            goal_states = ob.GoalStates(si)
            for g in goals:
                state = si.allocState()
                for j in range(n):
                    state[j] = float(g[j])
                goal_states.addState(state)
            pdef.setGoal(goal_states)
            planner = og.RRTConnect(si)
            if cfg.range > 0:
                planner.setRange(cfg.range)
            planner.setProblemDefinition(pdef)
            planner.setup()
            status = planner.solve(cfg.time_limit)
            if pdef.hasExactSolution():
                solution = pdef.getSolutionPath()
                simplifier = og.PathSimplifier(si)
                simplifier.reduceVertices(solution)
                simplifier.ropeShortcutPath(solution)
                path = np.array([[solution.getState(i)[j] for j in range(n)]
                                 for i in range(solution.getStateCount())])
            else:
                outcome = "timeout"
            del status
        self.planning_ms.append(1e3 * (time.perf_counter() - started))
        if path is None:
            self.failures[outcome] += 1
            self.path = None
            self.next_plan = self.env.steps + cfg.retry_every
            return False
        self.path = densify(path, cfg.waypoint_step)
        self.index = 0
        self.hold = None
        self.next_plan = self.env.steps + cfg.replan_every
        return True

    def _blocked(self) -> bool:
        """A waypoint within ``blocked_lookahead`` ahead is no longer valid against the current obstacles."""
        valid = self._validity(self.env.world.obstacles, [self.path[0], self.path[-1]])
        ahead = self.path[self.index + 1:self.index + 1 + self.config.blocked_lookahead]
        return not all(valid(q) for q in ahead)

    # -- one control step ------------------------------------------------------------------------
    def act(self, obs, info):
        env, cfg = self.env, self.config
        world = env.world
        if self.path is None:
            if env.steps >= self.next_plan:
                self.plan("start" if env.steps == 0 else "retry")
        elif env.steps >= self.next_plan:
            self.plan("periodic")
        elif self._blocked():
            self.plan("blocked")
        if self.path is None:  # no path: the MPC holds the end effector and keeps the links clear
            if self.hold is None:
                self.hold = np.asarray(world.ee_position, dtype=float)
            self.layer = MPC_HOLD
            return self.env_mpc.command(env, self.hold)
        q = np.asarray(world.joint_positions, dtype=float)
        window = self.path[self.index:self.index + 2 * cfg.lookahead + 1]
        self.index += int(np.argmin(np.linalg.norm(window - q, axis=1)))
        last = len(self.path) - 1
        target = self.path[min(self.index + cfg.lookahead, last)]
        if self.index >= last - 1:  # the path's end: precise positioning on the goal itself
            self.layer = MPC_GOAL
            return self.env_mpc.command(env, self.goal)
        self.layer = PLANNER
        if cfg.tracker == "mpc":
            return self.env_mpc.command(env, self._geometry.link_points(target)[-1])
        rates = cfg.joint_gain * (target - q)
        ratio = float(np.max(np.abs(rates) / self.rate_limits))
        if ratio > 1.0:
            rates /= ratio
        jacobian = world.ee_jacobian()
        speed = float(np.linalg.norm(jacobian @ rates))
        if speed > env.config.speed_limit:
            rates *= env.config.speed_limit / speed
        env.command_joint_rates(rates)
        return env.action_from_command(jacobian @ rates).astype(np.float32)

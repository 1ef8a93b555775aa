"""Which generated scenes are fair: the checks a scene must pass before a generator keeps it.

A generator draws start pose, goal and obstacles at random; some draws are
tasks no controller could solve or that are decided before the first step.
:func:`rejection_reason` names the first such problem of a scene, or returns
None:

* the scenario checks of :func:`arl.shared.task.scenario.parse_scenario` (goal
  reachable, everything inside the workspace);
* the arm at its start pose touching nothing of the stage's own
  (``StageSpec.start_contact``; 3D: no link in the floor);
* the start pose's link surfaces at least ``START_CLEARANCE`` from every
  obstacle, and no obstacle reaching the arm held there within ``REACTION_TIME``;
* every obstacle centre at least ``radius + GOAL_CLEARANCE`` from the goal;
* no obstacle path over the episode within ``BASE_MARGIN`` of the arm's fixed
  base (:func:`base_segment`), which no joint can move away;
* the goal not covered by an obstacle at every step from the earliest
  arrival (``|goal - ee_0|`` at 0.5 m/s) to the end of the episode.

Obstacle paths are computed in closed form (:func:`obstacle_paths`), the
same motion as the worlds' :class:`arl.shared.world.obstacles.ObstacleField`.
"""

from __future__ import annotations

import os

import numpy as np
from arl.shared.errors import ScenarioError
from arl.shared.task.scenario import Scenario, parse_scenario
from arl.shared.world.contract import ObstacleState
from arl.shared.world.geometry import points_to_segments_distance
from arl.shared.world.stages import StageSpec, get_stage

#: obstacles start at least this far (m) from the surface of the start pose
START_CLEARANCE = 0.05
#: and none touches the arm held at its start pose sooner than this (s): time to get out of the way
REACTION_TIME = 1.0
#: obstacle centres start at least ``radius +`` this far (m) from the goal
GOAL_CLEARANCE = 0.10
#: an obstacle coming this close (m) to the fixed base's surface counts as sweeping through it
BASE_MARGIN = 0.02
#: the end effector's fastest approach (m/s), the speed limit: the earliest it can be at the goal
FASTEST_EE_SPEED = 0.5


def obstacle_paths(obstacles, low, high, steps: int, dt: float) -> np.ndarray:
    """Centres ``(steps + 1, n, d)`` of constant-velocity obstacles reflecting off the box, at ``k dt``.

    The same motion as :class:`arl.shared.world.obstacles.ObstacleField`
    (elastic reflection keeps the surface inside ``[low, high]``), in closed
    form: on each axis the unreflected coordinate ``x0 + v t`` is folded into
    ``[low + r, high - r]`` with period ``2 (high - low - 2 r)``.
    """
    if not obstacles:
        return np.zeros((steps + 1, 0, len(low)))
    p = np.array([o.position for o in obstacles], dtype=float)
    v = np.array([o.velocity for o in obstacles], dtype=float)
    r = np.array([o.radius for o in obstacles], dtype=float)[:, None]
    lo, hi = np.asarray(low, dtype=float) + r, np.asarray(high, dtype=float) - r
    width = np.maximum(hi - lo, 1e-9)
    t = (np.arange(steps + 1) * dt)[:, None, None]
    y = np.mod(p + v * t - lo, 2.0 * width)
    return lo + np.where(y > width, 2.0 * width - y, y)


def scenario_paths(scenario: Scenario) -> np.ndarray:
    """:func:`obstacle_paths` of a resolved scenario over its whole episode, at its stage's control period."""
    spec = get_stage(scenario.stage)
    return obstacle_paths(scenario.obstacles, scenario.workspace_low, scenario.workspace_high,
                          scenario.max_steps, spec.control_period)


def base_segment(spec: StageSpec) -> tuple[np.ndarray, np.ndarray, float]:
    """The arm's fixed base as a segment ``a b`` and a radius (m): what no joint can move away.

    From the base origin (the first link point) to ``spec.base`` (2D: the same
    point, the first joint; 3D: the shoulder, which joint 1 turns about its own
    axis), thickened by the stage's link radius (3D: the base's capsule, the thickest).
    """
    a = np.asarray(spec.link_points(np.asarray(spec.default_start_joints)), dtype=float)[0]
    return a, np.asarray(spec.base, dtype=float), float(spec.link_radius)


def base_keep_out(spec: StageSpec) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`base_segment` with the distance (m) an obstacle's surface keeps from its axis: the base's
    radius plus ``BASE_MARGIN``, as the scene generator's rule; what perturbed obstacles bounce off."""
    a, b, radius = base_segment(spec)
    return a, b, radius + BASE_MARGIN


class ArmProbe:
    """One world of the stage, kept per process, that measures the arm at a pose against given obstacles.

    Exact link surfaces (the world's own capsules, :meth:`World.link_distances`),
    not a bound: the 3D links are 0.05-0.14 m thick, and one radius for all of
    them would keep every obstacle off the short straight paths.
    """

    _worlds: dict[tuple[str, int], object] = {}

    @classmethod
    def distances(cls, stage: str, start_joints, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
        """Surface distance (m) from the arm at ``start_joints`` to each ball: shape ``(n,)``."""
        key = (stage, os.getpid())
        if key not in cls._worlds:
            cls._worlds[key] = get_stage(stage).make_world()
        world = cls._worlds[key]
        world.reset(Scenario("probe", stage, goal=tuple(np.asarray(get_stage(stage).base, dtype=float)),
                             start_joints=tuple(start_joints)).resolved())
        rows = world.link_distances(ObstacleState(centres, np.zeros_like(centres), radii))
        out = np.full(radii.shape[0], np.inf)
        keep = rows.obstacle >= 0  # the floor rows (3D) are not obstacles
        np.minimum.at(out, rows.obstacle[keep], rows.distance[keep])
        return out


def resting_hit_time(scenario: Scenario) -> float | None:
    """Seconds until an obstacle first touches the arm held at its start pose, or None if none does."""
    s = scenario.resolved()
    if not s.obstacles:
        return None
    paths = scenario_paths(s)   # (T+1, n, d)
    radii = np.tile([o.radius for o in s.obstacles], paths.shape[0])
    gaps = ArmProbe.distances(s.stage, s.start_joints, paths.reshape(-1, paths.shape[2]), radii)
    touching = np.flatnonzero(gaps <= 0.0)
    period = get_stage(s.stage).control_period
    return None if touching.size == 0 else float(touching[0] // len(s.obstacles)) * period


def rejection_reason(scenario: Scenario, delta_goal: float = 0.05) -> str | None:
    """Why a generated scene cannot be used (a short sentence), or None if it can (module docstring).

    Covered means no point within ``delta_goal`` of the goal keeps the end
    effector's own radius clear of the obstacle.
    """
    try:
        parse_scenario(scenario.to_dict(), "generated")
    except ScenarioError as err:
        return str(err)
    spec = get_stage(scenario.stage)
    s = scenario.resolved()
    touching = spec.start_contact(s.start_joints)
    if touching is not None:
        return touching
    if not s.obstacles:
        return None
    goal = np.asarray(s.goal, dtype=float)
    centres = np.array([o.position for o in s.obstacles], dtype=float)
    radii = np.array([o.radius for o in s.obstacles], dtype=float)
    gaps = ArmProbe.distances(s.stage, s.start_joints, centres, radii)
    if gaps.min() < START_CLEARANCE:
        return f"obstacle {int(gaps.argmin())} starts {gaps.min():.3f} m from the arm"
    hit = resting_hit_time(s)
    if hit is not None and hit < REACTION_TIME:
        return f"an obstacle hits the resting arm after {hit:.2f} s, too soon to get out of the way"
    goal_gap = np.linalg.norm(centres - goal, axis=1) - radii
    if goal_gap.min() < GOAL_CLEARANCE:
        return f"obstacle {int(goal_gap.argmin())} starts {goal_gap.min():.3f} m from the goal"
    paths = scenario_paths(s)   # (T+1, n, d)
    a, b, base_radius = base_segment(spec)
    to_base = points_to_segments_distance(paths.reshape(-1, spec.dim), a[None], b[None]).reshape(paths.shape[:2])
    hit = to_base - radii[None, :] - base_radius < BASE_MARGIN
    if hit.any():
        step, k = np.argwhere(hit)[0]
        return f"obstacle {k}'s path sweeps through the arm's fixed base at t = {step * spec.control_period:.2f} s"
    ee = np.asarray(spec.link_points(np.asarray(s.start_joints)), dtype=float)[-1]
    ee_radius = spec.ee_radius if spec.ee_radius is not None else spec.link_radius
    first = int(np.linalg.norm(goal - ee) / FASTEST_EE_SPEED / spec.control_period)
    covered = (np.linalg.norm(paths[first:] - goal, axis=2) <= radii[None, :] + ee_radius - delta_goal).any(axis=1)
    if covered.size and covered.all():
        return "obstacles cover the goal from the earliest arrival to the end of the episode"
    return None

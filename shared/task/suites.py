"""Seeded scenario generators by difficulty, for any stage.

The paper randomises obstacle positions and sizes every episode and raises the
difficulty with a curriculum (sections III-A and VII-A). A :class:`Difficulty`
describes one level: how many obstacles, how large, how fast, and how far the
goal lies from the start. :data:`LEVELS` holds the built-in ladder from open
reaching to three fast moving obstacles; :func:`generate_suite` draws a
reproducible suite from one level.

Obstacles are placed near the straight line from the start end-effector
position to the goal, so that a controller without avoidance is actually
tested; they never start touching the arm or covering the goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.errors import ToolkitError
from shared.task.scenario import MAX_OBSTACLES, ObstacleSpec, Scenario
from shared.world.geometry import points_to_polyline_distance
from shared.world.stages import StageSpec, get_stage


@dataclass(frozen=True)
class Difficulty:
    """One difficulty level of the generated tasks."""

    name: str
    """Scenario name prefix (the result group)."""
    n_obstacles: tuple[int, int]
    """Inclusive range of the obstacle count."""
    radius: tuple[float, float]
    """Range of obstacle radii (m)."""
    speed: tuple[float, float]
    """Range of obstacle speeds (m/s); (0, 0) means static."""
    goal_distance: tuple[float, float]
    """Range of the start-to-goal distance as a fraction of the arm's reach."""


LEVELS: tuple[Difficulty, ...] = (
    Difficulty("open", (0, 0), (0.05, 0.05), (0.0, 0.0), (0.2, 0.6)),
    Difficulty("static", (1, 2), (0.06, 0.10), (0.0, 0.0), (0.3, 0.9)),
    Difficulty("moving", (2, 3), (0.06, 0.10), (0.03, 0.10), (0.3, 1.0)),
    Difficulty("fast", (3, 3), (0.08, 0.12), (0.10, 0.25), (0.4, 1.2)),
)


def level(index: int) -> Difficulty:
    if not 0 <= index < len(LEVELS):
        raise ToolkitError(f"difficulty must be 0..{len(LEVELS) - 1}, got {index}")
    return LEVELS[index]


def _sample_goal(spec: StageSpec, start_ee: np.ndarray, diff: Difficulty, rng: np.random.Generator):
    base = np.asarray(spec.base)
    low = np.asarray(spec.workspace_low)
    high = np.asarray(spec.workspace_high)
    r_min, r_max = spec.goal_radii or (0.25 * spec.reach, 0.92 * spec.reach)
    m = spec.goal_margin
    for _ in range(200):
        direction = rng.normal(size=spec.dim)
        direction /= np.linalg.norm(direction)
        goal = start_ee + direction * rng.uniform(*diff.goal_distance) * spec.reach
        r = np.linalg.norm(goal - base)
        # keep well inside the reachable annulus so the goal is reachable without singular poses
        if r_min < r < r_max and np.all(goal > low + m) and np.all(goal < high - m):
            return goal
    raise ToolkitError("could not place a goal; the workspace is too small for this arm")


def sample_scenario(stage: str, difficulty: int | Difficulty, rng: np.random.Generator,
                    name: str | None = None, max_steps: int = 400) -> Scenario:
    """Draw one scenario of the given difficulty from ``rng``."""
    spec = get_stage(stage)
    diff = level(difficulty) if isinstance(difficulty, int) else difficulty
    low = np.asarray(spec.workspace_low)
    high = np.asarray(spec.workspace_high)
    q0 = np.asarray(spec.default_start_joints) + rng.uniform(-0.3, 0.3, size=spec.n_joints)
    q0 = np.clip(q0, np.asarray(spec.joint_low) + 0.1, np.asarray(spec.joint_high) - 0.1)
    arm = spec.link_points(q0)
    start_ee = arm[-1]
    goal = _sample_goal(spec, start_ee, diff, rng)

    obstacles: list[ObstacleSpec] = []
    n = int(rng.integers(diff.n_obstacles[0], diff.n_obstacles[1] + 1))
    n = min(n, MAX_OBSTACLES)
    tries = 0
    while len(obstacles) < n and tries < 500:
        tries += 1
        radius = float(rng.uniform(*diff.radius))
        along = start_ee + rng.uniform(0.35, 0.85) * (goal - start_ee)
        centre = along + rng.normal(scale=0.12, size=spec.dim)
        if np.any(centre < low + radius) or np.any(centre > high - radius):
            continue
        if np.linalg.norm(centre - goal) < radius + 0.10:
            continue
        if points_to_polyline_distance(centre[None], arm)[0] < radius + spec.link_radius + 0.12:
            continue
        if any(np.linalg.norm(centre - np.asarray(o.position)) < radius + o.radius + 0.05 for o in obstacles):
            continue
        speed = float(rng.uniform(*diff.speed))
        heading = rng.normal(size=spec.dim)
        heading /= np.linalg.norm(heading)
        obstacles.append(ObstacleSpec(tuple(map(float, centre)), radius, tuple(map(float, speed * heading))))

    return Scenario(
        name=name or diff.name, stage=stage, goal=tuple(map(float, goal)),
        seed=int(rng.integers(0, 2**31 - 1)), start_joints=tuple(map(float, q0)),
        obstacles=tuple(obstacles), max_steps=max_steps,
    )


def generate_suite(stage: str, difficulty: int, n: int, seed: int = 0,
                   max_steps: int = 400) -> list[Scenario]:
    """``n`` scenarios named ``<level>-01 ...`` drawn reproducibly from ``seed``."""
    rng = np.random.default_rng([seed, difficulty])
    diff = level(difficulty)
    return [sample_scenario(stage, diff, rng, f"{diff.name}-{i + 1:02d}", max_steps) for i in range(n)]


def default_suite(stage: str, per_level: int = 5, seed: int = 0, levels=(0, 1, 2, 3),
                  max_steps: int = 400) -> list[Scenario]:
    """The built-in evaluation suite: ``per_level`` scenarios of each difficulty."""
    suite: list[Scenario] = []
    for lvl in levels:
        suite += generate_suite(stage, lvl, per_level, seed, max_steps)
    return suite

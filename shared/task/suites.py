"""Seeded scene generators by kind and by difficulty level, for any stage.

The paper randomises obstacle positions and sizes every episode and raises the
difficulty with a curriculum (sections III-A and VII-A). This module draws the
scenes, in two families:

``wide`` (the task as defined: what the registered envs and the ``standard`` preset train on)
    the start pose uniform within the joint limits (either elbow side, any base
    angle), the goal uniform in the reachable annulus (2D) or shell (3D) around
    the base, independent of the start; obstacle radii 0.05-0.12 m and speeds
    up to 0.3 m/s on every stage.
``narrow`` (the first family, kept as curriculum levels and for the ``paper`` preset)
    the start pose within 0.3 rad per joint of the stage's home pose, the goal
    a kind-dependent distance from the start's end effector, the stage's own
    obstacle sizes (:class:`arl.shared.world.stages.SceneSizes`).

Every scene is built in the frame of the straight end-effector path from the
start ``s`` to the goal ``g`` (direction ``u = (g - s) / |g - s|``, length
``L``), because that path is what a controller without planning follows. The
**kinds** (:data:`KINDS`), each named after what makes it hard:

=====================  ==================================================================
kind                   geometry
=====================  ==================================================================
``open``               no obstacle
``blocker``            one static obstacle centred on the straight path (40-65 % along it)
``wall``               three static obstacles across the path with a way round, laid as the
                       stage says (``SceneSizes.wall``): a "row" of adjacent/overlapping discs
                       (spacing 1.7-2 r) across the path 50-70 % along it, or a "shield", a
                       triangle of overlapping spheres (spacing 1.3-1.6 r) across the path just
                       before the goal, whose dimple the straight path runs into
``crossing``           one or two moving obstacles, each timed to cross the straight path
                       when the end effector would pass there (``NOMINAL_EE_SPEED``)
``three-moving``       three moving obstacles, timed to cross the path one after another
                       (30-50 %, 55-70 % and 75-90 % along it), at 45-135 deg to it
``collision-course``   one moving obstacle aimed at a link of the resting start pose (not
                       the end effector) from 0.2-0.5 m away on the goal's side, moving
                       within 40 deg of ``-u``: it hits the arm 1-4 s in if the arm holds
                       still, and sooner if the arm reaches straight for the goal; in the
                       wide family under a short time limit (100-200 control steps)
=====================  ==================================================================

A drawn scene is kept only if it passes
:func:`arl.shared.task.feasibility.rejection_reason` (no task decided before
it starts, none no controller could solve); otherwise it is drawn again.

:data:`LEVELS` is the difficulty ladder the curriculum climbs; :func:`generate_suite`
draws a reproducible suite from one level and :func:`kind_suite` one of given kinds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from arl.shared.errors import ToolkitError
from arl.shared.task.feasibility import (
    GOAL_CLEARANCE,
    base_segment,
    rejection_reason,
    resting_hit_time,
)
from arl.shared.task.scenario import MAX_OBSTACLES, ObstacleSpec, Scenario
from arl.shared.world.stages import StageSpec, get_stage

KINDS: tuple[str, ...] = ("open", "blocker", "wall", "crossing", "three-moving", "collision-course")
"""The scene kinds, in the order :func:`kind_suite` writes them."""
DISTRIBUTIONS: tuple[str, ...] = ("wide", "narrow")
"""The scene families (module docstring)."""

#: speed (m/s) at which a straight-line controller makes progress (speed limit 0.5, less while it
#: accelerates and tracks): moving obstacles are timed against it
NOMINAL_EE_SPEED = 0.4
#: the wide family's obstacle radii (m) and moving obstacles' speeds (m/s), the same on every stage
WIDE_RADIUS = (0.05, 0.12)
WIDE_SPEED = (0.05, 0.30)
#: the wide family keeps this far (rad) inside a joint's limits, and draws an unlimited joint in [-pi, pi)
JOINT_MARGIN = 0.05
#: the wide family's shortest straight path (m) of a scene with obstacles (something has to fit between)
MIN_OBSTACLE_PATH = 0.35
#: and of an open scene (a goal already reached is no task)
MIN_OPEN_PATH = 0.15
#: the wide family's collision courses run for this many control steps (short: dodge, then reach) ...
COURSE_STEPS = (100, 200)
#: ... and the straight path must take at most this share of them at ``NOMINAL_EE_SPEED``
COURSE_PATH_SHARE = 0.6
#: a collision-course obstacle touches the resting arm within this many seconds
COURSE_HIT_BY = 4.0
#: ... coming from the goal's side, its heading at most this many degrees off the line toward the start
COURSE_HEADING_DEG = 40.0
#: draws of a whole scene (start pose, goal, obstacles) before a kind gives up
MAX_ATTEMPTS = 500


@dataclass(frozen=True)
class Level:
    """One difficulty level of the generated tasks: the scene kinds it draws, in equal shares, and the family."""

    name: str
    """Name of the level (its scenarios are named after their kind)."""
    kinds: tuple[str, ...]
    """Scene kinds (members of :data:`KINDS`) drawn at this level."""
    distribution: str = "narrow"
    """The scene family, "wide" or "narrow" (module docstring)."""


LEVELS: tuple[Level, ...] = (
    Level("open", ("open",)),
    Level("blocker", ("blocker",)),
    Level("crossing", ("crossing",)),
    Level("three-moving", ("three-moving",)),
    Level("wall", ("wall",)),
    Level("collision-course", ("collision-course",)),
    Level("mixed", KINDS),
    Level("starter", ("open", "blocker", "crossing")),
    Level("wide-open", ("open",), "wide"),
    Level("wide-starter", ("open", "blocker", "crossing"), "wide"),
    Level("wide-mixed", KINDS, "wide"),
)
"""Levels 0-7 are the narrow family: open reaching, one hard case per level (reactive ones first,
then the static wall that needs planning and the obstacle coming at the arm), every kind mixed (6),
and ``starter`` (7: a third open, the rest one static blocker or one or two crossing obstacles).
Levels 8-10 are the wide family: open reaching, the starter mix (the registered envs' default,
``EnvConfig.difficulty``: what a standard PPO learns from without a curriculum) and every kind mixed."""


def level(index: int | str) -> Level:
    """A level by index or by name."""
    if isinstance(index, str):
        for lvl in LEVELS:
            if lvl.name == index:
                return lvl
        raise ToolkitError(f"unknown level {index!r}; known: {', '.join(lvl.name for lvl in LEVELS)}")
    if not 0 <= index < len(LEVELS):
        raise ToolkitError(f"difficulty must be 0..{len(LEVELS) - 1}, got {index}")
    return LEVELS[index]


def _check(kind: str, distribution: str) -> None:
    if kind not in KINDS:
        raise ToolkitError(f"unknown scene kind {kind!r}; known: {', '.join(KINDS)}")
    if distribution not in DISTRIBUTIONS:
        raise ToolkitError(f"unknown scene family {distribution!r}; known: {', '.join(DISTRIBUTIONS)}")


# -- geometry --------------------------------------------------------------------------------
def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _perpendicular(u: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A unit vector perpendicular to ``u`` (2D: one of the two; 3D: uniformly around it)."""
    if u.shape[0] == 2:
        return np.array([-u[1], u[0]]) * rng.choice([-1.0, 1.0])
    v = rng.normal(size=3)
    return _unit(v - (v @ u) * u)


def _turned(u: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """A unit vector at ``angle`` (rad) from ``u``, turned toward a random perpendicular."""
    return np.cos(angle) * u + np.sin(angle) * _perpendicular(u, rng)


def _floats(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


# -- start pose and goal of each family -------------------------------------------------------
def _narrow_start(spec: StageSpec, rng: np.random.Generator) -> np.ndarray:
    q0 = np.asarray(spec.default_start_joints) + rng.uniform(-0.3, 0.3, size=spec.n_joints)
    return np.clip(q0, np.asarray(spec.joint_low) + 0.1, np.asarray(spec.joint_high) - 0.1)


def _wide_start(spec: StageSpec, rng: np.random.Generator) -> np.ndarray:
    """Uniform within the joint limits (``JOINT_MARGIN`` inside them; an unlimited joint in [-pi, pi))."""
    low = np.asarray(spec.joint_low, dtype=float)
    high = np.asarray(spec.joint_high, dtype=float)
    low = np.where(np.isfinite(low), low + JOINT_MARGIN, -np.pi)
    high = np.where(np.isfinite(high), high - JOINT_MARGIN, np.pi)
    return rng.uniform(low, high)


def _inside_box(spec: StageSpec, goal: np.ndarray) -> bool:
    m = spec.goal_margin
    return bool(np.all(goal > np.asarray(spec.workspace_low) + m) and np.all(goal < np.asarray(spec.workspace_high) - m))


def _narrow_goal(spec: StageSpec, start_ee: np.ndarray, kind: str, rng) -> np.ndarray | None:
    """A goal a kind-dependent distance from the start, well inside the reachable region."""
    base = np.asarray(spec.base)
    r_min, r_max = spec.reachable_radii
    for _ in range(50):
        goal = start_ee + _unit(rng.normal(size=spec.dim)) * rng.uniform(*spec.scenes.goal_distance[kind]) * spec.reach
        if r_min < np.linalg.norm(goal - base) < r_max and _inside_box(spec, goal):
            return goal
    return None


def _wide_goal(spec: StageSpec, rng) -> np.ndarray | None:
    """A goal uniform in the reachable annulus / shell (volume element r^(d-1) dr), inside the box."""
    base = np.asarray(spec.base)
    r_min, r_max = spec.reachable_radii
    d = spec.dim
    for _ in range(50):
        r = (rng.uniform(r_min**d, r_max**d)) ** (1.0 / d)
        goal = base + r * _unit(rng.normal(size=d))
        if _inside_box(spec, goal):
            return goal
    return None


# -- the kinds -------------------------------------------------------------------------------
@dataclass
class _Frame:
    """What every kind builds on: the stage, the sizes, the start pose and the straight path to the goal."""

    spec: StageSpec
    radii: tuple[float, float]
    speeds: tuple[float, float]
    wall: str
    arm: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    low: np.ndarray
    high: np.ndarray

    @property
    def path(self) -> np.ndarray:
        return self.goal - self.start

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.path))

    @property
    def u(self) -> np.ndarray:
        return self.path / self.length

    def inside(self, centre: np.ndarray, radius: float) -> bool:
        return bool(np.all(centre > self.low + radius) and np.all(centre < self.high - radius))

    def radius(self, rng) -> float:
        return float(rng.uniform(*self.radii))

    def speed(self, rng) -> float:
        return float(rng.uniform(*self.speeds))

    def timed(self, at: np.ndarray, heading: np.ndarray, seconds: float, speed: float, radius: float):
        """An obstacle that passes centre ``at`` after ``seconds``, moving along ``heading``; None if it
        would start outside the box."""
        start = at - heading * speed * seconds
        if not (self.inside(start, radius) and self.inside(at, radius)):
            return None
        return ObstacleSpec(_floats(start), radius, _floats(speed * heading))


def _static(centre: np.ndarray, radius: float) -> ObstacleSpec:
    return ObstacleSpec(_floats(centre), float(radius), (0.0,) * centre.shape[0])


def _arrival(f: _Frame, fraction: float) -> float:
    """Seconds until a straight-line controller passes ``fraction`` of the way to the goal."""
    return fraction * f.length / NOMINAL_EE_SPEED


def _open(f: _Frame, rng) -> list[ObstacleSpec]:
    return []


def _blocker(f: _Frame, rng) -> list[ObstacleSpec] | None:
    r = f.radius(rng)
    centre = f.start + rng.uniform(0.4, 0.65) * f.path + rng.uniform(-0.3, 0.3) * r * _perpendicular(f.u, rng)
    return [_static(centre, r)] if f.inside(centre, r) else None


def _row_wall(f: _Frame, r: float, e: np.ndarray, clear: float, rng):
    """Three discs in a straight row across the path, 50-70 % along it: centres and the points past its ends."""
    spacing = rng.uniform(1.7, 2.0) * r            # 2 r: discs touching; less: overlapping
    middle = f.start + rng.uniform(0.5, 0.7) * f.path + rng.uniform(-0.5, 0.5) * spacing * e
    centres = [middle + k * spacing * e for k in (-1, 0, 1)]
    return centres, [centres[0] - clear * e, centres[2] + clear * e]


def _shield_wall(f: _Frame, r: float, e: np.ndarray, clear: float, rng):
    """A triangle of overlapping spheres across the path just before the goal: seen from the start, a bowl
    whose bottom (where the three meet) is what the straight path runs into; centres and rim points."""
    spacing = rng.uniform(1.3, 1.6) * r
    e2 = np.cross(f.u, e)
    middle = f.goal - (r + GOAL_CLEARANCE + rng.uniform(0.01, 0.05)) * f.u
    angles = rng.uniform(0.0, 2.0 * np.pi) + 2.0 * np.pi * np.arange(3) / 3
    centres = [middle + spacing / np.sqrt(3) * (np.cos(a) * e + np.sin(a) * e2) for a in angles]
    rim = [middle + (spacing / np.sqrt(3) + clear) * (np.cos(a) * e + np.sin(a) * e2)
           for a in angles + np.pi / 3]                                                 # between two spheres
    return centres, rim


_WALLS = {"row": _row_wall, "shield": _shield_wall}


def _wall(f: _Frame, rng) -> list[ObstacleSpec] | None:
    r = f.radius(rng)
    e = _perpendicular(f.u, rng)
    ee_radius = f.spec.ee_radius if f.spec.ee_radius is not None else f.spec.link_radius
    clear = r + ee_radius + 0.05                       # the end effector passing an obstacle's surface
    centres, rim = _WALLS[f.wall](f, r, e, clear, rng)
    if not all(f.inside(c, r) for c in centres):
        return None
    # a way round: past the wall's rim somewhere, the end effector still fits inside the box and reach
    lo, hi = f.spec.reachable_radii
    if not any(f.inside(w, ee_radius) and lo < np.linalg.norm(w - np.asarray(f.spec.base)) < hi for w in rim):
        return None
    return [_static(c, r) for c in centres]


def _crossing_one(f: _Frame, rng, fraction: float, spread: tuple[float, float], timing: tuple[float, float]):
    r, v = f.radius(rng), f.speed(rng)
    heading = _turned(f.u, np.radians(rng.uniform(*spread)), rng)
    return f.timed(f.start + fraction * f.path, heading, _arrival(f, fraction) * rng.uniform(*timing), v, r)


def _crossing(f: _Frame, rng) -> list[ObstacleSpec] | None:
    n = int(rng.integers(1, 3))
    fractions = [rng.uniform(0.4, 0.8)] if n == 1 else [rng.uniform(0.35, 0.55), rng.uniform(0.65, 0.85)]
    out = [_crossing_one(f, rng, t, (60.0, 120.0), (0.9, 1.4)) for t in fractions]
    return None if any(o is None for o in out) else out


def _three_moving(f: _Frame, rng) -> list[ObstacleSpec] | None:
    fractions = (rng.uniform(0.3, 0.5), rng.uniform(0.55, 0.7), rng.uniform(0.75, 0.9))
    out = [_crossing_one(f, rng, t, (45.0, 135.0), (0.8, 2.0)) for t in fractions]
    return None if any(o is None for o in out) else out


def _collision_course(f: _Frame, rng) -> list[ObstacleSpec] | None:
    r, v = f.radius(rng), f.speed(rng)
    _, b, _ = base_segment(f.spec)
    # the links past the fixed base (3D: from the shoulder on), each a segment between link points
    first = int(np.flatnonzero(np.linalg.norm(f.arm - b, axis=1) < 1e-6).max())
    j = int(rng.integers(first, f.arm.shape[0] - 1))
    aim = f.arm[j] + rng.uniform(0.2, 0.8) * (f.arm[j + 1] - f.arm[j])
    if np.linalg.norm(aim - f.start) < r + 0.1:       # that would be the end effector's collision
        return None
    # it comes from the goal's side, against the way the arm will move: reaching straight runs into it
    heading = -_turned(f.u, np.radians(rng.uniform(0.0, COURSE_HEADING_DEG)), rng)
    seconds = rng.uniform(0.2, 0.5) / v                # it starts 0.2-0.5 m from the link's axis
    obstacle = f.timed(aim, heading, seconds, v, r) if seconds < COURSE_HIT_BY else None
    return None if obstacle is None else [obstacle]


_BUILDERS = {"open": _open, "blocker": _blocker, "wall": _wall, "crossing": _crossing,
             "three-moving": _three_moving, "collision-course": _collision_course}
assert set(_BUILDERS) == set(KINDS)


def _draw(spec: StageSpec, kind: str, distribution: str, rng, max_steps: int):
    """One candidate scene: ``(q0, goal, obstacles, max_steps)``, or None to draw again."""
    wide = distribution == "wide"
    q0 = _wide_start(spec, rng) if wide else _narrow_start(spec, rng)
    arm = np.asarray(spec.link_points(q0), dtype=float)
    goal = _wide_goal(spec, rng) if wide else _narrow_goal(spec, arm[-1], kind, rng)
    if goal is None:
        return None
    length = float(np.linalg.norm(goal - arm[-1]))
    if wide and length < (MIN_OPEN_PATH if kind == "open" else MIN_OBSTACLE_PATH):
        return None   # the narrow family's goal distances are drawn per kind already
    if wide and kind == "collision-course":
        max_steps = min(max_steps, int(rng.integers(COURSE_STEPS[0], COURSE_STEPS[1] + 1)))
        if length / NOMINAL_EE_SPEED > COURSE_PATH_SHARE * max_steps * spec.control_period:
            return None
    radii, speeds = (WIDE_RADIUS, WIDE_SPEED) if wide else (spec.scenes.radius, spec.scenes.speed)
    frame = _Frame(spec, radii, speeds, spec.scenes.wall, arm, arm[-1], goal,
                   np.asarray(spec.workspace_low), np.asarray(spec.workspace_high))
    obstacles = _BUILDERS[kind](frame, rng)
    return None if obstacles is None else (q0, goal, obstacles, max_steps)


def sample_kind(stage: str, kind: str, rng: np.random.Generator, name: str | None = None,
                max_steps: int = 400, distribution: str = "wide") -> Scenario:
    """Draw one valid scene of ``kind`` and family ``distribution`` from ``rng`` (redrawn until
    :func:`~arl.shared.task.feasibility.rejection_reason` passes it)."""
    _check(kind, distribution)
    spec = get_stage(stage)
    for _ in range(MAX_ATTEMPTS):
        drawn = _draw(spec, kind, distribution, rng, max_steps)
        if drawn is None:
            continue
        q0, goal, obstacles, steps = drawn
        scenario = Scenario(name=name or kind, stage=stage, goal=_floats(goal),
                            seed=int(rng.integers(0, 2**31 - 1)), start_joints=_floats(q0),
                            obstacles=tuple(obstacles[:MAX_OBSTACLES]), max_steps=steps)
        if rejection_reason(scenario) is not None:
            continue
        if kind == "collision-course" and (resting_hit_time(scenario) or np.inf) > COURSE_HIT_BY:
            continue  # it must actually hit the arm at rest, and soon
        return scenario
    raise ToolkitError(f"could not draw a valid {distribution} {kind!r} scene for stage {stage} "
                       f"in {MAX_ATTEMPTS} attempts")


def sample_scenario(stage: str, difficulty: int | Level, rng: np.random.Generator,
                    name: str | None = None, max_steps: int = 400) -> Scenario:
    """Draw one scenario of the given level from ``rng`` (one of its kinds, uniformly)."""
    lvl = level(difficulty) if isinstance(difficulty, (int, str)) else difficulty
    kind = lvl.kinds[0] if len(lvl.kinds) == 1 else lvl.kinds[int(rng.integers(len(lvl.kinds)))]
    return sample_kind(stage, kind, rng, name, max_steps, lvl.distribution)


def generate_suite(stage: str, difficulty: int | str, n: int, seed: int = 0,
                   max_steps: int = 400) -> list[Scenario]:
    """``n`` scenarios of one level drawn reproducibly from ``seed``, its kinds in turn, named ``<kind>-01 ...``."""
    lvl = level(difficulty)
    rng = np.random.default_rng([seed, LEVELS.index(lvl)])
    counts = dict.fromkeys(lvl.kinds, 0)
    suite = []
    for i in range(n):
        kind = lvl.kinds[i % len(lvl.kinds)]
        counts[kind] += 1
        suite.append(sample_kind(stage, kind, rng, f"{kind}-{counts[kind]:02d}", max_steps, lvl.distribution))
    return suite


def kind_suite(stage: str, kinds=KINDS, per_kind: int = 10, seed: int = 0,
               max_steps: int = 400, distribution: str = "wide") -> list[Scenario]:
    """``per_kind`` scenarios of each of ``kinds`` from family ``distribution``, named ``<kind>-01 ...``.

    Each kind draws from its own stream (``seed``, the kind's index in :data:`KINDS` and the family),
    so a kind's scenes do not depend on which other kinds are asked for.
    """
    kinds = list(KINDS) if kinds in ("all", None) else list(kinds)
    for kind in kinds:
        _check(kind, distribution)
    suite = []
    for kind in kinds:
        stream = [seed, 100 + KINDS.index(kind)] + ([] if distribution == "narrow" else [DISTRIBUTIONS.index(distribution)])
        rng = np.random.default_rng(stream)
        suite += [sample_kind(stage, kind, rng, f"{kind}-{i + 1:02d}", max_steps, distribution)
                  for i in range(per_kind)]
    return suite


def default_suite(stage: str, per_level: int = 5, seed: int = 0, levels=(0, 1, 2, 3),
                  max_steps: int = 400) -> list[Scenario]:
    """The built-in evaluation suite: ``per_level`` scenarios of each difficulty level."""
    suite: list[Scenario] = []
    for lvl in levels:
        suite += generate_suite(stage, lvl, per_level, seed, max_steps)
    return suite


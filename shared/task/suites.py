"""Seeded scene generators by kind and by difficulty level, for any stage.

The paper randomises obstacle positions and sizes every episode and raises the
difficulty with a curriculum (sections III-A and VII-A). This module draws the
scenes. Every scene is built in the frame of the straight end-effector path
from the start ``s`` to the goal ``g`` (direction ``u = (g - s) / |g - s|``,
length ``L``), because that path is what a controller without planning follows.
The **kinds** (:data:`KINDS`), each named after what makes it hard:

=====================  ==================================================================
kind                   geometry
=====================  ==================================================================
``open``               no obstacle; goal 0.2-0.6 reach from the start
``blocker``            one static obstacle centred on the straight path (40-65 % along it)
``wall``               three static obstacles across the path with a way round. 2D:
                       adjacent/overlapping discs (spacing 1.7-2 r) in a straight row
                       across the path, 50-70 % along it. 3D: overlapping spheres
                       (spacing 1.3-1.6 r) in a triangle across the path just before
                       the goal, a concave shield: the straight path runs into the
                       dimple where the three meet
``crossing``           one or two moving obstacles, each timed to cross the straight path
                       when the end effector would pass there (``NOMINAL_EE_SPEED``)
``three-moving``       three moving obstacles, timed to cross the path one after another
                       (30-50 %, 55-70 % and 75-90 % along it), at 45-135 deg to it
``collision-course``   one moving obstacle aimed at a link of the resting start pose (not
                       the end effector) from 0.2-0.5 m away on the goal's side, moving
                       within 40 deg of ``-u``: it hits the arm 1-4 s in if the arm holds
                       still, and sooner if the arm reaches straight for the goal
=====================  ==================================================================

A drawn scene is kept only if it passes :func:`rejection_reason`: the
scenario checks of :func:`arl.shared.task.scenario.parse_scenario` (goal reachable,
everything inside the workspace), the start pose clear of every obstacle, the
goal clear of every obstacle at the start, no obstacle whose path over the
episode sweeps through the arm's fixed base (no controller can avoid that),
and no goal that obstacles cover from the earliest moment the end effector
could arrive until the episode ends. Otherwise the scene is drawn again.

:data:`LEVELS` is the difficulty ladder the curriculum climbs, one kind per
level and then all of them mixed (plus ``starter``, the registered envs' default mix); :func:`generate_suite` draws a reproducible
suite from one level and :func:`kind_suite` one of given kinds.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from arl.shared.errors import ScenarioError, ToolkitError
from arl.shared.task.scenario import MAX_OBSTACLES, ObstacleSpec, Scenario, parse_scenario
from arl.shared.world.contract import ObstacleState
from arl.shared.world.geometry import points_to_segments_distance
from arl.shared.world.stages import StageSpec, get_stage

KINDS: tuple[str, ...] = ("open", "blocker", "wall", "crossing", "three-moving", "collision-course")
"""The scene kinds, in the order :func:`kind_suite` writes them."""

#: seconds per control step of both worlds (their ``control_period`` default): obstacle paths are sampled at it
CONTROL_PERIOD = 0.05
#: speed (m/s) at which a straight-line controller makes progress (speed limit 0.5, less while it
#: accelerates and tracks): moving obstacles are timed against it
NOMINAL_EE_SPEED = 0.4
#: obstacles start at least this far (m) from the surface of the start pose
START_CLEARANCE = 0.05
#: and none touches the arm held at its start pose sooner than this (s): time to get out of the way
REACTION_TIME = 1.0
#: obstacle centres start at least ``radius +`` this far (m) from the goal
GOAL_CLEARANCE = 0.10
#: an obstacle coming this close (m) to the fixed base's surface counts as sweeping through it
BASE_MARGIN = 0.02


@dataclass(frozen=True)
class Level:
    """One difficulty level of the generated tasks: the scene kinds it draws, in equal shares."""

    name: str
    """Name of the level (its scenarios are named after their kind)."""
    kinds: tuple[str, ...]
    """Scene kinds (members of :data:`KINDS`) drawn at this level."""


LEVELS: tuple[Level, ...] = (
    Level("open", ("open",)),
    Level("blocker", ("blocker",)),
    Level("crossing", ("crossing",)),
    Level("three-moving", ("three-moving",)),
    Level("wall", ("wall",)),
    Level("collision-course", ("collision-course",)),
    Level("mixed", KINDS),
    Level("starter", ("open", "blocker", "crossing")),
)
"""The ladder (0-6): open reaching, then one hard case per level (reactive ones first, then the static
wall that needs planning and the obstacle coming at the arm), then every kind mixed. Level 7,
``starter``, is off the ladder: the registered envs' default (``EnvConfig.difficulty``), a third of
its scenes open, the rest one static blocker or one or two crossing obstacles -- what a standard PPO
learns from without a curriculum (``benchmarks/bench_sb3_defaults.py``)."""


@dataclass(frozen=True)
class KindSizes:
    """A stage's obstacle sizes and speeds, and the start-to-goal distances of each kind."""

    radius: tuple[float, float]
    """Range of obstacle radii (m)."""
    speed: tuple[float, float]
    """Range of moving obstacles' speeds (m/s)."""
    goal_distance: dict[str, tuple[float, float]]
    """Kind -> range of the start-to-goal distance as a fraction of the arm's reach."""


SIZES = {
    "2d": KindSizes(radius=(0.07, 0.11), speed=(0.08, 0.20),
                    goal_distance={"open": (0.2, 0.6), "blocker": (0.4, 0.9), "wall": (0.5, 1.0),
                                   "crossing": (0.4, 0.9), "three-moving": (0.4, 0.9),
                                   "collision-course": (0.3, 0.8)}),
    # the KUKA's workspace is smaller and its links thicker (capsule radii 0.05-0.14 m)
    "3d": KindSizes(radius=(0.06, 0.09), speed=(0.06, 0.15),
                    goal_distance={"open": (0.2, 0.6), "blocker": (0.35, 0.7), "wall": (0.4, 0.75),
                                   "crossing": (0.35, 0.7), "three-moving": (0.35, 0.7),
                                   "collision-course": (0.3, 0.7)}),
}


def level(index: int) -> Level:
    if not 0 <= index < len(LEVELS):
        raise ToolkitError(f"difficulty must be 0..{len(LEVELS) - 1}, got {index}")
    return LEVELS[index]


def _check_kind(kind: str) -> None:
    if kind not in KINDS:
        raise ToolkitError(f"unknown scene kind {kind!r}; known: {', '.join(KINDS)}")


# -- geometry helpers ------------------------------------------------------------------------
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


def obstacle_paths(obstacles, low, high, steps: int, dt: float = CONTROL_PERIOD) -> np.ndarray:
    """Centres ``(steps + 1, n, d)`` of constant-velocity obstacles reflecting off the box, at ``k dt``.

    The same motion as :class:`arl.shared.world.obstacles.ObstacleField` (elastic
    reflection keeps the surface inside ``[low, high]``), in closed form: on
    each axis the unreflected coordinate ``x0 + v t`` is folded into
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


def base_segment(spec: StageSpec) -> tuple[np.ndarray, np.ndarray, float]:
    """The arm's fixed base as a segment ``a b`` and a radius (m): what no joint can move away.

    From the base origin (the first link point) to ``spec.base`` (2D: the same
    point, the first joint; 3D: the shoulder, which joint 1 turns about its own
    axis), thickened by the stage's link radius (3D: the base's capsule, the thickest).
    """
    a = np.asarray(spec.link_points(np.asarray(spec.default_start_joints)), dtype=float)[0]
    return a, np.asarray(spec.base, dtype=float), float(spec.link_radius)


class _ArmProbe:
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
                             start_joints=tuple(start_joints)))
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
    paths = obstacle_paths(s.obstacles, s.workspace_low, s.workspace_high, s.max_steps)   # (T+1, n, d)
    radii = np.tile([o.radius for o in s.obstacles], paths.shape[0])
    gaps = _ArmProbe.distances(s.stage, s.start_joints, paths.reshape(-1, paths.shape[2]), radii)
    touching = np.flatnonzero(gaps <= 0.0)
    return None if touching.size == 0 else float(touching[0] // len(s.obstacles)) * CONTROL_PERIOD


def rejection_reason(scenario: Scenario, delta_goal: float = 0.05) -> str | None:
    """Why a generated scene cannot be used (a short sentence), or None if it can.

    Checks, in order: the scenario checks of :func:`parse_scenario`; the start
    pose's link surfaces clear of every obstacle by ``START_CLEARANCE``, and
    no obstacle reaching the arm held there within ``REACTION_TIME``; every
    obstacle centre at least ``radius + GOAL_CLEARANCE`` from the goal; no
    obstacle path over the episode (``max_steps`` control steps) within
    ``BASE_MARGIN`` of the fixed base (:func:`base_segment`); and the goal not
    covered by an obstacle at every step from the earliest arrival (``|g -
    ee_0|`` at 0.5 m/s) to the end. Covered means no point within
    ``delta_goal`` of the goal keeps the end effector's own radius clear of the obstacle.
    """
    try:
        parse_scenario(scenario.to_dict(), "generated")
    except ScenarioError as err:
        return str(err)
    spec = get_stage(scenario.stage)
    s = scenario.resolved()
    if not s.obstacles:
        return None
    goal = np.asarray(s.goal, dtype=float)
    centres = np.array([o.position for o in s.obstacles], dtype=float)
    radii = np.array([o.radius for o in s.obstacles], dtype=float)
    gaps = _ArmProbe.distances(s.stage, s.start_joints, centres, radii)
    if gaps.min() < START_CLEARANCE:
        return f"obstacle {int(gaps.argmin())} starts {gaps.min():.3f} m from the arm"
    hit = resting_hit_time(s)
    if hit is not None and hit < REACTION_TIME:
        return f"an obstacle hits the resting arm after {hit:.2f} s, too soon to get out of the way"
    goal_gap = np.linalg.norm(centres - goal, axis=1) - radii
    if goal_gap.min() < GOAL_CLEARANCE:
        return f"obstacle {int(goal_gap.argmin())} starts {goal_gap.min():.3f} m from the goal"
    paths = obstacle_paths(s.obstacles, s.workspace_low, s.workspace_high, s.max_steps)   # (T+1, n, d)
    a, b, base_radius = base_segment(spec)
    to_base = points_to_segments_distance(paths.reshape(-1, spec.dim), a[None], b[None]).reshape(paths.shape[:2])
    hit = to_base - radii[None, :] - base_radius < BASE_MARGIN
    if hit.any():
        step, k = np.argwhere(hit)[0]
        return f"obstacle {k}'s path sweeps through the arm's fixed base at t = {step * CONTROL_PERIOD:.2f} s"
    ee = np.asarray(spec.link_points(np.asarray(s.start_joints)), dtype=float)[-1]
    ee_radius = spec.ee_radius if spec.ee_radius is not None else spec.link_radius
    first = int(np.linalg.norm(goal - ee) / 0.5 / CONTROL_PERIOD)
    covered = (np.linalg.norm(paths[first:] - goal, axis=2) <= radii[None, :] + ee_radius - delta_goal).any(axis=1)
    if covered.size and covered.all():
        return "obstacles cover the goal from the earliest arrival to the end of the episode"
    return None


# -- the kinds -------------------------------------------------------------------------------
@dataclass
class _Frame:
    """What every kind builds on: the stage, the start pose and the straight path to the goal."""

    spec: StageSpec
    sizes: KindSizes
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
        return float(rng.uniform(*self.sizes.radius))

    def speed(self, rng) -> float:
        return float(rng.uniform(*self.sizes.speed))

    def timed(self, at: np.ndarray, heading: np.ndarray, seconds: float, speed: float, radius: float):
        """An obstacle that passes centre ``at`` after ``seconds``, moving along ``heading``; None if it
        would start outside the box."""
        start = at - heading * speed * seconds
        if not (self.inside(start, radius) and self.inside(at, radius)):
            return None
        return ObstacleSpec(_floats(start), radius, _floats(speed * heading))


def _floats(v) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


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


def _wall(f: _Frame, rng) -> list[ObstacleSpec] | None:
    r = f.radius(rng)
    e = _perpendicular(f.u, rng)
    ee_radius = f.spec.ee_radius if f.spec.ee_radius is not None else f.spec.link_radius
    clear = r + ee_radius + 0.05                       # the end effector passing a sphere's surface
    if f.spec.dim == 2:
        spacing = rng.uniform(1.7, 2.0) * r            # 2 r: discs touching; less: overlapping
        middle = f.start + rng.uniform(0.5, 0.7) * f.path + rng.uniform(-0.5, 0.5) * spacing * e
        centres = [middle + k * spacing * e for k in (-1, 0, 1)]
        rim = [centres[0] - clear * e, centres[2] + clear * e]                      # past either end
    else:
        # a triangle of overlapping spheres across the path: seen from the start, a bowl whose bottom
        # (where the three meet) is what the straight path runs into
        spacing = rng.uniform(1.3, 1.6) * r
        e2 = np.cross(f.u, e)
        middle = f.goal - (r + GOAL_CLEARANCE + rng.uniform(0.01, 0.05)) * f.u
        angles = rng.uniform(0.0, 2.0 * np.pi) + 2.0 * np.pi * np.arange(3) / 3
        centres = [middle + spacing / np.sqrt(3) * (np.cos(a) * e + np.sin(a) * e2) for a in angles]
        rim = [middle + (spacing / np.sqrt(3) + clear) * (np.cos(a) * e + np.sin(a) * e2)
               for a in angles + np.pi / 3]                                         # between two spheres
    if not all(f.inside(c, r) for c in centres):
        return None
    # a way round: past the shield's rim somewhere, the end effector still fits inside the box and reach
    lo, hi = f.spec.goal_radii or (0.25 * f.spec.reach, 0.92 * f.spec.reach)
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
    a, b, base_radius = base_segment(f.spec)
    # the links past the fixed base (3D: from the shoulder on), each a segment between link points
    first = int(np.flatnonzero(np.linalg.norm(f.arm - b, axis=1) < 1e-6).max())
    j = int(rng.integers(first, f.arm.shape[0] - 1))
    aim = f.arm[j] + rng.uniform(0.2, 0.8) * (f.arm[j + 1] - f.arm[j])
    if np.linalg.norm(aim - f.start) < r + 0.1:       # that would be the end effector's collision
        return None
    # it comes from the goal's side, against the way the arm will move: reaching straight runs into it
    heading = -_turned(f.u, np.radians(rng.uniform(0.0, 40.0)), rng)
    seconds = rng.uniform(0.2, 0.5) / v                # it starts 0.2-0.5 m from the link's axis
    obstacle = f.timed(aim, heading, seconds, v, r) if seconds < COURSE_HIT_BY else None
    return None if obstacle is None else [obstacle]


_BUILDERS = {"open": _open, "blocker": _blocker, "wall": _wall, "crossing": _crossing,
             "three-moving": _three_moving, "collision-course": _collision_course}
assert set(_BUILDERS) == set(KINDS)


def _sample_goal(spec: StageSpec, start_ee: np.ndarray, distance: tuple[float, float],
                 rng: np.random.Generator) -> np.ndarray | None:
    base = np.asarray(spec.base)
    low = np.asarray(spec.workspace_low)
    high = np.asarray(spec.workspace_high)
    r_min, r_max = spec.goal_radii or (0.25 * spec.reach, 0.92 * spec.reach)
    m = spec.goal_margin
    for _ in range(50):
        direction = _unit(rng.normal(size=spec.dim))
        goal = start_ee + direction * rng.uniform(*distance) * spec.reach
        r = np.linalg.norm(goal - base)
        # keep well inside the reachable annulus so the goal is reachable without singular poses
        if r_min < r < r_max and np.all(goal > low + m) and np.all(goal < high - m):
            return goal
    return None


#: a collision-course obstacle touches the resting arm within this many seconds
COURSE_HIT_BY = 4.0
#: draws of a whole scene (start pose, goal, obstacles) before a kind gives up
MAX_ATTEMPTS = 500


def sample_kind(stage: str, kind: str, rng: np.random.Generator, name: str | None = None,
                max_steps: int = 400) -> Scenario:
    """Draw one valid scene of ``kind`` from ``rng`` (redrawn until :func:`rejection_reason` passes it)."""
    _check_kind(kind)
    spec = get_stage(stage)
    sizes = SIZES[stage]
    low, high = np.asarray(spec.workspace_low), np.asarray(spec.workspace_high)
    for _ in range(MAX_ATTEMPTS):
        q0 = np.asarray(spec.default_start_joints) + rng.uniform(-0.3, 0.3, size=spec.n_joints)
        q0 = np.clip(q0, np.asarray(spec.joint_low) + 0.1, np.asarray(spec.joint_high) - 0.1)
        arm = np.asarray(spec.link_points(q0), dtype=float)
        goal = _sample_goal(spec, arm[-1], sizes.goal_distance[kind], rng)
        if goal is None:
            continue
        obstacles = _BUILDERS[kind](_Frame(spec, sizes, arm, arm[-1], goal, low, high), rng)
        if obstacles is None:
            continue
        scenario = Scenario(name=name or kind, stage=stage, goal=_floats(goal),
                            seed=int(rng.integers(0, 2**31 - 1)), start_joints=_floats(q0),
                            obstacles=tuple(obstacles[:MAX_OBSTACLES]), max_steps=max_steps)
        if rejection_reason(scenario) is not None:
            continue
        if kind == "collision-course" and (resting_hit_time(scenario) or np.inf) > COURSE_HIT_BY:
            continue  # it must actually hit the arm at rest, and soon
        return scenario
    raise ToolkitError(f"could not draw a valid {kind!r} scene for stage {stage} in {MAX_ATTEMPTS} attempts")


def sample_scenario(stage: str, difficulty: int | Level, rng: np.random.Generator,
                    name: str | None = None, max_steps: int = 400) -> Scenario:
    """Draw one scenario of the given level from ``rng`` (one of its kinds, uniformly)."""
    lvl = level(difficulty) if isinstance(difficulty, int) else difficulty
    kind = lvl.kinds[0] if len(lvl.kinds) == 1 else lvl.kinds[int(rng.integers(len(lvl.kinds)))]
    return sample_kind(stage, kind, rng, name, max_steps)


def generate_suite(stage: str, difficulty: int, n: int, seed: int = 0,
                   max_steps: int = 400) -> list[Scenario]:
    """``n`` scenarios of one level drawn reproducibly from ``seed``, its kinds in turn, named ``<kind>-01 ...``."""
    rng = np.random.default_rng([seed, difficulty])
    kinds = level(difficulty).kinds
    counts = dict.fromkeys(kinds, 0)
    suite = []
    for i in range(n):
        kind = kinds[i % len(kinds)]
        counts[kind] += 1
        suite.append(sample_kind(stage, kind, rng, f"{kind}-{counts[kind]:02d}", max_steps))
    return suite


def kind_suite(stage: str, kinds=KINDS, per_kind: int = 10, seed: int = 0,
               max_steps: int = 400) -> list[Scenario]:
    """``per_kind`` scenarios of each of ``kinds``, named ``<kind>-01 ...``.

    Each kind draws from its own stream (``seed`` and the kind's index in
    :data:`KINDS`), so a kind's scenes do not depend on which other kinds are asked for.
    """
    kinds = list(KINDS) if kinds in ("all", None) else list(kinds)
    for kind in kinds:
        _check_kind(kind)
    suite = []
    for kind in kinds:
        rng = np.random.default_rng([seed, 100 + KINDS.index(kind)])
        suite += [sample_kind(stage, kind, rng, f"{kind}-{i + 1:02d}", max_steps) for i in range(per_kind)]
    return suite


def default_suite(stage: str, per_level: int = 5, seed: int = 0, levels=(0, 1, 2, 3),
                  max_steps: int = 400) -> list[Scenario]:
    """The built-in evaluation suite: ``per_level`` scenarios of each difficulty level."""
    suite: list[Scenario] = []
    for lvl in levels:
        suite += generate_suite(stage, lvl, per_level, seed, max_steps)
    return suite

"""Scenarios and suites: the task instances every controller is evaluated on.

A suite is a JSON list of scenarios (units: metres, radians, m/s)::

    [{"name": "open-01", "stage": "2d", "seed": 7,
      "goal": [0.6, 0.4], "start_joints": [0.1, 1.2, -0.6],
      "workspace": {"low": [-1.3, -1.3], "high": [1.3, 1.3]},
      "obstacles": [{"position": [0.3, 0.5], "radius": 0.08, "velocity": [0.0, -0.1]}],
      "max_steps": 400}]

Only ``name``, ``stage`` and ``goal`` are required. Every problem is reported
as one line naming the file, the scenario (name and index) and the field, e.g.
``suite.json: scenario 'open-01' (#0): field 'obstacles[0].radius': must be > 0, got -0.1``.

Besides types and counts, values are checked against physical ranges: every
number finite; the workspace within +-5 m; an obstacle's radius above 0 and at
most half the workspace's smallest side, its speed at most 2 m/s; the seed
0 to 2^32 - 1, ``max_steps`` 1 to 1,000,000; the goal within reach and the
workspace; names unique within a suite. Whether the arm starts touching an
obstacle, or the goal lies inside one, needs the stage's world:
:mod:`arl.shared.task.checks`.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from arl.shared.errors import ScenarioError, ToolkitError
from arl.shared.files import parse_json, read_text, write_json
from arl.shared.resources import packaged_suite, packaged_suite_names
from arl.shared.world.stages import StageSpec, get_stage

#: the observation holds this many obstacle slots (paper: "up to three dynamic obstacles")
MAX_OBSTACLES = 3
#: the physical ranges a scenario is checked against (the README's suite section states them):
#: every workspace coordinate within +-WORKSPACE_LIMIT m (the observation's range of positions);
WORKSPACE_LIMIT = 5.0
#: an obstacle's speed at most this (m/s): 0.1 m a control step (0.05 s), about an obstacle's own size,
#: four times the arm's top speed; a faster one would jump through a link between two steps
MAX_OBSTACLE_SPEED = 2.0
#: seeds are 32-bit (numpy's seeders), episodes at most a million control steps (about 14 simulated hours)
MAX_SEED, MAX_EPISODE_STEPS = 2**32 - 1, 1_000_000

_FIELDS = {"name", "stage", "seed", "goal", "start_joints", "workspace", "obstacles", "max_steps"}
_OBSTACLE_FIELDS = {"position", "radius", "velocity"}


@dataclass(frozen=True)
class ObstacleSpec:
    """An obstacle's start: centre (m), radius (m) and constant velocity (m/s)."""

    position: tuple[float, ...]
    radius: float
    velocity: tuple[float, ...]


@dataclass(frozen=True)
class Scenario:
    """One reaching task: start configuration, goal, workspace and obstacles."""

    name: str
    stage: str
    goal: tuple[float, ...]
    seed: int = 0
    start_joints: tuple[float, ...] | None = None
    workspace_low: tuple[float, ...] | None = None
    workspace_high: tuple[float, ...] | None = None
    obstacles: tuple[ObstacleSpec, ...] = field(default_factory=tuple)
    max_steps: int = 400

    @property
    def group(self) -> str:
        """The scenario name without its trailing ``-NN`` (how results are grouped)."""
        return re.sub(r"-\d+$", "", self.name)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"name": self.name, "stage": self.stage, "seed": self.seed,
                               "goal": list(self.goal)}
        if self.start_joints is not None:
            out["start_joints"] = list(self.start_joints)
        if self.workspace_low is not None:
            out["workspace"] = {"low": list(self.workspace_low), "high": list(self.workspace_high)}
        out["obstacles"] = [{"position": list(o.position), "radius": o.radius,
                             "velocity": list(o.velocity)} for o in self.obstacles]
        out["max_steps"] = self.max_steps
        return out

    def resolved(self) -> Scenario:
        """A copy with the stage defaults filled in for every optional field."""
        spec = get_stage(self.stage)
        return Scenario(
            name=self.name, stage=self.stage, goal=self.goal, seed=self.seed,
            start_joints=self.start_joints or spec.default_start_joints,
            workspace_low=self.workspace_low or spec.workspace_low,
            workspace_high=self.workspace_high or spec.workspace_high,
            obstacles=self.obstacles, max_steps=self.max_steps,
        )


class _Where:
    """Builds the one-line error prefix for a scenario inside a file."""

    def __init__(self, source: str, index: int, name: str | None):
        self.prefix = f"{source}: scenario {name!r} (#{index})" if name else f"{source}: scenario #{index}"

    def fail(self, fieldname: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.prefix}: field {fieldname!r}: {problem}")


def _shown(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, (str, list, dict, bool, type(None))) else repr(value)
    return text if len(text) <= 60 else f"{text[:40]}... ({len(text)} characters)"


def _number(value: Any, where: _Where, fieldname: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise where.fail(fieldname, f"must be a number, got {_shown(value)}")
    try:
        number = float(value)
    except OverflowError:  # an integer of hundreds of digits
        number = math.inf
    if not math.isfinite(number):
        raise where.fail(fieldname, f"must be finite, got {_shown(value)}")
    return number


def _vector(value: Any, length: int, where: _Where, fieldname: str) -> tuple[float, ...]:
    if not isinstance(value, list):
        raise where.fail(fieldname, f"must be a list of {length} numbers, got {_shown(value)}")
    if len(value) != length:
        raise where.fail(fieldname, f"must have {length} values, got {len(value)}")
    return tuple(_number(v, where, f"{fieldname}[{i}]") for i, v in enumerate(value))


def _integer(value: Any, where: _Where, fieldname: str, minimum: int, maximum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise where.fail(fieldname, f"must be an integer, got {_shown(value)}")
    if value < minimum:
        raise where.fail(fieldname, f"must be >= {minimum}, got {_shown(value)}")
    if value > maximum:
        raise where.fail(fieldname, f"must be <= {maximum:,}, got {_shown(value)}")
    return value


def parse_scenario(raw: Any, source: str = "<scenario>", index: int = 0) -> Scenario:
    """Validate one scenario dict and return a :class:`Scenario` (raises :class:`ScenarioError`).

    Fields are checked in the order a reader fixes them: the keys, the name and
    stage, the goal and counters, the start, the workspace, the obstacles; then
    the stage's own checks and the goal's reach and workspace.
    """
    name = raw.get("name") if isinstance(raw, dict) else None
    where = _Where(source, index, name if isinstance(name, str) else None)
    _check_keys(raw, where)
    _check_name(name, where)
    stage = raw["stage"]
    spec = _stage_spec(stage, where)
    goal = _vector(raw["goal"], spec.dim, where, "goal")
    seed = _integer(raw.get("seed", 0), where, "seed", 0, MAX_SEED)
    max_steps = _integer(raw.get("max_steps", 400), where, "max_steps", 1, MAX_EPISODE_STEPS)
    start = _start_joints(raw, spec, where)
    low, high = _workspace(raw, spec, where)
    workspace_given = "workspace" in raw
    obstacles = _obstacles(raw.get("obstacles", []), spec.dim, low, high, where)
    scenario = Scenario(
        name=name, stage=stage, goal=goal, seed=seed, start_joints=start,
        workspace_low=low if workspace_given else None,
        workspace_high=high if workspace_given else None,
        obstacles=obstacles, max_steps=max_steps,
    )
    # the stage's own checks first: "below the floor" says more than "outside the workspace"
    for fieldname, problem in spec.extra_checks(scenario):
        raise where.fail(fieldname, problem)
    _check_goal(goal, spec, low, high, where)
    return scenario


def _check_keys(raw: Any, where: _Where) -> None:
    """A JSON object with known fields only, and the required ones."""
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where.prefix}: must be a JSON object, got {json.dumps(raw)[:40]}")
    for key in raw:
        if key not in _FIELDS:
            raise where.fail(key, f"unknown field; allowed: {', '.join(sorted(_FIELDS))}")
    for key in ("name", "stage", "goal"):
        if key not in raw:
            raise where.fail(key, "missing (required: name, stage, goal)")


def _check_name(name: Any, where: _Where) -> None:
    if not isinstance(name, str) or not name:
        raise where.fail("name", f"must be a non-empty string, got {_shown(name)}")
    if not name.isprintable():   # names are shown in tables and one-line errors, and named on the command line
        raise where.fail("name", f"must be printable (no line breaks or control characters), got {_shown(name)}")


def _stage_spec(stage: Any, where: _Where) -> StageSpec:
    """The registered stage the scenario names (its dim, joints, workspace and checks)."""
    try:
        spec = get_stage(stage) if isinstance(stage, str) else None
    except ToolkitError as err:
        raise where.fail("stage", str(err)) from None
    if spec is None:
        raise where.fail("stage", f"must be a string, got {_shown(stage)}")
    return spec


def _start_joints(raw: dict, spec: StageSpec, where: _Where) -> tuple[float, ...] | None:
    """The optional start configuration, within the stage's joint limits."""
    if "start_joints" not in raw:
        return None
    start = _vector(raw["start_joints"], spec.n_joints, where, "start_joints")
    for i, (q, lo, hi) in enumerate(zip(start, spec.joint_low, spec.joint_high)):
        if not lo <= q <= hi:
            raise where.fail(f"start_joints[{i}]", f"{q} is outside the joint limits [{lo}, {hi}]")
    return start


def _workspace(raw: dict, spec: StageSpec, where: _Where) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The workspace box (low, high): the scenario's own, or the stage's."""
    if "workspace" not in raw:
        return spec.workspace_low, spec.workspace_high
    dim, ws = spec.dim, raw["workspace"]
    if not isinstance(ws, dict) or set(ws) != {"low", "high"}:
        raise where.fail("workspace", 'must be {"low": [...], "high": [...]}')
    low = _vector(ws["low"], dim, where, "workspace.low")
    high = _vector(ws["high"], dim, where, "workspace.high")
    if any(lo >= hi for lo, hi in zip(low, high)):
        raise where.fail("workspace", "low must be below high on every axis")
    for key, corner in (("low", low), ("high", high)):
        if any(abs(v) > WORKSPACE_LIMIT for v in corner):
            raise where.fail(f"workspace.{key}", f"{list(corner)} is outside +-{WORKSPACE_LIMIT} m on an "
                                                 "axis (the range the observation holds)")
    return low, high


def _obstacles(obstacles_raw: Any, dim: int, low, high, where: _Where) -> tuple[ObstacleSpec, ...]:
    """The obstacle list: at most what the observation holds, each one checked."""
    if not isinstance(obstacles_raw, list):
        raise where.fail("obstacles", "must be a list")
    if len(obstacles_raw) > MAX_OBSTACLES:
        raise where.fail("obstacles", f"at most {MAX_OBSTACLES} obstacles fit the observation, got {len(obstacles_raw)}")
    # an obstacle must fit in the workspace it bounces in
    max_radius = min(hi - lo for lo, hi in zip(low, high)) / 2
    return tuple(_obstacle(ob, f"obstacles[{j}]", dim, low, high, max_radius, where)
                 for j, ob in enumerate(obstacles_raw))


def _obstacle(ob: Any, tag: str, dim: int, low, high, max_radius: float, where: _Where) -> ObstacleSpec:
    """One obstacle: a position inside the workspace, a radius that fits it, a speed within the limit."""
    if not isinstance(ob, dict):
        raise where.fail(tag, "must be an object with position, radius, velocity")
    for key in ob:
        if key not in _OBSTACLE_FIELDS:
            raise where.fail(f"{tag}.{key}", "unknown field; allowed: position, radius, velocity")
    for key in ("position", "radius"):
        if key not in ob:
            raise where.fail(f"{tag}.{key}", "missing")
    position = _vector(ob["position"], dim, where, f"{tag}.position")
    radius = _number(ob["radius"], where, f"{tag}.radius")
    if radius <= 0:
        raise where.fail(f"{tag}.radius", f"must be > 0, got {radius}")
    if radius > max_radius:
        raise where.fail(f"{tag}.radius", f"must be at most {max_radius:g} m (half the workspace's "
                                          f"smallest side), got {radius:g}")
    velocity = _vector(ob.get("velocity", [0.0] * dim), dim, where, f"{tag}.velocity")
    speed = math.hypot(*velocity)
    if speed > MAX_OBSTACLE_SPEED:
        raise where.fail(f"{tag}.velocity", f"speed {speed:g} m/s is above the {MAX_OBSTACLE_SPEED:g} m/s "
                                            "an obstacle may move (0.1 m a control step)")
    if any(not lo <= p <= hi for p, lo, hi in zip(position, low, high)):
        raise where.fail(f"{tag}.position", f"{list(position)} is outside the workspace")
    return ObstacleSpec(position, radius, velocity)


def _check_goal(goal: tuple[float, ...], spec: StageSpec, low, high, where: _Where) -> None:
    """The goal within the arm's reach and inside the workspace."""
    reach = float(np.linalg.norm(np.subtract(goal, spec.base)))
    if reach > spec.reach:
        raise where.fail("goal", f"{list(goal)} is {reach:.3f} m from the base, beyond the arm's reach of {spec.reach:.3f} m")
    if any(not lo <= g <= hi for g, lo, hi in zip(goal, low, high)):
        raise where.fail("goal", f"{list(goal)} is outside the workspace")


def parse_suite(raw: Any, source: str = "<suite>") -> list[Scenario]:
    """Validate a decoded JSON suite (a non-empty list of scenario objects)."""
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        raise ScenarioError(f"{source}: a suite must be a JSON list of scenarios")
    if not raw:
        raise ScenarioError(f"{source}: the suite is empty; it needs at least one scenario")
    suite = [parse_scenario(item, source, i) for i, item in enumerate(raw)]
    first: dict[str, int] = {}
    for i, scenario in enumerate(suite):
        if scenario.name in first:   # results, replays and --scenario find a scenario by its name
            raise _Where(source, i, scenario.name).fail(
                "name", f"repeats the name of scenario #{first[scenario.name]}; names must be unique")
        first[scenario.name] = i
    return suite


def resolve_suite_path(path: str | Path) -> Path:
    """``path`` itself when it names a file, else the committed suite of that name (``heldout_2d``).

    So ``arl evaluate --suite heldout_2d`` works wherever the toolkit is installed, and a file of
    that name in the current folder still wins.
    """
    path = Path(path)
    if path.exists():
        return path
    packaged = packaged_suite(str(path))
    return packaged if packaged is not None else path


def load_suite(path: str | Path) -> list[Scenario]:
    """Read and validate a suite file (or a committed suite by name); every problem is one
    :class:`ScenarioError` line."""
    path = resolve_suite_path(path)
    try:
        raw = parse_json(read_text(path), str(path))   # a device, not UTF-8, 5,000 digits: one line
    except OSError as err:
        known = ", ".join(packaged_suite_names())
        raise ScenarioError(f"{path}: cannot read the suite file ({err.strerror}); the committed suites, by "
                            f"name: {known}") from None
    except ToolkitError as err:
        raise ScenarioError(str(err)) from None
    return parse_suite(raw, str(path))


def load_suite_for_stage(path: str | Path, stage: str) -> list[Scenario]:
    """:func:`load_suite`, refusing a suite whose scenarios are for another stage."""
    suite = load_suite(path)
    stages = {s.stage for s in suite}
    if stages != {stage}:
        raise ScenarioError(f"{path}: its scenarios are for stage {', '.join(sorted(stages))}, "
                            f"but --stage is {stage}")
    return suite


def save_suite(scenarios: list[Scenario], path: str | Path) -> None:
    """Write ``scenarios`` as a suite file, atomically (a reader never sees half a suite)."""
    write_json(path, [s.to_dict() for s in scenarios])

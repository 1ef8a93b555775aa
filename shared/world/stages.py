"""The stage registry: which simulator packages the shared core can run on, found by name.

A stage package (``arl.stage1_2d``, ``arl.stage2_3d``) exposes ``STAGE``, a
:class:`StageSpec` saying what the shared core needs to know about its arm
without importing its simulator: the dimension, the joint count and limits,
the reach used to validate goals, default start and workspace, the sizes of
its generated scenes, a forward kinematics function for scenario generation,
and how to build its :class:`~arl.shared.world.contract.World`.

Nothing in ``arl.shared`` names a stage. A stage is registered by one line,
an entry point of the group ``arl.stages`` in the package's ``pyproject.toml``
(how the built-in stages are found)::

    [project.entry-points."arl.stages"]
    2d = "arl.stage1_2d:STAGE"

or, for a stage that is not installed (a test stage, a notebook), by one call::

    register_stage("toy", "my_package.toy_stage:STAGE")

Either way the spec is imported on first use (``get_stage``), as gymnasium
resolves an env's ``entry_point``.
"""

from __future__ import annotations

import importlib
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import metadata
from typing import Any, Callable, Sequence

import numpy as np
from arl.shared.errors import ToolkitError

#: the entry-point group that installed packages register their stages in
ENTRY_POINT_GROUP = "arl.stages"


@dataclass(frozen=True)
class SceneSizes:
    """A stage's generated scenes of the narrow family (start near home, goal near the start).

    The wide family (any start, any reachable goal) uses the task's own ranges, the same on every
    stage (:mod:`arl.shared.task.suites`); these are the sizes the narrow family was drawn with.
    """

    radius: tuple[float, float]
    """Range of obstacle radii (m)."""
    speed: tuple[float, float]
    """Range of moving obstacles' speeds (m/s)."""
    goal_distance: dict[str, tuple[float, float]]
    """Scene kind -> range of the start-to-goal distance as a fraction of the arm's reach."""
    wall: str = "row"
    """How a wall of three static obstacles is laid across the path: "row" (discs side by side across
    it, half way along) or "shield" (a triangle of overlapping spheres just before the goal: a concave
    bowl the straight path runs into)."""


@dataclass(frozen=True)
class StageSpec:
    """What the shared core knows about one stage's arm."""

    name: str
    """Stage name as written in scenario files (``"2d"`` or ``"3d"``)."""
    dim: int
    """Workspace dimension."""
    n_joints: int
    """Number of arm joints (length of ``start_joints``)."""
    reach: float
    """Largest distance (m) from ``base`` the end effector can reach."""
    base: tuple[float, ...]
    """Position (m) of the arm's base; reach is measured from here."""
    joint_low: tuple[float, ...]
    """Lower joint limits (rad); ``-inf`` where the joint is unlimited."""
    joint_high: tuple[float, ...]
    """Upper joint limits (rad)."""
    default_start_joints: tuple[float, ...]
    """Start configuration when a scenario gives none."""
    workspace_low: tuple[float, ...]
    """Default workspace box, low corner (m)."""
    workspace_high: tuple[float, ...]
    """Default workspace box, high corner (m)."""
    env_id: str | None
    """Gymnasium id of this stage's env (registered by ``import arl.shared``); None registers none."""
    make_world: Callable[..., Any]
    """``make_world(**world_kwargs) -> World``."""
    link_points: Callable[[np.ndarray], np.ndarray]
    """Forward kinematics ``q -> (k, dim)`` joint/end-effector points, for generators."""
    scenes: SceneSizes
    """Obstacle sizes, speeds, goal distances and the wall's shape of the stage's narrow scene family."""
    control_period: float = 0.05
    """Seconds of one control step of the stage's world (its default); obstacle paths are sampled at it."""
    link_radius: float = 0.0
    """Half-thickness (m) of the arm links, used when checking start clearance."""
    ee_radius: float | None = None
    """Half-thickness (m) of the arm around the end-effector point, by which the MPC (which plans for
    that point) inflates the obstacles; None: ``link_radius`` (all links equally thick, as in 2D)."""
    render_modes: tuple[str, ...] = ("rgb_array",)
    """Render modes the stage's world supports."""
    extra_checks: Callable[[Any], list[tuple[str, str]]] = field(default=lambda scenario: [])
    """Stage-specific scenario checks returning ``(field, problem)`` pairs."""
    goal_radii: tuple[float, float] | None = None
    """Distances (m) from ``base`` between which generated goals lie; None: 0.25 to 0.92 x ``reach``."""
    goal_margin: float = 0.05
    """Generated goals stay this far (m) inside the workspace box (e.g. to keep them off the floor)."""
    elbow_joint: int = 1
    """Index of the joint whose sign picks the elbow side (which way the arm bends), for the
    configuration option (``arl.shared.control.options.configuration_target``)."""
    link_radii: Callable[[], Sequence[float]] | None = None
    """Per-segment capsule radii (m), the base segment first and one more, the hand (a ball round the
    end effector), last; computed on demand (3D: measured on the collision meshes). None:
    ``link_radius`` for every segment. The planner's collision model (``arl.shared.control.planner``)."""
    floor: float | None = None
    """Height (m) of a floor the links other than the base must stay above; None: no floor (2D)."""
    start_contact: Callable[[Sequence[float]], str | None] = field(default=lambda start_joints: None)
    """Why the arm at a start pose touches the stage's surroundings (a short sentence), or None; a
    generated scene must start clear (``arl.shared.task.feasibility.rejection_reason``). 3D: a link
    in the floor."""

    @property
    def reachable_radii(self) -> tuple[float, float]:
        """Distances (m) from ``base`` between which generated goals lie (``goal_radii`` or its default)."""
        return self.goal_radii or (0.25 * self.reach, 0.92 * self.reach)


_REGISTERED: dict[str, str] = {}


def register_stage(name: str, entry_point: str) -> None:
    """Make stage ``name`` the ``STAGE``-like attribute at ``"package.module:attribute"``, loaded on first use."""
    if not name or ":" not in entry_point:
        raise ToolkitError(f"stage {name!r}: the entry point {entry_point!r} must read 'module:attribute'")
    _REGISTERED[name] = entry_point
    _load.cache_clear()


@lru_cache(maxsize=1)
def _entry_points() -> dict[str, str]:
    return {ep.name: ep.value for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _known() -> dict[str, str]:
    return {**_entry_points(), **_REGISTERED}


def importing(name: str) -> bool:
    """True while the module of stage ``name`` is being imported and has not yet defined its spec.

    A stage package imports this core before it can build its ``STAGE``, so a
    program whose first import is the stage package (``import arl.stage1_2d``)
    reaches :mod:`arl.shared` with that stage half made.
    """
    module_name, _, attribute = _known()[name].partition(":")
    module = sys.modules.get(module_name)
    return module is not None and not hasattr(module, attribute)


def available_stages() -> list[str]:
    """The registered stage names, sorted."""
    return sorted(_known())


@lru_cache(maxsize=None)
def _load(name: str) -> StageSpec:
    module_name, _, attribute = _known()[name].partition(":")
    try:
        spec = getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as err:
        raise ToolkitError(f"stage {name!r}: cannot load {_known()[name]!r} ({err})") from None
    if not isinstance(spec, StageSpec) or spec.name != name:
        raise ToolkitError(f"stage {name!r}: {_known()[name]!r} is not the StageSpec of a stage named {name!r}")
    return spec


def get_stage(name: str) -> StageSpec:
    """The :class:`StageSpec` of stage ``name``; a :class:`ToolkitError` names the known ones."""
    if not isinstance(name, str) or name not in _known():
        known = ", ".join(available_stages()) or "none (install the toolkit: pip install -e .)"
        raise ToolkitError(f"unknown stage {name!r}; known stages: {known}")
    return _load(name)

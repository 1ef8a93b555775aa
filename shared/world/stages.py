"""Registry of simulator stages.

A stage package (``arl.stage1_2d``, later ``arl.stage2_3d``) exposes ``STAGE``, a
:class:`StageSpec` saying what the shared core needs to know about its arm
without importing its simulator: the dimension, the joint count and limits,
the reach used to validate goals, default start and workspace, a forward
kinematics function for scenario generation, and how to build its
:class:`~arl.shared.world.contract.World`.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np
from arl.shared.errors import ToolkitError

#: stage name -> package that defines ``STAGE``
STAGE_PACKAGES = {"2d": "arl.stage1_2d", "3d": "arl.stage2_3d"}
#: stage name -> gymnasium id (registered by ``import arl.shared``)
ENV_IDS = {"2d": "ARL/PlanarArmReach-v0", "3d": "ARL/KukaReach-v0"}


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
    env_id: str
    """Gymnasium id of this stage's env."""
    make_world: Callable[..., Any]
    """``make_world(**world_kwargs) -> World``."""
    link_points: Callable[[np.ndarray], np.ndarray]
    """Forward kinematics ``q -> (k, dim)`` joint/end-effector points, for generators."""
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


def available_stages() -> list[str]:
    return sorted(STAGE_PACKAGES)


def get_stage(name: str) -> StageSpec:
    """The :class:`StageSpec` of stage ``name``; a :class:`ToolkitError` names the known ones."""
    if name not in STAGE_PACKAGES:
        raise ToolkitError(f"unknown stage {name!r}; known stages: {', '.join(available_stages())}")
    return importlib.import_module(STAGE_PACKAGES[name]).STAGE

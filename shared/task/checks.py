"""Checks of a scenario that need the stage's world: is the task possible as it starts?

:func:`arl.shared.task.scenario.parse_scenario` checks each value on its own
(types, finite numbers, ranges). Two mistakes only show against the arm's real
shape, and both end an episode at its first step with a collision that says
nothing about the controller:

* the arm at its start pose already touching an obstacle: the surface distance
  from the world's own link capsules to the obstacle is <= 0 (the measurement
  of the scene generators, :class:`arl.shared.task.feasibility.ArmProbe`);
* the goal covered by an obstacle: no point within ``delta_goal`` of the goal
  keeps the end effector's radius clear of it, so the goal cannot be reached
  without touching (the generators' "covered" rule, at the start).

A third, the arm touching the stage's own surroundings (3D: a link in the
floor), is said but not refused (:func:`start_touching`).

:func:`contact_problems` lists the first two as ``(field, problem)`` pairs;
:func:`check_contact` turns them into one :class:`~arl.shared.errors.ScenarioError`
line naming the file, the scenario and the field, or, when contact is allowed
(``arl evaluate --allow-contact``), into warnings for the caller to show.
"""

from __future__ import annotations

import numpy as np
from arl.shared.errors import ScenarioError
from arl.shared.task.feasibility import ArmProbe
from arl.shared.task.scenario import Scenario
from arl.shared.world.stages import get_stage


def contact_problems(scenario: Scenario, delta_goal: float = 0.05) -> list[tuple[str, str]]:
    """``(field, problem)`` for each obstacle touching the arm at the start pose or covering the goal."""
    s = scenario.resolved()
    if not s.obstacles:
        return []
    spec = get_stage(s.stage)
    centres = np.array([o.position for o in s.obstacles], dtype=float)
    radii = np.array([o.radius for o in s.obstacles], dtype=float)
    problems = []
    gaps = ArmProbe.distances(s.stage, s.start_joints, centres, radii)
    for j, gap in enumerate(gaps):
        if gap <= 0.0:
            problems.append((f"obstacles[{j}]", f"touches the arm at its start pose (start_joints; surface "
                                                f"distance {gap:.3f} m): the episode would begin in a collision"))
    ee_radius = spec.ee_radius if spec.ee_radius is not None else spec.link_radius
    goal = np.asarray(s.goal, dtype=float)
    for j, (centre, radius) in enumerate(zip(centres, radii)):
        distance = float(np.linalg.norm(centre - goal))
        if distance <= radius + ee_radius - delta_goal:
            problems.append(("goal", f"{list(s.goal)} is inside obstacles[{j}] (centre {distance:.3f} m away, "
                                     f"radius {radius:g} m): the end effector cannot reach it without touching"))
    return problems


def _line(source: str, index: int, scenario: Scenario, fieldname: str, problem: str) -> str:
    """One problem as the line that names the file, the scenario and the field."""
    return f"{source}: scenario {scenario.name!r} (#{index}): field {fieldname!r}: {problem}"


def start_touching(suite: list[Scenario], source: str) -> list[str]:
    """A line for each scenario whose arm starts touching the stage's own surroundings
    (``StageSpec.start_contact``; 3D: a link in the floor).

    The generators never draw such a start (:func:`arl.shared.task.feasibility.rejection_reason`).
    A suite written by hand may hold one, and it still runs: at ``none`` the first
    command lifts the link out before the contact counts. The caller shows each
    line as a warning.
    """
    lines = []
    for i, scenario in enumerate(suite):
        s = scenario.resolved()
        problem = get_stage(s.stage).start_contact(s.start_joints)
        if problem is not None:
            lines.append(_line(source, i, scenario, "start_joints", f"{problem}; the episode collides on its "
                               "first step wherever a command acts a step late"))
    return lines


def check_contact(suite: list[Scenario], source: str, allow: bool = False,
                  delta_goal: float = 0.05) -> list[str]:
    """Refuse the first scenario of ``suite`` that starts in contact (one line), or with ``allow`` return
    every such problem as a warning line for the caller to show."""
    warnings = []
    for i, scenario in enumerate(suite):
        for fieldname, problem in contact_problems(scenario, delta_goal):
            line = _line(source, i, scenario, fieldname, problem)
            if not allow:
                raise ScenarioError(f"{line}; move it, or pass --allow-contact to run it anyway")
            warnings.append(line)
    return warnings

"""Stage 2: the KUKA LBR iiwa in PyBullet, reaching among moving spheres in 3D.

Only what is specific to PyBullet lives here; the env, reward, options,
controllers and agents are in :mod:`arl.shared`. Every figure of :data:`STAGE`
except the workspace and the start pose is measured on the URDF when this
package is imported (:mod:`arl.stage2_3d.kinematics`): the joint limits
(``getJointInfo``), the shoulder that reach is measured from, the reach
(0.901 m), the smallest reach (0.329 m) and the link thickness used to keep
generated obstacles off the arm.

Scenario checks beyond the shared ones (joint count and limits, reach,
workspace): a goal below the floor or inside the smallest reach, and a start
pose that puts a joint below the floor. A generated scene must also start with
no link's collision mesh in the floor (:func:`start_contact`).
"""

from __future__ import annotations

import os

import numpy as np


def _import_pybullet_quietly() -> None:
    """Import pybullet with file descriptor 2 closed off: it prints its build time to stderr on import,
    which would break the CLI's one-line error rule for anything that touches the 3D stage."""
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        import pybullet  # noqa: F401
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


_import_pybullet_quietly()

from arl.shared import register_env  # noqa: E402
from arl.shared.world.stages import SceneSizes, StageSpec  # noqa: E402
from arl.stage2_3d import kinematics  # noqa: E402
from arl.stage2_3d.kinematics import FLOOR  # noqa: E402
from arl.stage2_3d.world import WORKSPACE_HIGH, WORKSPACE_LOW, display_available  # noqa: E402

_shoulder, _reach = kinematics.shoulder_and_reach()
_min_reach = kinematics.min_reach()


def _make_world(**kwargs):
    from arl.stage2_3d.world import KukaPhysicsConfig, KukaWorld

    render_mode = kwargs.pop("render_mode", None)
    return KukaWorld(KukaPhysicsConfig(**kwargs), render_mode=render_mode)


def _extra_checks(scenario) -> list[tuple[str, str]]:
    """The 3D-only problems, as ``(field, problem)`` pairs."""
    problems = []
    goal = list(scenario.goal)
    if goal[2] < FLOOR:
        problems.append(("goal", f"{goal} is below the floor (z = {goal[2]} < {FLOOR})"))
    r = float(np.linalg.norm(np.subtract(goal, _shoulder)))
    if r < _min_reach:
        problems.append(("goal", f"{goal} is {r:.3f} m from the shoulder, inside the smallest reach of "
                                 f"{_min_reach:.3f} m (the elbow cannot fold that far)"))
    if scenario.start_joints is not None:
        lowest = float(kinematics.link_points(np.asarray(scenario.start_joints))[1:, 2].min())
        if lowest < FLOOR:
            problems.append(("start_joints", f"puts a joint of the arm below the floor (z = {lowest:.3f})"))
    return problems


def start_contact(start_joints) -> str | None:
    """Why the arm at ``start_joints`` touches the floor (a short sentence), or None.

    The joints above the floor, a link's body may still reach into it; such a
    start collides on the first step wherever a command acts a step late. The
    test is the lowest vertex of the links' collision meshes, which is where
    PyBullet's contact starts.
    """
    depth = [float(hull[:, 2].min()) for hull in kinematics.model().link_hull_points(start_joints)[1:]]
    link = int(np.argmin(depth))
    if depth[link] < FLOOR:
        return f"link {link + 1} of the arm starts in the floor (its lowest point at z = {depth[link]:.4f})"
    return None


STAGE = StageSpec(
    name="3d",
    dim=3,
    n_joints=kinematics.N_JOINTS,
    reach=_reach,
    base=tuple(float(x) for x in _shoulder),
    joint_low=tuple(float(x) for x in kinematics.model().joint_low),
    joint_high=tuple(float(x) for x in kinematics.model().joint_high),
    default_start_joints=kinematics.HOME,
    workspace_low=WORKSPACE_LOW,
    workspace_high=WORKSPACE_HIGH,
    env_id="ARL/KukaReach-v0",
    make_world=_make_world,
    link_points=kinematics.link_points,
    # the narrow scene family: the KUKA's workspace is smaller and its links thicker (capsule radii
    # 0.05-0.14 m), so its obstacles are smaller and slower; a wall is a shield before the goal
    scenes=SceneSizes(radius=(0.06, 0.09), speed=(0.06, 0.15),
                      goal_distance={"open": (0.2, 0.6), "blocker": (0.35, 0.7), "wall": (0.4, 0.75),
                                     "crossing": (0.35, 0.7), "three-moving": (0.35, 0.7),
                                     "collision-course": (0.3, 0.7)},
                      wall="shield"),
    link_radius=kinematics.link_radius(),
    ee_radius=kinematics.hand_radius(),
    # the GUI only where it can open; gymnasium's check_env tries every declared mode
    render_modes=("rgb_array", "human") if display_available() else ("rgb_array",),
    extra_checks=_extra_checks,
    # 0.1 m clear of the folded-elbow dead zone and of the outer rim; goals >= 0.15 m above the floor
    goal_radii=(_min_reach + 0.1, 0.92 * _reach),
    goal_margin=0.1,
    # the iiwa's elbow is its fourth joint (HOME bends it to -1.5 rad)
    elbow_joint=3,
    link_radii=kinematics.link_radii,
    floor=FLOOR,
    start_contact=start_contact,
)

# the gymnasium id, also where this package is a program's first import (arl.shared skips a stage
# whose STAGE does not exist yet)
register_env(STAGE)

"""Stage 1: a top-down planar 3-link arm simulated with pymunk.

Only what is specific to pymunk lives here; the env, reward, options,
controllers and agents are in :mod:`arl.shared`. The arm's constants (link lengths
and radius, joint limits, workspace) are defined once, in
:mod:`arl.stage1_2d.kinematics`.
"""

from __future__ import annotations

from arl.shared import register_env
from arl.shared.world.stages import SceneSizes, StageSpec
from arl.stage1_2d.kinematics import (
    HOME,
    JOINT_HIGH,
    JOINT_LOW,
    LINK_LENGTHS,
    LINK_RADIUS,
    WORKSPACE_HIGH,
    WORKSPACE_LOW,
    link_points,
)


def _make_world(**kwargs):
    from arl.stage1_2d.world import PlanarArmConfig, PlanarArmWorld

    render_mode = kwargs.pop("render_mode", None)
    return PlanarArmWorld(PlanarArmConfig(**kwargs), render_mode=render_mode)


STAGE = StageSpec(
    name="2d",
    dim=2,
    n_joints=3,
    reach=float(sum(LINK_LENGTHS)),
    base=(0.0, 0.0),
    joint_low=JOINT_LOW,
    joint_high=JOINT_HIGH,
    default_start_joints=HOME,
    workspace_low=WORKSPACE_LOW,
    workspace_high=WORKSPACE_HIGH,
    env_id="ARL/PlanarArmReach-v0",
    make_world=_make_world,
    link_points=link_points,
    # the narrow scene family: obstacle radii and speeds, start-to-goal distances (fractions of the reach)
    scenes=SceneSizes(radius=(0.07, 0.11), speed=(0.08, 0.20),
                      goal_distance={"open": (0.2, 0.6), "blocker": (0.4, 0.9), "wall": (0.5, 1.0),
                                     "crossing": (0.4, 0.9), "three-moving": (0.4, 0.9),
                                     "collision-course": (0.3, 0.8)},
                      wall="row"),
    link_radius=LINK_RADIUS,
)

# the gymnasium id, also where this package is a program's first import (arl.shared skips a stage
# whose STAGE does not exist yet)
register_env(STAGE)

"""Stage 1: a top-down planar 3-link arm simulated with pymunk.

Only what is specific to pymunk lives here; the env, reward, options,
controllers and agents are in :mod:`shared`.
"""

from __future__ import annotations

from shared.world.stages import StageSpec
from stage1_2d.kinematics import LINK_LENGTHS, link_points

JOINT_LIMIT = 2.8


def _make_world(**kwargs):
    from stage1_2d.world import PlanarArmConfig, PlanarArmWorld

    render_mode = kwargs.pop("render_mode", None)
    return PlanarArmWorld(PlanarArmConfig(**kwargs), render_mode=render_mode)


STAGE = StageSpec(
    name="2d",
    dim=2,
    n_joints=3,
    reach=float(sum(LINK_LENGTHS)),
    base=(0.0, 0.0),
    joint_low=(-float("inf"), -JOINT_LIMIT, -JOINT_LIMIT),
    joint_high=(float("inf"), JOINT_LIMIT, JOINT_LIMIT),
    default_start_joints=(0.3, 1.0, 0.8),
    workspace_low=(-1.3, -1.3),
    workspace_high=(1.3, 1.3),
    env_id="ARL/PlanarArmReach-v0",
    make_world=_make_world,
    link_points=link_points,
    link_radius=0.02,
)

"""ARL Toolkit core: everything that does not depend on which simulator runs the arm.

Importing :mod:`arl.shared` registers the gymnasium id of every registered stage
(``ARL/PlanarArmReach-v0`` for the pymunk arm, ``ARL/KukaReach-v0`` for the
KUKA; :mod:`arl.shared.world.stages`) with :class:`arl.shared.task.env.EnvConfig`'s
defaults and no time limit of gymnasium's own: episodes end by the env's rules.
"""

import gymnasium as gym
from arl.shared.world.stages import StageSpec, available_stages, get_stage, importing

__version__ = "0.1.0"


def register_env(stage: StageSpec) -> None:
    """Register ``stage.env_id`` with gymnasium (once): ``ArmReachEnv`` of that stage, no time limit."""
    if stage.env_id is not None and stage.env_id not in gym.registry:
        gym.register(id=stage.env_id, entry_point="arl.shared.task.env:ArmReachEnv", kwargs={"stage": stage.name},
                     max_episode_steps=None)


for _stage in available_stages():
    if not importing(_stage):  # a stage package imported first registers itself once its STAGE exists
        register_env(get_stage(_stage))

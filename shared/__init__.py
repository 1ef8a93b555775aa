"""ARL Toolkit core: everything that does not depend on which simulator runs the arm.

Importing :mod:`shared` registers the gymnasium ids of every stage
(``ARL/PlanarArmReach-v0`` for the pymunk arm).
"""

import gymnasium as gym

from shared.world.stages import ENV_IDS

__version__ = "0.1.0"

for _stage, _env_id in ENV_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point="shared.task.env:ArmReachEnv", kwargs={"stage": _stage},
                     max_episode_steps=None)

"""ARL Toolkit core: everything that does not depend on which simulator runs the arm.

Importing :mod:`arl.shared` registers the gymnasium ids of every stage
(``ARL/PlanarArmReach-v0`` for the pymunk arm, ``ARL/KukaReach-v0`` for the
KUKA) with :class:`arl.shared.task.env.EnvConfig`'s defaults and no time limit of
gymnasium's own: episodes end by the env's rules (a scenario's 400 steps).
"""

import gymnasium as gym
from arl.shared.world.stages import ENV_IDS

__version__ = "0.1.0"

for _stage, _env_id in ENV_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point="arl.shared.task.env:ArmReachEnv", kwargs={"stage": _stage},
                     max_episode_steps=None)

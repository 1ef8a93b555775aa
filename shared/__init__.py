"""ARL Toolkit core: everything that does not depend on which simulator runs the arm.

Importing :mod:`arl.shared` registers the gymnasium id of every registered stage
(``ARL/PlanarArmReach-v0`` for the pymunk arm, ``ARL/KukaReach-v0`` for the
KUKA; :mod:`arl.shared.world.stages`) with :class:`arl.shared.task.env.EnvConfig`'s
defaults and no time limit of gymnasium's own: episodes end by the env's rules.
"""

import gymnasium as gym
from arl.shared.world.stages import available_stages, get_stage

__version__ = "0.1.0"

for _stage in available_stages():
    _env_id = get_stage(_stage).env_id
    if _env_id is not None and _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point="arl.shared.task.env:ArmReachEnv", kwargs={"stage": _stage},
                     max_episode_steps=None)

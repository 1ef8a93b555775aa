"""ARL Toolkit core: everything that does not depend on which simulator runs the arm.

Importing :mod:`shared` registers the gymnasium ids of every stage
(``ARL/PlanarArmReach-v0`` for the pymunk arm, ``ARL/KukaReach-v0`` for the
KUKA), with :class:`shared.task.env.EnvConfig`'s defaults and episodes of at
most 200 control steps: a reach takes 15-40, and a failed episode cut at 200
instead of the scenarios' 400 leaves twice as many resets (goals seen) per
training step.
"""

import gymnasium as gym

from shared.world.stages import ENV_IDS

__version__ = "0.1.0"

#: control steps after which the registered ids truncate an episode (gymnasium's TimeLimit)
MAX_EPISODE_STEPS = 200

for _stage, _env_id in ENV_IDS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point="shared.task.env:ArmReachEnv", kwargs={"stage": _stage},
                     max_episode_steps=MAX_EPISODE_STEPS)

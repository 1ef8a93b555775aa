"""Which gymnasium ids a run may open: nothing a file names is imported.

``gym.make("pkg.module:Name-v0")`` imports ``pkg.module`` before it looks the
name up, so an ``env_id`` read from a checkpoint or a config file could run
any code on the machine. Here an id is opened only when it is

* registered with gymnasium already (``Pendulum-v1``, ``ARL/PlanarArmReach-v0``:
  code that is installed and imported is trusted), or
* trusted for this process by :func:`trust_env_ids`: the ids a user typed on
  the command line (``arl train --env ID``, and ``--allow-env ID`` on the
  commands that read checkpoints). Typing ``--env mymodule:MyEnv-v0`` is a
  deliberate choice; reading it from a file is not, so resuming or evaluating
  such a run needs ``--allow-env mymodule:MyEnv-v0``.

:func:`check_env_id` runs before gymnasium sees an id, wherever one is read
(:func:`arl.shared.runs.checkpoints.read_checkpoint`, ``arl train --config``)
and again in :func:`arl.shared.runs.vector_env.make_env`.
"""

from __future__ import annotations

import gymnasium as gym

from arl.shared.errors import ToolkitError

_trusted: set[str] = set()


def trust_env_ids(env_ids) -> None:
    """Let this process open ``env_ids`` (typed by the user) even when they name a module to import.

    The list replaces any earlier one: each command trusts exactly what it was given.
    """
    _trusted.clear()
    _trusted.update(str(env_id) for env_id in env_ids or ())


def check_env_id(env_id, source: str) -> None:
    """A one-line :class:`ToolkitError` naming ``source`` unless ``env_id`` (None: a stage run) may be opened."""
    if env_id is None or env_id in _trusted:
        return
    if not isinstance(env_id, str):
        raise ToolkitError(f"{source}: env_id must be a gymnasium id (a string), got {type(env_id).__name__}")
    if ":" in env_id:
        module = env_id.split(":", 1)[0]
        raise ToolkitError(f"{source}: env_id {env_id!r} names the Python module {module!r}, which gymnasium "
                           "would import; a file cannot choose code to run. If you trust it, pass "
                           f"--allow-env {env_id}")
    if env_id not in gym.registry:
        raise ToolkitError(f"{source}: env_id {env_id!r} is not a registered gymnasium id; install and import "
                           f"the package that registers it, or pass --allow-env {env_id}")

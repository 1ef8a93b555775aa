"""The controller registry: names -> import strings, resolved on use (like gymnasium's ``entry_point``).

Nothing registers as a side effect of an import, and asking for ``greedy`` never
imports cvxpy (the MPC) or torch (the learned agents)::

    controller = make_controller("mpc", dim=2)          # imports arl.shared.control.hybrid now

Learned controllers (``ppo``, ``ppo-smdp``, ``ppo-smdp-mpc``) need a checkpoint:
``make_controller("ppo-smdp-mpc", 2, checkpoint="runs/...")``.
"""

from __future__ import annotations

import importlib
from typing import Any, Callable

from arl.shared.errors import ToolkitError

#: controller name -> "module:attribute" of its factory ``factory(dim, **kwargs)``
CONTROLLERS: dict[str, str] = {
    "hold": "arl.shared.control.baselines:HoldController",
    "random": "arl.shared.control.baselines:RandomController",
    "greedy": "arl.shared.control.baselines:GreedyController",
    "mpc": "arl.shared.control.hybrid:MPCBaselineController",
    "planner": "arl.shared.control.planner:PlannerController",
    "ppo": "arl.shared.runs.agents:checkpoint_controller",
    "ppo-smdp": "arl.shared.runs.agents:checkpoint_controller",
    "ppo-smdp-mpc": "arl.shared.runs.agents:checkpoint_controller",
}
#: the names that need ``checkpoint=``
LEARNED = ("ppo", "ppo-smdp", "ppo-smdp-mpc")


def resolve(entry_point: str) -> Callable[..., Any]:
    """Import ``"package.module:attribute"`` and return the attribute."""
    module_name, _, attribute = entry_point.partition(":")
    try:
        return getattr(importlib.import_module(module_name), attribute)
    except (ImportError, AttributeError) as err:
        raise ToolkitError(f"cannot load {entry_point!r}: {err}") from None


def register_controller(name: str, entry_point: str) -> None:
    """Make ``make_controller(name, dim, **kwargs)`` build ``resolve(entry_point)(dim, **kwargs)``."""
    if ":" not in entry_point:
        raise ToolkitError(f"entry point {entry_point!r} for controller {name!r} must read 'module:attribute'")
    CONTROLLERS[name] = entry_point


def controller_names() -> list[str]:
    return sorted(CONTROLLERS)


def make_controller(name: str, dim: int, **kwargs):
    """Build controller ``name`` for a ``dim``-dimensional stage; a one-line error for unknown names."""
    if name not in CONTROLLERS:
        raise ToolkitError(f"unknown controller {name!r}; known: {', '.join(controller_names())}")
    factory = resolve(CONTROLLERS[name])
    if name in LEARNED:
        return factory(dim, algo=name, **kwargs)
    kwargs.pop("checkpoint", None)
    return factory(dim, **kwargs)

#: the training presets by name (built by :data:`arl.shared.runs.config.PRESETS`); here so that the CLI can list
#: them without importing torch
PRESET_NAMES = ("quick", "standard", "paper")

"""Behaviour cloning of the options policy: the learning half of the warm start before PPO.

    L_BC(theta) = - mean over demonstrated (s, o, a, d) of log pi_theta(o, a, d | s)        (eq. 5)

The demonstrations themselves (scenes run under fixed option sequences) are made by
:mod:`arl.shared.runs.demonstrations`; this module only fits a policy to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from arl.shared.config import Section, require

#: the sequences of the default warm start: the goal itself and the four Move to Configuration turns
CONFIGURATION_SEQUENCES = ("goal", "configuration++", "configuration+-", "configuration-+", "configuration--")
#: the detours: Move to Waypoint to a point beside the goal, on one side of the line from the end effector
DETOUR_SEQUENCES = ("detour-left", "detour-right", "detour-over", "detour-under")
#: the detours a planar arm has: the other two leave its plane
PLANAR_DETOURS = ("detour-left", "detour-right")


@dataclass
class ImitationConfig(Section):
    """The warm start before PPO (options agents): demonstrations and behaviour cloning."""

    scenes: int = 0
    """Training scenes run under every fixed option sequence and cloned before PPO starts; 0: no warm start.
    The options agents only: flat PPO has no macro-actions to demonstrate and trains as if it were 0."""
    epochs: int = 100
    """Passes of behaviour cloning over the labelled decisions."""
    learning_rate: float = 1e-3
    """Adam step size of behaviour cloning."""
    batch_size: int = 256
    """Decisions per behaviour-cloning step."""
    sequences: tuple[str, ...] = CONFIGURATION_SEQUENCES
    """The fixed option sequences each scene is run under (:mod:`arl.shared.runs.demonstrations`): ``goal``
    and the four ``configuration<base><elbow>`` turns, and the detours ``detour-left``, ``detour-right`` and
    (3D) ``detour-over``, ``detour-under``: Move to Waypoint past the obstacles on that side of the straight
    path first."""

    def __post_init__(self):
        for name, least in (("scenes", 0), ("epochs", 1), ("batch_size", 1)):
            value = getattr(self, name)
            require(isinstance(value, int) and not isinstance(value, bool) and value >= least, name,
                    f"must be a whole number >= {least}, got {value!r}")
        require(math.isfinite(self.learning_rate) and self.learning_rate > 0, "learning_rate",
                f"must be a number > 0, got {self.learning_rate}")
        known = CONFIGURATION_SEQUENCES + DETOUR_SEQUENCES
        require(not isinstance(self.sequences, str) and len(self.sequences) >= 1
                and all(isinstance(n, str) and n in known for n in self.sequences)
                and len(set(self.sequences)) == len(self.sequences), "sequences",
                f"must be a list of distinct names from {', '.join(known)}, got {self.sequences!r}")
        self.sequences = tuple(self.sequences)


def behaviour_clone(agent, observations: np.ndarray, decisions: np.ndarray, config, seed: int) -> list[float]:
    """Fit the options policy to ``decisions`` at ``observations``: minimise ``L_BC`` (module docstring).

    The observation normaliser first takes in the demonstrations' observations. The parameters' log-stds
    are left as they are: a demonstration's parameters are exact, and fitting them would only shrink the
    exploration PPO starts from. Returns the mean loss of each epoch.
    """
    agent.obs_rms.update(observations)
    obs = torch.as_tensor(agent.obs_rms.normalize(observations))
    target = torch.as_tensor(decisions, dtype=torch.float32)
    policy = agent.policy
    weights = [p for name, p in policy.named_parameters() if name != "log_stds"]
    optimizer = torch.optim.Adam(weights, lr=config.learning_rate)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(config.epochs):
        order, total = torch.randperm(len(obs), generator=generator), 0.0
        for start in range(0, len(obs), config.batch_size):
            batch = order[start:start + config.batch_size]
            log_prob, _, _ = policy.evaluate(obs[batch], target[batch])
            loss = -log_prob.mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
        losses.append(total / len(obs))
    agent.weights_changed()
    return losses

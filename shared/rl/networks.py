"""The neural networks of the agents (paper section V, "Neural Network Architecture").

Two policies share one interface, so one PPO update trains both::

    action, logp, value = policy.act(obs)                 # rollout (no grad), numpy-free torch
    logp, entropy, value = policy.evaluate(obs, action)   # update (with grad)
    value = policy.value(obs)

* :class:`ActorCritic` - the flat PPO agent: a Gaussian policy over the env's
  Box action with a state-independent learned ``log_std`` (CleanRL's
  ``ppo_continuous_action``). By default actor and critic are separate
  MLPs 128-128 with tanh (the usual continuous-control choice; the paper gives
  sizes only for the options network), stored side by side so one batched
  matmul evaluates both (:class:`StackedLinear`). ``shared_backbone``/``activation``/
  ``tanh_mean`` switch it to the options network's layout, which the
  SMDP-reduces-to-PPO test uses.
* :class:`OptionsActorCritic` - the paper's hierarchical actor-critic for the
  SMDP agent, layer by layer as published, plus the duration policy of eq. (5).

:class:`RunningMeanStd` is the observation normaliser (Welford / Chan et al.'s
parallel update); its statistics travel in every checkpoint.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from arl.shared.rl.fast import StackedLinear
from torch import nn

LOG_2PI = math.log(2.0 * math.pi)
ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


# -- observation normaliser ---------------------------------------------------------------
def _numpy(x) -> np.ndarray:
    """A float64 array from a saved statistic (checkpoints store arrays as tensors)."""
    return (x.numpy() if isinstance(x, torch.Tensor) else np.asarray(x)).astype(np.float64)


class RunningMeanStd:
    """Running mean and variance of a stream of vectors (parallel Welford update).

    ``normalize(x) = clip((x - mean) / sqrt(var + eps), -clip, clip)``. ``update``
    merges a batch with Chan et al.'s formula, so batches of any size give the
    same statistics as one-by-one updates.
    """

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, eps: float = 1e-8):
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = 1e-4  # SB3/CleanRL's prior count: avoids a division by zero on the first batch
        self.clip = clip
        self.eps = eps

    def update(self, batch: np.ndarray) -> None:
        batch = np.asarray(batch, dtype=np.float64).reshape(-1, *self.mean.shape)
        b_mean, b_var, b_count = batch.mean(axis=0), batch.var(axis=0), batch.shape[0]
        delta = b_mean - self.mean
        total = self.count + b_count
        self.mean = self.mean + delta * b_count / total
        m2 = self.var * self.count + b_var * b_count + delta**2 * self.count * b_count / total
        self.var = m2 / total
        self.count = total

    def normalize(self, x: np.ndarray) -> np.ndarray:
        out = (x - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(out, -self.clip, self.clip).astype(np.float32)

    def state_dict(self) -> dict:
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count,
                "clip": self.clip, "eps": self.eps}

    def load_state_dict(self, state: dict) -> None:
        self.mean = _numpy(state["mean"])
        self.var = _numpy(state["var"])
        self.count = float(state["count"])
        self.clip = float(state.get("clip", self.clip))
        self.eps = float(state.get("eps", self.eps))


class IdentityNormalizer:
    """Stands in for :class:`RunningMeanStd` when observation normalisation is off."""

    def update(self, batch: np.ndarray) -> None:
        pass

    def normalize(self, x: np.ndarray) -> np.ndarray:
        return np.asarray(x, dtype=np.float32)

    def state_dict(self) -> dict:
        return {}

    def load_state_dict(self, state: dict) -> None:
        pass


# -- building blocks ----------------------------------------------------------------------
def layer_init(layer: nn.Linear, std: float = math.sqrt(2), bias: float = 0.0,
               orthogonal: bool = True) -> nn.Linear:
    """Orthogonal weights with gain ``std`` and constant bias (PPO's "implementation detail")."""
    if orthogonal:
        nn.init.orthogonal_(layer.weight, std)
        nn.init.constant_(layer.bias, bias)
    return layer


def mlp(sizes: list[int], activation: str, orthogonal: bool, last_activation: bool = True) -> nn.Sequential:
    """Linear-act-Linear-act... over ``sizes``; the last activation is optional."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(layer_init(nn.Linear(sizes[i], sizes[i + 1]), orthogonal=orthogonal))
        if last_activation or i < len(sizes) - 2:
            layers.append(ACTIVATIONS[activation]())
    return nn.Sequential(*layers)


def gaussian_log_prob(x: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log N(x; mean, exp(log_std)^2) summed over the last axis (diagonal Gaussian)."""
    z = (x - mean) * torch.exp(-log_std)
    return (-0.5 * z * z - log_std - 0.5 * LOG_2PI).sum(-1)


def gaussian_entropy(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, summed over the last axis: sum(log_std + 0.5 log(2 pi e))."""
    return (log_std + 0.5 * (LOG_2PI + 1.0)).sum(-1)


# -- flat PPO -----------------------------------------------------------------------------
class ActorCritic(nn.Module):
    """Gaussian actor-critic for a Box action: ``a ~ N(mu(s), exp(log_std)^2)``, ``V(s)``.

    Shapes: ``obs (B, obs_dim)``, ``action (B, act_dim)``, ``logp/entropy/value (B,)``.

    Layout: the actor and critic MLPs are separate networks stored side by side
    (:class:`StackedLinear`, index 0 the actor, 1 the critic): ``bodies`` are the
    hidden layers, ``heads`` the output layers, where the actor's head gives the
    ``act_dim`` means and the critic's gives V(s) in its first column (the others
    are zero padding). Each is initialised as its own ``nn.Linear`` would be, in
    the order actor body, critic body, actor head, critic head. With
    ``shared_backbone`` one MLP feeds both heads (plain Linear layers).
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...] = (128, 128),
                 activation: str = "tanh", orthogonal_init: bool = True, log_std_init: float = 0.0,
                 shared_backbone: bool = False, tanh_mean: bool = False):
        super().__init__()
        self.shared_backbone = shared_backbone
        self.tanh_mean = tanh_mean
        self.act_dim = act_dim
        sizes = [obs_dim, *hidden]
        if shared_backbone:
            self.backbone = mlp(sizes, activation, orthogonal_init)
        else:
            actor, critic = mlp(sizes, activation, orthogonal_init), mlp(sizes, activation, orthogonal_init)
        # small actor gain: the initial policy is close to N(0, exp(log_std_init)), CleanRL's 0.01
        actor_head = layer_init(nn.Linear(hidden[-1], act_dim), std=0.01, orthogonal=orthogonal_init)
        critic_head = layer_init(nn.Linear(hidden[-1], 1), std=1.0, orthogonal=orthogonal_init)
        if shared_backbone:
            self.actor_head, self.critic_head = actor_head, critic_head
        else:
            self.bodies = nn.Sequential(*[StackedLinear([a, c]) if isinstance(a, nn.Linear) else a
                                          for a, c in zip(actor, critic)])
            self.heads = StackedLinear([actor_head, critic_head])
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def _outputs(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The actor's mean (before ``tanh_mean``) and the critic's V(s)."""
        if obs.dim() == 1:
            mean, value = self._outputs(obs[None])
            return mean[0], value[0]
        if self.shared_backbone:
            h = self.backbone(obs)
            return self.actor_head(h), self.critic_head(h).squeeze(-1)
        out = self.heads(self.bodies(obs))
        return out[0, :, :self.act_dim], out[1, :, 0]

    def _mean_value(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, value = self._outputs(obs)
        return (torch.tanh(mean) if self.tanh_mean else mean), value

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self._outputs(obs)[1]

    def act(self, obs: torch.Tensor, deterministic: bool = False, generator: torch.Generator | None = None):
        """Sample (or take the mean of) the policy: returns ``action, logp, value``."""
        mean, value = self._mean_value(obs)
        if deterministic:
            action = mean
        else:
            noise = torch.randn(mean.shape, generator=generator)
            action = mean + noise * torch.exp(self.log_std)
        return action, gaussian_log_prob(action, mean, self.log_std), value

    def numpy_snapshot(self):
        """A numpy copy of the current weights for fast rollouts (:class:`arl.shared.rl.fast.NumpyActorCritic`)."""
        from arl.shared.rl.fast import NumpyActorCritic

        return NumpyActorCritic(self)

    def evaluate(self, obs: torch.Tensor, action: torch.Tensor):
        """``log pi(a|s)``, entropy and ``V(s)`` for a batch (the PPO update's forward pass)."""
        mean, value = self._mean_value(obs)
        log_std = self.log_std.expand_as(mean)
        return gaussian_log_prob(action, mean, log_std), gaussian_entropy(log_std), value


# -- the paper's hierarchical options network ----------------------------------------------
def factorised_log_prob(option_logp: torch.Tensor, action_logp: torch.Tensor,
                        duration_logp: torch.Tensor) -> torch.Tensor:
    """Eq. (5): ``log pi(o, a, d | s) = log pi_o(o|s) + log pi_a(a|s, o) + log pi_d(d|s, o)``.

    The paper factorises the policy into an action and a duration policy,
    ``pi(a, d | s) = pi_a(a|s) pi_d(d|s)``; with options the action policy is
    itself the option choice times that option's parameter policy. All ``(B,)``.
    """
    return option_logp + action_logp + duration_logp


class OptionsActorCritic(nn.Module):
    """The paper's hierarchical actor-critic (section V) with the duration policy of eq. (5).

    =====================  ====================================================  ==============
    part                   layers (as published)                                 output
    =====================  ====================================================  ==============
    backbone               Linear(state,128)-ReLU-Linear(128,128)-ReLU            h (128)
    actor head, option o   Linear(128, param_dim)-Tanh                           mean of param
    log_stds               parameter (num_options, param_dim)                    std of param
    critic head, option o  Linear(128, 1)                                        V_o(s)
    option selector        Linear(state,64)-ReLU-Linear(64,num_options)          logits of o
    duration head (ours)   Linear(128, num_options * max_duration) on h          logits of d|o
    =====================  ====================================================  ==============

    The paper names pi_d(d|s) but not its layers; here it is a linear head on the
    shared backbone whose row for the chosen option gives a categorical over
    d = 1..max_duration, i.e. pi_d(d|s, o).

    A decision is ``(o, param, d)``, stored as one float vector
    ``[o, param_1..param_P, d]`` (continuous mode) or ``[o, d]`` (discrete mode,
    where every option uses its default parameter and the Gaussian heads are
    unused). Its log-probability factorises as eq. (5) with the option choice::

        log pi(o, a, d | s) = log pi_o(o|s) + log pi_a(a|s,o) + log pi_d(d|s,o)

    and the entropy (the bonus's) is the sum of the option's and the duration's at the chosen option.

    The state value is the selector-weighted mean of the option critics,
    ``V(s) = sum_o pi_o(o|s) V_o(s)`` with the weights detached (the value
    loss trains the critics, never the selector). With one option, ``V = V_0``.
    """

    def __init__(self, obs_dim: int, param_dim: int, num_options: int = 2, max_duration: int = 8,
                 continuous: bool = True, orthogonal_init: bool = True, log_std_init: float = 0.0,
                 default_bias: float = 0.0):
        super().__init__()
        self.param_dim = param_dim
        self.num_options = num_options
        self.max_duration = max_duration
        self.continuous = continuous
        o = orthogonal_init
        self.backbone = mlp([obs_dim, 128, 128], "relu", o)
        self.actor_heads = nn.ModuleList(
            nn.Sequential(layer_init(nn.Linear(128, param_dim), std=0.01, orthogonal=o), nn.Tanh())
            for _ in range(num_options))
        self.log_stds = nn.Parameter(torch.full((num_options, param_dim), float(log_std_init)))
        self.critic_heads = nn.ModuleList(layer_init(nn.Linear(128, 1), std=1.0, orthogonal=o)
                                          for _ in range(num_options))
        self.selector = nn.Sequential(layer_init(nn.Linear(obs_dim, 64), orthogonal=o), nn.ReLU(),
                                      layer_init(nn.Linear(64, num_options), std=0.01, orthogonal=o))
        self.duration_head = layer_init(nn.Linear(128, num_options * max_duration), std=0.01, orthogonal=o)
        if default_bias:
            # the untrained policy decides option 0 with parameter 0 (OptionsConfig.default_bias): every
            # parameter mean starts at tanh(0) = 0, and the selector leans to option 0 by this logit
            with torch.no_grad():
                for head in self.actor_heads:
                    head[0].weight.zero_()
                self.selector[-1].bias[0] = default_bias

    @property
    def action_size(self) -> int:
        """Length of the stored decision vector ``[o, (param...), d]``."""
        return 2 + (self.param_dim if self.continuous else 0)

    def _heads(self, obs: torch.Tensor):
        h = self.backbone(obs)
        means = torch.stack([head(h) for head in self.actor_heads], dim=1)          # (B, K, P)
        values = torch.cat([head(h) for head in self.critic_heads], dim=1)           # (B, K)
        option_logits = self.selector(obs)                                           # (B, K)
        duration_logits = self.duration_head(h).view(-1, self.num_options, self.max_duration)
        return means, values, option_logits, duration_logits

    @staticmethod
    def _state_value(values: torch.Tensor, option_logp: torch.Tensor) -> torch.Tensor:
        return (torch.exp(option_logp).detach() * values).sum(-1)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        _, values, option_logits, _ = self._heads(obs)
        return self._state_value(values, torch.log_softmax(option_logits, -1))

    def _decision_log_prob(self, means, option_logp, duration_logits, option, param, duration_index):
        """Eq. (5) with the option choice; returns ``logp`` and the entropy of the choices, both ``(B,)``.

        The entropy (what PPO's entropy bonus raises) is the option's and the duration's, the two
        categorical choices. The parameter's Gaussian is left out: its log-stds do not depend on the state
        and the parameters are clipped to [-1, 1], so a bonus on it only widens it, at no cost.
        """
        rows = torch.arange(option.shape[0])
        entropy = -(torch.exp(option_logp) * option_logp).sum(-1)
        d_logp = torch.log_softmax(duration_logits[rows, option], -1)                 # (B, D)
        entropy = entropy - (torch.exp(d_logp) * d_logp).sum(-1)
        param_logp = torch.zeros_like(entropy)
        if self.continuous:
            param_logp = gaussian_log_prob(param, means[rows, option], self.log_stds[option])
        return factorised_log_prob(option_logp[rows, option], param_logp, d_logp[rows, duration_index]), entropy

    def act(self, obs: torch.Tensor, deterministic: bool = False, generator: torch.Generator | None = None):
        """Sample a decision (or take the modes): returns ``decision (B, action_size), logp, value``."""
        means, values, option_logits, duration_logits = self._heads(obs)
        option_logp = torch.log_softmax(option_logits, -1)
        rows = torch.arange(obs.shape[0])
        if deterministic:
            option = option_logits.argmax(-1)
            d_index = duration_logits[rows, option].argmax(-1)
        else:
            option = torch.multinomial(torch.exp(option_logp), 1, generator=generator).squeeze(-1)
            d_probs = torch.softmax(duration_logits[rows, option], -1)
            d_index = torch.multinomial(d_probs, 1, generator=generator).squeeze(-1)
        parts = [option.unsqueeze(-1).float()]
        param = None
        if self.continuous:
            mean = means[rows, option]
            if deterministic:
                param = mean
            else:
                param = mean + torch.randn(mean.shape, generator=generator) * torch.exp(self.log_stds[option])
            parts.append(param)
        parts.append((d_index + 1).unsqueeze(-1).float())
        logp, _ = self._decision_log_prob(means, option_logp, duration_logits, option, param, d_index)
        return torch.cat(parts, -1), logp, self._state_value(values, option_logp)

    def numpy_rollout_snapshot(self):
        """The decision sampler in numpy, for the env copies (:class:`arl.shared.rl.fast.NumpyOptionsActorCritic`)."""
        from arl.shared.rl.fast import NumpyOptionsActorCritic

        return NumpyOptionsActorCritic(self)

    def evaluate(self, obs: torch.Tensor, decision: torch.Tensor):
        """``log pi(o,a,d|s)`` (eq. 5), entropy and ``V(s)`` for stored decisions."""
        means, values, option_logits, duration_logits = self._heads(obs)
        option_logp = torch.log_softmax(option_logits, -1)
        option = decision[:, 0].long()
        d_index = decision[:, -1].long() - 1
        param = decision[:, 1:1 + self.param_dim] if self.continuous else None
        logp, entropy = self._decision_log_prob(means, option_logp, duration_logits, option, param, d_index)
        return logp, entropy, self._state_value(values, option_logp)

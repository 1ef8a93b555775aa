"""The fast paths of the networks, behind one seam: stacked layers and numpy samplers.

What a student reads first is :mod:`arl.shared.rl.networks`: the torch
networks, layer by layer as the paper gives them. This module holds what makes
them cheap to run, and nothing else:

* :class:`StackedLinear` keeps ``n`` same-input Linear layers in one weight
  ``(n, in, out)`` and evaluates them with one batched matmul: flat PPO's
  actor and critic are two such stacks, which makes its update ~15 % faster
  (``arl bench throughput``);
* :class:`NumpyActorCritic` and :class:`NumpyOptionsActorCritic` are the two
  policies' forward passes in numpy, for the rollout: a batch-1 forward costs
  a few tens of microseconds in torch and a few in numpy, needs no gradient,
  and pickles without torch into the env copies' processes.

``tests/test_networks.py`` checks that each fast path computes what its torch
network computes: the same actions' log-probabilities, values and modes.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

LOG_2PI = math.log(2.0 * math.pi)


class StackedLinear(nn.Module):
    """``n`` Linear layers of one input size evaluated as one batched matmul: ``y[k] = x[k] @ W[k] + b[k]``.

    Built from ``n`` initialised ``nn.Linear`` layers (so they keep their own
    init): ``weight (n, in, out)`` holds layer k's ``nn.Linear.weight``
    transposed, ``bias (n, 1, out)`` its bias, and a layer with fewer than ``out``
    outputs is padded with zero columns (they never get a gradient, so they stay
    zero). ``x`` is ``(n, B, in)``, or ``(B, in)`` for the same input to every layer.
    Flat PPO's actor and critic are two such stacks (:class:`ActorCritic`): one
    ``baddbmm`` instead of two ``addmm`` per layer, forward and backward, which
    makes its update ~15 % faster (``benchmarks/bench_throughput.py``).
    """

    def __init__(self, layers: list[nn.Linear]):
        super().__init__()
        out = max(layer.out_features for layer in layers)
        weight = torch.zeros(len(layers), layers[0].in_features, out)
        bias = torch.zeros(len(layers), 1, out)
        with torch.no_grad():
            for k, layer in enumerate(layers):
                weight[k, :, :layer.out_features] = layer.weight.T
                bias[k, 0, :layer.out_features] = layer.bias
        self.weight = nn.Parameter(weight)
        self.bias = nn.Parameter(bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.expand(self.weight.shape[0], -1, -1)
        return torch.baddbmm(self.bias, x, self.weight)


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


def _numpy_layers(seq) -> list:
    """``[weight^T, bias, activation or None]`` per Linear (or StackedLinear) of a torch Sequential (Tanh or
    ReLU after it)."""
    out = []
    for m in seq:
        if isinstance(m, nn.Linear):
            out.append([m.weight.detach().numpy().T.copy(), m.bias.detach().numpy().copy(), None])
        elif isinstance(m, StackedLinear):   # already (n, in, out) and (n, 1, out)
            out.append([m.weight.detach().numpy().copy(), m.bias.detach().numpy().copy(), None])
        else:
            out[-1][2] = np.tanh if isinstance(m, nn.Tanh) else _relu
    return out


def _log_softmax(x: np.ndarray) -> np.ndarray:
    x = x - x.max(axis=-1, keepdims=True)
    return x - np.log(np.exp(x).sum(axis=-1, keepdims=True))


class NumpyActorCritic:
    """The same forward pass as :class:`~arl.shared.rl.networks.ActorCritic` in numpy, for the rollout.

    A batch-1 MLP forward costs ~36 us in torch and ~8 us in numpy on this
    machine (timeit of one 128-128 forward, batch 1), and the rollout needs no gradients; the update
    still runs in torch. Refresh the snapshot after every update. The stacked
    layers stay stacked: ``(B, in) @ (2, in, out)`` evaluates actor and critic in one call.
    """

    def __init__(self, net):
        layers = _numpy_layers
        self.shared = net.shared_backbone
        self.act_dim = net.act_dim
        if self.shared:
            self.body = layers(net.backbone)
            self.actor_head = layers([net.actor_head])[0]
            self.critic_head = layers([net.critic_head])[0]
        else:
            self.body = layers(net.bodies)
            self.heads = layers([net.heads])[0]
            self.critic_body = [[w[1], b[1], f] for w, b, f in self.body]   # the critic alone, for value()
            self.critic_head = [self.heads[0][1][:, :1], self.heads[1][1][:, :1], None]
        self.tanh_mean = net.tanh_mean
        self.log_std = net.log_std.detach().numpy().astype(np.float64).copy()
        self.std = np.exp(self.log_std)

    @staticmethod
    def _run(x, layers):
        for w, b, act in layers:
            x = x @ w + b
            if act is not None:
                x = act(x)
        return x

    def act(self, obs: np.ndarray, deterministic: bool, rng: np.random.Generator):
        h = self._run(obs, self.body)
        if self.shared:
            w, b, _ = self.actor_head
            mean = h @ w + b
            w, b, _ = self.critic_head
            value = (h @ w + b)[:, 0]
        else:
            w, b, _ = self.heads
            out = h @ w + b
            mean, value = out[0, :, :self.act_dim], out[1, :, 0]
        if self.tanh_mean:
            mean = np.tanh(mean)
        if deterministic:
            action = mean
            logp = (-self.log_std - 0.5 * LOG_2PI).sum() * np.ones(mean.shape[0])
        else:
            noise = rng.standard_normal(mean.shape)
            action = mean + noise * self.std
            logp = (-0.5 * noise * noise - self.log_std - 0.5 * LOG_2PI).sum(-1)
        return action.astype(np.float32), logp.astype(np.float32), value

    def value(self, obs: np.ndarray) -> np.ndarray:
        hc = self._run(obs, self.body if self.shared else self.critic_body)
        w, b, _ = self.critic_head
        return (hc @ w + b)[:, 0]


class NumpyOptionsActorCritic:
    """:meth:`OptionsActorCritic.act` in numpy: the same decision distribution, logp (eq. 5) and V(s).

    For the async env copies, which sample one decision at a time in their own
    processes (``arl.shared.runs.copies``): a batch-1 forward of the options
    network costs a few hundred us in torch (five heads) and a few tens in numpy,
    and it pickles without torch. It samples from a numpy Generator (inverse CDF
    for the option and the duration), so its draws differ from torch's for the
    same seed; the serial loop keeps the torch path and its numbers.
    """

    def __init__(self, net):
        self.k, self.p, self.d = net.num_options, net.param_dim, net.max_duration
        self.continuous = net.continuous
        self.backbone = _numpy_layers(net.backbone)
        self.selector = _numpy_layers(net.selector)
        heads = [_numpy_layers(head)[0] for head in net.actor_heads]
        self.actor_w = np.concatenate([w for w, _, _ in heads], axis=1)
        self.actor_b = np.concatenate([b for _, b, _ in heads])
        critics = [_numpy_layers([head])[0] for head in net.critic_heads]
        self.critic_w = np.concatenate([w for w, _, _ in critics], axis=1)
        self.critic_b = np.concatenate([b for _, b, _ in critics])
        self.duration_w, self.duration_b, _ = _numpy_layers([net.duration_head])[0]
        self.log_stds = net.log_stds.detach().numpy().astype(np.float64).copy()
        self.stds = np.exp(self.log_stds)

    def _heads(self, obs: np.ndarray):
        h = NumpyActorCritic._run(obs, self.backbone)
        means = np.tanh(h @ self.actor_w + self.actor_b).reshape(-1, self.k, self.p)
        values = h @ self.critic_w + self.critic_b
        option_logp = _log_softmax(NumpyActorCritic._run(obs, self.selector))
        duration_logp = _log_softmax((h @ self.duration_w + self.duration_b).reshape(-1, self.k, self.d))
        return means, values, option_logp, duration_logp

    @staticmethod
    def _sample(logp: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One index per row of ``logp`` (B, n), drawn from exp(logp) by inverse CDF."""
        cdf = np.cumsum(np.exp(logp), axis=-1)
        u = rng.random(logp.shape[0]) * cdf[:, -1]
        return np.minimum((cdf < u[:, None]).sum(-1), logp.shape[-1] - 1)

    def act(self, obs: np.ndarray, deterministic: bool, rng: np.random.Generator):
        means, values, option_logp, duration_logp = self._heads(np.asarray(obs, dtype=np.float64))
        rows = np.arange(obs.shape[0])
        option = option_logp.argmax(-1) if deterministic else self._sample(option_logp, rng)
        d_logp = duration_logp[rows, option]
        d_index = d_logp.argmax(-1) if deterministic else self._sample(d_logp, rng)
        logp = option_logp[rows, option] + d_logp[rows, d_index]
        parts = [option[:, None].astype(np.float64)]
        if self.continuous:
            mean, log_std = means[rows, option], self.log_stds[option]
            noise = np.zeros_like(mean) if deterministic else rng.standard_normal(mean.shape)
            parts.append(mean + noise * self.stds[option])
            logp = logp + (-0.5 * noise * noise - log_std - 0.5 * LOG_2PI).sum(-1)
        parts.append((d_index + 1)[:, None].astype(np.float64))
        value = (np.exp(option_logp) * values).sum(-1)
        return np.concatenate(parts, axis=1).astype(np.float32), logp.astype(np.float32), value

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
    the order actor body, critic body, actor head, critic head. A checkpoint of
    the earlier layout (``actor_body``/``critic_body``/``actor_head``/``critic_head``
    Linear layers) loads into it unchanged (:func:`stack_actor_critic_state`).
    With ``shared_backbone`` one MLP feeds both heads (plain Linear layers).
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
            self.register_load_state_dict_pre_hook(_stack_on_load)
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

    def numpy_snapshot(self) -> NumpyActorCritic:
        """A numpy copy of the current weights for fast rollouts (see :class:`NumpyActorCritic`)."""
        return NumpyActorCritic(self)

    def evaluate(self, obs: torch.Tensor, action: torch.Tensor):
        """``log pi(a|s)``, entropy and ``V(s)`` for a batch (the PPO update's forward pass)."""
        mean, value = self._mean_value(obs)
        log_std = self.log_std.expand_as(mean)
        return gaussian_log_prob(action, mean, log_std), gaussian_entropy(log_std), value


def _stack_on_load(module, state_dict: dict, prefix: str, *args) -> None:
    stack_actor_critic_state(state_dict, prefix)


def stack_actor_critic_state(state_dict: dict, prefix: str = "") -> None:
    """Load hook of :class:`ActorCritic`: a ``state_dict`` of the earlier layout (separate
    ``actor_body``/``critic_body`` MLPs and ``actor_head``/``critic_head`` Linear layers) rewritten
    in place into the stacked one (``bodies``, ``heads``); a stacked ``state_dict`` is left alone."""
    def take(name):
        return state_dict.pop(prefix + name)

    layers = sorted({int(k[len(prefix + "actor_body."):].split(".")[0]) for k in state_dict
                     if k.startswith(prefix + "actor_body.")})
    pairs = [(f"actor_body.{i}", f"critic_body.{i}", f"bodies.{i}") for i in layers]
    if prefix + "actor_head.weight" in state_dict:
        pairs.append(("actor_head", "critic_head", "heads"))
    for actor, critic, stacked in pairs:
        wa, wc = take(actor + ".weight"), take(critic + ".weight")
        ba, bc = take(actor + ".bias"), take(critic + ".bias")
        out = max(wa.shape[0], wc.shape[0])
        weight, bias = torch.zeros(2, wa.shape[1], out), torch.zeros(2, 1, out)
        weight[0, :, :wa.shape[0]], weight[1, :, :wc.shape[0]] = wa.T, wc.T
        bias[0, 0, :ba.shape[0]], bias[1, 0, :bc.shape[0]] = ba, bc
        state_dict[prefix + stacked + ".weight"], state_dict[prefix + stacked + ".bias"] = weight, bias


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


def stack_optimizer_state(opt_state: dict, policy: ActorCritic, saved_names: list[str]) -> dict:
    """An optimizer ``state_dict`` saved with the earlier flat layout, rewritten for the stacked one.

    Adam keeps a state per parameter in parameter order, which is the order of
    the saved policy's ``state_dict`` (``saved_names``): 13 tensors for the
    earlier layout (log_std, actor body, critic body, actor head, critic head),
    fewer stacked. Each per-parameter moment is stacked as its parameter is
    (:func:`stack_actor_critic_state`), so training resumes with the moments it
    had. A state saved with the stacked layout (or any other) is returned unchanged.
    """
    groups = opt_state.get("param_groups", [])
    earlier = any(name.startswith("actor_body.") for name in saved_names)
    if policy.shared_backbone or not earlier or len(groups) != 1 or len(groups[0]["params"]) != len(saved_names):
        return opt_state   # not the earlier layout: the optimizer's own check names any mismatch
    per_param = {saved_names[k]: opt_state["state"][pid] for k, pid in enumerate(groups[0]["params"])
                 if pid in opt_state["state"]}
    names = [name for name, _ in policy.named_parameters()]
    state: dict[int, dict] = {}
    if per_param:
        moments = {key: {name: st[key] for name, st in per_param.items()}
                   for key in next(iter(per_param.values())) if key != "step"}
        for tensors in moments.values():
            stack_actor_critic_state(tensors)
        step = next(iter(per_param.values()))["step"]
        for i, name in enumerate(names):   # a step tensor per parameter: Adam increments each in place
            state[i] = {**{key: tensors[name] for key, tensors in moments.items()},
                        "step": step.clone() if isinstance(step, torch.Tensor) else step}
    return {"state": state, "param_groups": [{**groups[0], "params": list(range(len(names)))}]}


class NumpyActorCritic:
    """The same forward pass as :class:`ActorCritic` in numpy, for the rollout loop.

    A batch-1 MLP forward costs ~36 us in torch and ~8 us in numpy on this
    machine (timeit of one 128-128 forward, batch 1), and the rollout needs no gradients; the update
    still runs in torch. Refresh the snapshot after every update. The stacked
    layers stay stacked: ``(B, in) @ (2, in, out)`` evaluates actor and critic in one call.
    """

    def __init__(self, net: ActorCritic):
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

    and the entropy is the sum of the three entropies at the chosen option.

    The state value is the selector-weighted mean of the option critics,
    ``V(s) = sum_o pi_o(o|s) V_o(s)`` with the weights detached (the value
    loss trains the critics, never the selector). With one option, ``V = V_0``.
    """

    def __init__(self, obs_dim: int, param_dim: int, num_options: int = 2, max_duration: int = 8,
                 continuous: bool = True, orthogonal_init: bool = True, log_std_init: float = 0.0):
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
        """Eq. (5) with the option choice; returns ``logp`` and the entropy, both ``(B,)``."""
        rows = torch.arange(option.shape[0])
        entropy = -(torch.exp(option_logp) * option_logp).sum(-1)
        d_logp = torch.log_softmax(duration_logits[rows, option], -1)                 # (B, D)
        entropy = entropy - (torch.exp(d_logp) * d_logp).sum(-1)
        param_logp = torch.zeros_like(entropy)
        if self.continuous:
            log_std = self.log_stds[option]
            param_logp = gaussian_log_prob(param, means[rows, option], log_std)
            entropy = entropy + gaussian_entropy(log_std)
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

    def numpy_rollout_snapshot(self) -> NumpyOptionsActorCritic:
        """The decision sampler in numpy, for the async env copies (``arl.shared.runs.async_copies``)."""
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


class NumpyOptionsActorCritic:
    """:meth:`OptionsActorCritic.act` in numpy: the same decision distribution, logp (eq. 5) and V(s).

    For the async env copies, which sample one decision at a time in their own
    processes (``arl.shared.runs.async_copies``): a batch-1 forward of the options
    network costs a few hundred us in torch (five heads) and a few tens in numpy,
    and it pickles without torch. It samples from a numpy Generator (inverse CDF
    for the option and the duration), so its draws differ from torch's for the
    same seed; the serial loop keeps the torch path and its numbers.
    """

    def __init__(self, net: OptionsActorCritic):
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

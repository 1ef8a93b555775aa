"""Proximal Policy Optimization (paper section IV-B).

Background
----------
PPO improves a stochastic policy with several epochs of minibatch gradient
steps on one batch of experience, keeping the new policy close to the one that
collected it by clipping the probability ratio.

Key equations
-------------
    r_t(theta) = pi_theta(a_t|s_t) / pi_theta_old(a_t|s_t)
    L^CLIP     = E_t[ min(r_t A_t, clip(r_t, 1-eps, 1+eps) A_t) ]           (2)
    A_t        = sum_l (gamma lambda)^l delta_{t+l}                          (3)
    delta_t    = r_t + gamma V(s_{t+1}) - V(s_t)                            (4)

    loss = -L^CLIP + vf_coef * 0.5 (V(s_t) - R_t)^2 - ent_coef * H[pi(.|s_t)]

Pseudocode (the same shape as :mod:`arl.shared.rl.smdp`; the loop is in :mod:`arl.shared.runs.training`)
------------------------------------------------------------------------------------------
    for each update:
        collect n_steps x num_envs transitions into a RolloutBuffer      (buffer)
        A, R = gae(rewards, values, dones, V(s_last))                     (eqs. 3-4)
        for epoch in 1..n_epochs: for each minibatch:                      (update)
            loss = clipped_surrogate_loss + value_loss - entropy bonus    (eq. 2)
            Adam step on loss (gradient norm clipped)

You should know
---------------
* Episodes cut by a time limit are not failures: the loop adds
  ``gamma * V(final_obs)`` to the last reward, so GAE can treat every episode
  end as terminal.
* The usual implementation details (Huang et al., "The 37 implementation
  details of PPO") are switches of :class:`PPOConfig`, all on by default except
  learning-rate annealing and reward scaling.
* :func:`ppo_update` takes any policy with ``evaluate(obs, action) -> (logp,
  entropy, value)``: the flat :class:`~arl.shared.rl.networks.ActorCritic` and the
  SMDP :class:`~arl.shared.rl.networks.OptionsActorCritic` go through the same code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch
from arl.shared.config import Section, require
from arl.shared.rl.imitation import ImitationConfig
from arl.shared.rl.networks import ACTIVATIONS, ActorCritic, IdentityNormalizer, RunningMeanStd


@dataclass
class PPOConfig(Section):
    """PPO hyperparameters; defaults are the paper's (section V, "Training Configuration")."""

    learning_rate: float = 3e-4
    """Adam step size (paper: 3e-4)."""
    batch_size: int = 64
    """Minibatch size (paper: 64 for PPO, 128 for PPO+SMDP)."""
    n_epochs: int = 10
    """Passes over each rollout (paper: 10)."""
    gamma: float = 0.99
    """Discount factor (paper: 0.99)."""
    gae_lambda: float = 0.95
    """GAE lambda, eq. (3) (paper: 0.95)."""
    ent_coef: float = 0.01
    """Entropy bonus weight (paper: 0.01)."""
    clip_coef: float = 0.2
    """Clipping epsilon of eq. (2) (paper: 0.2)."""
    vf_coef: float = 0.5
    """Value-loss weight (not in the paper; CleanRL/SB3 default)."""
    norm_adv: bool = True
    """Normalise advantages to zero mean, unit std per minibatch."""
    max_grad_norm: float = 0.5
    """Clip the global gradient norm to this value; 0 disables."""
    orthogonal_init: bool = True
    """Orthogonal weight init (gain sqrt 2, 0.01 for the actor head, 1 for the critic head)."""
    normalize_obs: bool = True
    """Standardise observations with running statistics (saved in checkpoints)."""
    normalize_reward: bool = False
    """Divide rewards by the running std of the discounted return (training only)."""
    anneal_lr: bool = False
    """Decay the learning rate linearly to 0 over the run."""
    clip_vloss: bool = False
    """Clip the value update like the policy (PPO2's value clipping)."""
    target_kl: float | None = None
    """Stop an update's epochs early once approx-KL exceeds this; None never stops."""
    hidden: tuple[int, ...] = (128, 128)
    """Hidden layer sizes of the flat actor and critic MLPs."""
    activation: str = "tanh"
    """Hidden activation of the flat MLPs: "tanh" (default) or "relu"."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy."""
    imitation: ImitationConfig = field(default_factory=ImitationConfig)
    """Demonstrations cloned into the options policy before PPO starts (off unless ``scenes`` > 0)."""

    def __post_init__(self):
        for name in ("learning_rate", "clip_coef"):
            value = getattr(self, name)
            require(math.isfinite(value) and value > 0, name, f"must be a number > 0, got {value}")
        for name in ("ent_coef", "vf_coef", "max_grad_norm"):
            value = getattr(self, name)
            require(math.isfinite(value) and value >= 0, name, f"must be a number >= 0, got {value}")
        for name in ("gamma", "gae_lambda"):
            value = getattr(self, name)
            require(0.0 <= value <= 1.0, name, f"must be in [0, 1], got {value}")
        for name in ("batch_size", "n_epochs"):
            value = getattr(self, name)
            require(value >= 1, name, f"must be >= 1, got {value}")
        require(self.target_kl is None or (math.isfinite(self.target_kl) and self.target_kl > 0), "target_kl",
                f"must be null or a number > 0, got {self.target_kl}")
        require(len(self.hidden) >= 1 and all(int(h) >= 1 for h in self.hidden), "hidden",
                f"must be one or more layer sizes >= 1, e.g. [128, 128], got {list(self.hidden)}")
        require(self.activation in ACTIVATIONS, "activation",
                f"must be one of {', '.join(ACTIVATIONS)}, got {self.activation!r}")
        require(math.isfinite(self.log_std_init), "log_std_init", f"must be a number, got {self.log_std_init}")


# -- the equations -----------------------------------------------------------------------
def gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, last_value: np.ndarray,
        gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation, eqs. (3)-(4).

    ``delta_t = r_t + gamma V(s_{t+1}) (1 - done_t) - V(s_t)`` and
    ``A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}``.

    Shapes: ``rewards, values, dones`` are ``(T, ...)`` (``...`` = envs),
    ``last_value`` is ``V(s_T)`` with shape ``(...)``; ``done_t`` means the
    episode ended after step ``t``. Returns ``(advantages, returns)`` with
    ``returns = advantages + values`` (the value targets).
    """
    T = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float64)
    last = np.zeros_like(last_value, dtype=np.float64)
    for t in reversed(range(T)):
        next_value = last_value if t == T - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        delta = rewards[t] + gamma * next_value * nonterminal - values[t]
        last = delta + gamma * lam * nonterminal * last
        adv[t] = last
    return adv, adv + values


def clipped_surrogate_loss(logp: torch.Tensor, old_logp: torch.Tensor, advantages: torch.Tensor,
                           clip_coef: float, ratio: torch.Tensor | None = None) -> torch.Tensor:
    """The negated clipped surrogate objective of eq. (2): ``-E[min(r A, clip(r, 1-eps, 1+eps) A)]``.

    ``r = exp(logp - old_logp)``; pass ``ratio`` when it is already computed."""
    if ratio is None:
        ratio = torch.exp(logp - old_logp)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip_coef, 1.0 + clip_coef) * advantages
    return -torch.min(unclipped, clipped).mean()


def value_loss(values: torch.Tensor, returns: torch.Tensor, old_values: torch.Tensor | None = None,
               clip_coef: float | None = None) -> torch.Tensor:
    """``0.5 E[(V(s) - R)^2]``; with ``clip_coef`` the PPO2 clipped variant (max of both errors)."""
    err = (values - returns) ** 2
    if clip_coef is not None and old_values is not None:
        clipped = old_values + torch.clamp(values - old_values, -clip_coef, clip_coef)
        err = torch.max(err, (clipped - returns) ** 2)
    return 0.5 * err.mean()


def explained_variance(pred: np.ndarray, target: np.ndarray) -> float:
    """``1 - Var[target - pred] / Var[target]``: 1 is a perfect critic, <= 0 no better than a constant."""
    var = np.var(target)
    return float("nan") if var == 0 else float(1.0 - np.var(target - pred) / var)


# -- buffer ------------------------------------------------------------------------------
class RolloutBuffer:
    """Preallocated numpy storage for one rollout of ``n_steps`` x ``num_envs`` decisions.

    ``durations`` holds how many primitive steps each decision lasted (all 1
    for flat PPO; the SMDP agent's tau). ``valid`` marks the entries collected
    (False after a copy has used its step budget: the last rollout of a run can
    be shorter); the update uses valid entries only.
    """

    def __init__(self, n_steps: int, num_envs: int, obs_dim: int, act_dim: int):
        shape = (n_steps, num_envs)
        self.obs = np.zeros((*shape, obs_dim), dtype=np.float32)
        self.actions = np.zeros((*shape, act_dim), dtype=np.float32)
        self.logprobs = np.zeros(shape, dtype=np.float32)
        self.rewards = np.zeros(shape, dtype=np.float64)
        self.dones = np.zeros(shape, dtype=np.float64)
        self.values = np.zeros(shape, dtype=np.float64)
        self.durations = np.ones(shape, dtype=np.float64)
        self.valid = np.ones(shape, dtype=bool)
        self.advantages = np.zeros(shape, dtype=np.float64)
        self.returns = np.zeros(shape, dtype=np.float64)

    def batch(self) -> dict[str, torch.Tensor]:
        """The valid entries of the rollout flattened to ``(N, ...)`` torch tensors for the update."""
        keep = self.valid.reshape(-1)

        def flat(x, dtype=torch.float32):
            return torch.as_tensor(x.reshape(-1, *x.shape[2:])[keep], dtype=dtype)
        return {"obs": flat(self.obs), "actions": flat(self.actions), "logprobs": flat(self.logprobs),
                "advantages": flat(self.advantages), "returns": flat(self.returns),
                "values": flat(self.values)}


# -- update ------------------------------------------------------------------------------
def ppo_losses(policy, mb: dict[str, torch.Tensor], cfg: PPOConfig):
    """Total loss and its parts for one minibatch (the body of the PPO update)."""
    logp, entropy, values = policy.evaluate(mb["obs"], mb["actions"])
    adv = mb["advantages"]
    if cfg.norm_adv and adv.numel() > 1:
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
    logratio = logp - mb["logprobs"]
    ratio = torch.exp(logratio)
    pg_loss = clipped_surrogate_loss(logp, mb["logprobs"], adv, cfg.clip_coef, ratio=ratio)
    v_loss = value_loss(values, mb["returns"], mb["values"], cfg.clip_coef if cfg.clip_vloss else None)
    ent = entropy.mean()
    loss = pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * ent
    with torch.no_grad():
        excess = ratio - 1.0
        approx_kl = (excess - logratio).mean()  # Schulman's unbiased k3 estimator
        clip_frac = (excess.abs() > cfg.clip_coef).float().mean()
    return loss, {"policy_loss": pg_loss.detach(), "value_loss": v_loss.detach(), "entropy": ent.detach(),
                  "approx_kl": approx_kl, "clip_fraction": clip_frac}


def ppo_update(policy, optimizer: torch.optim.Optimizer, batch: dict[str, torch.Tensor], cfg: PPOConfig,
               generator: torch.Generator | None = None) -> dict[str, float]:
    """``n_epochs`` passes of shuffled minibatches over ``batch``; returns mean diagnostics."""
    n = batch["obs"].shape[0]
    sums: dict[str, float] = {}
    count = 0
    params = [p for group in optimizer.param_groups for p in group["params"]]
    for _ in range(cfg.n_epochs):
        order = torch.randperm(n, generator=generator)
        kls = []
        for start in range(0, n, cfg.batch_size):
            idx = order[start:start + cfg.batch_size]
            mb = {k: v[idx] for k, v in batch.items()}
            loss, stats = ppo_losses(policy, mb, cfg)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.max_grad_norm:
                torch.nn.utils.clip_grad_norm_(params, cfg.max_grad_norm)
            optimizer.step()
            for k, v in stats.items():
                sums[k] = sums.get(k, 0.0) + float(v)
            kls.append(float(stats["approx_kl"]))
            count += 1
        if cfg.target_kl is not None and np.mean(kls) > cfg.target_kl:
            break
    out = {k: v / max(count, 1) for k, v in sums.items()}
    out["explained_variance"] = explained_variance(batch["values"].numpy(), batch["returns"].numpy())
    return out


class RewardScaler:
    """Divides rewards by the running std of the discounted return (SB3's VecNormalize rule).

    For an SMDP transition of ``tau`` steps the return is discounted by ``gamma^tau``.
    """

    def __init__(self, num_envs: int, gamma: float):
        self.rms = RunningMeanStd(())
        self.ret = np.zeros(num_envs)
        self.gamma = gamma

    def __call__(self, rewards: np.ndarray, dones: np.ndarray, durations: np.ndarray | None = None,
                 mask: np.ndarray | None = None):
        """Scaled rewards; with ``mask`` only those copies' returns advance and count (the others'
        entries of the result are meaningless)."""
        discount = self.gamma if durations is None else self.gamma ** durations
        if mask is None:
            self.ret = self.ret * discount + rewards
            self.rms.update(self.ret)
        else:
            self.ret = np.where(mask, self.ret * discount + rewards, self.ret)
            self.rms.update(self.ret[mask])
        self.ret[dones.astype(bool) & (True if mask is None else mask)] = 0.0
        return rewards / np.sqrt(self.rms.var + 1e-8)


# -- the agent ---------------------------------------------------------------------------
class PPOAgent:
    """A policy with its optimizer and observation normaliser: ``act`` for rollouts, ``update`` to learn.

    :class:`arl.shared.rl.smdp.SMDPAgent` has the same shape; only the policy network
    and the advantage function (:meth:`advantages`) differ.
    """

    algo = "ppo"

    def __init__(self, policy: torch.nn.Module, cfg: PPOConfig, obs_dim: int, seed: int = 0):
        self.policy = policy
        self.cfg = cfg
        self.obs_dim = obs_dim
        try:  # the fused CPU kernel is ~20 % faster per step; same algorithm
            self.optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.learning_rate, eps=1e-5, fused=True)
        except (RuntimeError, TypeError):
            self.optimizer = torch.optim.Adam(policy.parameters(), lr=cfg.learning_rate, eps=1e-5)
        self.obs_rms = RunningMeanStd((obs_dim,)) if cfg.normalize_obs else IdentityNormalizer()
        self.generator = torch.Generator().manual_seed(seed)
        self.rng = np.random.default_rng(seed)
        self._snapshot = None  # numpy copy of the weights for rollouts (flat policy only)
        self._rollout_snapshot = None  # the options network's numpy sampler, for the async copies

    def _fast(self):
        if self._snapshot is None and hasattr(self.policy, "numpy_snapshot"):
            self._snapshot = self.policy.numpy_snapshot()
        return self._snapshot

    @classmethod
    def build(cls, obs_dim: int, act_dim: int, cfg: PPOConfig, seed: int = 0) -> PPOAgent:
        torch.manual_seed(seed)
        policy = ActorCritic(obs_dim, act_dim, tuple(cfg.hidden), cfg.activation, cfg.orthogonal_init,
                             cfg.log_std_init)
        return cls(policy, cfg, obs_dim, seed)

    def rollout_sampler(self):
        """The policy's numpy sampler (``act(obs_norm, deterministic, rng)``), picklable: what the async env
        copies sample their own decisions with, or None for a policy without one."""
        fast = self._fast()
        if fast is None and hasattr(self.policy, "numpy_rollout_snapshot"):
            if self._rollout_snapshot is None:
                self._rollout_snapshot = self.policy.numpy_rollout_snapshot()
            fast = self._rollout_snapshot
        return fast

    def act(self, obs_norm: np.ndarray, deterministic: bool = False):
        """Actions, log-probs and values for a batch of already-normalised observations (numpy)."""
        fast = self._fast()
        if fast is not None:  # numpy: no torch context needed (it costs a few us a step)
            return fast.act(obs_norm, deterministic, self.rng)
        with torch.inference_mode():
            action, logp, value = self.policy.act(torch.from_numpy(obs_norm), deterministic, self.generator)
        return action.numpy(), logp.numpy(), value.numpy()

    def value(self, obs_norm: np.ndarray) -> np.ndarray:
        fast = self._fast()
        if fast is not None:
            return fast.value(obs_norm)
        with torch.inference_mode():
            return self.policy.value(torch.from_numpy(obs_norm)).numpy()

    def advantages(self, buf: RolloutBuffer, last_value: np.ndarray) -> None:
        """Fill ``buf.advantages`` and ``buf.returns`` by GAE, eqs. (3)-(4)."""
        buf.advantages[:], buf.returns[:] = gae(buf.rewards, buf.values, buf.dones, last_value,
                                                self.cfg.gamma, self.cfg.gae_lambda)

    def update(self, buf: RolloutBuffer, progress_remaining: float = 1.0) -> dict[str, float]:
        if self.cfg.anneal_lr:
            for group in self.optimizer.param_groups:
                group["lr"] = progress_remaining * self.cfg.learning_rate
        stats = ppo_update(self.policy, self.optimizer, buf.batch(), self.cfg, self.generator)
        self.weights_changed()
        return stats

    def weights_changed(self) -> None:
        """Forget the numpy copies of the weights (rollouts make new ones): call after changing the policy."""
        self._snapshot = self._rollout_snapshot = None

    def state_dict(self) -> dict:
        return {"policy": self.policy.state_dict(), "optimizer": self.optimizer.state_dict(),
                "obs_rms": self.obs_rms.state_dict(), "generator": self.generator.get_state(),
                "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict) -> None:
        self.policy.load_state_dict(state["policy"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.obs_rms.load_state_dict(state["obs_rms"])
        if "generator" in state:
            self.generator.set_state(state["generator"])
        if "rng" in state:
            self.rng.bit_generator.state = state["rng"]
        self._snapshot = self._rollout_snapshot = None

"""The SMDP options agent: PPO over temporally extended actions (paper sections III, IV-C, V).

Background
----------
A decision (option, parameter, duration) lasts ``tau`` primitive steps
(``tau <= d``: the option may end early, :mod:`arl.shared.control.options`). The agent sees
one transition per decision with the discounted reward of eq. (6), and the
next state is ``tau`` steps away, so every discount of GAE becomes
``gamma^tau``. The update itself is PPO's, unchanged (:func:`arl.shared.rl.ppo.ppo_update`).

Key equations
-------------
    pi(a, d | s)   = pi_a(a|s) pi_d(d|s)                                     (5)
    R(s, a, d, s') = sum_{i=0}^{d-1} gamma^i r(s_i, a)                       (6)
    delta_k = R_k + gamma^{tau_k} V(s_{k+1}) - V(s_k)
    A_k     = delta_k + (gamma lambda)^{tau_k} A_{k+1}      (eqs. 3-4 over SMDP transitions)

Pseudocode (the same shape as :mod:`arl.shared.rl.ppo`)
------------------------------------------------
    for each update:
        collect n_steps decisions x num_envs through OptionsWrapper       (buffer)
        A, R = smdp_gae(R_k, V, dones, durations tau_k, V(s_last))
        ppo_update(options network, batch)                                 (update)

You should know
---------------
* With one option and ``max_duration = 1`` every ``tau`` is 1, the option and
  duration log-probabilities are 0, and the agent's losses equal flat PPO's
  exactly (``tests/test_smdp.py`` checks this).
* Timesteps are counted in primitive steps (the sum of ``tau``), so learning
  curves of flat and SMDP agents share their x axis.
"""

from __future__ import annotations

import numpy as np
import torch
from arl.shared.rl.networks import OptionsActorCritic
from arl.shared.rl.ppo import PPOAgent, PPOConfig, RolloutBuffer
from arl.shared.task.reward import smdp_return  # noqa: F401  (eq. 6 lives with the task's reward)


def smdp_gae(rewards: np.ndarray, values: np.ndarray, dones: np.ndarray, durations: np.ndarray,
             last_value: np.ndarray, gamma: float, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """GAE over SMDP transitions: a transition of ``tau`` steps discounts by ``gamma^tau``.

    ``delta_k = R_k + gamma^tau_k V(s_{k+1}) (1 - done_k) - V(s_k)``,
    ``A_k = delta_k + (gamma lambda)^tau_k (1 - done_k) A_{k+1}``.

    Shapes as :func:`arl.shared.rl.ppo.gae` plus ``durations`` ``(T, ...)``; with all
    durations 1 it is exactly :func:`arl.shared.rl.ppo.gae`.
    """
    T = rewards.shape[0]
    adv = np.zeros_like(rewards, dtype=np.float64)
    last = np.zeros_like(last_value, dtype=np.float64)
    for t in reversed(range(T)):
        next_value = last_value if t == T - 1 else values[t + 1]
        nonterminal = 1.0 - dones[t]
        discount = gamma ** durations[t]
        trace = (gamma * lam) ** durations[t]
        delta = rewards[t] + discount * next_value * nonterminal - values[t]
        last = delta + trace * nonterminal * last
        adv[t] = last
    return adv, adv + values


class SMDPAgent(PPOAgent):
    """PPO on the options network; only the advantage estimate differs from :class:`PPOAgent`."""

    algo = "ppo-smdp"

    @classmethod
    def build(cls, obs_dim: int, param_dim: int, cfg: PPOConfig, seed: int = 0, num_options: int = 2,
              max_duration: int = 8, continuous: bool = True, default_bias: float = 0.0) -> SMDPAgent:
        torch.manual_seed(seed)
        policy = OptionsActorCritic(obs_dim, param_dim, num_options, max_duration, continuous,
                                    cfg.orthogonal_init, cfg.log_std_init, default_bias)
        return cls(policy, cfg, obs_dim, seed)

    def advantages(self, buf: RolloutBuffer, last_value: np.ndarray) -> None:
        """Fill ``buf.advantages`` and ``buf.returns`` by SMDP GAE with ``buf.durations``."""
        buf.advantages[:], buf.returns[:] = smdp_gae(buf.rewards, buf.values, buf.dones, buf.durations,
                                                     last_value, self.cfg.gamma, self.cfg.gae_lambda)

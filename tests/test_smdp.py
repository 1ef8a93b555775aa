"""Tests of shared/smdp.py: eq. (6), SMDP GAE, and the reduction to flat PPO."""

import numpy as np
import pytest
import torch
from arl.shared.rl.networks import ActorCritic, OptionsActorCritic
from arl.shared.rl.ppo import PPOAgent, PPOConfig, RolloutBuffer, gae, ppo_losses, ppo_update
from arl.shared.rl.smdp import SMDPAgent, smdp_gae, smdp_return


def test_smdp_return_is_eq6():
    assert smdp_return([1.0, 2.0, 3.0], 0.9) == pytest.approx(1.0 + 0.9 * 2.0 + 0.81 * 3.0)
    assert smdp_return([5.0], 0.5) == 5.0


def test_smdp_gae_with_unit_durations_equals_gae():
    rng = np.random.default_rng(0)
    r, v = rng.normal(size=(8, 2)), rng.normal(size=(8, 2))
    d = (rng.random((8, 2)) < 0.25).astype(float)
    last = rng.normal(size=2)
    a1, r1 = gae(r, v, d, last, 0.99, 0.95)
    a2, r2 = smdp_gae(r, v, d, np.ones_like(r), last, 0.99, 0.95)
    np.testing.assert_array_equal(a1, a2)
    np.testing.assert_array_equal(r1, r2)


def test_smdp_gae_with_variable_durations_hand_computed():
    gamma, lam = 0.9, 0.5
    rewards = np.array([1.0, 2.0, 4.0])
    values = np.array([0.5, 1.0, 3.0])
    durations = np.array([2.0, 3.0, 1.0])
    dones = np.array([0.0, 1.0, 0.0])
    adv, ret = smdp_gae(rewards, values, dones, durations, np.array(2.0), gamma, lam)
    d2 = 4.0 + 0.9 * 2.0 - 3.0                   # tau = 1, bootstraps from last_value
    d1 = 2.0 - 1.0                               # terminal transition (tau = 3): no bootstrap
    d0 = 1.0 + 0.9**2 * 1.0 - 0.5                # tau = 2: gamma^2 V(s_1)
    expected = np.array([d0 + (gamma * lam) ** 2 * d1, d1, d2])
    np.testing.assert_allclose(adv, expected)
    np.testing.assert_allclose(ret, expected + values)
    # the durations matter: flat GAE on the same numbers differs
    assert not np.allclose(gae(rewards, values, dones, np.array(2.0), gamma, lam)[0], adv)


def _mapped_pair(obs_dim=7, act_dim=2):
    """An options network with one option and d_max 1, and a flat ActorCritic with the same weights."""
    torch.manual_seed(3)
    options = OptionsActorCritic(obs_dim, act_dim, num_options=1, max_duration=1, log_std_init=-0.3)
    flat = ActorCritic(obs_dim, act_dim, hidden=(128, 128), activation="relu", shared_backbone=True,
                       tanh_mean=True)
    with torch.no_grad():
        flat.backbone.load_state_dict(options.backbone.state_dict())
        flat.actor_head.load_state_dict(options.actor_heads[0][0].state_dict())
        flat.critic_head.load_state_dict(options.critic_heads[0].state_dict())
        flat.log_std.copy_(options.log_stds[0])
    return options, flat


def _fill(buf_flat, buf_smdp, rng, obs_dim, act_dim):
    T, N = buf_flat.rewards.shape
    obs = rng.normal(size=(T, N, obs_dim)).astype(np.float32)
    act = rng.normal(size=(T, N, act_dim)).astype(np.float32)
    for buf in (buf_flat, buf_smdp):
        buf.obs[:] = obs
        buf.rewards[:] = rng.normal(size=(T, N)) if buf is buf_flat else buf_flat.rewards
        buf.dones[:] = (rng.random((T, N)) < 0.2) if buf is buf_flat else buf_flat.dones
        buf.values[:] = rng.normal(size=(T, N)) if buf is buf_flat else buf_flat.values
        buf.logprobs[:] = rng.normal(size=(T, N)) - 3 if buf is buf_flat else buf_flat.logprobs
    buf_flat.actions[:] = act
    # the decision vector of the SMDP agent is [option 0, param..., duration 1]
    buf_smdp.actions[:] = np.concatenate([np.zeros((T, N, 1)), act, np.ones((T, N, 1))], -1)


def test_smdp_agent_losses_equal_flat_ppo_with_one_option_and_unit_duration():
    obs_dim, act_dim, T, N = 7, 2, 32, 2
    options, flat = _mapped_pair(obs_dim, act_dim)
    # the options agent's entropy bonus covers its choices (option and duration), which one option of
    # one step leave without any: with the bonus off, the two losses are the same
    cfg = PPOConfig(batch_size=16, n_epochs=2, ent_coef=0.0)
    flat_agent = PPOAgent(flat, cfg, obs_dim, seed=5)
    smdp_agent = SMDPAgent(options, cfg, obs_dim, seed=5)
    bf, bs = RolloutBuffer(T, N, obs_dim, act_dim), RolloutBuffer(T, N, obs_dim, act_dim + 2)
    _fill(bf, bs, np.random.default_rng(1), obs_dim, act_dim)
    last = np.random.default_rng(2).normal(size=N)
    flat_agent.advantages(bf, last)
    smdp_agent.advantages(bs, last)       # smdp_gae over durations of 1
    np.testing.assert_array_equal(bf.advantages, bs.advantages)

    batch_f, batch_s = bf.batch(), bs.batch()
    loss_f, stats_f = ppo_losses(flat, batch_f, cfg)
    loss_s, stats_s = ppo_losses(options, batch_s, cfg)
    assert torch.equal(loss_f, loss_s)
    for key in stats_f:
        if key == "entropy":
            assert stats_s[key] == 0.0 and stats_f[key] > 0.0   # no choice left; the Gaussian's is flat PPO's
        else:
            assert torch.equal(stats_f[key], stats_s[key]), key

    # and a whole update (same shuffles) keeps them equal
    out_f = ppo_update(flat, flat_agent.optimizer, batch_f, cfg, torch.Generator().manual_seed(0))
    out_s = ppo_update(options, smdp_agent.optimizer, batch_s, cfg, torch.Generator().manual_seed(0))
    for key in out_f:
        if key != "entropy":
            assert out_f[key] == pytest.approx(out_s[key], rel=1e-5, abs=1e-7), key
    torch.testing.assert_close(flat.actor_head.weight, options.actor_heads[0][0].weight)


def test_options_network_log_prob_is_sum_of_option_param_and_duration_terms():
    torch.manual_seed(0)
    net = OptionsActorCritic(6, 2, num_options=2, max_duration=4)
    obs = torch.randn(5, 6)
    with torch.no_grad():
        decision, logp, value = net.act(obs)
        logp2, entropy, value2 = net.evaluate(obs, decision)
        h = net.backbone(obs)
        o = decision[:, 0].long()
        d = decision[:, -1].long() - 1
        lo = torch.log_softmax(net.selector(obs), -1)[torch.arange(5), o]
        ld = torch.log_softmax(net.duration_head(h).view(5, 2, 4)[torch.arange(5), o], -1)[torch.arange(5), d]
        means = torch.stack([head(h) for head in net.actor_heads], 1)[torch.arange(5), o]
        la = torch.distributions.Normal(means, net.log_stds[o].exp()).log_prob(decision[:, 1:3]).sum(-1)
    torch.testing.assert_close(logp, lo + la + ld)
    torch.testing.assert_close(logp2, logp)
    torch.testing.assert_close(value2, value)
    assert ((decision[:, -1] >= 1) & (decision[:, -1] <= 4)).all()

"""Tests of shared/ppo.py and shared/networks.py: GAE, the clipped loss, the normaliser."""

from pathlib import Path

import numpy as np
import pytest
import torch
from arl.shared.rl.networks import (
    ActorCritic,
    RunningMeanStd,
    gaussian_entropy,
    gaussian_log_prob,
    layer_init,
    mlp,
)
from arl.shared.rl.ppo import (
    PPOAgent,
    PPOConfig,
    clipped_surrogate_loss,
    explained_variance,
    gae,
    ppo_losses,
    ppo_update,
)

DATA = Path(__file__).parent / "data"


def test_gae_matches_hand_computed_case():
    # gamma 0.9, lambda 0.8; the episode ends after step 1, a new one starts at step 2
    rewards = np.array([1.0, 2.0, 3.0])
    values = np.array([0.5, 1.0, 1.5])
    dones = np.array([0.0, 1.0, 0.0])
    last_value = np.array(2.0)
    adv, ret = gae(rewards, values, dones, last_value, 0.9, 0.8)
    d2 = 3.0 + 0.9 * 2.0 - 1.5          # 3.3, bootstraps from last_value
    d1 = 2.0 - 1.0                      # 1.0, terminal: no bootstrap
    d0 = 1.0 + 0.9 * 1.0 - 0.5          # 1.4
    expected = np.array([d0 + 0.72 * d1, d1, d2])
    np.testing.assert_allclose(adv, expected)
    np.testing.assert_allclose(ret, expected + values)


def test_gae_vectorised_over_envs_equals_per_env():
    rng = np.random.default_rng(0)
    r, v, d = rng.normal(size=(6, 3)), rng.normal(size=(6, 3)), (rng.random((6, 3)) < 0.3).astype(float)
    last = rng.normal(size=3)
    adv, _ = gae(r, v, d, last, 0.99, 0.95)
    for i in range(3):
        np.testing.assert_allclose(adv[:, i], gae(r[:, i], v[:, i], d[:, i], last[i], 0.99, 0.95)[0])


def test_clipped_surrogate_loss_on_hand_made_batch():
    ratios = torch.tensor([1.5, 0.5, 1.0, 1.1, 0.5])
    adv = torch.tensor([1.0, 1.0, -1.0, -2.0, -1.0])
    old = torch.zeros(5)
    loss = clipped_surrogate_loss(torch.log(ratios), old, adv, 0.2)
    # min(r A, clip(r) A): 1.2 (clipped), 0.5, -1.0, -2.2, -0.8 (clipped)
    assert loss.item() == pytest.approx(-(1.2 + 0.5 - 1.0 - 2.2 - 0.8) / 5)


def test_clipped_loss_gradient_vanishes_outside_the_trust_region():
    logp = torch.log(torch.tensor([1.5])).requires_grad_()
    clipped_surrogate_loss(logp, torch.zeros(1), torch.tensor([1.0]), 0.2).backward()
    assert logp.grad.item() == 0.0


def test_gaussian_log_prob_and_entropy_match_torch_distributions():
    mean, log_std, x = torch.randn(4, 3), torch.randn(3), torch.randn(4, 3)
    dist = torch.distributions.Normal(mean, log_std.exp())
    torch.testing.assert_close(gaussian_log_prob(x, mean, log_std.expand_as(mean)), dist.log_prob(x).sum(-1))
    torch.testing.assert_close(gaussian_entropy(log_std.expand_as(mean)), dist.entropy().sum(-1))


def test_running_mean_std_batches_equal_whole_stream():
    data = np.random.default_rng(1).normal(3.0, 2.0, size=(500, 4))
    rms = RunningMeanStd((4,))
    for chunk in np.array_split(data, 7):
        rms.update(chunk)
    np.testing.assert_allclose(rms.mean, data.mean(0), rtol=1e-5)
    np.testing.assert_allclose(rms.var, data.var(0), rtol=1e-4)
    restored = RunningMeanStd((4,))
    restored.load_state_dict(rms.state_dict())
    np.testing.assert_array_equal(restored.normalize(data[:3]), rms.normalize(data[:3]))


def test_explained_variance():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    assert explained_variance(y, y) == 1.0
    assert explained_variance(np.full(4, y.mean()), y) == pytest.approx(0.0)


def test_ppo_losses_report_diagnostics_and_zero_kl_on_policy():
    torch.manual_seed(0)
    policy = ActorCritic(5, 2)
    obs = torch.randn(16, 5)
    with torch.no_grad():
        action, logp, value = policy.act(obs)
    mb = {"obs": obs, "actions": action, "logprobs": logp, "advantages": torch.randn(16),
          "returns": torch.randn(16), "values": value}
    _, stats = ppo_losses(policy, mb, PPOConfig())
    assert stats["approx_kl"].item() == pytest.approx(0.0, abs=1e-6)
    assert stats["clip_fraction"].item() == 0.0
    assert set(stats) == {"policy_loss", "value_loss", "entropy", "approx_kl", "clip_fraction"}


def test_numpy_rollout_snapshot_matches_the_torch_policy():
    torch.manual_seed(0)
    policy = ActorCritic(5, 2, log_std_init=-0.4)
    obs = np.random.default_rng(0).normal(size=(3, 5)).astype(np.float32)
    fast = policy.numpy_snapshot()
    action, logp, value = fast.act(obs, False, np.random.default_rng(1))
    with torch.no_grad():
        logp_t, _, value_t = policy.evaluate(torch.from_numpy(obs), torch.from_numpy(action))
        mean_t = policy.act(torch.from_numpy(obs), deterministic=True)[0]
    np.testing.assert_allclose(logp, logp_t.numpy(), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(value, value_t.numpy(), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(fast.act(obs, True, None)[0], mean_t.numpy(), rtol=1e-5, atol=1e-6)


def _separate_actor_critic(obs_dim, act_dim, seed):
    """The earlier flat layout, built in the same init order as ActorCritic: two MLPs and two Linear heads."""
    torch.manual_seed(seed)
    actor, critic = mlp([obs_dim, 128, 128], "tanh", True), mlp([obs_dim, 128, 128], "tanh", True)
    actor_head = layer_init(torch.nn.Linear(128, act_dim), std=0.01)
    critic_head = layer_init(torch.nn.Linear(128, 1), std=1.0)
    return actor, critic, actor_head, critic_head


def test_stacked_actor_critic_is_the_two_separate_networks():
    """Actor and critic stored side by side compute what two separate MLPs with the same init compute, and a
    state_dict of the separate layout loads into the stacked one."""
    obs_dim, act_dim = 7, 3
    actor, critic, actor_head, critic_head = _separate_actor_critic(obs_dim, act_dim, seed=4)
    torch.manual_seed(4)
    net = ActorCritic(obs_dim, act_dim)
    assert torch.equal(net.bodies[0].weight[0], actor[0].weight.T)          # the same init, draw for draw
    assert torch.equal(net.heads.weight[1, :, 0], critic_head.weight[0])
    obs = torch.randn(16, obs_dim)
    with torch.no_grad():
        mean, _, value = net.act(obs, deterministic=True)
        torch.testing.assert_close(mean, actor_head(actor(obs)), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(value, critic_head(critic(obs)).squeeze(-1), rtol=1e-5, atol=1e-6)
        single = net.act(obs[0], deterministic=True)
        torch.testing.assert_close(single[0], mean[0])
        torch.testing.assert_close(single[2], value[0])

    old = {"log_std": torch.full((act_dim,), -0.5)}
    for name, module in (("actor_body", actor), ("critic_body", critic)):
        old.update({f"{name}.{k}": v for k, v in module.state_dict().items()})
    old.update({f"actor_head.{k}": v for k, v in actor_head.state_dict().items()})
    old.update({f"critic_head.{k}": v for k, v in critic_head.state_dict().items()})
    loaded = ActorCritic(obs_dim, act_dim)
    loaded.load_state_dict(old)
    for name, tensor in net.state_dict().items():
        if name != "log_std":
            assert torch.equal(loaded.state_dict()[name], tensor), name
    assert torch.equal(loaded.log_std, old["log_std"])


def test_stacked_critic_padding_stays_zero_through_updates():
    """The critic's head is padded to the actor's width; the padding never gets a gradient."""
    cfg = PPOConfig(normalize_obs=False, n_epochs=2, batch_size=16)
    agent = PPOAgent.build(5, 3, cfg, seed=0)
    n = 64
    g = torch.Generator().manual_seed(0)
    batch = {"obs": torch.randn(n, 5, generator=g), "actions": torch.randn(n, 3, generator=g),
             "logprobs": torch.randn(n, generator=g) - 3, "advantages": torch.randn(n, generator=g),
             "returns": torch.randn(n, generator=g), "values": torch.randn(n, generator=g)}
    before = agent.policy.heads.weight.detach().clone()
    ppo_update(agent.policy, agent.optimizer, batch, cfg, agent.generator)
    heads = agent.policy.heads
    assert not torch.equal(heads.weight[1, :, 0], before[1, :, 0])     # the critic's column learned
    assert torch.count_nonzero(heads.weight[1, :, 1:]) == 0 and torch.count_nonzero(heads.bias[1, :, 1:]) == 0


def test_an_agent_saved_with_the_earlier_flat_layout_loads_and_resumes():
    """tests/data/old_layout_ppo_agent.pt was saved by the separate actor_body/critic_body layout (commit
    826f2e9, tests/data/make_old_layout_ppo_agent.py) after one update, with its outputs on a probe batch
    then and after one more update: the stacked agent loads it (weights and Adam moments) and computes the
    same, before and after that next update."""
    saved = torch.load(DATA / "old_layout_ppo_agent.pt", weights_only=False)
    assert "actor_body.0.weight" in saved["agent"]["policy"] and len(saved["agent"]["optimizer"]["state"]) == 13
    cfg = PPOConfig(normalize_obs=False, hidden=(8, 8), n_epochs=2, batch_size=16)
    agent = PPOAgent.build(7, 2, cfg, seed=5)
    agent.load_state_dict(saved["agent"])
    probe = saved["probe"]
    with torch.no_grad():
        for ours, theirs in zip(agent.policy.evaluate(probe["obs"], probe["actions"]), saved["before"]):
            torch.testing.assert_close(ours, theirs, rtol=1e-5, atol=1e-6)
    g = torch.Generator().manual_seed(2)
    n = 32
    batch = {"obs": torch.randn(n, 7, generator=g), "actions": torch.randn(n, 2, generator=g),
             "logprobs": torch.randn(n, generator=g) - 3, "advantages": torch.randn(n, generator=g),
             "returns": torch.randn(n, generator=g), "values": torch.randn(n, generator=g)}
    ppo_update(agent.policy, agent.optimizer, batch, cfg, agent.generator)
    with torch.no_grad():
        for ours, theirs in zip(agent.policy.evaluate(probe["obs"], probe["actions"]), saved["after_next_update"]):
            torch.testing.assert_close(ours, theirs, rtol=1e-4, atol=1e-5)

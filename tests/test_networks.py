"""The fast paths of shared/rl/fast.py compute what the readable torch networks compute."""

import numpy as np
import pytest
import torch
from arl.shared.rl.networks import ActorCritic, OptionsActorCritic, layer_init, mlp
from arl.shared.rl.ppo import PPOAgent, PPOConfig, ppo_update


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
    """Two MLPs and two Linear heads, built in ActorCritic's init order: what it stores side by side."""
    torch.manual_seed(seed)
    actor, critic = mlp([obs_dim, 128, 128], "tanh", True), mlp([obs_dim, 128, 128], "tanh", True)
    actor_head = layer_init(torch.nn.Linear(128, act_dim), std=0.01)
    critic_head = layer_init(torch.nn.Linear(128, 1), std=1.0)
    return actor, critic, actor_head, critic_head


def test_stacked_actor_critic_is_the_two_separate_networks():
    """Actor and critic stored side by side compute what two separate MLPs with the same init compute."""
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


@pytest.mark.parametrize("continuous", [True, False])
def test_numpy_options_sampler_has_torchs_modes_log_probs_and_values(continuous):
    """The rollout's numpy sampler: the same network, so the same modes, eq. (5) log-probs and V(s)."""
    torch.manual_seed(3)
    net = OptionsActorCritic(10, 2, num_options=3, max_duration=5, continuous=continuous)
    with torch.no_grad():   # logits far from uniform, so that the modes and the draws mean something
        for p in net.parameters():
            p.add_(0.5 * torch.randn_like(p))
    fast = net.numpy_rollout_snapshot()
    obs = np.random.default_rng(0).standard_normal((64, 10)).astype(np.float32)
    with torch.no_grad():
        mode, mode_logp, mode_value = net.act(torch.from_numpy(obs), deterministic=True)
    decision, logp, value = fast.act(obs, True, np.random.default_rng(1))
    np.testing.assert_array_equal(decision[:, [0, -1]], mode.numpy()[:, [0, -1]])
    np.testing.assert_allclose(decision, mode.numpy(), atol=1e-5)
    np.testing.assert_allclose(logp, mode_logp.numpy(), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(value, mode_value.numpy(), rtol=1e-5, atol=1e-4)
    decision, logp, value = fast.act(np.repeat(obs[:1], 4000, axis=0), False, np.random.default_rng(2))
    with torch.no_grad():   # sampled decisions: torch's eq. (5) log-prob of what numpy drew
        torch_logp, _, torch_value = net.evaluate(torch.from_numpy(np.repeat(obs[:1], 4000, axis=0)),
                                                  torch.from_numpy(decision))
    np.testing.assert_allclose(logp, torch_logp.numpy(), rtol=1e-5, atol=1e-4)
    np.testing.assert_allclose(value, torch_value.numpy(), rtol=1e-5, atol=1e-4)
    # and the draws follow the selector: option frequencies match pi_o(o|s) within sampling error
    probs = torch.softmax(net.selector(torch.from_numpy(obs[:1])), -1).detach().numpy()[0]
    counts = np.bincount(decision[:, 0].astype(int), minlength=3) / 4000
    np.testing.assert_allclose(counts, probs, atol=0.03)

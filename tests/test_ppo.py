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
)
from arl.shared.rl.ppo import (
    PPOConfig,
    clipped_surrogate_loss,
    explained_variance,
    gae,
    ppo_losses,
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



"""Writes tests/data/old_layout_ppo_agent.pt with the earlier flat layout (separate actor_body, critic_body,
actor_head, critic_head), for tests/test_ppo.py::test_an_agent_saved_with_the_earlier_flat_layout_loads_and_resumes.

It needs the code of that layout: ``git worktree add /tmp/old 826f2e9``, then from this repository's root
``PYTHONPATH=/tmp/old python tests/data/make_old_layout_ppo_agent.py``.
"""

import copy

import torch
from arl.shared.rl.ppo import PPOAgent, PPOConfig, ppo_update

CFG = PPOConfig(normalize_obs=False, hidden=(8, 8), n_epochs=2, batch_size=16)


def batch(seed: int, n: int = 32) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"obs": torch.randn(n, 7, generator=g), "actions": torch.randn(n, 2, generator=g),
            "logprobs": torch.randn(n, generator=g) - 3, "advantages": torch.randn(n, generator=g),
            "returns": torch.randn(n, generator=g), "values": torch.randn(n, generator=g)}


def main() -> None:
    torch.set_num_threads(1)
    agent = PPOAgent.build(7, 2, CFG, seed=0)
    ppo_update(agent.policy, agent.optimizer, batch(1), CFG, agent.generator)
    state = copy.deepcopy(agent.state_dict())   # state_dict() shares the live tensors
    probe = batch(9)
    with torch.no_grad():
        before = agent.policy.evaluate(probe["obs"], probe["actions"])
    ppo_update(agent.policy, agent.optimizer, batch(2), CFG, agent.generator)
    with torch.no_grad():
        after = agent.policy.evaluate(probe["obs"], probe["actions"])
    torch.save({"agent": state, "probe": probe, "before": before, "after_next_update": after,
                "made_by": "tests/data/make_old_layout_ppo_agent.py at commit 826f2e9"},
               "tests/data/old_layout_ppo_agent.pt")


if __name__ == "__main__":
    main()

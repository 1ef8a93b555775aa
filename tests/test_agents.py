"""Agents from configs and checkpoints: a checkpoint of another observation size is refused in one line."""

from dataclasses import replace

import pytest
import torch
from arl.shared.errors import ToolkitError
from arl.shared.runs.agents import load_agent
from arl.shared.runs.config import make_preset
from arl.shared.runs.training import train


def test_a_checkpoint_of_the_earlier_observation_size_is_refused_naming_both_sizes(tmp_path):
    config = replace(make_preset("quick", "ppo-smdp", "2d"), total_timesteps=64, n_steps=8, eval_episodes=0)
    run = train(config, tmp_path / "run", progress=False)
    latest = run / "checkpoints" / "latest.pt"
    state = torch.load(latest, weights_only=True)
    assert state["agent"]["obs_rms"]["mean"].shape == (39,)
    load_agent(run)                                            # today's size loads
    for key in ("mean", "var"):   # the size before the joint configuration and the time left
        state["agent"]["obs_rms"][key] = state["agent"]["obs_rms"][key][:32]
    torch.save(state, latest)
    with pytest.raises(ToolkitError, match=r"trained on observations of size 32, the env of its config gives 39") as err:
        load_agent(run)
    assert "\n" not in str(err.value)

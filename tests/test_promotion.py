"""Tests of shared/promotion.py and `arl promote`: the z = 0 lift, the control run, the CLI."""

import csv
import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
import torch
from arl.shared.errors import ToolkitError
from arl.shared.experiments.promotion import (
    embed_observation,
    new_observation_indices,
    observation_index_map,
    read_provenance,
    start_promoted_run,
)
from arl.shared.runs.agents import load_agent
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.runs.training import train
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.observation import observation_labels
from arl.shared.task.suites import default_suite

ARL = [sys.executable, "-m", "arl.shared.cli"]


def tiny_2d(algo):
    """A few updates on the 2D task: trained weights and normaliser statistics, not a good policy."""
    cfg = make_preset("quick", algo, "2d")
    return replace(cfg, total_timesteps=512, n_steps=128 if algo == "ppo" else 64, num_envs=2, eval_every=0,
                   eval_episodes=2, checkpoint_every=256, ppo=replace(cfg.ppo, n_epochs=2, batch_size=64))


@pytest.fixture(scope="module")
def runs_2d(tmp_path_factory):
    root = tmp_path_factory.mktemp("runs2d")
    return {algo: train(tiny_2d(algo), root / algo, progress=False) for algo in ("ppo", "ppo-smdp")}


def real_2d_observations(n=24):
    """Observations of real 2D states (every difficulty level, after a few greedy-ish steps)."""
    env = ArmReachEnv("2d")
    rng = np.random.default_rng(0)
    obs = []
    for scenario in default_suite("2d", per_level=3, seed=5):
        o, _ = env.reset(options={"scenario": scenario})
        obs.append(o)
        for _ in range(int(rng.integers(1, 6))):
            o, *_ = env.step(rng.uniform(-1, 1, 2))
        obs.append(o)
    env.close()
    return np.array(obs[:n], dtype=np.float32)


def test_observation_index_map_embeds_every_vector_block_with_z_zero():
    for extended in (False, True):
        m = observation_index_map(extended)
        labels2, labels3 = observation_labels(2, extended, 3), observation_labels(3, extended, 7)
        assert [labels3[i] for i in m] == labels2
        new = new_observation_indices(extended)
        # the z axes, and the KUKA's joints 4-7, which the planar arm does not have
        assert all(labels3[i].endswith(("_z", "_vz")) or labels3[i][:6] in {f"joint{j}" for j in range(3, 7)}
                   for i in new)
        assert len(m) + len(new) == len(labels3)
    obs2 = real_2d_observations(4)   # the default observation: the extended layout
    obs3 = embed_observation(obs2, extended=True)
    assert obs3.shape == (4, 60)
    np.testing.assert_array_equal(obs3[:, observation_index_map(extended=True)], obs2)
    assert not obs3[:, new_observation_indices(extended=True)].any()


@pytest.mark.parametrize("algo", ["ppo", "ppo-smdp"])
def test_lifted_network_computes_the_2d_function_on_z0_inputs(runs_2d, tmp_path, algo):
    run, _ = start_promoted_run(runs_2d[algo], tmp_path / "promoted", timesteps=1000)
    a2, _ = load_agent(runs_2d[algo])
    a3, c3 = load_agent(run)
    assert c3.stage == "3d" and (a2.obs_dim, a3.obs_dim) == (39, 60)  # the default, extended layout
    obs2 = real_2d_observations()
    x2 = torch.from_numpy(a2.obs_rms.normalize(obs2))
    x3 = torch.from_numpy(a3.obs_rms.normalize(embed_observation(obs2, extended=True)))
    p2, p3 = a2.policy, a3.policy
    close = dict(atol=1e-6, rtol=0)
    with torch.no_grad():
        torch.testing.assert_close(p3.value(x3), p2.value(x2), **close)
        if algo == "ppo":
            mean2, mean3 = p2._mean_value(x2)[0], p3._mean_value(x3)[0]
            torch.testing.assert_close(mean3[:, :2], mean2, **close)
            assert torch.all(mean3[:, 2] == 0)
            torch.testing.assert_close(p3.log_std[:2], p2.log_std, **close)
            torch.testing.assert_close(p3.log_std[2], p2.log_std.mean(), **close)
        else:
            means2, values2, options2, durations2 = p2._heads(x2)
            means3, values3, options3, durations3 = p3._heads(x3)
            torch.testing.assert_close(means3[..., :2], means2, **close)   # per-option parameter means
            assert torch.all(means3[..., 2] == 0)
            torch.testing.assert_close(values3, values2, **close)          # per-option critics
            torch.testing.assert_close(options3, options2, **close)        # option logits
            torch.testing.assert_close(durations3, durations2, **close)    # duration logits
            torch.testing.assert_close(p3.log_stds[:, :2], p2.log_stds, **close)
            torch.testing.assert_close(p3.log_stds[:, 2], p2.log_stds.mean(1), **close)
    # the deterministic decisions agree too: [o, px, py, d] -> [o, px, py, 0, d]
    act2 = a2.act(x2.numpy(), deterministic=True)[0]
    act3 = a3.act(x3.numpy(), deterministic=True)[0]
    np.testing.assert_allclose(np.delete(act3, 2 if algo == "ppo" else 3, axis=1), act2, atol=1e-6)


def test_promoted_config_inherits_the_2d_config_with_the_stage_switched(runs_2d, tmp_path):
    run, info = start_promoted_run(runs_2d["ppo-smdp"], tmp_path / "p", timesteps=1234)
    c2 = TrainConfig.from_dict(json.loads((runs_2d["ppo-smdp"] / "config.json").read_text())).to_dict()
    c3 = json.loads((run / "config.json").read_text())
    assert c3["stage"] == "3d" and c3["total_timesteps"] == 1234
    for key in ("algo", "seed", "options", "hybrid", "curriculum", "n_steps", "num_envs"):
        assert c3[key] == c2[key], key
    # the 3D preset's learning rate (the 2D one makes flat PPO collapse in 3D), every other PPO setting kept
    assert c3["ppo"] == {**c2["ppo"], "learning_rate": make_preset("quick", "ppo-smdp", "3d").ppo.learning_rate}
    assert {k: v for k, v in c3["env"].items() if k != "world"} == {k: v for k, v in c2["env"].items()
                                                                      if k != "world"}
    assert info["promoted_from"] == str(runs_2d["ppo-smdp"].resolve()) and not info["from_scratch"]
    assert read_provenance(run) == info
    default = start_promoted_run(runs_2d["ppo"], tmp_path / "default")[0]
    assert (json.loads((default / "config.json").read_text())["total_timesteps"]
            == make_preset("quick", "ppo", "3d").total_timesteps)


def test_from_scratch_has_the_same_config_and_seed_but_fresh_weights(runs_2d, tmp_path):
    lifted, _ = start_promoted_run(runs_2d["ppo"], tmp_path / "lifted", timesteps=512)
    scratch, info = start_promoted_run(runs_2d["ppo"], tmp_path / "scratch", timesteps=512, from_scratch=True)
    assert info["from_scratch"]
    assert (lifted / "config.json").read_text() == (scratch / "config.json").read_text()
    w_lifted = read_checkpoint(lifted)["agent"]["policy"]
    w_scratch = read_checkpoint(scratch)["agent"]["policy"]
    assert not torch.equal(w_lifted["bodies.0.weight"], w_scratch["bodies.0.weight"])
    # fresh means exactly what `arl train` with this config would start from
    config = TrainConfig.from_dict(json.loads((scratch / "config.json").read_text()))
    from arl.shared.runs.agents import build_agent
    from arl.shared.runs.vector_env import make_env

    env = make_env(config)
    fresh = build_agent(config, env.observation_space, env.action_space)
    env.close()
    for name, tensor in fresh.policy.state_dict().items():
        assert torch.equal(w_scratch[name], tensor), name
    assert read_checkpoint(scratch)["agent"]["obs_rms"]["count"] < 1  # no 2D statistics either
    # and it trains exactly like `arl train` with that config
    train(None, scratch, resume=True, progress=False)
    fresh_run = train(config, tmp_path / "fresh", progress=False)
    skip = {"steps_per_s", "time_s"}
    rows_scratch, rows_fresh = (list(csv.DictReader((r / "progress.csv").open())) for r in (scratch, fresh_run))
    assert len(rows_scratch) == len(rows_fresh) > 0
    for a, b in zip(rows_scratch, rows_fresh):
        assert {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}


@pytest.mark.slow  # the whole promotion from the command line, half a minute
def test_arl_promote_end_to_end_then_resume_and_evaluate(runs_2d, tmp_path):
    out = tmp_path / "promoted"
    proc = subprocess.run([*ARL, "promote", str(runs_2d["ppo"]), "--out", str(out), "--timesteps", "512"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "weights lifted from 2D" in proc.stdout
    assert read_checkpoint(out)["timesteps"] == 512
    assert (out / "progress.csv").exists() and (out / "eval.json").exists()
    assert read_provenance(out)["source_timesteps"] == 512
    proc = subprocess.run([*ARL, "train", "--out", str(out), "--resume", "--timesteps", "1024"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert read_checkpoint(out)["timesteps"] == 1024
    proc = subprocess.run([*ARL, "evaluate", "--stage", "3d", "--controller", "ppo", "--checkpoint", str(out),
                           "--episodes", "2"], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "stage 3d" in proc.stdout


def _one_line_error(args, capsys):
    from arl.shared.cli import main

    assert main(args) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("arl: error: "), lines
    return lines[0]


def test_promoting_a_3d_run_or_a_non_run_directory_is_a_one_line_error(runs_2d, tmp_path, capsys):
    run_3d, _ = start_promoted_run(runs_2d["ppo"], tmp_path / "run3d", timesteps=100)
    assert "stage-3d run" in _one_line_error(["promote", str(run_3d), "--out", str(tmp_path / "x")], capsys)
    (tmp_path / "empty").mkdir()
    assert "not a training run" in _one_line_error(["promote", str(tmp_path / "empty"), "--out",
                                                     str(tmp_path / "y")], capsys)
    assert "does not exist" in _one_line_error(["promote", str(tmp_path / "nope"), "--out", str(tmp_path / "z")], capsys)
    with pytest.raises(ToolkitError, match="already holds a run"):
        start_promoted_run(runs_2d["ppo"], run_3d)
    with pytest.raises(ToolkitError, match="--timesteps"):
        start_promoted_run(runs_2d["ppo"], tmp_path / "w", timesteps=0)


def _unstacked(state: dict) -> dict:
    """A stacked ActorCritic state_dict in the earlier flat layout (actor_body/critic_body, two heads)."""
    act_dim = state["log_std"].shape[0]
    old = {"log_std": state["log_std"]}
    for name, tensor in state.items():
        layer, _, kind = name.rpartition(".")
        if layer.startswith("bodies."):
            i = layer.split(".")[1]
            for k, body in enumerate(("actor_body", "critic_body")):
                old[f"{body}.{i}.{kind}"] = tensor[k].T.contiguous() if kind == "weight" else tensor[k, 0]
        elif layer == "heads":
            width = {"actor_head": act_dim, "critic_head": 1}
            for k, head in enumerate(("actor_head", "critic_head")):
                part = tensor[k, :, :width[head]]
                old[f"{head}.{kind}"] = part.T.contiguous() if kind == "weight" else part[0]
    return old

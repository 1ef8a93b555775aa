"""Env copies (in this process or a subprocess each, each with its own stream of decisions) train reproducibly."""

import csv
from dataclasses import replace

import numpy as np
import pytest
from arl.shared.rl.ppo import RewardScaler
from arl.shared.runs.config import make_preset
from arl.shared.runs.training import train


def _rows(config, out):
    train(config, out, progress=False)
    with (out / "progress.csv").open() as fh:
        return [{k: v for k, v in row.items() if k not in ("steps_per_s", "time_s")} for row in csv.DictReader(fh)]


@pytest.mark.parametrize("algo", ["ppo", "ppo-smdp"])
def test_copies_train_the_same_numbers_in_one_process_or_many_and_the_exact_budget(algo, tmp_path):
    """Arrival order depends on timing, the numbers must not: each copy samples from its own stream
    and everything shared is updated after the rollout in a fixed order (shared/runs/rollout.py).
    So async and serial runs of one seed give the same numbers, and both train exactly
    ``total_timesteps``."""
    # a Move to Configuration decision can run up to 200 steps: 4 decisions per copy per update keep
    # at least two updates inside the budget
    config = replace(make_preset("quick", algo, "2d"), total_timesteps=600 if algo == "ppo" else 1200,
                     n_steps=128 if algo == "ppo" else 4, num_envs=2, eval_episodes=0, checkpoint_every=0,
                     vector="async")
    first = _rows(config, tmp_path / "first")
    second = _rows(config, tmp_path / "second")
    assert len(first) >= 2 and first == second
    assert int(first[-1]["timesteps"]) == config.total_timesteps
    serial = _rows(replace(config, vector="serial"), tmp_path / "serial")
    assert int(serial[-1]["timesteps"]) == config.total_timesteps
    assert serial == first
    other_seed = _rows(replace(config, seed=1), tmp_path / "other")
    assert other_seed != first


def test_masked_reward_scaling_advances_only_the_copies_given():
    masked, full = RewardScaler(2, 0.99), RewardScaler(1, 0.99)
    for reward in (1.0, -2.0, 0.5):
        out = masked(np.array([reward, 7.0]), np.array([False, True]), np.ones(2), mask=np.array([True, False]))
        assert out[0] == pytest.approx(full(np.array([reward]), np.array([False]), np.ones(1))[0])
    assert masked.ret[1] == 0.0 and masked.rms.count == full.rms.count


def test_arl_train_takes_the_faster_vector_mode_per_algorithm_unless_told(tmp_path, monkeypatch):
    import json
    import subprocess
    import sys

    from arl.shared.runs import config as run_config

    monkeypatch.setattr(run_config.os, "cpu_count", lambda: 2)
    assert run_config.default_vector(make_preset("quick", "ppo-smdp-mpc", "3d")) == "async"
    assert run_config.default_vector(make_preset("quick", "ppo", "2d")) == "async"
    assert run_config.default_vector(replace(make_preset("quick", "ppo", "2d"), env_id="Pendulum-v1")) == "serial"
    assert run_config.default_vector(replace(make_preset("quick", "ppo-smdp", "2d"), num_envs=1)) == "serial"
    monkeypatch.setattr(run_config.os, "cpu_count", lambda: 1)
    assert run_config.default_vector(make_preset("quick", "ppo-smdp", "2d")) == "serial"
    monkeypatch.undo()   # the subprocess below sees this machine's cores

    arl = [sys.executable, "-m", "arl.shared.cli", "train", "--algo", "ppo-smdp", "--timesteps", "300",
           "--set", "eval_episodes=0", "n_steps=8"]
    for extra, expected in (([], run_config.default_vector(make_preset("quick", "ppo-smdp", "2d"))),
                            (["--vector", "serial"], "serial")):
        out = tmp_path / f"run_{expected}_{len(extra)}"
        proc = subprocess.run([*arl, *extra, "--out", str(out)], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert json.loads((out / "config.json").read_text())["vector"] == expected

"""Serial and async vector envs train to the same numbers under the same seed (issue 13)."""

import csv
from dataclasses import replace

import pytest

from shared.runs.config import make_preset
from shared.runs.training import train


def _rows(config, out):
    train(config, out, progress=False)
    with (out / "progress.csv").open() as fh:
        return [{k: v for k, v in row.items() if k not in ("steps_per_s", "time_s")} for row in csv.DictReader(fh)]


@pytest.mark.parametrize("algo", ["ppo", "ppo-smdp"])
def test_async_env_copies_train_the_same_numbers_as_serial(algo, tmp_path):
    """Both seed copy i with seed + i and reset a finished copy in the same step, and the SMDP
    infos (durations, caps) reach the loop the same way, so only the timing columns differ."""
    # a Move to Configuration decision can run up to 200 steps: 4 decisions per copy per update keep
    # at least two updates inside the budget
    config = replace(make_preset("quick", algo, "2d"), total_timesteps=600 if algo == "ppo" else 1200,
                     n_steps=128 if algo == "ppo" else 4, num_envs=2, eval_episodes=0, checkpoint_every=0)
    serial = _rows(replace(config, vector="serial"), tmp_path / "serial")
    parallel = _rows(replace(config, vector="async"), tmp_path / "async")
    assert len(serial) >= 2 and serial == parallel

"""The trained weights in checkpoints/ load, are small, and reproduce their recorded outcomes exactly."""

import json

import pytest
from arl.shared.experiments.shipped import CHECKPOINT_DIR, reproduce, shipped


def test_there_are_shipped_checkpoints_each_small_with_its_record():
    files = shipped()
    assert files, f"no checkpoint in {CHECKPOINT_DIR}"
    for path in files:
        assert path.stat().st_size <= 2 * 1024 * 1024, f"{path.name} is over 2 MB"
        assert path.with_suffix(".json").is_file(), f"{path.name} has no record"


@pytest.mark.parametrize("path", shipped(), ids=lambda p: p.stem)
def test_a_shipped_checkpoint_reproduces_its_recorded_episodes_by_seed(path):
    record = json.loads(path.with_suffix(".json").read_text())
    assert reproduce(path, CHECKPOINT_DIR.parent / record["suite"], record["per_kind"]) == record["episodes"]

"""A third stage is one ``register_stage`` call: the env, the scene generator and the MPC run on it unchanged.

The stage here is the planar arm's own world under another name, defined in
this file; nothing in ``shared/`` knows it exists.
"""

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from arl.shared.runs.evaluation import run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.suites import generate_suite
from arl.shared.world import stages
from arl.stage1_2d import STAGE as PLANAR_STAGE

THIRD = "planar-copy"
#: the third stage's spec: the 2D world, joints and workspace under its own name
STAGE = replace(PLANAR_STAGE, name=THIRD)


@pytest.fixture
def third_stage(monkeypatch):
    """The stage registered for one test; the registry is as before afterwards."""
    monkeypatch.setattr(stages, "_REGISTERED", dict(stages._REGISTERED))
    stages.register_stage(THIRD, f"{__name__}:STAGE")
    yield THIRD
    stages._load.cache_clear()


def test_a_registered_stage_is_known_by_name(third_stage):
    assert third_stage in stages.available_stages()
    assert stages.get_stage(third_stage) is STAGE


def test_the_env_resets_and_steps_on_a_registered_stage(third_stage):
    env = ArmReachEnv(third_stage)
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert env.observation_space.contains(obs) and np.isfinite(reward)
    env.close()


def test_the_mpc_baseline_runs_an_episode_on_a_registered_stage(third_stage):
    scenario = replace(generate_suite(third_stage, 1, 1, seed=0)[0], max_steps=40)
    assert scenario.stage == third_stage
    env = ArmReachEnv(third_stage)
    episode, _ = run_episode(env, make_controller("mpc", STAGE.dim), scenario)
    env.close()
    assert 1 <= episode["steps"] <= 40 and np.isfinite(episode["return"])
    assert episode["layers"] == {"mpc": episode["steps"]}


def test_a_stage_registered_in_a_test_is_gone_afterwards():
    assert THIRD not in stages.available_stages()


@pytest.mark.parametrize("first_import", ["import arl.stage1_2d", "import arl.stage2_3d",
                                          "from arl.stage2_3d import kinematics", "import arl.shared"])
def test_a_stage_package_may_be_a_programs_first_import(first_import):
    """Importing a stage package first reaches arl.shared before its STAGE exists: both ids still register."""
    program = (f"{first_import}\nimport gymnasium as gym\n"
               "for env_id in ('ARL/PlanarArmReach-v0', 'ARL/KukaReach-v0'):\n"
               "    gym.make(env_id).close()\nprint('made')\n")
    done = subprocess.run([sys.executable, "-c", program], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-400:]
    assert done.stdout.strip() == "made"

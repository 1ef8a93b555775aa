"""The layers of shared/: what each import pulls in, one P-controller, the registry, safe checkpoints."""

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from arl.shared.control.options import OptionExecutor, OptionsConfig
from arl.shared.errors import ToolkitError
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import make_preset
from arl.shared.runs.registry import CONTROLLERS, LEARNED, make_controller, resolve
from arl.shared.runs.vector_env import options_for
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.suites import generate_suite


def _modules_after(code: str) -> set[str]:
    """Top-level module names imported by ``code`` in a fresh interpreter."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport sys, json; print(json.dumps(sorted(sys.modules)))"],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    return {name.split(".")[0] for name in json.loads(out.splitlines()[-1])}


def test_flat_ppo_training_path_does_not_import_cvxpy():
    mods = _modules_after("import arl.shared.runs.training, arl.shared.runs.evaluation, arl.shared.runs.registry\n"
                          "from arl.shared.runs.config import make_preset\n"
                          "from arl.shared.runs.vector_env import make_env\n"
                          "make_env(make_preset('quick', 'ppo', '2d')).reset(seed=0)\n"
                          "make_env(make_preset('quick', 'ppo-smdp', '2d')).reset(seed=0)")
    assert "torch" in mods and "cvxpy" not in mods and "osqp" not in mods


def test_env_and_option_modules_do_not_import_torch():
    mods = _modules_after("import gymnasium as gym, shared\n"
                          "from arl.shared.control.options import OptionsWrapper\n"
                          "import arl.shared.control.baselines, arl.shared.task.suites\n"
                          "env = OptionsWrapper(gym.make('ARL/PlanarArmReach-v0'))\n"
                          "env.reset(seed=0); env.step(env.action_space.sample())")
    assert "torch" not in mods and "cvxpy" not in mods


def test_registry_resolves_every_name_and_non_mpc_names_skip_cvxpy():
    for name, entry in CONTROLLERS.items():
        assert callable(resolve(entry)), name
    mods = _modules_after("from arl.shared.runs.registry import make_controller\n"
                          "[make_controller(n, 2) for n in ('hold', 'random', 'greedy')]")
    assert "cvxpy" not in mods and "torch" not in mods
    with pytest.raises(ToolkitError, match="needs --checkpoint"):
        make_controller(LEARNED[0], 2)
    with pytest.raises(ToolkitError, match="unknown controller 'nope'"):
        make_controller("nope", 2)


class _RecordingLowLevel:
    """Stands in for a low level; records the gain it is handed."""

    def __init__(self):
        self.gains = []

    def __call__(self, env, option, waypoint, gain):
        self.gains.append(gain)
        return np.zeros(env.dim, dtype=np.float32)


def test_the_options_gain_reaches_every_proportional_controller():
    scenario = generate_suite("2d", 0, 1, seed=3)[0]
    env = ArmReachEnv("2d", scenarios=[scenario])
    env.reset(seed=0)
    commands = {}
    for gain in (1.0, 4.0):
        executor = OptionExecutor(OptionsConfig(gain=gain), 2)
        executor.begin(env, np.array([0, 0.0, 0.0, 3]))
        commands[gain] = executor.action(env)
    # far from the goal both saturate; closer than speed/gain they differ by the gain ratio
    ee, goal = env.world.ee_position, env.goal
    distance = float(np.linalg.norm(goal - ee))
    expected = {g: min(g * distance, env.config.speed_limit) / env.config.speed_limit for g in commands}
    for g, action in commands.items():
        assert np.linalg.norm(action) == pytest.approx(expected[g], rel=1e-5)
    greedy = make_controller("greedy", 2, gain=1.0)
    greedy.reset(env)
    assert np.allclose(greedy.act(env._observation(), {}), commands[1.0], atol=1e-6)
    # the hybrid's option layer takes the gain from the options' config
    config = make_preset("quick", "ppo-smdp-mpc", "2d")
    config.options.gain = 2.5
    hybrid = options_for(config)
    recorder = _RecordingLowLevel()
    executor = OptionExecutor(OptionsConfig(gain=hybrid.gain, low_level=recorder), 2)
    executor.begin(env, np.array([0, 0.0, 0.0, 3]))
    executor.action(env)
    assert hybrid.gain == 2.5 and recorder.gains == [2.5]
    assert type(hybrid.low_level).__name__ == "HybridLowLevel"


class Evil:
    """A pickled object a checkpoint must never bring back to life."""


def test_a_checkpoint_holding_a_pickled_object_is_refused(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"format": "arl-checkpoint-1", "config": {}, "agent": Evil()}, path)
    with pytest.raises(ToolkitError, match="pickled Python object"):
        read_checkpoint(path)
    plain = tmp_path / "noconfig.pt"
    torch.save({"format": "arl-checkpoint-1", "agent": {"w": torch.zeros(2)}}, plain)
    with pytest.raises(ToolkitError, match="has no config"):
        read_checkpoint(plain)

"""Episode replays (arl.shared.viz.replay) and what the evaluation records for them."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from arl.shared.control.options import OPTION_NAMES, OptionsConfig
from arl.shared.runs.evaluation import run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import save_suite
from arl.shared.task.suites import generate_suite
from arl.shared.viz.replay import ReplayOptions, frame_indices, save_replay
from PIL import Image


def _arl(*args, env=None):
    return subprocess.run([sys.executable, "-m", "arl.shared.cli", *args], capture_output=True, text=True,
                          env=env, timeout=300)


def _one_line_error(proc, *fragments):
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("arl: error:"), proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def _decoded(path):
    with Image.open(path) as gif:
        frames = []
        for k in range(gif.n_frames):
            gif.seek(k)
            frames.append(np.asarray(gif.convert("RGB")))
        return gif.size, frames


class _FixedDecisionAgent:
    """Stands in for a trained SMDP agent: always Avoid Obstacle for 4 steps."""

    obs_dim = 39  # the default (extended) 2D observation

    class obs_rms:
        @staticmethod
        def normalize(obs):
            return obs

    def act(self, obs, deterministic=True):
        return np.array([[1.0, 0.0, 0.0, 4.0]]), None, None


def test_2d_replay_has_one_frame_per_step_the_size_and_the_options_recorded(tmp_path):
    from arl.shared.control.hybrid import HybridLowLevel
    from arl.shared.runs.agents import SMDPController

    scenario = generate_suite("2d", 2, 1, seed=3)[0]
    env = ArmReachEnv("2d", EnvConfig(max_steps=24))
    controller = SMDPController(_FixedDecisionAgent(), OptionsConfig(low_level=HybridLowLevel()), 2)
    episode, trajectory = run_episode(env, controller, scenario, record=True)
    steps = episode["steps"]
    assert len(trajectory["links"]) == len(trajectory["clearance"]) == steps + 1
    assert len(trajectory["layer"]) == len(trajectory["predicted"]) == steps
    assert set(trajectory["option"]) == {OPTION_NAMES[1]}
    assert list(trajectory["remaining"][:4]) == [4, 3, 2, 1] and trajectory["decision"][0]
    mpc_steps = [t for t, layer in enumerate(trajectory["layer"]) if layer.startswith("mpc")]
    assert all(trajectory["predicted"][t].shape[1] == 2 for t in mpc_steps)
    assert all(trajectory["predicted"][t] is None for t in range(steps) if t not in mpc_steps)

    path = save_replay(trajectory, tmp_path / "r.gif", ReplayOptions(size=(200, 160)))
    size, frames = _decoded(path)
    assert size == (200, 160) and len(frames) == steps + 1
    assert frames[0].shape == (160, 200, 3) and not np.array_equal(frames[0], frames[-1])
    strided = save_replay(trajectory, tmp_path / "s.gif", ReplayOptions(size=(200, 160), stride=5))
    assert len(_decoded(strided)[1]) == len(frame_indices(steps + 1, ReplayOptions(stride=5)))


def test_3d_replay_has_one_frame_per_step_and_the_size(tmp_path):
    scenario = generate_suite("3d", 1, 1, seed=1)[0]
    env = ArmReachEnv("3d", EnvConfig(max_steps=15))
    try:
        episode, trajectory = run_episode(env, make_controller("mpc", 3), scenario, record=True)
    finally:
        env.close()
    assert set(trajectory["layer"]) == {"mpc"}
    assert all(p is not None and p.shape[1] == 3 for p in trajectory["predicted"])
    path = save_replay(trajectory, tmp_path / "r3.gif", ReplayOptions(size=(240, 180)))
    size, frames = _decoded(path)
    assert size == (240, 180) and len(frames) == episode["steps"] + 1


def test_frame_indices_keep_the_last_state_and_length_raises_the_stride():
    assert frame_indices(5) == [0, 1, 2, 3, 4]
    assert frame_indices(10, ReplayOptions(stride=4)) == [0, 4, 8, 9]
    # 401 states in at most 2 s at 20 fps: stride ceil(401 / 40) = 11
    assert frame_indices(401, ReplayOptions(length=2.0)) == list(range(0, 401, 11)) + [400]


def _main_error(capsys, *args):
    """``arl ARGS`` in this process: exit 2 and one ``arl: error:`` line; returns that line."""
    from arl.shared.cli import main

    capsys.readouterr()
    assert main(list(args)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("arl: error:"), lines
    return lines[0]


def test_arl_evaluate_records_replays_and_arl_replay_remakes_one_from_the_results(tmp_path, capsys):
    from arl.shared.cli import main

    suite_file = tmp_path / "suite.json"
    save_suite(generate_suite("2d", 1, 2, seed=4), suite_file)
    results, rec = tmp_path / "results.json", tmp_path / "rec"
    assert main(["evaluate", "--controller", "greedy", "--suite", str(suite_file), "--out", str(results),
                 "--record", str(rec), "--record-format", "gif", "--size", "160x160", "--stride", "2"]) == 0
    assert len(list(rec.glob("*.png"))) == len(list(rec.glob("*.gif"))) == 2
    data = json.loads(results.read_text())
    assert data["source"]["controller"] == "greedy" and len(data["source"]["scenarios"]) == 2
    name = data["episodes"][1]["scenario"]

    out = tmp_path / "again.gif"
    assert main(["replay", str(results), "--scenario", name, "--out", str(out), "--size", "200x120"]) == 0
    size, frames = _decoded(out)
    assert size == (200, 120) and len(frames) == data["episodes"][1]["steps"] + 1

    line = _main_error(capsys, "replay", str(results), "--scenario", "no-such-99")
    assert "no scenario 'no-such-99'" in line and name in line
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    assert "cannot read" in _main_error(capsys, "replay", str(bad), "--scenario", name)
    assert "does not exist" in _main_error(capsys, "replay", str(tmp_path / "missing"), "--scenario", name)
    assert "must end in .gif or .mp4" in _main_error(capsys, "replay", str(results), "--scenario", name,
                                                     "--out", str(tmp_path / "r.png"))


def test_render_human_without_a_display_is_one_line_and_exit_2(capsys):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    # a subprocess: nothing PyBullet prints may join the one line
    _one_line_error(_arl("evaluate", "--stage", "3d", "--controller", "hold", "--episodes", "1",
                         "--render", "human", env=env), "--render human", "no display")
    assert "stage 2d cannot" in _main_error(capsys, "evaluate", "--stage", "2d", "--episodes", "1", "--render", "human")


@pytest.mark.skipif(not __import__("shutil").which("ffmpeg"), reason="ffmpeg is not on PATH")
def test_mp4_replay_where_ffmpeg_exists(tmp_path):
    scenario = generate_suite("2d", 0, 1, seed=2)[0]
    env = ArmReachEnv("2d", EnvConfig(max_steps=10))
    _, trajectory = run_episode(env, make_controller("greedy", 2), scenario, record=True)
    path = save_replay(trajectory, tmp_path / "r.mp4", ReplayOptions(size=(160, 120)))
    assert path.stat().st_size > 0

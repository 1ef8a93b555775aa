import json
import subprocess
import sys

from arl.shared.runs.evaluation import evaluate
from arl.shared.runs.registry import make_controller
from arl.shared.task.scenario import save_suite
from arl.shared.task.suites import default_suite, generate_suite

EPISODE_KEYS = {"scenario", "success", "collided", "return", "steps", "final_goal_distance", "min_clearance"}
SUMMARY_KEYS = {"success_rate", "average_reward", "episode_length", "goal_distance_unsuccessful",
                "collision_rate", "mean_min_clearance"}


def test_greedy_beats_hold_and_same_seed_gives_same_numbers():
    suite = default_suite("2d", per_level=3, seed=1)
    greedy = evaluate(make_controller("greedy", 2), suite)
    assert set(greedy) == {"summary", "groups", "episodes"}  # without source=, the format of old
    again = evaluate(make_controller("greedy", 2), suite)
    hold = evaluate(make_controller("hold", 2), suite)
    assert greedy == again
    assert greedy["summary"]["success_rate"] > hold["summary"]["success_rate"] == 0.0
    assert set(greedy["groups"]) == {s.group for s in suite} and "open" in greedy["groups"]
    assert greedy["groups"]["open"]["success_rate"] == 1.0   # nothing in the way: straight line works
    r1 = evaluate(make_controller("random", 2, seed=5), suite)
    r2 = evaluate(make_controller("random", 2, seed=5), suite)
    assert r1 == r2


def _arl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "arl.shared.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_arl_evaluate_end_to_end_on_a_small_suite(tmp_path):
    suite_file = tmp_path / "suite.json"
    suite = generate_suite("2d", 1, 3, seed=2)
    save_suite(suite, suite_file)
    out = tmp_path / "results.json"
    rec = tmp_path / "rec"
    proc = _arl("evaluate", "--stage", "2d", "--controller", "greedy", "--suite", str(suite_file),
                "--out", str(out), "--record", str(rec))
    assert proc.returncode == 0, proc.stderr
    assert "success" in proc.stdout and all(s.group in proc.stdout for s in suite)  # a row per group
    results = json.loads(out.read_text())
    # the three result keys of evaluate(), and what `arl replay` needs to run an episode again
    assert set(results) == {"summary", "groups", "episodes", "source"}
    assert results["source"]["controller"] == "greedy" and results["source"]["suite"] == str(suite_file.resolve())
    assert SUMMARY_KEYS <= set(results["summary"])
    assert len(results["episodes"]) == 3 and all(EPISODE_KEYS <= set(e) for e in results["episodes"])
    assert len(list(rec.glob("*.png"))) == 3
    assert len(list(rec.glob("*.gif")) + list(rec.glob("*.mp4"))) == 3  # a replay beside each picture


def test_arl_evaluate_bad_suite_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps([{"name": "x-01", "stage": "2d", "goal": [0.5, 0.5],
                                "obstacles": [{"position": [0.1, 0.1], "radius": -1}]}]))
    proc = _arl("evaluate", "--suite", str(bad))
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0
    assert "Traceback" not in proc.stderr
    assert "bad.json: scenario 'x-01' (#0): field 'obstacles[0].radius'" in proc.stderr


def test_arl_unknown_controller_and_stage_mismatch_exit_2(tmp_path):
    proc = _arl("evaluate", "--controller", "teleport", "--episodes", "1")
    assert proc.returncode == 2 and "unknown controller 'teleport'" in proc.stderr
    proc = _arl("evaluate", "--controller", "ppo", "--episodes", "1")
    assert proc.returncode == 2 and "needs --checkpoint" in proc.stderr
    proc = _arl("evaluate", "--suite", str(tmp_path / "missing.json"))
    assert proc.returncode == 2 and "cannot read the suite file" in proc.stderr

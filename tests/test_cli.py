"""The arl CLI: every user mistake is one line on stderr and exit status 2, never a traceback."""

import json
import subprocess
import sys


def _arl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "shared.cli", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


def _one_line_error(proc, *fragments):
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.strip().splitlines() if line.startswith("arl: error:")]
    assert len(lines) == 1, proc.stderr
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


def test_plot_of_a_directory_that_is_not_a_run(tmp_path):
    _one_line_error(_arl("plot", str(tmp_path), "--out", str(tmp_path / "c.png")), "is not a training run")


def test_resume_of_a_directory_that_is_not_a_run(tmp_path):
    _one_line_error(_arl("train", "--resume", "--out", str(tmp_path / "nothing")), "cannot resume")


def test_corrupt_and_missing_checkpoints(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    _one_line_error(_arl("evaluate", "--controller", "ppo", "--checkpoint", str(bad), "--episodes", "1"),
                    "corrupt")
    _one_line_error(_arl("evaluate", "--controller", "ppo", "--checkpoint", str(tmp_path / "none.pt"),
                         "--episodes", "1"), "does not exist")


def test_bad_training_options(tmp_path):
    _one_line_error(_arl("train", "--timesteps", "0", "--out", str(tmp_path / "r")), "--timesteps must be >= 1")
    _one_line_error(_arl("train", "--stage", "5d", "--out", str(tmp_path / "r")), "unknown stage '5d'")
    _one_line_error(_arl("train", "--env", "Pendulum-v1", "--algo", "ppo-smdp", "--out", str(tmp_path / "r")),
                    "--env trains flat PPO only")
    _one_line_error(_arl("train", "--env", "NoSuchEnv-v9", "--out", str(tmp_path / "r")), "NoSuchEnv-v9")


def test_train_on_pendulum_then_evaluate_refuses_it(tmp_path):
    run = tmp_path / "pend"
    proc = _arl("train", "--env", "Pendulum-v1", "--algo", "ppo", "--timesteps", "2048", "--out", str(run))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (run / "checkpoints" / "latest.pt").exists() and (run / "learning_curve.png").exists()
    assert json.loads((run / "config.json").read_text())["env_id"] == "Pendulum-v1"
    _one_line_error(_arl("evaluate", "--controller", "ppo", "--checkpoint", str(run), "--episodes", "1"),
                    "Pendulum-v1")


def test_existing_run_is_not_overwritten(tmp_path):
    run = tmp_path / "r"
    assert _arl("train", "--algo", "ppo", "--timesteps", "2048", "--out", str(run)).returncode == 0
    _one_line_error(_arl("train", "--algo", "ppo", "--timesteps", "2048", "--out", str(run)),
                    "already holds a run")
    _one_line_error(_arl("evaluate", "--controller", "ppo-smdp", "--checkpoint", str(run), "--episodes", "1"),
                    "holds a ppo agent")


def test_bad_3d_suite_is_one_line_too(tmp_path):
    # pybullet prints its build time to stderr on import; the stage silences it
    bad = tmp_path / "bad3d.json"
    bad.write_text(json.dumps([{"name": "low-01", "stage": "3d", "goal": [0.5, 0.2, -0.1]}]))
    proc = _arl("evaluate", "--stage", "3d", "--suite", str(bad))
    _one_line_error(proc, "bad3d.json: scenario 'low-01' (#0): field 'goal'", "below the floor")
    assert proc.stderr.strip().count("\n") == 0

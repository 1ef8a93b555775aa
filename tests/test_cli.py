"""The arl CLI: every user mistake is one line on stderr and exit status 2, never a traceback."""

import json
import subprocess
import sys


def _arl(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "arl.shared.cli", *args], capture_output=True, text=True,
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


def test_config_overrides_and_files_are_checked_at_any_depth(tmp_path):
    _one_line_error(_arl("train", "--set", "env.reward.w_colision=1", "--out", str(tmp_path / "r")),
                    "unknown field 'env.reward.w_colision'")
    _one_line_error(_arl("train", "--set", "ppo.n_epochs=ten", "--out", str(tmp_path / "r")),
                    "'ppo.n_epochs' expects a whole number")
    bad = tmp_path / "run.json"
    bad.write_text(json.dumps({"algo": "ppo", "hybrid": {"mpc": {"horizn": 5}}}))
    _one_line_error(_arl("train", "--config", str(bad), "--out", str(tmp_path / "r")),
                    "run.json", "unknown field 'hybrid.mpc.horizn'")
    assert not (tmp_path / "r").exists()  # nothing half-written


def test_saved_config_reloads_to_the_same_run_and_resume_refuses_another_stage(tmp_path):
    run = tmp_path / "r"
    assert _arl("train", "--algo", "ppo", "--timesteps", "1024", "--set", "n_steps=256", "eval_episodes=2",
                "--out", str(run)).returncode == 0
    again = tmp_path / "again"
    assert _arl("train", "--config", str(run / "config.json"), "--out", str(again)).returncode == 0
    assert json.loads((run / "config.json").read_text()) == json.loads((again / "config.json").read_text())
    rows = [(run / "progress.csv").read_text().splitlines()[-1].split(",")[:4],
            (again / "progress.csv").read_text().splitlines()[-1].split(",")[:4]]
    assert rows[0] == rows[1]  # same seed and config: the same numbers
    _one_line_error(_arl("train", "--resume", "--stage", "3d", "--out", str(run)), "stage-2d run")


def test_plot_of_malformed_run_files_and_bad_episode_counts(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{}")
    (run / "progress.csv").write_text("timesteps,return_mean\n100,abc\n")
    _one_line_error(_arl("plot", str(run), "--out", str(tmp_path / "c.png")), "line 2", "'return_mean'")
    (run / "progress.csv").write_text("timesteps,return_mean\n100,1.0\n")
    (run / "config.json").write_text("{broken")
    _one_line_error(_arl("plot", str(run), "--out", str(tmp_path / "c.png")), "config.json: not valid JSON")
    for n in ("0", "-3"):
        _one_line_error(_arl("evaluate", "--episodes", n), "--episodes must be >= 1")


def test_checkpoint_without_config_is_refused(tmp_path):
    import torch

    path = tmp_path / "noconfig.pt"
    torch.save({"format": "arl-checkpoint-1", "agent": {}}, path)
    _one_line_error(_arl("evaluate", "--controller", "ppo", "--checkpoint", str(path), "--episodes", "1"),
                    "has no config")

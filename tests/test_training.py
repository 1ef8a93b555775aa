"""Tests of shared/training.py, shared/agents.py and shared/curves.py on short real runs."""

import csv
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest
import torch
from arl.shared.control.options import OptionsConfig
from arl.shared.errors import ToolkitError
from arl.shared.runs.agents import load_agent, make_policy_controller
from arl.shared.runs.checkpoints import read_checkpoint
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.runs.hooks import OPTION_COLUMNS, PROGRESS_COLUMNS, validation_suite
from arl.shared.runs.registry import make_controller
from arl.shared.runs.training import train
from arl.shared.task.curriculum import CurriculumConfig
from arl.shared.task.env import ArmReachEnv
from arl.shared.viz.curves import plot_learning_curves


def tiny(algo="ppo", **over):
    """A few updates on the open 2D task: enough to exercise every file a run writes."""
    cfg = make_preset("quick", algo)
    cfg = replace(cfg, total_timesteps=512, n_steps=128, num_envs=2, eval_every=256, eval_episodes=3,
                  checkpoint_every=256, ppo=replace(cfg.ppo, n_epochs=2, batch_size=64))
    return replace(cfg, **over)


def rows(run):
    with (run / "progress.csv").open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    return train(tiny(), tmp_path_factory.mktemp("runs") / "tiny", progress=False)


def test_run_directory_holds_config_progress_checkpoints_and_eval(tiny_run):
    assert json.loads((tiny_run / "config.json").read_text())["algo"] == "ppo"
    table = rows(tiny_run)
    assert set(PROGRESS_COLUMNS) <= set(table[0])
    assert [int(r["timesteps"]) for r in table] == [256, 512]
    assert all(r["eval_success_rate"] != "" for r in table)  # eval_every 256
    assert (tiny_run / "checkpoints" / "step_00000256.pt").exists()
    assert (tiny_run / "checkpoints" / "latest.pt").exists()
    assert "summary" in json.loads((tiny_run / "eval.json").read_text())


def test_checkpoint_round_trip_restores_weights_and_normaliser(tiny_run):
    state = read_checkpoint(tiny_run)
    agent, config = load_agent(tiny_run)
    assert config.to_dict() == TrainConfig.from_dict(state["config"]).to_dict()
    for k, v in state["agent"]["policy"].items():
        assert torch.equal(agent.policy.state_dict()[k], v)
    np.testing.assert_array_equal(agent.obs_rms.mean, state["agent"]["obs_rms"]["mean"])
    assert agent.obs_rms.count == state["agent"]["obs_rms"]["count"] > 100  # really trained statistics
    obs = np.random.default_rng(0).normal(size=(4, agent.obs_dim)).astype(np.float32)
    again, _ = load_agent(tiny_run / "checkpoints" / "latest.pt")
    np.testing.assert_array_equal(agent.act(agent.obs_rms.normalize(obs), True)[0],
                                  again.act(again.obs_rms.normalize(obs), True)[0])


def test_same_seed_and_config_give_the_same_numbers(tiny_run, tmp_path):
    other = train(tiny(), tmp_path / "again", progress=False)
    skip = {"steps_per_s", "time_s"}
    for a, b in zip(rows(tiny_run), rows(other)):
        assert {k: v for k, v in a.items() if k not in skip} == {k: v for k, v in b.items() if k not in skip}


def test_resume_continues_from_the_saved_step_without_duplicated_rows(tiny_run, tmp_path):
    run = tmp_path / "interrupted"
    shutil.copytree(tiny_run, run)
    # pretend the run died after the 512 row was written but before its checkpoint
    shutil.copy(run / "checkpoints" / "step_00000256.pt", run / "checkpoints" / "latest.pt")
    train(replace(tiny(), total_timesteps=1024), run, resume=True, progress=False)
    steps = [int(r["timesteps"]) for r in rows(run)]
    assert steps == [256, 512, 768, 1024]
    assert read_checkpoint(run)["timesteps"] == 1024
    assert read_checkpoint(run)["updates"] == 4


def test_resume_and_load_errors_name_the_problem(tmp_path, tiny_run):
    with pytest.raises(ToolkitError, match="not a training run"):
        train(None, tmp_path / "nothing", resume=True, progress=False)
    with pytest.raises(ToolkitError, match="already holds a run"):
        train(tiny(), tiny_run, progress=False)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ToolkitError, match="corrupt"):
        load_agent(bad)
    with pytest.raises(ToolkitError, match="does not exist"):
        load_agent(tmp_path / "missing.pt")
    with pytest.raises(ToolkitError, match="--controller ppo"):
        make_policy_controller(tiny_run, algo="ppo-smdp")


def test_plot_on_a_real_run_directory(tiny_run, tmp_path):
    out = plot_learning_curves([tiny_run, tiny_run], tmp_path / "curves.png", labels=["a", "b"])
    assert out.stat().st_size > 5000
    with pytest.raises(ToolkitError, match="not a training run"):
        plot_learning_curves([tmp_path], tmp_path / "x.png")


def test_smdp_agent_trains_and_evaluates_through_the_option_executor(tmp_path):
    run = train(tiny("ppo-smdp", n_steps=64), tmp_path / "smdp", progress=False)
    table = rows(run)
    assert int(table[-1]["timesteps"]) >= 512
    controller = make_policy_controller(run, algo="ppo-smdp")
    env = ArmReachEnv("2d", TrainConfig.from_dict(json.loads((run / "config.json").read_text())).env)
    obs, info = env.reset(seed=1)
    controller.reset(env)
    for _ in range(20):
        obs, _, term, trunc, info = env.step(controller.act(obs, info))
        if term or trunc:
            break
    assert 1 <= controller.decisions <= env.steps


def test_train_works_on_a_generic_gymnasium_env(tmp_path):
    cfg = TrainConfig(env_id="Pendulum-v1", total_timesteps=400, n_steps=200, eval_every=0, eval_episodes=1,
                      checkpoint_every=0)
    run = train(cfg, tmp_path / "pendulum", progress=False)
    agent, _ = load_agent(run)
    assert agent.obs_dim == 3
    # the logged evaluation is the saved policy's deterministic return on the evaluation seed, step for step
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=cfg.eval_seed)
    ret, done = 0.0, False
    while not done:
        action = agent.act(agent.obs_rms.normalize(obs[None]), deterministic=True)[0][0]
        obs, reward, terminated, truncated, _ = env.step(np.clip(action, env.action_space.low, env.action_space.high))
        ret, done = ret + float(reward), terminated or truncated
    env.close()
    assert float(rows(run)[-1]["eval_return_mean"]) == pytest.approx(ret, rel=1e-5)


#: training seeds of the learning test: it asserts on their median, so one unlucky seed cannot fail it
LEARNING_SEEDS = (0, 1, 2)


@pytest.mark.slow
def test_short_training_run_beats_random_and_hold(tmp_path):
    """Flat PPO on the open level (no curriculum), 40k steps per seed: the median seed reaches most open goals
    and beats the random and hold controllers by far. One seed at a threshold failed on float rounding alone
    (the same gradients to 1e-8, other rounding moved seed 0 from 1.0 to 0.55 at 30k steps); the median of
    three needs two seeds to fail together."""
    import statistics

    from arl.shared.runs.evaluation import evaluate

    learned = []
    for seed in LEARNING_SEEDS:
        cfg = replace(make_preset("quick", "ppo"), seed=seed, total_timesteps=40_000, eval_every=0, eval_episodes=20,
                      curriculum=CurriculumConfig(enabled=False, levels=(0,)))
        run = train(cfg, tmp_path / f"learn_s{seed}", progress=False)
        learned.append(evaluate(make_policy_controller(run), validation_suite(cfg), cfg.env, "2d")["summary"]["success_rate"])
    scenarios = validation_suite(cfg)
    random_ = evaluate(make_controller("random", 2), scenarios, cfg.env, "2d")["summary"]["success_rate"]
    hold = evaluate(make_controller("hold", 2), scenarios, cfg.env, "2d")["summary"]["success_rate"]
    median = statistics.median(learned)
    assert median >= 0.6 and median >= random_ + 0.4 and median >= hold + 0.4, (learned, random_, hold)


@pytest.mark.parametrize("algo", ["ppo", "ppo-smdp", "ppo-smdp-mpc"])
def test_every_learner_trains_exactly_its_step_budget(tmp_path, algo):
    # 700 is neither a multiple of the rollout (2 x 128) nor of a macro-action: the last rollout is cut
    cfg = tiny(algo, total_timesteps=700, eval_episodes=0, checkpoint_every=0)
    run = train(cfg, tmp_path / algo, progress=False)
    assert int(rows(run)[-1]["timesteps"]) == 700
    assert read_checkpoint(run)["timesteps"] == 700


def test_option_columns_sum_to_one_for_smdp_runs_and_are_empty_for_flat_ppo(tmp_path, tiny_run):
    for row in rows(tiny_run):
        assert all(row[c] == "" for c in OPTION_COLUMNS)
    run_config = tiny("ppo-smdp", eval_episodes=0)
    run = train(run_config, tmp_path / "smdp", progress=False)
    for row in rows(run):
        shares = [float(row[c]) for c in OPTION_COLUMNS if c.startswith("option_share_")]
        assert sum(shares) == pytest.approx(1.0, abs=1e-5)   # each share is written with 6 digits
        cfg = OptionsConfig()   # a decision allows d steps, Move to Configuration a share of the steps left
        episode = run_config.env.max_steps or 400
        assert 1 <= float(row["duration_run_mean"]) <= float(row["duration_chosen_mean"]) \
            <= max(cfg.max_duration, cfg.configuration_time_share * episode)
        assert float(row["mpc_step_share"]) == 0.0  # ppo-smdp has no MPC layer


def test_tensorboard_logs_the_same_final_scalars_as_progress_csv(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run = train(tiny(eval_episodes=0), tmp_path / "tb", progress=False, tensorboard=tmp_path / "tb" / "tensorboard")
    events = EventAccumulator(str(tmp_path / "tb" / "tensorboard"))
    events.Reload()
    last = rows(run)[-1]
    for column, tag in (("return_mean", "rollout/ep_rew_mean"), ("approx_kl", "train/approx_kl"),
                        ("entropy", "train/entropy_loss")):
        scalar = events.Scalars(tag)[-1]
        assert scalar.step == int(last["timesteps"])
        assert scalar.value == pytest.approx(float(last[column]), rel=1e-5)


def test_arl_plot_options_draws_an_smdp_run_and_refuses_flat_ppo(tmp_path, tiny_run):
    import subprocess
    import sys

    run = train(tiny("ppo-smdp", eval_episodes=2), tmp_path / "smdp", progress=False)
    out = tmp_path / "options.png"
    proc = subprocess.run([sys.executable, "-m", "arl.shared.cli", "plot", str(run), "--options", "--episodes", "2",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.stat().st_size > 10_000
    proc = subprocess.run([sys.executable, "-m", "arl.shared.cli", "plot", str(tiny_run), "--options",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "needs ppo-smdp or ppo-smdp-mpc" in proc.stderr


# -- one run folder, one writer; faults end cleanly --------------------------------------------------
def _short(**over):
    from arl.shared.runs.config import make_preset

    settings = {"total_timesteps": 512, "n_steps": 64, "eval_episodes": 0, "checkpoint_every": 256,
                "vector": "serial", **over}
    return replace(make_preset("quick", "ppo", "2d"), **settings)


def test_a_run_folder_has_one_writer_at_a_time(tmp_path):
    import fcntl

    from arl.shared.errors import ToolkitError

    out = tmp_path / "run"
    out.mkdir()
    holder = (out / "train.lock").open("a+")
    fcntl.flock(holder, fcntl.LOCK_EX | fcntl.LOCK_NB)
    holder.write("4242\n")
    holder.flush()
    with pytest.raises(ToolkitError, match=r"another process \(pid 4242\)"):
        train(_short(), out, progress=False)
    holder.close()
    train(_short(), out, progress=False)   # released: it trains
    assert (out / "checkpoints" / "latest.pt").exists()


def test_a_run_killed_before_its_first_checkpoint_starts_again_from_zero_on_resume(tmp_path):
    from arl.shared.errors import ToolkitError

    out = tmp_path / "run"
    train(_short(), out, progress=False)
    (out / "checkpoints" / "latest.pt").unlink()
    for step in (out / "checkpoints").glob("step_*.pt"):
        step.unlink()
    with pytest.raises(ToolkitError, match=r"pass --resume to continue it \(from step 0"):
        train(_short(), out, progress=False)
    notes = []
    train(None, out, resume=True, progress=False, notify=notes.append)
    assert any("starting it again from step 0" in n for n in notes)
    assert int(rows(out)[-1]["timesteps"]) == 512 and len(rows(out)) == 4


def test_a_resume_cuts_a_partial_or_later_tail_of_progress_csv_and_says_so(tmp_path):
    out = tmp_path / "run"
    train(_short(total_timesteps=256), out, progress=False)
    csv_path = out / "progress.csv"
    lines = csv_path.read_text().splitlines()
    csv_path.write_text("\n".join(lines + [lines[-1].replace("256", "9999", 1), "300,1,2"]) + "\n")
    notes = []
    train(_short(), out, resume=True, progress=False, notify=notes.append)
    assert any("cut 2 row(s)" in n for n in notes)
    steps = [int(r["timesteps"]) for r in rows(out)]
    assert steps == sorted(steps) and steps[-1] == 512 and 9999 not in steps


def test_a_resume_with_other_settings_is_refused_naming_them_and_a_longer_run_is_not(tmp_path):
    from arl.shared.errors import ToolkitError

    out = tmp_path / "run"
    train(_short(total_timesteps=256), out, progress=False)
    with pytest.raises(ToolkitError, match=r"other settings: algo \('ppo' -> 'ppo-smdp'\).*ppo.learning_rate"):
        bad = _short(algo="ppo-smdp")
        train(replace(bad, ppo=replace(bad.ppo, learning_rate=1e-2)), out, resume=True, progress=False)
    with pytest.raises(ToolkitError, match=r"--timesteps 100: it has trained 256 steps"):
        train(_short(total_timesteps=100), out, resume=True, progress=False)
    train(_short(total_timesteps=512, vector="async"), out, resume=True, progress=False)
    assert int(rows(out)[-1]["timesteps"]) == 512


def test_a_dead_env_copy_ends_the_run_in_one_line_with_a_usable_checkpoint(tmp_path, monkeypatch):
    from arl.shared.errors import ToolkitError
    from arl.shared.runs import copies

    calls = {"n": 0}
    real = copies.InProcessCopies.rollouts

    def dies_on_the_third(self, requests):
        calls["n"] += 1
        if calls["n"] == 3:
            raise ToolkitError("env copy 1 (process 7) was killed by signal 9; the run stopped")
        return real(self, requests)

    monkeypatch.setattr(copies.InProcessCopies, "rollouts", dies_on_the_third)
    out = tmp_path / "run"
    with pytest.raises(ToolkitError, match="env copy 1"):
        train(_short(checkpoint_every=10**9), out, progress=False)
    from arl.shared.runs.checkpoints import read_checkpoint

    assert read_checkpoint(out)["timesteps"] == 256        # the two updates before it, kept
    monkeypatch.undo()
    train(None, out, resume=True, progress=False)
    assert int(rows(out)[-1]["timesteps"]) == 512

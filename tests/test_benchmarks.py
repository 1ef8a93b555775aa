"""Tests of benchmarks/bench_throughput.py, bench_hybrid.py and bench_slack.py: they measure what they say."""

import arl.shared  # noqa: F401 - registers the env ids
import gymnasium as gym
import pytest
from arl.bench import bench_hybrid, bench_throughput
from arl.shared.config import config_to_dict
from arl.shared.control.config import ArmMPCConfig
from arl.shared.task.env import EnvConfig


def test_throughput_benchmark_trains_both_sides_on_the_same_task_and_settings():
    ours = bench_throughput.our_config(8192)
    env = bench_throughput.make_sb3_env()
    assert bench_throughput.our_settings(ours) == bench_throughput.sb3_settings(bench_throughput.sb3_kwargs(), env)
    # the task is the registered env's own (its default difficulty), no curriculum on our side
    registered = gym.make("ARL/PlanarArmReach-v0").unwrapped
    assert config_to_dict(ours.env) == config_to_dict(env.config) == config_to_dict(registered.config)
    assert ours.env.difficulty == EnvConfig().difficulty and not ours.curriculum.enabled
    assert (ours.num_envs, ours.n_steps, ours.ppo.batch_size, ours.ppo.n_epochs) == (1, 2048, 64, 10)
    env.close()


def test_the_settings_comparison_sees_a_difference_on_either_side():
    """Each setting is read from its side's configuration, so a change on one side alone is caught."""
    from dataclasses import replace

    ours = bench_throughput.our_config(8192)
    env = bench_throughput.make_sb3_env()
    sb3 = bench_throughput.sb3_settings(bench_throughput.sb3_kwargs(), env)
    for wrap, key in ((gym.wrappers.NormalizeObservation, "normalize_obs"), (gym.wrappers.NormalizeReward, "normalize_reward")):
        wrapped = bench_throughput.sb3_settings(bench_throughput.sb3_kwargs(), wrap(env))
        assert wrapped[key] and {k for k in sb3 if wrapped[k] != sb3[k]} == {key}
    vector = gym.vector.SyncVectorEnv([bench_throughput.make_sb3_env] * 2)
    two = bench_throughput.sb3_settings(bench_throughput.sb3_kwargs(), vector)
    assert (two["num_envs"], two["rollout"]) == (2, 2 * bench_throughput.N_STEPS)
    vector.close()
    for change, key in (({"normalize_obs": True}, "normalize_obs"), ({"normalize_reward": True}, "normalize_reward"),
                        ({"ent_coef": 0.0}, "ent_coef"), ({"hidden": (64, 64)}, "hidden_pi")):
        theirs = bench_throughput.our_settings(replace(ours, ppo=replace(ours.ppo, **change)))
        assert theirs[key] != sb3[key] and theirs != sb3, key
    env.close()


def test_the_sb3_side_builds_the_network_the_settings_claim():
    sb3 = pytest.importorskip("stable_baselines3")
    import torch

    env = bench_throughput.make_sb3_env()
    model = sb3.PPO("MlpPolicy", env, **bench_throughput.sb3_kwargs())
    linear = [m.out_features for m in model.policy.mlp_extractor.policy_net if isinstance(m, torch.nn.Linear)]
    assert linear == list(bench_throughput.HIDDEN)
    assert isinstance(model.policy.mlp_extractor.policy_net[1], torch.nn.Tanh)
    assert torch.all(model.policy.log_std == 0.0)
    assert (model.n_steps, model.batch_size, model.n_epochs) == (2048, 64, 10)
    env.close()


def test_the_hybrid_benchmark_divides_trained_steps_not_requested_ones(monkeypatch):
    def fake_train(config, out, progress):
        from pathlib import Path

        Path(out).mkdir(parents=True)
        (Path(out) / "config.json").write_text("{}")
        (Path(out) / "progress.csv").write_text("timesteps,time_s\n300,0.1\n700,0.2\n")  # stopped short
        return Path(out)

    clock = iter(range(100))
    monkeypatch.setattr(bench_hybrid, "train", fake_train)
    monkeypatch.setattr(bench_hybrid.time, "perf_counter", lambda: float(next(clock)))  # each call takes 1 s
    out = bench_hybrid.run("2d", steps=8000, repeats=1)
    assert out["ppo-smdp_steps_trained"] == [700] and out["ppo-smdp_steps_per_s"] == pytest.approx(700.0)


@pytest.mark.parametrize("argv", [["--rounds", "0"], ["--steps", "-1"], ["--rounds", "two"]])
def test_a_benchmark_count_below_one_is_a_usage_error(argv, capsys):
    from arl.bench import bench_throughput

    with pytest.raises(SystemExit) as exit_:
        bench_throughput.main(argv)
    assert exit_.value.code == 2
    assert "error: argument" in capsys.readouterr().err


def test_a_benchmark_whose_optional_package_is_missing_ends_in_one_line(monkeypatch, capsys):
    """``arl bench throughput`` without stable-baselines3 installed: the one-line error naming the extra."""
    import builtins

    from arl.shared import cli

    real_import = builtins.__import__

    def no_sb3(name, *args, **kwargs):
        if name.split(".")[0] == "stable_baselines3":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_sb3)
    monkeypatch.setattr(bench_throughput, "run_ours", lambda *a, **k: (1.0, 1.0, 1))
    code = cli.main(["bench", "throughput", "--rounds", "1", "--steps", "64"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert "stable_baselines3" in err[0] and ".[bench]" in err[0]


def test_the_slack_benchmark_runs_each_controller_at_each_penalty(tmp_path, monkeypatch):
    from arl.bench import bench_slack
    from arl.shared.runs.agents import build_agent
    from arl.shared.runs.checkpoints import save_checkpoint
    from arl.shared.runs.config import make_preset
    from arl.shared.runs.vector_env import make_env

    config = make_preset("quick", "ppo-smdp-mpc", "2d")
    env = make_env(config)
    agent = build_agent(config, env.observation_space, env.action_space)
    env.close()
    checkpoint = tmp_path / "latest.pt"
    save_checkpoint(checkpoint, agent, config, {"timesteps": 0, "episodes": 0, "updates": 0})
    seen = []

    def row(controller, scenarios, stage, level, draws):   # what each row would evaluate, not the evaluation
        if controller.name == "mpc":
            mpc = controller.env_mpc.base_config
        else:   # the hybrid's low level builds its MPC from its config at the first step
            mpc = controller.executor.config.low_level.config.mpc
        seen.append((controller.name, mpc.slack_penalty, mpc.solver_options["on_infeasible"], len(scenarios), stage,
                     level, draws))
        return {"success": 0, "collision": 0, "n": len(scenarios), "by_kind": {}, "failed": []}

    monkeypatch.setattr(bench_slack, "row", row)
    out = bench_slack.run([str(checkpoint)], ["suites/tune_walls_2d.json"], [1e3, 1e5], mpc=True)
    assert seen == [("ppo-smdp-mpc", 1e3, "brake", 30, "2d", "none", 1), ("ppo-smdp-mpc", 1e5, "brake", 30, "2d", "none", 1),
                    ("mpc", 1e3, "brake", 30, "2d", "none", 1), ("mpc", 1e5, "brake", 30, "2d", "none", 1)]
    assert list(out["suites"]["suites/tune_walls_2d.json"]) == [
        f"{checkpoint}, penalty 1000", f"{checkpoint}, penalty 100000", "MPC alone, penalty 1000",
        "MPC alone, penalty 100000"]
    seen.clear()
    out = bench_slack.run([str(checkpoint)], ["suites/tune_walls_2d.json"], [1e5], mpc=True,
                          on_infeasible=["brake", "clarabel"], level="moderate", draws=3)
    assert [(name, setting, level, draws) for name, _, setting, _, _, level, draws in seen] == [
        ("ppo-smdp-mpc", "brake", "moderate", 3), ("mpc", "brake", "moderate", 3),
        ("ppo-smdp-mpc", "clarabel", "moderate", 3), ("mpc", "clarabel", "moderate", 3)]
    assert list(out["suites"]["suites/tune_walls_2d.json"]) == [
        f"{checkpoint}, penalty 100000, brake", "MPC alone, penalty 100000, brake",
        f"{checkpoint}, penalty 100000, clarabel", "MPC alone, penalty 100000, clarabel"]


def test_the_slack_benchmarks_row_pools_the_draws_of_a_level_and_counts_fallbacks(monkeypatch):
    from arl.bench import bench_slack
    from arl.shared.control.hybrid import MPCBaselineController
    from arl.shared.task.scenario import load_suite_for_stage

    levels = []
    real = bench_slack.evaluate

    def evaluate(controller, scenarios, env, stage):
        levels.append((env.perturb.level, env.perturb.draw))
        return real(controller, scenarios, env, stage)

    monkeypatch.setattr(bench_slack, "evaluate", evaluate)
    scenarios = load_suite_for_stage("suites/tune_walls_2d.json", "2d")[:2]
    controller = MPCBaselineController(2, config=ArmMPCConfig(solver_options={"on_infeasible": "clarabel"}))
    out = bench_slack.row(controller, scenarios, "2d", "mild", 2)
    assert levels == [("mild", 0), ("mild", 1)] and out["n"] == 4
    assert out["fallbacks"] >= 0 and out["resolves"] >= 0
    assert all(name.endswith(("@0", "@1")) for name in out["failed"])


@pytest.mark.parametrize("penalty", ["0", "-5", "inf", "nan"])
def test_a_slack_penalty_not_above_zero_is_a_usage_error(penalty, capsys):
    from arl.bench import bench_slack

    with pytest.raises(SystemExit) as exit_:
        bench_slack.main(["--checkpoint", "x.pt", "--suite", "suites/tune_2d.json", "--penalties", penalty])
    assert exit_.value.code == 2
    assert "--penalties" in capsys.readouterr().err


def test_the_recovery_benchmark_without_detours_runs_move_to_configuration_alone_beside_off():
    from arl.bench.bench_recovery import variants
    from arl.shared.runs.config import make_preset

    config = make_preset("standard", "ppo-smdp-mpc", "2d")
    rows = variants(config, None, [15, 25], reconfigure=True, detours=False)
    assert list(rows) == ["off", "window 15, reconfigure", "window 25, reconfigure"]
    assert all(r.sides == () for r in rows.values())
    assert [r.reconfigure for r in rows.values()] == [False, True, True]
    with_detours = variants(config, None, [25], reconfigure=True)
    assert list(with_detours) == ["off", "window 25", "window 25, reconfigure"]
    assert with_detours["window 25"].sides == ("left", "right")
    # the preset's own clear configuration is a row setting: off unless asked for, then in every row but off
    assert config.options.recovery.clear_configuration
    assert not any(r.clear_configuration for r in with_detours.values())
    clearing = variants(config, None, [25], reconfigure=True, clear=True)
    assert [r.clear_configuration for r in clearing.values()] == [False, True, True]
    assert clearing["window 25, reconfigure"].reconfigure and not clearing["off"].sides


def test_the_recovery_benchmark_refuses_no_detours_without_reconfigure(capsys):
    from arl.bench.bench_recovery import main

    with pytest.raises(SystemExit) as exit_:
        main(["--checkpoint", "x.pt", "--suite", "s.json", "--no-detours"])
    assert exit_.value.code == 2 and "--no-detours needs --reconfigure" in capsys.readouterr().err

"""Tests of shared/compare.py: ``arl compare`` end to end on a tiny budget, resuming, its errors."""

import csv
import json
import shutil
import subprocess
import sys

import pytest
import torch

from shared.errors import ToolkitError
from shared.experiments.compare import (
    LABELS,
    METHODS,
    METRICS,
    CompareConfig,
    apply_overrides,
    train_config,
    training_wall_clock,
    verdict,
)
from shared.task.scenario import save_suite
from shared.task.suites import default_suite

#: a few updates per method; intermediate checkpoints so an interruption can be simulated
TINY = ["--seeds", "0", "1", "--timesteps", "1000", "--override", "n_steps=64",
        "--override", "eval_episodes=2", "--override", "checkpoint_every=256"]


def arl(*args, cwd):
    return subprocess.run([sys.executable, "-m", "shared.cli", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    save_suite(default_suite("2d", per_level=1, seed=3), root / "suite4.json")  # one scenario per level
    proc = arl("compare", "--suite", str(root / "suite4.json"), "--out", str(root / "out"), *TINY, cwd=root)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return root, proc


def test_compare_writes_every_file_with_every_row_and_column(tiny):
    root, proc = tiny
    out = root / "out"
    for name in ("table.md", "table.csv", "results.json", "comparison.png", "learning_curves.png", "suite.json"):
        assert (out / name).exists(), name
    for png in ("comparison.png", "learning_curves.png"):
        assert (out / png).stat().st_size > 10_000
    with (out / "table.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [r["method"] for r in rows] == list(METHODS)
    for metric in METRICS:
        assert f"{metric.key}_mean" in rows[0] and f"{metric.key}_std" in rows[0]
    by_method = {r["method"]: r for r in rows}
    for name in ("ppo", "ppo-smdp", "ppo-smdp-mpc", "mpc", "greedy", "random"):
        assert by_method[name]["success_rate_mean"] != ""
    assert by_method["mpc"]["mpc_solve_ms_median_mean"] != ""
    assert by_method["ppo-smdp-mpc"]["mpc_solve_ms_median_mean"] != ""
    assert by_method["ppo"]["train_time_s_mean"] != "" and by_method["greedy"]["train_time_s_mean"] == ""

    results = json.loads((out / "results.json").read_text())
    methods = results["methods"]
    assert [methods[m]["n"] for m in METHODS] == [2, 2, 2, 1, 1, 2]  # deterministic baselines run once
    assert methods["greedy"]["std"]["success_rate"] == 0.0
    for algo in ("ppo", "ppo-smdp", "ppo-smdp-mpc"):
        for run in methods[algo]["runs"]:
            assert run["timesteps"] >= 1000 and run["train_time_s"] > 0
            assert (out / run["run_dir"] / "eval.json").exists()
    assert results["suite"]["scenarios"] == 4

    table = (out / "table.md").read_text()
    for label in LABELS.values():
        assert f"| {label} |" in table
    for paper_value in ("| 42 |", "| 61 |", "| 83 |", "| 67.2 |", "| 98.7 |", "| 156.3 |", "| 312 |", "| 258 |", "| 213 |"):
        assert paper_value in table
    assert "Best success rate:" in table and "Best success rate:" in proc.stdout


def test_second_invocation_reuses_finished_runs_and_resumes_an_interrupted_one(tiny):
    root, _ = tiny
    out = root / "out"
    latest = {p.parent.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/checkpoints/latest.pt")}
    baselines = {p.name: p.stat().st_mtime_ns for p in out.glob("baselines/*.json")}
    assert len(latest) == 6 and len(baselines) == 4
    # interrupt ppo_s1 after its first checkpoint: latest.pt is the 256-step one and there is no eval.json
    run = out / "runs" / "ppo_s1"
    shutil.copy(run / "checkpoints" / "step_00000256.pt", run / "checkpoints" / "latest.pt")
    (run / "eval.json").unlink()
    first_checkpoint = (run / "checkpoints" / "step_00000256.pt").stat().st_mtime_ns

    proc = arl("compare", "--suite", str(root / "suite4.json"), "--out", str(out), "--workers", "1", *TINY,
               cwd=root)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "jobs run 1, reused 9" in proc.stdout
    for key, mtime in latest.items():
        if key != "ppo_s1":
            assert (out / "runs" / key / "checkpoints" / "latest.pt").stat().st_mtime_ns == mtime, key
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("baselines/*.json")} == baselines
    # resumed, not restarted: the 256-step checkpoint is untouched and progress.csv has no repeated rows
    assert (run / "checkpoints" / "step_00000256.pt").stat().st_mtime_ns == first_checkpoint
    assert torch.load(run / "checkpoints" / "latest.pt", weights_only=False)["timesteps"] >= 1000
    with (run / "progress.csv").open() as f:
        steps = [int(r["timesteps"]) for r in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] >= 1000 and (run / "eval.json").exists()


def test_a_bad_suite_is_one_line_and_exit_status_2(tmp_path):
    bad = default_suite("2d", per_level=1, seed=0, levels=(1,))[0].to_dict()
    bad["obstacles"][0]["radius"] = -0.1
    (tmp_path / "bad.json").write_text(json.dumps([bad]))
    save_suite(default_suite("3d", per_level=1, seed=0, levels=(0,)), tmp_path / "kuka.json")
    for suite, says in (("bad.json", "radius"), ("kuka.json", "--stage is 2d"), ("missing.json", "cannot read")):
        proc = arl("compare", "--stage", "2d", "--suite", str(tmp_path / suite), "--out", str(tmp_path / "o"),
                   cwd=tmp_path)
        assert proc.returncode == 2, proc.stderr
        # pybullet's C module prints its build banner when the 3D stage loads; that line is not ours
        lines = [x for x in proc.stderr.strip().splitlines() if not x.startswith("pybullet build time")]
        assert len(lines) == 1 and lines[0].startswith("arl: error:") and says in lines[0], proc.stderr
    assert not (tmp_path / "o" / "runs").exists()  # nothing was trained


def test_training_wall_clock_sums_the_segments_of_a_resumed_run(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    # time_s restarts from 0 where the run was resumed (after the 3 s row)
    (tmp_path / "progress.csv").write_text("timesteps,time_s\n100,1.0\n200,3.0\n300,0.5\n400,2.0\n")
    assert training_wall_clock(tmp_path) == pytest.approx(5.0)


def _method(rate, std=0.0, kind="learned"):
    return {"mean": {"success_rate": rate}, "std": {"success_rate": std}, "kind": kind}


def test_verdict_says_when_a_baseline_beats_the_hybrid():
    methods = {"ppo": _method(0.3), "ppo-smdp": _method(0.5), "ppo-smdp-mpc": _method(0.6, 0.05),
               "mpc": _method(0.7, kind="baseline"), "greedy": _method(0.6, kind="baseline"),
               "random": _method(0.0, kind="baseline")}
    v = verdict(methods)
    assert v["best_success"] == ["mpc"]
    assert "beaten on success rate by MPC alone" in v["text"] and "a baseline" in v["text"]
    assert v["paper_order_reproduced"] is True and "holds here" in v["text"]
    methods["mpc"] = _method(0.5, kind="baseline")
    v = verdict(methods)
    assert "tied for the best success rate with greedy" in v["text"]


def test_overrides_reach_every_learned_config_and_unknown_fields_are_clear_errors():
    config = CompareConfig(seeds=(4,), timesteps=2000, train_overrides={"n_steps": 32, "ppo.n_epochs": 2})
    for algo in ("ppo", "ppo-smdp", "ppo-smdp-mpc"):
        cfg = train_config(config, algo, 4)
        assert (cfg.seed, cfg.total_timesteps, cfg.n_steps, cfg.ppo.n_epochs) == (4, 2000, 32, 2)
    with pytest.raises(ToolkitError, match="no field 'n_step'"):
        apply_overrides(cfg, {"n_step": 3})
    with pytest.raises(ToolkitError, match="ppo has no field 'lr'"):
        apply_overrides(cfg, {"ppo.lr": 3})
    with pytest.raises(ToolkitError, match="duplicates"):
        CompareConfig(seeds=(1, 1))

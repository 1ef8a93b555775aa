"""Tests of shared/experiments/compare.py and scheduler.py: ``arl compare`` end to end on a tiny budget,
equal trained steps, resuming, the Ray backend against the local one, and one-line errors."""

import csv
import json
import shutil
import socket
import subprocess
import sys
from dataclasses import replace

import pytest
import torch
from arl.shared.errors import ToolkitError
from arl.shared.experiments import compare as compare_module
from arl.shared.experiments.compare import (
    LABELS,
    LEARNED,
    CompareConfig,
    plan_jobs,
    run_comparison,
    train_config,
)
from arl.shared.experiments.report import compare_intervals, interval_cell
from arl.shared.experiments.scheduler import Job, run_local
from arl.shared.runs.provenance import RUN_PROVENANCE, code_fingerprint
from arl.shared.task.scenario import save_suite
from arl.shared.task.suites import default_suite

TIMESTEPS = 512
#: the rows of the tiny compare: every row but the planner's (its ~5 s per episode would double the
#: test; test_a_registered_planner_gets_its_row covers how a row joins)
ROWS = ("ppo", "ppo-smdp", "ppo-smdp-mpc", "mpc", "greedy", "random")
#: a few updates per method, no validation runs of training's own; an intermediate checkpoint so an
#: interruption can be simulated
TINY = ["--seeds", "0", "1", "--timesteps", str(TIMESTEPS), "--methods", *ROWS,
        "--set", "n_steps=64", "eval_episodes=0", "checkpoint_every=256"]
TINY_CONFIG = dict(seeds=(0, 1), timesteps=TIMESTEPS, methods=ROWS,
                   overrides=("n_steps=64", "eval_episodes=0", "checkpoint_every=256"))


def baseline_jobs() -> int:
    """Baseline evaluations of the tiny compare: deterministic rows once, the others once per seed."""
    return sum(1 if m in compare_module.DETERMINISTIC else 2 for m in ROWS if m not in LEARNED)


def tiny_suite(path):
    """One scenario of every scene kind, 60 steps at most (the MPC rows cost ~3 ms a step)."""
    save_suite(default_suite("2d", per_level=1, seed=3, max_steps=60), path)


def arl(*args, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "arl.shared.cli", *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=env)


def error_lines(stderr: str) -> list[str]:
    # pybullet's C module prints its build banner when the 3D stage loads; that line is not ours
    return [x for x in stderr.strip().splitlines()
            if not x.startswith("pybullet build time") and "Started a local Ray instance" not in x]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    tiny_suite(root / "suite4.json")
    proc = arl("compare", "--suite", str(root / "suite4.json"), "--out", str(root / "out"), *TINY, cwd=root)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    return root, proc


def test_compare_writes_every_file_with_every_row_and_interval(tiny):
    root, proc = tiny
    out = root / "out"
    for name in ("table.md", "table.csv", "results.json", "comparison.png", "learning_curves.png", "suite.json"):
        assert (out / name).exists(), name
    assert not list(out.glob(".*partial*"))
    for png in ("comparison.png", "learning_curves.png"):
        assert (out / png).stat().st_size > 10_000
    rows = ROWS
    with (out / "table.csv").open() as f:
        table = {r["method"]: r for r in csv.DictReader(f)}
    assert list(table) == list(rows)
    for name in rows:
        for metric in ("success_rate", "average_reward", "episode_length"):
            lo, mean, hi = (float(table[name][f"{metric}_{s}"]) for s in ("mean_lo", "mean", "mean_hi"))
            assert lo <= mean <= hi, (name, metric)
            assert table[name][f"{metric}_iqm"] != ""

    results = json.loads((out / "results.json").read_text())
    methods = results["methods"]
    assert [methods[m]["n"] for m in rows] == [2 if m not in ("mpc", "greedy") else 1 for m in rows]
    assert methods["mpc"]["runs"][0]["mpc_solve_ms_median"] is not None
    for algo in LEARNED:
        for run in methods[algo]["runs"]:
            assert run["train_time_s"] > 0 and (out / run["run_dir"] / "progress.csv").exists()
        assert list(methods[algo]["kinds"]) == list(results["suite"]["groups"]) and len(results["suite"]["groups"]) == 4
    assert results["suite"]["scenarios"] == 4 and results["verdict"]["text"]

    text = (out / "table.md").read_text()
    for name in rows:
        assert f"| {LABELS[name]} |" in text
    for heading in ("## Verdict", "## Success rate (%) per scene kind", "## Interquartile mean",
                    "## Paper Table I beside ours", "## Budget: steps trained and wall-clock"):
        assert heading in text and heading in proc.stdout
    for paper_value in ("| 42 |", "| 61 |", "| 83 |", "| 67.2 |", "| 98.7 |", "| 156.3 |", "| 312 |", "| 258 |"):
        assert paper_value in text
    # the verdict printed is the one computed, and every pair in it follows from the success intervals
    assert text.split("## Verdict\n\n", 1)[1].split("\n\n", 1)[0] == results["verdict"]["text"]
    ci = {m: methods[m]["estimates"]["success_rate"]["mean_ci"] for m in rows}
    for a in rows:
        for b in (b for b in rows if b != a):
            assert results["verdict"]["pairs"][a][b] == compare_intervals(ci[a], ci[b]), (a, b)
            assert results["verdict"]["pairs"][b][a] == compare_intervals(ci[b], ci[a]), (b, a)
    for m in rows:  # the verdict's figures are the table's
        assert interval_cell(methods[m]["estimates"]["success_rate"], "mean", 100.0, 1) in results["verdict"]["text"]
    # every row made by this code, none resumed: the provenance section says so and no runs cell is marked
    assert "Every row was made by this code." in text and "Resumed from a checkpoint" not in text
    assert not any(methods[m]["stale_seeds"] or methods[m]["resumed_seeds"] for m in rows)
    assert results["code"] == code_fingerprint()
    assert json.loads((out / "evals" / "ppo_s0.json").read_text())["code"] == code_fingerprint()
    assert json.loads((out / "runs" / "ppo_s0" / RUN_PROVENANCE).read_text())["segments"][0]["code"] == code_fingerprint()


def test_all_learners_trained_the_same_number_of_steps(tiny):
    root, _ = tiny
    results = json.loads((root / "out" / "results.json").read_text())
    steps = {(algo, run["seed"]): run["steps_trained"] for algo in LEARNED for run in results["methods"][algo]["runs"]}
    assert set(steps.values()) == {TIMESTEPS}, steps
    for (algo, seed), n in steps.items():  # progress.csv and the checkpoint agree
        run = results["methods"][algo]["runs"][results["seeds"].index(seed)]
        assert run["checkpoint_timesteps"] == n
    assert f"| {TIMESTEPS} each |" in (root / "out" / "table.md").read_text()



@pytest.mark.parametrize("preset", ["quick", "standard", "paper"])
@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_every_learner_of_a_preset_is_asked_for_the_same_budget(preset, stage):
    """A comparison states one budget per table (its heading and budget section), so no learner may
    get more steps than another from its preset."""
    from arl.shared.runs.config import make_preset

    budgets = {algo: make_preset(preset, algo, stage).total_timesteps for algo in ("ppo", "ppo-smdp", "ppo-smdp-mpc")}
    assert len(set(budgets.values())) == 1, budgets

# -- Ray ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


def _without_budget(table_md: str) -> str:
    return table_md.split("## Budget")[0]


@pytest.mark.slow  # it starts a local Ray cluster
def test_ray_backend_gives_the_local_table_and_resumes_a_local_sweep(tiny, local_ray, tmp_path):
    root, _ = tiny
    local = json.loads((root / "out" / "results.json").read_text())
    methods = ("ppo", "greedy", "random")
    config = CompareConfig(suite_file=str(root / "suite4.json"), backend="ray", **{**TINY_CONFIG, "methods": methods})
    results = run_comparison(config, tmp_path / "ray", progress=False)
    assert results["backend"] == "ray" and results["jobs_run"] == 5
    for name in methods:  # identical inputs, identical numbers (the bootstrap is seeded per method)
        assert results["methods"][name]["estimates"] == local["methods"][name]["estimates"], name
        assert results["methods"][name]["kinds"] == local["methods"][name]["kinds"], name
        for ours, theirs in zip(results["methods"][name]["runs"], local["methods"][name]["runs"]):
            assert ours["summary"] == theirs["summary"]
    ray_rows = [x for x in _without_budget((tmp_path / "ray" / "table.md").read_text()).splitlines()
                if x.startswith("| ") and any(f"| {LABELS[m]} |" in x for m in methods)]
    local_text = (root / "out" / "table.md").read_text()
    assert ray_rows and all(row in local_text for row in ray_rows)

    # a sweep interrupted on the local backend resumes on Ray: only the interrupted run is redone
    resumed = tmp_path / "resumed"
    shutil.copytree(root / "out", resumed)
    _interrupt(resumed / "runs" / "ppo_s0")
    config = CompareConfig(suite_file=str(root / "suite4.json"), backend="ray", **TINY_CONFIG)
    results = run_comparison(config, resumed, progress=False)
    assert (results["jobs_run"], results["jobs_reused"]) == (1, 6 + baseline_jobs() - 1)
    assert results["methods"]["ppo"]["runs"][0]["steps_trained"] == TIMESTEPS


def _interrupt(run):
    """Make ``run`` look interrupted after its first checkpoint (latest.pt is that one); returns its path."""
    first = sorted((run / "checkpoints").glob("step_*.pt"))[0]
    assert int(first.stem.split("_")[1]) < TIMESTEPS
    shutil.copy(first, run / "checkpoints" / "latest.pt")
    (run / "eval.json").unlink(missing_ok=True)
    return first


def test_second_invocation_reuses_finished_runs_and_resumes_an_interrupted_one(tiny):
    root, _ = tiny
    out = root / "out"
    latest = {p.parent.parent.name: p.stat().st_mtime_ns for p in out.glob("runs/*/checkpoints/latest.pt")}
    baselines = {p.name: p.stat().st_mtime_ns for p in out.glob("baselines/*.json")}
    assert len(latest) == 6 and len(baselines) == baseline_jobs()
    run = out / "runs" / "ppo_s1"
    first = _interrupt(run)
    first_checkpoint = first.stat().st_mtime_ns

    proc = arl("compare", "--suite", str(root / "suite4.json"), "--out", str(out), "--workers", "1", *TINY,
               cwd=root)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert f"jobs run 1 on the local backend, reused {6 + baseline_jobs() - 1}" in proc.stdout
    for key, mtime in latest.items():
        if key != "ppo_s1":
            assert (out / "runs" / key / "checkpoints" / "latest.pt").stat().st_mtime_ns == mtime, key
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("baselines/*.json")} == baselines
    # resumed, not restarted: the first checkpoint is untouched and progress.csv has no repeated rows
    assert first.stat().st_mtime_ns == first_checkpoint
    assert torch.load(run / "checkpoints" / "latest.pt", weights_only=False)["timesteps"] == TIMESTEPS
    with (run / "progress.csv").open() as f:
        steps = [int(r["timesteps"]) for r in csv.DictReader(f)]
    assert steps == sorted(set(steps)) and steps[-1] == TIMESTEPS
    # the table says which row was resumed, and where: a resumed run is not bit-identical to an uninterrupted one
    resumed_at = int(first.stem.split("_")[1])
    results = json.loads((out / "results.json").read_text())
    assert results["methods"]["ppo"]["resumed_seeds"] == [1]
    assert [r["resumed_at"] for r in results["methods"]["ppo"]["runs"]] == [[], [resumed_at]]
    assert all(not results["methods"][m]["resumed_seeds"] for m in ROWS if m != "ppo")
    text = (out / "table.md").read_text()
    assert "| PPO | 2; 1 resumed |" in text
    assert f"* PPO seed 1: at step {resumed_at:,}" in text.split("## Provenance", 1)[1]


#: a real job function with a payload it cannot use: it raises KeyError inside the worker
BROKEN = Job("ppo_s3", "random", 3, compare_module.evaluate_baseline, 1.0, 0.0, {})
SAYS = r"compare job ppo_s3 \(random, seed 3\) failed: KeyError: 'suite_path'"


def test_a_worker_exception_in_a_spawned_process_is_one_toolkit_error_naming_the_job():
    with pytest.raises(ToolkitError, match=SAYS):
        run_local([BROKEN, BROKEN], 2, lambda e: None, lambda: None)  # the error is pickled back


def test_a_worker_exception_in_a_ray_task_is_one_toolkit_error_naming_the_job(local_ray):
    from arl.shared.experiments.scheduler import RaySession, run_ray

    with pytest.raises(ToolkitError, match=SAYS) as err:
        run_ray([BROKEN], RaySession(None, 1), lambda e: None, lambda: None)
    assert "\n" not in str(err.value)


def test_a_worker_exception_ends_arl_compare_in_one_line_with_nothing_written(tmp_path, monkeypatch, capsys):
    from arl.shared.cli import main
    from arl.shared.control.baselines import GreedyController

    def fail(self, obs, info):
        raise ValueError("greedy cannot act")

    monkeypatch.setattr(GreedyController, "act", fail)  # --workers 1 runs the jobs in this process
    tiny_suite(tmp_path / "suite4.json")
    code = main(["compare", "--suite", str(tmp_path / "suite4.json"), "--out", str(tmp_path / "out"),
                 "--methods", "greedy", "random", "--seeds", "0", "--workers", "1"])
    err = error_lines(capsys.readouterr().err)
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith("arl: error: compare job greedy_s0 (greedy, seed 0) failed: ValueError: greedy cannot act")
    for name in ("results.json", "table.md", "table.csv", "comparison.png", "learning_curves.png"):
        assert not (tmp_path / "out" / name).exists()
    assert not (tmp_path / "out" / "baselines" / "greedy_s0.json").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ray_backend_errors_are_one_line_and_write_nothing(tmp_path):
    tiny_suite(tmp_path / "suite4.json")
    common = ["compare", "--suite", str(tmp_path / "suite4.json"), "--out", str(tmp_path / "o"), "--backend", "ray"]
    # a cluster address nobody answers at (loopback only)
    proc = arl(*common, "--address", f"127.0.0.1:{_free_port()}", cwd=tmp_path)
    lines = error_lines(proc.stderr)
    assert proc.returncode == 2 and len(lines) == 1 and "no Ray cluster answers there" in lines[0], proc.stderr
    # Ray not installed: a package named ray that cannot be imported shadows the real one
    (tmp_path / "noray" / "ray").mkdir(parents=True)
    (tmp_path / "noray" / "ray" / "__init__.py").write_text(
        "raise ModuleNotFoundError(\"No module named 'ray'\", name='ray')\n")
    env = {**__import__("os").environ, "PYTHONPATH": str(tmp_path / "noray")}
    proc = arl(*common, cwd=tmp_path, env=env)
    lines = error_lines(proc.stderr)
    assert proc.returncode == 2 and len(lines) == 1 and "--backend ray needs Ray" in lines[0], proc.stderr
    assert not (tmp_path / "o").exists()


# -- errors and configuration ------------------------------------------------------------------------------
def test_a_bad_suite_is_one_line_and_exit_status_2(tmp_path):
    bad = default_suite("2d", per_level=1, seed=0, levels=(1,))[0].to_dict()
    bad["obstacles"][0]["radius"] = -0.1
    (tmp_path / "bad.json").write_text(json.dumps([bad]))
    save_suite(default_suite("3d", per_level=1, seed=0, levels=(0,)), tmp_path / "kuka.json")
    for suite, says in (("bad.json", "radius"), ("kuka.json", "--stage is 2d"), ("missing.json", "cannot read")):
        proc = arl("compare", "--stage", "2d", "--suite", str(tmp_path / suite), "--out", str(tmp_path / "o"),
                   cwd=tmp_path)
        lines = error_lines(proc.stderr)
        assert proc.returncode == 2, proc.stderr
        assert len(lines) == 1 and lines[0].startswith("arl: error:") and says in lines[0], proc.stderr
    assert not (tmp_path / "o" / "runs").exists()  # nothing was trained


def test_set_reaches_every_learned_config_and_bad_keys_are_clear_errors():
    config = CompareConfig(seeds=(4,), timesteps=2000, overrides=("n_steps=32", "ppo.n_epochs=2", "env.difficulty=2"))
    for algo in LEARNED:
        cfg = train_config(config, algo, 4)
        assert (cfg.seed, cfg.total_timesteps, cfg.n_steps, cfg.ppo.n_epochs, cfg.env.difficulty) == (4, 2000, 32, 2, 2)
    with pytest.raises(ToolkitError, match="unknown field 'n_step'"):
        train_config(CompareConfig(overrides=("n_step=3",)), "ppo", 0)
    with pytest.raises(ToolkitError, match="unknown field 'ppo.lr'"):
        train_config(CompareConfig(overrides=("ppo.lr=3",)), "ppo", 0)
    with pytest.raises(ToolkitError, match="use --seeds"):
        CompareConfig(overrides=("seed=3",))
    with pytest.raises(ToolkitError, match="duplicates"):
        CompareConfig(seeds=(1, 1))
    with pytest.raises(ToolkitError, match="--address needs --backend ray"):
        CompareConfig(address="127.0.0.1:6379")


def test_the_deprecated_override_flag_still_sets_fields(tmp_path):
    from arl.shared.cli import build_parser

    args = build_parser().parse_args(["compare", "--out", str(tmp_path), "--override", "n_steps=32",
                                      "--set", "ppo.n_epochs=2", "eval_episodes=0"])
    config = compare_module.config_from_args(args)
    assert config.overrides == ("ppo.n_epochs=2", "eval_episodes=0", "n_steps=32")


def test_a_registered_planner_gets_its_row_one_job_per_seed(tmp_path, monkeypatch):
    from arl.shared.runs import registry

    monkeypatch.delitem(registry.CONTROLLERS, "planner", raising=False)
    assert "planner" not in CompareConfig().rows()  # not registered: no row, no error
    monkeypatch.setitem(registry.CONTROLLERS, "planner", "arl.shared.control.baselines:GreedyController")
    config = CompareConfig(seeds=(0, 1), methods=("planner", "greedy"))
    assert config.rows() == ("planner", "greedy")
    assert CompareConfig().rows().index("planner") == len(LEARNED)  # the first baseline row
    save_suite(default_suite("2d", per_level=1, seed=3), tmp_path / "suite.json")
    jobs, _ = plan_jobs(config, tmp_path, tmp_path / "suite.json", "digest")
    assert sorted(j.key for j in jobs) == ["greedy_s0", "planner_s0", "planner_s1"]


def test_a_finished_run_saved_before_a_config_field_existed_is_reused_a_changed_one_is_refused(tiny):
    """A field added since a run was saved (at its default) is no difference; a changed value is."""
    root, _ = tiny
    run = root / "out" / "runs" / "ppo_s0"
    cfg = train_config(CompareConfig(**TINY_CONFIG), "ppo", 0)
    saved = json.loads((run / "config.json").read_text())
    older = {**saved, "hybrid": {k: v for k, v in saved["hybrid"].items() if k != "train_low_level"}}
    (run / "config.json").write_text(json.dumps(older))
    try:
        assert compare_module._run_status(run, cfg)[0] == "done"
        changed = {**saved, "ppo": {**saved["ppo"], "learning_rate": 0.5}}
        (run / "config.json").write_text(json.dumps(changed))
        with pytest.raises(ToolkitError, match="differs in ppo"):
            compare_module._run_status(run, cfg)
    finally:
        (run / "config.json").write_text(json.dumps(saved))


# -- results tied to the code that made them ---------------------------------------------------------------
OTHER_CODE = {"toolkit_version": "0.0.9", "sources_sha256": "0" * 64}


def _made_by_other_code(out, key, learned):
    """Make the evaluation of ``key`` (and, if learned, its run) look as if other code had made it."""
    path = out / ("evals" if learned else "baselines") / f"{key}.json"
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "code": OTHER_CODE}))
    if learned:
        provenance = out / "runs" / key / RUN_PROVENANCE
        data = json.loads(provenance.read_text())
        for segment in data["segments"]:
            segment["code"] = OTHER_CODE
        provenance.write_text(json.dumps(data))


def test_a_row_made_by_other_code_is_run_again_or_with_reuse_stale_reused_and_marked(tiny, tmp_path):
    root, _ = tiny
    out = tmp_path / "out"
    shutil.copytree(root / "out", out)
    config = CompareConfig(suite_file=str(root / "suite4.json"), **{**TINY_CONFIG, "methods": ("ppo", "greedy")})
    suite_path, digest = out / "suite.json", compare_module.suite_hash(compare_module.comparison_suite(config))
    assert plan_jobs(config, out, suite_path, digest) == ([], 3)  # all made by this code: nothing to do
    _made_by_other_code(out, "ppo_s0", learned=True)
    _made_by_other_code(out, "greedy_s0", learned=False)

    # with --reuse-stale: nothing is run, both rows are marked in table.md and results.json
    reused = run_comparison(replace(config, reuse_stale=True), out, progress=False)
    assert (reused["jobs_run"], reused["jobs_reused"]) == (0, 3)
    assert reused["methods"]["ppo"]["stale_seeds"] == [0] and reused["methods"]["greedy"]["stale_seeds"] == [0]
    assert [r["stale"] for r in reused["methods"]["ppo"]["runs"]] == [True, False]
    text = (out / "table.md").read_text()
    assert "| PPO | 2; 1 stale" in text and "| greedy | 1 (deterministic); 1 stale |" in text
    provenance = text.split("## Provenance", 1)[1]
    assert "* PPO seed 0: arl-toolkit 0.0.9, sources 000000000000" in provenance
    assert "* greedy seed 0: arl-toolkit 0.0.9" in provenance and "Every row was made by this code" not in provenance

    # without it: the stale run is trained again from the start and both rows are evaluated again
    jobs, skipped = plan_jobs(config, out, suite_path, digest)
    assert sorted(j.key for j in jobs) == ["greedy_s0", "ppo_s0"] and skipped == 1
    assert next(j for j in jobs if j.key == "ppo_s0").payload["status"] == "new"
    redone = run_comparison(config, out, progress=False)
    assert (redone["jobs_run"], redone["jobs_reused"]) == (2, 1)
    assert not redone["methods"]["ppo"]["stale_seeds"] and not redone["methods"]["greedy"]["stale_seeds"]
    segments = json.loads((out / "runs" / "ppo_s0" / RUN_PROVENANCE).read_text())["segments"]
    assert [s["code"] for s in segments] == [code_fingerprint()] and segments[0]["start_timesteps"] == 0
    assert "Every row was made by this code." in (out / "table.md").read_text()
    # the same numbers as before: the code did not really change
    assert redone["methods"]["ppo"]["runs"][0]["summary"] == reused["methods"]["ppo"]["runs"][0]["summary"]


def test_a_run_made_before_runs_recorded_their_code_is_stale(tiny, tmp_path):
    root, _ = tiny
    out = tmp_path / "out"
    shutil.copytree(root / "out", out)
    (out / "runs" / "ppo_s1" / RUN_PROVENANCE).unlink()
    config = CompareConfig(suite_file=str(root / "suite4.json"), **{**TINY_CONFIG, "methods": ("ppo",)})
    digest = compare_module.suite_hash(compare_module.comparison_suite(config))
    jobs, skipped = plan_jobs(config, out, out / "suite.json", digest)
    assert [(j.key, j.payload["status"]) for j in jobs] == [("ppo_s1", "new")] and skipped == 1
    assert plan_jobs(replace(config, reuse_stale=True), out, out / "suite.json", digest) == ([], 2)


# -- a killed arl compare leaves nothing behind ------------------------------------------------------------
def test_sigkill_of_arl_compare_leaves_no_worker_or_resource_tracker_alive(tmp_path):
    import os
    import signal
    import time

    psutil = pytest.importorskip("psutil")
    tiny_suite(tmp_path / "suite4.json")
    parent = subprocess.Popen([sys.executable, "-m", "arl.shared.cli", "compare", "--suite", str(tmp_path / "suite4.json"),
                               "--out", str(tmp_path / "out"), "--methods", "ppo", "ppo-smdp", "--seeds", "0",
                               "--timesteps", "1000000", "--workers", "2", "--set", "eval_episodes=0"],
                              cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    tree: list = []
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:  # wait for both workers (and the tracker their queue needs)
            tree = psutil.Process(parent.pid).children(recursive=True)
            if len(tree) >= 3:
                break
            time.sleep(0.2)
        time.sleep(2.0)  # the workers are running their jobs' first lines
        assert len(tree) >= 3, f"expected two workers and a resource tracker, found {tree}"
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(timeout=10)
        time.sleep(5)

        def alive(p):
            try:
                return p.status() != psutil.STATUS_ZOMBIE
            except psutil.NoSuchProcess:
                return False

        left = [p for p in tree if alive(p)]
        assert not left, f"alive 5 s after the parent was killed: {[(p.pid, p.cmdline()[:3]) for p in left]}"
    finally:  # whatever the test found, end only the processes it started
        if parent.poll() is None:
            parent.kill()
        for p in tree:
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass

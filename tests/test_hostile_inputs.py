"""Hostile input: every bad value, path, file and fault ends in one line ``arl: error: ...`` and exit 2.

A table of CLI invocations, each run in this process through ``arl.shared.cli.main``,
asserts exit status 2, exactly one stderr line starting ``arl: error:`` that names
what is wrong, no traceback, and that nothing was written: not in the scratch
folder (beyond the inputs the case prepared), not beside it, not at the
filesystem root. The families: config values, seeds and counts, suite files,
checkpoints, output paths, results files. Then what must work instead of
failing (a hostile scenario name stays in its folder), the env API of both
stages, and, in subprocesses, a module named by a checkpoint is never imported
and env-copy processes die with their parent.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
from arl.shared.cli import main
from arl.shared.errors import ToolkitError

GOAL_2D = [0.6, 0.4]
UNWRITABLE = Path("/sys/arl-unwritable")   # refused even to root (sysfs)


def _scenario(**fields) -> dict:
    return {"name": "open-01", "stage": "2d", "goal": GOAL_2D, **fields}


def _write(path: Path, content) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content if isinstance(content, str) else json.dumps(content))
    return path


def _suite(d: Path, *scenarios, name: str = "suite.json") -> str:
    return str(_write(d / name, list(scenarios)))


def _fake_run(d: Path) -> Path:
    """A run folder as `arl train` leaves it (its files' contents do not matter to the refusal)."""
    run = d / "run"
    _write(run / "config.json", "{}")
    _write(run / "progress.csv", "timesteps,return_mean\n2048,1.0\n")
    _write(run / "eval.json", "{}")
    _write(run / "checkpoints" / "latest.pt", b"weights")
    return run


# -- a real checkpoint, made once, then corrupted per case ---------------------------------------
@pytest.fixture(scope="module")
def checkpoint_state(tmp_path_factory):
    from arl.shared.runs.agents import build_agent
    from arl.shared.runs.checkpoints import save_checkpoint
    from arl.shared.runs.config import make_preset
    from arl.shared.runs.vector_env import make_env

    config = replace(make_preset("quick", "ppo", "2d"), vector="serial", total_timesteps=4096)
    env = make_env(config)
    agent = build_agent(config, env.observation_space, env.action_space)
    env.close()
    path = tmp_path_factory.mktemp("ckpt") / "latest.pt"
    save_checkpoint(path, agent, config, {"timesteps": 2048, "episodes": 3, "updates": 1})
    return torch.load(path, weights_only=True), config.to_dict()


def _run_with(d: Path, state_and_config, change) -> Path:
    """A run folder whose latest.pt is the module's checkpoint with ``change(state)`` applied."""
    import copy

    state, config = state_and_config
    state = copy.deepcopy(state)
    change(state)
    run = d / "run"
    _write(run / "config.json", config)
    _write(run / "progress.csv", "timesteps,return_mean\n2048,1.0\n")
    (run / "checkpoints").mkdir(parents=True, exist_ok=True)
    torch.save(state, run / "checkpoints" / "latest.pt")
    return run


def _set(path: str, value):
    def change(state):
        *parents, last = path.split(".")
        node = state
        for key in parents:
            node = node[key]
        node[last] = value(node[last]) if callable(value) else value
    return change


def _nan_weight(state):
    weight = next(k for k in state["agent"]["policy"] if k.endswith("weight"))
    state["agent"]["policy"][weight] = state["agent"]["policy"][weight].clone().fill_(float("nan"))


# -- the table --------------------------------------------------------------------------------------
# (id, argv built in the scratch folder d, a fragment the error line must hold)
CASES = [
    # config values: finite numbers only, once in the generic conversion
    ("set-infinity", lambda d: ["train", "--set", "n_steps=Infinity", "--out", f"{d}/r"], "'n_steps'"),
    ("set-1e400", lambda d: ["train", "--set", "n_steps=1e400", "--out", f"{d}/r"], "finite"),
    ("set-nan", lambda d: ["train", "--set", "n_steps=NaN", "--out", f"{d}/r"], "finite"),
    ("config-nan", lambda d: ["train", "--config", str(_write(d / "c.json", '{"total_timesteps": NaN}')),
                              "--out", f"{d}/r"], "'total_timesteps'"),
    ("set-reward-nan", lambda d: ["train", "--set", "env.reward.w_dist=NaN", "--out", f"{d}/r"],
     "'env.reward.w_dist'"),
    ("set-minus-infinity", lambda d: ["train", "--set", "ppo.learning_rate=-Infinity", "--out", f"{d}/r"],
     "'ppo.learning_rate'"),
    ("set-400-digit-seed", lambda d: ["train", "--set", "seed=" + "9" * 400, "--out", f"{d}/r"], "'seed'"),
    ("set-5000-digit-steps", lambda d: ["train", "--set", "total_timesteps=" + "7" * 5000, "--out", f"{d}/r"],
     "'total_timesteps'"),
    ("config-5000-digits", lambda d: ["train", "--config", str(_write(d / "c.json", '{"seed": ' + "1" * 5000 + "}")),
                                      "--out", f"{d}/r"], "c.json"),
    ("set-nan-in-list", lambda d: ["train", "--set", "curriculum.levels=[0,NaN]", "--out", f"{d}/r"],
     "'curriculum.levels'"),
    ("set-inf-in-world", lambda d: ["train", "--set", 'env.world={"x": Infinity}', "--out", f"{d}/r"],
     "'env.world'"),
    ("compare-set-nan", lambda d: ["compare", "--set", "ppo.gamma=NaN", "--out", f"{d}/cmp"], "'ppo.gamma'"),
    ("set-speed-limit-huge", lambda d: ["train", "--set", "env.speed_limit=1e300", "--out", f"{d}/r"],
     "env.speed_limit"),
    ("set-success-radius-huge", lambda d: ["train", "--set", "env.delta_goal=100", "--out", f"{d}/r"],
     "env.delta_goal"),
    ("timesteps-beyond-64-bit", lambda d: ["train", "--timesteps", str(10**30), "--out", f"{d}/r"],
     "'total_timesteps'"),
    ("config-device", lambda d: ["train", "--config", "/dev/zero", "--out", f"{d}/r"], "not a regular file"),
    ("config-nested-deep", lambda d: ["train", "--config", str(_write(d / "c.json", "[" * 100_000 + "]" * 100_000)),
                                      "--out", f"{d}/r"], "c.json"),
    ("env-empty", lambda d: ["train", "--env", "", "--out", f"{d}/r"], "--env"),
    # seeds >= 0 (and within numpy's 32 bits), counts >= 1
    ("train-seed", lambda d: ["train", "--seed", "-1", "--out", f"{d}/r"], "--seed"),
    ("set-seed-negative", lambda d: ["train", "--set", "seed=-1", "--out", f"{d}/r"], "seed"),
    ("evaluate-seed", lambda d: ["evaluate", "--seed", "-1"], "--seed"),
    ("suite-seed", lambda d: ["suite", "--seed", "-1", "--out", f"{d}/s.json"], "--seed"),
    ("compare-seeds", lambda d: ["compare", "--seeds", "0", "-1", "--out", f"{d}/cmp"], "--seeds"),
    ("evaluate-seed-64-bit", lambda d: ["evaluate", "--seed", str(2**40)], "--seed"),
    ("compare-suite-seed", lambda d: ["compare", "--suite-seed", "-3", "--out", f"{d}/cmp"], "--suite-seed"),
    ("seed-not-a-number", lambda d: ["train", "--seed", "abc", "--out", f"{d}/r"], "--seed"),
    ("suite-n-0", lambda d: ["suite", "-n", "0", "--out", f"{d}/s.json"], "-n must be >= 1"),
    ("suite-n-negative", lambda d: ["suite", "--kind", "wall", "-n", "-5", "--out", f"{d}/s.json"], "-n"),
    ("suite-n-huge", lambda d: ["suite", "-n", str(10**22), "--out", f"{d}/s.json"], "at most"),
    ("suite-level-negative", lambda d: ["suite", "--level", "-1", "--out", f"{d}/s.json"], "--level"),
    ("evaluate-episodes-huge", lambda d: ["evaluate", "--episodes", str(10**22)], "--episodes"),
    ("record-length-nan", lambda d: ["evaluate", "--record", f"{d}/rec", "--length", "nan"], "length"),
    ("plot-options-episodes-0", lambda d: ["plot", str(_fake_run(d)), "--options", "--episodes", "0",
                                           "--out", f"{d}/o.png"], "--episodes"),
    ("plot-options-episodes-negative", lambda d: ["plot", str(_fake_run(d)), "--options", "--episodes", "-1",
                                                  "--out", f"{d}/o.png"], "--episodes"),
    ("compare-workers-0", lambda d: ["compare", "--workers", "0", "--out", f"{d}/cmp"], "--workers"),
    ("promote-timesteps-0", lambda d: ["promote", str(_fake_run(d)), "--timesteps", "0", "--out", f"{d}/p"],
     "--timesteps"),
    # suite files: values checked for meaning, one line naming file, scenario and field
    ("goal-400-digits", lambda d: ["evaluate", "--suite", str(_write(d / "g.json", '[{"name": "a-01", "stage": '
                                   '"2d", "goal": [' + "9" * 400 + ", 0.4]}]"))], "field 'goal[0]'"),
    ("goal-5000-digits", lambda d: ["evaluate", "--suite", str(_write(d / "g.json", '[{"name": "a-01", "stage": '
                                    '"2d", "goal": [' + "9" * 5000 + ", 0.4]}]"))], "g.json"),
    ("suite-not-utf8", lambda d: ["evaluate", "--suite", str(_write(d / "latin.json", '[{"name": "caf\xe9-01", '
                                  '"stage": "2d", "goal": [0.6, 0.4]}]'.encode("latin-1")))], "UTF-8"),
    ("radius-1e300", lambda d: ["evaluate", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.3, -0.5], "radius": 1e300}]))], "'obstacles[0].radius'"),
    ("radius-1e20", lambda d: ["evaluate", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.3, -0.5], "radius": 1e20}]))], "'obstacles[0].radius'"),
    ("radius-above-workspace", lambda d: ["evaluate", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.3, -0.5], "radius": 2.7}]))], "half the workspace"),
    ("velocity-1e300", lambda d: ["evaluate", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.3, -0.5], "radius": 0.05, "velocity": [1e300, 0.0]}]))], "'obstacles[0].velocity'"),
    ("velocity-too-fast", lambda d: ["evaluate", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.3, -0.5], "radius": 0.05, "velocity": [3.0, 0.0]}]))], "m/s"),
    ("velocity-nan", lambda d: ["evaluate", "--suite", str(_write(d / "v.json", '[{"name": "a-01", "stage": "2d",'
                                ' "goal": [0.6, 0.4], "obstacles": [{"position": [0.3, -0.5], "radius": 0.05, '
                                '"velocity": [NaN, 0]}]}]'))], "'obstacles[0].velocity[0]'"),
    ("workspace-huge", lambda d: ["evaluate", "--suite", _suite(d, _scenario(
        workspace={"low": [-1e6, -1e6], "high": [1e6, 1e6]}))], "'workspace.low'"),
    ("scenario-seed-64-bit", lambda d: ["evaluate", "--suite", _suite(d, _scenario(seed=2**40))], "'seed'"),
    ("max-steps-huge", lambda d: ["evaluate", "--suite", _suite(d, _scenario(max_steps=10**12))], "'max_steps'"),
    ("suite-device", lambda d: ["evaluate", "--suite", "/dev/zero"], "not a regular file"),
    ("suite-nested-deep", lambda d: ["evaluate", "--suite", str(_write(d / "n.json", "[" * 100_000 + "]" * 100_000))],
     "n.json"),
    ("name-with-line-break", lambda d: ["evaluate", "--suite", _suite(d, _scenario(name="a\nb"))], "field 'name'"),
    ("duplicate-names", lambda d: ["evaluate", "--suite", _suite(d, _scenario(), _scenario(goal=[0.5, 0.5]))],
     "repeats the name"),
    ("start-in-contact", lambda d: ["evaluate", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.53, 0.34], "radius": 0.08}]))], "'obstacles[0]'"),
    ("goal-inside-obstacle", lambda d: ["evaluate", "--suite", _suite(d, _scenario(goal=[-0.5, 0.6], obstacles=[
        {"position": [-0.5, 0.62], "radius": 0.1}]))], "field 'goal'"),
    ("3d-radius-1e20", lambda d: ["evaluate", "--stage", "3d", "--suite", _suite(d, {
        "name": "b-01", "stage": "3d", "goal": [0.5, 0.2, 0.5],
        "obstacles": [{"position": [0.3, -0.5, 0.5], "radius": 1e20}]})], "'obstacles[0].radius'"),
    ("3d-start-in-contact", lambda d: ["evaluate", "--stage", "3d", "--suite", _suite(d, {
        "name": "b-01", "stage": "3d", "goal": [0.5, 0.3, 0.5],
        "obstacles": [{"position": [0.2, 0.0, 0.73], "radius": 0.08}]})], "'obstacles[0]'"),
    ("compare-suite-in-contact", lambda d: ["compare", "--suite", _suite(d, _scenario(obstacles=[
        {"position": [0.53, 0.34], "radius": 0.08}])), "--out", f"{d}/cmp"], "--allow-contact"),
    ("robustness-suite-in-contact", lambda d: ["robustness", "--controllers", "mpc", "--levels", "none", "--suite",
                                               _suite(d, _scenario(obstacles=[{"position": [0.53, 0.34],
                                                                               "radius": 0.08}])),
                                               "--out", f"{d}/rob"], "--allow-contact"),
    # checkpoints: refused naming the field, before anything runs
    ("nan-weights", lambda d, c: ["evaluate", "--controller", "ppo", "--checkpoint", str(_run_with(d, c, _nan_weight)),
                                  "--episodes", "1"], "NaN"),
    ("obs-rms-shape", lambda d, c: ["evaluate", "--controller", "ppo", "--checkpoint", str(_run_with(
        d, c, _set("agent.obs_rms.mean", lambda m: m[:5]))), "--episodes", "1"], "'agent.obs_rms"),
    ("obs-rms-shape-resume", lambda d, c: ["train", "--resume", "--out", str(_run_with(
        d, c, _set("agent.obs_rms", lambda r: {**r, "mean": r["mean"][:5], "var": r["var"][:5]})))],
     "'agent.obs_rms.mean'"),
    ("agent-a-string", lambda d, c: ["evaluate", "--controller", "ppo", "--checkpoint",
                                     str(_run_with(d, c, _set("agent", "weights"))), "--episodes", "1"], "'agent'"),
    ("timesteps-abc-resume", lambda d, c: ["train", "--resume", "--out", str(_run_with(d, c, _set("timesteps", "abc")))],
     "'timesteps'"),
    ("timesteps-negative-resume", lambda d, c: ["train", "--resume", "--out",
                                                str(_run_with(d, c, _set("timesteps", -5000)))], "'timesteps'"),
    ("episodes-float", lambda d, c: ["evaluate", "--controller", "ppo", "--episodes", "1", "--checkpoint",
                                     str(_run_with(d, c, _set("episodes", 2.5)))], "'episodes'"),
    ("obs-rms-negative-var", lambda d, c: ["evaluate", "--controller", "ppo", "--episodes", "1", "--checkpoint",
                                           str(_run_with(d, c, _set("agent.obs_rms.var", lambda v: -v)))],
     "'agent.obs_rms.var'"),
    ("checkpoint-device", lambda d: ["evaluate", "--controller", "ppo", "--checkpoint", "/dev/zero"],
     "not a regular file"),
    ("curriculum-garbage-resume", lambda d, c: ["train", "--resume", "--out",
                                                str(_run_with(d, c, _set("curriculum", {"stage_index": 99})))],
     "'curriculum"),
    ("reward-scaler-negative-var", lambda d, c: ["train", "--resume", "--out", str(_run_with(
        d, c, _set("reward_scaler", {"mean": 0.0, "var": -1.0, "count": 5.0})))], "'reward_scaler.var'"),
    ("rng-garbage", lambda d, c: ["train", "--resume", "--out", str(_run_with(d, c, _set("rng.numpy", [1, 2])))],
     "'rng.numpy'"),
    ("policy-tensor-missing", lambda d, c: ["evaluate", "--controller", "ppo", "--episodes", "1", "--checkpoint",
                                            str(_run_with(d, c, _set("agent.policy", lambda p: dict(list(p.items())[1:]))))],
     "'agent.policy."),
    ("policy-entry-a-string", lambda d, c: ["evaluate", "--controller", "ppo", "--episodes", "1", "--checkpoint",
                                            str(_run_with(d, c, _set("agent.policy", lambda p: {**p, "log_std": "x"})))],
     "'agent.policy.log_std'"),
    ("env-id-module", lambda d, c: ["evaluate", "--controller", "ppo", "--episodes", "1", "--checkpoint",
                                    str(_run_with(d, c, _set("config.env_id", "this:Pendulum-v1")))], "--allow-env"),
    ("env-id-module-resume", lambda d, c: ["train", "--resume", "--out",
                                           str(_run_with(d, c, _set("config.env_id", "antigravity:X-v0")))],
     "'config.env_id'"),
    ("env-id-unregistered", lambda d, c: ["evaluate", "--controller", "ppo", "--episodes", "1", "--checkpoint",
                                          str(_run_with(d, c, _set("config.env_id", "NoSuch-v3")))], "registered"),
    ("config-file-env-module", lambda d: ["train", "--config", str(_write(d / "c.json", {"env_id": "this:Pendulum-v1"})),
                                          "--out", f"{d}/r"], "c.json: field 'env_id'"),
    ("env-no-module", lambda d: ["train", "--env", "nomod:X-v0", "--out", f"{d}/r"], "nomod"),
    # output paths: checked before any work, for every command
    ("train-out-file", lambda d: ["train", "--out", str(_write(d / "f", "x"))], "is a file"),
    ("train-out-under-file", lambda d: ["train", "--out", str(_write(d / "f", "x") / "run")], "is a file"),
    ("evaluate-out-folder", lambda d: ["evaluate", "--out", str(d)], "is a folder"),
    ("evaluate-out-under-file", lambda d: ["evaluate", "--out", str(_write(d / "f", "x") / "r.json")], "is a file"),
    ("evaluate-record-file", lambda d: ["evaluate", "--record", str(_write(d / "f", "x"))], "--record"),
    ("evaluate-record-under-file", lambda d: ["evaluate", "--record", str(_write(d / "f", "x") / "rec")], "--record"),
    ("suite-out-folder", lambda d: ["suite", "--out", str(d)], "is a folder"),
    ("suite-out-device", lambda d: ["suite", "--out", "/dev/null"], "not a regular file"),
    ("suite-out-trailing-slash", lambda d: ["suite", "--out", f"{d}/new/"], "names a folder"),
    ("plot-out-csv", lambda d: ["plot", str(_fake_run(d)), "--out", f"{d}/x.csv"], ".png"),
    ("plot-out-no-suffix", lambda d: ["plot", str(_fake_run(d)), "--out", f"{d}/curves"], ".png"),
    ("plot-out-folder", lambda d: ["plot", str(_fake_run(d)), "--out", str(_write(d / "x.png" / "y", "x").parent)],
     "is a folder"),
    ("replay-out-folder", lambda d: ["replay", str(d / "results.json"), "--scenario", "a",
                                     "--out", str(_write(d / "r.gif" / "y", "x").parent)], "is a folder"),
    ("compare-out-file", lambda d: ["compare", "--out", str(_write(d / "f", "x"))], "is a file"),
    ("promote-out-file", lambda d: ["promote", str(d), "--out", str(_write(d / "f", "x"))], "is a file"),
    ("train-unwritable", lambda d: ["train", "--out", str(UNWRITABLE / "run")], "cannot write"),
    ("evaluate-unwritable", lambda d: ["evaluate", "--out", str(UNWRITABLE / "r.json")], "cannot write"),
    ("suite-unwritable", lambda d: ["suite", "--out", str(UNWRITABLE / "s.json")], "cannot write"),
    ("plot-unwritable", lambda d: ["plot", str(_fake_run(d)), "--out", str(UNWRITABLE / "c.png")], "cannot write"),
    ("replay-unwritable", lambda d: ["replay", str(d / "results.json"), "--scenario", "a",
                                     "--out", str(UNWRITABLE / "r.gif")], "cannot write"),
    ("compare-unwritable", lambda d: ["compare", "--out", str(UNWRITABLE / "cmp")], "cannot write"),
    ("record-unwritable", lambda d: ["evaluate", "--record", str(UNWRITABLE / "rec")], "cannot write"),
    # a run's own files are training's: evaluate --out (and every other output file) refuses them
    ("out-run-eval", lambda d: ["evaluate", "--out", str(_fake_run(d) / "eval.json")], "training run"),
    ("out-run-progress", lambda d: ["evaluate", "--out", str(_fake_run(d) / "progress.csv")], "training run"),
    ("out-run-config", lambda d: ["evaluate", "--out", str(_fake_run(d) / "config.json")], "training run"),
    ("out-run-checkpoint", lambda d: ["evaluate", "--out", str(_fake_run(d) / "checkpoints" / "latest.pt")],
     "training run"),
    ("suite-out-run-config", lambda d: ["suite", "--out", str(_fake_run(d) / "config.json")], "training run"),
    ("out-is-the-suite", lambda d: ["evaluate", "--suite", _suite(d, _scenario()), "--out", str(d / "suite.json")],
     "--suite file"),
    # results files that do not hold together
    ("replay-stage-mismatch", lambda d: ["replay", str(_write(d / "res.json", {"source": {
        "controller": "greedy", "stage": "3d", "seed": 0, "scenarios": [_scenario()]}})), "--scenario", "open-01"],
     "'source.stage'"),
    ("replay-seed-a-string", lambda d: ["replay", str(_write(d / "res.json", {"source": {
        "controller": "greedy", "stage": "2d", "seed": "abc", "scenarios": [_scenario()]}})), "--scenario", "open-01"],
     "'source.seed'"),
    ("replay-env-config-nan", lambda d: ["replay", str(_write(d / "res.json", '{"source": {"controller": "greedy", '
                                         '"stage": "2d", "env_config": {"speed_limit": NaN}, "scenarios": ['
                                         + json.dumps(_scenario()) + "]}}")), "--scenario", "open-01"],
     "'speed_limit'"),
    ("replay-results-duplicate-names", lambda d: ["replay", str(_write(d / "res.json", {"source": {
        "controller": "greedy", "stage": "2d", "scenarios": [_scenario(), _scenario()]}})), "--scenario", "open-01"],
     "repeats the name"),
]


def _listing(folder: Path) -> set[str]:
    try:
        return set(os.listdir(folder))
    except OSError:
        return set()


def _all_files(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*")}


@pytest.mark.parametrize("case", CASES, ids=[case[0] for case in CASES])
def test_hostile_invocation_is_one_line_and_writes_nothing(case, tmp_path, monkeypatch, capsys, checkpoint_state):
    name, argv_of, fragment = case
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.chdir(scratch)   # a relative default output would land here, and be seen
    argv = argv_of(scratch, checkpoint_state) if argv_of.__code__.co_argcount == 2 else argv_of(scratch)
    prepared = _all_files(scratch)
    outside = {folder: _listing(folder) for folder in (tmp_path, tmp_path.parent, Path("/"))}
    capsys.readouterr()

    code = main(argv)

    err = capsys.readouterr().err
    assert code == 2, (name, err)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("arl: error: "), err
    assert fragment in lines[0], lines[0]
    assert _all_files(scratch) == prepared, f"{name} wrote {sorted(_all_files(scratch) - prepared)}"
    for folder, before in outside.items():
        assert _listing(folder) - before <= {"scratch"}, f"{name} wrote into {folder}"


def test_cli_turns_an_unexpected_os_error_into_one_line(monkeypatch, capsys, tmp_path):
    # a file that vanishes or a disk that fills up between the checks and the write
    import arl.shared.cli as cli

    def boom(args):
        raise PermissionError(13, "Permission denied", str(tmp_path / "x.json"))

    monkeypatch.setattr(cli, "cmd_suite", boom)
    code = main(["suite", "--out", str(tmp_path / "x.json")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err.count("\n") == 0
    assert err.startswith("arl: error: ") and "x.json" in err and "Permission denied" in err


# -- what must work: names that become files stay in their folder ----------------------------------
def _tiny(name: str) -> dict:
    return {"name": name, "stage": "2d", "goal": GOAL_2D, "max_steps": 3}


def test_hostile_scenario_names_stay_inside_record_and_beside_results(tmp_path, monkeypatch, capsys):
    work = tmp_path / "deep" / "er" / "work"
    work.mkdir(parents=True)
    monkeypatch.chdir(work)
    escape, long_name = "../../../../esc2-01", "x" * 300
    suite = _suite(work, _tiny(escape), _tiny(long_name), _tiny("dots.in.name"))
    outside = {folder: _listing(folder) for folder in (tmp_path, tmp_path.parent, Path("/"), work.parent)}
    record = work / "rec"
    assert main(["evaluate", "--suite", suite, "--record", str(record), "--record-format", "gif",
                 "--out", str(work / "res.json"), "--size", "96x96"]) == 0
    made = sorted(p.name for p in record.iterdir())
    assert len(made) == 6 and all(len(n) < 140 for n in made), made
    assert all(p.parent == record for p in record.rglob("*"))
    assert any(n.startswith("001_xxxx") and n.endswith(".gif") for n in made)
    assert "002_dots.in.name.png" in made   # a dotted name keeps its dots (no suffix swapped)
    # arl replay's default output is beside its source, for either name
    for name in (escape, long_name):
        assert main(["replay", str(work / "res.json"), "--scenario", name, "--size", "96x96"]) == 0
    gifs = sorted(p.name for p in work.glob("res_*.gif"))
    assert len(gifs) == 2, gifs
    assert not any(".tmp" in p.name for p in work.rglob("*")), "a temporary file was left behind"
    for folder, before in outside.items():
        assert _listing(folder) - before <= {"deep"}, f"wrote into {folder}"
    assert not (Path("/") / "esc2-01.gif").exists()


def test_allow_contact_runs_the_suite_with_a_warning(tmp_path, capsys):
    suite = _suite(tmp_path, {**_tiny("touch-01"), "obstacles": [{"position": [0.53, 0.34], "radius": 0.08}]})
    assert main(["evaluate", "--suite", suite, "--allow-contact"]) == 0
    err = capsys.readouterr().err
    assert "arl: warning:" in err and "'touch-01'" in err and "'obstacles[0]'" in err


def test_a_3d_start_with_a_link_in_the_floor_runs_with_a_warning(tmp_path, capsys):
    """Not refused (a hand-written suite that loaded before still runs), but said, with the field."""
    low = {"name": "low-01", "stage": "3d", "goal": [0.03, 0.49, 0.68], "max_steps": 3,
           "start_joints": [1.7518790933040376, 1.7694350173867956, 0.700311279620208, -0.37958690304462217,
                            0.8377919171969843, 0.5668892316344047, -0.7722464990116489]}
    suite = tmp_path / "low.json"
    suite.write_text(json.dumps([low]))
    assert main(["evaluate", "--stage", "3d", "--controller", "hold", "--suite", str(suite)]) == 0
    err = capsys.readouterr().err
    assert "arl: warning:" in err and "'low-01'" in err and "'start_joints'" in err and "in the floor" in err


def test_committed_suites_pass_every_check():
    from arl.shared.resources import packaged_suite_names
    from arl.shared.task.checks import check_contact, start_touching
    from arl.shared.task.scenario import load_suite

    for name in packaged_suite_names():
        check_contact(load_suite(name), name)
        assert not start_touching(load_suite(name), name)


def test_results_json_never_holds_a_bare_nan(tmp_path):
    from arl.shared.runs.evaluation import save_results

    path = save_results({"summary": {"average_reward": float("nan"), "x": [np.float64("inf"), 1.0]}},
                        tmp_path / "r.json")
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"summary": {"average_reward": None, "x": [None, 1.0]}}


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    from arl.shared.files import atomic_path, write_text

    target = write_text(tmp_path / "a.json", "old\n")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("interrupted")
    assert target.read_text() == "old\n" and sorted(os.listdir(tmp_path)) == ["a.json"]


def test_safe_name_keeps_names_in_their_folder():
    from arl.shared.files import MAX_NAME, safe_name

    assert safe_name("open-01") == "open-01"
    for hostile in ("../../../../esc2-01", "..", ".", "/etc/passwd", "a/b\\c", "x" * 300, "\n", "é" * 10, ""):
        name = safe_name(hostile)
        assert name and "/" not in name and "\\" not in name and not name.startswith(".")
        assert len(name) <= MAX_NAME
    assert safe_name("a/b") != safe_name("a_b")   # a changed name keeps a hash: no two share a file


# -- the env API, both stages ----------------------------------------------------------------------
@pytest.fixture(params=["2d", "3d"])
def env(request):
    from arl.shared.world.stages import get_stage

    env = gym.make(get_stage(request.param).env_id).unwrapped
    yield env
    env.close()


def test_env_refuses_what_gymnasiums_checkers_refuse(env):
    from arl.shared.task.scenario import Scenario

    with pytest.raises(gym.error.ResetNeeded, match="before calling env.reset"):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    for bad in (np.full(env.dim, np.nan), np.full(env.dim, np.inf), [0.1] * (env.dim + 1), "left"):
        with pytest.raises(ValueError, match="action"):
            env.step(bad)
    for options, key in (({"scenaro": None}, "'scenaro'"), ({"scenario": "nope"}, "'scenario'"),
                         ({"scenario": 5}, "'scenario'"), ({"scenario": {}}, "scenario"),
                         ({"difficulty": 99}, "'difficulty'"), ({"difficulty": "1"}, "'difficulty'")):
        with pytest.raises(ValueError, match=key):
            env.reset(options=options)
    other = "3d" if env.dim == 2 else "2d"
    with pytest.raises(ValueError, match="stage"):
        env.reset(options={"scenario": Scenario("o-01", other, tuple([0.5] * (5 - env.dim)))})
    # a scenario given as a dict, as in a suite file, works; the episode ends at max_steps
    goal = GOAL_2D if env.dim == 2 else [0.5, 0.2, 0.5]
    env.reset(seed=0, options={"scenario": {"name": "d-01", "stage": env.stage.name, "goal": goal, "max_steps": 2}})
    env.step(np.zeros(env.dim))
    truncated = env.step(np.zeros(env.dim))[3]
    assert truncated
    with pytest.raises(gym.error.ResetNeeded, match="episode ended"):
        env.step(np.zeros(env.dim))
    env.reset(seed=1)
    env.step(np.zeros(env.dim))   # a reset makes it usable again


# -- in subprocesses: imports and signals ----------------------------------------------------------
def test_a_module_named_by_a_checkpoint_is_never_imported(tmp_path, checkpoint_state):
    _write(tmp_path / "arl_planted.py", "open('IMPORTED', 'w').write('ran')\n")
    for env_id in ("arl_planted:Pendulum-v1", "arl_planted.sub:X-v0"):
        run = _run_with(tmp_path / env_id.replace(":", "_"), checkpoint_state, _set("config.env_id", env_id))
        probe = ("import sys; from arl.shared.cli import main; "
                 f"code = main(['evaluate', '--controller', 'ppo', '--checkpoint', {str(run)!r}, '--episodes', '1']);"
                 f"main(['train', '--resume', '--out', {str(run)!r}]);"
                 "print(code, 'arl_planted' in sys.modules)")
        proc = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, capture_output=True, text=True,
                              timeout=120, env={**os.environ, "PYTHONPATH": str(tmp_path)})
        assert proc.stdout.split() == ["2", "False"], proc.stdout + proc.stderr[-2000:]
        assert proc.stderr.count("arl: error:") == 2 and "Traceback" not in proc.stderr
        assert not (tmp_path / "IMPORTED").exists()


def _children_of(pid: int, count: int, timeout: float) -> list:
    import psutil

    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            children = psutil.Process(pid).children(recursive=True)
        except psutil.NoSuchProcess:
            return []
        if len(children) >= count:
            return children
        time.sleep(0.2)
    return []


def _gone(process) -> bool:
    import psutil

    try:
        return process.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def test_env_copies_die_with_a_killed_or_terminated_parent(tmp_path):
    parents, copies = {}, {}
    for sig in (signal.SIGKILL, signal.SIGTERM):
        parents[sig] = subprocess.Popen(
            [sys.executable, "-m", "arl.shared.cli", "train", "--algo", "ppo", "--vector", "async",
             "--num-envs", "2", "--timesteps", "10000000", "--out", str(tmp_path / f"run_{sig.name}")],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        copies = {sig: _children_of(parent.pid, 2, timeout=60) for sig, parent in parents.items()}
        for sig, parent in parents.items():
            assert len(copies[sig]) >= 2, f"no env copies appeared under the {sig.name} parent"
            parent.send_signal(sig)
        for parent in parents.values():
            parent.wait(timeout=30)
        time.sleep(5)
        for sig, children in copies.items():
            alive = [c.pid for c in children if not _gone(c)]
            assert not alive, f"{sig.name} of the parent left copies {alive} running"
    finally:   # whatever failed, leave nothing of this test running
        for parent in parents.values():
            if parent.poll() is None:
                parent.kill()
        for child in (c for children in copies.values() for c in children):
            if not _gone(child):
                child.kill()


def test_a_killed_env_copy_is_one_line_naming_it():
    from arl.shared.runs.config import make_preset
    from arl.shared.runs.copies import ProcessCopies

    workers = ProcessCopies(make_preset("quick", "ppo", "2d"))
    try:
        workers.reset(0)
        os.kill(workers.processes[1].pid, signal.SIGKILL)
        workers.processes[1].join(timeout=10)
        for _ in range(2):   # the send fails (BrokenPipeError) or the reply does (EOFError): one line either way
            with pytest.raises(ToolkitError, match=r"env copy 1 \(process \d+\) was killed by signal 9") as err:
                workers.reset(0)
            assert "\n" not in str(err.value)
    finally:
        workers.close()

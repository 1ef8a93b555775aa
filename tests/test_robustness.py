"""The robustness sweep: its table is per-level evaluations, it resumes only what is unchanged, runs on Ray,
and refuses bad levels, controllers and settings in one line."""

import csv
import json

import pytest
from arl.shared.errors import ToolkitError
from arl.shared.experiments import robustness
from arl.shared.experiments.robustness import RobustnessConfig, run_robustness
from arl.shared.resources import suites_dir
from arl.shared.runs.evaluation import evaluate
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import EnvConfig
from arl.shared.task.scenario import load_suite, save_suite
from arl.shared.world.perturbation import PerturbConfig


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """Three held-out 2D scenes of three kinds, as a suite file."""
    suite = load_suite(suites_dir() / "heldout_2d.json")
    picked = [next(s for s in suite if s.group == kind) for kind in ("open", "crossing", "collision-course")]
    path = tmp_path_factory.mktemp("suite") / "tiny.json"
    save_suite(picked, path)
    return path, picked


CONTROLLERS = ("greedy", "random", "mpc")
LEVELS = ("none", "moderate")


@pytest.fixture(scope="module")
def swept(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    config = RobustnessConfig(controllers=CONTROLLERS, levels=LEVELS, suite_file=str(tiny[0]), workers=1,
                              bootstrap_reps=500)
    return config, out, run_robustness(config, out, progress=False)


def test_the_table_is_the_per_level_evaluations(tiny, swept):
    """Each cell is what `evaluate` gives that controller at that level, episode for episode."""
    _, suite = tiny
    config, out, results = swept
    assert results["jobs_run"] == len(CONTROLLERS) * len(LEVELS) and results["jobs_reused"] == 0
    for name in CONTROLLERS:
        for level in LEVELS:
            direct = evaluate(make_controller(name, 2, seed=0), suite, EnvConfig(perturb=level), "2d")
            record = json.loads((out / "evals" / f"{name}_{level}.json").read_text())
            assert record["episodes"] == json.loads(json.dumps(direct["episodes"]))
            cell = results["controllers"][name]["levels"][level]
            assert cell["success_rate"]["mean"] == pytest.approx(direct["summary"]["success_rate"])
            assert cell["collision_rate"]["mean"] == pytest.approx(direct["summary"]["collision_rate"])
    with open(out / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["controller"], r["level"]) for r in rows] == [(c, lv) for c in CONTROLLERS for lv in LEVELS]
    table = (out / "table.md").read_text()
    assert "MPC alone" in table and "| controller | none | moderate |" in table
    assert (out / "robustness.png").stat().st_size > 10_000
    assert results["level_table"]["moderate"]["actuation_delay"] == 1 and results["machine"]["cores"] >= 1


def test_a_level_perturbs_an_episode_the_same_way_for_every_controller(tiny):
    """Same seeds per level: the obstacles' paths (no pursuer at moderate) do not depend on the controller."""
    from arl.shared.task.env import ArmReachEnv

    _, suite = tiny
    paths = []
    for name in ("greedy", "hold"):
        env, controller = ArmReachEnv("2d", EnvConfig(perturb="moderate", terminate_on_collision=False)), make_controller(name, 2)
        obs, info = env.reset(seed=suite[1].seed, options={"scenario": suite[1]})
        controller.reset(env)
        path = []
        for _ in range(30):
            obs, *_, info = env.step(controller.act(obs, info))
            path.append(env.simulator.obstacles.positions.copy())
        paths.append(path)
    assert all((a == b).all() for a, b in zip(*paths))


def test_a_second_run_reuses_every_evaluation_and_a_changed_input_redoes_it(swept, monkeypatch):
    config, out, first = swept
    again = run_robustness(config, out, progress=False)
    assert again["jobs_run"] == 0 and again["jobs_reused"] == len(CONTROLLERS) * len(LEVELS)
    assert again["controllers"] == first["controllers"]
    # other code: everything again
    monkeypatch.setattr(robustness, "code_fingerprint", lambda stage: "another-version")
    narrow = RobustnessConfig(controllers=("greedy",), levels=LEVELS, suite_file=config.suite_file, workers=1,
                              bootstrap_reps=500)
    assert run_robustness(narrow, out, progress=False)["jobs_run"] == len(LEVELS)
    monkeypatch.undo()
    # another env setting: only the evaluations it changes
    changed = RobustnessConfig(controllers=("greedy",), levels=LEVELS, suite_file=config.suite_file, workers=1,
                               bootstrap_reps=500, overrides=("perturb.obstacle_noise=0.02",))
    assert run_robustness(changed, out, progress=False)["jobs_run"] == len(LEVELS)


def test_draws_are_per_draw_evaluations_pooled_and_an_unperturbed_level_runs_once(tiny, swept, tmp_path):
    """--draws 2: the perturbed level is evaluated with draw 0 (the one-draw sweep's file) and draw 1, and
    its cell pools both; none runs once."""
    _, suite = tiny
    config = RobustnessConfig(controllers=("greedy",), levels=LEVELS, suite_file=str(tiny[0]), workers=1,
                              bootstrap_reps=500, draws=2)
    results = run_robustness(config, tmp_path / "draws", progress=False)
    assert results["jobs_run"] == 3 and results["draws"] == 2
    evals = tmp_path / "draws" / "evals"
    assert sorted(p.name for p in evals.iterdir()) == ["greedy_moderate.json", "greedy_moderate_d1.json",
                                                       "greedy_none.json"]
    one_draw = json.loads((swept[1] / "evals" / "greedy_moderate.json").read_text())
    assert json.loads((evals / "greedy_moderate.json").read_text())["episodes"] == one_draw["episodes"]
    direct = evaluate(make_controller("greedy", 2), suite,
                      EnvConfig(perturb=PerturbConfig(level="moderate", draw=1)), "2d")
    assert json.loads((evals / "greedy_moderate_d1.json").read_text())["episodes"] == \
        json.loads(json.dumps(direct["episodes"]))
    pooled = (one_draw["summary"]["success_rate"] + direct["summary"]["success_rate"]) / 2
    cell = results["controllers"]["greedy"]["levels"]
    assert cell["moderate"]["success_rate"]["mean"] == pytest.approx(pooled)
    assert cell["moderate"]["episodes"] == 2 * len(suite) and cell["none"]["episodes"] == len(suite)
    assert "2 draws" in (tmp_path / "draws" / "table.md").read_text()


def test_the_code_fingerprint_covers_shared_and_the_stage(monkeypatch):
    assert robustness.code_fingerprint("2d") == robustness.code_fingerprint("2d")
    assert robustness.code_fingerprint("2d") != robustness.code_fingerprint("3d")


@pytest.mark.parametrize("changes, named", [
    ({"levels": ("none", "extreme")}, "extreme"),
    ({"controllers": ("mpc", "telepathy")}, "telepathy"),
    ({"controllers": ("mpc", "ppo-smdp-mpc")}, "--checkpoint"),
    ({"levels": ("mild", "mild")}, "duplicates"),
    ({"backend": "cloud"}, "--backend"),
    ({"draws": 0}, "--draws"),
])
def test_bad_settings_are_refused_in_one_line(changes, named):
    with pytest.raises(ToolkitError) as err:
        RobustnessConfig(**changes)
    assert named in str(err.value) and "\n" not in str(err.value)


def test_the_cli_refuses_bad_input_in_one_line_and_writes_nothing(tiny, tmp_path, capsys):
    from arl.shared.cli import main

    out = tmp_path / "never"
    for argv, named in ((["--levels", "none", "extreme"], "extreme"),
                        (["--set", "perturb.no_such_field=1"], "perturb.no_such_field"),
                        (["--checkpoint", str(tmp_path / "missing.pt"), "--controllers", "ppo-smdp-mpc"], "missing.pt")):
        assert main(["robustness", "--suite", str(tiny[0]), "--out", str(out), *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith("arl: error:") and "\n" not in err and named in err
    assert not out.exists()


@pytest.mark.slow  # it starts a local Ray cluster
def test_the_ray_backend_gives_the_local_table(tiny, swept, tmp_path):
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level="WARNING")
    try:
        config = RobustnessConfig(controllers=("greedy", "random"), levels=LEVELS, suite_file=str(tiny[0]),
                                  backend="ray", bootstrap_reps=500)
        results = run_robustness(config, tmp_path / "ray", progress=False)
    finally:
        ray.shutdown()
    local = swept[2]
    assert results["backend"] == "ray" and results["jobs_run"] == 4
    for name in ("greedy", "random"):
        for level in LEVELS:
            ray_cell, local_cell = (dict(r["controllers"][name]["levels"][level]) for r in (results, local))
            ray_cell.pop("eval_time_s"), local_cell.pop("eval_time_s")
            assert ray_cell == local_cell

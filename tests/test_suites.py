"""The scene kinds of arl.shared.task.suites, the ladder that reaches them, and the committed suites."""

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.runs.evaluation import evaluate
from arl.shared.runs.hooks import validation_suite
from arl.shared.runs.registry import make_controller
from arl.shared.task.curriculum import CurriculumConfig
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.feasibility import (
    REACTION_TIME,
    START_CLEARANCE,
    base_segment,
    obstacle_paths,
    rejection_reason,
    resting_hit_time,
)
from arl.shared.task.scenario import ObstacleSpec, Scenario, load_suite, parse_suite
from arl.shared.task.suites import KINDS, LEVELS, generate_suite, kind_suite, sample_kind
from arl.shared.world.geometry import points_to_segments_distance
from arl.shared.world.stages import get_stage

SUITES = Path(__file__).resolve().parent.parent / "suites"
STAGES = ("2d", "3d")


@pytest.fixture(scope="module", params=STAGES)
def drawn(request):
    stage = request.param
    return stage, kind_suite(stage, KINDS, per_kind=3, seed=11)


def _segment_gap(centre, start, goal):
    """Distance (m) from a point to the straight start-goal segment."""
    return float(points_to_segments_distance(np.asarray(centre)[None], np.asarray(start)[None],
                                             np.asarray(goal)[None])[0, 0])


def test_every_kind_draws_valid_named_deterministic_scenes(drawn):
    stage, suite = drawn
    assert [s.name for s in suite] == [f"{k}-{i:02d}" for k in KINDS for i in (1, 2, 3)]
    assert kind_suite(stage, KINDS, per_kind=3, seed=11) == suite
    assert kind_suite(stage, KINDS, per_kind=3, seed=12) != suite
    # a kind's scenes do not depend on which other kinds are asked for
    assert kind_suite(stage, ["wall"], per_kind=3, seed=11) == [s for s in suite if s.group == "wall"]
    assert parse_suite([s.to_dict() for s in suite], "drawn") == suite   # the scenario checks pass
    assert all(rejection_reason(s) is None for s in suite)


def test_each_kind_has_its_geometry(drawn):
    stage, suite = drawn
    spec = get_stage(stage)
    for s in suite:
        start = spec.link_points(np.asarray(s.start_joints))[-1]
        moving = [np.linalg.norm(o.velocity) > 0 for o in s.obstacles]
        counts = {"open": {0}, "blocker": {1}, "wall": {3}, "crossing": {1, 2}, "three-moving": {3},
                  "collision-course": {1}}
        assert len(s.obstacles) in counts[s.group], s.name
        if s.group in ("blocker", "wall"):
            assert not any(moving)
            # the straight path runs into it
            assert min(_segment_gap(o.position, start, s.goal) - o.radius for o in s.obstacles) < 0, s.name
        if s.group == "wall":
            c = np.array([o.position for o in s.obstacles])
            r = s.obstacles[0].radius
            assert np.all(np.linalg.norm(np.diff(c, axis=0), axis=1) <= 2 * r + 1e-9)  # touching or overlapping
        if s.group in ("crossing", "three-moving", "collision-course"):
            assert all(moving)
        if s.group in ("crossing", "three-moving"):
            # every obstacle's path crosses the straight line to the goal within the episode
            paths = obstacle_paths(s.obstacles, spec.workspace_low, spec.workspace_high, s.max_steps, spec.control_period)
            for k, o in enumerate(s.obstacles):
                gaps = points_to_segments_distance(paths[:, k], np.asarray(start)[None], np.asarray(s.goal)[None])
                assert gaps.min() < o.radius, s.name


def test_obstacles_start_clear_of_the_arm_and_never_sweep_its_base(drawn):
    stage, suite = drawn
    spec = get_stage(stage)
    a, b, base_radius = base_segment(spec)
    from arl.shared.task.env import ArmReachEnv

    env = ArmReachEnv(stage)
    for s in suite:
        _, info = env.reset(options={"scenario": s})
        assert not info["collision"]
        assert info["clearance"] >= START_CLEARANCE - 1e-9 or not s.obstacles
        paths = obstacle_paths(s.obstacles, spec.workspace_low, spec.workspace_high, s.max_steps, spec.control_period)
        for k, o in enumerate(s.obstacles):
            assert points_to_segments_distance(paths[:, k], a[None], b[None]).min() > o.radius + base_radius
        hit = resting_hit_time(s)
        assert hit is None or hit >= REACTION_TIME
    env.close()


@pytest.mark.parametrize("stage", STAGES)
def test_an_obstacle_sweeping_through_the_base_is_rejected(stage):
    spec = get_stage(stage)
    a, b, base_radius = base_segment(spec)
    goal = {"2d": (0.6, 0.4), "3d": (0.5, 0.2, 0.5)}[stage]
    # starts in a corner of the workspace, far from the arm, and heads straight for the base
    corner = np.array(spec.workspace_low) + 0.15
    corner[-1] = max(corner[-1], 0.5 * (a[-1] + b[-1])) if stage == "3d" else corner[-1]
    target = 0.5 * (a + b)
    velocity = 0.15 * (target - corner) / np.linalg.norm(target - corner)
    obstacle = ObstacleSpec(tuple(corner), 0.08, tuple(velocity))
    scene = Scenario("sweeper", stage, goal, start_joints=spec.default_start_joints, obstacles=(obstacle,))
    assert "sweeps through the arm's fixed base" in rejection_reason(scene)
    # the same obstacle moving away from the base is fine
    away = replace(scene, obstacles=(replace(obstacle, velocity=(0.0,) * spec.dim),))
    assert rejection_reason(away) is None


def test_a_3d_start_with_a_link_in_the_floor_is_rejected_and_the_wide_starts_keep_clear():
    """Its joints above the floor (so the scene parses), link 5's mesh reaches 0.6 mm into it: PyBullet
    counts a contact on the first step the arm holds still. No drawn wide start touches the floor."""
    touching = (1.7518790933040376, 1.7694350173867956, 0.700311279620208, -0.37958690304462217,
                0.8377919171969843, 0.5668892316344047, -0.7722464990116489)
    scene = Scenario("low", "3d", (0.03, 0.49, 0.68), start_joints=touching)
    assert rejection_reason(scene) == "link 5 of the arm starts in the floor (its lowest point at z = -0.0006)"
    env = ArmReachEnv("3d")
    env.reset(options={"scenario": scene})
    assert env.step(np.zeros(env.action_space.shape))[4]["collision"]
    rng = np.random.default_rng(3)
    for _ in range(100):
        drawn = sample_kind("3d", "open", rng)
        env.reset(options={"scenario": drawn})
        assert not env.step(np.zeros(env.action_space.shape))[4]["collision"], drawn.start_joints
    env.close()


def test_a_goal_covered_from_the_earliest_arrival_to_the_end_is_rejected():
    spec = get_stage("2d")
    start = spec.link_points(np.asarray(spec.default_start_joints))[-1]
    goal = start + 0.8 * np.array([0.6, -0.8])   # 0.8 m away: 1.6 s at the speed limit
    # a slow, large obstacle that reaches the goal at ~1.4 s and covers it for ~2.8 s; the episode lasts 2.5 s
    towards = np.array([0.0, 1.0])
    obstacle = ObstacleSpec(tuple(goal - 0.22 * towards), 0.12, tuple(0.1 * towards))
    scene = Scenario("late", "2d", tuple(goal), start_joints=spec.default_start_joints, obstacles=(obstacle,),
                     max_steps=50)
    assert rejection_reason(scene) == "obstacles cover the goal from the earliest arrival to the end of the episode"
    assert rejection_reason(replace(scene, max_steps=400)) is None   # later on, the goal is free again


@pytest.mark.parametrize("stage", STAGES)
def test_collision_course_scenes_hit_the_resting_arm_under_hold(stage):
    suite = kind_suite(stage, ["collision-course"], per_kind=3, seed=5)
    results = evaluate(make_controller("hold", get_stage(stage).dim), suite, stage=stage)
    assert [e["collided"] for e in results["episodes"]] == [True] * 3
    for s, e in zip(suite, results["episodes"]):
        assert REACTION_TIME <= resting_hit_time(s) <= 4.0
        # when the generator says; a held 3D arm sags a little under gravity in stretched poses
        assert e["steps"] * 0.05 == pytest.approx(resting_hit_time(s), abs=0.3)


def test_the_ladder_starts_open_and_the_default_curriculum_reaches_every_kind():
    assert LEVELS[0].kinds == ("open",)
    reached = {k for i in CurriculumConfig().levels for k in LEVELS[i].kinds}
    assert reached == set(KINDS)
    names = [lvl.name for lvl in LEVELS]
    mixed = generate_suite("2d", names.index("mixed"), 2 * len(KINDS), seed=0)
    assert [s.group for s in mixed] == list(KINDS) * 2   # every kind in turn, each numbered on its own
    assert mixed[len(KINDS)].name == "open-02"
    # the registered envs' default draws the starter mix of the wide family, off the ladder
    assert LEVELS[EnvConfig().difficulty].kinds == ("open", "blocker", "crossing")
    assert LEVELS[EnvConfig().difficulty].distribution == "wide"
    assert EnvConfig().difficulty not in CurriculumConfig().levels


def _contents(scenario: Scenario) -> str:
    """A scenario's task without its name and seed: start, goal, obstacles, workspace, length."""
    d = scenario.resolved().to_dict()
    d.pop("name")
    d.pop("seed")
    return json.dumps(d, sort_keys=True)


@pytest.mark.parametrize("stage", STAGES)
def test_validation_tuning_and_heldout_suites_share_no_scenario(stage):
    heldout = load_suite(SUITES / f"heldout_{stage}.json")
    tune = load_suite(SUITES / f"tune_{stage}.json")
    assert {s.group for s in heldout} == {s.group for s in tune} == set(KINDS)
    validation = validation_suite(make_preset("quick", "ppo", stage))
    validation += validation_suite(TrainConfig(stage=stage, eval_episodes=2 * len(LEVELS)))  # every level
    sets = {"heldout": {_contents(s) for s in heldout}, "tune": {_contents(s) for s in tune},
            "validation": {_contents(s) for s in validation}}
    assert len(sets["heldout"]) == len(heldout) and len(sets["tune"]) == len(tune)
    assert not sets["heldout"] & sets["tune"]
    assert not sets["heldout"] & sets["validation"]
    assert not sets["tune"] & sets["validation"]
    for name in ("tune_walls", "tune_moving"):  # the larger wall (2D only) and moving-obstacle tuning sets
        extra = SUITES / f"{name}_{stage}.json"
        if extra.is_file():
            scenes = {_contents(s) for s in load_suite(extra)}
            assert not scenes & (sets["heldout"] | sets["validation"])


@pytest.mark.parametrize("stage", STAGES)
def test_the_committed_suites_are_valid(stage):
    for name in ("heldout", "tune", "tune_walls", "tune_moving", "tune_indep"):
        if not (SUITES / f"{name}_{stage}.json").is_file():
            continue
        suite = load_suite(SUITES / f"{name}_{stage}.json")
        assert all(s.stage == stage for s in suite)
        assert all(rejection_reason(s) is None for s in suite), name


def test_arl_suite_writes_the_kinds_asked_for(tmp_path, capsys):
    from arl.shared.cli import main

    out = tmp_path / "walls.json"
    assert main(["suite", "--stage", "2d", "--kind", "wall", "--kind", "blocker", "-n", "2", "--seed", "4",
                 "--out", str(out)]) == 0
    assert load_suite(out) == kind_suite("2d", ["wall", "blocker"], per_kind=2, seed=4)
    assert main(["suite", "--kind", "ridge", "--out", str(out)]) == 2
    assert "unknown scene kind 'ridge'" in capsys.readouterr().err


@pytest.mark.parametrize("stage", STAGES)
def test_the_wide_family_draws_starts_over_the_joint_limits_and_goals_over_the_reachable_region(stage):
    """Histograms of the wide family's start joints against the joint limits, and of its goals' distance
    and bearing from the base: every bin is drawn, as uniform draws would be; the narrow family stays
    within 0.3 rad of home."""
    from arl.shared.task.suites import sample_kind

    spec = get_stage(stage)
    rng = np.random.default_rng(3)
    scenes = [sample_kind(stage, "open", rng) for _ in range(150)]
    q = np.array([s.start_joints for s in scenes])
    low = np.where(np.isfinite(spec.joint_low), spec.joint_low, -np.pi)
    high = np.where(np.isfinite(spec.joint_high), spec.joint_high, np.pi)
    for j in range(spec.n_joints):
        counts, _ = np.histogram(q[:, j], bins=4, range=(low[j], high[j]))
        assert counts.min() >= 10, (j, counts)          # uniform: about 37 per bin
    goals = np.array([s.goal for s in scenes]) - np.asarray(spec.base)
    r_lo, r_hi = spec.reachable_radii
    radius = np.linalg.norm(goals, axis=1)
    assert r_lo <= radius.min() and radius.max() <= r_hi
    counts, _ = np.histogram(radius ** spec.dim, bins=3, range=(r_lo ** spec.dim, r_hi ** spec.dim))
    assert counts.min() >= 20, counts                   # uniform in area / volume
    counts, _ = np.histogram(np.arctan2(goals[:, 1], goals[:, 0]), bins=4, range=(-np.pi, np.pi))
    assert counts.min() >= 15, counts                   # every bearing round the base
    narrow = [sample_kind(stage, "open", rng, distribution="narrow") for _ in range(20)]
    home = np.asarray(spec.default_start_joints)
    assert max(np.abs(np.subtract(s.start_joints, home)).max() for s in narrow) <= 0.3 + 1e-9


def _same_scenes(a, b) -> bool:
    """Two suites' JSON alike: every name, kind, seed and count exactly, every float to 1e-9 (relative).

    numpy's vectorised maths takes other paths on another CPU's instruction set, which moves the last bits of
    a drawn float and so of its shortest repr; the scenes are the same."""
    if isinstance(a, float) or isinstance(b, float):
        return isinstance(a, (int, float)) and isinstance(b, (int, float)) and math.isclose(a, b, rel_tol=1e-9,
                                                                                             abs_tol=1e-12)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same_scenes(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(_same_scenes(x, y) for x, y in zip(a, b))
    return a == b


def test_scenes_alike_allow_last_bits_only():
    scene = {"name": "wall-01", "seed": 7, "goal": [0.15090302127969443, -0.2], "max_steps": 400}
    assert _same_scenes(scene, {**scene, "goal": [0.1509030212796944, -0.2]})
    assert not _same_scenes(scene, {**scene, "goal": [0.1509031, -0.2]})
    assert not _same_scenes(scene, {**scene, "name": "wall-02"})
    assert not _same_scenes(scene, {**scene, "seed": 8})
    assert not _same_scenes(scene, {**scene, "goal": [0.15090302127969443]})


def test_the_suites_readme_commands_write_the_committed_files(tmp_path, capsys):
    """Each `arl suite` command of suites/README.md's table writes its committed file: byte for byte, or on
    another CPU the same scenes (:func:`_same_scenes`)."""
    import re
    import shlex

    from arl.shared.cli import main

    root = Path(__file__).resolve().parents[1] / "suites"
    commands = re.findall(r"`(arl suite [^`]+)`", (root / "README.md").read_text())
    assert len(commands) >= 9
    for command in commands:
        words = shlex.split(command)[1:]
        target = words[words.index("--out") + 1]
        words[words.index("--out") + 1] = str(tmp_path / Path(target).name)
        assert main(words) == 0, command
        written, committed = (tmp_path / Path(target).name).read_bytes(), (root / Path(target).name).read_bytes()
        assert written == committed or _same_scenes(json.loads(written), json.loads(committed)), command
    capsys.readouterr()


@pytest.mark.parametrize("stage", STAGES)
def test_the_wide_heldout_suites_are_fair_apart_from_every_draw_and_shown_solvable(stage):
    """heldout_wide_*: fair scenes, none among the tuning suites, the validation suites or fresh draws of the
    training generator's wide levels, and each one solved by a controller in the generation log."""
    wide = load_suite(SUITES / f"heldout_wide_{stage}.json")
    assert len(wide) >= 60 and all(s.stage == stage for s in wide)
    assert all(rejection_reason(s) is None for s in wide)
    scenes = {_contents(s) for s in wide}
    assert len(scenes) == len(wide)
    others = set()
    for path in SUITES.glob(f"*_{stage}.json"):
        if not path.name.startswith("heldout_wide"):
            others |= {_contents(s) for s in load_suite(path)}
    for level in (8, 9, 10):
        others |= {_contents(s) for s in generate_suite(stage, level, 30, seed=0)}
    others |= {_contents(s) for s in validation_suite(make_preset("standard", "ppo-smdp-mpc", stage))}
    assert not scenes & others
    log = (SUITES / f"heldout_wide_{stage}.log").read_text()
    for scenario in wide:
        assert f"{scenario.name}: solved by " in log, scenario.name


@pytest.mark.parametrize("stage", STAGES)
def test_the_task_defined_tuning_suites_are_the_wide_heldout_family_and_shown_solvable(stage):
    """tune_indep_*: drawn by the wide held-out suites' code with another seed: the same families and counts,
    each scene solved by a controller in its log, none in the held-out suites."""
    tune, wide = (load_suite(SUITES / f"{name}_{stage}.json") for name in ("tune_indep", "heldout_wide"))
    assert [s.name for s in tune] == [s.name for s in wide]
    assert all(rejection_reason(s) is None for s in tune)
    heldout = {_contents(s) for s in wide} | {_contents(s) for s in load_suite(SUITES / f"heldout_{stage}.json")}
    assert not {_contents(s) for s in tune} & heldout
    log = (SUITES / f"tune_indep_{stage}.log").read_text()
    for scenario in tune:
        assert f"{scenario.name}: solved by " in log, scenario.name


def test_the_3d_shield_and_course_tuning_suite_is_the_wide_heldout_code_and_none_of_its_scenes():
    """tune_shield_course_3d: the wide held-out code's two families drawn with its own seed, 40 and 30, each
    scene fair and solved by a controller in its log, none in a held-out suite or another tuning suite."""
    from arl.suites.heldout_wide import COUNTS

    tune = load_suite(SUITES / "tune_shield_course_3d.json")
    assert [s.name for s in tune] == ([f"collision-course-{k + 1:02d}" for k in range(40)]
                                      + [f"shield-{k + 1:02d}" for k in range(30)])
    assert {s.group for s in tune} <= set(COUNTS["3d"]) and all(rejection_reason(s) is None for s in tune)
    assert all(s.max_steps == 100 for s in tune if s.name.startswith("collision-course"))
    others = {_contents(s) for name in ("heldout_wide", "heldout", "tune_indep")
              for s in load_suite(SUITES / f"{name}_3d.json")}
    assert not {_contents(s) for s in tune} & others
    log = (SUITES / "tune_shield_course_3d.log").read_text()
    for scenario in tune:
        assert f"{scenario.name}: solved by " in log, scenario.name

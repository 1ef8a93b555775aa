"""The trained weights in checkpoints/ load, are small, were trained by the command their record names, and
reproduce their records: exactly on the record's machine, within the stated tolerance elsewhere, and the
check fails when an outcome, a step count or the whole-suite count moves beyond what it allows."""

import copy
import json
import shlex

import pytest
from arl.shared.experiments.shipped import (
    CHECKPOINT_DIR,
    PERTURBATION_RAD,
    check,
    choose_slice,
    perturb_start_pose,
    read_record,
    reproduce,
    shipped,
    steps_tolerance,
    suite_of,
    with_stability,
)
from arl.shared.runs.provenance import machine_fingerprint, same_machine

CHECKPOINTS = shipped()
IDS = [p.stem for p in CHECKPOINTS]
#: a machine that shares nothing with the record's: the check must fall back to its tolerances
ANOTHER_MACHINE = {"cpu_model": "another CPU", "cpu_flags_sha256": None, "machine": "x86_64", "system": "Linux",
                   "python": "3.11.0", "libraries": {}}


@pytest.fixture(scope="module")
def evaluations():
    """Each checkpoint's whole-suite evaluation, computed once: plain, and with perturbed start poses."""
    cache = {}

    def get(path, noise=None):
        key = (path.name, noise)
        if key not in cache:
            record = read_record(path.with_suffix(".json"))
            # seed 7: not one of the record's own probes (1000, 2000, ...), so this is a fresh perturbation
            cache[key] = reproduce(path, suite_of(record), start_pose_noise=noise, perturbation_seed=7)
        return cache[key]

    return get


def test_there_are_shipped_checkpoints_each_small_with_its_record():
    assert CHECKPOINTS, f"no checkpoint in {CHECKPOINT_DIR}"
    for path in CHECKPOINTS:
        assert path.stat().st_size <= 2 * 1024 * 1024, f"{path.name} is over 2 MB"
        record = read_record(path.with_suffix(".json"))
        assert record["checkpoint"] == path.name
        assert set(record["machine"]) >= {"cpu_model", "python", "libraries"}
        assert set(record["machine"]["libraries"]) >= {"numpy", "torch", "pybullet", "pymunk", "osqp", "cvxpy", "scipy"}
        assert record["code"]["sources_sha256"]


@pytest.mark.parametrize("path", CHECKPOINTS, ids=IDS)
def test_the_records_command_trains_exactly_the_checkpoints_config(path):
    from arl.shared.cli import _train_config, build_parser
    from arl.shared.runs.agents import load_agent

    record = read_record(path.with_suffix(".json"))
    words = shlex.split(record["command"])
    assert words[:2] == ["arl", "train"] and "--vector" in words  # the copies' vector mode decides the weights
    args = build_parser().parse_args(words[1:])
    args.stage = args.stage or "2d"
    assert _train_config(args).to_dict() == load_agent(path)[1].to_dict()


@pytest.mark.parametrize("path", CHECKPOINTS, ids=IDS)
def test_a_record_covers_its_whole_suite_and_its_slice_is_stable_and_covers_every_kind(path):
    from arl.shared.task.scenario import load_suite

    record = read_record(path.with_suffix(".json"))
    suite = load_suite(suite_of(record))
    assert list(record["episodes"]) == [s.name for s in suite]
    kinds = {s.group for s in suite}
    sliced = {s.group for s in suite if s.name in record["slice"]}
    assert sliced == kinds, f"kinds without a stable scenario in the slice: {kinds - sliced}"
    assert all(record["episodes"][n]["stable"] for n in record["slice"])
    assert record["unstable"] == [n for n, e in record["episodes"].items() if not e["stable"]]
    assert record["aggregate"]["successes"] == sum(e["success"] for e in record["episodes"].values())
    assert record["tolerance"]["aggregate_episodes"] >= len(record["unstable"])


@pytest.mark.parametrize("path", CHECKPOINTS, ids=IDS)
def test_a_shipped_checkpoint_reproduces_its_record(path, evaluations):
    record = read_record(path.with_suffix(".json"))
    observed = evaluations(path)
    assert check(record, observed) == []
    if same_machine(record["machine"], machine_fingerprint()):  # then bit for bit, every scenario
        assert {n: observed[n] for n in record["episodes"]} == \
            {n: {k: e[k] for k in ("success", "collided", "steps")} for n, e in record["episodes"].items()}


def test_the_start_pose_hook_moves_every_joint_by_exactly_what_it_is_asked():
    import numpy as np
    from arl.shared.task.scenario import load_suite

    scenario = load_suite(suite_of(read_record(CHECKPOINTS[0].with_suffix(".json"))))[0].resolved()
    q = np.array(scenario.start_joints)
    ulp = np.array(perturb_start_pose(scenario, "ulp", seed=3).start_joints)
    assert np.all(ulp != q) and np.all(np.abs(ulp - q) <= np.spacing(np.abs(q)))  # one ulp each, no more
    moved = np.array(perturb_start_pose(scenario, PERTURBATION_RAD, seed=3).start_joints)
    np.testing.assert_allclose(np.abs(moved - q), PERTURBATION_RAD, rtol=1e-6)
    assert np.array_equal(np.sign(moved - q), np.sign(ulp - q))  # the same seed draws the same signs
    assert perturb_start_pose(scenario, PERTURBATION_RAD, seed=3) == perturb_start_pose(scenario, PERTURBATION_RAD, seed=3)


# the 3D record's perturbed evaluation takes half a minute: it runs with the slow tests
PERTURBED = [pytest.param(p, marks=pytest.mark.slow) if "_3d_" in p.name else p for p in CHECKPOINTS]


@pytest.mark.parametrize("path", PERTURBED, ids=IDS)
def test_a_record_holds_under_perturbed_start_poses_as_long_as_the_outcomes_hold(path, evaluations):
    """Other rounding, as on another CPU: the record passes on 'another machine' while the slice's outcomes hold.

    The start poses move by 1e-9 rad (the record's probe scale, other signs): one ulp is absorbed by the
    float32 observation and the solver's tolerance, and its episodes come out bit-identical."""
    record = read_record(path.with_suffix(".json"))
    observed = evaluations(path, PERTURBATION_RAD)
    slice_outcomes_hold = all((observed[n]["success"], observed[n]["collided"])
                              == (record["episodes"][n]["success"], record["episodes"][n]["collided"])
                              for n in record["slice"])
    assert slice_outcomes_hold, "a stable slice scenario changed outcome under a tiny perturbation"
    assert check(record, observed, machine=ANOTHER_MACHINE) == []


def _flip(episode):
    success = not episode["success"]
    return {**episode, "success": success, "collided": False if success else episode["collided"]}


@pytest.mark.parametrize("path", CHECKPOINTS, ids=IDS)
def test_the_check_fails_when_a_slice_outcome_changes(path, evaluations):
    record = read_record(path.with_suffix(".json"))
    observed = evaluations(path)
    name = record["slice"][len(record["slice"]) // 2]
    flipped = copy.deepcopy(record)
    flipped["episodes"][name] = _flip(flipped["episodes"][name])
    for machine in (None, ANOTHER_MACHINE):  # on this machine and on any other
        problems = check(flipped, observed, machine=machine)
        assert any(p.startswith(f"{name}: ") and "where the record has" in p for p in problems), problems


@pytest.mark.parametrize("path", CHECKPOINTS, ids=IDS)
def test_steps_are_exact_on_the_records_machine_and_within_tolerance_elsewhere(path, evaluations):
    record = read_record(path.with_suffix(".json"))
    observed = copy.deepcopy(evaluations(path))
    name = record["slice"][0]
    here = dict(record, machine=machine_fingerprint())  # a record made on this machine
    observed[name]["steps"] += 1
    assert any(p.startswith(f"{name}: ") for p in check(here, observed))   # exact here
    assert check(here, observed, machine=ANOTHER_MACHINE) == []            # one step is within tolerance elsewhere
    observed[name]["steps"] += steps_tolerance(record["episodes"][name]["steps"])
    assert any(p.startswith(f"{name}: ") for p in check(here, observed, machine=ANOTHER_MACHINE))


@pytest.mark.parametrize("path", CHECKPOINTS, ids=IDS)
def test_the_check_fails_when_the_whole_suite_moves_beyond_its_tolerance(path, evaluations):
    record = read_record(path.with_suffix(".json"))
    observed = evaluations(path)
    allowed = record["tolerance"]["aggregate_episodes"]
    for shift, fails in ((allowed, False), (allowed + 1, True)):
        moved = copy.deepcopy(record)
        moved["aggregate"]["successes"] -= shift
        problems = check(moved, observed, machine=ANOTHER_MACHINE)
        assert any(p.startswith("whole suite:") for p in problems) == fails, (shift, problems)
    assert check(record, {n: observed[n] for n in record["slice"]}) != []  # the check needs the whole suite


def test_stability_and_the_slice_follow_the_perturbed_trials():
    base = {"a-01": {"success": True, "collided": False, "steps": 100},
            "a-02": {"success": True, "collided": False, "steps": 50},
            "a-03": {"success": False, "collided": False, "steps": 400},
            "b-01": {"success": True, "collided": False, "steps": 20}}
    trials = [json.loads(json.dumps(base)) for _ in range(2)]
    trials[0]["a-01"]["steps"] = 100 + steps_tolerance(100)       # drifts, but within the tolerance: stable
    trials[1]["a-02"].update(success=False, steps=400)              # times out once: unstable
    trials[1]["b-01"]["steps"] = 20 + steps_tolerance(20) + 1      # drifts beyond: unstable
    episodes = with_stability(base, trials)
    assert {n: e["stable"] for n, e in episodes.items()} == {"a-01": True, "a-02": False, "a-03": True, "b-01": False}
    assert episodes["a-02"]["perturbed"] == [["success", 50], ["timeout", 400]]
    order = [(n, n[0]) for n in base]
    assert choose_slice(order, episodes, per_kind=2) == ["a-01", "a-03"]

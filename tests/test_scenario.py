import json

import pytest
from arl.shared.errors import ScenarioError
from arl.shared.task.scenario import load_suite, parse_suite
from arl.shared.task.suites import default_suite, generate_suite

GOOD = {"name": "open-01", "stage": "2d", "seed": 7, "goal": [0.6, 0.4], "start_joints": [0.1, 1.2, -0.6],
        "workspace": {"low": [-1.3, -1.3], "high": [1.3, 1.3]},
        "obstacles": [{"position": [0.3, 0.5], "radius": 0.08, "velocity": [0.0, -0.1]}],
        "max_steps": 400}


def _with(**changes):
    s = json.loads(json.dumps(GOOD))
    for key, value in changes.items():
        if value is None:
            s.pop(key)
        else:
            s[key] = value
    return s


def test_the_documented_example_loads(tmp_path):
    path = tmp_path / "suite.json"
    path.write_text(json.dumps([GOOD, {"name": "mini", "stage": "2d", "goal": [0.5, 0.5]}]))
    suite = load_suite(path)
    assert [s.name for s in suite] == ["open-01", "mini"]
    assert suite[0].obstacles[0].velocity == (0.0, -0.1)
    assert suite[1].resolved().start_joints == (0.3, 1.0, 0.8)
    assert suite[0].group == "open"


BAD = [
    ("empty suite", [], "the suite is empty"),
    ("not a list", {"a": 1}, "field 'a': unknown field"),
    ("missing goal", [_with(goal=None)], "field 'goal': missing"),
    ("missing name", [_with(name=None)], "scenario #0: field 'name': missing"),
    ("unknown field", [_with(colour="red")], "field 'colour': unknown field"),
    ("nan", [_with(goal=[float("nan"), 0.2])], "field 'goal[0]': must be finite"),
    ("wrong length", [_with(goal=[0.1, 0.2, 0.3])], "field 'goal': must have 2 values, got 3"),
    ("negative radius", [_with(obstacles=[{"position": [0.3, 0.5], "radius": -0.1}])],
     "field 'obstacles[0].radius': must be > 0"),
    ("negative max_steps", [_with(max_steps=-5)], "field 'max_steps': must be >= 1"),
    ("non-numeric velocity", [_with(obstacles=[{"position": [0.3, 0.5], "radius": 0.1, "velocity": ["fast", 0]}])],
     "field 'obstacles[0].velocity[0]': must be a number"),
    ("unknown stage", [_with(stage="4d")], "field 'stage': unknown stage '4d'"),
    ("too many obstacles", [_with(obstacles=[{"position": [0.3, 0.5], "radius": 0.05}] * 4)],
     "at most 3 obstacles"),
    ("joint count", [_with(start_joints=[0.1, 0.2])], "field 'start_joints': must have 3 values, got 2"),
    ("joint limit", [_with(start_joints=[0.1, 3.0, 0.0])], "field 'start_joints[1]': 3.0 is outside the joint limits"),
    ("beyond reach", [_with(goal=[1.0, 1.0])], "field 'goal': [1.0, 1.0] is 1.414 m from the base, beyond"),
    ("obstacle field unknown", [_with(obstacles=[{"position": [0.3, 0.5], "radius": 0.1, "mass": 1}])],
     "field 'obstacles[0].mass': unknown field"),
    ("bool is not a number", [_with(goal=[True, 0.2])], "field 'goal[0]': must be a number"),
]


@pytest.mark.parametrize("label, raw, message", BAD, ids=[b[0] for b in BAD])
def test_bad_input_gives_one_line_error_naming_file_scenario_field(tmp_path, label, raw, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(raw))
    with pytest.raises(ScenarioError) as err:
        load_suite(path)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(str(path))
    assert message in text
    if raw and isinstance(raw, list) and "name" in raw[0]:
        assert "scenario 'open-01' (#0)" in text


def test_malformed_json_names_line_and_column(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('[{"name": "a",\n "stage": "2d" "goal": [0.1, 0.2]}]')
    with pytest.raises(ScenarioError, match=r"broken.json: malformed JSON at line 2 column 16"):
        load_suite(path)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read the suite file"):
        load_suite(tmp_path / "nope.json")


def test_error_names_the_index_of_a_later_scenario():
    with pytest.raises(ScenarioError, match=r"scenario 'second' \(#1\): field 'goal'"):
        parse_suite([GOOD, {"name": "second", "stage": "2d", "goal": [5, 5]}], "s.json")


def test_generated_suites_are_seeded_valid_and_named_by_kind():
    a = generate_suite("2d", 2, 6, seed=3)
    b = generate_suite("2d", 2, 6, seed=3)
    assert a == b
    assert [s.name for s in a] == [f"crossing-{i:02d}" for i in range(1, 7)]  # level 2: obstacles crossing the path
    assert all(1 <= len(s.obstacles) <= 2 for s in a)
    # round trip through the JSON validator
    assert parse_suite([s.to_dict() for s in default_suite("2d", per_level=3)], "gen") == default_suite("2d", 3)
    assert generate_suite("2d", 2, 6, seed=4) != a

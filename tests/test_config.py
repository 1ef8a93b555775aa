"""Tests of shared/config.py: one strict dict <-> dataclass conversion and one override syntax for every section."""

import json

import pytest
from arl.shared.config import apply_overrides, config_from_dict, config_to_dict, load_config_file
from arl.shared.control.config import ArmMPCConfig, HybridConfig, PointMPCConfig
from arl.shared.control.options import OptionsConfig
from arl.shared.errors import ToolkitError
from arl.shared.rl.ppo import PPOConfig
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.task.curriculum import CurriculumConfig
from arl.shared.task.env import EnvConfig
from arl.shared.task.reward import PAPER, RewardConfig

SECTIONS = [TrainConfig, EnvConfig, RewardConfig, PPOConfig, OptionsConfig, HybridConfig, ArmMPCConfig, PointMPCConfig,
            CurriculumConfig]


@pytest.mark.parametrize("cls", SECTIONS, ids=lambda c: c.__name__)
def test_every_section_round_trips_through_json(cls):
    config = cls()
    data = json.loads(json.dumps(config_to_dict(config)))
    assert config_from_dict(cls, data) == config


def test_presets_round_trip_with_nested_sections_and_tuples():
    for algo in ("ppo", "ppo-smdp", "ppo-smdp-mpc"):
        for stage in ("2d", "3d"):
            config = make_preset("quick", algo, stage)
            again = TrainConfig.from_dict(json.loads(json.dumps(config.to_dict())))
            assert again == config
            assert isinstance(again.env, EnvConfig) and isinstance(again.env.reward, RewardConfig)
            assert isinstance(again.curriculum.levels, tuple) and isinstance(again.ppo.hidden, tuple)


def test_unknown_key_is_refused_at_any_depth_with_its_dotted_name():
    data = TrainConfig().to_dict()
    data["env"]["reward"]["w_colision"] = 3.0
    with pytest.raises(ToolkitError, match=r"run\.json: unknown field 'env\.reward\.w_colision'"):
        TrainConfig.from_dict(data, "run.json")
    data = TrainConfig().to_dict()
    data["hybrid"]["mpc"]["horizn"] = 3
    with pytest.raises(ToolkitError, match=r"unknown field 'hybrid\.mpc\.horizn'"):
        TrainConfig.from_dict(data)
    with pytest.raises(ToolkitError, match="unknown field 'lr'"):
        TrainConfig.from_dict({"lr": 1.0})


def test_wrong_types_name_the_field():
    with pytest.raises(ToolkitError, match=r"field 'ppo\.n_epochs' expects a whole number, got 'ten'"):
        TrainConfig.from_dict({"ppo": {"n_epochs": "ten"}})
    with pytest.raises(ToolkitError, match=r"field 'env\.terminate_on_collision' expects true or false"):
        TrainConfig.from_dict({"env": {"terminate_on_collision": 1}})


def test_overrides_use_one_dotted_syntax_and_are_checked_like_files():
    config = apply_overrides(TrainConfig(), ["ppo.learning_rate=1e-3", "env.difficulty=2", "env.reward.w_coll=100",
                                             "curriculum.levels=[0,1]", "seed=7"])
    assert config.ppo.learning_rate == 1e-3 and config.env.difficulty == 2 and config.seed == 7
    assert config.env.reward.w_coll == PAPER.w_coll and config.curriculum.levels == (0, 1)
    with pytest.raises(ToolkitError, match="unknown field 'ppo.learnin_rate'"):
        apply_overrides(TrainConfig(), ["ppo.learnin_rate=1"])
    with pytest.raises(ToolkitError, match="'seed' is not a config section"):
        apply_overrides(TrainConfig(), ["seed.x=1"])
    with pytest.raises(ToolkitError, match="expected KEY=VALUE"):
        apply_overrides(TrainConfig(), ["ppo.learning_rate"])
    with pytest.raises(ToolkitError, match="total_timesteps must be >= 1"):
        apply_overrides(TrainConfig(), ["total_timesteps=0"])


def test_a_saved_config_file_reloads_to_the_same_config(tmp_path):
    config = apply_overrides(make_preset("quick", "ppo-smdp", "2d"), ["options.gain=2.5"])
    path = tmp_path / "run.json"
    path.write_text(json.dumps(config.to_dict()))
    assert load_config_file(TrainConfig, path) == config
    path.write_text("{not json")
    with pytest.raises(ToolkitError, match=r"run\.json: not valid JSON"):
        load_config_file(TrainConfig, path)


@pytest.mark.parametrize("override, message", [
    ("ppo.hidden=[]", r"ppo\.hidden must be one or more layer sizes"),
    ("ppo.batch_size=0", r"ppo\.batch_size must be >= 1"),
    ("ppo.learning_rate=-1", r"ppo\.learning_rate must be a number > 0"),
    ("ppo.gamma=1.5", r"ppo\.gamma must be in \[0, 1\]"),
    ("ppo.target_kl=0", r"ppo\.target_kl must be null or a number > 0"),
    ("ppo.activation=gelu", r"ppo\.activation must be one of tanh, relu"),
    ("curriculum.levels=[]", r"curriculum\.levels must be one or more difficulty levels"),
    ("curriculum.levels=[0,19]", r"curriculum\.levels must be one or more difficulty levels 0\.\.10"),
    ("curriculum.promote_at=2", r"curriculum\.promote_at must be in \(0, 1\]"),
    ("curriculum.window=0", r"curriculum\.window must be >= 1"),
    ("env.difficulty=99", r"env\.difficulty must be a level 0\.\.10"),
    ("env.speed_limit=-1", r"env\.speed_limit must be a number > 0"),
    ("env.max_steps=0", r"env\.max_steps must be null"),
    ("env.reward.expl_cell=0", r"env\.reward\.expl_cell must be a number > 0"),
])
def test_values_out_of_range_are_refused_naming_the_field(override, message):
    """Each of these once trained silently on a meaningless setting or ended in a traceback."""
    with pytest.raises(ToolkitError, match=message):
        apply_overrides(TrainConfig(), [override])

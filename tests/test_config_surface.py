"""Every config knob is used: each leaf field is set by a preset, a tutorial or a test.

A knob exists because a preset, a tutorial or a test uses it (STYLE.md). A
field counts as set when

* a training preset (:data:`arl.shared.runs.config.PRESETS`) gives its dotted
  key a value, or a reward preset (:data:`arl.shared.task.reward.REWARD_PRESETS`)
  gives it a value other than the default;
* or the text of a tutorial (``tutorials/*.py``) or a test (``tests/*.py``)
  names its dotted key, or assigns its name (``name=`` or ``"name":``).
"""

import re
from dataclasses import fields, is_dataclass
from pathlib import Path

from arl.shared.control.config import PointMPCConfig
from arl.shared.control.planner import PlannerConfig
from arl.shared.runs.config import PRESETS, TrainConfig
from arl.shared.task.reward import REWARD_PRESETS, RewardConfig

ROOT = Path(__file__).resolve().parents[1]
#: configs built on their own, outside a TrainConfig; their leaves are named "Class.field"
STANDALONE = (PointMPCConfig, PlannerConfig)


def leaf_fields(config, prefix: str = "") -> dict[str, str]:
    """Dotted key -> field name of every leaf of ``config``, its sections walked through."""
    leaves = {}
    for f in fields(config):
        value = getattr(config, f.name)
        if is_dataclass(value):
            leaves.update(leaf_fields(value, f"{prefix}{f.name}."))
        else:
            leaves[f"{prefix}{f.name}"] = f.name
    return leaves


def every_leaf() -> dict[str, str]:
    leaves = leaf_fields(TrainConfig())
    for config in STANDALONE:
        leaves.update(leaf_fields(config(), f"{config.__name__}."))
    return leaves


def _preset_keys(values: dict, prefix: str = "") -> set[str]:
    keys = set()
    for key, value in values.items():
        if isinstance(value, dict):
            keys |= _preset_keys(value, f"{prefix}{key}.")
        keys.add(f"{prefix}{key}")
    return keys


def keys_set_by_presets() -> set[str]:
    """Dotted keys the training presets give a value, and reward fields a reward preset changes."""
    keys = set()
    for stages in PRESETS.values():
        for algos in stages.values():
            for values in algos.values():
                keys |= _preset_keys(values)
    default = RewardConfig()
    for reward in REWARD_PRESETS.values():
        keys |= {f"env.reward.{f.name}" for f in fields(reward)
                 if getattr(reward, f.name) != getattr(default, f.name)}
    return keys


def _texts(folder: str) -> str:
    return "\n".join(path.read_text(encoding="utf-8") for path in sorted((ROOT / folder).glob("*.py"))
                     if path.name != Path(__file__).name)


def _named_in(text: str, key: str, name: str) -> bool:
    return key in text or re.search(rf"(?<![\w.]){re.escape(name)}\s*=(?!=)|[\"']{re.escape(name)}[\"']\s*:",
                                    text) is not None


def unset_fields() -> list[str]:
    """The dotted keys of the leaves no preset, tutorial or test sets."""
    presets = keys_set_by_presets()
    tutorials, tests = _texts("tutorials"), _texts("tests")
    return sorted(key for key, name in every_leaf().items()
                  if key not in presets and not _named_in(tutorials, key, name) and not _named_in(tests, key, name))


def test_the_walk_finds_the_nested_sections():
    leaves = every_leaf()
    for key in ("ppo.learning_rate", "env.reward.w_goal", "env.perturb.obstacle_noise", "hybrid.mpc.horizon",
                "options.configuration_option", "curriculum.levels", "PointMPCConfig.horizon"):
        assert key in leaves, key


#: the knobs kept although no preset, tutorial or test sets them, each with why: what a student explores.
#: The test below fails on a field missing here and on one listed here that something now sets.
EXPLORED_ONLY = {
    **dict.fromkeys(("ppo.anneal_lr", "ppo.clip_vloss", "ppo.gae_lambda", "ppo.max_grad_norm",
                     "ppo.orthogonal_init", "ppo.vf_coef"),
                    "CleanRL's PPO details, at CleanRL's values, as switches for ablations"),
    **dict.fromkeys(("hybrid.mpc.q_track", "hybrid.mpc.joint_effort", "hybrid.mpc.joint_smooth",
                     "hybrid.mpc.terminal_scale", "hybrid.mpc.speed_constraint",
                     "PointMPCConfig.q_track", "PointMPCConfig.r_effort", "PointMPCConfig.r_smooth",
                     "PointMPCConfig.slack_penalty", "PointMPCConfig.terminal_scale",
                     "PointMPCConfig.speed_constraint", "PointMPCConfig.accel_limit"),
                    "the weights and limits of eq. (7), which tutorial 04 writes out"),
    **dict.fromkeys(("hybrid.mpc.influence_distance", "hybrid.mpc.joint_target_step", "hybrid.mpc.link_pairs",
                     "hybrid.mpc.relinearise_every"),
                    "the whole-arm model's linearisation and constraint budget, the cost/accuracy trade of the MPC"),
    **dict.fromkeys(("PlannerConfig.blocked_lookahead", "PlannerConfig.check_step", "PlannerConfig.end_tolerance",
                     "PlannerConfig.ik_damping", "PlannerConfig.ik_iterations", "PlannerConfig.ik_seeds",
                     "PlannerConfig.ik_tolerance", "PlannerConfig.joint_gain", "PlannerConfig.lookahead",
                     "PlannerConfig.waypoint_step"),
                    "the planner row's settings, the baseline a student may tune against the learner"),
    **dict.fromkeys(("env.perturb.filter_accel", "env.perturb.obstacle_accel"),
                    "the estimator's process noise and the obstacles' random acceleration beyond the named levels"),
    "checkpoint_minutes": "a wall-clock checkpoint cadence for long runs",
    "stats_window": "episodes averaged in the progress bar and progress.csv",
}


def test_every_config_field_is_set_by_a_preset_a_tutorial_or_a_test_or_listed_as_explored_only():
    unset = set(unset_fields())
    assert not unset - set(EXPLORED_ONLY), ("config fields set by no preset, tutorial or test, and not listed: "
                                            + ", ".join(sorted(unset - set(EXPLORED_ONLY))))
    assert not set(EXPLORED_ONLY) - unset, ("listed as explored only but set now (drop them from the list): "
                                            + ", ".join(sorted(set(EXPLORED_ONLY) - unset)))


def _sections(config, seen: dict) -> dict:
    """Every config dataclass reachable from ``config`` (its own class and its sections'), by name."""
    seen[type(config).__name__] = type(config)
    for f in fields(config):
        value = getattr(config, f.name)
        if is_dataclass(value):
            _sections(value, seen)
    return seen


def test_no_config_class_has_more_than_twenty_fields():
    from arl.shared.control.config import ArmMPCConfig

    classes = _sections(TrainConfig(), {})
    for config in (*STANDALONE, ArmMPCConfig):
        _sections(config(), classes)
    sizes = {name: len(fields(cls)) for name, cls in classes.items()}
    assert len(sizes) >= 8 and "ArmMPCConfig" in sizes and "EnvConfig" in sizes, sorted(sizes)
    too_big = {name: n for name, n in sizes.items() if n > 20}
    assert not too_big, f"config classes over 20 fields: {too_big}"

"""Perturbation levels and fields: one table, set through the one config system, bad ones refused in one line;
``none`` is the perfect simulator, bit for bit; domain randomisation draws a level per episode from the seed."""

import re
from pathlib import Path

import numpy as np
import pytest
from arl.shared.config import apply_overrides
from arl.shared.errors import ToolkitError
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.world.perturbation import (
    LEVEL_NAMES,
    PERTURBATION_FIELDS,
    PERTURBATION_LEVELS,
    PerturbConfig,
    resolve_perturbation,
)

README = Path(__file__).resolve().parent.parent / "README.md"

SCENES = (
    Scenario("bounce", "2d", (0.2, -0.7), start_joints=(0.3, 1.0, 0.8),
             obstacles=(ObstacleSpec((0.9, 0.9), 0.08, (0.2, -0.15)), ObstacleSpec((-0.9, 0.6), 0.07, (0.15, 0.2)))),
    Scenario("cross", "2d", (0.9, -0.3), start_joints=(1.8, 0.8, 0.6),
             obstacles=(ObstacleSpec((0.3, 1.1), 0.1, (0.0, -0.25)),)),
)


def _episode(env, controller, scenario, steps=80):
    """Observations, rewards, infos and terminations of one closed-loop episode."""
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    controller.reset(env)
    record = [(obs, 0.0, info, False, False)]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(controller.act(obs, info))
        record.append((obs, reward, info, terminated, truncated))
        if terminated or truncated:
            break
    return record


def _assert_identical(a, b):
    assert len(a) == len(b)
    for (obs_a, r_a, info_a, te_a, tr_a), (obs_b, r_b, info_b, te_b, tr_b) in zip(a, b):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert r_a == r_b and te_a == te_b and tr_a == tr_b
        assert info_a == info_b


@pytest.mark.parametrize("controller", ["mpc", "greedy", "random"])
def test_none_is_the_simulator_itself_bit_for_bit(controller):
    plain, none = ArmReachEnv("2d", EnvConfig()), ArmReachEnv("2d", EnvConfig(perturb="none"))
    assert none.world is none.simulator and not none.config.perturb.enabled
    for scenario in SCENES:
        _assert_identical(_episode(plain, make_controller(controller, 2), scenario),
                          _episode(none, make_controller(controller, 2), scenario))


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_a_sensed_view_with_nothing_perturbed_reports_exactly_what_the_simulator_does(stage):
    """Domain randomisation keeps the sensed view on for a drawn ``none``: it must change nothing."""
    plain = ArmReachEnv(stage, EnvConfig())
    wrapped = ArmReachEnv(stage, EnvConfig(perturb=PerturbConfig(randomize=("none",))))
    scenes = SCENES if stage == "2d" else (
        Scenario("cross", "3d", (0.4, -0.5, 0.4), start_joints=(1.2, 0.5, 0.0, -1.5, 0.0, 0.6, 0.0),
                 obstacles=(ObstacleSpec((0.55, 0.2, 0.85), 0.1, (0.0, -0.05, -0.2)),)),)
    for scenario in scenes:
        reference = _episode(plain, make_controller("mpc", plain.dim), scenario, steps=40)
        sensed = _episode(wrapped, make_controller("mpc", plain.dim), scenario, steps=40)
        assert wrapped.world is not wrapped.simulator and wrapped.perturbation.level == "none"
        _assert_identical(reference, sensed)


def test_the_readme_shows_the_one_level_table():
    section = README.read_text().split("## Perturbations", 1)[1].split("\n## ", 1)[0]
    rows = [[c.strip() for c in line.strip().strip("|").split("|")] for line in section.splitlines()
            if line.startswith("| `")]
    table = {row[0].strip("`"): row[1:] for row in rows}
    header = next(line for line in section.splitlines() if line.startswith("| field"))
    levels = [c.strip() for c in header.strip().strip("|").split("|")][2:]
    assert levels == list(LEVEL_NAMES) and set(table) == set(PERTURBATION_FIELDS)
    for name, cells in table.items():
        for level, cell in zip(levels, cells[1:]):
            value = PERTURBATION_LEVELS[level][name]
            shown = {"yes": True, "no": False}.get(cell, cell)
            assert (shown == value) if isinstance(value, bool) else float(shown) == value, (name, level, cell)


def test_a_level_and_a_field_are_set_through_the_one_override_syntax():
    level = apply_overrides(TrainConfig(), ["env.perturb=moderate"])
    assert level.env.perturb == PerturbConfig(level="moderate")
    # a level and a field together: the level as a field of the section
    config = apply_overrides(TrainConfig(), ["env.perturb.level=moderate", "env.perturb.obstacle_noise=0.02"])
    assert config.env.perturb.level == "moderate" and config.env.perturb.obstacle_noise == 0.02
    numbers = resolve_perturbation(config.env.perturb)
    assert numbers.obstacle_noise == 0.02 and numbers.actuation_delay == PERTURBATION_LEVELS["moderate"]["actuation_delay"]
    field = apply_overrides(TrainConfig(), ["env.perturb.turn_rate_deg=30"])
    assert field.env.perturb.level == "none" and resolve_perturbation(field.env.perturb).turn_rate_deg == 30.0
    assert field.env.perturb.enabled and not TrainConfig().env.perturb.enabled
    saved = TrainConfig.from_dict(config.to_dict())
    assert saved.env.perturb == config.env.perturb


@pytest.mark.parametrize("assignment, named", [
    ("env.perturb=extreme", "env.perturb"),
    ("env.perturb.level=extreme", "env.perturb.level"),
    ("env.perturb.no_such_field=1", "env.perturb.no_such_field"),
    ("env.perturb.obstacle_noise=-0.01", "env.perturb.obstacle_noise"),
    ('env.perturb.randomize=["mild","bogus"]', "env.perturb.randomize"),
    ("env.perturb.mass_spread=1.5", "env.perturb.mass_spread"),
    ("env.perturb.draw=-1", "env.perturb.draw"),
])
def test_bad_levels_and_fields_are_refused_in_one_line_naming_them(assignment, named):
    with pytest.raises(ToolkitError) as err:
        apply_overrides(TrainConfig(), [assignment])
    message = str(err.value)
    assert "\n" not in message and named in message


def test_the_cli_refuses_a_bad_level_with_exit_status_2_and_one_line(capsys):
    from arl.shared.cli import main

    assert main(["train", "--set", "env.perturb=extreme", "--timesteps", "10", "--out", "unused"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("arl: error:") and "\n" not in err and "extreme" in err
    assert all(level in err for level in LEVEL_NAMES)


def test_domain_randomisation_draws_a_level_per_episode_from_the_episode_seed():
    config = EnvConfig(perturb=PerturbConfig(randomize=("none", "mild", "harsh")))
    env, again = ArmReachEnv("2d", config), ArmReachEnv("2d", config)
    drawn = []
    for seed in range(24):
        env.reset(seed=seed, options={"scenario": SCENES[0]})
        again.reset(seed=seed, options={"scenario": SCENES[0]})
        assert env.perturbation == again.perturbation                  # the seed fixes the level ...
        np.testing.assert_array_equal(env.world.joint_positions, again.world.joint_positions)  # ... and the noise
        drawn.append(env.perturbation.level)
    assert set(drawn) == {"none", "mild", "harsh"}
    # the presets do not randomise (the choice is a run's), but a preset can switch it on
    standard = apply_overrides(make_preset("standard", "ppo-smdp-mpc", "2d"),
                               ['env.perturb.randomize=["none","mild","moderate","harsh"]'])
    assert not make_preset("standard", "ppo-smdp-mpc", "2d").env.perturb.enabled
    assert standard.env.perturb.randomize == LEVEL_NAMES


def test_another_draw_is_other_noise_on_the_same_scene_and_draw_zero_is_the_episode_seeds():
    """``perturb.draw`` k > 0: the same episode seed, independent noise; 0 unchanged; nothing at none."""
    def sensed(draw, level="moderate"):
        env = ArmReachEnv("2d", EnvConfig(perturb=PerturbConfig(level=level, draw=draw)))
        env.reset(seed=7, options={"scenario": SCENES[0]})
        return env.world.joint_positions.copy(), env.simulator.joint_positions.copy()

    zero, default = sensed(0), ArmReachEnv("2d", EnvConfig(perturb="moderate"))
    default.reset(seed=7, options={"scenario": SCENES[0]})
    np.testing.assert_array_equal(zero[0], default.world.joint_positions)
    np.testing.assert_array_equal(sensed(1)[0], sensed(1)[0])           # a draw is reproducible ...
    assert not np.array_equal(sensed(1)[0], zero[0]) and not np.array_equal(sensed(2)[0], sensed(1)[0])
    np.testing.assert_array_equal(sensed(1)[1], zero[1])                # ... the scene itself the same
    assert not PerturbConfig(draw=3).enabled                            # nothing to draw without a perturbation


def test_a_perturbed_env_passes_the_env_checker():
    from gymnasium.utils.env_checker import check_env

    check_env(ArmReachEnv("2d", EnvConfig(perturb="harsh")))


def test_levels_grow_field_by_field():
    """Each level is at least as perturbed as the one before it, in every field."""
    for lower, upper in zip(LEVEL_NAMES, LEVEL_NAMES[1:]):
        for name in PERTURBATION_FIELDS:
            assert PERTURBATION_LEVELS[upper][name] >= PERTURBATION_LEVELS[lower][name], (name, lower, upper)
    assert re.fullmatch(r"none mild moderate harsh", " ".join(LEVEL_NAMES))

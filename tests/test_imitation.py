"""Tests of shared/runs/demonstrations.py and shared/rl/imitation.py: demonstrations, labels, behaviour cloning."""

import json
from dataclasses import replace

import numpy as np
import pytest
from arl.shared.control.hybrid import HybridLowLevel
from arl.shared.control.options import (
    MOVE_TO_CONFIGURATION,
    MOVE_TO_WAYPOINT,
    OptionsConfig,
    OptionsWrapper,
)
from arl.shared.errors import ToolkitError
from arl.shared.rl.imitation import ImitationConfig, behaviour_clone
from arl.shared.runs import demonstrations
from arl.shared.runs.agents import build_agent
from arl.shared.runs.config import TrainConfig, make_preset
from arl.shared.runs.demonstrations import (
    SEQUENCES,
    Demonstration,
    demonstrate,
    demonstration_scenes,
    detour_parameter,
    label,
    run_sequence,
)
from arl.shared.runs.training import train
from arl.shared.runs.vector_env import make_env
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import load_suite_for_stage


def config(scenes=4, **over):
    cfg = make_preset("standard", "ppo-smdp-mpc", "2d")
    return replace(cfg, ppo=replace(cfg.ppo, imitation=ImitationConfig(scenes=scenes)), **over)


def demo(success, steps):
    return Demonstration(success, False, steps, np.zeros((1, 3)), np.zeros((1, 4)))


def test_label_is_the_fastest_solving_sequence_and_none_when_none_solves():
    names = list(SEQUENCES)
    demos = {name: demo(False, 400) for name in names}
    assert label(demos) is None
    demos[names[1]] = demo(True, 150)
    demos[names[3]] = demo(True, 90)
    demos[names[4]] = demo(True, 90)
    assert label(demos) == names[3]          # fewest steps; a tie goes to the earlier sequence


def test_demonstration_scenes_come_from_the_last_training_level_and_the_run_seed():
    scenes = demonstration_scenes(config(scenes=6))
    again = demonstration_scenes(config(scenes=6))
    other = demonstration_scenes(config(scenes=6, seed=1))
    assert [s.to_dict() for s in scenes] == [s.to_dict() for s in again]
    assert [s.to_dict() for s in scenes] != [s.to_dict() for s in other]
    assert len({s.name for s in scenes}) == 6
    assert all(s.group in ("open", "blocker", "wall", "crossing", "three-moving", "collision-course")
               for s in scenes)


@pytest.fixture(scope="module")
def demonstrated():
    cfg = config(scenes=3)
    scenes = demonstration_scenes(cfg)
    return cfg, scenes, demonstrate(cfg, scenes, workers=1)


def test_a_demonstration_runs_its_sequence_to_the_end_of_the_episode(demonstrated):
    _, scenes, demos = demonstrated
    for scene, by_sequence in zip(scenes, demos):
        assert set(by_sequence) == set(SEQUENCES)
        goal = by_sequence["goal"]
        assert np.all(goal.decisions[:, 0] == MOVE_TO_WAYPOINT) and np.all(goal.decisions[:, 1:-1] == 0)
        turned = by_sequence["configuration+-"]
        assert turned.decisions[0, 0] == MOVE_TO_CONFIGURATION
        assert list(np.sign(turned.decisions[0, 1:3])) == [1.0, -1.0]
        for d in by_sequence.values():
            assert len(d.observations) == len(d.decisions) >= 1
            assert d.success or d.collision or d.steps == scene.max_steps


def test_demonstrations_do_not_depend_on_the_number_of_worker_processes(demonstrated, monkeypatch):
    cfg, scenes, _ = demonstrated
    monkeypatch.setattr(demonstrations, "CHUNK", 1)    # three runs of one scene: in one process, then in two
    serial, parallel = demonstrate(cfg, scenes, workers=1), demonstrate(cfg, scenes, workers=2)
    for one, two in zip(serial, parallel):
        for name in SEQUENCES:
            assert (one[name].success, one[name].steps) == (two[name].success, two[name].steps)
            np.testing.assert_array_equal(one[name].observations, two[name].observations)


def test_behaviour_cloning_makes_the_deterministic_policy_take_the_demonstrated_decisions():
    cfg = config()
    env = make_env(cfg)
    agent = build_agent(cfg, env.observation_space, env.action_space)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(64, env.observation_space.shape[0])).astype(np.float32)
    side = np.where(obs[:, 0] > 0, 1.0, -1.0)       # the side depends on the observation
    decisions = np.zeros((64, env.action_space.shape[0]), dtype=np.float32)
    decisions[:, 0] = MOVE_TO_CONFIGURATION
    decisions[:, 1], decisions[:, 2], decisions[:, -1] = side, -side, 8
    env.close()
    before, _, _ = agent.act(agent.obs_rms.normalize(obs), deterministic=True)
    losses = behaviour_clone(agent, obs, decisions, ImitationConfig(epochs=200), seed=0)
    after, _, _ = agent.act(agent.obs_rms.normalize(obs), deterministic=True)
    assert np.all(before[:, 0] == MOVE_TO_WAYPOINT)                 # the untrained default
    assert losses[-1] < losses[0]
    assert np.mean(after[:, 0] == MOVE_TO_CONFIGURATION) == 1.0
    assert np.mean(np.sign(after[:, 1]) == side) >= 0.95 and np.all(after[:, -1] == 8)


def test_a_warm_started_run_writes_what_the_demonstrations_found(tmp_path):
    cfg = replace(config(scenes=2), total_timesteps=128, n_steps=32, eval_every=0, eval_episodes=0,
                  checkpoint_every=128, curriculum=replace(make_preset("standard", "ppo-smdp-mpc").curriculum,
                                                           enabled=False),
                  ppo=replace(config().ppo, imitation=ImitationConfig(scenes=2, epochs=3)))
    run = train(cfg, tmp_path / "run", progress=False)
    found = json.loads((run / "demonstrations.json").read_text())
    assert sum(kind["scenes"] for kind in found["kinds"].values()) == 2
    assert len(found["losses"]) in (0, 3)
    assert (run / "checkpoints" / "step_00000000.pt").exists()   # the cloned policy, before PPO


def test_detours_are_unit_parameters_perpendicular_to_the_path_on_their_named_side():
    ee, goal = np.array([0.1, 0.2, 0.4]), np.array([0.5, -0.1, 0.6])
    u = (goal - ee) / np.linalg.norm(goal - ee)
    sides = {side: detour_parameter(ee, goal, side) for side in ("left", "right", "over", "under")}
    for p in sides.values():
        assert np.linalg.norm(p) == pytest.approx(1.0) and p @ u == pytest.approx(0.0, abs=1e-12)
    assert sides["over"][2] > 0 and np.allclose(sides["under"], -sides["over"])
    assert np.allclose(sides["right"], -sides["left"]) and sides["left"] @ sides["over"] == pytest.approx(0.0)
    straight_up = detour_parameter(np.zeros(3), np.array([0.0, 0.0, 1.0]), "over")
    assert np.linalg.norm(straight_up) == pytest.approx(1.0)          # a vertical path still has a side
    left = detour_parameter(np.zeros(2), np.array([1.0, 0.0]), "left")
    np.testing.assert_allclose(left, [0.0, 1.0])                       # 2D: the path turned by +90 degrees
    with pytest.raises(ValueError, match="over"):
        detour_parameter(np.zeros(2), np.array([1.0, 0.0]), "over")


def test_a_detour_goes_to_the_waypoint_beside_the_goal_first_then_to_the_goal():
    scene = load_suite_for_stage("suites/tune_walls_3d.json", "3d")[0]
    env = OptionsWrapper(ArmReachEnv("3d", EnvConfig()), OptionsConfig(low_level=HybridLowLevel()))
    try:
        run = run_sequence(env, scene, "over")
    finally:
        env.close()
    first = run.decisions[0]
    assert first[0] == MOVE_TO_WAYPOINT and np.linalg.norm(first[1:-1]) == pytest.approx(1.0, abs=1e-6)
    assert first[3] > 0                                                 # over: the side of world up
    detour = [i for i, d in enumerate(run.decisions) if np.any(d[1:-1] != 0)]
    assert detour == list(range(len(detour))) and 1 <= len(detour) <= demonstrations.DETOUR_DECISIONS
    assert np.all(run.decisions[len(detour):, 1:-1] == 0)               # then the goal itself


def test_a_run_demonstrates_the_sequences_its_config_names():
    cfg = config(scenes=1)
    cfg = replace(cfg, stage="3d", ppo=replace(cfg.ppo, imitation=ImitationConfig(
        scenes=1, sequences=("goal", "detour-over"))))
    demos = demonstrate(cfg, demonstration_scenes(cfg))
    assert list(demos[0]) == ["goal", "detour-over"]


@pytest.mark.parametrize("sequences", [["goal", "sideways"], [], ["goal", "goal"], "goal"])
def test_unknown_or_repeated_sequences_are_refused(sequences):
    with pytest.raises(ToolkitError, match="sequences"):
        TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "ppo": {"imitation": {"sequences": sequences}}})


def test_the_planar_arm_refuses_detours_out_of_its_plane():
    with pytest.raises(ToolkitError, match="detour-over"):
        TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "stage": "2d",
                               "ppo": {"imitation": {"sequences": ["goal", "detour-over"]}}})
    TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "stage": "3d",
                           "ppo": {"imitation": {"sequences": ["goal", "detour-over"]}}})


@pytest.mark.parametrize("field, value", [("scenes", -1), ("epochs", 0), ("batch_size", 0),
                                          ("learning_rate", 0.0), ("scenes", 1.5)])
def test_bad_imitation_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(ToolkitError, match=field):
        TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "ppo": {"imitation": {field: value}}})


def test_flat_ppo_trains_without_demonstrations_whatever_the_setting(tmp_path):
    cfg = make_preset("quick", "ppo")
    cfg = replace(cfg, total_timesteps=64, n_steps=32, eval_every=0, eval_episodes=0,
                  ppo=replace(cfg.ppo, imitation=ImitationConfig(scenes=5)))
    run = train(cfg, tmp_path / "run", progress=False)
    assert not (run / "demonstrations.json").exists()


def test_the_untrained_policy_is_untouched_without_demonstrations(tmp_path):
    cfg = replace(config(scenes=0), total_timesteps=64, n_steps=32, eval_every=0, eval_episodes=0)
    run = train(cfg, tmp_path / "run", progress=False)
    assert not (run / "demonstrations.json").exists()

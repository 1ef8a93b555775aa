import numpy as np
import pytest

from shared.control.hybrid import (
    MPC_AVOID,
    MPC_GOAL,
    OPTION,
    HybridConfig,
    HybridLowLevel,
    MPCBaselineController,
    select_layer,
)
from shared.control.options import OptionsConfig, OptionsWrapper
from shared.runs.evaluation import evaluate, run_episode
from shared.runs.registry import make_controller
from shared.task.env import ArmReachEnv
from shared.task.scenario import ObstacleSpec, Scenario


def test_switching_rule_on_hand_made_states():
    cfg = HybridConfig(goal_radius=0.15, obstacle_distance=0.12)
    assert select_layer(goal_distance=0.10, clearance=1.0, config=cfg) == MPC_GOAL
    assert select_layer(goal_distance=0.10, clearance=0.05, config=cfg) == MPC_GOAL   # goal first
    assert select_layer(goal_distance=0.50, clearance=0.05, config=cfg) == MPC_AVOID
    assert select_layer(goal_distance=0.50, clearance=0.12, config=cfg) == OPTION     # strict <
    assert select_layer(goal_distance=0.50, clearance=float("inf"), config=cfg) == OPTION
    assert select_layer(goal_distance=0.15, clearance=0.2, config=HybridConfig(goal_radius=0.2)) == MPC_GOAL


def _obstacle_on_the_line():
    # the end effector starts at (0.85, 0.50); a disc sits half way along the straight line to the
    # goal at (0.9, -0.4), 0.45 m from every link, so only the end effector's path meets it
    return Scenario("line-01", "2d", (0.9, -0.4), start_joints=(1.2, -0.9, -0.6),
                    obstacles=(ObstacleSpec((0.87, 0.05), 0.08, (0.0, 0.0)),))


def test_mpc_alone_avoids_a_static_obstacle_on_the_straight_line_where_greedy_collides():
    scenario = _obstacle_on_the_line()
    env = ArmReachEnv("2d")
    greedy, _ = run_episode(env, make_controller("greedy", 2), scenario)
    assert greedy["collided"]
    mpc = MPCBaselineController(2)
    episode, _ = run_episode(env, mpc, scenario)
    assert not episode["collided"] and episode["min_clearance"] > 0
    assert episode["success"]
    d = mpc.diagnostics()
    assert d["mpc_steps"] == episode["steps"] and d["mpc_fallbacks"] == 0
    assert d["mpc_solve_ms_median"] > 0


def test_mpc_solver_failure_falls_back_inside_an_episode(monkeypatch):
    env = ArmReachEnv("2d")
    mpc = MPCBaselineController(2)
    scenario = _obstacle_on_the_line()
    obs, info = env.reset(seed=0, options={"scenario": scenario})
    mpc.reset(env)
    mpc.act(obs, info)                                   # builds the problem
    def broken(*a, **k):
        raise RuntimeError("solver crashed")
    monkeypatch.setattr(mpc.env_mpc.mpc.problem, "solve", broken)
    action = mpc.act(obs, info)
    assert np.all(np.isfinite(action)) and np.linalg.norm(action) <= 1.0 + 1e-9
    assert mpc.diagnostics()["mpc_fallbacks"] == 1
    env.step(action)


def test_hybrid_low_level_records_which_layer_acted():
    low = HybridLowLevel(HybridConfig(goal_radius=0.15, obstacle_distance=0.20))
    env = OptionsWrapper(ArmReachEnv("2d"), OptionsConfig(max_duration=5, low_level=low))
    env.reset(seed=0, options={"scenario": _obstacle_on_the_line()})
    layers = []
    for _ in range(40):
        _, _, terminated, truncated, info = env.step(np.array([0, 0, 0, 5], dtype=np.float32))
        layers += info["layers"]
        if terminated or truncated:
            break
    assert {OPTION, MPC_AVOID} <= set(layers)
    assert info["is_success"] and MPC_GOAL in layers
    assert low.diagnostics()["mpc_steps"] == sum(layer != OPTION for layer in layers)


@pytest.mark.parametrize("name", ["mpc"])
def test_mpc_controller_is_registered_and_reports_diagnostics(name):
    from shared.task.suites import generate_suite

    results = evaluate(make_controller(name, 2), generate_suite("2d", 0, 2, seed=0))
    assert results["summary"]["success_rate"] == 1.0
    assert {"mpc_steps", "mpc_solve_ms_median", "mpc_fallbacks"} <= set(results["summary"])

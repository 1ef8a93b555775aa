import numpy as np
import pytest
from arl.shared.control.config import ArmMPCConfig, point_mpc_config
from arl.shared.control.hybrid import (
    MPC_AVOID,
    MPC_FILTER,
    MPC_GOAL,
    OPTION,
    HybridConfig,
    HybridLowLevel,
    MPCBaselineController,
    select_layer,
)
from arl.shared.control.options import OptionsConfig, OptionsWrapper
from arl.shared.runs.evaluation import evaluate, run_episode
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.scenario import ObstacleSpec, Scenario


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

    monkeypatch.setattr(mpc.env_mpc.mpc.fast, "solve", broken)
    action = mpc.act(obs, info)
    assert np.all(np.isfinite(action)) and np.linalg.norm(action) <= np.sqrt(2) + 1e-9
    assert mpc.diagnostics()["mpc_fallbacks"] == 1
    assert "solver crashed" in mpc.env_mpc.mpc.last_error
    env.step(action)


def test_evaluation_reports_the_fallbacks():
    one_iteration = ArmMPCConfig(solver_options={"max_iter": 1})
    results = evaluate(MPCBaselineController(2, config=one_iteration), [_obstacle_on_the_line()])
    summary = results["summary"]
    assert summary["mpc_fallbacks"] == summary["mpc_steps"] > 0


def _run_options(low, scenario, steps=40, decision=(0, 0, 0, 5)):
    env = OptionsWrapper(ArmReachEnv("2d"), OptionsConfig(max_duration=5, low_level=low))
    env.reset(seed=0, options={"scenario": scenario})
    layers, collided = [], False
    for _ in range(steps):
        _, _, terminated, truncated, info = env.step(np.array(decision, dtype=np.float32))
        layers += info["layers"]
        collided |= info["collision"]
        if terminated or truncated:
            break
    return layers, info, collided


def test_switching_low_level_records_which_layer_acted():
    low = HybridLowLevel(HybridConfig(mpc_role="switch", goal_radius=0.15, obstacle_distance=0.20))
    layers, info, collided = _run_options(low, _obstacle_on_the_line(), steps=20)
    assert {OPTION, MPC_AVOID} <= set(layers) and not collided
    assert low.diagnostics()["mpc_steps"] == sum(layer != OPTION for layer in layers)
    # (the P-control has driven the arm head-on at the disc before the MPC takes over; with the disc
    # dead ahead the MPC then holds the margin in front of it: the local minimum "filter" avoids)


def test_filtering_low_level_runs_the_mpc_under_every_option_step():
    low = HybridLowLevel(HybridConfig())
    assert low.config.mpc_role == "filter"
    layers, info, collided = _run_options(low, _obstacle_on_the_line())
    assert set(layers) <= {MPC_FILTER, MPC_GOAL} and MPC_FILTER in layers
    assert info["is_success"] and not collided
    assert low.diagnostics()["mpc_steps"] == len(layers)


def test_hand_back_reseeds_the_plan_from_the_current_state_and_keeps_the_arm_clear():
    """MPC steps, then option steps (P-control) toward the obstacle, then the MPC again next to it."""
    from dataclasses import replace

    from test_arm_mpc import collision_course

    low = HybridLowLevel(HybridConfig(mpc_role="switch", obstacle_distance=0.15))
    env = ArmReachEnv("2d")
    course = collision_course("2d", speed=0.15, distance=0.5, max_steps=100)
    env.reset(options={"scenario": course})
    waypoint = env.world.ee_position.copy()  # the option holds the end effector where it is
    # the goal out of the MPC's goal radius, so the option and the MPC take turns as the ball comes
    env.reset(options={"scenario": replace(course, goal=tuple(waypoint + np.array([0.0, 0.6])))})
    layers, clearance, collided, entries = [], np.inf, False, []
    for _ in range(70):
        was_mpc = bool(layers) and layers[-1] != OPTION
        measured = env.world.joint_velocities
        action, layer = low(env, 0, waypoint, 4.0)
        if layer != OPTION and not was_mpc:
            mpc = low.env_mpc.mpc
            # re-entry: the solve's previous input was the arm's measured joint rates, not an old plan's
            used = mpc.fast.theta[mpc.fast._slices[mpc.previous_rates.id][0]]
            np.testing.assert_allclose(used, np.clip(measured, -mpc.rate_limits, mpc.rate_limits), atol=1e-9)
            entries.append(env.steps)
        _, _, terminated, _, info = env.step(action)
        layers.append(layer)
        clearance = min(clearance, info["clearance"])
        collided |= info["collision"]
        if terminated:
            break
    assert OPTION in layers and MPC_AVOID in layers and len(entries) >= 1
    assert low.env_mpc.reseeds >= len(entries)
    assert not collided and clearance > 0.0


def test_point_model_is_still_available_as_a_named_choice():
    from arl.shared.control.mpc import MPCController

    controller = make_controller("mpc", 2, config=point_mpc_config())
    episode, _ = run_episode(ArmReachEnv("2d"), controller, _obstacle_on_the_line())
    assert isinstance(controller.env_mpc.mpc, MPCController)
    assert episode["success"] and not episode["collided"]


@pytest.mark.parametrize("name", ["mpc"])
def test_mpc_controller_is_registered_and_reports_diagnostics(name):
    from arl.shared.task.suites import generate_suite

    results = evaluate(make_controller(name, 2), generate_suite("2d", 0, 2, seed=0))
    assert results["summary"]["success_rate"] == 1.0
    assert {"mpc_steps", "mpc_solve_ms_median", "mpc_fallbacks"} <= set(results["summary"])


def test_a_wall_stops_the_mpc_alone_and_one_change_of_configuration_gets_the_hybrid_round_it():
    """A generated 2D wall (``kind_suite`` seed 0): a local minimum for the whole-arm MPC; Move to Configuration
    (base the other way, elbow flipped), then Move to Waypoint to the goal, reaches it with no contact."""
    from arl.bench.bench_options import episode
    from arl.shared.task.suites import kind_suite

    scenario = kind_suite("2d", ["wall"], 1, seed=0, distribution="narrow")[0]
    alone, _ = run_episode(ArmReachEnv("2d"), MPCBaselineController(2), scenario)
    assert not alone["success"] and not alone["collided"]
    low = HybridLowLevel()
    env = OptionsWrapper(ArmReachEnv("2d"), OptionsConfig(low_level=low))
    success, collided, steps = episode(env, scenario, (-1.0, -1.0))
    assert success and not collided
    # the configuration move (the joint-space MPC) took the arm round, the waypoint MPC the rest of the way
    assert low.env_mpc.joint_mpc is not None
    assert 0 < low.env_mpc.joint_mpc.steps < env.unwrapped.steps == low.diagnostics()["mpc_steps"]


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_an_episode_runs_the_same_whichever_episodes_ran_before_it(stage):
    """The MPC's solvers start each episode afresh (OSQP adapts its step size as it solves): a scene run alone
    and run after others give the same steps and outcome."""
    from arl.shared.runs.evaluation import evaluate
    from arl.shared.runs.registry import make_controller
    from arl.shared.task.suites import kind_suite

    suite = kind_suite(stage, ["blocker", "crossing"], per_kind=2, seed=21)
    dim = 2 if stage == "2d" else 3
    after_others = evaluate(make_controller("mpc", dim), suite, stage=stage)["episodes"][-1]
    alone = evaluate(make_controller("mpc", dim), suite[-1:], stage=stage)["episodes"][0]
    keys = ("success", "collided", "steps", "return", "final_goal_distance")
    assert {k: alone[k] for k in keys} == {k: after_others[k] for k in keys}

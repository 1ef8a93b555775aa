"""The planner baseline (shared/control/planner.py): RRT-Connect in joint space, tracked, failures counted."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from arl.shared.errors import ToolkitError
from arl.shared.runs.registry import make_controller
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.suites import kind_suite

pytest.importorskip("ompl")

from arl.shared.control.planner import PlannerConfig, PlannerController, arm_geometry  # noqa: E402


def _run(env, controller, scenario, max_steps=None):
    obs, info = env.reset(seed=scenario.seed, options={"scenario": scenario})
    controller.reset(env)
    done, collided, success, layers = False, False, False, set()
    while not done:
        obs, _, terminated, truncated, info = env.step(controller.act(obs, info))
        layers.add(controller.layer if hasattr(controller, "layer") else None)
        collided |= info["collision"]
        success |= info["is_success"]
        done = terminated or truncated or (max_steps is not None and env.steps >= max_steps)
    return success, collided, layers


def test_planner_goes_round_a_wall_of_static_obstacles_where_greedy_stops():
    scenario = kind_suite("2d", ["wall"], 1, seed=0, distribution="narrow")[0]
    env = ArmReachEnv("2d")
    greedy_success, greedy_collided, _ = _run(env, make_controller("greedy", 2), scenario)
    assert not greedy_success and greedy_collided  # the straight line runs into the wall
    planner = make_controller("planner", 2, seed=0)
    success, collided, layers = _run(env, planner, scenario)
    assert success and not collided
    assert "planner" in layers
    d = planner.diagnostics()
    assert d["planning_calls"] >= 1 and d["planning_failures"] == 0


def test_planner_finds_a_collision_free_path_in_3d_that_ends_on_the_goal():
    scenario = kind_suite("3d", ["wall"], 1, seed=0, distribution="narrow")[0]
    env = ArmReachEnv("3d")
    env.reset(seed=scenario.seed, options={"scenario": scenario})
    planner = PlannerController(3, seed=0, config=PlannerConfig(time_limit=5.0))
    planner.reset(env)
    assert planner.plan("start")
    path = planner.path
    geometry = arm_geometry(env.stage)
    obstacles = env.world.obstacles
    centres, radii = obstacles.positions.tolist(), obstacles.radii.tolist()
    assert np.allclose(path[0], env.world.joint_positions)
    assert np.linalg.norm(geometry.link_points(path[-1])[-1] - env.goal) < 0.01
    # every waypoint is collision-free, and keeps the margin from the spheres and the floor away from its ends
    clearance = np.array([geometry.clearance(q, centres, radii) for q in path])
    near_end = np.minimum(np.linalg.norm(path - path[0], axis=1), np.linalg.norm(path - path[-1], axis=1))
    assert clearance.min() > 0.0
    # edges are checked every check_step (2 cm) of link motion: between two checks a waypoint may sag by mm
    assert clearance[near_end >= planner.config.end_tolerance].min() >= planner.config.margin - 0.005
    low, high = env.world.joint_limits
    assert np.all(path >= low - 1e-9) and np.all(path <= high + 1e-9)


def test_no_path_in_time_is_a_counted_failure_and_the_mpc_holds_the_arm_clear():
    # an obstacle aimed at the resting arm: holding still would be hit, so "clear" needs the MPC
    scenario = kind_suite("2d", ["collision-course"], 1, seed=0, distribution="narrow")[0]
    env = ArmReachEnv("2d")
    planner = PlannerController(2, seed=0, config=PlannerConfig(time_limit=1e-6, retry_every=5))
    success, collided, layers = _run(env, planner, scenario, max_steps=80)
    d = planner.diagnostics()
    assert not collided and not success
    assert layers == {"mpc-hold"}
    assert d["planning_calls"] == 16 and d["planning_failures"] == 16  # every 5th of 80 steps, none found
    assert d["planning_failures_timeout"] == 16
    assert d["mpc_steps"] == 80


def test_planning_time_per_call_is_reported_in_the_evaluation_summary():
    from arl.shared.runs.evaluation import evaluate

    scenario = kind_suite("2d", ["blocker"], 1, seed=1, distribution="narrow")[0]
    planner = PlannerController(2, seed=0, config=PlannerConfig(replan_every=20))
    summary = evaluate(planner, [scenario], stage="2d")["summary"]
    assert summary["planning_calls"] == len(planner.planning_ms) >= 1
    assert 0.0 < summary["planning_ms_median"] <= summary["planning_ms_p95"]
    assert summary["planning_ms_p95"] <= max(planner.planning_ms)
    assert summary["planning_ms_median"] < 1e3 * (planner.config.time_limit + 1.0)


def test_without_ompl_the_planner_is_a_one_line_error_naming_the_fix(monkeypatch, capsys):
    from arl.shared.cli import main

    monkeypatch.setitem(sys.modules, "ompl", None)  # import ompl now raises ImportError
    with pytest.raises(ToolkitError, match=r"pip install 'arl-toolkit\[planner\]'"):
        make_controller("planner", 2)
    assert main(["evaluate", "--controller", "planner", "--episodes", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("arl: error: ") and "ompl" in err[0]


def test_the_planners_arm_comes_from_the_stage_spec_alone():
    """Per-segment radii and the floor are StageSpec fields: shared/ reads no stage module for them."""
    from arl.shared.world.stages import get_stage
    from arl.stage2_3d.kinematics import FLOOR, link_radii

    flat, kuka = arm_geometry(get_stage("2d")), arm_geometry(get_stage("3d"))
    assert flat.floor is None and np.all(flat.radii == get_stage("2d").link_radius)
    assert kuka.floor == FLOOR
    np.testing.assert_array_equal(kuka.radii, link_radii())

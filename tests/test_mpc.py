"""Tests for shared/mpc.py: the receding-horizon MPC of the end effector (eq. 7).

The closed loops integrate the point the way the stages use the command:
p <- p + v_cmd * dt, and the next measured velocity is v_cmd.
"""

import cvxpy as cp
import numpy as np
import pytest
from arl.shared.control.mpc import MPCController, PointMPCConfig, mpc_step_diagnostics
from arl.shared.control.mpc_model import point_model, riccati_terminal_weight, speed_polytope

LOW2, HIGH2 = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
SPEED_TOL = 1e-6


def make_mpc(dim=2, **overrides):
    return MPCController(PointMPCConfig(**overrides), dim, -np.ones(dim), np.ones(dim))


def closed_loop(controller, start, goal, obstacles=(), steps=100):
    """Run p <- p + command * dt with constant-velocity obstacles.

    obstacles: list of (centre, velocity, radius). Returns final position,
    the commanded speeds, the smallest clearance ||p - o|| - radius and the results.
    """
    dt = controller.config.dt
    p, v = np.array(start, float), np.zeros(len(start))
    obstacles = [(np.array(o, float), np.array(ov, float), r) for o, ov, r in obstacles]
    speeds, results, clearance = [], [], np.inf
    for _ in range(steps):
        result = controller.solve(p, v, goal, obstacles)
        v = result.command
        p = p + v * dt
        obstacles = [(o + ov * dt, ov, r) for o, ov, r in obstacles]
        for o, _, r in obstacles:
            clearance = min(clearance, np.linalg.norm(p - o) - r)
        speeds.append(np.linalg.norm(v))
        results.append(result)
    return p, np.array(speeds), clearance, results


def greedy_closed_loop(start, goal, obstacles, config, steps=100, gain=2.0):
    """Straight-line proportional control v = clip(gain * (goal - p)); ignores obstacles."""
    p = np.array(start, float)
    obstacles = [(np.array(o, float), np.array(ov, float), r) for o, ov, r in obstacles]
    clearance = np.inf
    for _ in range(steps):
        v = gain * (goal - p)
        speed = np.linalg.norm(v)
        if speed > config.speed_limit:
            v *= config.speed_limit / speed
        p = p + v * config.dt
        obstacles = [(o + ov * config.dt, ov, r) for o, ov, r in obstacles]
        for o, _, r in obstacles:
            clearance = min(clearance, np.linalg.norm(p - o) - r)
    return p, clearance


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("model", ["double_integrator", "single_integrator"])
def test_problem_is_built_once_as_dpp(dim, model):
    mpc = make_mpc(dim, point_dynamics=model)
    assert mpc.problem.is_dpp()
    # The stricter check cvxpy runs on its QP path (quad_form_dpp="qp").
    assert mpc.problem.is_dpp("dcp", quad_form_dpp="qp")
    problem = mpc.problem
    mpc.solve(np.zeros(dim), np.zeros(dim), np.full(dim, 0.2), [])
    mpc.solve(np.zeros(dim), np.zeros(dim), np.full(dim, 0.3), [])
    assert mpc.problem is problem


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("model", ["double_integrator", "single_integrator"])
def test_closed_loop_converges_to_reference_within_speed_limit(dim, model):
    mpc = make_mpc(dim, point_dynamics=model)
    goal = np.array([0.35, -0.25, 0.3])[:dim]
    p, speeds, _, results = closed_loop(mpc, np.zeros(dim), goal, steps=100)
    assert np.linalg.norm(p - goal) < 0.01
    assert speeds.max() <= mpc.config.speed_limit + SPEED_TOL
    assert speeds.max() > 0.8 * mpc.config.speed_limit  # it does use the speed it has
    assert mpc.fallbacks == 0
    assert all(r.status == "optimal" for r in results)
    assert mpc.steps == 100 and len(mpc.solve_times_ms) == 100


def test_static_obstacle_on_the_line_is_avoided_where_p_control_collides():
    config = PointMPCConfig()
    start, goal = np.array([-0.4, 0.0]), np.array([0.4, 0.0])
    obstacle = [((0.0, 0.0), (0.0, 0.0), 0.1)]  # centred on the start-goal segment

    _, greedy_clearance = greedy_closed_loop(start, goal, obstacle, config)
    assert greedy_clearance < 0.0

    mpc = MPCController(config, 2, LOW2, HIGH2)
    p, speeds, clearance, results = closed_loop(mpc, start, goal, obstacle, steps=120)
    assert clearance > 0.0
    assert np.linalg.norm(p - goal) < 0.02
    assert speeds.max() <= config.speed_limit + SPEED_TOL
    assert max(r.active_obstacles for r in results) == 1
    assert mpc.fallbacks == 0


def test_moving_obstacle_crossing_the_path_is_avoided():
    config = PointMPCConfig()
    start, goal = np.array([-0.4, 0.0]), np.array([0.4, 0.0])
    # Reaches the start-goal line when the straight-line controller does.
    obstacle = [((0.0, -0.2), (0.0, 0.25), 0.1)]

    _, greedy_clearance = greedy_closed_loop(start, goal, obstacle, config)
    assert greedy_clearance < 0.0

    mpc = MPCController(config, 2, LOW2, HIGH2)
    p, speeds, clearance, _ = closed_loop(mpc, start, goal, obstacle, steps=120)
    assert clearance > 0.0
    assert np.linalg.norm(p - goal) < 0.02
    assert speeds.max() <= config.speed_limit + SPEED_TOL


def assert_braking(result, config, previous_speed):
    assert result.fallback
    assert np.all(np.isfinite(result.command))
    speed = np.linalg.norm(result.command)
    assert speed <= config.speed_limit + SPEED_TOL
    assert speed <= max(previous_speed - config.accel_limit * config.dt, 0.0) + SPEED_TOL


def test_solver_error_falls_back_to_braking(monkeypatch):
    mpc = make_mpc(2)
    velocity = np.array([0.3, 0.2])

    def broken_solve(*args, **kwargs):
        raise cp.SolverError("forced failure")

    monkeypatch.setattr(mpc.problem, "solve", broken_solve)
    result = mpc.solve(np.zeros(2), velocity, np.array([0.5, 0.5]), [])
    assert_braking(result, mpc.config, np.linalg.norm(velocity))
    assert result.status == "solver_error"
    assert mpc.fallbacks == 1
    assert "forced failure" in mpc.last_error

    monkeypatch.undo()  # the controller recovers on the next step
    result = mpc.solve(np.zeros(2), velocity, np.array([0.5, 0.5]), [])
    assert not result.fallback and result.status == "optimal"


def test_start_outside_hard_workspace_falls_back_instead_of_raising():
    mpc = make_mpc(2)
    velocity = np.array([0.4, 0.0])
    result = mpc.solve(np.array([1.5, 0.0]), velocity, np.zeros(2), [])
    assert result.status != "optimal"
    assert_braking(result, mpc.config, np.linalg.norm(velocity))
    assert mpc.fallbacks == 1


def test_nan_input_falls_back_with_a_finite_command():
    mpc = make_mpc(3)
    result = mpc.solve(np.array([np.nan, 0.0, 0.0]), np.zeros(3), np.zeros(3), [])
    assert result.status == "invalid_input"
    assert_braking(result, mpc.config, 0.0)
    obstacle = [(np.array([0.2, np.nan, 0.0]), np.zeros(3), 0.1)]
    result = mpc.solve(np.zeros(3), np.zeros(3), np.ones(3) * 0.1, obstacle)
    assert result.fallback and mpc.fallbacks == 2


def test_wrong_shapes_raise_a_clear_error():
    mpc = make_mpc(2)
    with pytest.raises(ValueError, match=r"shape \(2,\)"):
        mpc.solve(np.zeros(3), np.zeros(2), np.zeros(2), [])
    with pytest.raises(ValueError, match="obstacles"):
        mpc.solve(np.zeros(2), np.zeros(2), np.zeros(2), [(np.zeros(3), np.zeros(3), 0.1)])


def test_clarabel_solver_option_matches_osqp():
    start, goal = np.array([-0.4, 0.0]), np.array([0.4, 0.1])
    obstacle = [((0.0, 0.0), (0.0, 0.0), 0.1)]
    osqp_mpc = MPCController(PointMPCConfig(), 2, LOW2, HIGH2)
    clarabel_mpc = MPCController(PointMPCConfig(solver="CLARABEL"), 2, LOW2, HIGH2)
    first_osqp = osqp_mpc.solve(start, np.zeros(2), goal, obstacle)
    first_clarabel = clarabel_mpc.solve(start, np.zeros(2), goal, obstacle)
    assert first_clarabel.status == "optimal"
    np.testing.assert_allclose(first_clarabel.command, first_osqp.command, atol=0.02)

    clarabel_mpc.reset()
    p, _, clearance, _ = closed_loop(clarabel_mpc, start, goal, obstacle, steps=120)
    assert clarabel_mpc.fallbacks == 0
    assert clearance > 0.0 and np.linalg.norm(p - goal) < 0.02


def test_more_obstacles_than_slots_uses_the_nearest():
    near = [((0.15, 0.0), (0.0, 0.0), 0.1), ((0.0, -0.3), (0.0, 0.1), 0.05)]
    far = [((0.9, 0.9), (0.0, 0.0), 0.05), ((-0.9, 0.8), (0.0, 0.0), 0.05)]
    goal = np.array([0.5, 0.0])
    crowded = make_mpc(2, max_obstacles=2).solve(np.zeros(2), np.zeros(2), goal, far + near)
    nearest = make_mpc(2, max_obstacles=2).solve(np.zeros(2), np.zeros(2), goal, near)
    assert crowded.status == "optimal"
    np.testing.assert_allclose(crowded.predicted, nearest.predicted, atol=1e-6)


def test_arrays_and_triples_give_the_same_plan():
    obstacles = [((0.2, 0.05), (0.0, -0.1), 0.1), ((-0.3, 0.3), (0.1, 0.0), 0.05)]
    as_arrays = tuple(np.array([o[i] for o in obstacles], float) for i in range(3))
    a = make_mpc(2).solve(np.zeros(2), np.zeros(2), np.array([0.5, 0.0]), obstacles)
    b = make_mpc(2).solve(np.zeros(2), np.zeros(2), np.array([0.5, 0.0]), as_arrays)
    np.testing.assert_allclose(a.predicted, b.predicted, atol=1e-6)


def test_result_shapes_and_diagnostics():
    mpc = make_mpc(3, horizon=12)
    result = mpc.solve(np.zeros(3), np.zeros(3), np.full(3, 0.2), [])
    assert result.command.shape == (3,)
    assert result.predicted.shape == (13, 3)
    np.testing.assert_allclose(result.predicted[0], np.zeros(3), atol=1e-6)
    info = mpc_step_diagnostics(result)
    assert set(info) == {
        "mpc_solve_ms", "mpc_status", "mpc_active_obstacles", "mpc_slack", "mpc_fallback"
    }
    assert info["mpc_status"] == "optimal" and info["mpc_fallback"] is False
    assert info["mpc_solve_ms"] > 0.0


@pytest.mark.parametrize("model", ["double_integrator", "single_integrator"])
def test_riccati_terminal_weight_solves_the_dare(model):
    ad, bd = point_model(model, 2, 0.05)
    q = np.zeros((ad.shape[0],) * 2)
    q[:2, :2] = 10.0 * np.eye(2)
    r = 0.01 * np.eye(2)
    p = riccati_terminal_weight(ad, bd, q, r)
    gain = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    residual = ad.T @ p @ ad - ad.T @ p @ bd @ gain + q - p
    assert np.abs(residual).max() < 1e-8 * np.abs(p).max()
    assert np.all(np.linalg.eigvalsh(p) > 0.0)


def test_double_integrator_model_is_exact_zoh():
    ad, bd = point_model("double_integrator", 1, 0.1)
    np.testing.assert_allclose(ad, [[1.0, 0.1], [0.0, 1.0]])
    np.testing.assert_allclose(bd, [[0.005], [0.1]])


@pytest.mark.parametrize("dim", [2, 3])
def test_speed_polytope_is_inscribed_in_the_speed_ball(dim):
    rows = speed_polytope(dim)
    directions = np.random.default_rng(0).normal(size=(5000, dim))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    # Largest feasible speed along u is 1 / max_i |d_i . u|: never above the limit...
    largest = 1.0 / np.abs(directions @ rows.T).max(axis=1)
    assert largest.max() <= 1.0 + 1e-9
    # ...and not far below it.
    assert largest.min() > (0.97 if dim == 2 else 0.88)


# -- settings (shared/control/config.py) ---------------------------------------------------------
@pytest.mark.parametrize("cls, field, value", [
    ("arm", "horizon", 0), ("arm", "obstacle_margin", -0.01), ("point", "q_track", -1.0),
    ("arm", "joint_effort", -0.1), ("point", "r_smooth", -1.0), ("point", "speed_limit", 0.0),
    ("arm", "joint_rate_limit", 0.0), ("arm", "slack_penalty", 0.0), ("point", "dt", 0.0), ("arm", "model", "pointy"),
    ("point", "model", "arm"), ("arm", "solver_options", {"eps_abs": 0.0}), ("arm", "solver_options", {"polish": True}),
])
def test_a_setting_that_cannot_work_is_refused_naming_its_field(cls, field, value):
    from arl.shared.control.config import ArmMPCConfig
    from arl.shared.errors import ToolkitError

    with pytest.raises(ToolkitError, match=rf"^{field}[ .]") as error:
        (ArmMPCConfig if cls == "arm" else PointMPCConfig)(**{field: value})
    assert "\n" not in str(error.value)


def test_a_bad_setting_in_a_config_file_names_its_dotted_key():
    from arl.shared.config import config_from_dict
    from arl.shared.control.config import HybridConfig
    from arl.shared.errors import ToolkitError

    with pytest.raises(ToolkitError, match=r"mpc\.horizon must be at least 1"):
        config_from_dict(HybridConfig, {"mpc": {"horizon": 0}}, "run.json")
    with pytest.raises(ToolkitError, match=r"mpc_role must be one of filter, switch"):
        config_from_dict(HybridConfig, {"mpc_role": "sometimes"})


def test_the_whole_arm_model_is_the_default_and_the_point_model_a_named_choice():
    from arl.shared.config import config_from_dict, config_to_dict
    from arl.shared.control.config import ArmMPCConfig, HybridConfig, point_mpc_config

    assert HybridConfig().mpc.model == "arm" and isinstance(HybridConfig().mpc, ArmMPCConfig)
    assert point_mpc_config().model == "point"
    point = config_from_dict(HybridConfig, {"mpc": {"model": "point", "horizon": 5}})
    assert isinstance(point.mpc, PointMPCConfig) and point.mpc.model == "point" and point.mpc.horizon == 5
    assert config_from_dict(HybridConfig, config_to_dict(point)) == point
    assert config_to_dict(HybridConfig())["mpc"]["solver_options"]["eps_abs"] == 1e-3


@pytest.mark.parametrize("dynamics", ["double_integrator", "single_integrator"])
def test_point_model_with_a_one_step_horizon_still_solves(dynamics):
    mpc = make_mpc(2, point_dynamics=dynamics, horizon=1)
    assert mpc.solve(np.zeros(2), np.zeros(2), np.array([0.3, 0.1]), []).status == "optimal"

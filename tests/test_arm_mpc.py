"""Tests for shared/control/arm_mpc.py: the whole-arm joint-space MPC (eq. 7) and its OSQP fast path."""

import cvxpy as cp
import numpy as np
import pytest
from arl.shared.control.arm_mpc import ArmMPC, braking_joint_rates
from arl.shared.control.config import ArmMPCConfig, osqp_settings
from arl.shared.control.hybrid import EnvMPC, _pair_count
from arl.shared.control.osqp_layer import ParametricOSQP
from arl.shared.errors import ToolkitError
from arl.shared.task.env import ArmReachEnv
from arl.shared.task.scenario import ObstacleSpec, Scenario
from arl.shared.world.contract import LinkDistances, ObstacleState
from arl.shared.world.stages import get_stage


def collision_course(stage: str, speed: float = 0.2, distance: float = 0.45, max_steps: int = 80) -> Scenario:
    """The default start pose at rest and a ball flying at the middle of its middle link.

    The goal is 0.1 m from the start, so the arm has little reason to move
    unless the ball makes it.
    """
    spec = get_stage(stage)
    q0 = np.asarray(spec.default_start_joints)
    points = spec.link_points(q0)
    a, b = points[len(points) // 2 - 1], points[len(points) // 2]
    link = (b - a) / np.linalg.norm(b - a)
    normal = np.array([-link[1], link[0]]) if spec.dim == 2 else np.cross(link, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    start = 0.5 * (a + b) + distance * normal
    goal = points[-1] + 0.1 * np.eye(spec.dim)[0 if spec.dim == 2 else 2]
    return Scenario("collision-course-01", stage, tuple(goal), start_joints=tuple(q0), max_steps=max_steps,
                    obstacles=(ObstacleSpec(tuple(start), 0.08, tuple(-speed * normal)),))


def station_keeping(env: ArmReachEnv, scenario: Scenario, controller, steps: int = 60):
    """Run ``controller(env, reference) -> action`` holding the start EE position; returns (collided, min clearance)."""
    env.reset(options={"scenario": scenario})
    reference = env.world.ee_position.copy()
    collided, clearance = False, np.inf
    for _ in range(steps):
        _, _, terminated, _, info = env.step(controller(env, reference))
        collided |= info["collision"]
        clearance = min(clearance, info["clearance"])
        if terminated:
            break
    return collided, clearance


def arm_mpc_for(env: ArmReachEnv, **overrides) -> ArmMPC:
    world = env.world
    low, high = world.joint_limits
    cfg = ArmMPCConfig(**{"dt": world.control_period, **overrides})
    return ArmMPC(cfg, world.n_joints, env.dim, low, high, world.joint_rate_limits,
                  pairs=min(cfg.link_pairs, _pair_count(world, cfg.max_obstacles, env.dim)))


@pytest.fixture(scope="module")
def env2d():
    env = ArmReachEnv("2d")
    yield env
    env.close()


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_mpc_alone_dodges_an_obstacle_on_collision_course_where_hold_collides(stage):
    env = ArmReachEnv(stage)
    scenario = collision_course(stage)
    held, _ = station_keeping(env, scenario, lambda env, reference: np.zeros(env.dim, dtype=np.float32))
    assert held
    mpc = EnvMPC(ArmMPCConfig())
    collided, clearance = station_keeping(env, scenario, mpc.command)
    assert not collided and clearance > 0.0
    assert mpc.fallbacks == 0 and mpc.steps > 20
    env.close()


def test_problem_is_dpp_and_built_once(env2d, monkeypatch):
    mpc = arm_mpc_for(env2d)
    assert mpc.problem.is_dpp() and mpc.problem.is_dpp("dcp", quad_form_dpp="qp")
    env2d.reset(options={"scenario": collision_course("2d")})
    world = env2d.world

    def no_canonicalisation(*args, **kwargs):  # the fast path never goes through problem.solve
        raise AssertionError("problem.solve called")

    monkeypatch.setattr(mpc.problem, "solve", no_canonicalisation)
    problem, solver = mpc.problem, mpc.fast.solver
    for _ in range(3):
        result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env2d.goal,
                           world.obstacles, world.link_distances)
        assert result.status == "solved" and not result.fallback
    assert mpc.problem is problem and mpc.fast.solver is solver


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_fast_path_solution_equals_cvxpys_own_solve_on_the_same_data(stage):
    env = ArmReachEnv(stage)
    env.reset(options={"scenario": collision_course(stage, distance=0.2)})
    world = env.world
    mpc = arm_mpc_for(env, solver_options={"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 200_000})
    result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env.goal,
                       world.obstacles, world.link_distances)
    assert result.status == "solved"
    assert np.any(mpc.last_rows[1] > -1.0), "some distance constraint is switched on"
    fast_rates = mpc.planned_rates().copy()
    mpc.fast.sync()
    mpc.problem.solve(solver=cp.CLARABEL)
    assert mpc.problem.status == cp.OPTIMAL
    np.testing.assert_allclose(fast_rates, mpc.rates.value, atol=1e-5)
    # the data itself: the same objective value at the same point
    data = mpc.fast.data()
    x = mpc.fast.x
    osqp_objective = 0.5 * x @ (data["P"] + data["P"].T - np.diag(data["P"].diagonal())) @ x + data["q"] @ x
    assert osqp_objective == pytest.approx(mpc.problem.value, rel=1e-5, abs=1e-6)
    env.close()


def test_two_sided_bounds_become_one_osqp_row():
    x = cp.Variable(3)
    low, high = cp.Parameter(3), cp.Parameter(3)
    problem = cp.Problem(cp.Minimize(cp.sum_squares(x - np.array([2.0, -2.0, 0.1]))), [x >= low, x <= high])
    fast = ParametricOSQP(problem, eps_abs=1e-9, eps_rel=1e-9, polishing=True)
    # cvxpy writes 3 + 3 inequality rows (and 3 equalities for sum_squares' argument)
    assert fast.rows_merged == 3 and fast.n_con == 3 + 3
    fast.set(low, -np.ones(3))
    fast.set(high, np.ones(3))
    assert fast.solve() == "solved"
    np.testing.assert_allclose(fast.value(x), [1.0, -1.0, 0.1], atol=1e-6)


def test_start_inside_an_obstacle_still_solves_with_slack(env2d):
    spec = get_stage("2d")
    q0 = np.asarray(spec.default_start_joints)
    elbow = spec.link_points(q0)[1]
    scenario = Scenario("inside-01", "2d", (0.3, 0.9), start_joints=tuple(q0),
                        obstacles=(ObstacleSpec(tuple(elbow + np.array([0.05, 0.0])), 0.06, (0.0, 0.0)),))
    env2d.reset(options={"scenario": scenario})
    world = env2d.world
    assert world.clearance() < 0.0
    mpc = arm_mpc_for(env2d)
    result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env2d.goal,
                       world.obstacles, world.link_distances)
    assert result.status == "solved" and not result.fallback and result.slack > 0.0


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_a_failing_solver_is_counted_and_the_braking_fallback_keeps_the_arm_clear(stage):
    env = ArmReachEnv(stage)
    mpc = EnvMPC(ArmMPCConfig(solver_options={"max_iter": 1}))  # OSQP cannot solve in one iteration: it falls back
    collided, clearance = station_keeping(env, collision_course(stage), mpc.command)
    assert mpc.fallbacks == mpc.steps > 0
    assert mpc.last.status != "solved" and mpc.last.fallback
    assert not collided and clearance > 0.0
    env.close()


@pytest.mark.parametrize("on_infeasible", ["brake", "clarabel"])
def test_a_qp_osqp_calls_infeasible_brakes_or_is_solved_by_clarabel_on_this_steps_data(env2d, on_infeasible, monkeypatch):
    env2d.reset(options={"scenario": collision_course("2d")})
    world = env2d.world
    step = (world.joint_positions, world.ee_position, world.ee_jacobian(), env2d.goal, world.obstacles,
            world.link_distances)
    plain = arm_mpc_for(env2d).solve(*step)      # what OSQP makes of this step's QP from a new workspace
    mpc = arm_mpc_for(env2d, solver_options={"on_infeasible": on_infeasible})
    real_solve = mpc.fast.solve
    verdicts = iter(["primal infeasible"])   # OSQP's first verdict; then the workspace's own
    monkeypatch.setattr(mpc.fast, "solve", lambda: next(verdicts, None) or real_solve())
    result = mpc.solve(*step)
    if on_infeasible == "brake":
        assert result.fallback and result.status == "primal infeasible" and mpc.fallbacks == 1
        assert mpc.resolves == 0 and not result.resolved
    else:   # solved by CLARABEL: this step's QP, not the one the workspace was built with
        assert not result.fallback and result.status == "solved" and mpc.fallbacks == 0
        assert mpc.resolves == 1 and result.resolved
        assert np.allclose(result.joint_rates, plain.joint_rates, atol=1e-2), (result.joint_rates, plain.joint_rates)
        assert np.abs(result.joint_rates).max() > 1e-3   # the arm moves (the step's goal is 0.1 m away)


def test_on_infeasible_is_checked_never_reaches_osqp_and_is_counted_only_where_it_resolves():
    with pytest.raises(ToolkitError, match="solver_options.on_infeasible") as error:
        ArmMPCConfig(solver_options={"on_infeasible": "ignore"})
    assert "brake, clarabel" in str(error.value) and "\n" not in str(error.value)
    config = ArmMPCConfig(solver_options={"on_infeasible": "clarabel", "max_iter": 50})
    assert config.solver_options["eps_abs"] == 1e-3   # the other defaults stay
    assert "on_infeasible" not in osqp_settings(config.solver_options)
    assert osqp_settings(config.solver_options)["max_iter"] == 50
    assert ArmMPCConfig().solver_options["on_infeasible"] == "brake"
    assert "mpc_resolves" not in EnvMPC(ArmMPCConfig()).diagnostics()
    assert EnvMPC(config).diagnostics()["mpc_resolves"] == 0


def test_non_finite_input_falls_back_without_raising(env2d):
    env2d.reset(options={"scenario": collision_course("2d")})
    world = env2d.world
    mpc = arm_mpc_for(env2d)
    bad = ObstacleState(np.array([[np.nan, 0.0]]), np.zeros((1, 2)), np.array([0.1]))
    result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env2d.goal, bad,
                       world.link_distances)
    assert result.fallback and result.status == "invalid_input" and np.all(np.isfinite(result.joint_rates))
    q = world.joint_positions
    q[0] = np.nan
    result = mpc.solve(q, world.ee_position, world.ee_jacobian(), env2d.goal, world.obstacles, world.link_distances)
    assert result.fallback and mpc.fallbacks == 2
    result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env2d.goal, world.obstacles,
                       world.link_distances)
    assert not result.fallback  # and it recovers


def test_braking_backs_near_links_away_within_the_rate_limits():
    # one link point 1 cm from an obstacle approaching it along -x; the point moves with joint 0
    distances = LinkDistances(distance=np.array([0.01]), normal=np.array([[1.0, 0.0]]),
                              point=np.array([[0.5, 0.0]]), jacobian=np.array([[[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]]),
                              link=np.array([1]), obstacle=np.array([0]))
    obstacles = ObstacleState(np.array([[0.4, 0.0]]), np.array([[0.2, 0.0]]), np.array([0.09]))
    rates = braking_joint_rates(distances, obstacles, margin=0.03, rate_limits=np.full(3, 0.05))
    assert rates[0] > 0.0 and np.all(np.abs(rates) <= 0.05 + 1e-12)
    assert np.allclose(braking_joint_rates(None, None, 0.03, np.ones(3)), 0.0)


def test_braking_holds_a_joint_at_its_limit_and_backs_away_with_the_others():
    # the link point backs away along +x through joint 0 (gain 1) or, twice as fast, joint 1 (gain 2);
    # joint 1 sits at its upper limit, so it can only stay or fold back
    distances = LinkDistances(distance=np.array([0.01]), normal=np.array([[1.0, 0.0]]),
                              point=np.array([[0.5, 0.0]]), jacobian=np.array([[[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]]]),
                              link=np.array([1]), obstacle=np.array([-1]))
    limits = np.full(3, 2.0)
    free = braking_joint_rates(distances, None, margin=0.03, rate_limits=limits)
    assert free[1] > free[0] > 0.0                         # without room: mostly the blocked joint
    room = (np.full(3, -2.0), np.array([2.0, 0.0, 2.0]))
    held = braking_joint_rates(distances, None, margin=0.03, rate_limits=limits, room=room)
    assert held[1] == 0.0 and held[0] > 0.0
    speed = lambda rates: float(distances.distance_jacobian()[0] @ rates)  # noqa: E731
    clipped = np.clip(free, *room)                          # what the world would make of the free rates
    assert speed(held) > 2.0 * speed(clipped) and np.all(np.abs(held) <= limits)


def test_a_fallback_at_a_joint_limit_backs_away_with_the_joints_that_can_move(env2d, monkeypatch):
    env2d.reset(options={"scenario": collision_course("2d")})
    world = env2d.world
    mpc = arm_mpc_for(env2d)
    low, high = world.joint_limits
    joints = np.array([0.3, high[1], -0.5])          # the elbow folded against its upper limit
    # the obstacle 1 cm from the forearm's middle, on the side the elbow would have to fold further toward
    distances = LinkDistances(distance=np.array([0.01]), normal=np.array([[0.0, 1.0]]),
                              point=np.array([[0.5, 0.2]]), jacobian=np.array([[[0.3, 0.6, 0.1], [0.5, 1.0, 0.2]]]),
                              link=np.array([1]), obstacle=np.array([0]))
    obstacles = ObstacleState(np.array([[0.5, 0.1]]), np.zeros((1, 2)), np.array([0.09]))
    monkeypatch.setattr(mpc.fast, "solve", lambda: "primal infeasible")
    result = mpc.solve(joints, world.ee_position, world.ee_jacobian(), env2d.goal, obstacles, lambda o: distances)
    room_low, room_high = mpc.rate_room(joints)
    assert result.fallback and room_high[1] == 0.0
    assert np.all(result.joint_rates >= room_low - 1e-12) and np.all(result.joint_rates <= room_high + 1e-12)
    assert float(distances.distance_jacobian()[0] @ result.joint_rates) > 0.1   # still backs away (m/s)


def test_rates_respect_joint_rate_and_ee_speed_limits(env2d):
    env2d.reset(options={"scenario": collision_course("2d")})
    world = env2d.world
    mpc = arm_mpc_for(env2d, joint_rate_limit=0.5)
    far_goal = np.array([-0.9, -0.5])
    for _ in range(5):
        result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), far_goal,
                           world.obstacles, world.link_distances)
        assert np.all(np.abs(result.joint_rates) <= 0.5 + 1e-6)
        assert np.linalg.norm(world.ee_jacobian() @ result.joint_rates) <= mpc.config.speed_limit + 1e-3


def _solve_at(mpc, env, **kwargs):
    world = env.world
    return mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env.goal, world.obstacles,
                     world.link_distances, **kwargs)


@pytest.mark.parametrize("stage", ["2d", "3d"])
def test_a_controller_built_like_an_earlier_one_shares_its_canonicalisation_and_solves_the_same(stage, monkeypatch):
    from arl.shared.control import arm_mpc

    env = ArmReachEnv(stage)
    env.reset(options={"scenario": collision_course(stage, distance=0.2)})
    monkeypatch.setattr(arm_mpc, "_PROBLEMS", {})
    fresh = arm_mpc_for(env)
    again = arm_mpc_for(env)
    assert again.problem is fresh.problem and again.fast is not fresh.fast
    assert again.fast.solver is not fresh.fast.solver and again.fast.theta is not fresh.fast.theta
    monkeypatch.setattr(arm_mpc, "_PROBLEMS", {})
    unshared = arm_mpc_for(env)
    assert unshared.problem is not fresh.problem
    for _ in range(3):   # the same answers, step after step (warm starts included), as a newly built one
        a, b, c = _solve_at(fresh, env), _solve_at(again, env), _solve_at(unshared, env)
        np.testing.assert_array_equal(a.joint_rates, b.joint_rates)
        np.testing.assert_array_equal(a.joint_rates, c.joint_rates)
        env.command_joint_rates(a.joint_rates)
        env.step(env.action_from_command(a.ee_velocity))
    env.close()


def test_free_space_plan_is_followed_between_solves_and_every_step_is_solved_near_an_obstacle(env2d):
    far = Scenario("far", "2d", (0.2, 1.1), start_joints=(0.3, 1.0, 0.8), max_steps=50,
                   obstacles=(ObstacleSpec((-1.2, -1.2), 0.05, (0.0, 0.0)),))
    env2d.reset(options={"scenario": far})
    world = env2d.world
    assert world.clearance() > 0.5
    mpc = arm_mpc_for(env2d, free_replan_every=4)
    statuses = []
    for _ in range(8):
        result = _solve_at(mpc, env2d, clearance=world.clearance(), target=env2d.goal)
        statuses.append(result.status)
        if result.status == "solved":
            plan = mpc.planned_rates().copy()
            solved_at = len(statuses) - 1
        else:   # a followed step executes the plan's next rates, within the rate and EE speed limits
            planned = plan[len(statuses) - 1 - solved_at]
            assert np.all(np.abs(result.joint_rates) <= mpc.rate_limits + 1e-12)
            assert np.linalg.norm(world.ee_jacobian() @ result.joint_rates) <= mpc.config.speed_limit + 1e-9
            assert np.dot(result.joint_rates, planned) > 0.0
        env2d.command_joint_rates(result.joint_rates)
        env2d.step(env2d.action_from_command(result.ee_velocity))
    assert statuses == ["solved"] + ["followed_plan"] * 3 + ["solved"] + ["followed_plan"] * 3
    assert mpc.plan_steps == 6 and mpc.steps == 2
    # without the clearance (or the target) every call solves, as does a changed target
    mpc.reseed(world.joint_velocities)
    assert [_solve_at(mpc, env2d).status for _ in range(3)] == ["solved"] * 3
    _solve_at(mpc, env2d, clearance=world.clearance(), target=env2d.goal)
    assert _solve_at(mpc, env2d, clearance=world.clearance(), target=env2d.goal + 0.01).status == "solved"
    # near an obstacle (within influence distance): every step solves
    env2d.reset(options={"scenario": collision_course("2d", distance=0.2)})
    near = arm_mpc_for(env2d, free_replan_every=4)
    for _ in range(3):
        result = _solve_at(near, env2d, clearance=env2d.world.clearance(), target=env2d.goal)
        assert result.status == "solved" and near.obstacle_near
    assert near.plan_steps == 0


def test_free_replan_settings_are_checked_and_training_alone_uses_the_hybrids_setting():
    from dataclasses import replace

    from arl.shared.control.config import HybridConfig
    from arl.shared.errors import ToolkitError
    from arl.shared.runs.config import make_preset
    from arl.shared.runs.vector_env import options_for

    with pytest.raises(ToolkitError, match="free_replan_every"):
        ArmMPCConfig(free_replan_every=0)
    with pytest.raises(ToolkitError, match="train_free_replan_every"):
        HybridConfig(train_free_replan_every=0)
    config = make_preset("quick", "ppo-smdp-mpc", "3d")
    config = replace(config, hybrid=replace(config.hybrid, train_low_level="mpc", train_free_replan_every=7))
    assert options_for(config, training=True).low_level.config.mpc.free_replan_every == 7
    assert options_for(config, training=False).low_level.config.mpc.free_replan_every == 1


def test_with_a_follow_clearance_a_plan_near_an_obstacle_is_followed_while_it_moves_as_predicted(env2d):
    env2d.reset(options={"scenario": collision_course("2d", distance=0.35)})
    world = env2d.world
    assert 0.1 < world.clearance() < 0.3
    mpc = arm_mpc_for(env2d, free_replan_every=4, follow_clearance=0.1)

    def step(obstacles=None):
        result = mpc.solve(world.joint_positions, world.ee_position, world.ee_jacobian(), env2d.goal,
                           world.obstacles if obstacles is None else obstacles, world.link_distances,
                           clearance=world.clearance(), target=env2d.goal)
        env2d.command_joint_rates(result.joint_rates)
        env2d.step(env2d.action_from_command(result.ee_velocity))
        return result.status

    assert step() == "solved" and mpc.obstacle_near
    assert step() == "followed_plan"
    now = world.obstacles   # the ball changes its velocity: the plan's prediction is wrong, solve again
    assert step(ObstacleState(now.positions, 2.0 * now.velocities, now.radii)) == "solved"
    with pytest.raises(ToolkitError, match="follow_clearance"):
        ArmMPCConfig(follow_clearance=0.01)

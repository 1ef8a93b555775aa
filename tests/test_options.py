"""Tests of shared/options.py: macro-actions, durations, early termination, eq. (6)."""

import gymnasium as gym
import numpy as np
import pytest
from arl.shared.control.options import (
    AVOID_OBSTACLE,
    MOVE_TO_CONFIGURATION,
    MOVE_TO_WAYPOINT,
    OptionExecutor,
    OptionsConfig,
    OptionsWrapper,
    avoid_obstacle_target,
)
from arl.shared.runs.agents import SMDPController
from arl.shared.task.env import ArmReachEnv, EnvConfig
from arl.shared.task.scenario import ObstacleSpec, Scenario

EE_START = np.array([0.4332, 0.7921])  # end effector at the 2D stage's default start joints
OPEN = Scenario(name="open-test", stage="2d", goal=(0.0, 0.6))
BLOCKED = Scenario(name="blocked-test", stage="2d", goal=(0.0, 0.6),
                   obstacles=(ObstacleSpec((0.22, 0.70), 0.05, (0.0, 0.0)),))


class RecordRewards(gym.Wrapper):
    """Keeps the primitive rewards the options wrapper sees."""

    def __init__(self, env):
        super().__init__(env)
        self.rewards = []

    def step(self, action):
        out = self.env.step(action)
        self.rewards.append(out[1])
        return out


def make(config: OptionsConfig, scenario=OPEN):
    inner = RecordRewards(ArmReachEnv("2d", EnvConfig()))
    env = OptionsWrapper(inner, config)
    env.reset(seed=0, options={"scenario": scenario})
    return env, inner


def test_macro_action_runs_the_requested_duration():
    env, inner = make(OptionsConfig(max_duration=8))
    _, _, term, trunc, info = env.step(np.array([MOVE_TO_WAYPOINT, 0.0, 0.0, 5.0]))
    assert info["duration"] == 5 and info["primitive_steps"] == 5 and len(inner.rewards) == 5
    assert info["ended_by"] == "duration" and not (term or trunc)
    _, _, _, _, info = env.step(np.array([MOVE_TO_WAYPOINT, 0.0, 0.0, 99.0]))  # clipped to max_duration
    assert info["duration"] == 8 and info["primitive_steps"] == 13


def test_reward_is_the_discounted_sum_of_eq6():
    env, inner = make(OptionsConfig(gamma=0.9))
    _, reward, _, _, info = env.step(np.array([MOVE_TO_WAYPOINT, 0.3, -0.2, 4.0]))
    r = inner.rewards
    assert reward == pytest.approx(r[0] + 0.9 * r[1] + 0.81 * r[2] + 0.729 * r[3])
    assert info["undiscounted_reward"] == pytest.approx(sum(r))


def test_option_ends_early_when_an_obstacle_enters_the_safety_radius():
    env, _ = make(OptionsConfig(max_duration=8, safety_radius=0.1), BLOCKED)
    assert env.unwrapped.world.clearance() > 0.1
    _, _, _, _, info = env.step(np.array([MOVE_TO_WAYPOINT, 0.0, 0.0, 8.0]))
    assert info["ended_by"] == "safety"
    assert info["duration"] < 8 and info["clearance"] < 0.1


def test_option_started_inside_the_safety_radius_is_not_cut_for_it():
    env, _ = make(OptionsConfig(max_duration=3, safety_radius=10.0), BLOCKED)
    _, _, _, _, info = env.step(np.array([MOVE_TO_WAYPOINT, 0.0, 0.0, 3.0]))
    assert info["ended_by"] == "duration" and info["duration"] == 3


def test_option_ends_on_success():
    near = Scenario(name="near", stage="2d", goal=(0.42, 0.78))
    env, _ = make(OptionsConfig(max_duration=8), near)
    _, _, term, _, info = env.step(np.array([MOVE_TO_WAYPOINT, 0.0, 0.0, 8.0]))
    assert term and info["is_success"] and info["ended_by"] == "success" and info["duration"] < 8


def test_discrete_mode_uses_the_default_parameter():
    cfg = OptionsConfig(mode="discrete", max_duration=4)
    env, _ = make(cfg)
    assert env.action_space.shape == (2,)
    _, _, _, _, info = env.step(np.array([MOVE_TO_WAYPOINT, 2.0]))
    np.testing.assert_allclose(info["waypoint"], OPEN.goal)  # default: the goal itself
    assert info["duration"] == 2


def test_avoid_obstacle_waypoint_lies_on_the_detour_circle_toward_the_goal():
    cfg = OptionsConfig(avoid_margin=0.1)
    centre, ee, goal = np.array([0.0, 0.0]), np.array([-0.3, 0.0]), np.array([0.5, 0.2])
    wp = avoid_obstacle_target(ee, goal, centre, 0.05, np.zeros(2), cfg)
    assert np.linalg.norm(wp - centre) == pytest.approx(0.15)
    assert wp[1] > 0  # the tangent on the goal's side (goal is above the EE-obstacle line)
    wp2 = avoid_obstacle_target(ee, goal, centre, 0.05, np.array([0.0, -1.0]) * 3, cfg)
    assert np.linalg.norm(wp2 - centre) == pytest.approx(0.15) and wp2[1] < 0


def test_avoid_obstacle_without_obstacles_steers_to_the_goal():
    env, _ = make(OptionsConfig())
    _, _, _, _, info = env.step(np.array([AVOID_OBSTACLE, 0.5, 0.5, 2.0]))
    np.testing.assert_allclose(info["waypoint"], OPEN.goal)


def test_low_level_is_pluggable_and_every_step_records_its_layer():
    calls = []

    def brake(env, option, waypoint, gain):
        calls.append(option)
        return np.zeros(2), "mpc"

    env, _ = make(OptionsConfig(low_level=brake))
    _, _, _, _, info = env.step(np.array([AVOID_OBSTACLE, 0.0, 0.0, 3.0]))
    assert info["layers"] == ["mpc"] * 3 and info["layer"] == "mpc" and calls == [AVOID_OBSTACLE] * 3
    assert "low_level" not in OptionsConfig(low_level=brake).to_dict()


class FixedDecisionAgent:
    """Stands in for a trained agent: always option 0, parameter 0, duration 3."""

    obs_dim = 39  # the default (extended) 2D observation

    class obs_rms:  # noqa: N801 - mimics the normaliser interface
        @staticmethod
        def normalize(x):
            return x

    def act(self, obs, deterministic=False):
        return np.array([[0.0, 0.0, 0.0, 3.0]]), None, None


def test_smdp_controller_follows_the_wrapper_semantics():
    cfg = OptionsConfig(max_duration=8)
    env = ArmReachEnv("2d", EnvConfig())
    obs, info = env.reset(options={"scenario": OPEN})
    ctrl = SMDPController(FixedDecisionAgent(), cfg, 2)
    ctrl.reset(env)
    actions = []
    for _ in range(7):
        actions.append(ctrl.act(obs, info))
        obs, _, _, _, info = env.step(actions[-1])
    assert ctrl.decisions == 3  # steps 1-3, 4-6, 7
    wrapped, _ = make(cfg)
    ee = []
    for _ in range(2):
        wrapped.step(np.array([0.0, 0.0, 0.0, 3.0]))
        ee.append(wrapped.unwrapped.world.ee_position.copy())
    ref = ArmReachEnv("2d", EnvConfig())
    ref.reset(options={"scenario": OPEN})
    for a in actions[:6]:
        ref.step(a)
    np.testing.assert_allclose(ref.world.ee_position, ee[-1], atol=1e-9)


def test_executor_decodes_and_clips_decisions():
    ex = OptionExecutor(OptionsConfig(max_duration=5), 2)
    assert ex.decode([1.4, 3.0, -0.5, 0.2]) == (1, pytest.approx(np.array([1.0, -0.5])), 1)
    assert ex.decode([-3.0, 0.0, 0.0, 4.6])[2] == 5
    assert ex.decode([7.0, 0.0, 0.0, 1.0])[0] == 2                     # clipped to the last option
    two = OptionExecutor(OptionsConfig(max_duration=5, configuration_option=False), 2)
    assert two.decode([1.7, 3.0, -0.5, 0.2])[0] == 1                   # the paper's two options


def test_move_to_waypoint_ends_at_its_waypoint_and_the_waypoint_contracts_toward_the_goal():
    from arl.shared.control.options import OptionExecutor, move_to_waypoint_target
    from arl.shared.task.env import ArmReachEnv
    from arl.shared.task.suites import generate_suite

    config = OptionsConfig(waypoint_contraction=0.5, waypoint_reached=0.02, max_duration=60)
    ee, goal = np.array([0.0, 0.6]), np.array([0.4, 0.3])
    for param in (np.array([5.0, -3.0]), np.array([0.3, 0.1]), np.zeros(2)):
        waypoint = move_to_waypoint_target(ee, goal, param, config)
        assert np.linalg.norm(waypoint - goal) <= 0.5 * np.linalg.norm(goal - ee) + 1e-12
    assert np.allclose(move_to_waypoint_target(ee, goal, np.zeros(2), config), goal)

    env = ArmReachEnv("2d", scenarios=generate_suite("2d", 0, 1, seed=4))
    env.reset(seed=0)
    executor = OptionExecutor(config, 2)
    executor.begin(env, np.array([0, 0.8, 0.0, 60]))   # a waypoint off the goal, time enough to reach it
    start_distance = env.goal_distance
    for _ in range(60):
        _, _, term, trunc, info = env.step(executor.action(env))
        if executor.advance(info, term, trunc):
            break
    assert executor.ended_by == "waypoint" and executor.steps < 60
    assert np.linalg.norm(env.world.ee_position - executor.waypoint) < 0.02
    assert env.goal_distance < 0.5 * start_distance + 0.02
    # the same decision with an unreachable tolerance runs its whole duration
    never = OptionExecutor(OptionsConfig(waypoint_reached=0.0), 2)
    env.reset(seed=0)
    never.begin(env, np.array([0, 0.8, 0.0, 3]))
    for _ in range(3):
        _, _, term, trunc, info = env.step(never.action(env))
        done = never.advance(info, term, trunc)
    assert done and never.ended_by in ("duration", "success")


# -- Move to Configuration (ours) --------------------------------------------------------------
def _configuration_env(param, start=(0.3, 1.0, 0.8), goal=(-0.3, 0.7)):
    from arl.shared.control.options import configuration_target
    from arl.shared.task.scenario import Scenario

    env = ArmReachEnv("2d")
    env.reset(options={"scenario": Scenario("open-01", "2d", goal, start_joints=start)})
    return env, configuration_target(env, np.asarray(param, dtype=float))


@pytest.mark.parametrize("elbow", [1.0, -1.0])
@pytest.mark.parametrize("turn", [1.0, -1.0])
def test_configuration_target_reaches_the_goal_on_the_side_the_parameter_picks(elbow, turn):
    env, q = _configuration_env((turn, elbow))
    np.testing.assert_allclose(env.stage.link_points(q)[-1], env.goal, atol=0.006)   # an IK solution
    assert np.sign(q[1]) == elbow                                                      # the elbow side
    start = env.world.joint_positions[0]
    assert np.sign(q[0] - start) == turn                                                # the way round
    assert abs(q[0] - start) < 2 * np.pi


def test_configuration_target_with_parameter_zero_keeps_the_side_and_takes_the_short_way():
    env, q = _configuration_env((0.0, 0.0))
    assert np.sign(q[1]) == np.sign(env.world.joint_positions[1])
    assert abs(q[0] - env.world.joint_positions[0]) <= np.pi


def test_a_kuka_leaning_back_at_its_base_limit_gets_the_goals_solution_from_the_further_seeds():
    # leaning back over the base 0.3 rad from its limit, the goal ahead and low: from the current shoulder
    # angle damped least squares finds no solution within the limits; the further seeds find one
    from arl.shared.control.options import configuration_target
    from arl.shared.task.scenario import Scenario
    from arl.shared.world.kinematics import inverse_kinematics

    start = (-2.667, -2.081, 0.877, -1.839, 0.005, -0.197, -1.102)
    env = ArmReachEnv("3d")
    try:
        env.reset(options={"scenario": Scenario("open-01", "3d", (0.314, -0.532, 0.122), start_joints=start)})
        low, high = (np.asarray(x) for x in env.world.joint_limits)
        current = np.asarray(env.world.joint_positions, dtype=float)
        seed = current.copy()
        seed[0], seed[3], seed[4:] = np.arctan2(-0.532, 0.314), np.sign(current[3]) * 1.5, 0.0
        assert inverse_kinematics(env.stage.link_points, env.goal, np.clip(seed, low, high), low, high) is None
        q = configuration_target(env, np.zeros(3))
        np.testing.assert_allclose(env.stage.link_points(q)[-1], env.goal, atol=0.006)
        assert np.all(q >= low) and np.all(q <= high)
    finally:
        env.close()


def test_move_to_configuration_ends_at_its_target_and_runs_longer_than_other_options():
    from arl.shared.control.options import MOVE_TO_CONFIGURATION
    from arl.shared.task.scenario import Scenario

    cfg = OptionsConfig()
    env = OptionsWrapper(ArmReachEnv("2d"), cfg)
    env.reset(options={"scenario": Scenario("open-01", "2d", (-0.3, 0.7), start_joints=(0.3, 1.0, 0.8))})
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 8.0]))
    assert info["option"] == MOVE_TO_CONFIGURATION
    assert info["ended_by"] in ("configuration", "success")
    assert info["duration"] > cfg.max_duration                  # its own termination, not d
    target = env.executor.joint_target.joints
    if info["ended_by"] == "configuration":
        assert np.linalg.norm(env.unwrapped.world.joint_positions - target) < cfg.configuration_reached
    assert np.sign(env.unwrapped.world.joint_positions[1]) == -1.0   # the elbow has flipped


def test_the_paper_preset_keeps_the_papers_two_options():
    from arl.shared.runs.config import make_preset

    assert make_preset("paper", "ppo-smdp").options.num_options == 2
    assert make_preset("standard", "ppo-smdp-mpc").options.num_options == 3


def test_a_bad_options_config_is_refused_naming_the_field():
    from arl.shared.errors import ToolkitError

    with pytest.raises(ToolkitError, match="configuration_patience"):
        OptionsConfig(configuration_patience=0)
    with pytest.raises(ToolkitError, match="configuration_rate"):
        OptionsConfig(configuration_rate=0.0)


def test_move_to_configuration_ends_when_it_stops_getting_closer_and_leaves_time_for_the_reach():
    """A static wall of discs across the arm's way in joint space: the configuration move is blocked, and the
    option hands back after ``configuration_patience`` steps without progress instead of running the clock out;
    and it never gets more than ``configuration_time_share`` of the steps left."""
    from arl.shared.control.hybrid import HybridLowLevel
    from arl.shared.control.options import MOVE_TO_CONFIGURATION

    cfg = OptionsConfig(configuration_patience=10, low_level=HybridLowLevel())
    env = OptionsWrapper(ArmReachEnv("2d"), cfg)
    # the base must turn the long way, through discs placed all around the elbow's path
    blocked = Scenario("blocked-01", "2d", (-0.3, 0.7), start_joints=(0.3, 1.0, 0.8), max_steps=400,
                       obstacles=(ObstacleSpec((0.05, 0.62), 0.1, (0.0, 0.0)),
                                  ObstacleSpec((0.62, -0.05), 0.1, (0.0, 0.0))))
    env.reset(options={"scenario": blocked})
    _, _, term, trunc, info = env.step(np.array([MOVE_TO_CONFIGURATION, -1.0, -1.0, 8.0]))
    assert info["option"] == MOVE_TO_CONFIGURATION and not (term or trunc)
    assert info["ended_by"] == "stalled" and info["duration"] < cfg.configuration_time_share * 400
    short = Scenario("open-01", "2d", (-0.3, 0.7), start_joints=(0.3, 1.0, 0.8), max_steps=60)
    env.reset(options={"scenario": short})
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 8.0]))
    assert info["chosen_duration"] <= cfg.configuration_time_share * 60
    env.close()


def test_move_to_configuration_starts_only_where_it_can_arrive_in_its_time_share():
    """Its initiation set: the joints' distance at ``configuration_rate`` must fit in
    ``configuration_time_share`` of the time left; elsewhere the decision runs the default, the goal itself."""
    from arl.shared.control.options import (
        MOVE_TO_CONFIGURATION,
        configuration_seconds,
        configuration_target,
    )

    cfg = OptionsConfig(configuration_initiation=True)
    env = OptionsWrapper(ArmReachEnv("2d"), cfg)
    start, goal = (0.3, 1.0, 0.8), (-0.3, 0.7)
    env.reset(options={"scenario": Scenario("open-01", "2d", goal, start_joints=start, max_steps=400)})
    need = configuration_seconds(env.unwrapped, configuration_target(env.unwrapped, np.array([1.0, -1.0])),
                                 cfg.configuration_rate)
    assert 0.5 < need < cfg.configuration_time_share * 400 * 0.05
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 8.0]))
    assert info["option"] == MOVE_TO_CONFIGURATION and env.executor.substituted == 0
    # too short an episode for the same move: Move to Waypoint with parameter 0 runs for d steps instead
    steps = int(need / (cfg.configuration_time_share * 0.05)) - 1
    env.reset(options={"scenario": Scenario("open-01", "2d", goal, start_joints=start, max_steps=steps)})
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 5.0]))
    assert info["option"] == MOVE_TO_WAYPOINT and env.executor.substituted == 1
    np.testing.assert_allclose(info["waypoint"], goal)
    assert info["chosen_duration"] == 5
    env.close()


def test_the_least_time_of_a_configuration_move_is_the_joints_distance_at_its_rate():
    """Not the end effector's arc at the speed limit: a configuration move's joint rates are capped by
    their norm only, and the 2D arm swung about its base moves its tip faster than the speed limit."""
    from arl.shared.control.options import configuration_seconds

    env = ArmReachEnv("2d")
    env.reset(options={"scenario": Scenario("open-01", "2d", (0.0, 0.6), start_joints=(0.0, 0.0, 0.0))})
    turn = np.array([np.pi / 2, 0.0, 0.0])           # the straight arm swung a quarter turn about its base
    assert configuration_seconds(env, turn, rate=0.8) == pytest.approx(np.pi / 2 / 0.8)
    assert configuration_seconds(env, turn, rate=0.1) == pytest.approx(np.pi / 2 / 0.1)
    env.close()


def test_a_configuration_move_takes_at_least_its_least_time():
    from arl.shared.control.options import (
        MOVE_TO_CONFIGURATION,
        configuration_seconds,
        configuration_target,
    )

    cfg = OptionsConfig()
    env = OptionsWrapper(ArmReachEnv("2d"), cfg)
    env.reset(options={"scenario": Scenario("open-01", "2d", (-0.3, 0.7), start_joints=(0.3, 1.0, 0.8))})
    need = configuration_seconds(env.unwrapped, configuration_target(env.unwrapped, np.array([1.0, -1.0])),
                                 cfg.configuration_rate)
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 8.0]))
    assert info["ended_by"] in ("configuration", "success")
    # it ends within configuration_reached of the target, so it may save that much of the distance
    assert info["duration"] * 0.05 >= need - cfg.configuration_reached / cfg.configuration_rate
    env.close()


def _swept_arm(obstacles, ahead: float = 2.0) -> bool:
    """The straight 2D arm (along +x) swung a quarter turn about its base at 0.8 rad/s (1.96 s), then held."""
    from arl.shared.control.options import configuration_path_clear

    env = ArmReachEnv("2d")
    env.reset(options={"scenario": Scenario("sweep-test", "2d", (0.0, 0.6), start_joints=(0.0, 0.0, 0.0),
                                            obstacles=tuple(obstacles))})
    clear = configuration_path_clear(env, np.array([np.pi / 2, 0.0, 0.0]), 0.8, ahead)
    env.close()
    return clear


def test_a_configuration_move_is_checked_against_the_moving_obstacles_beyond_the_mpc_horizon():
    """An obstacle that comes down onto the swinging arm after 1 s fails the check; the same obstacle
    standing still is left to the MPC, and so is one the arm meets within the MPC's horizon; an obstacle
    reaching the raised arm only after the move fails only when the check looks that far ahead."""
    from arl.shared.control.options import SWEEP_FROM

    onto_the_arm = ObstacleSpec((0.418, 0.630), 0.06, (0.0, -0.2))   # where the arm's middle is after 1 s
    assert not _swept_arm([onto_the_arm])
    assert _swept_arm([ObstacleSpec((0.418, 0.630), 0.06, (0.0, 0.0))])
    assert _swept_arm([])
    soon = ObstacleSpec((0.52, 0.15), 0.06, (0.0, -0.2))              # meets the arm 0.1-0.4 s from now
    assert SWEEP_FROM >= 0.4 and _swept_arm([soon])
    late = ObstacleSpec((0.0, 1.8), 0.06, (0.0, -0.2))                # reaches the raised tip after 2.5 s
    assert _swept_arm([late], ahead=2.0)
    assert not _swept_arm([late], ahead=5.0)


def test_a_configuration_move_into_a_moving_obstacle_runs_the_default_decision():
    from arl.shared.control.options import MOVE_TO_CONFIGURATION

    cfg = OptionsConfig(configuration_sweep=3.0)
    env = OptionsWrapper(ArmReachEnv("2d"), cfg)
    start, goal = (0.3, 1.0, 0.8), (-0.3, 0.7)
    env.reset(options={"scenario": Scenario("open-01", "2d", goal, start_joints=start, max_steps=400)})
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 8.0]))
    assert info["option"] == MOVE_TO_CONFIGURATION and env.executor.substituted == 0
    # an obstacle falling onto the base's side of the arm: the same decision is refused
    falling = ObstacleSpec((0.0, 1.2), 0.1, (0.0, -0.3))
    env.reset(options={"scenario": Scenario("crossing-01", "2d", goal, start_joints=start, max_steps=400,
                                            obstacles=(falling,))})
    _, _, _, _, info = env.step(np.array([MOVE_TO_CONFIGURATION, 1.0, -1.0, 5.0]))
    assert info["option"] == MOVE_TO_WAYPOINT and env.executor.substituted == 1
    np.testing.assert_allclose(info["waypoint"], goal)
    env.close()


def test_the_sweep_setting_is_checked():
    from arl.shared.errors import ToolkitError

    for bad in (-1.0, float("nan")):
        with pytest.raises(ToolkitError, match="configuration_sweep"):
            OptionsConfig(configuration_sweep=bad)


def _stuck_env(ee=(0.5, 0.0, 0.4), goal=(0.5, 0.3, 0.4), obstacle_velocity=(0.0, 0.0, 0.0), joints=(0.0, 1.0, 0.0)):
    """What :class:`StallRecovery` reads of an env: the sensed end effector, joints, obstacles and goal."""
    from types import SimpleNamespace

    obstacles = SimpleNamespace(velocities=np.array([obstacle_velocity]))
    limits = (np.full(3, -2.0), np.full(3, 2.0))
    world = SimpleNamespace(ee_position=np.array(ee), obstacles=obstacles, joint_positions=np.array(joints),
                            joint_limits=limits)
    return SimpleNamespace(world=world, goal=np.array(goal), dim=3)


def test_stall_recovery_waits_for_a_whole_window_without_progress():
    from arl.shared.control.options import RecoveryConfig, StallRecovery

    recovery = StallRecovery(RecoveryConfig(sides=("left",), window=5, progress=0.02), max_duration=8)
    env = _stuck_env()
    for _ in range(5):
        recovery.observe(env)
    assert not recovery.stalled() and recovery.decision(env, "duration") is None   # not a whole window yet
    recovery.observe(env)
    assert recovery.stalled()
    closer = StallRecovery(RecoveryConfig(sides=("left",), window=5, progress=0.02), max_duration=8)
    for k in range(12):
        closer.observe(_stuck_env(goal=(0.5, 0.3 - 0.005 * k, 0.4)))   # 5 mm closer a step
    assert not closer.stalled()


def test_stall_recovery_tries_each_side_once_until_its_waypoint_or_its_decisions():
    from arl.shared.control.options import RecoveryConfig, StallRecovery, detour_parameter

    cfg = RecoveryConfig(sides=("left", "over"), window=3, decisions=2)
    recovery, env = StallRecovery(cfg, max_duration=8), _stuck_env()
    for _ in range(4):
        recovery.observe(env)
    first = recovery.decision(env, "duration")
    np.testing.assert_allclose(first, [MOVE_TO_WAYPOINT, *detour_parameter(env.world.ee_position, env.goal, "left"),
                                       8.0])
    np.testing.assert_allclose(recovery.decision(env, "duration"), first)   # decided again: its 2nd decision
    assert recovery.decision(env, "duration") is None                       # its decisions are spent
    assert recovery.decision(env, "duration") is None                       # the window starts anew
    for _ in range(3):
        recovery.observe(env)
    over = recovery.decision(env, "duration")
    np.testing.assert_allclose(over[1:4], detour_parameter(env.world.ee_position, env.goal, "over"))
    assert recovery.decision(env, "waypoint") is None                       # at its waypoint: done
    for _ in range(10):
        recovery.observe(env)
    assert recovery.decision(env, "duration") is None and recovery.detours == 2   # every side tried
    recovery.reset()
    for _ in range(4):
        recovery.observe(env)
    assert recovery.decision(env, "duration") is not None                   # a new episode tries them again


def test_without_sides_the_recovery_never_decides():
    from arl.shared.control.options import RecoveryConfig, StallRecovery

    recovery, env = StallRecovery(RecoveryConfig(), max_duration=8), _stuck_env()
    for _ in range(100):
        recovery.observe(env)
        assert recovery.decision(env, "duration") is None


def _after_the_first_decision(cfg: OptionsConfig, scenario: Scenario):
    """``(env, controller, obs, info)`` once the fixed agent's first decision (3 steps) has run on ``scenario``."""
    env = ArmReachEnv("2d", EnvConfig())
    obs, info = env.reset(options={"scenario": scenario})
    ctrl = SMDPController(FixedDecisionAgent(), cfg, 2)
    ctrl.reset_diagnostics()
    ctrl.reset(env)
    for _ in range(3):
        obs, _, _, _, info = env.step(ctrl.act(obs, info))
    return env, ctrl, obs, info


def test_the_evaluated_high_level_hands_a_stall_to_the_recovery():
    from arl.shared.control.options import RecoveryConfig, detour_parameter

    # progress 10 m: every window counts as stalled, so the first decision after a window is the detour
    cfg = OptionsConfig(max_duration=8, recovery=RecoveryConfig(sides=("right",), window=2, progress=10.0))
    env, ctrl, obs, info = _after_the_first_decision(cfg, OPEN)
    ee = env.world.ee_position.copy()
    ctrl.act(obs, info)
    assert ctrl.executor.option == MOVE_TO_WAYPOINT and ctrl.executor.duration == 8
    np.testing.assert_allclose(ctrl.executor.param, detour_parameter(ee, env.goal, "right"))
    assert ctrl.decisions == 2 and ctrl.diagnostics()["recovery_detours"] == 1
    plain = SMDPController(FixedDecisionAgent(), OptionsConfig(max_duration=8), 2)
    assert "recovery_detours" not in plain.diagnostics()


def test_a_stall_at_a_joint_limit_is_met_once_by_move_to_configuration_then_by_the_detours():
    from arl.shared.control.options import (
        LIMIT_TOLERANCE,
        RecoveryConfig,
        StallRecovery,
        detour_parameter,
    )

    cfg = RecoveryConfig(sides=("left",), window=3, reconfigure=True)
    # at the upper limit of joint 2, an obstacle passing: the reconfiguration does not wait for it
    pinned = _stuck_env(joints=(0.0, 1.0, 2.0 - LIMIT_TOLERANCE / 2), obstacle_velocity=(0.0, 0.5, 0.0))
    recovery = StallRecovery(cfg, max_duration=8)
    for _ in range(4):
        recovery.observe(pinned)
    np.testing.assert_allclose(recovery.decision(pinned, "duration"), [MOVE_TO_CONFIGURATION, 0.0, 0.0, 0.0, 8.0])
    assert recovery.reconfigured == 1 and recovery.detours == 0
    assert recovery.decision(pinned, "configuration") is None    # the window starts anew: the policy decides
    pinned.world.obstacles.velocities[:] = 0.0                   # still there, nothing moving: the detour now
    for _ in range(4):
        recovery.observe(pinned)
    np.testing.assert_allclose(recovery.decision(pinned, "duration")[1:4],
                               detour_parameter(pinned.world.ee_position, pinned.goal, "left"))
    assert recovery.reconfigured == 1 and recovery.detours == 1
    # joints clear of their limits: no reconfiguration, the detour at once
    free = StallRecovery(cfg, max_duration=8)
    loose = _stuck_env(joints=(0.0, 1.0, 2.0 - 2 * LIMIT_TOLERANCE))
    for _ in range(4):
        free.observe(loose)
    assert free.decision(loose, "duration")[0] == MOVE_TO_WAYPOINT and free.reconfigured == 0
    # without ``reconfigure`` the pinned arm gets no reconfiguration (and without sides, nothing)
    plain = StallRecovery(RecoveryConfig(window=3), max_duration=8)
    for _ in range(10):
        plain.observe(pinned)
        assert plain.decision(pinned, "duration") is None


def test_the_evaluated_high_level_reconfigures_an_arm_stalled_at_a_joint_limit():
    from arl.shared.control.options import RecoveryConfig, at_joint_limit

    # the elbow 0.01 rad short of its limit (2.8 rad), a goal the folded arm reaches by pressing it further
    # (the joints (0.3, 2.8, 0.3)); progress 10 m: the first window counts as a stall
    pinned = Scenario(name="pinned-test", stage="2d", goal=(-0.212, 0.088), start_joints=(0.0, 2.79, 0.0))
    cfg = OptionsConfig(max_duration=8, recovery=RecoveryConfig(window=2, progress=10.0, reconfigure=True))
    env, ctrl, obs, info = _after_the_first_decision(cfg, pinned)
    assert at_joint_limit(env), f"the elbow left its limit in 3 steps: {env.world.joint_positions}"
    ctrl.act(obs, info)
    assert ctrl.executor.option == MOVE_TO_CONFIGURATION and ctrl.decisions == 2
    assert ctrl.diagnostics()["recovery_reconfigurations"] == 1 and "recovery_detours" not in ctrl.diagnostics()


def test_a_bad_recovery_is_refused_naming_the_field():
    from arl.shared.errors import ToolkitError
    from arl.shared.runs.config import TrainConfig

    for recovery, field in (({"sides": ["behind"]}, "sides"), ({"sides": ["left", "left"]}, "sides"),
                            ({"window": 0}, "window"), ({"decisions": 0}, "decisions"),
                            ({"progress": -0.1}, "progress"), ({"reconfigure": "yes"}, "reconfigure"),
                            ({"while_moving": 1}, "while_moving"), ({"clear_configuration": "yes"}, "clear_configuration")):
        with pytest.raises(ToolkitError, match=f"recovery.{field}"):
            TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "options": {"recovery": recovery}})
    with pytest.raises(ToolkitError, match="options.recovery.sides the planar arm has no detour over"):
        TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "stage": "2d", "options": {"recovery": {"sides": ["over"]}}})
    TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "stage": "3d", "options": {"recovery": {"sides": ["over"]}}})
    with pytest.raises(ToolkitError, match="recovery.reconfigure needs Move to Configuration"):
        TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "options": {"configuration_option": False,
                                                                   "recovery": {"reconfigure": True}}})
    with pytest.raises(ToolkitError, match="recovery.clear_configuration needs Move to Configuration"):
        TrainConfig.from_dict({"algo": "ppo-smdp-mpc", "options": {"configuration_option": False,
                                                                   "recovery": {"clear_configuration": True}}})


def test_stall_recovery_waits_while_an_obstacle_moves_unless_told():
    from arl.shared.control.options import MOVING_SPEED, RecoveryConfig, StallRecovery

    passing = _stuck_env(obstacle_velocity=(0.0, 2 * MOVING_SPEED, 0.0))
    for cfg, detours in ((RecoveryConfig(sides=("left",), window=3), False),
                         (RecoveryConfig(sides=("left",), window=3, while_moving=True), True)):
        recovery = StallRecovery(cfg, max_duration=8)
        for _ in range(10):
            recovery.observe(passing)
        assert (recovery.decision(passing, "duration") is not None) == detours
    still = _stuck_env(obstacle_velocity=(0.0, MOVING_SPEED / 2, 0.0))   # estimate noise on a still obstacle
    recovery = StallRecovery(RecoveryConfig(sides=("left",), window=3), max_duration=8)
    for _ in range(10):
        recovery.observe(still)
    assert recovery.decision(still, "duration") is not None


def test_a_still_obstacle_seen_through_a_noisy_estimate_does_not_hold_the_recovery_back():
    from arl.shared.control.options import (
        MOVING_SIGMAS,
        MOVING_SPEED,
        RecoveryConfig,
        StallRecovery,
    )

    noisy = _stuck_env(obstacle_velocity=(0.0, 3 * MOVING_SPEED, 0.0))
    noisy.world.obstacle_velocity_std = np.array([3 * MOVING_SPEED / MOVING_SIGMAS])   # up to 4x MOVING_SPEED: still
    recovery = StallRecovery(RecoveryConfig(sides=("left",), window=3), max_duration=8)
    for _ in range(10):
        recovery.observe(noisy)
    assert recovery.decision(noisy, "duration") is not None
    noisy.world.obstacle_velocity_std = np.array([MOVING_SPEED / MOVING_SIGMAS / 2])    # up to 1.5x: it moves
    recovery.reset()
    for _ in range(10):
        recovery.observe(noisy)
    assert recovery.decision(noisy, "duration") is None


# -- the stall recovery's clear configuration ----------------------------------------------------
def _behind_the_elbow(velocity=(0.0, 0.0)):
    """A 2D arm whose nearest goal configuration (damped least squares from where it is) puts its forearm
    through an obstacle: ``(env, that configuration, the obstacles' centres, radii)``."""
    from arl.shared.world.kinematics import inverse_kinematics

    start, goal = (0.3, 1.0, 0.8), (-0.3, 0.7)
    env = ArmReachEnv("2d")
    env.reset(options={"scenario": Scenario("open-01", "2d", goal, start_joints=start)})
    low, high = (np.asarray(x) for x in env.world.joint_limits)
    nearest = inverse_kinematics(env.stage.link_points, np.array(goal), np.array(start), low, high)
    points = env.stage.link_points(nearest)
    forearm = tuple(float(x) for x in (points[1] + points[2]) / 2)
    env.reset(options={"scenario": Scenario("blocker-01", "2d", goal, start_joints=start,
                                            obstacles=(ObstacleSpec(forearm, 0.06, velocity),))})
    obstacles = env.world.obstacles
    return env, nearest, obstacles.positions.tolist(), obstacles.radii.tolist()


def test_the_clear_configuration_reaches_the_goal_with_every_link_clear_of_the_obstacles():
    from arl.shared.control.config import MPCConfig
    from arl.shared.control.options import clear_configuration
    from arl.shared.control.planner import arm_geometry

    env, nearest, centres, radii = _behind_the_elbow()
    geometry = arm_geometry(env.stage)
    assert geometry.clearance(nearest, centres, radii) < 0             # the nearest solution hits the obstacle
    q = clear_configuration(env)
    np.testing.assert_allclose(env.stage.link_points(q)[-1], env.goal, atol=0.006)
    assert geometry.clearance(q, centres, radii) >= MPCConfig.obstacle_margin
    low, high = (np.asarray(x) for x in env.world.joint_limits)
    assert np.all(q >= low) and np.all(q <= high)
    np.testing.assert_array_equal(clear_configuration(env), q)           # the scene's own draw: the same target
    # a margin no configuration can keep: none
    assert clear_configuration(env, margin=10.0) is None


def test_a_stall_among_still_obstacles_is_met_once_by_the_clear_configuration_then_by_the_detours():
    from arl.shared.control.options import RecoveryConfig, StallRecovery, clear_configuration

    env, _, _, _ = _behind_the_elbow()
    recovery = StallRecovery(RecoveryConfig(sides=("left",), window=3, clear_configuration=True), max_duration=8)
    for _ in range(4):
        recovery.observe(env)
    np.testing.assert_allclose(recovery.decision(env, "duration"), [MOVE_TO_CONFIGURATION, 0.0, 0.0, 8.0])
    np.testing.assert_array_equal(recovery.take_joints(), clear_configuration(env))
    assert recovery.take_joints() is None and recovery.cleared == 1      # handed over once
    assert recovery.decision(env, "configuration") is None               # the window starts anew: the policy
    for _ in range(4):
        recovery.observe(env)
    assert recovery.decision(env, "duration")[0] == MOVE_TO_WAYPOINT     # stalled again: the detour
    assert recovery.take_joints() is None and recovery.detours == 1
    # without the setting: never
    plain = StallRecovery(RecoveryConfig(window=3), max_duration=8)
    for _ in range(10):
        plain.observe(env)
        assert plain.decision(env, "duration") is None
    # the obstacle moving: the arm waits for it, no clear configuration
    passing, _, _, _ = _behind_the_elbow(velocity=(0.0, 0.3))
    moving = StallRecovery(RecoveryConfig(window=3, clear_configuration=True), max_duration=8)
    for _ in range(10):
        moving.observe(passing)
        assert moving.decision(passing, "duration") is None


def test_a_stall_at_a_joint_limit_is_reconfigured_before_the_clear_configuration():
    from arl.shared.control.options import LIMIT_TOLERANCE, RecoveryConfig, StallRecovery

    pinned = _stuck_env(joints=(0.0, 1.0, 2.0 - LIMIT_TOLERANCE / 2))
    recovery = StallRecovery(RecoveryConfig(window=3, reconfigure=True, clear_configuration=True), max_duration=8)
    for _ in range(4):
        recovery.observe(pinned)
    assert recovery.decision(pinned, "duration")[0] == MOVE_TO_CONFIGURATION
    assert recovery.reconfigured == 1 and recovery.cleared == 0 and recovery.take_joints() is None


def test_the_evaluated_high_level_moves_a_stalled_arm_to_the_clear_configuration():
    from arl.shared.control.options import RecoveryConfig, clear_configuration

    env, _, _, _ = _behind_the_elbow()
    scenario = env.scenario
    # progress 10 m: the first window counts as a stall
    cfg = OptionsConfig(max_duration=8, recovery=RecoveryConfig(window=2, progress=10.0, clear_configuration=True))
    env, ctrl, obs, info = _after_the_first_decision(cfg, scenario)
    target = clear_configuration(env)
    ctrl.act(obs, info)
    assert ctrl.executor.option == MOVE_TO_CONFIGURATION and ctrl.decisions == 2
    np.testing.assert_array_equal(ctrl.executor.joint_target.joints, target)
    assert ctrl.diagnostics()["recovery_clear_configurations"] == 1
    assert "recovery_clear_configurations" not in SMDPController(FixedDecisionAgent(), OptionsConfig(), 2).diagnostics()

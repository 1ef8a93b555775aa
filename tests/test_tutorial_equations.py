"""The equations tutorials 04 and 06 work by hand (tutorials/by_hand.py) agree with the toolkit, and the
option counters the tutorials print come from the executor's own record."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tutorials"))

from by_hand import (  # noqa: E402
    OneLinkProblem,
    discounted_return,
    one_link_mpc_by_hand,
    one_link_mpc_toolkit,
    riccati_scalar,
)


def test_riccati_by_the_quadratic_formula_is_control_dare_and_the_arm_terminal_weight():
    import control
    from arl.shared.control.arm_mpc import arm_terminal_weight
    from arl.shared.control.config import ArmMPCConfig

    cfg = ArmMPCConfig()
    p = riccati_scalar(cfg.q_track, cfg.joint_effort, cfg.dt)
    dare = np.asarray(control.dare(np.eye(1), cfg.dt * np.eye(1), cfg.q_track * np.eye(1),
                                   cfg.joint_effort * np.eye(1))[0])[0, 0]
    assert p == pytest.approx(dare, abs=1e-9)
    assert p == pytest.approx(arm_terminal_weight(cfg, 2), abs=1e-9)
    assert riccati_scalar(1.0, 1.0, 0.1) != pytest.approx(p)   # the formula depends on its inputs


def test_one_joint_one_step_mpc_by_hand_equals_arm_mpc_inside_the_bounds():
    from arl.shared.control.config import ArmMPCConfig

    cfg = ArmMPCConfig()
    problem = OneLinkProblem()
    hand = one_link_mpc_by_hand(problem, cfg)
    assert abs(hand["unconstrained"]) < hand["bound"], "the default problem has no active bound"
    assert one_link_mpc_toolkit(problem, cfg) == pytest.approx(hand["rate"], abs=1e-5)


@pytest.mark.parametrize("reference, previous", [((-0.3, 0.4), 0.3), ((0.6, -0.2), -0.5), ((0.47, 0.18), 0.8)])
def test_one_joint_one_step_mpc_by_hand_equals_arm_mpc_with_tight_tolerances(reference, previous):
    from arl.shared.control.config import ArmMPCConfig

    tight = replace(ArmMPCConfig(), solver_options={"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000})
    problem = OneLinkProblem(reference=reference, previous_rate=previous)
    hand = one_link_mpc_by_hand(problem, tight)
    assert one_link_mpc_toolkit(problem, tight) == pytest.approx(hand["rate"], abs=1e-7)


def test_the_hand_solution_minimises_the_objective_it_writes_down():
    from arl.shared.control.config import ArmMPCConfig

    hand = one_link_mpc_by_hand(OneLinkProblem(), ArmMPCConfig())
    f, u = hand["objective"], hand["rate"]
    assert f(u) < f(u + 1e-3) and f(u) < f(u - 1e-3)


def test_discounted_return_is_the_sum_inside_eq1():
    assert discounted_return([1.0, 0.0, 2.0], 0.9) == pytest.approx(1.0 + 0.81 * 2.0)
    assert discounted_return([], 0.9) == 0.0


def test_option_counters_from_the_trajectory_match_the_executor_record():
    """What tutorials 05, 07 and 08 count (the recorded options at each new decision) is what the executor ran."""
    from arl.shared.control.options import OPTION_NAMES, OptionsConfig
    from arl.shared.runs.agents import SMDPController
    from arl.shared.runs.evaluation import run_episode
    from arl.shared.task.env import ArmReachEnv
    from arl.shared.task.suites import generate_suite

    class Script:
        """A fixed high level: Move to Configuration, then Avoid Obstacle, then Move to Waypoint for good."""

        def __init__(self):
            self.k = 0

        def act(self, obs_norm, deterministic=True):
            plan = [[2, -1.0, 1.0, 3], [1, 0.5, -0.5, 4]]
            decision = plan[self.k] if self.k < len(plan) else [0, 0.0, 0.0, 8]
            self.k += 1
            return np.array([decision], dtype=np.float32), None, None

    class Identity:
        def normalize(self, obs):
            return obs

    env = ArmReachEnv("2d")
    agent = Script()
    agent.obs_rms = Identity()
    agent.obs_dim = env.observation_space.shape[0]
    controller = SMDPController(agent, OptionsConfig(), 2)
    ran = []
    original = controller.executor.begin

    def begin(env, decision, joints=None):
        original(env, decision, joints=joints)
        ran.append(OPTION_NAMES[controller.executor.option])
    controller.executor.begin = begin
    scene = generate_suite("2d", 1, 1, seed=3)[0]
    episode, trajectory = run_episode(env, controller, scene, record=True)
    decided = [o for o, new in zip(trajectory["option"], trajectory["decision"]) if new]
    assert decided == ran and len(decided) == episode["decisions"]
    assert decided[:2] == ["move_to_configuration", "avoid_obstacle"]
    steps = [o for o in trajectory["option"] if o is not None]
    assert len(steps) == episode["steps"]

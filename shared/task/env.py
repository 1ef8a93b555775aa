"""The reaching environment, one gymnasium env for every stage.

:class:`ArmReachEnv` composes a stage's :class:`~arl.shared.world.contract.World` (physics)
with the stage-independent task: scenarios, the observation of section III-A,
the reward of eq. (8) and the episode rules. It is registered as
``ARL/PlanarArmReach-v0`` (2D, pymunk) and, with stage 2, ``ARL/KukaReach-v0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
from arl.shared.config import Section, require
from arl.shared.errors import ToolkitError
from arl.shared.task.feasibility import base_keep_out
from arl.shared.task.observation import build_observation, observation_size, observation_slices
from arl.shared.task.reward import SHAPED, RewardConfig, VisitCounter, reward_terms, total_reward
from arl.shared.task.scenario import Scenario, parse_scenario
from arl.shared.task.suites import LEVELS, sample_scenario
from arl.shared.world.kinematics import clip_speed
from arl.shared.world.perturbation import PerturbConfig, perturb_config
from arl.shared.world.sensing import SensedWorld, episode_perturbation
from arl.shared.world.stages import get_stage
from gymnasium import spaces

REWARD_TERMS = ("r_dist", "r_prog", "r_goal", "r_time", "r_coll", "r_move", "r_expl")
#: the keys ``reset(options=...)`` takes
RESET_OPTIONS = ("scenario", "difficulty")


@dataclass
class EnvConfig(Section):
    """Task settings shared by both stages."""

    speed_limit: float = 0.5
    """End-effector speed (m/s) that an action of norm 1 commands."""
    delta_goal: float = 0.05
    """Success radius delta_goal (m) of the goal bonus and the episode end."""
    terminate_on_collision: bool = True
    """End the episode at the first collision (the paper's rule)."""
    max_steps: int | None = None
    """Override every scenario's ``max_steps`` (control steps); None keeps the scenario's."""
    extended_obs: bool = True
    """Append relative vectors, obstacle velocities and radii to the observation (False: the paper's
    state and the mask only, in which a moving obstacle's velocity and every radius are unobservable)."""
    time_left_steps: int | None = None
    """The extended observation's last slot: None, the fraction of the episode's steps left (1 at every
    reset, whatever the limit); N, the steps left over N, capped at 1, so that one value means the same
    seconds in every scene (a 100-step scene starts at 0.25 with N = 400, a 400-step one at 1)."""
    difficulty: int = 9
    """Level of the generated scenarios when no suite is given (see ``arl.shared.task.suites.LEVELS``;
    9, ``wide-starter``: any start pose, any reachable goal, and open scenes, a static blocker, or one or
    two obstacles crossing the path)."""
    reward: RewardConfig = field(default_factory=lambda: SHAPED)
    """Reward weights, eq. (8): ``arl.shared.task.reward.SHAPED`` (returns of order 10); ``PAPER`` holds the
    paper's, ``TOOLKIT`` the training presets'."""
    world: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments for the stage's world (physics settings; stage-specific, checked by the world)."""
    perturb: PerturbConfig | str = field(default_factory=PerturbConfig)
    """Sensing noise, delays, tracking error, randomised dynamics and obstacle motion the controllers face
    (``arl.shared.world.perturbation``): a level name (none, mild, moderate, harsh) or its fields; none
    (default) is the perfect simulator."""

    def __post_init__(self):
        self.perturb = perturb_config(self.perturb)
        # physical ranges: the observation holds velocities within +-5 m/s; a success radius above half a
        # metre would count most of the workspace as the goal
        for name, top in (("speed_limit", 5.0), ("delta_goal", 0.5)):
            value = getattr(self, name)
            require(math.isfinite(value) and 0 < value <= top, name, f"must be a number > 0 and <= {top}, got {value}")
        require(self.max_steps is None or self.max_steps >= 1, "max_steps",
                f"must be null (each scenario's own) or >= 1 control step, got {self.max_steps}")
        require(self.time_left_steps is None or self.time_left_steps >= 1, "time_left_steps",
                f"must be null (the fraction of the episode left) or >= 1 control step, got {self.time_left_steps}")
        require(0 <= self.difficulty < len(LEVELS), "difficulty",
                f"must be a level 0..{len(LEVELS) - 1}, got {self.difficulty}")


class ArmReachEnv(gym.Env):
    """Reach a goal with the end effector among up to three moving obstacles.

    ## Observation Space

    ``Box(shape=(13*d + 2*n + 7,))`` by default, ``d = dim``, ``n`` joints (39 values in 2D, 60 in 3D):

    | index              | observation                            | min  | max | unit |
    |--------------------|----------------------------------------|------|-----|------|
    | 0 .. d-1           | end-effector position                  | -5   | 5   | m    |
    | d .. 4d-1          | obstacle 1..3 centre (0 if absent)     | -5   | 5   | m    |
    | 4d .. 5d-1         | goal position                          | -5   | 5   | m    |
    | 5d .. 6d-1         | end-effector velocity                  | -5   | 5   | m/s  |
    | 6d .. 6d+2         | obstacle slot occupied (mask)          | 0    | 1   |      |
    | 6d+3 .. 7d+2       | goal - end effector                    | -5   | 5   | m    |
    | 7d+3 .. 10d+2      | obstacle 1..3 centre - end effector    | -5   | 5   | m    |
    | 10d+3 .. 13d+2     | obstacle 1..3 velocity (0 if absent)   | -5   | 5   | m/s  |
    | 13d+3 .. 13d+5     | obstacle 1..3 radius (0 if absent)     | 0    | 5   | m    |
    | 13d+6 .. 13d+n+5   | sin of joint 1..n                      | -1   | 1   |      |
    | 13d+n+6 .. 13d+2n+5| cos of joint 1..n                      | -1   | 1   |      |
    | 13d+2n+6           | time left (``time_left_steps``)        | 0    | 1   |      |

    The first ``6d`` values are the paper's state (section III-A). With
    ``extended_obs=False`` the observation stops after the mask (``6d + 3``
    values: 15 in 2D, 21 in 3D); a single such frame holds no obstacle
    velocity or radius, no arm configuration and no clock (see :mod:`arl.shared.task.observation`).

    ## Action Space

    | index    | action                                   | min | max | unit            |
    |----------|------------------------------------------|-----|-----|-----------------|
    | 0 .. d-1 | end-effector velocity command            | -1  | 1   | x speed_limit   |

    The command is ``action * speed_limit`` with its norm capped at
    ``speed_limit`` (default 0.5 m/s); the stage tracks it for one control
    period (0.05 s) by damped least squares on the arm Jacobian.

    ## Rewards

    Eq. (8): ``r_dist + r_prog + r_goal + r_time + r_coll + r_move + r_expl``
    (:mod:`arl.shared.task.reward`). ``info`` holds every term under its name.
    Weights of the presets (``config.reward``; ``d`` goal distance in m):

    | term                                  | ``shaped`` (default) | ``toolkit`` | ``paper`` |
    |---------------------------------------|----------------------|-------------|-----------|
    | r_dist = -w_dist d                    | 0                    | 1           | 10        |
    | r_prog = w_prog (d_prev - d_curr)     | 10                   | 30          | 30        |
    | r_goal = w_goal at success            | 10                   | 500         | 500       |
    | r_time = -w_time per step             | 0.01                 | 0.1         | 0.1       |
    | r_coll = -w_coll at a collision       | 10                   | 500         | 100       |
    | r_move = -w_move ||a_t - a_{t-1}||^2  | 0.001                | 0.05        | 0.05      |
    | r_expl = w_expl / sqrt(visits)        | 0                    | 0           | 0         |

    ## Starting State

    From a scenario: ``reset(options={"scenario": s})``, or drawn from the
    env's suite (``scenarios=[...]``), or generated at ``config.difficulty``
    from the reset seed (default level 9, ``wide-starter``: the start pose
    uniform within the joint limits, the goal uniform in the reachable region;
    a third of the scenes open, a third one static blocker on the straight
    path, a third one or two obstacles timed to cross it;
    :mod:`arl.shared.task.suites`).

    ## Episode End

    * terminated: goal distance < ``delta_goal`` without a collision on that step (success), or a
      collision when ``terminate_on_collision``; a step that reaches the goal while colliding is a
      collision, not a success (``is_success`` False; r_goal and r_coll are both paid);
    * truncated: after the scenario's ``max_steps`` (400 for generated ones)
      control steps, or ``config.max_steps`` if set.

    ## Info

    ``r_dist ... r_expl``, ``is_success``, ``collision``, ``clearance`` (m),
    ``goal_distance`` (m), ``steps``.

    ## Perturbations

    ``config.perturb`` (default ``none``: the perfect simulator). Otherwise the
    env keeps the true simulator (``env.simulator``) for the reward, success,
    collision and everything in ``info``, and ``env.world`` -- what the
    observation, the options, the MPC and every controller read -- is its
    sensed view (:class:`arl.shared.world.sensing.SensedWorld`): noisy and
    delayed, obstacle velocities estimated, commands delayed and tracked with
    an error, obstacles leaving constant velocity. Each episode's perturbation
    (a level drawn from ``perturb.randomize`` for domain randomisation) and its
    random streams come from one draw of the reset's seeded generator, so an
    episode reset with the same seed is perturbed the same way for every
    controller.

    ## Arguments

    ``gym.make("ARL/PlanarArmReach-v0", config=EnvConfig(...), scenarios=[...],
    render_mode="rgb_array")``; ``stage`` selects the world.

    ``reset(options=...)`` takes two keys: ``"scenario"`` (a
    :class:`~arl.shared.task.scenario.Scenario` of this stage, or a scenario dict as
    in a suite file) and ``"difficulty"`` (a level ``0 .. len(LEVELS) - 1`` for
    this episode's generated scene).

    ## Errors

    Both stages refuse what gymnasium's checkers (``OrderEnforcing``,
    ``PassiveEnvChecker``) would, the same way:

    * ``step`` before the first ``reset``, or after an episode ended (terminated
      or truncated) without a new ``reset``: ``gymnasium.error.ResetNeeded``;
    * an action with a NaN or infinite value, or of the wrong shape: ``ValueError``
      (refused, not clipped: no end-effector command follows from NaN);
    * an unknown ``reset`` option, a ``"scenario"`` that is not a scenario of
      this stage (``"nope"``, ``5``, ``{}``) or a ``"difficulty"`` outside the
      levels: ``ValueError`` naming the key.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, stage: str = "2d", config: EnvConfig | None = None,
                 scenarios: list[Scenario] | None = None, render_mode: str | None = None):
        self.stage = get_stage(stage)
        # a private copy: the curriculum changes ``difficulty`` per env, never the caller's object
        self.config = replace(config) if config is not None else EnvConfig()
        self.scenarios = list(scenarios) if scenarios else None
        self.metadata = {**self.metadata, "render_modes": list(self.stage.render_modes)}
        if render_mode is not None and render_mode not in self.stage.render_modes:
            raise ValueError(f"render_mode {render_mode!r} not in {self.stage.render_modes}")
        self.render_mode = render_mode
        self.dim = self.stage.dim
        #: the true simulator: reward, success, collision and ``info`` read it
        self.simulator = self.stage.make_world(render_mode=render_mode, **self.config.world)
        #: what the controllers read: the simulator itself, or its sensed view under a perturbation
        self.world = self.simulator
        self._sensed = SensedWorld(self.simulator, base=base_keep_out(self.stage)) if self.config.perturb.enabled else None
        #: the episode's perturbation (None when unperturbed)
        self.perturbation = None
        slices = observation_slices(self.dim, self.config.extended_obs, self.world.n_joints)
        n = observation_size(self.dim, self.config.extended_obs, self.world.n_joints)
        low = np.full(n, -5.0, dtype=np.float32)
        high = np.full(n, 5.0, dtype=np.float32)
        low[slices["mask"]], high[slices["mask"]] = 0.0, 1.0
        if self.config.extended_obs:
            low[slices["radii"]] = 0.0
            for name in ("joints_sin", "joints_cos"):
                low[slices[name]], high[slices[name]] = -1.0, 1.0
            low[slices["time_left"]], high[slices["time_left"]] = 0.0, 1.0
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)
        self.visits = VisitCounter(self.config.reward.expl_cell)
        self.scenario: Scenario | None = None
        self.goal = np.zeros(self.dim)
        self.max_steps = 400
        self.steps = 0
        self.prev_action = np.zeros(self.dim)
        self.goal_distance = 0.0
        self._joint_rates: np.ndarray | None = None
        self._needs_reset = True   # before the first reset and after an episode ends (OrderEnforcing's rule)

    # -- gymnasium API ---------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        scenario, difficulty = self._reset_options(options)
        if scenario is None:
            if self.scenarios:
                scenario = self.scenarios[int(self.np_random.integers(len(self.scenarios)))]
            else:
                scenario = sample_scenario(self.stage.name, difficulty, self.np_random)
        self.scenario = scenario.resolved()
        self.goal = np.asarray(self.scenario.goal, dtype=float)
        self.max_steps = self.config.max_steps or self.scenario.max_steps
        if self._sensed is not None:  # one draw of the seeded generator: the episode's perturbation and streams
            self.perturbation, seed = episode_perturbation(self.config.perturb, self.np_random)
            self._sensed.configure(self.perturbation, seed)
            self.world = self._sensed
        self.world.reset(self.scenario)
        sim = self.simulator
        self._joint_rates = None
        self.steps = 0
        self.prev_action = np.zeros(self.dim)
        self.visits.reset()
        self.visits.visit(sim.ee_position)
        self.goal_distance = float(np.linalg.norm(sim.ee_position - self.goal))
        info = {"goal_distance": self.goal_distance, "clearance": sim.clearance(),
                "is_success": False, "collision": False, "steps": 0}
        self._needs_reset = False
        return self._observation(), info

    def _reset_options(self, options: Any) -> tuple[Scenario | None, int]:
        """The scenario (or None) and difficulty that ``reset(options=...)`` asks for; ValueError naming a bad key."""
        if options is None:
            return None, self.config.difficulty
        if not isinstance(options, dict):
            raise ValueError(f"reset(options=...) takes a dict with keys {', '.join(RESET_OPTIONS)}, "
                             f"got {type(options).__name__}")
        for key in options:
            if key not in RESET_OPTIONS:
                raise ValueError(f"reset(options=...): unknown key {key!r}; known: {', '.join(RESET_OPTIONS)}")
        scenario = options.get("scenario")
        if isinstance(scenario, dict):
            try:
                scenario = parse_scenario(scenario, "reset(options['scenario'])")
            except ToolkitError as err:
                raise ValueError(str(err)) from None
        if scenario is not None and not isinstance(scenario, Scenario):
            raise ValueError(f"reset(options=...): key 'scenario' must be a Scenario "
                             f"(arl.shared.task.scenario) or a scenario dict, got {type(scenario).__name__} "
                             f"{repr(scenario)[:40]}")
        if scenario is not None and scenario.stage != self.stage.name:
            raise ValueError(f"reset(options=...): key 'scenario': {scenario.name!r} is a stage-{scenario.stage} "
                             f"scenario; this env is stage {self.stage.name}")
        difficulty = options.get("difficulty", self.config.difficulty)
        if isinstance(difficulty, bool) or not isinstance(difficulty, (int, np.integer)) \
                or not 0 <= difficulty < len(LEVELS):
            raise ValueError(f"reset(options=...): key 'difficulty' must be a level 0..{len(LEVELS) - 1}, "
                             f"got {repr(difficulty)[:40]}")
        return scenario, int(difficulty)

    def step(self, action):
        # the simulator is read once per step: end effector, clearance and collision feed reward, info and
        # (unperturbed) observation alike; 2- and 3-vectors are plain floats here (numpy's per-call cost
        # dominates them). A perturbation acts through ``world``, the sensed view, which steps the simulator.
        if self._needs_reset:
            raise gym.error.ResetNeeded("Cannot call env.step() before calling env.reset()" if self.scenario is None
                                        else "the episode ended (terminated or truncated); call env.reset() "
                                             "before env.step()")
        cfg, world, sim = self.config, self.world, self.simulator
        try:
            a = np.asarray(action, dtype=float).reshape(self.dim).tolist()
        except (TypeError, ValueError):
            raise ValueError(f"action must be {self.dim} numbers (the action space's shape ({self.dim},)), "
                             f"got {repr(action)[:60]}") from None
        if not all(map(math.isfinite, a)):
            raise ValueError(f"action must be finite, got {a}: a NaN or infinite action commands no velocity")
        a = [-1.0 if x < -1.0 else (1.0 if x > 1.0 else x) for x in a]  # np.clip(action, -1, 1)
        action = np.array(a)
        command = self.command_from_action(action)
        if self._joint_rates is None:
            world.step(command)
        else:  # one step of joint rates from command_joint_rates; the action still feeds reward and observation
            joint_rates, self._joint_rates = self._joint_rates, None
            world.step(command, joint_rates=joint_rates)
        self.steps += 1
        ee = sim.ee_position
        ee_floats = ee.tolist()
        d_prev, d_curr = self.goal_distance, math.dist(ee_floats, self.goal)
        self.goal_distance = d_curr
        collided = sim.in_collision()
        success = d_curr < cfg.delta_goal and not collided  # reaching the goal through an obstacle is no success
        info = reward_terms(cfg.reward, d_prev=d_prev, d_curr=d_curr, delta_goal=cfg.delta_goal,
                            collided=collided, action=a, prev_action=self.prev_action,
                            visits=self.visits.visit(ee_floats))
        reward = total_reward(info)
        self.prev_action = action
        terminated = success or (collided and cfg.terminate_on_collision)
        truncated = (not terminated) and self.steps >= self.max_steps
        self._needs_reset = terminated or truncated
        info.update(is_success=success, collision=collided, clearance=sim.clearance(), goal_distance=d_curr,
                    steps=self.steps)
        return self._observation(ee if world is sim else None), reward, terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return self.simulator.render()

    def close(self):
        self.simulator.close()

    # -- beyond the gymnasium API ---------------------------------------------------------------------
    def set_difficulty(self, level: int) -> None:
        """Generate the following episodes' scenarios at ``level`` (used by the curriculum)."""
        self.config.difficulty = int(level)

    def command_joint_rates(self, qdot: np.ndarray) -> None:
        """Drive the world by joint rates ``qdot`` (rad/s, shape ``(n_joints,)``) in the next :meth:`step` only.

        For a whole-arm controller: the world tracks ``qdot`` (clipped to its
        rate and position limits, :func:`arl.shared.world.contract.limit_joint_rates`)
        instead of the end-effector command. The caller still passes ``step``
        the normalised end-effector action that ``qdot`` implies (e.g.
        ``action_from_command(J qdot)``): it is what the reward's ``r_move``
        and the next observation's previous action see.
        """
        qdot = np.asarray(qdot, dtype=float)
        if qdot.shape != (self.world.n_joints,):
            raise ValueError(f"qdot must have shape ({self.world.n_joints},) (rad/s, one per joint), "
                             f"got {qdot.shape}")
        self._joint_rates = qdot.copy()

    def command_from_action(self, action: np.ndarray) -> np.ndarray:
        """Scale a normalised action to an EE velocity (m/s) with its norm capped at the speed limit."""
        return clip_speed(np.asarray(action, dtype=float) * self.config.speed_limit, self.config.speed_limit)

    def action_from_command(self, command: np.ndarray) -> np.ndarray:
        """The normalised action that commands EE velocity ``command`` (m/s)."""
        return np.clip(np.asarray(command, dtype=float) / self.config.speed_limit, -1.0, 1.0)

    def _observation(self, ee: np.ndarray | None = None) -> np.ndarray:
        world = self.world
        return build_observation(world.ee_position if ee is None else ee, world.ee_velocity, self.goal,
                                 world.obstacles, self.config.extended_obs, world.joint_positions,
                                 self._time_left())

    def _time_left(self) -> float:
        """The observation's time left (``EnvConfig.time_left_steps``): a fraction of the episode or of N steps."""
        left = max(self.max_steps - self.steps, 0)
        scale = self.config.time_left_steps
        return left / self.max_steps if scale is None else min(left / scale, 1.0)

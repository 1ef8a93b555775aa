"""Training configs and presets: one dataclass per concern, composed into :class:`TrainConfig`.

``TrainConfig`` is what a run saves as ``config.json`` and reloads to the same
run (:mod:`arl.shared.config` converts it, refusing unknown keys at any depth).
The presets are functions returning a TrainConfig: ``paper`` (section V's
values) and ``quick`` (a check that learns in minutes on a laptop CPU).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

from arl.shared.config import Section, require
from arl.shared.control.config import HybridConfig
from arl.shared.control.options import OptionsConfig
from arl.shared.errors import ToolkitError
from arl.shared.rl.ppo import PPOConfig
from arl.shared.task.curriculum import CurriculumConfig
from arl.shared.task.env import EnvConfig
from arl.shared.task.reward import PAPER, TOOLKIT
from arl.shared.runs.registry import PRESET_NAMES
from arl.shared.world.stages import get_stage

ALGOS = ("ppo", "ppo-smdp", "ppo-smdp-mpc")
#: algorithms whose agent picks macro-actions (the options agent); the last adds the MPC layer
SMDP_ALGOS = ("ppo-smdp", "ppo-smdp-mpc")
VECTOR_MODES = ("serial", "async")

@dataclass
class TrainConfig(Section):
    """Everything a training run needs; saved as ``config.json`` in the run directory."""

    algo: str = "ppo"
    """"ppo" (flat PPO), "ppo-smdp" (the options agent) or "ppo-smdp-mpc" (options + MPC layer)."""
    stage: str = "2d"
    """Stage whose reaching env is trained on (ignored when env_id is set)."""
    env_id: str | None = None
    """Any gymnasium id with a Box action space (e.g. "Pendulum-v1"); None uses the stage's env."""
    seed: int = 0
    """Seeds torch, numpy, Python and the env resets."""
    total_timesteps: int = 10_000_000
    """Primitive env steps to train for (paper: 10M); SMDP decisions count their duration."""
    num_envs: int = 1
    """Env copies stepped together."""
    n_steps: int = 2048
    """Decisions per env copy per update (rollout length; the batch is n_steps * num_envs)."""
    vector: str = "serial"
    """"serial" (in-process, fastest for one or two copies here) or "async" (subprocesses)."""
    eval_every: int = 100_000
    """Evaluate the deterministic policy every this many timesteps (0: only at the end)."""
    eval_episodes: int = 20
    """Episodes (scenarios of the validation suite) per evaluation; 0 disables evaluation."""
    eval_seed: int = 10_000
    """Seed of the fixed validation suite (distinct from training seeds)."""
    checkpoint_every: int = 500_000
    """Write checkpoints/step_*.pt and latest.pt every this many timesteps (and at the end)."""
    stats_window: int = 20
    """Training return/success/length are means over the last this many finished episodes."""
    env: EnvConfig = field(default_factory=EnvConfig)
    """The stage env's settings (reward weights, difficulty, observation, ...)."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    options: OptionsConfig = field(default_factory=OptionsConfig)
    """Macro-action settings (used by ppo-smdp and ppo-smdp-mpc)."""
    hybrid: HybridConfig = field(default_factory=HybridConfig)
    """When the MPC takes over from the options' low level (used by ppo-smdp-mpc)."""
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)
    """Difficulty schedule of the generated training scenarios (stage envs only)."""
    preset: str = ""
    """Name of the preset this config started from (informational)."""

    def __post_init__(self):
        require(self.algo in ALGOS, "algo", f"must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        require(self.total_timesteps >= 1, "total_timesteps", f"must be >= 1, got {self.total_timesteps}")
        require(self.num_envs >= 1, "num_envs", f"must be >= 1, got {self.num_envs}")
        require(self.n_steps >= 1, "n_steps", f"must be >= 1, got {self.n_steps}")
        require(self.vector in VECTOR_MODES, "vector", f"must be one of {', '.join(VECTOR_MODES)}, got {self.vector!r}")
        require(self.eval_episodes >= 0, "eval_episodes", f"must be >= 0, got {self.eval_episodes}")
        require(self.stats_window >= 1, "stats_window", f"must be >= 1, got {self.stats_window}")
        for name in ("seed", "eval_seed"):   # numpy's seeders take 0 .. 2^32 - 1
            value = getattr(self, name)
            require(0 <= value <= 2**32 - 1, name, f"must be 0 to {2**32 - 1}, got {value}")

    @property
    def smdp(self) -> bool:
        """True for the options agents (ppo-smdp, ppo-smdp-mpc), whose decisions last several steps."""
        return self.algo in SMDP_ALGOS


# -- presets -----------------------------------------------------------------------------
def paper_preset(algo: str = "ppo", stage: str = "2d") -> TrainConfig:
    """The paper's configuration (section V): 10M steps, its PPO hyperparameters, reward weights and options.

    Batch (minibatch) 64 for PPO, 128 for PPO+SMDP; everything else is the
    PPOConfig default. Difficulty 2 (two to three moving obstacles) stands in
    for the end of the paper's curriculum.
    """
    ppo = PPOConfig(batch_size=128 if algo in SMDP_ALGOS else 64)
    env = EnvConfig(reward=PAPER, difficulty=2)
    return TrainConfig(algo=algo, stage=stage, total_timesteps=10_000_000, env=env, ppo=ppo,
                       options=OptionsConfig(configuration_option=False),  # the paper's two options
                       eval_every=100_000, eval_episodes=40, checkpoint_every=500_000, preset="paper")


def quick_preset(algo: str = "ppo", stage: str = "2d") -> TrainConfig:
    """The toolkit's quick check: learns on the 2D stage in about a minute on 2 cores.

    Choices and why (measured on the 2-core machine, seed 0):

    * difficulty 0 ("open": reach a goal 0.2-0.6 reach away, no obstacles):
      flat PPO reaches ~95 % deterministic success after 20k steps here, while
      random gets 10 % and hold 0 %. At difficulty 1 (static obstacles) flat
      PPO stayed at 0 % after 250k steps (the -500 collision penalty makes it
      timid), so it cannot be a < 5 minute check; the options agent reached
      ~25-50 % there after 100k steps.
    * reward ``toolkit`` (w_dist 1, w_coll 500): with the paper's weights an
      untrained agent learns that crashing early is cheapest (see arl.shared.task.reward).
    * 100k timesteps, n_steps 1024 x 2 env copies (2048 per update, as usual
      for PPO; 512 decisions for the SMDP agent, whose decisions last several
      steps), 10 epochs: ~45 s of training plus ~5 s of evaluation.
    * minibatch 256 instead of 64 (128 for SMDP): four times fewer Adam steps
      per update; learning rate 1e-3 to make up for fewer steps in a short run.
    * entropy 0 and initial log-std -0.5: actions are clipped to [-1, 1], so
      with std 1 and an entropy bonus the std grows at no cost and the policy
      never gets precise enough for the 5 cm success radius.
    * reward scaling on: returns of several hundred (goal bonus 500) make the
      critic's targets large; dividing by the running return std keeps the
      value loss in range without touching the task.
    * max_steps 200 per episode: a reach takes 15-40 steps, and shorter failed
      episodes give more resets (more goals seen) per minute.
    * the hybrid's high level trains with the options' P-control under it and the
      whole-arm MPC executes it afterwards (``hybrid.train_low_level = "option"``),
      as in the ``standard`` preset. Measured on ``suites/tune_2d.json`` (60
      scenes), seeds 0-2: 95.0 / 93.3 / 96.7 % success against 60.0 / 71.7 %
      (seeds 0-1) with the MPC in the training loop, in 32-37 s of training
      against 87-100 s.
    """
    if stage == "3d":
        return quick_preset_3d(algo)
    ppo = PPOConfig(batch_size=256, learning_rate=1e-3, normalize_reward=True, ent_coef=0.0, log_std_init=-0.5)
    env = EnvConfig(reward=TOOLKIT, difficulty=0, max_steps=200)
    n_steps = 512 if algo in SMDP_ALGOS else 1024
    curriculum = CurriculumConfig(levels=(0, 1), promote_at=0.8, window=40, min_episodes=40)
    return TrainConfig(algo=algo, stage=stage, total_timesteps=100_000, num_envs=2, n_steps=n_steps, env=env,
                       ppo=ppo, eval_every=25_000, eval_episodes=20, checkpoint_every=50_000, preset="quick",
                       curriculum=curriculum,
                       hybrid=HybridConfig(train_low_level="option") if algo == "ppo-smdp-mpc" else HybridConfig())


#: the 3D quick preset's training steps (also what `arl promote` trains by default)
QUICK_3D_TIMESTEPS = 100_000
#: while the 3D quick hybrid trains, its MPC follows a plan up to this many steps between solves ...
QUICK_3D_FREE_REPLAN_EVERY = 10
#: ... while the arm keeps this clearance (m) and the obstacles move as predicted (MPCConfig docstrings)
QUICK_3D_FOLLOW_CLEARANCE = 0.05


def quick_preset_3d(algo: str = "ppo") -> TrainConfig:
    """The quick check on the 3D KUKA: the 2D quick preset with the paper's learning rate, 3e-4.

    Everything else is the 2D quick preset's (reward, PPO settings, curriculum
    (0, 1), rollout sizes, 100k steps), so a 2D run promoted to 3D (``arl
    promote``) and a 3D run trained from scratch differ only in where their
    weights come from. Measured on the 2-core machine (shared with other runs), seed 0:

    * learning rate 3e-4 (paper) instead of the 2D preset's 1e-3: with 1e-3 flat
      PPO learns open reaching (85 % deterministic success after 50k steps)
      but collapses once the curriculum adds obstacles (level 1): training
      success 90 % -> 0-5 % within 10k steps, 0 % at the end of 200k steps,
      with or without observation normalisation, and also when trained at
      level 1 from the start. With 3e-4 it keeps learning at level 1: 85 %
      validation success at 100k steps, 55-90 % up to 200k (20 episodes, so
      +-10 %). The options agent is no better with either rate (see below).
      (A likely cause: at level 0 the obstacle inputs are always 0, so their
      first-layer weights are still untrained when obstacles appear, and the
      -500 collisions that follow push a large-step policy into holding still.)
    * the hybrid's high level trains with the MPC in the loop (in 3D the options'
      P-control under it measured worse in the ``standard`` preset, 75-78 % against 89-97 %),
      and that MPC follows its plan up to ``QUICK_3D_FREE_REPLAN_EVERY`` (10) steps
      between solves while the arm keeps ``QUICK_3D_FOLLOW_CLEARANCE`` (0.05 m) from every
      obstacle and the obstacles move as predicted (``MPCConfig.free_replan_every``);
      evaluation solves every step. Measured on ``suites/tune_3d.json`` (36 scenes),
      seeds 0-1: 100 / 88.9 % success, no collisions, in 158-168 s of training, against
      75.0 / 97.2 % in 234-250 s solving every step (two runs at a time on 2 cores);
      following plans in free space only (0.3 m) gave 80.6 / 83.3 % in 212-230 s.
    * 100k steps, as in 2D: the hybrid's MPC (~2.5 ms a solve) acts on most of
      its steps in 3D (goals lie 0.2-0.6 m away and it takes over within
      0.15 m of the goal), so ppo-smdp-mpc trains at ~100-250 steps/s here
      against ~1,000-2,000 for ppo and ppo-smdp; 100k steps keep it under 20
      minutes. Random scores 5 % on open reaching and 0 % at level 1.
    * the options agent (ppo-smdp) keeps 55-80 % *training* success at level 1
      but only 5-25 % deterministic validation success: the mean policy times
      out 0.09-0.22 m from the goal, which fits a mean waypoint parameter off
      the goal that sampled parameters still get past. An untrained options
      agent, whose parameter means are ~0 (waypoint = goal), scores 65-95 %
      there. The hybrid does not have that problem: within 0.15 m of the goal
      the MPC tracks the goal itself.

    Measured with ``arl train --stage 3d --algo ALGO`` (seed 0, one run at a
    time beside one other process), final validation success on the 20
    scenarios of levels 0-1 (random 0 %, hold 0 %, greedy and mpc 100 %):
    ppo 85 % in 74 s, ppo-smdp 20 % in 76 s, ppo-smdp-mpc 80 % (95-100 % at
    25-50k steps) in 577 s.
    """
    config = quick_preset(algo, "2d")
    hybrid = config.hybrid
    if algo == "ppo-smdp-mpc":
        hybrid = replace(hybrid, train_low_level="mpc", train_free_replan_every=QUICK_3D_FREE_REPLAN_EVERY,
                         mpc=replace(hybrid.mpc, follow_clearance=QUICK_3D_FOLLOW_CLEARANCE))
    return replace(config, stage="3d", total_timesteps=QUICK_3D_TIMESTEPS,
                   ppo=replace(config.ppo, learning_rate=3e-4), hybrid=hybrid)


#: the standard preset's training steps per stage
STANDARD_TIMESTEPS = {"2d": 200_000, "3d": 100_000}
#: what executes the hybrid's options while its high level trains, per stage (``HybridConfig.train_low_level``)
STANDARD_TRAIN_LOW_LEVEL = {"2d": "option", "3d": "mpc"}


def standard_preset(algo: str = "ppo", stage: str = "2d") -> TrainConfig:
    """The toolkit's standard run: every scene kind, the hybrid's trained weights ship from it.

    What differs from ``quick`` and why:

    * the curriculum climbs from open scenes (level 0) to every kind mixed
      (level 6: open, blocker, wall, crossing, three moving, collision
      course), so training sees the scenes that need planning, which ``quick``
      (levels 0-1) never does;
    * the scenarios' own 400-step episodes (``quick`` cuts them to 200): a
      change of configuration round a wall takes 80-250 steps before the reach;
    * learning rate 3e-4 (the paper's) in both stages: with 1e-3 the 3D quick
      preset's notes measured flat PPO collapsing once obstacles appear;
    * 200k steps in 2D and 100k in 3D: well inside 20 / 60 minutes per seed on the 2-core machine
      for the hybrid, whose 3D MPC solve is most of a training step (measured: 207-228 s of
      ``time_s`` per 3D seed; 47-50 s per 2D seed, whose high level trains without the MPC);
    * options agents collect 64 decisions per env copy per update (minibatch 64): a Move to
      Configuration runs up to 200 steps, so 512 decisions were ~28k steps and 200k steps only seven
      updates; 64 give about 50;
    * in 2D the hybrid's high level trains with the options' P-control under it and the whole-arm MPC
      executes it afterwards (``hybrid.train_low_level = "option"``); in 3D the MPC is in the training
      loop (``"mpc"``). Measured on the tuning suites, seeds 0-2: in 2D 96.7-98.3 % success against
      85-87 % with the MPC in the loop (walls: 90 % against 70 %; with the MPC in the loop a waypoint
      pushed against a wall never collides, so PPO settles for waypoints and gives the configuration
      option up); in 3D 75-78 % against 89-97 % (the 3D PPO+SMDP high level learns little on its own).

    The paper's two options plus Move to Configuration (``OptionsConfig.configuration_option``).
    """
    config = quick_preset(algo, "2d")
    env = replace(config.env, difficulty=6, max_steps=None)
    curriculum = CurriculumConfig(levels=(0, 6), promote_at=0.8, window=40, min_episodes=40)
    ppo = replace(config.ppo, learning_rate=3e-4, batch_size=64 if algo in SMDP_ALGOS else config.ppo.batch_size)
    hybrid = (replace(config.hybrid, train_low_level=STANDARD_TRAIN_LOW_LEVEL[stage]) if algo == "ppo-smdp-mpc"
              else config.hybrid)
    return replace(config, stage=stage, total_timesteps=STANDARD_TIMESTEPS[stage], env=env, curriculum=curriculum,
                   n_steps=64 if algo in SMDP_ALGOS else config.n_steps, ppo=ppo, eval_every=50_000,
                   hybrid=hybrid, preset="standard")


#: the faster ``vector`` mode per algorithm with two env copies on two cores, what ``arl train`` and ``arl demo``
#: use unless told (``arl bench cores --steps 30000``, quick preset, async / serial, each copy collecting its
#: rollout in its own process): flat PPO 1.00-1.10x (2D, two runs: no slower, so async too) and 1.47x (3D);
#: ppo-smdp 2.00x and 2.21x; ppo-smdp-mpc 2.22x and 2.59x (above 2x: the serial copies also wait for each
#: other's macro-actions)
FASTER_VECTOR = {"ppo": "async", "ppo-smdp": "async", "ppo-smdp-mpc": "async"}


def default_vector(config: TrainConfig) -> str:
    """``FASTER_VECTOR`` for the config's algorithm when it has two or more env copies and the machine two or
    more cores; "serial" otherwise (and for gymnasium envs, which the measurement did not cover)."""
    if config.env_id is not None or config.num_envs < 2 or (os.cpu_count() or 1) < 2:
        return "serial"
    return FASTER_VECTOR.get(config.algo, "serial")


PRESETS = {"paper": paper_preset, "quick": quick_preset, "standard": standard_preset}
assert tuple(PRESETS) == tuple(sorted(PRESET_NAMES, key=["paper", "quick", "standard"].index))


def make_preset(name: str, algo: str = "ppo", stage: str = "2d", **overrides) -> TrainConfig:
    """A preset's TrainConfig with top-level fields overridden (e.g. ``seed=3, total_timesteps=...``)."""
    if name not in PRESETS:
        raise ToolkitError(f"unknown preset {name!r}; known: {', '.join(PRESETS)}")
    if algo not in ALGOS:
        raise ToolkitError(f"unknown algo {algo!r}; known: {', '.join(ALGOS)}")
    get_stage(stage)  # an unknown stage fails here, with the known ones named
    config = PRESETS[name](algo, stage)
    return replace(config, **{k: v for k, v in overrides.items() if v is not None})



def training_levels(config: TrainConfig) -> tuple[int, ...]:
    """Difficulty levels the run trains on: the curriculum's, or the env's one level without it."""
    if config.curriculum.enabled and config.env_id is None:
        return tuple(config.curriculum.levels)
    return (int(config.env.difficulty),)

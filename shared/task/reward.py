"""The composite reward of the paper, eq. (8), one function per term.

    r = r_dist + r_prog + r_goal + r_time + r_coll + r_move + r_expl        (8)

The paper gives weights for five terms and only names the last two. This
toolkit defines them (and makes every weight configurable):

* ``r_move = -w_move * ||a_t - a_{t-1}||^2`` on the normalised command in
  [-1, 1]^dim: a smoothness ("jerk") penalty that discourages chattering
  commands without discouraging motion itself.
* ``r_expl = w_expl / sqrt(N(cell))``: a count-based novelty bonus, where
  ``N`` counts this episode's visits of the end effector to a cubic/square grid
  cell of side ``expl_cell`` metres (including the current visit).

Presets (:data:`REWARD_PRESETS`): ``paper`` is the dataclass default and keeps
the paper's five weights exactly, with ``r_move``/``r_expl`` small. The
``toolkit`` preset is what the training presets use; ``shaped`` is the
registered envs' default (``EnvConfig.reward``), for learners that see the raw
reward; see their docstrings for the measured reasons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from arl.shared.config import Section, require
from arl.shared.errors import ToolkitError


@dataclass(frozen=True)
class RewardConfig(Section):
    """Weights of the eq. (8) terms; the defaults are the paper's."""

    w_dist: float = 10.0
    """r_dist = -w_dist * ||p_ee - p_goal|| (paper: 10)."""
    w_prog: float = 30.0
    """r_prog = w_prog * (d_prev - d_curr) (paper: 30)."""
    w_goal: float = 500.0
    """r_goal = w_goal once d_curr < delta_goal (paper: 500)."""
    w_time: float = 0.1
    """r_time = -w_time every step (paper: 0.1)."""
    w_coll: float = 100.0
    """r_coll = -w_coll on collision (paper: 100)."""
    w_move: float = 0.05
    """r_move = -w_move * ||a_t - a_{t-1}||^2 (not in the paper; this toolkit's choice)."""
    w_expl: float = 0.0
    """r_expl = w_expl / sqrt(visits of the current grid cell) (not in the paper; off by default)."""
    expl_cell: float = 0.1
    """Grid cell size (m) for the r_expl visit counts."""

    def __post_init__(self):
        require(math.isfinite(self.expl_cell) and self.expl_cell > 0, "expl_cell",
                f"must be a number > 0 (m), got {self.expl_cell}")


def r_dist(distance: float, w: float) -> float:
    """Distance penalty of eq. (8): ``-w ||p_ee - p_goal||``."""
    return -w * distance


def r_prog(d_prev: float, d_curr: float, w: float) -> float:
    """Progress reward of eq. (8): ``w (d_prev - d_curr)``."""
    return w * (d_prev - d_curr)


def r_goal(d_curr: float, delta_goal: float, w: float) -> float:
    """Goal bonus of eq. (8): ``w 1[d_curr < delta_goal]``."""
    return w if d_curr < delta_goal else 0.0


def r_time(w: float) -> float:
    """Constant time penalty of eq. (8): ``-w`` per control step."""
    return -w


def r_coll(collided: bool, w: float) -> float:
    """Collision penalty of eq. (8): ``-w 1[collision]``."""
    return -w if collided else 0.0


def r_move(action, prev_action, w: float) -> float:
    """Motion-smoothness penalty (the paper's r_move, defined here): ``-w ||a_t - a_{t-1}||^2``.

    ``action`` and ``prev_action``: arrays or sequences of floats (the env passes floats: a
    2- or 3-vector costs less in plain arithmetic than in numpy calls).
    """
    squares = 0.0
    for a, b in zip(_floats(action), _floats(prev_action), strict=True):
        squares += (a - b) * (a - b)
    return -w * squares


def _floats(x) -> list[float]:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


def r_expl(visits: int, w: float) -> float:
    """Count-based novelty bonus (the paper's r_expl, defined here): ``w / sqrt(N(cell))``."""
    return w / math.sqrt(max(visits, 1))


class VisitCounter:
    """Per-episode visit counts of the end effector on a grid of ``cell`` metres."""

    def __init__(self, cell: float):
        self.cell = cell
        self.counts: dict[tuple[int, ...], int] = {}

    def reset(self) -> None:
        self.counts.clear()

    def visit(self, position) -> int:
        """Count a visit to ``position``'s cell (an array or a sequence of floats) and return that cell's
        count so far."""
        cell = self.cell
        key = tuple(math.floor(x / cell) for x in _floats(position))
        n = self.counts.get(key, 0) + 1
        self.counts[key] = n
        return n


def reward_terms(cfg: RewardConfig, *, d_prev: float, d_curr: float, delta_goal: float,
                 collided: bool, action: np.ndarray, prev_action: np.ndarray,
                 visits: int) -> dict[str, float]:
    """All seven terms of eq. (8) for one control step, keyed ``r_dist`` ... ``r_expl``.

    The env adds its other info entries to this dict (it is new every call).
    """
    return {
        "r_dist": r_dist(d_curr, cfg.w_dist),
        "r_prog": r_prog(d_prev, d_curr, cfg.w_prog),
        "r_goal": r_goal(d_curr, delta_goal, cfg.w_goal),
        "r_time": r_time(cfg.w_time),
        "r_coll": r_coll(collided, cfg.w_coll),
        "r_move": r_move(action, prev_action, cfg.w_move),
        "r_expl": r_expl(visits, cfg.w_expl) if cfg.w_expl else 0.0,
    }


def total_reward(terms: dict[str, float]) -> float:
    """Eq. (8): the sum of the terms."""
    return float(sum(terms.values()))


PAPER = RewardConfig()

TOOLKIT = replace(PAPER, w_dist=1.0, w_coll=500.0)
"""The toolkit's training default.

With the paper's weights and termination on collision, an episode that crashes
early scores better than one that wanders: 400 steps at 0.5 m from the goal
cost 400 * (10 * 0.5 + 0.1) = -2,040, a crash costs -100 plus the few steps
before it. An untrained agent therefore learns to crash. Lowering w_dist to 1
and raising w_coll to 500 makes the crash the worse outcome (about -240 for
wandering, -500 for a crash) while keeping goal, progress and time terms as
published. ``tutorials/02_reward_terms.py`` measures this.
"""

SHAPED = replace(PAPER, w_dist=0.0, w_prog=10.0, w_goal=10.0, w_time=0.01, w_coll=10.0, w_move=0.001)
"""The registered envs' default: returns of order 10, what a PPO without reward normalisation fits.

The same seven terms, weighted for a learner that sees the raw reward
(Stable-Baselines3's PPO by default):

* scale: a success pays 10 plus about 10 per metre closed, a crash costs 10;
  with the toolkit's 500s (and no reward normalisation) the critic's targets
  jump by hundreds at every episode end;
* no distance penalty (``w_dist = 0``): progress ``w_prog (d_prev - d_curr)``
  is potential-based shaping, whose sum over an episode is
  ``w_prog (d_0 - d_end)`` however long the episode, so neither wandering nor
  crashing early pays; ``-w_dist d`` every step is what made crashing the
  cheapest outcome (see ``TOOLKIT``);
* a crash (-10) still costs more than the whole time penalty of a 400-step
  timeout (-4).

Measured with ``benchmarks/bench_sb3_defaults.py`` (SB3's PPO, all its defaults, on
``gym.make("ARL/PlanarArmReach-v0")``, 40 evaluation episodes, mean of seeds 0-2):
with the former defaults (``toolkit`` reward, plain observation, two or three
moving obstacles) 4 % / 2 % success after 60k / 240k steps (collisions 46 % /
55 %); with the current ones 39 % / 49 % (collisions 17 % / 17 %). With the
current defaults but ``toolkit`` (and 200-step episodes), seed 0 reaches 2.5 % at
60k (35 % at 240k) where ``shaped`` reaches 35 % (40 %): the raw 500s slow
SB3's PPO down most.
"""



#: the weight sets by name (the presets name them: ``"env": {"reward": "toolkit"}``)
REWARD_PRESETS = {"paper": PAPER, "toolkit": TOOLKIT, "shaped": SHAPED}


def reward_preset(name: str) -> RewardConfig:
    if name not in REWARD_PRESETS:
        raise ToolkitError(f"unknown reward preset {name!r}; known: {', '.join(REWARD_PRESETS)}")
    return REWARD_PRESETS[name]


def smdp_return(rewards, gamma: float) -> float:
    """Eq. (6): ``R(s, a, d, s') = sum_{i<d} gamma^i r(s_i, a)``, the reward of one macro-action.

    The SMDP's reward is built from eq. (8)'s primitive rewards, so it lives
    here with them (the options wrapper calls it without importing torch).
    """
    r = np.asarray(rewards, dtype=np.float64)
    return float((gamma ** np.arange(r.shape[0]) * r).sum())

"""Curriculum learning (the paper's contribution 3, section VII-A).

Training starts on the easiest level of :data:`arl.shared.task.suites.LEVELS` (open
reaching) and moves up one level -- a static blocker, obstacles crossing the
path, three moving obstacles, a wall to go around, an obstacle coming at the
arm, then every kind mixed -- once the rolling success rate over the last
``window`` episodes at the current level reaches ``promote_at``. The paper gives no schedule; this rule
and its thresholds are this toolkit's, and configurable.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from arl.shared.config import Section, require
from arl.shared.task.suites import LEVELS


@dataclass
class CurriculumConfig(Section):
    """When to move to the next difficulty level."""

    enabled: bool = True
    """Use the curriculum; False trains at the env config's ``difficulty`` throughout."""
    levels: tuple[int, ...] = (0, 1, 2, 3, 4, 5, 6)
    """Difficulty levels (indices into ``arl.shared.task.suites.LEVELS``), easiest first; the default climbs
    the whole ladder and ends on every scene kind mixed."""
    promote_at: float = 0.6
    """Rolling success rate at which the next level starts."""
    window: int = 40
    """Episodes in the rolling success rate (counted at the current level only)."""
    min_episodes: int = 20
    """Episodes at least spent on a level before a promotion."""

    def __post_init__(self):
        require(len(self.levels) >= 1 and all(0 <= int(k) < len(LEVELS) for k in self.levels), "levels",
                f"must be one or more difficulty levels 0..{len(LEVELS) - 1}, got {list(self.levels)}")
        require(0.0 < self.promote_at <= 1.0, "promote_at", f"must be in (0, 1], got {self.promote_at}")
        require(self.window >= 1, "window", f"must be >= 1 episode, got {self.window}")
        require(self.min_episodes >= 0, "min_episodes", f"must be >= 0, got {self.min_episodes}")


@dataclass
class Curriculum:
    """Tracks episode outcomes and the current level; checkpointable via :meth:`state_dict`."""

    config: CurriculumConfig = field(default_factory=CurriculumConfig)
    stage_index: int = 0
    episodes_at_level: int = 0

    def __post_init__(self):
        self.recent: deque[bool] = deque(maxlen=self.config.window)

    @property
    def difficulty(self) -> int:
        """The current difficulty level (an index into ``arl.shared.task.suites.LEVELS``)."""
        return self.config.levels[self.stage_index]

    @property
    def at_last_level(self) -> bool:
        return self.stage_index == len(self.config.levels) - 1

    @property
    def success_rate(self) -> float:
        return sum(self.recent) / len(self.recent) if self.recent else 0.0

    def record(self, success: bool) -> bool:
        """Count one finished episode; returns True if this promoted to the next level."""
        self.recent.append(bool(success))
        self.episodes_at_level += 1
        if (not self.at_last_level
                and self.episodes_at_level >= self.config.min_episodes
                and len(self.recent) == self.config.window  # a full window, not a lucky start
                and self.success_rate >= self.config.promote_at):
            self.stage_index += 1
            self.episodes_at_level = 0
            self.recent.clear()
            return True
        return False

    def state_dict(self) -> dict:
        return {"stage_index": self.stage_index, "episodes_at_level": self.episodes_at_level,
                "recent": list(self.recent)}

    def load_state_dict(self, state: dict) -> None:
        self.stage_index = int(state["stage_index"])
        self.episodes_at_level = int(state["episodes_at_level"])
        self.recent = deque((bool(x) for x in state["recent"]), maxlen=self.config.window)

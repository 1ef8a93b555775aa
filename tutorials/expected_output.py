"""The closing blocks of every numbered tutorial: what you should see, and exercises.

Spinning Up ends each algorithm with "You should know" and a problem set; these
tutorials end the same way, in two blocks a test can find::

    == What you should see ==
      * <a number the script computed, with its spread>
          <what it means>
      * <a claim> [checked]
    == Exercises ==
      1. Change ... Predict ... Run: <command>  Compare ...

Two rules keep the blocks honest:

* a number is printed from the variable the script computed, never typed into
  the text a second time, so the text cannot fall behind the code;
* a claim is a sentence with the truth value the script computed for it. A
  false claim is printed as ``[NOT AS EXPECTED]`` and the tutorial exits with
  status 1 after printing both blocks: the text has gone stale and must be
  rewritten (``tests/test_tutorials.py`` runs every tutorial).

Small samples are named as such: :func:`sample` and :func:`compare_counts` say
how many scenarios a rate rests on, what one episode is worth, and whether a
difference is larger than the noise.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field

import numpy as np

WHAT_YOU_SHOULD_SEE = "== What you should see =="
EXERCISES = "== Exercises =="
FAILED = "[NOT AS EXPECTED]"
CHECKED = "[checked]"


def sample(k: int, n: int, what: str = "episodes") -> str:
    """``"11 of 20 episodes (55 %, one episode = 5 %, binomial s.e. 11 %)"``."""
    if n <= 0:
        return f"0 {what}"
    p = k / n
    se = math.sqrt(p * (1.0 - p) / n)
    return (f"{k} of {n} {what} ({100 * p:.3g} %, one episode = {100 / n:.3g} %, "
            f"binomial s.e. {100 * se:.2g} %)")


def within_noise(k_a: int, k_b: int, n: int) -> bool:
    """True when two success counts of ``n`` episodes each differ by less than two standard errors
    of the difference (pooled binomial), or by at most one episode."""
    if abs(k_a - k_b) <= 1:
        return True
    p = (k_a + k_b) / (2 * n)
    se = math.sqrt(max(p * (1 - p), 1e-12) * 2 / n)
    return abs(k_a - k_b) / n < 2 * se


def compare_counts(name_a: str, k_a: int, name_b: str, k_b: int, n: int) -> str:
    """One sentence: who succeeded how often, and whether the gap is larger than the noise."""
    gap = k_a - k_b
    head = f"{name_a} {k_a}/{n}, {name_b} {k_b}/{n}"
    if gap == 0:
        return f"{head}: the same count (one episode = {100 / n:.3g} %)"
    verdict = "within noise" if within_noise(k_a, k_b, n) else "larger than the noise"
    return (f"{head}: a gap of {abs(gap)} episode{'s' if abs(gap) != 1 else ''} "
            f"({100 * abs(gap) / n:.3g} %), {verdict} at n = {n}")


def mean_spread(values) -> str:
    """``"-151.1 (sd 12.3, min -170.2, max -140.0, n = 4)"``."""
    values = [float(v) for v in values]
    n = len(values)
    mean = sum(values) / n
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return f"{mean:.1f} (sd {sd:.1f}, min {min(values):.1f}, max {max(values):.1f}, n = {n})"


@dataclass(frozen=True)
class Band:
    """The healthy range of one PPO diagnostic (a column of progress.csv) and what leaving it means."""

    column: str
    low: float
    high: float
    below: str
    above: str


#: healthy ranges at PPO's usual settings (clip 0.2, 10 epochs, normalised advantages), as CleanRL's and
#: SB3's users read them; tutorial 06 explains each, tutorial 07 applies them to its run
PPO_HEALTHY = (
    Band("approx_kl", 0.001, 0.03,
         "the policy barely moves per update (learning rate too small, or the entropy has collapsed)",
         "each update moves the policy far from the one that collected the data (lower ppo.learning_rate or "
         "ppo.n_epochs, or set ppo.target_kl)"),
    Band("clip_fraction", 0.02, 0.30,
         "the ratio almost never reaches the clip range: the update is timid (or nothing is learned)",
         "many samples are clipped: the update pushes against the trust region (same remedies as a high KL)"),
    Band("explained_variance", 0.3, 1.0,
         "the critic explains little of the returns (normal for a short run or right after a curriculum "
         "level change; below 0 it is worse than predicting the mean)",
         "(cannot exceed 1)"),
)


def diagnose(progress: dict[str, np.ndarray]) -> list[tuple[Band, float, int, str]]:
    """``(band, value, n_updates, verdict)`` per diagnostic: the median over the last half of the updates
    (one update is too noisy to judge), verdict "healthy", "low" or "high"."""
    out = []
    for band in PPO_HEALTHY:
        column = np.asarray(progress[band.column], dtype=float)
        column = column[~np.isnan(column)]
        tail = column[len(column) // 2:]
        value = float(np.median(tail)) if len(tail) else float("nan")
        verdict = "healthy" if band.low <= value <= band.high else ("low" if value < band.low else "high")
        out.append((band, value, len(tail), verdict))
    return out


def verdict_line(progress: dict[str, np.ndarray]) -> str:
    """``"PPO diagnostics: healthy (approx KL 0.012, ...)"`` or which ones are off and what that means."""
    parts, problems = [], []
    for band, value, _n, verdict in diagnose(progress):
        name = band.column.replace("_", " ").replace("approx kl", "approx KL")
        parts.append(f"{name} {value:.3g} ({verdict}; healthy {band.low:g}-{band.high:g})")
        if verdict != "healthy":
            problems.append(f"{name} {verdict}: {band.below if verdict == 'low' else band.above}")
    n = diagnose(progress)[0][2]
    head = "healthy" if not problems else f"{len(problems)} of {len(PPO_HEALTHY)} outside the healthy range"
    text = f"PPO diagnostics, median of the last {n} update{'s' if n != 1 else ''}: {head} -- " + "; ".join(parts)
    return text + ("" if not problems else ". " + ". ".join(problems))


@dataclass
class _Exercise:
    change: str
    predict: str
    command: str
    compare: str


@dataclass
class WhatYouShouldSee:
    """Collects a tutorial's expected results and exercises; :meth:`show` prints both blocks."""

    lines: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    exercises: list[_Exercise] = field(default_factory=list)

    def number(self, text: str, meaning: str = "") -> None:
        """A computed number (with its spread) and what it means."""
        self.lines.append(f"  * {text}" + (f"\n      {meaning}" if meaning else ""))

    def check(self, text: str, holds: bool, meaning: str = "") -> bool:
        """A claim the script computed; a false one fails the tutorial after the blocks are printed."""
        mark = CHECKED if holds else FAILED
        self.lines.append(f"  * {text} {mark}" + (f"\n      {meaning}" if meaning else ""))
        if not holds:
            self.failed.append(text)
        return bool(holds)

    def noise(self, text: str) -> None:
        """Where a quick-size result says little, say so in words."""
        self.lines.append(f"  * within noise at this size: {text}")

    def exercise(self, change: str, predict: str, command: str, compare: str) -> None:
        """Change X, predict, run (``command``: an ``arl`` or ``python tutorials/...`` line), compare."""
        self.exercises.append(_Exercise(change, predict, command, compare))

    def show(self) -> None:
        print(f"\n{WHAT_YOU_SHOULD_SEE}")
        for line in self.lines:
            print(line)
        print(f"\n{EXERCISES}")
        for i, ex in enumerate(self.exercises, 1):
            print(f"  {i}. Change: {ex.change}")
            print(f"     Predict: {ex.predict}")
            print(f"     Run: {ex.command}")
            print(f"     Compare: {ex.compare}")
        if self.failed:
            print(f"\n{len(self.failed)} expectation(s) {FAILED}: the tutorial's text no longer matches what it"
                  " computed; rewrite it:", file=sys.stderr)
            for text in self.failed:
                print(f"  - {text}", file=sys.stderr)
            raise SystemExit(1)
